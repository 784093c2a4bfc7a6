"""``demos generate``, ``demos validate``, ``demos plot``, ``skill train`` and ``skill eval``."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

from hybrid_assembly.cli.common import SkillMethod, Task
from hybrid_assembly.paths import ASSETS_DIR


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
    """Exit 1 when a file has a problem (the report names file, row and problem), not an error."""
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

    train, val = skill.split_demos(demos_io.load_dir(a.demos or train_lib.demos_folder(a.task)))
    cfg = skill.SkillConfig(method=a.method, steps=a.steps, eval_every=max(1, min(1000, a.steps // 5)), seed=a.seed)
    out = a.out or pathlib.Path("runs/skill") / a.method
    print(f"training {a.method} on {len(train)} demos ({len(val)} held out), {a.steps} steps ...", flush=True)
    pol, hist = skill.train(cfg, train, val)
    skill.save(pol, out, hist)
    skill.plot_history(hist, out / "loss.png", a.method)
    print(f"best validation loss {hist['best_val_loss']:.3e} (|dataset| = {hist['dataset_size']:,}); wrote {out}")
    return 0


def cmd_skill_eval(a: SkillEval) -> int:
    from hybrid_assembly.imitation import demos_io, hierarchy, skill
    from hybrid_assembly.learning import train as train_lib

    pol = skill.load(a.policy)
    train, _ = skill.split_demos(demos_io.load_dir(a.demos or train_lib.demos_folder(a.task)))
    env = hierarchy.trial_env(a.task, train[0].pose[0], a.collisions)
    print(f"evaluating {pol.config.method} from {a.policy}: {a.trials} trials, collisions "
          f"{'on' if a.collisions else 'off'} ...", flush=True)
    st = hierarchy.evaluate(pol, env, train, a.trials, a.seed)
    reached_steps = st.steps[st.reached].mean() if st.reached.any() else float("nan")
    print(f"score C:      {st.final_score.mean():.3f} +- {st.final_score.std():.3f} (min {st.final_score.min():.3f})")
    print(f"reached C>0.9: {st.reached.mean():.0%} of trials, in {reached_steps:.0f} steps on average")
    print(f"path length:  {st.path_length.mean() * 1e3:.1f} mm; deviation from the demos {st.deviation.mean() * 1e3:.2f} mm")
    out = a.out or a.policy
    hierarchy.write_eval(out, st, env, command=dataclasses.asdict(a))
    print(f"wrote {out / 'eval.csv'}, {out / 'eval.png'} and eval_config.json")
    return 0
