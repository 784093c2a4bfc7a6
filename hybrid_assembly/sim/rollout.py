"""Roll episodes out to their end: the one loop that evaluation, the policy-free baselines, the
experiments, skill evaluation, the scripted rollouts and ``deploy eval`` share.

:func:`rollout` steps one env state or a batch in lockstep until every episode is done
(seated, fail-safe, non-finite, or a caller's own criterion) or ``max_steps`` have passed:
a ``lax.while_loop`` that exits early, or with ``record`` a ``lax.scan`` that logs every
step. Finished episodes are frozen, so each one's statistics stop where it ended.
:func:`run_episodes` is its batched form with an action function. Pure ``jnp``: it can be
jitted and vmapped (over seeds, over action sets).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class EpisodeStats:
    """Per-episode results, leading axes = the batch; accumulated step by step by :func:`rollout`."""

    ret: jax.Array
    """Undiscounted return."""
    success: jax.Array
    """Seated within tolerance (bool)."""
    force_violation: jax.Array
    """Ended by the force fail-safe (bool)."""
    steps: jax.Array
    """Policy steps until the episode ended."""
    peak_force: jax.Array
    """Largest contact force of any tick [N]."""
    ik_fail: jax.Array
    """Ticks whose IK solution the fail-safe refused."""
    jvel_limited: jax.Array
    """Ticks whose joint step the fail-safe slowed down."""
    final_state: object = None
    """The env state(s) where each episode ended (set when the rollout returns)."""

    @classmethod
    def zero(cls, shape) -> EpisodeStats:
        f, b = jnp.zeros(shape), jnp.zeros(shape, bool)
        return cls(ret=f, success=b, force_violation=b, steps=f, peak_force=f, ik_fail=f, jvel_limited=f)

    def add(self, nxt, live) -> EpisodeStats:
        """This step's ``nxt`` state counted for the episodes still ``live``."""
        m = nxt.metrics
        return self.replace(ret=self.ret + jnp.where(live, nxt.reward, 0.0),
                            success=self.success | (live & (m["success"] > 0)),
                            force_violation=self.force_violation | (live & (m["force_violation"] > 0)),
                            steps=self.steps + live,
                            peak_force=jnp.maximum(self.peak_force, jnp.where(live, m["peak_force"], 0.0)),
                            ik_fail=self.ik_fail + jnp.where(live, m["ik_fail"], 0.0),
                            jvel_limited=self.jvel_limited + jnp.where(live, m["jvel_limited"], 0.0))


def where_done(done: jax.Array, a, b):
    """``a`` where ``done`` (per leading-axis entry), else ``b``, for whole state pytrees."""
    return jax.tree.map(lambda x, y: jnp.where(done.reshape(done.shape + (1,) * (x.ndim - done.ndim)), x, y), a, b)


def rollout(step: Callable, state, max_steps: int, done_fn: Callable | None = None,
            record: Callable | None = None) -> tuple[EpisodeStats, Any]:
    """Step ``state`` (one env's or a batch's Brax ``State``) until every episode is done.

    The one "roll out until done" loop of the package: training's evaluation, the policy-free
    baselines, skill evaluation (:mod:`hybrid_assembly.imitation.hierarchy`), the scripted rollouts
    (:mod:`hybrid_assembly.sim.scripted`) and the MJX side of ``deploy eval`` run it.

    Args:
      step: ``step(state, i) -> next_state`` for policy step ``i`` (the env's, or a vmapped
        one's, step with the caller's action and target choice).
      state: the start state(s).
      max_steps: largest number of policy steps.
      done_fn: ``done_fn(next_state) -> bool`` per episode (default ``next_state.done > 0``);
        e.g. the skill evaluation also ends a trial at score C > 0.9.
      record: ``record(next_state, done, i) -> pytree`` logged at every step (``done``: ended at
        or before this step). Without it the loop is a ``lax.while_loop`` that stops once all
        episodes are done; with it, a ``lax.scan`` of ``max_steps`` returning the stacked
        log ``[max_steps, ...]``.

    Finished episodes are frozen (no auto-reset), so each one's statistics and log stop where
    it ended. Returns ``(EpisodeStats, log or None)``.
    """
    done_fn = done_fn or (lambda s: s.done > 0)

    def advance(carry, i):
        state, done, stats = carry
        nxt = where_done(done, state, step(state, i))
        return nxt, done | done_fn(nxt), stats.add(nxt, ~done)

    init = (state, jnp.zeros(state.done.shape, bool), EpisodeStats.zero(state.done.shape))
    if record is None:
        def cond(c):
            return (c[3] < max_steps) & ~jnp.all(c[1])

        def body(c):
            return (*advance(c[:3], c[3]), c[3] + 1)

        final, _, stats, _ = jax.lax.while_loop(cond, body, (*init, jnp.zeros((), jnp.int32)))
        log = None
    else:
        def scan_body(carry, i):
            carry = advance(carry, i)
            return carry, record(carry[0], carry[1], i)

        (final, _, stats), log = jax.lax.scan(scan_body, init, jnp.arange(max_steps))
    return stats.replace(final_state=final), log


def run_episodes(v_step: Callable, act: Callable, state, max_steps: int) -> EpisodeStats:
    """:func:`rollout` of a batch with an action function: ``v_step(state, act(state))``.

    Args:
      v_step: the env's step, vmapped over the batch.
      act: ``act(state) -> actions [B, A]`` (a policy on ``state.obs``, a constant, ...).
      state: batched Brax ``State`` (from the env's vmapped reset).
      max_steps: Largest number of policy steps.
    """
    return rollout(lambda s, i: v_step(s, act(s)), state, max_steps)[0]


Z95 = 1.959964
"""The normal quantile of a two-sided 95 % interval."""


def wilson_interval(k, n, z: float = Z95):
    """``(lo, hi)``: Wilson's score interval for ``k`` successes in ``n`` trials (95 % by
    default); sound at 0 and n, where the normal approximation collapses to a point."""
    n = jnp.maximum(jnp.asarray(n, jnp.float32), 1.0)
    p = jnp.asarray(k, jnp.float32) / n
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z * jnp.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
    # Clipped: at k = 0 and k = n float32 rounding puts the bound a hair outside [0, 1].
    return jnp.clip(centre - half, 0.0, 1.0), jnp.clip(centre + half, 0.0, 1.0)


def _mean_ci(x, mask, z: float = Z95):
    """Mean of ``x`` over ``mask`` and the half-width of its 95 % interval (normal
    approximation, sample std); NaN where ``mask`` holds fewer than one / two entries."""
    k = jnp.sum(mask)
    mean = jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(k, 1)
    var = jnp.sum(jnp.where(mask, (x - mean) ** 2, 0.0)) / jnp.maximum(k - 1, 1)
    return jnp.where(k > 0, mean, jnp.nan), jnp.where(k > 1, z * jnp.sqrt(var / jnp.maximum(k, 1)), jnp.nan)


def summarize(stats: EpisodeStats, policy_dt: float) -> dict[str, jax.Array]:
    """Batch means: return, success rate with its 95 % interval (Wilson: ``success_lo``,
    ``success_hi``), time to insert (seated episodes) [s] and peak force [N] with the
    half-widths of their 95 % intervals (``*_ci``), the largest peak, fail-safe rates and
    counts, episode length."""
    succ, peak = stats.success, stats.peak_force
    t_ins, t_ci = _mean_ci(stats.steps * policy_dt, succ)
    peak_mean, peak_ci = _mean_ci(peak, jnp.ones_like(succ))
    lo, hi = wilson_interval(jnp.sum(succ), succ.size)
    return {"return": jnp.mean(stats.ret), "success": jnp.mean(succ), "success_lo": lo, "success_hi": hi,
            "time_to_insert": t_ins, "time_to_insert_ci": t_ci, "peak_force": peak_mean, "peak_force_ci": peak_ci,
            "max_peak_force": jnp.max(peak), "force_violation": jnp.mean(stats.force_violation),
            "ik_fail": jnp.mean(stats.ik_fail), "jvel_limited": jnp.mean(stats.jvel_limited),
            "episode_steps": jnp.mean(stats.steps)}
