"""The motion/force policy as one object: observation normaliser + SAC actor.

:class:`Policy` is what training acts with (stochastically while collecting, deterministically
in evaluation), what every checkpoint stores as its own item (``checkpoints/N/policy``), what
a bundle carries and what deployment calls: one pytree, one ``act``. The network's shape is
static metadata of the object, never re-derived from parameter names.

:class:`RunningStats` is the training-side running mean and variance of the observations
(Chan et al.'s parallel update); :meth:`RunningStats.normalizer` freezes it into the
:class:`Normalizer` a policy carries.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from hybrid_assembly.learning import sac

CLIP = 10.0
"""Normalised observations are clipped to [-CLIP, CLIP]."""


@struct.dataclass
class Normalizer:
    """``clip((obs - mean) / std, -CLIP, CLIP)``."""

    mean: jax.Array
    std: jax.Array

    @classmethod
    def identity(cls, size: int) -> Normalizer:
        return cls(mean=jnp.zeros(size), std=jnp.ones(size))

    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.clip((obs - self.mean) / self.std, -CLIP, CLIP)


@struct.dataclass
class RunningStats:
    """Running mean and variance of observations (Chan et al. parallel update)."""

    count: jax.Array
    mean: jax.Array
    m2: jax.Array

    @classmethod
    def create(cls, size: int) -> RunningStats:
        return cls(count=jnp.zeros((), jnp.float32), mean=jnp.zeros(size), m2=jnp.zeros(size))

    def update(self, x: jax.Array) -> RunningStats:
        """Merge a batch ``x [B, size]``."""
        n = jnp.asarray(x.shape[0], jnp.float32)
        b_mean = jnp.mean(x, 0)
        b_m2 = jnp.sum((x - b_mean) ** 2, 0)
        total = self.count + n
        delta = b_mean - self.mean
        mean = self.mean + delta * n / total
        m2 = self.m2 + b_m2 + delta**2 * self.count * n / total
        return RunningStats(count=total, mean=mean, m2=m2)

    @property
    def std(self) -> jax.Array:
        var = jnp.where(self.count > 1, self.m2 / jnp.maximum(self.count - 1, 1), 1.0)
        return jnp.sqrt(jnp.maximum(var, 1e-6))

    def normalizer(self) -> Normalizer:
        return Normalizer(mean=self.mean, std=self.std)


@struct.dataclass
class Policy:
    """Normaliser + tanh-Gaussian actor (:class:`hybrid_assembly.learning.sac.Actor`).

    ``normalize=False`` feeds raw observations to the actor (the normaliser is then kept but
    unused). Leaves may carry leading batch axes (vmapped seeds); ``act`` is for one policy.
    """

    actor_params: Any
    norm: Normalizer
    hidden: tuple[int, ...] = struct.field(pytree_node=False)
    action_size: int = struct.field(pytree_node=False)
    normalize: bool = struct.field(pytree_node=False, default=True)

    @property
    def obs_size(self) -> int:
        return int(self.norm.mean.shape[-1])

    @property
    def actor(self) -> sac.Actor:
        return sac.Actor(hidden=tuple(self.hidden), action_size=int(self.action_size))

    def prepare(self, obs: jax.Array) -> jax.Array:
        """The actor's input for raw observation(s) ``obs``."""
        return self.norm(obs) if self.normalize else obs

    def act(self, obs: jax.Array, key: jax.Array | None = None, deterministic: bool = True) -> jax.Array:
        """Action(s) in ``[-1, 1]`` for raw observation(s): ``tanh(mean)`` if ``deterministic``,
        else a sample of the squashed Gaussian (eq. 11; needs ``key``)."""
        mean, log_std = self.actor.apply(self.actor_params, self.prepare(obs))
        if deterministic:
            return jnp.tanh(mean)
        if key is None:
            raise ValueError("a stochastic action needs a PRNG key")
        return sac.sample_action(mean, log_std, key)[0]

    def act_with_noise(self, obs: jax.Array, eps: jax.Array) -> jax.Array:
        """The squashed Gaussian's action for standard-normal noise ``eps`` chosen by the caller
        (``tanh(mean + std * eps)``; ``eps`` drawn afresh each step is :meth:`act`'s sample,
        correlated ``eps`` explores with temporally coherent actions)."""
        mean, log_std = self.actor.apply(self.actor_params, self.prepare(obs))
        return jnp.tanh(mean + jnp.exp(log_std) * eps)

    def meta(self) -> dict:
        """The static part, as JSON (stored next to the arrays)."""
        return {"hidden": list(self.hidden), "action_size": int(self.action_size), "normalize": bool(self.normalize),
                "obs_size": self.obs_size}

    def arrays(self) -> dict:
        """The array part as a plain nested dict (what checkpoints and bundles store)."""
        return {"actor": self.actor_params, "obs_mean": self.norm.mean, "obs_std": self.norm.std}

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict) -> Policy:
        return cls(actor_params=arrays["actor"], norm=Normalizer(mean=arrays["obs_mean"], std=arrays["obs_std"]),
                   hidden=tuple(int(h) for h in meta["hidden"]), action_size=int(meta["action_size"]),
                   normalize=bool(meta["normalize"]))

    def template(self) -> dict:
        """Zero arrays of this policy's shapes (for verified loading)."""
        return jax.tree.map(jnp.zeros_like, self.arrays())

    @classmethod
    def init(cls, key: jax.Array, obs_size: int, action_size: int, hidden: tuple[int, ...],
             normalize: bool = True) -> Policy:
        """A freshly initialised actor with the identity normaliser (shapes for loading)."""
        params = sac.Actor(hidden=tuple(hidden), action_size=action_size).init(key, jnp.zeros(obs_size))
        return cls(actor_params=params, norm=Normalizer.identity(obs_size), hidden=tuple(hidden),
                   action_size=action_size, normalize=normalize)
