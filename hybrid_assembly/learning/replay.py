"""An on-device, preallocated ring-buffer replay memory.

All storage is allocated once by :func:`init` as a pytree of arrays with a leading
``capacity`` axis. :func:`insert` writes a batch of transitions at the insert position,
wrapping around and overwriting the oldest entries once the buffer is full;
:func:`sample` draws a batch uniformly (with replacement) from the filled part only.
Both are pure functions over :class:`ReplayState` and can be jitted (``batch_size`` is
static in :func:`sample`).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One environment transition ``(s, a, r, d, s')`` (or a batch, leading axes first)."""

    obs: jax.Array
    """Observation ``s``."""
    action: jax.Array
    """Action ``a`` taken in ``s``."""
    reward: jax.Array
    """Scalar reward ``r(s, a)``."""
    discount: jax.Array
    """Scalar continuation flag: 0 at a true terminal, 1 otherwise."""
    next_obs: jax.Array
    """Next observation ``s'``."""
    last: jax.Array | None = None
    """1 where the episode ended with this transition (terminal or cut), else 0: where an
    n-step return stops (:func:`sample_nstep`). None where no sampler needs it."""
    priv: jax.Array | None = None
    """What only the critic sees (an asymmetric critic): the episode's true cell, the same for
    ``s`` and ``s'`` (:func:`hybrid_assembly.envs.uncertainty.privileged`). None: nothing."""


@struct.dataclass
class ReplayState:
    """The replay buffer: storage plus ring-buffer bookkeeping."""

    data: Any
    """Pytree of arrays shaped ``[capacity, ...]``."""
    position: jax.Array
    """int32 index where the next item is written."""
    size: jax.Array
    """int32 number of filled slots (saturates at ``capacity``)."""

    @property
    def capacity(self) -> int:
        """Number of slots (static, read off the storage shape)."""
        return jax.tree_util.tree_leaves(self.data)[0].shape[0]


def init(capacity: int, example_transition: Any) -> ReplayState:
    """Allocates an empty buffer.

    Args:
      capacity: Number of slots.
      example_transition: A single (unbatched) transition pytree giving shapes and dtypes.

    Returns:
      An empty :class:`ReplayState` with zeroed storage.
    """
    if capacity < 1:
        raise ValueError(f"capacity must be positive, got {capacity}")
    data = jax.tree_util.tree_map(
        lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example_transition
    )
    return ReplayState(data=data, position=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def insert(state: ReplayState, batch: Any) -> ReplayState:
    """Writes a batch of transitions, wrapping around the end of the buffer.

    Args:
      state: The buffer.
      batch: Pytree like the example transition with an extra leading axis ``[n, ...]``;
        ``n`` must not exceed the capacity.

    Returns:
      The buffer with the batch written at ``position .. position + n - 1 (mod capacity)``.
    """
    capacity = state.capacity
    n = jax.tree_util.tree_leaves(batch)[0].shape[0]
    if n > capacity:
        raise ValueError(f"batch of {n} exceeds capacity {capacity}")
    idx = (state.position + jnp.arange(n, dtype=jnp.int32)) % capacity
    data = jax.tree_util.tree_map(lambda buf, x: buf.at[idx].set(x.astype(buf.dtype)), state.data, batch)
    return ReplayState(
        data=data,
        position=(state.position + n) % capacity,
        size=jnp.minimum(state.size + n, capacity).astype(jnp.int32),
    )


@partial(jax.jit, static_argnames=("batch_size",))
def sample(state: ReplayState, key: jax.Array, batch_size: int) -> Any:
    """Draws ``batch_size`` items uniformly, with replacement, from the filled slots.

    The filled slots are always ``0 .. size - 1`` (the ring only wraps once full), so
    indices are uniform integers in ``[0, size)``. Sampling an empty buffer returns slot 0.

    Args:
      state: The buffer.
      key: PRNG key.
      batch_size: Number of items (static).

    Returns:
      A pytree like the stored data with leading axis ``batch_size``.
    """
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    return jax.tree_util.tree_map(lambda buf: buf[idx], state.data)


@partial(jax.jit, static_argnames=("batch_size", "n", "stride"))
def sample_nstep(state: ReplayState, key: jax.Array, batch_size: int, n: int, stride: int, gamma: float) -> Transition:
    """Draws ``batch_size`` n-step transitions from a buffer that ``stride`` lockstep envs fill
    one step at a time (slot ``i + stride`` is the step after slot ``i`` of the same env).

    For a start slot ``i`` the chain runs ``m <= n`` steps: it stops after a transition whose
    episode ended (``last``) and before a slot not yet written after ``i``. The result is one
    :class:`Transition` per draw with ``reward = sum_{j<m} gamma^j r_j``, ``next_obs`` of the
    chain's last step and ``discount = gamma^(m-1) d_m`` (so the soft Q target's
    ``gamma * discount`` bootstraps with ``gamma^m`` where the chain did not end at a terminal).
    ``n = 1`` draws the same transitions as :func:`sample` with the same key. The capacity
    must be a multiple of ``stride``.
    """
    cap = state.capacity
    if cap % stride:
        raise ValueError(f"capacity {cap} is not a multiple of the {stride} envs that fill it")
    data: Transition = state.data
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    newest = (state.position - 1) % cap
    ahead = (newest - idx) % cap  # slots written after idx (the ring's order), at most size - 1

    def body(j, carry):
        ret, scale, alive, end = carry
        slot = (idx + j * stride) % cap
        ok = alive & (j * stride <= ahead)
        r = data.reward[slot]
        ret = ret + jnp.where(ok, scale * r, 0.0)
        end = jnp.where(ok, slot, end)
        alive = ok & (data.last[slot] <= 0)
        return ret, jnp.where(ok, scale * gamma, scale), alive, end

    init = (jnp.zeros(batch_size), jnp.ones(batch_size), jnp.ones(batch_size, bool), idx)
    ret, scale, _, end = jax.lax.fori_loop(0, n, body, init)
    first = jax.tree_util.tree_map(lambda buf: buf[idx], data)
    # scale = gamma^m after m steps: the discount field carries gamma^(m-1) * d_m.
    return first.replace(reward=ret, next_obs=data.next_obs[end], discount=scale / gamma * data.discount[end],
                         last=data.last[end])
