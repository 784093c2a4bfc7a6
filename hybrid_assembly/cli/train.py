"""``train``, ``export``, ``sweep``, ``checkpoint show`` and ``bench train``: training runs and their checkpoints."""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Literal

import tyro

from hybrid_assembly.cli.common import ActionSpace, Assignments, Framework, Preset, Task, assignments


@dataclasses.dataclass(frozen=True)
class Train:
    """Train the motion/force policy with SAC under a trajectory framework (combined learning)."""

    out: pathlib.Path = pathlib.Path("runs/train")
    """Run folder (config.json, checkpoints/, metrics.csv, tb/, curves.png, bundle/)."""
    resume: pathlib.Path | None = None
    """Continue the run in this folder from its latest checkpoint (pass no other flags)."""
    preset: Preset = "cpu"
    """Starting configuration: 'tiny' (smoke test), 'cpu' (16 envs, 12K steps, minutes), 'paper' (3 seeds x 64 envs, 100K steps per seed: the paper's budget) or 'gpu' (1024 envs)."""
    task: Task = "l_insertion"
    """Task (registered env) whose env config, demonstrations and skill the run starts from."""
    uncertainty: Literal["robust", "nominal"] = "robust"
    """Cells the run trains and evaluates on: 'robust' (the task's real-cell uncertainty, drawn per
    episode: fixture pose belief, F/T offset, clearance, friction, grasp, servos;
    docs/uncertainty.md) or 'nominal' (everything known exactly)."""
    framework: Framework | None = None
    """Trajectory framework (default hgcil); vanilla = SAC tracking p_h with no trajectory learning."""
    action_space: ActionSpace | None = None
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
    """Run folder written by 'train' (or 'robot train')."""
    out: pathlib.Path | None = None
    """Bundle folder (default RUN/bundle)."""
    seed: int | None = None
    """Which vmapped seed (default: the best evaluation at the chosen epoch)."""
    epoch: str = "last"
    """Which policy: 'last' (the final one), an epoch number (0: the initial policy), or 'best'
    (the best evaluation of the snapshots on disk: a selection on the evaluation's episodes, not a
    held-out figure)."""


@dataclasses.dataclass(frozen=True)
class CheckpointMigrate:
    """Bring a run folder of an older version up to today's format, so that export copies it."""

    run: tyro.conf.Positional[pathlib.Path]
    """Run folder written by 'train' (checkpoints are read, never rewritten)."""
    check: bool = False
    """Only list what is missing; exit 1 if anything is."""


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
    shard: str | None = None
    """I/N: run share I (0-based) of N, for N machines on one file system (a SLURM array:
    scripts/slurm_sweep.sh); no table, --collect writes it once all shares are done."""
    collect: bool = False
    """Train nothing: write results.csv and summary.png of every finished program in the folder."""


@dataclasses.dataclass(frozen=True)
class BenchTrain:
    """Our SAC vs Brax's SAC trainer on the same guided env: env steps/s, updates/s, wall-clock to 90 % success."""

    preset: Preset = "gpu"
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


def _train_overrides(a: Train) -> dict:
    """The TrainConfig overrides that ``a``'s flags give (dotted paths; none for flags left out)."""
    ov = {}
    for flag, path in (("framework", "framework"), ("action_space", "env.action_space"), ("num_envs", "num_envs"),
                       ("num_seeds", "num_seeds"), ("seed", "seed"), ("total_steps", "total_steps")):
        if getattr(a, flag) is not None:
            ov[path] = getattr(a, flag)
    if a.skill is not None:
        ov["skill_path"] = str(a.skill)
    ov.update(assignments(a.set))
    return ov


def cmd_train(a: Train) -> int:
    from hybrid_assembly.deployment import bundle
    from hybrid_assembly.learning import distributed, loggers, runs, train

    distributed.initialize()  # one of several processes (a SLURM step, JAX_COORDINATOR_ADDRESS): docs/scaling.md
    wb = loggers.WandbSettings(project=a.wandb_project, mode=a.wandb_mode) if a.wandb else None
    if a.resume is not None:
        if (_train_overrides(a) or a.preset != "cpu" or a.out != pathlib.Path("runs/train")
                or a.task != "l_insertion" or a.uncertainty != "robust"):
            raise ValueError("--resume continues a run with its own config.json; pass no other flags "
                             "(but --wandb)")
        res = runs.resume(a.resume, wandb=wb)
    else:
        cfg = train.make_config(a.preset, _train_overrides(a), task=a.task, uncertainty=a.uncertainty)
        # another task's policy is accepted here, as an initialisation
        init = bundle.load_init_policy(cfg.init_policy) if cfg.init_policy is not None else None
        res = runs.start(cfg, a.out, command=dataclasses.asdict(a) | {"argv": sys.argv}, wandb=wb, init_policy=init)
    if res.finished and a.export and distributed.is_primary():
        bundle.export_run(res.run_dir)
    return 0


def cmd_export(a: Export) -> int:
    from hybrid_assembly.deployment import bundle, robot_learning

    if robot_learning.is_robot_run(a.run):  # a 'robot train' run: one policy, checkpointed by episode
        if a.seed is not None:
            raise ValueError("a robot-training run has one policy; --seed does not apply")
        robot_learning.export(a.run, a.out, epoch=a.epoch)
        return 0
    bundle.export_run(a.run, a.out, a.seed, epoch=a.epoch)
    return 0


def cmd_checkpoint_migrate(a: CheckpointMigrate) -> int:
    from hybrid_assembly.learning import migrate

    if a.check:
        missing = migrate.needs_migration(a.run)
        print(f"{a.run}: " + (f"missing {', '.join(missing)}" if missing else "current"))
        return 1 if missing else 0
    migrate.migrate(a.run)
    return 0


def cmd_checkpoint_show(a: CheckpointShow) -> int:
    from hybrid_assembly.learning import checkpoints

    ck = checkpoints.checkpoint_listing(a.run, a.epoch, a.prefix, values=a.values)
    print(f"{a.run} epoch {ck.epoch} (of {ck.epochs}): {len(ck.arrays)} arrays, {ck.mib:.1f} MiB")
    width = max(len(x.name) for x in ck.arrays)
    for x in ck.arrays:
        line = f"  {x.name:<{width}}  {str(x.shape):<18} {x.dtype}"
        if x.stats is not None:
            line += "  mean {:+.4g} std {:.4g} min {:+.4g} max {:+.4g}".format(*x.stats)
        print(line)
    return 0


def cmd_sweep(a: Sweep) -> int:
    from hybrid_assembly.learning import sweep

    if a.collect:
        if a.shard is not None or a.only:
            raise ValueError("--collect tabulates the whole sweep folder; pass it without --shard or --only")
        sweep.collect_all(a.config, a.out)
        return 0
    share = sweep.parse_shard(a.shard) if a.shard is not None else None
    sweep.run(a.config, a.out, only=a.only, jobs=a.jobs, table=a.table, share=share)
    return 0


def cmd_bench_train(a: BenchTrain) -> int:
    from hybrid_assembly.learning import bench_train, distributed, train

    distributed.initialize()

    bench_train.run(train.make_config(a.preset, assignments(a.set)), a.budget_s, a.out, brax=a.brax, tag=a.tag,
                    run_dir=a.run_dir)
    return 0
