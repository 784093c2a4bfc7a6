"""The ``hybrid-assembly`` command line.

Commands (``hybrid-assembly GROUP COMMAND --help`` for the flags of each)::

    hybrid-assembly env info       model summary: joints, geoms, contact pairs, clearance, rates, spaces
    hybrid-assembly env rollout    scripted insertion rollout: success, time, peak force, plot + CSV
    hybrid-assembly bench env      steps/sec of the MJX env against batch size, and CPU MuJoCo
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys
import time
from typing import Literal

import tyro

from hybrid_assembly import _xla

_xla.apply()


def _overrides(action_space, clearance, friction, extra: tuple[str, ...]) -> dict:
    out = {"action_space": action_space}
    if clearance is not None:
        out["scene.clearance"] = clearance
    if friction is not None:
        out["scene.friction"] = friction
    for item in extra:
        if "=" not in item:
            raise SystemExit(f"error: --set expects FIELD=VALUE (JSON value), got {item!r}")
        k, v = item.split("=", 1)
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


@dataclasses.dataclass(frozen=True)
class EnvInfo:
    """Print the L-insertion model summary: joints, geoms, contact pairs, clearance, rates, spaces."""

    env: str = "l_insertion"
    """Registered env name."""
    action_space: Literal["P-9", "P-14", "P-19", "P-24"] = "P-14"
    """Action space of Table I."""
    clearance: float | None = None
    """Override the total clearance [m]."""
    friction: float | None = None
    """Override the part-fixture friction."""
    set: tuple[str, ...] = ()
    """More overrides as FIELD=VALUE (e.g. scene.iterations=2)."""


@dataclasses.dataclass(frozen=True)
class EnvRollout:
    """Roll out a scripted insertion with the env's controller; print success, time and peak force."""

    env: str = "l_insertion"
    """Registered env name."""
    path: Literal["insertion", "straight"] = "insertion"
    """'insertion': the x-z-theta path through the fixture; 'straight': a line to the goal (fails)."""
    seed: int = 0
    """Reset key."""
    randomize_start: bool = False
    """Sample the start pose from the paper's distribution instead of the nominal start."""
    s: float = 1.0
    """Selection value on every axis (1 = pure position control, 0 = pure force control)."""
    pd: float = 1.0
    """PD gain exponent in [-1, 1] (K_p^p = base * range^pd)."""
    action_space: Literal["P-9", "P-14", "P-19", "P-24"] = "P-14"
    """Action space of Table I."""
    clearance: float | None = None
    """Override the total clearance [m]."""
    friction: float | None = None
    """Override the part-fixture friction."""
    out: pathlib.Path = pathlib.Path("runs/rollout")
    """Folder for rollout.png and rollout.csv."""
    plot: bool = True
    """Write the plot of pose error and wrench against time."""
    set: tuple[str, ...] = ()
    """More overrides as FIELD=VALUE."""


@dataclasses.dataclass(frozen=True)
class BenchEnv:
    """Policy steps/s of the MJX env against batch size, and native CPU MuJoCo on all cores."""

    batch_sizes: tuple[int, ...] = (256, 1024, 4096, 16384)
    """Env batch sizes to time."""
    steps: int = 20
    """Policy steps per timed call (25 controller ticks each)."""
    cpu_mujoco: bool = True
    """Also time native MuJoCo (mujoco.rollout, all cores) on the same scene."""
    cpu_rollouts: int = 256
    """Rollouts for the CPU MuJoCo figure."""
    cpu_steps: int = 500
    """Physics steps per CPU rollout."""
    physics: bool = True
    """Also time bare mjx.step at each batch size."""
    out: pathlib.Path | None = pathlib.Path("benchmarks/results.jsonl")
    """Results file (JSON lines); the rows are appended."""
    tag: str = ""
    """Free-form label stored with each row."""
    set: tuple[str, ...] = ()
    """Env config overrides as FIELD=VALUE (e.g. scene.iterations=2)."""


def cmd_env_info(a: EnvInfo) -> int:
    import envs
    from hybrid_assembly import envtools

    env = envs.load(a.env, config_overrides=_overrides(a.action_space, a.clearance, a.friction, a.set))
    print(envtools.model_summary(env))
    return 0


def cmd_env_rollout(a: EnvRollout) -> int:
    import jax
    import numpy as np

    import envs
    from hybrid_assembly import envtools, scripted

    ov = _overrides(a.action_space, a.clearance, a.friction, a.set)
    if not a.randomize_start:
        ov.setdefault("start_range", (0.0,) * 6)
    if not 0.0 <= a.s <= 1.0:
        raise SystemExit(f"error: --s must be in [0, 1], got {a.s}")
    if not -1.0 <= a.pd <= 1.0:
        raise SystemExit(f"error: --pd must be in [-1, 1], got {a.pd}")
    env = envs.load(a.env, config_overrides=ov)
    print(f"rolling out the {a.path!r} path ({'random' if a.randomize_start else 'nominal'} start, seed {a.seed}) "
          f"on {jax.devices()[0].platform} ...", flush=True)
    t0 = time.perf_counter()
    res = scripted.run(env, jax.random.PRNGKey(a.seed), kind=a.path, s=a.s, pd=a.pd)
    wall = time.perf_counter() - t0
    end = res.episode_end
    pos_err = np.linalg.norm(res.pose[end, :3]) * 1e3
    print(f"success:          {res.succeeded}")
    print(f"time to insert:   {res.time_to_insert:.2f} s (simulated)" if res.succeeded else "time to insert:   -")
    print(f"episode ended at: step {end + 1} ({res.time[end]:.2f} s), "
          f"{'force limit hit' if res.force_violation.any() else 'no force violation'}")
    contact_peak = np.linalg.norm(res.wrench[:end + 1, :3], axis=1).max()
    noise = env.config.ft_noise_std[0]
    print(f"peak force:       {contact_peak:.2f} N contact force; {res.peak_force[:end + 1].max():.2f} N as sensed"
          f" (with {noise:g} N sensor noise), limit {env.config.failsafe.force_limit:g} N")
    print(f"final pose error: {pos_err:.2f} mm, theta {np.rad2deg(res.pose[end, 4]):.2f} deg")
    print(f"wall-clock:       {wall:.1f} s (compilation included)")
    a.out.mkdir(parents=True, exist_ok=True)
    envtools.write_rollout_csv(a.out / "rollout.csv", res)
    print(f"wrote {a.out / 'rollout.csv'}")
    if a.plot:
        envtools.plot_rollout(a.out / "rollout.png", res, f"scripted {a.path} rollout (success: {res.succeeded})")
        print(f"wrote {a.out / 'rollout.png'}")
    return 0 if (res.succeeded or a.path == "straight") else 1


def cmd_bench_env(a: BenchEnv) -> int:
    from hybrid_assembly import bench

    if any(b < 1 for b in a.batch_sizes) or a.steps < 1:
        raise SystemExit("error: batch sizes and --steps must be >= 1")
    ov = _overrides("P-14", None, None, a.set)
    bench.run_env_benchmark(a.batch_sizes, a.steps, a.out, cpu_mujoco=a.cpu_mujoco, cpu_rollouts=a.cpu_rollouts,
                            cpu_steps=a.cpu_steps, overrides=ov, physics=a.physics, tag=a.tag)
    return 0


COMMANDS = {
    ("env", "info"): (EnvInfo, cmd_env_info),
    ("env", "rollout"): (EnvRollout, cmd_env_rollout),
    ("bench", "env"): (BenchEnv, cmd_bench_env),
}


def _usage() -> str:
    rows = [f"  hybrid-assembly {g + ' ' + c:<12} {cls.__doc__.splitlines()[0]}" for (g, c), (cls, _) in COMMANDS.items()]
    return "usage: hybrid-assembly GROUP COMMAND [--help] [FLAGS]\n\ncommands:\n" + "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 2 or argv[0] in ("-h", "--help") or (argv[0], argv[1]) not in COMMANDS:
        if argv and argv[0] not in ("-h", "--help"):
            known = sorted({g for g, _ in COMMANDS})
            if argv[0] not in known:
                print(f"error: unknown command group {argv[0]!r} (known: {', '.join(known)})\n", file=sys.stderr)
            elif len(argv) >= 2:
                print(f"error: unknown command {' '.join(argv[:2])!r}\n", file=sys.stderr)
        print(_usage(), file=sys.stderr if argv and argv[0] not in ("-h", "--help") else sys.stdout)
        return 0 if (not argv or argv[0] in ("-h", "--help")) else 2
    cls, fn = COMMANDS[(argv[0], argv[1])]
    args = tyro.cli(cls, args=argv[2:], prog=f"hybrid-assembly {argv[0]} {argv[1]}")
    try:
        return fn(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
