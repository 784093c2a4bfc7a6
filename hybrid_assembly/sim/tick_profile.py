"""Where a controller tick's time goes (``hybrid-assembly bench tick``).

One policy step of the L-insertion env is 25 controller ticks, each: measure (forward
kinematics reads, the 6x6 geometric Jacobian, the wrench moved into the task frame), the
parallel position/force law, one damped-least-squares IK step (a 6x6 solve), the fail-safe
(IK check, joint-speed limit, force limit), the F/T sensor noise draw, and ``mjx.step``. Then
once per policy step: the observation, the reward and the end-of-step measurement.

The parts are fused into one XLA program, so they cannot be timed one by one; this module
times the full tick and the same tick with **one part removed** at a time (replaced by a
stand-in of no cost that keeps the rest's data flow: the IK solve by ``J^T e``, the
fail-safe by pass-through, the measurement by the raw kinematics, the noise by none), and
reports each part's cost as the difference. The rows are the subtractive profile of the
issue's table; ``physics`` is bare ``mjx.step`` of the same model and ``per_step`` the policy
step's once-per-step work (observation, reward) over the 25 ticks.

Programs are compiled ahead of time and only execution is timed (best of ``repeats``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from unittest import mock

import jax
import jax.numpy as jnp
from mujoco import mjx

from hybrid_assembly.envs.insertion import Measurement
from hybrid_assembly.robot import action_spaces, controller, failsafe, ik

PARTS = ("measure", "controller", "ik_solve", "failsafe", "noise")
"""Parts of a tick that :func:`profile` removes one at a time."""


@contextlib.contextmanager
def without(env, part: str) -> Iterator[None]:
    """Trace ``env``'s tick with ``part`` replaced by a stand-in of (almost) no cost.

    The stand-ins keep shapes and the data flow to the physics, so XLA still computes
    everything else: ``ik_solve`` -> ``dq = J^T e`` (no 6x6 solve), ``failsafe`` -> pass the
    IK step through unchecked, ``controller`` -> the pose command is the target, ``measure``
    -> pose and twist from the part site without the Jacobian and the wrench frame maths,
    ``noise`` -> no sensor noise.
    """
    if part == "ik_solve":
        def dls(jac, err, damping, solver="lu"):
            return jac.T @ err, jnp.zeros((), err.dtype)
        with mock.patch.object(ik, "dls_step", dls):
            yield
    elif part == "failsafe":
        with mock.patch.object(failsafe, "check_ik", lambda q, r, jr, tol: jnp.ones((), bool)), \
             mock.patch.object(failsafe, "limit_joint_velocity", lambda q, qp, lim, dt: (q, jnp.zeros((), bool))), \
             mock.patch.object(failsafe, "force_exceeded", lambda w, fl, tl: jnp.zeros((), bool)):
            yield
    elif part == "controller":
        def law(cfg, gains, state, p_target, p, p_dot, f, f_goal, dt):
            return state.replace(p_cmd=p_target), jnp.zeros(6)
        with mock.patch.object(controller, "control_step", law):
            yield
    elif part == "measure":
        def cheap(kin, raw_wrench, calib, noise=None):
            pos, mat = kin.site_xpos[env._part_site], kin.site_xmat[env._part_site]
            p = jnp.concatenate([pos, mat[0]])
            wrench = jnp.asarray(raw_wrench) - calib.zero
            if noise is not None:
                wrench = wrench + noise
            jac = jnp.zeros((6, kin.qvel.shape[0]), pos.dtype).at[:, :6].set(jnp.eye(6, dtype=pos.dtype) * 1e-3)
            return Measurement(p=p, p_dot=jnp.zeros(6), wrench=wrench, jac=jac, pos=pos, mat=mat)
        with mock.patch.object(env, "measure", cheap):
            yield
    elif part == "noise":
        with mock.patch.object(env, "_noise", lambda key: None):
            yield
    elif part == "none":
        yield
    else:
        raise ValueError(f"unknown part {part!r}; choose one of {PARTS}")


def _timed(fn: Callable, state, repeats: int) -> tuple[float, float, dict]:
    t0 = time.perf_counter()
    compiled = jax.jit(fn, donate_argnums=0).lower(state).compile()
    compile_s = time.perf_counter() - t0
    mem = memory_of(compiled)
    state = compiled(state)
    jax.block_until_ready(state)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        state = compiled(state)
        jax.block_until_ready(state)
        best = min(best, time.perf_counter() - t0)
    return best, compile_s, mem


def memory_of(compiled) -> dict:
    """Bytes of a compiled program's arguments, outputs and temporaries (XLA's own count;
    empty where the backend gives none)."""
    try:
        m = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - not every backend implements it
        return {}
    if m is None:
        return {}
    return {k: int(getattr(m, k + "_size_in_bytes", 0)) for k in ("argument", "output", "temp", "generated_code")}


def _ticks_program(env, steps: int, per_step: bool) -> Callable:
    """``steps`` policy steps of the batch at a fixed mid-range action: the env's own
    ``step`` (``per_step``) or only its tick scan (control tick + ``mjx.step``, 25 per step)."""
    cfg = env.config
    action = jnp.zeros(env.action_size)

    def one_step(s):
        if per_step:
            return env.step(s, action)
        ps = s.pipeline_state
        gains = action_spaces.action_to_gains(env.action_space, cfg.gains, action)
        rng, k_ticks = jax.random.split(ps.rng)
        d, ts, _, _ = env.run_ticks(ps, gains, k_ticks)
        return s.replace(pipeline_state=ps.replace(data=d, tick=ts, rng=rng))

    def run(state):
        return jax.lax.fori_loop(0, steps, lambda _, s: jax.vmap(one_step)(s), state)

    return run


def _physics_program(env, steps: int) -> Callable:
    sys = env.sys

    def run(state):
        d = state.pipeline_state.data
        d = jax.lax.fori_loop(0, steps * env.config.n_substeps,
                              lambda _, d: jax.vmap(lambda x: mjx.step(sys, x))(d), d)
        return state.replace(pipeline_state=state.pipeline_state.replace(data=d))

    return run


def profile(env, batch: int, steps: int = 4, repeats: int = 3, parts=PARTS, log=print) -> list[dict]:
    """The subtractive per-tick profile of ``env`` at ``batch`` envs.

    Returns rows ``{"part", "us_per_tick" (per env-tick), "share", "variant_ticks_per_s"}``:
    ``full_step`` (the env's step), ``ticks`` (its 25-tick scan alone), ``physics`` (bare
    ``mjx.step``), ``per_step`` (full_step - ticks), one row per removed part (ticks - ticks
    without it), and ``other`` (ticks - physics - the parts: what the stand-ins could not
    remove, e.g. reading the sensor and setting ``ctrl``).
    """
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    reset = jax.jit(jax.vmap(env.reset))
    n_ticks = batch * steps * env.config.n_substeps

    def run(fn, name):
        state = reset(keys)
        t, c, mem = _timed(fn, state, repeats)
        log(f"  {name:<22} {n_ticks / t:>14,.0f} ticks/s  ({1e6 * t / n_ticks:8.3f} us per env-tick, "
            f"compile {c:.1f} s)")
        return t, mem

    t_full, mem = run(_ticks_program(env, steps, per_step=True), "full env step")
    t_ticks, _ = run(_ticks_program(env, steps, per_step=False), "ticks only")
    t_phys, _ = run(_physics_program(env, steps), "bare mjx.step")
    removed = {}
    for part in parts:
        with without(env, part):
            removed[part], _ = run(_ticks_program(env, steps, per_step=False), f"ticks without {part}")

    def us(t):
        return 1e6 * t / n_ticks

    rows = [{"part": "full_step", "us_per_tick": us(t_full)},
            {"part": "physics", "us_per_tick": us(t_phys)},
            {"part": "per_step", "us_per_tick": us(t_full - t_ticks)}]
    for part in parts:
        rows.append({"part": part, "us_per_tick": us(t_ticks - removed[part])})
    rows.append({"part": "other", "us_per_tick": us(t_ticks - t_phys - sum(t_ticks - removed[p] for p in parts))})
    for r in rows:
        r["share"] = r["us_per_tick"] / us(t_full)
        r["batch"] = batch
    rows[0]["memory_bytes"] = mem
    rows[0]["policy_steps_per_s"] = batch * steps / t_full
    return rows


def table(rows: list[dict]) -> str:
    """The profile as a Markdown table (one batch)."""
    lines = ["| part | us per env-tick | share of the full step |", "|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['part']} | {r['us_per_tick']:.3f} | {100 * r['share']:.0f} % |")
    return "\n".join(lines)
