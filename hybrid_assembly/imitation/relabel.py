"""Goal-conditioned relabeling of demonstrations (the paper's Algorithm 1) and uniform samplers.

A demonstration is a pose trajectory ``tau = (p^0, p^1, ..., p^T)`` of 6-D poses. Its
*length* is ``T``, the last valid index (so it has ``T + 1`` samples). Trajectories of
different lengths are padded into one array ``poses [N, T_max + 1, 6]`` with an int vector
``lengths [N]`` holding each trajectory's ``T`` (:func:`pad_trajectories`).

Window sizes are set per trajectory (:func:`window_sizes`)::

    W_s = max(1, floor(0.85 T))        W_m = max(1, floor(0.30 T))

with the fractions read as the decimals they print as (``0.85 = 17/20``), so the floor is
exact integer arithmetic and never off by one from binary rounding.

The three datasets, each a set of index tuples into one trajectory ``i`` with length ``T``:

* **D_s, hierarchical relabeling (``"hgcil"``, Algorithm 1).** For ``t = 1..T`` (``t``
  starts at 1 exactly as the paper writes it, so ``p^0`` is never a state) and
  ``w = 1..W_s`` with ``t + w <= T``, the triplet ``(p, p_l, p_h) = (p^t, p^{t + min(w, W_m)},
  p^{t + w})``: state, sub-goal, goal. Algorithm-1 order is (trajectory, t, w). Per
  trajectory ``|D_s^i| = sum_{t=1..T} min(W_s, T - t) = m T - m (m + 1) / 2`` with
  ``m = min(W_s, T - 1)``; a trajectory with ``T = 1`` contributes nothing. Model
  inputs ``concat(p, p_h)``, target ``p_l``.
* **GCBC relabeling (``"gcbc"``).** The same ``(t, w)`` index set as D_s (so the same size),
  with the transition ``(p, p_next, p_goal) = (p^t, p^{t + 1}, p^{t + w})``. Inputs
  ``concat(p, p_goal)``, target ``p_next``.
* **Plain BC (``"bc"``).** For ``t = 0..T - 1`` the pair ``(p, p_next) = (p^t, p^{t + 1})``;
  ``T`` pairs per trajectory. Input ``p``, target ``p_next``.

No sample ever reads padding: every index is ``<= T`` of its own trajectory.

The samplers draw batches uniformly from a dataset (every element equally likely, with
replacement) without materialising it: a uniform integer ``u`` in ``[0, |D|)`` is mapped to
its trajectory by ``searchsorted`` on the per-trajectory cumulative counts, and the rank
within the trajectory to ``(t, w)`` in closed form (:func:`rank_to_indices`). The sampler
only closes over ``O(N)`` arrays, so its compile time does not grow with ``|D|``; all index
arithmetic is int32, so ``|D|`` must be below ``2**31`` (checked when the sampler is made).
:func:`enumerate_triplets` lists D_s in full for small data (tests, inspection).
"""

from __future__ import annotations

import dataclasses
import fractions
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from numpy.typing import ArrayLike

POSE_DIM = 6
INT32_LIMIT = 2**31
"""Datasets must have fewer elements than this (int32 index arithmetic)."""
METHODS = ("hgcil", "gcbc", "bc")


@struct.dataclass
class Triplets:
    """A batch of D_s elements (Algorithm 1): state, sub-goal and goal with their indices."""

    p: jax.Array  # [B, 6] state p^t
    p_l: jax.Array  # [B, 6] sub-goal p^{t + min(w, W_m)}
    p_h: jax.Array  # [B, 6] goal p^{t + w}
    traj: jax.Array  # [B] int32 trajectory index
    t: jax.Array  # [B] int32 time index, 1 <= t
    w: jax.Array  # [B] int32 window offset, 1 <= w <= W_s, t + w <= T


@struct.dataclass
class GoalTransitions:
    """A batch of the GCBC dataset: state, next pose and relabeled goal with their indices."""

    p: jax.Array  # [B, 6] state p^t
    p_next: jax.Array  # [B, 6] next pose p^{t + 1}
    p_goal: jax.Array  # [B, 6] goal p^{t + w}
    traj: jax.Array  # [B] int32
    t: jax.Array  # [B] int32, 1 <= t
    w: jax.Array  # [B] int32, 1 <= w <= W_s, t + w <= T


@struct.dataclass
class Transitions:
    """A batch of the plain BC dataset: state and next pose with their indices."""

    p: jax.Array  # [B, 6] state p^t
    p_next: jax.Array  # [B, 6] next pose p^{t + 1}
    traj: jax.Array  # [B] int32
    t: jax.Array  # [B] int32, 0 <= t <= T - 1


# ----------------------------------------------------------------------------- data layout


def pad_trajectories(
    trajectories: Sequence[ArrayLike], fill: float = np.nan, dtype: np.dtype = np.float32
) -> tuple[np.ndarray, np.ndarray]:
    """Pad pose trajectories of different lengths into one array.

    Args:
        trajectories: ``N >= 1`` arrays, the ``i``-th of shape ``(T_i + 1, 6)`` with
            ``T_i >= 1`` (at least two samples) and only finite values.
        fill: value written into the padding (NaN by default, so any read of padding shows).
        dtype: float dtype of the returned poses.

    Returns:
        ``(poses, lengths)``: ``poses [N, T_max + 1, 6]`` and ``lengths [N]`` (int32), the
        last valid index ``T_i`` of each trajectory.

    Raises:
        ValueError: on an empty list, a trajectory that is not ``(T + 1, 6)``, has fewer than
            two samples or holds a non-finite value.
    """
    if len(trajectories) == 0:
        raise ValueError("pad_trajectories: need at least one trajectory, got none")
    arrays = []
    for i, tr in enumerate(trajectories):
        a = np.asarray(tr, dtype=np.float64)
        if a.ndim != 2 or a.shape[-1] != POSE_DIM:
            raise ValueError(f"trajectory {i}: expected shape (T + 1, {POSE_DIM}), got {a.shape}")
        if a.shape[0] < 2:
            raise ValueError(f"trajectory {i}: needs at least 2 samples (T >= 1), got {a.shape[0]}")
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"trajectory {i}: non-finite value at sample {bad[0]}, axis {bad[1]}")
        arrays.append(a)
    lengths = np.array([a.shape[0] - 1 for a in arrays], dtype=np.int32)
    poses = np.full((len(arrays), int(lengths.max()) + 1, POSE_DIM), fill, dtype=dtype)
    for i, a in enumerate(arrays):
        poses[i, : a.shape[0]] = a
    return poses, lengths


def _check_lengths(lengths: ArrayLike) -> np.ndarray:
    try:
        arr = np.asarray(lengths)
    except Exception as e:  # noqa: BLE001  (e.g. a tracer)
        raise ValueError(f"lengths must be a concrete int vector, got {type(lengths).__name__}") from e
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"lengths must be a non-empty 1-D vector, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        if not (np.isfinite(arr).all() and (arr == np.round(arr)).all()):
            raise ValueError(f"lengths must be integers, got {arr}")
    arr = arr.astype(np.int64)
    if (arr < 1).any():
        raise ValueError(f"every length T (last valid index) must be >= 1, got min {int(arr.min())}")
    return arr


def _fraction(x: float, name: str) -> fractions.Fraction:
    x = float(x)
    if not (0.0 < x <= 1.0):
        raise ValueError(f"{name} must be in (0, 1], got {x}")
    return fractions.Fraction(str(x))


def window_sizes(lengths: ArrayLike, ws_frac: float = 0.85, wm_frac: float = 0.30) -> tuple[np.ndarray, np.ndarray]:
    """Per-trajectory window sizes ``W_s = max(1, floor(ws_frac T))``, ``W_m = max(1, floor(wm_frac T))``.

    Args:
        lengths: ``[N]`` each trajectory's ``T`` (last valid index, ``>= 1``).
        ws_frac: fraction of the length for the goal window ``W_s`` (paper: 85 %).
        wm_frac: fraction of the length for the sub-goal window ``W_m`` (paper: 30 %).

    Returns:
        ``(W_s, W_m)``, int64 arrays ``[N]``.
    """
    T = _check_lengths(lengths)
    fs, fm = _fraction(ws_frac, "ws_frac"), _fraction(wm_frac, "wm_frac")
    ws = np.maximum(1, (T * fs.numerator) // fs.denominator)
    wm = np.maximum(1, (T * fm.numerator) // fm.denominator)
    return ws, wm


# ----------------------------------------------------------------------------- dataset sizes


def triplet_counts(lengths: ArrayLike, ws_frac: float = 0.85) -> np.ndarray:
    """``|D_s^i|`` per trajectory: ``sum_{t=1..T} min(W_s, T - t) = m T - m (m + 1) / 2``, ``m = min(W_s, T - 1)``.

    Args:
        lengths: ``[N]`` each trajectory's ``T``.
        ws_frac: fraction of the length for ``W_s``.

    Returns:
        int64 ``[N]``.
    """
    T = _check_lengths(lengths)
    ws, _ = window_sizes(T, ws_frac)
    m = np.minimum(ws, T - 1)
    return m * T - m * (m + 1) // 2


def dataset_size(lengths: ArrayLike, ws_frac: float = 0.85) -> int:
    """``|D_s|``, the number of triplets Algorithm 1 produces.

    Args:
        lengths: ``[N]`` each trajectory's ``T``.
        ws_frac: fraction of the length for ``W_s``.

    Returns:
        The exact size (a Python int, no overflow).
    """
    return int(sum(int(c) for c in triplet_counts(lengths, ws_frac)))


def gcbc_counts(lengths: ArrayLike, ws_frac: float = 0.85) -> np.ndarray:
    """Elements of the GCBC dataset per trajectory (the same ``(t, w)`` set as D_s).

    Args:
        lengths: ``[N]`` each trajectory's ``T``.
        ws_frac: fraction of the length for ``W_s``.

    Returns:
        int64 ``[N]``.
    """
    return triplet_counts(lengths, ws_frac)


def gcbc_dataset_size(lengths: ArrayLike, ws_frac: float = 0.85) -> int:
    """Size of the GCBC dataset (equal to :func:`dataset_size`).

    Args:
        lengths: ``[N]`` each trajectory's ``T``.
        ws_frac: fraction of the length for ``W_s``.

    Returns:
        The exact size.
    """
    return dataset_size(lengths, ws_frac)


def bc_counts(lengths: ArrayLike) -> np.ndarray:
    """Pairs ``(p^t, p^{t+1})``, ``t = 0..T-1``, per trajectory: ``T``.

    Args:
        lengths: ``[N]`` each trajectory's ``T``.

    Returns:
        int64 ``[N]``.
    """
    return _check_lengths(lengths).copy()


def bc_dataset_size(lengths: ArrayLike) -> int:
    """Size of the plain BC dataset, ``sum_i T_i``.

    Args:
        lengths: ``[N]`` each trajectory's ``T``.

    Returns:
        The exact size.
    """
    return int(sum(int(c) for c in bc_counts(lengths)))


def method_dataset_size(method: str, lengths: ArrayLike, ws_frac: float = 0.85) -> int:
    """Dataset size for ``method`` in ``{"hgcil", "gcbc", "bc"}``.

    Args:
        method: which dataset.
        lengths: ``[N]`` each trajectory's ``T``.
        ws_frac: fraction of the length for ``W_s`` (unused by ``"bc"``).

    Returns:
        The exact size.
    """
    _check_method(method)
    return bc_dataset_size(lengths) if method == "bc" else dataset_size(lengths, ws_frac)


# ----------------------------------------------------------------------------- enumeration


def enumerate_triplets(poses: ArrayLike, lengths: ArrayLike, ws_frac: float = 0.85, wm_frac: float = 0.30) -> Triplets:
    """All of D_s in Algorithm-1 order (trajectory, then ``t``, then ``w``), for small data.

    Args:
        poses: ``[N, T_max + 1, D]`` padded trajectories.
        lengths: ``[N]`` each trajectory's ``T``.
        ws_frac: fraction of the length for ``W_s``.
        wm_frac: fraction of the length for ``W_m``.

    Returns:
        :class:`Triplets` of numpy arrays with ``|D_s|`` rows.
    """
    poses = np.asarray(poses)
    T = _check_lengths(lengths)
    _check_poses_shape(poses.shape, T)
    ws, wm = window_sizes(T, ws_frac, wm_frac)
    trajs, ts, wss = [], [], []
    for i in range(T.size):
        t, w = np.meshgrid(np.arange(1, T[i] + 1), np.arange(1, ws[i] + 1), indexing="ij")
        keep = (t + w <= T[i]).ravel()
        ts.append(t.ravel()[keep])
        wss.append(w.ravel()[keep])
        trajs.append(np.full(int(keep.sum()), i))
    traj = np.concatenate(trajs).astype(np.int32)
    t = np.concatenate(ts).astype(np.int32)
    w = np.concatenate(wss).astype(np.int32)
    lo = t + np.minimum(w, wm[traj]).astype(np.int32)
    return Triplets(p=poses[traj, t], p_l=poses[traj, lo], p_h=poses[traj, t + w], traj=traj, t=t, w=w)


# ----------------------------------------------------------------------------- index arithmetic


def _tri(k: jax.Array) -> jax.Array:
    """``k (k - 1) / 2`` in int32 without forming the (possibly overflowing) product ``k (k - 1)``."""
    return jnp.where(k % 2 == 0, (k // 2) * (k - 1), k * ((k - 1) // 2))


def rank_to_indices(rank: jax.Array, length: jax.Array, ws: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Map a rank within one trajectory's part of D_s to its ``(t, w)``, in Algorithm-1 order.

    With ``m = min(W_s, T - 1)``, rows ``t = 1..T - m`` hold ``m`` entries each (a block of
    ``(T - m) m``), then rows ``t = T - m + 1..T - 1`` hold ``m - 1, ..., 1`` (a triangle).
    The block is a division; the triangle is inverted counting from its end, where the row
    of width ``k`` starts at ``k (k - 1) / 2``: ``k`` from a float square root, corrected by
    one integer step each way (float32 is within one of the true row for ranks below
    ``2**31``). All arithmetic is int32 with no intermediate above ``|D_s^i|``.

    Args:
        rank: int ``[...]`` in ``[0, |D_s^i|)``.
        length: int ``[...]`` the trajectory's ``T`` (``>= 2`` where the rank is valid).
        ws: int ``[...]`` the trajectory's ``W_s``.

    Returns:
        ``(t, w)`` int32 with ``1 <= t``, ``1 <= w <= W_s``, ``t + w <= T``.
    """
    rank = jnp.asarray(rank, jnp.int32)
    length = jnp.asarray(length, jnp.int32)
    m = jnp.minimum(jnp.asarray(ws, jnp.int32), length - 1)
    m_safe = jnp.maximum(m, 1)
    full = (length - m) * m
    in_full = rank < full
    t_full = 1 + rank // m_safe
    w_full = 1 + rank % m_safe
    # Triangle, counted from its end: q = 0 is (t = T - 1, w = 1).
    q = jnp.maximum(_tri(m) - 1 - (rank - full), 0)
    k = jnp.floor((1.0 + jnp.sqrt(1.0 + 8.0 * q.astype(jnp.float32))) * 0.5).astype(jnp.int32)
    k = jnp.clip(k, 1, jnp.maximum(m - 1, 1))
    k = jnp.where(_tri(k) > q, k - 1, k)
    k = jnp.where((k + 1 <= jnp.maximum(m - 1, 1)) & (_tri(k + 1) <= q), k + 1, k)
    t_tri = length - k
    w_tri = k - (q - _tri(k))
    return jnp.where(in_full, t_full, t_tri), jnp.where(in_full, w_full, w_tri)


@dataclasses.dataclass(frozen=True)
class _Tables:
    """Per-trajectory constants a sampler closes over (all ``[N]``, int32)."""

    cum: np.ndarray  # inclusive cumulative count
    count: np.ndarray
    length: np.ndarray
    ws: np.ndarray
    wm: np.ndarray
    total: int


def _tables(lengths: np.ndarray, counts: np.ndarray, ws: np.ndarray, wm: np.ndarray, what: str) -> _Tables:
    total = int(sum(int(c) for c in counts))
    if total == 0:
        raise ValueError(f"the {what} dataset is empty (every trajectory has T = 1); nothing to sample")
    if total >= INT32_LIMIT:
        raise ValueError(
            f"the {what} dataset has {total} elements, at or above 2**31 = {INT32_LIMIT}; "
            "int32 index arithmetic would overflow: use fewer or shorter trajectories, or split them"
        )
    i32 = lambda a: np.asarray(a, dtype=np.int64).astype(np.int32)
    return _Tables(cum=i32(np.cumsum(counts)), count=i32(counts), length=i32(lengths), ws=i32(ws), wm=i32(wm),
                   total=total)


def _check_poses_shape(shape: tuple[int, ...], lengths: np.ndarray) -> None:
    if len(shape) != 3:
        raise ValueError(f"poses must be [N, T_max + 1, D], got shape {tuple(shape)}")
    if shape[0] != lengths.size:
        raise ValueError(f"poses hold {shape[0]} trajectories but lengths has {lengths.size}")
    if shape[1] < int(lengths.max()) + 1:
        raise ValueError(f"poses have {shape[1]} samples per trajectory, lengths need {int(lengths.max()) + 1}")


def _draw(key: jax.Array, tb: _Tables, batch_size: int) -> tuple[jax.Array, jax.Array]:
    """Uniform element of the dataset: its trajectory and its rank within the trajectory."""
    u = jax.random.randint(key, (batch_size,), 0, tb.total, dtype=jnp.int32)
    cum = jnp.asarray(tb.cum)
    # First trajectory whose inclusive count exceeds u (empty trajectories are never hit).
    traj = jnp.searchsorted(cum, u, side="right").astype(jnp.int32)
    rank = u - (cum[traj] - jnp.asarray(tb.count)[traj])
    return traj, rank


# ----------------------------------------------------------------------------- samplers


def _triplet_fn(lengths: ArrayLike, ws_frac: float, wm_frac: float) -> Callable[[jax.Array, jax.Array, int], Triplets]:
    T = _check_lengths(lengths)
    ws, wm = window_sizes(T, ws_frac, wm_frac)
    tb = _tables(T, triplet_counts(T, ws_frac), ws, wm, "hgcil (D_s)")

    def sample(key: jax.Array, poses: jax.Array, batch_size: int) -> Triplets:
        _check_poses_shape(poses.shape, T)
        traj, rank = _draw(key, tb, batch_size)
        t, w = rank_to_indices(rank, jnp.asarray(tb.length)[traj], jnp.asarray(tb.ws)[traj])
        lo = t + jnp.minimum(w, jnp.asarray(tb.wm)[traj])
        return Triplets(p=poses[traj, t], p_l=poses[traj, lo], p_h=poses[traj, t + w], traj=traj, t=t, w=w)

    return sample


def _gcbc_fn(lengths: ArrayLike, ws_frac: float) -> Callable[[jax.Array, jax.Array, int], GoalTransitions]:
    T = _check_lengths(lengths)
    ws, wm = window_sizes(T, ws_frac)
    tb = _tables(T, gcbc_counts(T, ws_frac), ws, wm, "gcbc")

    def sample(key: jax.Array, poses: jax.Array, batch_size: int) -> GoalTransitions:
        _check_poses_shape(poses.shape, T)
        traj, rank = _draw(key, tb, batch_size)
        t, w = rank_to_indices(rank, jnp.asarray(tb.length)[traj], jnp.asarray(tb.ws)[traj])
        return GoalTransitions(p=poses[traj, t], p_next=poses[traj, t + 1], p_goal=poses[traj, t + w],
                               traj=traj, t=t, w=w)

    return sample


def _bc_fn(lengths: ArrayLike) -> Callable[[jax.Array, jax.Array, int], Transitions]:
    T = _check_lengths(lengths)
    tb = _tables(T, bc_counts(T), T, T, "bc")

    def sample(key: jax.Array, poses: jax.Array, batch_size: int) -> Transitions:
        _check_poses_shape(poses.shape, T)
        traj, t = _draw(key, tb, batch_size)
        return Transitions(p=poses[traj, t], p_next=poses[traj, t + 1], traj=traj, t=t)

    return sample


def make_sampler(
    lengths: ArrayLike, ws_frac: float = 0.85, wm_frac: float = 0.30
) -> Callable[[jax.Array, jax.Array, int], Triplets]:
    """Jitted uniform sampler over D_s (Algorithm 1), without materialising it.

    Args:
        lengths: ``[N]`` each trajectory's ``T`` (concrete, e.g. from :func:`pad_trajectories`).
        ws_frac: fraction of the length for ``W_s``.
        wm_frac: fraction of the length for ``W_m``.

    Returns:
        ``sample(key, poses, batch_size) -> Triplets``: ``batch_size`` i.i.d. elements of D_s,
        each with probability ``1 / |D_s|``; ``poses [N, >= T_max + 1, D]``; ``batch_size``
        is static.

    Raises:
        ValueError: on invalid lengths or fractions, an empty D_s, or ``|D_s| >= 2**31``.
    """
    return jax.jit(_triplet_fn(lengths, ws_frac, wm_frac), static_argnames="batch_size")


def make_gcbc_sampler(
    lengths: ArrayLike, ws_frac: float = 0.85
) -> Callable[[jax.Array, jax.Array, int], GoalTransitions]:
    """Jitted uniform sampler over the GCBC dataset ``(p^t, p^{t+1}, p^{t+w})``.

    Args:
        lengths: ``[N]`` each trajectory's ``T``.
        ws_frac: fraction of the length for ``W_s``.

    Returns:
        ``sample(key, poses, batch_size) -> GoalTransitions``, each element with probability
        ``1 / |D_gcbc|``; ``batch_size`` is static.

    Raises:
        ValueError: on invalid lengths or fraction, an empty dataset, or a size ``>= 2**31``.
    """
    return jax.jit(_gcbc_fn(lengths, ws_frac), static_argnames="batch_size")


def make_bc_sampler(lengths: ArrayLike) -> Callable[[jax.Array, jax.Array, int], Transitions]:
    """Jitted uniform sampler over the plain BC pairs ``(p^t, p^{t+1})``, ``t = 0..T-1``.

    Args:
        lengths: ``[N]`` each trajectory's ``T``.

    Returns:
        ``sample(key, poses, batch_size) -> Transitions``, each pair with probability
        ``1 / sum_i T_i``; ``batch_size`` is static.

    Raises:
        ValueError: on invalid lengths or a size ``>= 2**31``.
    """
    return jax.jit(_bc_fn(lengths), static_argnames="batch_size")


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")


def make_method_sampler(
    method: str, lengths: ArrayLike, ws_frac: float = 0.85, wm_frac: float = 0.30
) -> Callable[[jax.Array, jax.Array, int], tuple[jax.Array, jax.Array]]:
    """Jitted ``(inputs, targets)`` sampler for one training method.

    * ``"hgcil"``: inputs ``concat(p, p_h)`` ``[B, 2D]``, target ``p_l`` ``[B, D]`` (D_s).
    * ``"gcbc"``: inputs ``concat(p, p_goal)`` ``[B, 2D]``, target ``p_next`` ``[B, D]``.
    * ``"bc"``: input ``p`` ``[B, D]``, target ``p_next`` ``[B, D]``.

    The same key gives the same draw as the method's own sampler.

    Args:
        method: one of ``"hgcil"``, ``"gcbc"``, ``"bc"``.
        lengths: ``[N]`` each trajectory's ``T``.
        ws_frac: fraction of the length for ``W_s`` (unused by ``"bc"``).
        wm_frac: fraction of the length for ``W_m`` (``"hgcil"`` only).

    Returns:
        ``sample(key, poses, batch_size) -> (inputs, targets)``; ``batch_size`` is static.

    Raises:
        ValueError: on an unknown method, or as the method's own sampler does.
    """
    _check_method(method)
    if method == "hgcil":
        fn = _triplet_fn(lengths, ws_frac, wm_frac)
        pick = lambda b: (jnp.concatenate([b.p, b.p_h], axis=-1), b.p_l)
    elif method == "gcbc":
        fn = _gcbc_fn(lengths, ws_frac)
        pick = lambda b: (jnp.concatenate([b.p, b.p_goal], axis=-1), b.p_next)
    else:
        fn = _bc_fn(lengths)
        pick = lambda b: (b.p, b.p_next)

    def sample(key: jax.Array, poses: jax.Array, batch_size: int) -> tuple[jax.Array, jax.Array]:
        return pick(fn(key, poses, batch_size))

    return jax.jit(sample, static_argnames="batch_size")
