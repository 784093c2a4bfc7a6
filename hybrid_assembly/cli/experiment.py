"""``experiment result1``, ``result2``, ``result3``, ``compare`` and ``baselines``: the paper's results."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

from hybrid_assembly.cli.common import Assignments, Framework, Preset, Task, assignments
from hybrid_assembly.paths import ASSETS_DIR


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
    per_axis: bool = False
    """Also the constant actions with a selection per axis (position across, a mix along z; P-14, P-24)."""
    blind: bool = False
    """Also run the scripted path laid in the fixture's believed frame (what the belief error costs the ideal path)."""
    force_twist: tuple[float, ...] = ()
    """Gains [a_p per N] of a memoryless force-feedback rule: a twist across the insertion axis against the measured force, below --twist-below. One more row per gain under every framework and scripted path."""
    actions: tuple[str, ...] = ()
    """Only these constant actions (names as in the table; default: all). Each row costs a rollout of every episode."""
    twist_below: float | None = None
    """Height above the goal [mm] under which the force twist acts (default None: always)."""
    twist_on: str | None = None
    """The constant action the force twist acts on (default: the per-axis constant on P-14/P-24, else the base gains)."""
    preset: Preset = "cpu"
    """Training preset whose env and skill settings are used."""
    task: Task = "l_insertion"
    """Task (registered env) to run the baselines on."""
    seed: int = 0
    """Seed (start poses, skill training)."""
    skill: pathlib.Path | None = None
    """A trained HGCIL skill folder (default: train one as `train` does)."""
    set: Assignments = ()
    """Any TrainConfig field as FIELD=VALUE (e.g. env.scene.collisions=false env.scene.clearance=0.0008)."""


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
    ema: float = 0.6
    """Smoothing of the curves, ``y_t = ema y_{t-1} + (1 - ema) x_t`` over evaluations; 0 plots
    each evaluation as it is (for runs evaluated only a few times)."""


@dataclasses.dataclass(frozen=True)
class ExperimentCurves:
    """The paper's Result 1 or 2: SAC learning curves (Fig. 4) over action spaces or frameworks."""

    out: pathlib.Path = pathlib.Path("runs/curves")
    """Output folder."""
    seeds: int = 3
    """Seeds per variant."""
    total_steps: int = 100_000
    """Env steps per seed (the paper: 100K)."""
    preset: Preset = "cpu"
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


def cmd_experiment_baselines(a: ExperimentBaselines) -> int:
    from hybrid_assembly.experiments import baselines
    from hybrid_assembly.learning import train

    cfg = train.make_config(a.preset, {"seed": a.seed, **assignments(a.set)}, task=a.task, uncertainty=a.uncertainty)
    if a.starts < 1:
        raise ValueError(f"--starts must be >= 1, got {a.starts}")
    if a.twist_on is not None and not a.force_twist:
        raise ValueError("--twist-on names the action a force twist acts on: give the gains with --force-twist")
    if a.twist_below is not None and not a.twist_below > 0:
        raise ValueError(f"--twist-below must be > 0 mm (or None: always), got {a.twist_below}")
    twists = tuple(baselines.ForceTwist(g, None if a.twist_below is None else a.twist_below * 1e-3)
                   for g in a.force_twist)
    baselines.main(a.out, cfg, a.frameworks, a.starts, skills={"hgcil": str(a.skill)} if a.skill else None,
                   oracle=a.oracle, per_axis=a.per_axis, blind=a.blind, twists=twists, twist_on=a.twist_on,
                   only=a.actions)
    return 0


def cmd_experiment_compare(a: ExperimentCompare) -> int:
    from hybrid_assembly.experiments import learning_curves

    if a.labels and len(a.labels) != len(a.runs):
        raise ValueError(f"{len(a.labels)} labels for {len(a.runs)} runs")
    labels = a.labels or tuple(r.name for r in a.runs)
    if not 0.0 <= a.ema < 1.0:
        raise ValueError(f"--ema must be in [0, 1), got {a.ema}")
    out = learning_curves.compare_runs(a.out, list(zip(labels, a.runs)), a=a.ema, title=a.title)
    print((out / "final.csv").read_text().rstrip())
    print(f"wrote {out / 'curves.png'}, curves.csv and final.csv")
    return 0


def _curves(which: str, a: ExperimentCurves) -> int:
    from hybrid_assembly.experiments import learning_curves
    from hybrid_assembly.learning import train

    base = {**train.PRESETS[a.preset], **assignments(a.set)}
    cfg = learning_curves.CurvesConfig(out=a.out, seeds=a.seeds, total_steps=a.total_steps, base=tuple(base.items()))
    learning_curves.run(which, cfg, spec_path=a.spec, only=a.only, jobs=a.jobs, train=a.train)
    return 0


def cmd_experiment_result1(a: ExperimentCurves) -> int:
    return _curves("result1", a)


def cmd_experiment_result2(a: ExperimentCurves) -> int:
    return _curves("result2", a)


def cmd_experiment_result3(a: ExperimentResult3) -> int:
    from hybrid_assembly.experiments import result3

    result3.run(result3.Result3Config(demos=a.demos, out=a.out, trials=a.trials, skill_steps=a.skill_steps,
                                      skill_dir=a.skill_dir, seed=a.seed, drop_dwells=a.drop_dwells))
    return 0
