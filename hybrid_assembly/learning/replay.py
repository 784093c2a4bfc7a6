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
