"""Trajectory-level probes: does HGCIL's tracking target, not the force behaviour, limit a task?

HGCIL (the paper's Algorithm 1 skill) sets a sub-goal every n policy steps and the controller
tracks it directly: the target jumps to a point up to W_m of a demonstration ahead, and near the
goal the skill may extrapolate past it. The task's scripted path instead moves its target at the
demonstrations' speeds and stops at the goal. This probe keeps HGCIL's sub-goals (same skill,
same schedule) and changes only how the tracking target follows them, policy-free:

- ``--speeds V...`` [mm/s]: the target moves toward the held sub-goal at most V (rotation at
  most 0.1 rad/s), starting from the start pose; 0 leaves it as HGCIL sets it (a jump);
- ``--clip``: each sub-goal is clipped, per axis, to the box between the measured pose and the
  goal (never past the goal);

under a constant action (a name of ``experiment baselines``' tables) and, with ``--twist G``,
its :class:`~hybrid_assembly.experiments.baselines.ForceTwist` rule. One vmapped program, the
trainer's held-out episodes and cells for ``--seed``:

    python -m hybrid_assembly.experiments.target_probe --task hdmi --preset paper --starts 64 \\
      --skill runs/hdmi_robust_scratch/skill --speeds 0 3 10 20 --twist 0 0.02 [--clip]

Prints one row per (speed, twist) and writes ``target_probe.json`` to ``--out``. A diagnostic,
not a framework: the probe sets the clip itself (``--clip``), so it runs with the trajectory
level's own ``subgoal_clip`` off, whatever the task's default (HDMI's is on: the clip became
part of the trajectory level, :func:`hybrid_assembly.imitation.guidance.clip_to_goal`). Measured
results: ``docs/tasks.md`` (HDMI: the problem questioned).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import pathlib
import time

import jax
import jax.numpy as jnp

from hybrid_assembly import envs
from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.experiments import baselines
from hybrid_assembly.imitation import guidance
from hybrid_assembly.learning import train
from hybrid_assembly.sim import rollout

ROT_SPEED = 0.1
"""Largest rotation rate of a rate-limited target [rad/s] (the action space's full twist)."""


def follow(target: jax.Array, subgoal: jax.Array, p: jax.Array, max_step: jax.Array, clip) -> jax.Array:
    """The next tracking target: ``target`` moved toward ``subgoal`` by at most ``max_step`` per
    axis (``inf``: straight to it); with ``clip`` the sub-goal is first clipped, per axis, to
    the box between the pose ``p`` and the goal (0). Shapes ``[..., 6]``."""
    sg = jnp.where(clip, guidance.clip_to_goal(subgoal, p, jnp.zeros_like(p)), subgoal)
    return target + jnp.clip(sg - target, -max_step, max_step)


def run(cfg: train.TrainConfig, starts: int, action: str, speeds, twists, clip: bool, log=print) -> list[dict]:
    """One row per (speed [m/s], twist gain): success with its interval, trips, time, peak force."""
    known = baselines.CONSTANTS
    if action not in known:
        raise ValueError(f"unknown action {action!r}; choose one of {sorted(known)}")
    if cfg.framework != "hgcil":
        raise ValueError(f"the probe changes how HGCIL's sub-goals are tracked; framework is {cfg.framework!r}")
    cfg = dataclasses.replace(cfg, subgoal_clip=False)  # the probe's --clip decides, not the task default
    pol, ref = train.trajectory_level(cfg, None, log=log)
    genv = train.build_env(cfg, pol, ref)
    env = genv.unwrapped
    a = baselines.constant_action(env.action_space, *known[action])
    keys = train.eval_keys(cfg.seed, starts)
    v_step = jax.vmap(env.step)
    measured = jax.vmap(lambda s: env_lib.measure_state(env, s).p)

    def subgoal(step, p, held):
        return guidance.next_target("hgcil", pol, None, cfg.subgoal_every, genv.lead, step, p, held)

    def one(speed, gain):
        st0 = jax.vmap(genv.reset)(keys)
        first = st0.pipeline_state.target  # HGCIL's first sub-goal
        jump = speed <= 0
        lim = jnp.where(jump, jnp.inf, jnp.concatenate([jnp.full(3, speed), jnp.full(3, ROT_SPEED)]) * env.dt)
        # The held sub-goal rides in the state's info; the tracking target starts at the start pose
        # unless it jumps (HGCIL's own: the first sub-goal).
        st0 = env_lib.set_target(st0, jnp.where(jump, first, measured(st0)))
        st0 = st0.replace(info={**st0.info, "subgoal": first})

        def step(st, i):
            p = measured(st)
            held = jax.vmap(subgoal)(st.pipeline_state.step, p, st.info["subgoal"])
            tgt = follow(st.pipeline_state.target, held, p, lim, clip)
            nxt = v_step(env_lib.set_target(st, tgt), baselines.force_twist(a, st.obs, gain, 0.007, cfg.env))
            return nxt.replace(info={**nxt.info, "subgoal": held})

        return rollout.summarize(rollout.rollout(step, st0, cfg.env.episode_length)[0], env.dt)

    grid = list(itertools.product(speeds, twists))
    t0 = time.perf_counter()
    out = jax.device_get(jax.jit(jax.vmap(one))(jnp.asarray([v for v, _ in grid], jnp.float32),
                                                  jnp.asarray([g for _, g in grid], jnp.float32)))
    log(f"{len(grid)} probes x {starts} episodes in {time.perf_counter() - t0:.0f} s")
    rows = []
    for i, (v, g) in enumerate(grid):
        row = {"action": action, "speed_mm_s": v * 1e3, "twist_gain": g, "clip": clip, "starts": starts,
               **{k: float(val[i]) for k, val in out.items()}}
        rows.append(row)
        how = "jumps to the sub-goal (HGCIL)" if v <= 0 else f"follows at {v * 1e3:g} mm/s"
        log(f"  target {how:30s} twist {g:g}/N{' clipped' if clip else ''}: seated "
            f"{baselines.format_success(row)}  tripped {row['force_violation']:.0%}  "
            f"time {row['time_to_insert']:.1f} s  peak {row['peak_force']:.1f} N")
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="hdmi", choices=sorted(envs.TASKS))
    p.add_argument("--preset", default="paper", choices=sorted(train.PRESETS))
    p.add_argument("--starts", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--skill", default=None, help="a trained HGCIL skill folder (default: train one)")
    p.add_argument("--action", default=baselines.PER_AXIS_TWIST_ON,
                   choices=sorted(baselines.CONSTANTS))
    p.add_argument("--speeds", type=float, nargs="+", default=[0.0, 10.0],
                   help="target speeds toward the sub-goal [mm/s]; 0: the target jumps to it, as HGCIL's does")
    p.add_argument("--twist", type=float, nargs="+", default=[0.0], help="ForceTwist gains [a_p per N] (0: none)")
    p.add_argument("--clip", action="store_true", help="clip each sub-goal to the box between the pose and the goal")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/target_probe"))
    a = p.parse_args(argv)
    if a.starts < 1:
        p.error("--starts must be >= 1")
    if any(v < 0 for v in a.speeds) or any(g < 0 for g in a.twist):
        p.error("--speeds and --twist take numbers >= 0")
    over = {"seed": a.seed, **({"skill_path": a.skill} if a.skill else {})}
    cfg = train.make_config(a.preset, over, task=a.task, uncertainty="robust")
    try:
        rows = run(cfg, a.starts, a.action, [v * 1e-3 for v in a.speeds], a.twist, a.clip)
    except ValueError as e:
        p.error(str(e))
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "target_probe.json").write_text(json.dumps(rows, indent=1))
    print(f"wrote {a.out}/target_probe.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
