"""``deploy run``, ``deploy eval``, ``deploy stress`` and ``deploy plot``: bundles on the robot."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

from hybrid_assembly.cli.common import Assignments, CommandFailed, Task, assignments
from hybrid_assembly.paths import ASSETS_DIR

SHIPPED = ASSETS_DIR / "bundles" / "hgcil_sac_p14"


@dataclasses.dataclass(frozen=True)
class DeployRun:
    """Replay an exported bundle on the UR3e (native MuJoCo on the CPU, or ur-rtde) at 500 Hz / 20 Hz."""

    bundle: pathlib.Path = SHIPPED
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

    bundles: tuple[pathlib.Path, ...] = (SHIPPED,)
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

    bundle: pathlib.Path = SHIPPED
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
    """Bad input and setup errors end as every command's (exit 2); an episode failing on the
    robot ends with the robot stopped and closed, exit 1 (Ctrl-C: 130)."""
    from hybrid_assembly.deployment import bundle, deploy

    if a.video is not None and a.robot != "mujoco":
        raise ValueError("--video needs the simulated robot")
    if a.episodes < 1 or (a.max_steps is not None and a.max_steps < 1):
        raise ValueError("--episodes and --max-steps must be >= 1")
    dep, compare = deploy.deployers(a.bundle, assignments(a.set), robot=a.robot, host=a.host, task=a.task,
                                    fixture=a.fixture, compare=a.compare)
    b, fixture = dep.bundle, dep.config.fixture
    out = a.out or pathlib.Path("runs/deploy") / bundle.label(a.bundle)
    print(f"deploying {a.bundle} ({b.framework} + SAC, {b.env_config.action_space}) on {a.robot}: {a.episodes} episode(s)")
    try:
        summary = deploy.run_episodes(dep, deploy.sample_start_poses(b.world_config, a.episodes, a.seed), out,
                                      max_steps=a.max_steps, video=a.video, compare=compare,
                                      meta={"bundle": str(a.bundle), "robot": a.robot,
                                            "fixture": dataclasses.asdict(fixture) if fixture else None})
    except KeyboardInterrupt:
        raise CommandFailed(f"interrupted: the robot was stopped and closed; logs so far in {out}", 130) from None
    except (RuntimeError, ValueError, OSError) as e:
        raise CommandFailed(f"error: {e} (the robot was stopped and closed; logs so far in {out})", 1) from None
    print(f"success {summary['success_rate']:.0%}; wrote {out}/episode_*.npz, summary.json and fig8.png")
    return 0


def cmd_deploy_stress(a: DeployStress) -> int:
    from hybrid_assembly.deployment import stress

    conditions = stress.conditions_named(a.conditions)
    if a.episodes < 1:
        raise ValueError("--episodes must be >= 1")
    table = stress.run(stress.load_bundles(a.bundles), a.episodes, a.out, conditions=conditions, seed=a.seed,
                       max_steps=a.max_steps)
    print(stress.markdown(table))
    print(f"wrote {a.out / 'stress.md'}, {a.out / 'stress.csv'} and the episode logs under {a.out}")
    return 0


def cmd_deploy_eval(a: DeployEval) -> int:
    from hybrid_assembly.deployment import bundle, deploy, reports

    if a.episodes < 1:
        raise ValueError("--episodes must be >= 1")
    rows, summary = deploy.sim_to_sim(bundle.load(a.bundle).with_world(assignments(a.set)), a.episodes, a.seed)
    reports.write_sim_to_sim(a.out, rows, summary, a.bundle)
    print("\n" + reports.sim_to_sim_markdown(summary))
    print(f"\nwrote {a.out / 'sim_to_sim.csv'} and summary.json ({a.episodes} episodes, same start poses)")
    return 0


def cmd_deploy_plot(a: DeployPlot) -> int:
    from hybrid_assembly.deployment import reports

    labels = list(a.labels) or [p.stem for p in a.logs]
    if len(labels) != len(a.logs):
        raise ValueError("give one label per log")
    reports.plot_policy(a.out, [(lab, reports.EpisodeLog.load(p)) for lab, p in zip(labels, a.logs)])
    print(f"wrote {a.out}")
    return 0
