"""Roll a batch of episodes out to their end: the evaluation loop that training, the policy-free
baselines and the experiments share.

:func:`run_episodes` steps a batch of Brax-``Env`` states in lockstep with an action function
until every episode is done (seated, fail-safe, non-finite) or ``max_steps`` have passed, in
one ``lax.while_loop``; finished episodes are frozen, so each one's statistics stop where it
ended. It is pure ``jnp`` and can be jitted and vmapped (over seeds, over action sets).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class EpisodeStats:
    """Per-episode results, leading axis = episode."""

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
    final_state: object
    """The batched env state where each episode ended."""


def where_done(done: jax.Array, a, b):
    """``a`` where ``done`` (per leading-axis entry), else ``b``, for whole state pytrees."""
    return jax.tree.map(lambda x, y: jnp.where(done.reshape(done.shape + (1,) * (x.ndim - done.ndim)), x, y), a, b)


def run_episodes(v_step: Callable, act: Callable, state, max_steps: int) -> EpisodeStats:
    """Step the batched ``state`` with ``v_step(state, act(state))`` until all are done.

    Args:
      v_step: the env's step, vmapped over the batch.
      act: ``act(state) -> actions [B, A]`` (a policy on ``state.obs``, a constant, ...).
      state: batched Brax ``State`` (from the env's vmapped reset).
      max_steps: Largest number of policy steps.
    """
    b = state.done.shape[0]
    zeros_f, zeros_b = jnp.zeros(b), jnp.zeros(b, bool)

    def cond(c):
        return (c[-1] < max_steps) & ~jnp.all(c[1])

    def body(c):
        state, done, ret, succ, fv, steps, peak, n_ik, n_v, i = c
        nxt = v_step(state, act(state))
        m = nxt.metrics
        live = ~done
        ret = ret + jnp.where(live, nxt.reward, 0.0)
        succ = succ | (live & (m["success"] > 0))
        fv = fv | (live & (m["force_violation"] > 0))
        steps = steps + live
        peak = jnp.maximum(peak, jnp.where(live, m["peak_force"], 0.0))
        n_ik = n_ik + jnp.where(live, m["ik_fail"], 0.0)
        n_v = n_v + jnp.where(live, m["jvel_limited"], 0.0)
        nxt = where_done(done, state, nxt)
        done = done | (nxt.done > 0)
        return nxt, done, ret, succ, fv, steps, peak, n_ik, n_v, i + 1

    c = (state, zeros_b, zeros_f, zeros_b, zeros_b, zeros_f, zeros_f, zeros_f, zeros_f, jnp.zeros((), jnp.int32))
    final, _, ret, succ, fv, steps, peak, n_ik, n_v, _ = jax.lax.while_loop(cond, body, c)
    return EpisodeStats(ret=ret, success=succ, force_violation=fv, steps=steps, peak_force=peak, ik_fail=n_ik,
                        jvel_limited=n_v, final_state=final)


def summarize(stats: EpisodeStats, policy_dt: float) -> dict[str, jax.Array]:
    """Batch means: return, success rate, time to insert (seated episodes) [s], peak force
    (mean and max), fail-safe rates and counts, episode length."""
    succ, peak = stats.success, stats.peak_force
    t_ins = jnp.sum(jnp.where(succ, stats.steps, 0.0)) / jnp.maximum(jnp.sum(succ), 1) * policy_dt
    return {"return": jnp.mean(stats.ret), "success": jnp.mean(succ),
            "time_to_insert": jnp.where(jnp.any(succ), t_ins, jnp.nan), "peak_force": jnp.mean(peak),
            "max_peak_force": jnp.max(peak), "force_violation": jnp.mean(stats.force_violation),
            "ik_fail": jnp.mean(stats.ik_fail), "jvel_limited": jnp.mean(stats.jvel_limited),
            "episode_steps": jnp.mean(stats.steps)}
