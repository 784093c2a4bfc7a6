"""``env info``, ``env rollout``, ``bench env``, ``bench tick`` and ``bench plot``: the env and its speed."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

from hybrid_assembly.cli.common import ActionSpace, Assignments, env_overrides


@dataclasses.dataclass(frozen=True)
class EnvInfo:
    """Print the L-insertion model summary: joints, geoms, contact pairs, clearance, rates, spaces."""

    env: str = "l_insertion"
    """Registered env name."""
    action_space: ActionSpace = "P-14"
    """Action space of Table I."""
    clearance: float | None = None
    """Override the total clearance [m]."""
    friction: float | None = None
    """Override the part-fixture friction."""
    set: Assignments = ()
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
    action_space: ActionSpace = "P-14"
    """Action space of Table I."""
    clearance: float | None = None
    """Override the total clearance [m]."""
    friction: float | None = None
    """Override the part-fixture friction."""
    out: pathlib.Path = pathlib.Path("runs/rollout")
    """Folder for rollout.png and rollout.csv."""
    plot: bool = True
    """Write the plot of pose error and wrench against time."""
    set: Assignments = ()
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
    set: Assignments = ()
    """Env config overrides as FIELD=VALUE (e.g. scene.iterations=2)."""


@dataclasses.dataclass(frozen=True)
class BenchPlot:
    """Draw the env's speed and memory per env against batch size from a results file."""

    results: pathlib.Path = pathlib.Path("benchmarks/results.jsonl")
    """Results file written by bench env (JSON lines)."""
    out: pathlib.Path = pathlib.Path("docs/figures/env_scaling.png")
    """Figure to write."""


@dataclasses.dataclass(frozen=True)
class BenchTick:
    """Where a controller tick's time goes: the full tick, bare physics and each part removed in turn."""

    batch_sizes: tuple[int, ...] = (4096,)
    """Env batch sizes to profile."""
    steps: int = 4
    """Policy steps per timed call (25 ticks each)."""
    repeats: int = 3
    """Timed calls per variant (the best is kept)."""
    parts: tuple[str, ...] = ("measure", "controller", "ik_solve", "failsafe", "noise")
    """Parts to remove in turn (each costs one compilation; ``other`` is the rest of the tick)."""
    out: pathlib.Path | None = pathlib.Path("benchmarks/results.jsonl")
    """Results file (JSON lines); one row per part and batch is appended."""
    tag: str = ""
    """Free-form label stored with each row."""
    set: Assignments = ()
    """Env config overrides as FIELD=VALUE (e.g. ik_solver="cholesky")."""


def cmd_env_info(a: EnvInfo) -> int:
    from hybrid_assembly import envs
    from hybrid_assembly.sim import envtools

    env = envs.load(a.env, config_overrides=env_overrides(a.action_space, a.clearance, a.friction, a.set))
    print(envtools.model_summary(env))
    return 0


def cmd_env_rollout(a: EnvRollout) -> int:
    """Exit 1 when the scripted insertion does not seat (the straight line is expected to fail)."""
    import jax

    from hybrid_assembly import envs
    from hybrid_assembly.sim import envtools

    ov = env_overrides(a.action_space, a.clearance, a.friction, a.set)
    if not a.randomize_start:
        ov.setdefault("start_range", (0.0,) * 6)
    if not 0.0 <= a.s <= 1.0:
        raise ValueError(f"--s must be in [0, 1], got {a.s}")
    if not -1.0 <= a.pd <= 1.0:
        raise ValueError(f"--pd must be in [-1, 1], got {a.pd}")
    env = envs.load(a.env, config_overrides=ov)
    print(f"rolling out the {a.path!r} path ({'random' if a.randomize_start else 'nominal'} start, seed {a.seed}) "
          f"on {jax.devices()[0].platform} ...", flush=True)
    r = envtools.scripted_rollout(env, a.seed, a.path, s=a.s, pd=a.pd)
    print(f"success:          {r.succeeded}")
    print(f"time to insert:   {r.time_to_insert:.2f} s (simulated)" if r.succeeded else "time to insert:   -")
    print(f"episode ended at: step {r.end + 1} ({r.end_time_s:.2f} s), "
          f"{'force limit hit' if r.force_violation else 'no force violation'}")
    print(f"peak force:       {r.contact_peak_n:.2f} N contact force; {r.sensed_peak_n:.2f} N as sensed"
          f" (with {r.sensor_noise_n:g} N sensor noise), limit {r.force_limit_n:g} N")
    print(f"final pose error: {r.pos_error_mm:.2f} mm, theta {r.theta_deg:.2f} deg")
    print(f"wall-clock:       {r.wall_s:.1f} s (compilation included)")
    csv_path, _ = envtools.write_rollout(a.out, env, r.result, command=dataclasses.asdict(a))
    print(f"wrote {csv_path} and config.json")
    if a.plot:
        envtools.plot_rollout(a.out / "rollout.png", r.result, f"scripted {a.path} rollout (success: {r.succeeded})")
        print(f"wrote {a.out / 'rollout.png'}")
    return 0 if (r.succeeded or a.path == "straight") else 1


def cmd_bench_env(a: BenchEnv) -> int:
    from hybrid_assembly.sim import bench

    if any(b < 1 for b in a.batch_sizes) or a.steps < 1:
        raise ValueError("batch sizes and --steps must be >= 1")
    bench.run_env_benchmark(a.batch_sizes, a.steps, a.out, cpu_mujoco=a.cpu_mujoco, cpu_rollouts=a.cpu_rollouts,
                            cpu_steps=a.cpu_steps, overrides=env_overrides("P-14", None, None, a.set), physics=a.physics,
                            tag=a.tag)
    return 0


def cmd_bench_plot(a: BenchPlot) -> int:
    from hybrid_assembly.sim import bench

    series = bench.plot_scaling(a.results, a.out)
    for label, rs in series.items():
        print(f"  {label}: " + ", ".join(f"{r['batch']}: {r['value'] / 1e3:.1f}K" for r in rs))
    print(f"wrote {a.out} ({len(series)} series)")
    return 0


def cmd_bench_tick(a: BenchTick) -> int:
    from hybrid_assembly.sim import bench, tick_profile

    if any(b < 1 for b in a.batch_sizes) or a.steps < 1 or a.repeats < 1:
        raise ValueError("batch sizes, --steps and --repeats must be >= 1")
    unknown = sorted(set(a.parts) - set(tick_profile.PARTS))
    if unknown:
        raise ValueError(f"unknown --parts {unknown}; choose from {list(tick_profile.PARTS)}")
    bench.run_tick_profile(a.batch_sizes, a.steps, a.out, repeats=a.repeats,
                           overrides=env_overrides("P-14", None, None, a.set), tag=a.tag, parts=tuple(a.parts))
    return 0
