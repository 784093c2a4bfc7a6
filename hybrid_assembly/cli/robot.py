"""``robot train``: continue SAC from a bundle on the robot (the simulated UR3e or ur-rtde)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

from hybrid_assembly.cli.common import Assignments, CommandFailed, Task, assignments
from hybrid_assembly.paths import ASSETS_DIR

WORLDS = Literal["nominal", "wide_starts", "tight_clearance", "shifted_fixture", "biased_sensor", "faulty_link"]


@dataclasses.dataclass(frozen=True)
class RobotTrain:
    """Continue SAC from a bundle on the robot, in real time, with deployment's safety stack (SERL-style learner beside the control loop)."""

    bundle: pathlib.Path = ASSETS_DIR / "bundles" / "hgcil_sac_p14"
    """The bundle the actor and observation normaliser start from (default: the nominal-cell bundle)."""
    run: pathlib.Path | None = None
    """A simulation run ('train' folder): its replay seeds the learner's, and its critics too where they were not privileged."""
    task: Task | None = None
    """The cell's task (default: the bundle's); another task's bundle starts the actor, the task's skill is trained first."""
    robot: Literal["mujoco", "ur-rtde"] = "mujoco"
    """The simulated UR3e (native MuJoCo) or the real arm through ur-rtde (never run on hardware)."""
    host: str = "192.168.1.10"
    """Robot IP for ur-rtde."""
    fixture: pathlib.Path | None = None
    """The fixture's measured pose in the robot base frame (a 'deploy run --fixture' JSON file)."""
    world: WORLDS = "nominal"
    """The simulated robot's world, a 'deploy stress' condition (the policy's belief is unchanged)."""
    fixture_shift: tuple[float, float, float] | None = None
    """The world's fixture offset from where the robot believes it, X Y Z in metres (overrides --world's)."""
    sensor_bias: tuple[float, float, float, float, float, float] | None = None
    """The world's F/T drift after zeroing, FX FY FZ TX TY TZ in N and N m (overrides --world's)."""
    steps: int = 30_000
    """Training policy steps on the robot (30K at 20 Hz: 25 minutes of robot time)."""
    episodes: int | None = None
    """Stop after this many training episodes instead (whichever comes first)."""
    learner: Literal["thread", "between"] = "thread"
    """SAC updates in a thread beside the control loop (the robot never waits), or between episodes (deterministic)."""
    realtime: bool = False
    """Pace the simulated robot at 500 Hz of wall-clock and count overruns (ur-rtde always is)."""
    eval_episodes: int = 16
    """Held-out evaluation episodes (deterministic policy) at the start, every --eval-every episodes and at the end."""
    eval_every: int = 25
    """Training episodes between evaluations (0: start and end only)."""
    seed: int = 0
    """Seed of the learner, the exploration and the start poses."""
    out: pathlib.Path = pathlib.Path("runs/robot_train")
    """Run folder (config.json, checkpoints/, metrics.csv, curves.png, tb/)."""
    resume: pathlib.Path | None = None
    """Continue the run in this folder from its last checkpoint (every other flag is ignored)."""
    set: Assignments = ()
    """Other RobotTrainConfig fields as FIELD=VALUE (updates_per_step, max_action_change, sac.init_alpha, ...)."""
    armed: bool = False
    """With --robot ur-rtde: confirm the checks of docs/robot_training.md (workspace clear, speed and force
    limits, the stop within reach); without it the command lists them and moves nothing."""


CHECKS = """before training on a real arm, check (docs/robot_training.md#before-a-real-cell):
  1. the workspace is clear: nothing but the part, its fixture and the gripper within the arm's reach;
  2. the controller's safety configuration limits joint speed and TCP force (a reduced-mode profile),
     and the protective stop is armed; the policy's own limits are not a safety function;
  3. the emergency stop is within the operator's reach for the whole run, and Ctrl-C (or touching
     RUN/STOP) is how the run is stopped and saved;
  4. the F/T sensor is warm and zeroed at the start pose, and the fixture calibration (--fixture) is current;
  5. the gripper holds the part, and the start poses are reachable from the home pose without collision.
then run again with --armed."""


def cmd_robot_train(a: RobotTrain) -> int:
    """Bad input and setup errors: exit 2; an operator stop (Ctrl-C, SIGTERM, RUN/STOP): the arm
    stopped, the learner saved, exit 130; a failure on the robot: exit 1."""
    from hybrid_assembly.deployment import robot_learning as rl

    robot = rl.read_config(a.resume).robot if a.resume is not None else a.robot
    if robot == "ur-rtde" and not a.armed:
        raise ValueError(CHECKS)
    if a.resume is not None:
        cfg, out, resume = rl.read_config(a.resume), a.resume, True
    else:
        fields = dict(run=None if a.run is None else str(a.run), task=a.task, robot=a.robot, host=a.host, world=a.world, fixture_shift=a.fixture_shift,
                      sensor_bias=a.sensor_bias, fixture=None if a.fixture is None else str(a.fixture), steps=a.steps,
                      episodes=a.episodes, learner=a.learner, realtime=a.realtime, eval_episodes=a.eval_episodes,
                      eval_every=a.eval_every, seed=a.seed)
        cfg = rl.default_config(a.bundle, assignments(a.set), **fields)
        out, resume = a.out, False
    try:
        res = rl.run(cfg, out, resume=resume, command={"argv": "robot train", "resume": resume})
    except (RuntimeError, OSError) as e:
        raise CommandFailed(f"error: {e} (the robot was stopped and closed; logs so far in {out})", 1) from None
    if res.stopped:
        return 130
    print(f"wrote {out}/metrics.csv, curves.png, checkpoints/ and tb/; 'hybrid-assembly export {out}' makes its bundle")
    return 0
