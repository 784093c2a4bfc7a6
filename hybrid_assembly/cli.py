"""The ``hybrid-assembly`` command line.

Commands (``hybrid-assembly GROUP COMMAND --help`` for the flags of each)::

    hybrid-assembly env info       model summary: joints, geoms, contact pairs, clearance, rates, spaces
    hybrid-assembly env rollout    scripted insertion rollout: success, time, peak force, plot + CSV
    hybrid-assembly bench env      steps/sec of the MJX env against batch size, and CPU MuJoCo
    hybrid-assembly bench tick     where a controller tick's time goes (the subtractive per-part profile)
    hybrid-assembly bench train    our SAC vs Brax SAC on the guided env: steps/s, updates/s, time to 90 %
    hybrid-assembly demos generate human-like demonstrations executed in MJX -> NPZ/CSV
    hybrid-assembly demos validate check demonstration files (names file, row and problem)
    hybrid-assembly demos plot     x, z, theta of a demonstration set against time (Fig. 6b style)
    hybrid-assembly skill train    train a skill policy (hgcil, gcbc or bc) on demonstrations
    hybrid-assembly skill eval     run a skill policy hierarchically from the paper's start poses
    hybrid-assembly train          SAC under a trajectory framework (combined learning); --resume DIR
    hybrid-assembly export         a run's checkpoint -> policy bundle for deployment
    hybrid-assembly sweep          a grid of training runs from a JSON file, resumable, one results table
    hybrid-assembly deploy run     replay a bundle on the UR3e (CPU MuJoCo or ur-rtde): logs, summary, Fig. 8
    hybrid-assembly deploy eval    sim-to-sim: the same starts in MJX and the CPU wrapper, one table
    hybrid-assembly deploy stress  bundles under conditions harder than training (table of success, time, force)
    hybrid-assembly deploy plot    Fig. 8 from saved episode logs, side by side
    hybrid-assembly experiment result1   Result 1: P-9/14/19/24, CL vs vanilla RL, learning curves
    hybrid-assembly experiment result2   Result 2: HGCIL/GCBC/BC/recorded + SAC, learning curves
    hybrid-assembly experiment result3   the paper's Result 3: HGCIL vs GCBC vs BC, tables and figures
    hybrid-assembly experiment baselines policy-free baselines: constant actions under each framework
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys
import time
from typing import Annotated, Literal

import tyro

from hybrid_assembly import _xla

_xla.apply()


Assignments = Annotated[tuple[tuple[str, ...], ...], tyro.conf.UseAppendAction]

from hybrid_assembly import envs  # noqa: E402  (the registered tasks' names)
from hybrid_assembly.imitation.guidance import FRAMEWORKS  # noqa: E402  (the frameworks table's names)
from hybrid_assembly.imitation.relabel import METHODS  # noqa: E402

Framework = Literal[FRAMEWORKS]  # type: ignore[valid-type]
Task = Literal[tuple(envs.names())]  # type: ignore[valid-type]
SkillMethod = Literal[METHODS]  # type: ignore[valid-type]
"""``--set`` takes FIELD=VALUE pairs and may be repeated: ``--set a=1 b=2 --set c=3``."""


def _assignments(groups) -> dict:
    """The ``--set`` groups as ``{field: JSON value}`` (every pair given, in order)."""
    from hybrid_assembly import configs

    return configs.parse_assignments([item for group in groups for item in group])


def _overrides(action_space, clearance, friction, extra) -> dict:
    out = {"action_space": action_space}
    if clearance is not None:
        out["scene.clearance"] = clearance
    if friction is not None:
        out["scene.friction"] = friction
    out.update(_assignments(extra))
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

    env = envs.load(a.env, config_overrides=_overrides(a.action_space, a.clearance, a.friction, a.set))
    print(envtools.model_summary(env))
    return 0


def cmd_env_rollout(a: EnvRollout) -> int:
    import jax
    import numpy as np

    from hybrid_assembly import envs
    from hybrid_assembly.sim import envtools, scripted

    ov = _overrides(a.action_space, a.clearance, a.friction, a.set)
    if not a.randomize_start:
        ov.setdefault("start_range", (0.0,) * 6)
    if not 0.0 <= a.s <= 1.0:
        raise ValueError(f"--s must be in [0, 1], got {a.s}")
    if not -1.0 <= a.pd <= 1.0:
        raise ValueError(f"--pd must be in [-1, 1], got {a.pd}")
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
    envtools.write_config(a.out / "config.json", env.config, command=dataclasses.asdict(a))
    print(f"wrote {a.out / 'rollout.csv'} and config.json")
    if a.plot:
        envtools.plot_rollout(a.out / "rollout.png", res, f"scripted {a.path} rollout (success: {res.succeeded})")
        print(f"wrote {a.out / 'rollout.png'}")
    return 0 if (res.succeeded or a.path == "straight") else 1


def cmd_bench_env(a: BenchEnv) -> int:
    from hybrid_assembly.sim import bench

    if any(b < 1 for b in a.batch_sizes) or a.steps < 1:
        raise ValueError("batch sizes and --steps must be >= 1")
    ov = _overrides("P-14", None, None, a.set)
    bench.run_env_benchmark(a.batch_sizes, a.steps, a.out, cpu_mujoco=a.cpu_mujoco, cpu_rollouts=a.cpu_rollouts,
                            cpu_steps=a.cpu_steps, overrides=ov, physics=a.physics, tag=a.tag)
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
    bench.run_tick_profile(a.batch_sizes, a.steps, a.out, repeats=a.repeats, overrides=_overrides("P-14", None, None, a.set),
                           tag=a.tag, parts=tuple(a.parts))
    return 0


from hybrid_assembly.paths import ASSETS_DIR  # noqa: E402


@dataclasses.dataclass(frozen=True)
class DemosGenerate:
    """Generate human-like demonstrations of a task, executed physically in MJX."""

    task: Task = "l_insertion"
    """Registered task (env) to demonstrate."""
    seed: int = 0
    """Seed (the same seed gives the same demonstrations)."""
    out: pathlib.Path = pathlib.Path("runs/demos")
    """Output folder."""
    n: int = 10
    """Number of demonstrations."""
    n_validation: int = 2
    """How many of them (the last ones) form the validation split."""
    source: Literal["bilateral", "ar_marker"] = "bilateral"
    """bilateral: poses every 4 ms; ar_marker: every 10 ms with marker noise."""
    format: Literal["npz", "csv"] = "npz"
    """File format (both documented in hybrid_assembly/imitation/demos_io.py)."""
    plot: bool = True
    """Also write demos.png (x, z, theta against time)."""


@dataclasses.dataclass(frozen=True)
class DemosValidate:
    """Check demonstration files; exits non-zero naming the file, row and problem."""

    paths: tuple[str, ...] = (str(ASSETS_DIR / "demos"),)
    """Files or folders to check."""


@dataclasses.dataclass(frozen=True)
class DemosPlot:
    """Plot x, z and theta against time for a set of demonstrations."""

    path: pathlib.Path = ASSETS_DIR / "demos"
    """Folder (or file) of demonstrations."""
    out: pathlib.Path = pathlib.Path("runs/demos.png")
    """PNG to write."""


@dataclasses.dataclass(frozen=True)
class SkillTrain:
    """Train a skill policy (HGCIL, GCBC-relabeling or BC) on demonstrations."""

    method: SkillMethod = "hgcil"
    """hgcil: (p, p_h) -> sub-goal; gcbc: (p, goal) -> next pose; bc: p -> next pose."""
    task: Task = "l_insertion"
    """Task whose shipped demonstrations are the default."""
    demos: pathlib.Path | None = None
    """Folder of demonstrations (default: the task's shipped set); 'split: validation' files are held out."""
    steps: int = 10_000
    """Gradient steps (batch 256)."""
    out: pathlib.Path | None = None
    """Output folder (default runs/skill/METHOD)."""
    seed: int = 0
    """Seed."""


@dataclasses.dataclass(frozen=True)
class SkillEval:
    """Run a trained skill policy hierarchically from the paper's start-pose distribution."""

    policy: pathlib.Path = pathlib.Path("runs/skill/hgcil")
    """Folder written by 'skill train'."""
    task: Task = "l_insertion"
    """Task (registered env) to run the trials in."""
    demos: pathlib.Path | None = None
    """Demonstrations (default: the task's shipped set): the trials start around the first training demo's start."""
    trials: int = 20
    """Trials (start poses +-10 mm x, z, +-6 deg theta)."""
    collisions: bool = False
    """Part-fixture contacts (the paper's score test runs without)."""
    seed: int = 0
    """Seed of the start poses."""
    out: pathlib.Path | None = None
    """Where to write eval.csv and eval.png (default: the policy folder)."""


@dataclasses.dataclass(frozen=True)
class ExperimentResult3:
    """The paper's Result 3: HGCIL vs GCBC-relabeling vs BC, collisions off and on."""

    out: pathlib.Path = pathlib.Path("runs/result3")
    """Output folder for the tables and figures."""
    trials: int = 20
    """Trials per group."""
    skill_steps: int = 10_000
    """Gradient steps per skill policy."""
    skill_dir: pathlib.Path | None = None
    """Folder with trained policies in hgcil/, gcbc/, bc/ (skips training)."""
    drop_dwells: bool = False
    """Train GCBC and BC with the demonstrations' dwells dropped (a dwelling sample's next pose is itself)."""
    demos: pathlib.Path = ASSETS_DIR / "demos"
    """Folder of demonstrations."""
    seed: int = 0
    """Seed."""


@dataclasses.dataclass(frozen=True)
class ExperimentBaselines:
    """Policy-free baselines: constant P-14 actions under each trajectory framework, no learning."""

    out: pathlib.Path = pathlib.Path("runs/baselines")
    """Output folder (baselines.csv, baselines.md, baselines.png, config.json)."""
    starts: int = 64
    """Episodes: start poses and cells from the run's distribution (the trainer's evaluation episodes for --seed)."""
    uncertainty: Literal["robust", "nominal"] = "robust"
    """Cells to run on: the task's 'robust' distribution (training's default) or the 'nominal' cell."""
    frameworks: tuple[Framework, ...] = ("hgcil", "vanilla", "recorded")
    """Trajectory frameworks to roll the constant actions out under."""
    oracle: bool = True
    """Also run the scripted path laid in the fixture's true frame (is the distribution feasible?)."""
    preset: Literal["tiny", "cpu", "paper", "gpu"] = "cpu"
    """Training preset whose env and skill settings are used."""
    task: Task = "l_insertion"
    """Task (registered env) to run the baselines on."""
    seed: int = 0
    """Seed (start poses, skill training)."""
    skill: pathlib.Path | None = None
    """A trained HGCIL skill folder (default: train one as `train` does)."""
    set: Assignments = ()
    """Any TrainConfig field as FIELD=VALUE (e.g. env.scene.collisions=false env.scene.clearance=0.0008)."""


def cmd_experiment_baselines(a: ExperimentBaselines) -> int:
    from hybrid_assembly.experiments import baselines
    from hybrid_assembly.learning import train

    ov = {"seed": a.seed, **_assignments(a.set)}
    cfg = train.make_config(a.preset, ov, task=a.task, uncertainty=a.uncertainty)
    if a.starts < 1:
        raise ValueError(f"--starts must be >= 1, got {a.starts}")
    baselines.main(a.out, cfg, a.frameworks, a.starts, skills={"hgcil": str(a.skill)} if a.skill else None,
                   oracle=a.oracle)
    return 0


@dataclasses.dataclass(frozen=True)
class Train:
    """Train the motion/force policy with SAC under a trajectory framework (combined learning)."""

    out: pathlib.Path = pathlib.Path("runs/train")
    """Run folder (config.json, checkpoints/, metrics.csv, tb/, curves.png, bundle/)."""
    resume: pathlib.Path | None = None
    """Continue the run in this folder from its latest checkpoint (pass no other flags)."""
    preset: Literal["tiny", "cpu", "paper", "gpu"] = "cpu"
    """Starting configuration: 'tiny' (smoke test), 'cpu' (16 envs, 12K steps, minutes), 'paper' (16 envs, 100K steps: the paper's budget) or 'gpu' (1024 envs)."""
    task: Task = "l_insertion"
    """Task (registered env) whose env config, demonstrations and skill the run starts from."""
    uncertainty: Literal["robust", "nominal"] = "robust"
    """Cells the run trains and evaluates on: 'robust' (the task's real-cell uncertainty, drawn per
    episode: fixture pose belief, F/T offset, clearance, friction, grasp, servos;
    docs/uncertainty.md) or 'nominal' (everything known exactly)."""
    framework: Framework | None = None
    """Trajectory framework (default hgcil); vanilla = SAC tracking p_h with no trajectory learning."""
    action_space: Literal["P-9", "P-14", "P-19", "P-24"] | None = None
    """Action space of Table I (default P-14)."""
    num_envs: int | None = None
    """Envs per seed."""
    num_seeds: int | None = None
    """Seeds trained together (vmap)."""
    seed: int | None = None
    """First seed."""
    total_steps: int | None = None
    """Env steps per seed."""
    skill: pathlib.Path | None = None
    """A trained skill policy folder (default: train one at the start of the run)."""
    export: bool = True
    """Write RUN/bundle (the deployable policy) when the run completes."""
    set: Assignments = ()
    """Any TrainConfig field as FIELD=VALUE (e.g. sac.actor_lr=1e-3 env.scene.clearance=0.0005)."""
    wandb: bool = False
    """Also log to Weights & Biases (needs the [wandb] extra); TensorBoard files are always written."""
    wandb_project: str = "hybrid-assembly"
    """W&B project."""
    wandb_mode: Literal["offline", "online"] = "offline"
    """offline: written under RUN/wandb with no network or account (upload later with 'wandb sync'); online: streamed."""


@dataclasses.dataclass(frozen=True)
class Export:
    """Export a training run's policy (by default its final one) as a policy bundle for deployment."""

    run: tyro.conf.Positional[pathlib.Path]
    """Run folder written by 'train'."""
    out: pathlib.Path | None = None
    """Bundle folder (default RUN/bundle)."""
    seed: int | None = None
    """Which vmapped seed (default: the best evaluation at the chosen epoch)."""
    epoch: str = "last"
    """Which policy: 'last' (the final one), an epoch number (0: the initial policy), or 'best'
    (the best evaluation of the snapshots on disk: a selection on the evaluation's episodes, not a
    held-out figure)."""


@dataclasses.dataclass(frozen=True)
class CheckpointShow:
    """List a run checkpoint's arrays by tree-path name, shape and dtype (statistics with --values), without the trainer."""

    run: tyro.conf.Positional[pathlib.Path]
    """Run folder written by 'train'."""
    epoch: int | None = None
    """Which checkpoint (default: the latest on disk)."""
    prefix: str = ""
    """Only the leaves whose name starts with this (e.g. sac.actor_params, obs_stats)."""
    values: bool = False
    """Also load the selected arrays and print their mean, std, min and max."""


@dataclasses.dataclass(frozen=True)
class Sweep:
    """Run (or continue) a grid of training runs from a JSON sweep file; one results table at the end."""

    config: tyro.conf.Positional[pathlib.Path]
    """Sweep file: {"out": ..., "base": {FIELD: VALUE}, "grid": {FIELD: [VALUES]}} (see docs)."""
    out: pathlib.Path | None = None
    """Sweep folder (default: the file's "out", else runs/sweep)."""
    only: tuple[str, ...] = ()
    """Run only the programs whose folder names contain one of these (e.g. framework=gcbc)."""
    jobs: int = 1
    """Programs at once, each in its own process on the same device (a GPU at small batches)."""
    table: bool = True
    """Write the results table at the end (--no-table: what the parallel children do)."""


@dataclasses.dataclass(frozen=True)
class ExperimentCompare:
    """Learning curves of runs side by side (e.g. a task from scratch and from the L policy)."""

    runs: tuple[pathlib.Path, ...]
    """Run folders (hybrid-assembly train --out)."""
    labels: tuple[str, ...] = ()
    """One label per run (default: the folder names)."""
    out: pathlib.Path = pathlib.Path("runs/compare")
    """Folder for curves.png, curves.csv and final.csv."""
    title: str = "runs compared"
    """Figure title."""


def cmd_experiment_compare(a: ExperimentCompare) -> int:
    from hybrid_assembly.experiments import learning_curves

    if a.labels and len(a.labels) != len(a.runs):
        raise ValueError(f"{len(a.labels)} labels for {len(a.runs)} runs")
    for r in a.runs:
        if not (r / "metrics.csv").exists():
            raise ValueError(f"{r} holds no run (no metrics.csv)")
    labels = a.labels or tuple(r.name for r in a.runs)
    out = learning_curves.compare_runs(a.out, list(zip(labels, a.runs)), title=a.title)
    print((out / "final.csv").read_text().rstrip())
    print(f"wrote {out / 'curves.png'}, curves.csv and final.csv")
    return 0


@dataclasses.dataclass(frozen=True)
class ExperimentCurves:
    """The paper's Result 1 or 2: SAC learning curves (Fig. 4) over action spaces or frameworks."""

    out: pathlib.Path = pathlib.Path("runs/curves")
    """Output folder."""
    seeds: int = 3
    """Seeds per variant."""
    total_steps: int = 100_000
    """Env steps per seed (the paper: 100K)."""
    preset: Literal["tiny", "cpu", "paper", "gpu"] = "cpu"
    """Training preset of every variant."""
    set: Assignments = ()
    """More TrainConfig overrides as FIELD=VALUE."""
    spec: pathlib.Path | None = None
    """A sweep file for this result instead of --preset/--set/--seeds/--total-steps (e.g.
    experiments/result1_paper_gpu.json); its grid must vary what the result compares."""
    only: tuple[str, ...] = ()
    """Run only the variants whose folder names contain one of these (e.g. framework=gcbc)."""
    jobs: int = 1
    """Variants at once, each in its own process on the same device."""
    train: bool = True
    """Run the variants (--no-train: only draw and tabulate what --out holds, e.g. after a
    time limit cut the runs)."""


@dataclasses.dataclass(frozen=True)
class ExperimentResult1(ExperimentCurves):
    """Result 1: P-9, P-14, P-19, P-24, each with CL (HGCIL+SAC) and vanilla RL; curves vs steps and wall-clock."""

    out: pathlib.Path = pathlib.Path("runs/result1")
    """Output folder."""


@dataclasses.dataclass(frozen=True)
class ExperimentResult2(ExperimentCurves):
    """Result 2: HGCIL, GCBC-relabeling, BC and recorded trajectory, each with SAC on P-14; learning curves."""

    out: pathlib.Path = pathlib.Path("runs/result2")
    """Output folder."""


@dataclasses.dataclass(frozen=True)
class BenchTrain:
    """Our SAC vs Brax's SAC trainer on the same guided env: env steps/s, updates/s, wall-clock to 90 % success."""

    preset: Literal["tiny", "cpu", "paper", "gpu"] = "gpu"
    """Training preset both trainers use."""
    budget_s: float = 240.0
    """Wall-clock budget of our trainer [s]; Brax's gets the env steps ours reached."""
    brax: bool = True
    """Also run brax.training.agents.sac.train."""
    out: pathlib.Path | None = pathlib.Path("benchmarks/results.jsonl")
    """Results file (JSON lines); rows are appended."""
    tag: str = ""
    """Free-form label stored with each row."""
    run_dir: pathlib.Path | None = None
    """Keep our trainer's run here (checkpoints, metrics; exportable) instead of a temporary folder."""
    set: Assignments = ()
    """TrainConfig overrides as FIELD=VALUE."""


def cmd_bench_train(a: BenchTrain) -> int:
    from hybrid_assembly.learning import bench_train, train

    cfg = train.make_config(a.preset, _assignments(a.set))
    bench_train.run(cfg, a.budget_s, a.out, brax=a.brax, tag=a.tag, run_dir=a.run_dir)
    return 0


@dataclasses.dataclass(frozen=True)
class DeployRun:
    """Replay an exported bundle on the UR3e (native MuJoCo on the CPU, or ur-rtde) at 500 Hz / 20 Hz."""

    bundle: pathlib.Path = ASSETS_DIR / "bundles" / "hgcil_sac_p14"
    """Bundle folder (hybrid-assembly export); default: the shipped bundle (trained by the paper preset on the CPU)."""
    episodes: int = 1
    """Episodes, each from a start pose of the paper's distribution."""
    seed: int = 0
    """Seed of the start poses."""
    robot: Literal["mujoco", "ur-rtde"] = "mujoco"
    """Simulated UR3e (native MuJoCo) or the real arm through ur-rtde (never run on hardware yet)."""
    host: str = "192.168.1.10"
    """Robot IP for ur-rtde."""
    max_steps: int | None = None
    """Policy steps per episode (default: the bundle's episode length)."""
    video: pathlib.Path | None = None
    """Write the first episode as a video (.gif, or .mp4 with the [video] extra); simulated robot only."""
    compare: pathlib.Path | None = None
    """A second bundle (e.g. the initial policy) run from the same start for the Fig. 8 side-by-side."""
    task: Task | None = None
    """The task of the cell to deploy on (default: the bundle's); a bundle of another task is refused."""
    fixture: pathlib.Path | None = None
    """The fixture's measured pose in the robot base frame, a JSON file {"position": [x, y, z], "quaternion": [w, x, y, z]}
    (or "rpy": [r, p, y]); default: the model's, as in training."""
    out: pathlib.Path | None = None
    """Folder for episode_*.npz logs, summary.json and fig8.png (default runs/deploy/NAME, NAME the
    bundle's folder, or its run's folder for RUN/bundle)."""
    set: Assignments = ()
    """The deployed cell's env config as FIELD=VALUE (e.g. scene.clearance=0.0008, start_range=[...]):
    the world differs from the one trained on; the policy is unchanged."""


@dataclasses.dataclass(frozen=True)
class DeployStress:
    """Bundles under conditions harder than training: wider starts, tighter clearance, a shifted fixture, a drifting sensor, a faulty sensor link."""

    bundles: tuple[pathlib.Path, ...] = (ASSETS_DIR / "bundles" / "hgcil_sac_p14",)
    """Bundle folders, each run under every condition (label: the folder's name)."""
    episodes: int = 8
    """Episodes per bundle and condition (the same start poses for every bundle)."""
    conditions: tuple[str, ...] = ()
    """Conditions to run (default all: nominal, wide_starts, tight_clearance, shifted_fixture, biased_sensor, faulty_link)."""
    seed: int = 0
    """Seed of the start poses."""
    max_steps: int | None = None
    """Policy steps per episode (default: the bundle's episode length)."""
    out: pathlib.Path = pathlib.Path("runs/deploy_stress")
    """Folder for stress.md, stress.csv and the episode logs and reports."""


@dataclasses.dataclass(frozen=True)
class DeployEval:
    """Sim-to-sim check: the same start poses in the MJX env and the CPU wrapper, one table."""

    bundle: pathlib.Path = ASSETS_DIR / "bundles" / "hgcil_sac_p14"
    """Bundle folder."""
    episodes: int = 10
    """Episodes (start poses)."""
    seed: int = 0
    """Seed of the start poses."""
    out: pathlib.Path = pathlib.Path("runs/deploy_eval")
    """Folder for sim_to_sim.csv and summary.json."""
    set: Assignments = ()
    """The evaluated cell's env config as FIELD=VALUE (both the MJX env and the CPU wrapper)."""


@dataclasses.dataclass(frozen=True)
class DeployPlot:
    """Fig. 8 (p_e, f, tau, K_p^p, K_p^f against time) from saved episode logs, side by side."""

    logs: tuple[pathlib.Path, ...]
    """One or more episode_*.npz files written by 'deploy run'."""
    labels: tuple[str, ...] = ()
    """Column titles (default: the file names)."""
    out: pathlib.Path = pathlib.Path("runs/deploy/fig8.png")
    """Figure path."""


def cmd_deploy_run(a: DeployRun) -> int:
    from hybrid_assembly.deployment import bundle, deploy, robots

    if a.video is not None and a.robot != "mujoco":
        raise ValueError("--video needs the simulated robot")
    if a.episodes < 1 or (a.max_steps is not None and a.max_steps < 1):
        raise ValueError("--episodes and --max-steps must be >= 1")
    try:
        b = bundle.load(a.bundle).with_world(_assignments(a.set))
        fixture = robots.FixtureCalibration.load(a.fixture) if a.fixture is not None else None
        robot = robots.URRtdeRobot(a.host) if a.robot == "ur-rtde" else None
        task = a.task or b.env_config.task  # --compare must be a policy of the same task
        dep = deploy.Deployer(b, robot, deploy.DeployConfig(fixture=fixture, task=task))
        compare = deploy.Deployer(bundle.load(a.compare), config=dep.config) if a.compare is not None else None
    except RuntimeError as e:  # ur-rtde missing or the robot unreachable: a setup error, before any motion
        raise ValueError(str(e)) from None
    name = a.bundle.resolve().name if a.bundle.resolve().name != "bundle" else a.bundle.resolve().parent.name
    out = a.out or pathlib.Path("runs/deploy") / name
    print(f"deploying {a.bundle} ({b.framework} + SAC, {b.env_config.action_space}) on {a.robot}: {a.episodes} episode(s)")
    try:
        summary = deploy.run_episodes(dep, deploy.sample_start_poses(b.world_config, a.episodes, a.seed), out,
                                      max_steps=a.max_steps, video=a.video, compare=compare,
                                      meta={"bundle": str(a.bundle), "robot": a.robot,
                                            "fixture": dataclasses.asdict(fixture) if fixture else None})
    except KeyboardInterrupt:
        print(f"interrupted: the robot was stopped and closed; logs so far in {out}", file=sys.stderr)
        return 130
    except (RuntimeError, ValueError, OSError) as e:
        print(f"error: {e} (the robot was stopped and closed; logs so far in {out})", file=sys.stderr)
        return 1
    print(f"success {summary['success_rate']:.0%}; wrote {out}/episode_*.npz, summary.json and fig8.png")
    return 0


def cmd_deploy_stress(a: DeployStress) -> int:
    from hybrid_assembly.deployment import bundle, stress

    known = {c.name: c for c in stress.CONDITIONS}
    unknown = [c for c in a.conditions if c not in known]
    if unknown:
        raise ValueError(f"unknown condition(s) {unknown}; choose from {list(known)}")
    if a.episodes < 1:
        raise ValueError("--episodes must be >= 1")
    labels = [p.resolve().name if p.resolve().name != "bundle" else p.resolve().parent.name for p in a.bundles]
    if len(set(labels)) != len(labels):
        raise ValueError(f"bundles need distinct folder names, got {labels}")
    bundles = {lab: bundle.load(p) for lab, p in zip(labels, a.bundles)}
    conds = tuple(known[c] for c in a.conditions) or stress.CONDITIONS
    table = stress.run(bundles, a.episodes, a.out, conditions=conds, seed=a.seed, max_steps=a.max_steps)
    print(stress.markdown(table))
    print(f"wrote {a.out / 'stress.md'}, {a.out / 'stress.csv'} and the episode logs under {a.out}")
    return 0


def cmd_deploy_eval(a: DeployEval) -> int:
    import csv

    from hybrid_assembly.deployment import bundle, deploy

    if a.episodes < 1:
        raise ValueError("--episodes must be >= 1")
    b = bundle.load(a.bundle).with_world(_assignments(a.set))
    rows, summary = deploy.sim_to_sim(b, a.episodes, a.seed)
    a.out.mkdir(parents=True, exist_ok=True)
    with open(a.out / "sim_to_sim.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader(); w.writerows(rows)
    (a.out / "summary.json").write_text(json.dumps({"bundle": str(a.bundle), **summary}, indent=1))
    fmt = lambda v, spec: "-" if v is None else format(v, spec)
    print("\n| simulator | success | time to insert [s] | peak force, mean / max [N] |\n|---|---|---|---|")
    for name, key in (("MJX (training)", "mjx"), ("MuJoCo CPU (deploy wrapper)", "cpu_mujoco")):
        r = summary[key]
        print(f"| {name} | {r['success_rate']:.0%} | {fmt(r['time_to_insert_s'], '.2f')} | "
              f"{fmt(r['peak_force_n'], '.1f')} / {fmt(r['max_peak_force_n'], '.1f')} |")
    print(f"\nwrote {a.out / 'sim_to_sim.csv'} and summary.json ({a.episodes} episodes, same start poses)")
    return 0


def cmd_deploy_plot(a: DeployPlot) -> int:
    from hybrid_assembly.deployment import reports

    labels = list(a.labels) or [p.stem for p in a.logs]
    if len(labels) != len(a.logs):
        raise ValueError("give one label per log")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    reports.plot_policy(a.out, [(lab, reports.EpisodeLog.load(p)) for lab, p in zip(labels, a.logs)])
    print(f"wrote {a.out}")
    return 0


def _train_overrides(a: Train) -> dict:

    ov = {}
    for flag, path in (("framework", "framework"), ("action_space", "env.action_space"), ("num_envs", "num_envs"),
                       ("num_seeds", "num_seeds"), ("seed", "seed"), ("total_steps", "total_steps")):
        if getattr(a, flag) is not None:
            ov[path] = getattr(a, flag)
    if a.skill is not None:
        ov["skill_path"] = str(a.skill)
    ov.update(_assignments(a.set))
    return ov


def cmd_train(a: Train) -> int:
    from hybrid_assembly.deployment import bundle
    from hybrid_assembly.learning import loggers, runs, train

    wb = loggers.WandbSettings(project=a.wandb_project, mode=a.wandb_mode) if a.wandb else None
    if a.resume is not None:
        if (_train_overrides(a) or a.preset != "cpu" or a.out != pathlib.Path("runs/train")
                or a.task != "l_insertion" or a.uncertainty != "robust"):
            raise ValueError("--resume continues a run with its own config.json; pass no other flags "
                             "(but --wandb)")
        res = runs.resume(a.resume, wandb=wb)
    else:
        cfg = train.make_config(a.preset, _train_overrides(a), task=a.task, uncertainty=a.uncertainty)
        init = None
        if cfg.init_policy is not None:  # another task's policy is accepted here, as an initialisation
            try:
                init = bundle.load(cfg.init_policy).policy
            except (bundle.BundleError, FileNotFoundError) as e:
                raise runs.RunError(f"init_policy: {e}") from None
        res = runs.start(cfg, a.out, command=dataclasses.asdict(a) | {"argv": sys.argv}, wandb=wb, init_policy=init)
    if res.finished and a.export:
        bundle.export_run(res.run_dir)
    return 0


def cmd_export(a: Export) -> int:
    from hybrid_assembly.deployment import bundle

    bundle.export_run(a.run, a.out, a.seed, epoch=a.epoch)
    return 0


def cmd_checkpoint_show(a: CheckpointShow) -> int:
    import numpy as np

    from hybrid_assembly.learning import runs

    epoch, shapes = runs.checkpoint_metadata(a.run, a.epoch)
    shapes = {n: v for n, v in shapes.items() if n.startswith(a.prefix)}
    if not shapes:
        raise ValueError(f"no stored array of {a.run} epoch {epoch} is named {a.prefix}...")
    arrays = runs.load_checkpoint_arrays(a.run, epoch, a.prefix)[1] if a.values else {}
    print(f"{a.run} epoch {epoch} (of {runs.checkpoint_epochs(a.run)}): {len(shapes)} arrays, "
          f"{sum(int(np.prod(s)) * np.dtype(d).itemsize for s, d in shapes.values()) / 2**20:.1f} MiB")
    width = max(len(n) for n in shapes)
    for n, (shape, dtype) in shapes.items():
        line = f"  {n:<{width}}  {str(shape):<18} {dtype}"
        if n in arrays and arrays[n].size and np.issubdtype(arrays[n].dtype, np.floating):
            x = arrays[n]
            line += f"  mean {x.mean():+.4g} std {x.std():.4g} min {x.min():+.4g} max {x.max():+.4g}"
        print(line)
    return 0


def cmd_sweep(a: Sweep) -> int:
    from hybrid_assembly.learning import sweep

    sweep.run(a.config, a.out, only=a.only, jobs=a.jobs, table=a.table)
    return 0


def _curves(which: str, a: ExperimentCurves) -> int:
    from hybrid_assembly.experiments import learning_curves
    from hybrid_assembly.learning import train

    base = {**train.PRESETS[a.preset], **_assignments(a.set)}
    cfg = learning_curves.CurvesConfig(out=a.out, seeds=a.seeds,
                                       total_steps=a.total_steps, base=tuple(base.items()))
    learning_curves.run(which, cfg, spec_path=a.spec, only=a.only, jobs=a.jobs, train=a.train)
    return 0


def cmd_experiment_result1(a: ExperimentCurves) -> int:
    return _curves("result1", a)


def cmd_experiment_result2(a: ExperimentCurves) -> int:
    return _curves("result2", a)


def cmd_demos_generate(a: DemosGenerate) -> int:
    from hybrid_assembly.imitation import demos, demos_io

    if a.n < 1 or not 0 <= a.n_validation < a.n:
        raise ValueError("need n >= 1 and 0 <= n-validation < n")
    cfg = demos.DemoGenConfig(n_demos=a.n, n_validation=a.n_validation, source=a.source)
    print(f"generating {a.n} {a.source} demonstrations of {a.task} (seed {a.seed}) ...", flush=True)
    ds = demos.generate(a.seed, cfg, task=a.task)
    paths = demos.save(ds, a.out, a.format)
    print(f"wrote {len(paths)} files to {a.out}")
    if a.plot:
        demos_io.plot_demos(ds, a.out / "demos.png", f"{a.n} generated {a.task} demonstrations (seed {a.seed})")
        print(f"wrote {a.out / 'demos.png'}")
    return 0


def cmd_demos_validate(a: DemosValidate) -> int:
    from hybrid_assembly.imitation import demos_io

    return demos_io.validate_main(list(a.paths))


def cmd_demos_plot(a: DemosPlot) -> int:
    from hybrid_assembly.imitation import demos_io

    ds = demos_io.load_dir(a.path) if a.path.is_dir() else [demos_io.load(a.path)]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    demos_io.plot_demos(ds, a.out, f"{len(ds)} demonstrations from {a.path}")
    print(f"wrote {a.out}")
    return 0


def cmd_skill_train(a: SkillTrain) -> int:
    from hybrid_assembly.imitation import demos_io, skill
    from hybrid_assembly.learning import train as train_lib

    ds = demos_io.load_dir(a.demos or train_lib.demos_folder(a.task))
    train, val = skill.split_demos(ds)
    cfg = skill.SkillConfig(method=a.method, steps=a.steps, eval_every=max(1, min(1000, a.steps // 5)), seed=a.seed)
    out = a.out or pathlib.Path("runs/skill") / a.method
    print(f"training {a.method} on {len(train)} demos ({len(val)} held out), {a.steps} steps ...", flush=True)
    pol, hist = skill.train(cfg, train, val)
    skill.save(pol, out, hist)
    skill.plot_history(hist, out / "loss.png", a.method)
    print(f"best validation loss {hist['best_val_loss']:.3e} (|dataset| = {hist['dataset_size']:,}); wrote {out}")
    return 0


def cmd_skill_eval(a: SkillEval) -> int:
    import jax
    import numpy as np

    from hybrid_assembly import envs
    from hybrid_assembly.imitation import demos_io, hierarchy, skill
    from hybrid_assembly.learning import train as train_lib

    pol = skill.load(a.policy)
    train, _ = skill.split_demos(demos_io.load_dir(a.demos or train_lib.demos_folder(a.task)))
    env = envs.load(a.task, config_overrides={
        "start_pose": tuple(float(v) for v in train[0].pose[0]), "collisions": a.collisions,
        "ft_noise_std": (0.0, 0.0), "episode_length": 501})
    print(f"evaluating {pol.config.method} from {a.policy}: {a.trials} trials, collisions "
          f"{'on' if a.collisions else 'off'} ...", flush=True)
    log = hierarchy.make_skill_rollout(env)(pol, jax.random.split(jax.random.PRNGKey(a.seed + 1), a.trials),
                                            np.zeros(6, np.float32))
    st = hierarchy.trial_stats(log, [demos_io.resample(d, env.dt).pose for d in train])
    print(f"score C:      {st.final_score.mean():.3f} +- {st.final_score.std():.3f} (min {st.final_score.min():.3f})")
    print(f"reached C>0.9: {st.reached.mean():.0%} of trials, in {st.steps[st.reached].mean() if st.reached.any() else float('nan'):.0f} steps on average")
    print(f"path length:  {st.path_length.mean() * 1e3:.1f} mm; deviation from the demos {st.deviation.mean() * 1e3:.2f} mm")
    out = a.out or a.policy
    out.mkdir(parents=True, exist_ok=True)
    skill.write_eval(out, st, env.dt)
    from hybrid_assembly.sim import envtools

    envtools.write_config(out / "eval_config.json", env.config, command=dataclasses.asdict(a))
    print(f"wrote {out / 'eval.csv'}, {out / 'eval.png'} and eval_config.json")
    return 0


def cmd_experiment_result3(a: ExperimentResult3) -> int:
    from hybrid_assembly.experiments import result3

    result3.run(result3.Result3Config(demos=a.demos, out=a.out, trials=a.trials, skill_steps=a.skill_steps,
                                      skill_dir=a.skill_dir, seed=a.seed, drop_dwells=a.drop_dwells))
    return 0


COMMANDS = {
    ("train",): (Train, cmd_train),
    ("export",): (Export, cmd_export),
    ("sweep",): (Sweep, cmd_sweep),
    ("checkpoint", "show"): (CheckpointShow, cmd_checkpoint_show),
    ("env", "info"): (EnvInfo, cmd_env_info),
    ("env", "rollout"): (EnvRollout, cmd_env_rollout),
    ("bench", "env"): (BenchEnv, cmd_bench_env),
    ("bench", "tick"): (BenchTick, cmd_bench_tick),
    ("bench", "plot"): (BenchPlot, cmd_bench_plot),
    ("bench", "train"): (BenchTrain, cmd_bench_train),
    ("demos", "generate"): (DemosGenerate, cmd_demos_generate),
    ("demos", "validate"): (DemosValidate, cmd_demos_validate),
    ("demos", "plot"): (DemosPlot, cmd_demos_plot),
    ("skill", "train"): (SkillTrain, cmd_skill_train),
    ("skill", "eval"): (SkillEval, cmd_skill_eval),
    ("deploy", "run"): (DeployRun, cmd_deploy_run),
    ("deploy", "eval"): (DeployEval, cmd_deploy_eval),
    ("deploy", "stress"): (DeployStress, cmd_deploy_stress),
    ("deploy", "plot"): (DeployPlot, cmd_deploy_plot),
    ("experiment", "result1"): (ExperimentResult1, cmd_experiment_result1),
    ("experiment", "compare"): (ExperimentCompare, cmd_experiment_compare),
    ("experiment", "result2"): (ExperimentResult2, cmd_experiment_result2),
    ("experiment", "result3"): (ExperimentResult3, cmd_experiment_result3),
    ("experiment", "baselines"): (ExperimentBaselines, cmd_experiment_baselines),
}


def _usage() -> str:
    rows = [f"  hybrid-assembly {' '.join(k):<20} {cls.__doc__.splitlines()[0]}" for k, (cls, _) in COMMANDS.items()]
    return "usage: hybrid-assembly GROUP COMMAND [--help] [FLAGS]\n\ncommands:\n" + "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    _xla.enable_compilation_cache()  # a second run of the same program loads it from disk
    key = next((k for k in (tuple(argv[:2]), tuple(argv[:1])) if k in COMMANDS), None)
    if key is None:
        asked_help = not argv or argv[0] in ("-h", "--help")
        if not asked_help:
            known = sorted({k[0] for k in COMMANDS})
            if argv[0] not in known:
                print(f"error: unknown command group {argv[0]!r} (known: {', '.join(known)})\n", file=sys.stderr)
            elif len(argv) >= 2:
                print(f"error: unknown command {' '.join(argv[:2])!r}\n", file=sys.stderr)
        print(_usage(), file=sys.stdout if asked_help else sys.stderr)
        return 0 if asked_help else 2
    cls, fn = COMMANDS[key]
    args = tyro.cli(cls, args=argv[len(key):], prog=f"hybrid-assembly {' '.join(key)}")
    return _run_command(fn, args)


def _run_command(fn, args) -> int:
    """Run one command. The CLI's one error path: a handler raises ``ValueError`` (or a
    ``RunError``, a ``BundleError``, an ``OSError`` of a file) for bad input, and it ends here in
    one line naming the problem and exit status 2, not a traceback. (A deployed episode that
    fails on the robot is reported by its handler, exit 1.)"""
    from hybrid_assembly.learning.runs import RunError

    try:
        return fn(args)
    except (ValueError, RunError) as e:  # BundleError is a ValueError
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        where = f" ({e.filename})" if getattr(e, "filename", None) and str(e.filename) not in str(e.strerror or "") else ""
        msg = f"{e.strerror}{where}" if e.strerror else str(e)
        print(f"error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
