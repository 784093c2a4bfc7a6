"""The ``hybrid-assembly`` command line.

Commands (``hybrid-assembly GROUP COMMAND --help`` for the flags of each)::

    hybrid-assembly env info       model summary: joints, geoms, contact pairs, clearance, rates, spaces
    hybrid-assembly env rollout    scripted insertion rollout: success, time, peak force, plot + CSV
    hybrid-assembly bench env      steps/sec of the MJX env against batch size, and CPU MuJoCo
    hybrid-assembly bench tick     where a controller tick's time goes (the subtractive per-part profile)
    hybrid-assembly bench plot     the env's speed and memory per env against batch size, from a results file
    hybrid-assembly bench train    our SAC vs Brax SAC on the guided env: steps/s, updates/s, time to 90 %
    hybrid-assembly demos generate human-like demonstrations executed in MJX -> NPZ/CSV
    hybrid-assembly demos validate check demonstration files (names file, row and problem)
    hybrid-assembly demos plot     x, z, theta of a demonstration set against time (Fig. 6b style)
    hybrid-assembly skill train    train a skill policy (hgcil, gcbc or bc) on demonstrations
    hybrid-assembly skill eval     run a skill policy hierarchically from the paper's start poses
    hybrid-assembly train          SAC under a trajectory framework (combined learning); --resume DIR
    hybrid-assembly export         a run's checkpoint -> policy bundle for deployment
    hybrid-assembly sweep          a grid of training runs from a JSON file, resumable, one results table
    hybrid-assembly checkpoint show a checkpoint's arrays by name, shape and dtype (--values: statistics)
    hybrid-assembly deploy run     replay a bundle on the UR3e (CPU MuJoCo or ur-rtde): logs, summary, Fig. 8
    hybrid-assembly deploy eval    sim-to-sim: the same starts in MJX and the CPU wrapper, one table
    hybrid-assembly deploy stress  bundles under conditions harder than training (table of success, time, force)
    hybrid-assembly deploy plot    Fig. 8 from saved episode logs, side by side
    hybrid-assembly robot train    continue SAC from a bundle on the robot (learner beside the control loop)
    hybrid-assembly experiment result1   Result 1: P-9/14/19/24, CL vs vanilla RL, learning curves
    hybrid-assembly experiment result2   Result 2: HGCIL/GCBC/BC/recorded + SAC, learning curves
    hybrid-assembly experiment result3   the paper's Result 3: HGCIL vs GCBC vs BC, tables and figures
    hybrid-assembly experiment compare   learning curves of runs side by side
    hybrid-assembly experiment baselines policy-free baselines: constant actions under each framework

This package is the registry (:data:`COMMANDS`), :func:`main` and the one error path
(:func:`_run_command`); each command group's module (``env``, ``imitation``, ``train``,
``deploy``, ``experiment``) holds its flags (a tyro dataclass per command) and thin handlers
that parse, call the domain module that does the work and print what it returns. Heavy imports
(JAX, MuJoCo, the trainers) happen inside the handlers, so ``--help`` stays fast.
"""

from __future__ import annotations

import sys

import tyro

from hybrid_assembly import _xla

_xla.apply(host_devices=True)  # before JAX starts: one CPU device per core (hybrid_assembly/_xla.py)

from hybrid_assembly.cli import deploy, env, experiment, imitation, robot, train  # noqa: E402
from hybrid_assembly.cli.common import CommandFailed, Framework, SkillMethod, Task  # noqa: E402

__all__ = ["COMMANDS", "CommandFailed", "Framework", "SkillMethod", "Task", "main"]

COMMANDS = {
    ("train",): (train.Train, train.cmd_train),
    ("export",): (train.Export, train.cmd_export),
    ("sweep",): (train.Sweep, train.cmd_sweep),
    ("checkpoint", "show"): (train.CheckpointShow, train.cmd_checkpoint_show),
    ("checkpoint", "migrate"): (train.CheckpointMigrate, train.cmd_checkpoint_migrate),
    ("env", "info"): (env.EnvInfo, env.cmd_env_info),
    ("env", "rollout"): (env.EnvRollout, env.cmd_env_rollout),
    ("bench", "env"): (env.BenchEnv, env.cmd_bench_env),
    ("bench", "tick"): (env.BenchTick, env.cmd_bench_tick),
    ("bench", "plot"): (env.BenchPlot, env.cmd_bench_plot),
    ("bench", "train"): (train.BenchTrain, train.cmd_bench_train),
    ("demos", "generate"): (imitation.DemosGenerate, imitation.cmd_demos_generate),
    ("demos", "validate"): (imitation.DemosValidate, imitation.cmd_demos_validate),
    ("demos", "plot"): (imitation.DemosPlot, imitation.cmd_demos_plot),
    ("skill", "train"): (imitation.SkillTrain, imitation.cmd_skill_train),
    ("skill", "eval"): (imitation.SkillEval, imitation.cmd_skill_eval),
    ("deploy", "run"): (deploy.DeployRun, deploy.cmd_deploy_run),
    ("deploy", "eval"): (deploy.DeployEval, deploy.cmd_deploy_eval),
    ("deploy", "stress"): (deploy.DeployStress, deploy.cmd_deploy_stress),
    ("deploy", "plot"): (deploy.DeployPlot, deploy.cmd_deploy_plot),
    ("robot", "train"): (robot.RobotTrain, robot.cmd_robot_train),
    ("experiment", "result1"): (experiment.ExperimentResult1, experiment.cmd_experiment_result1),
    ("experiment", "compare"): (experiment.ExperimentCompare, experiment.cmd_experiment_compare),
    ("experiment", "result2"): (experiment.ExperimentResult2, experiment.cmd_experiment_result2),
    ("experiment", "result3"): (experiment.ExperimentResult3, experiment.cmd_experiment_result3),
    ("experiment", "baselines"): (experiment.ExperimentBaselines, experiment.cmd_experiment_baselines),
}
"""``hybrid-assembly GROUP COMMAND`` -> (its flags' dataclass, its handler), in the usage's order."""


def _usage() -> str:
    rows = [f"  hybrid-assembly {' '.join(k):<20} {cls.__doc__.splitlines()[0]}" for k, (cls, _) in COMMANDS.items()]
    return "usage: hybrid-assembly GROUP COMMAND [--help] [FLAGS]\n\ncommands:\n" + "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Run ``hybrid-assembly ARGV`` (default ``sys.argv[1:]``); returns the exit status."""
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
    one line naming the problem and exit status 2, not a traceback. A command that ran and
    failed raises :class:`~hybrid_assembly.cli.common.CommandFailed` with its line and status
    (a deployed episode failing on the robot: exit 1). A handler returns 0, or 1 for a negative
    result it reports itself (``demos validate`` finding a bad file, a scripted rollout that
    does not seat)."""
    from hybrid_assembly.learning.checkpoints import RunError

    try:
        return fn(args)
    except CommandFailed as e:
        print(e, file=sys.stderr)
        return e.status
    except (ValueError, RunError) as e:  # BundleError is a ValueError
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        where = f" ({e.filename})" if getattr(e, "filename", None) and str(e.filename) not in str(e.strerror or "") else ""
        msg = f"{e.strerror}{where}" if e.strerror else str(e)
        print(f"error: {msg}", file=sys.stderr)
        return 2
