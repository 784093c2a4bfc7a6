"""Compatibility of the pinned libraries with the JAX versions we run on (0.10.x and 0.11.x).

Applied once when ``hybrid_assembly`` is imported, so Brax's own trainers run on our envs from a
plain import:

* ``jax.device_put_replicated`` was removed in JAX 0.10; Brax 0.14's SAC and PPO still call it
  to copy their training state onto the local devices. We supply the replacement the JAX pmap
  migration guide gives: stack one copy per device and shard the leading axis over them. Where
  JAX still has the function, nothing is changed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def device_put_replicated(x, devices):
    """``x`` stacked once per device, the leading axis sharded over ``devices`` (as the removed
    ``jax.device_put_replicated``)."""
    devices = list(devices)
    if not devices:
        raise ValueError("device_put_replicated needs at least one device")
    mesh = jax.sharding.Mesh(np.asarray(devices), ("d",))
    sh = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("d"))
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sh), x)


def apply() -> list[str]:
    """Install the shims JAX lacks; returns the names installed (empty when none were needed)."""
    done = []
    if not hasattr(jax, "device_put_replicated"):
        jax.device_put_replicated = device_put_replicated
        done.append("jax.device_put_replicated")
    return done
