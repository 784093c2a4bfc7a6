"""Deployment: replay an exported bundle on the UR3e at its real rates, CPU only.

The wrapper runs the *same* ``jnp`` functions as training, jitted for the CPU: the
framework's target rule (:func:`hybrid_assembly.imitation.guidance.next_target`), the observation
(``InsertionEnv.observe``), the actor (:meth:`hybrid_assembly.deployment.bundle.Bundle.act`) and the 2 ms
controller tick with IK and fail-safe (:meth:`InsertionEnv.control_tick`). Kinematics come
from native MuJoCo forward kinematics of the robot's joint readings (on hardware, the same
model is the robot's FK); as in training, each tick sees kinematics one 2 ms cycle old.

The robot interfaces (:class:`~hybrid_assembly.deployment.robots.Robot`, the native-MuJoCo
UR3e and the ``ur-rtde`` arm) are :mod:`hybrid_assembly.deployment.robots`; the episode's log,
Fig. 8 and video :mod:`hybrid_assembly.deployment.reports`. This module is the episode itself:
the bundle checks, the :class:`Deployer` (one policy step and its 25 servo ticks around the
robot's I/O), batches of episodes and the sim-to-sim comparison.

Safety on top of the training fail-safe: a hard wrench limit that stops the arm at once and
ends the episode (``hard_limit``), the UR3e joint speed limits enforced on every command, and
a check of every reading (dropouts, spikes, non-finite values, a frozen encoder, a robot not
following: :mod:`hybrid_assembly.deployment.sensor_guard`), each fault held, rejected or
ending the episode as ``sensor_fault``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from hybrid_assembly.deployment import bundle as bundle_lib
from hybrid_assembly.deployment.reports import EpisodeLog, VideoRecorder, plot_policy
from hybrid_assembly.deployment.robots import CONTROL_HZ, FixtureCalibration, MuJoCoRobot, Robot, ToolSetup, URRtdeRobot
from hybrid_assembly.deployment.sensor_guard import SensorGuard, SensorGuardConfig
from hybrid_assembly.envs import cell
from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.imitation import guidance
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import rollout


@dataclasses.dataclass(frozen=True)
class DeployConfig:
    """What the deployment side expects of a bundle, and its extra safety limits."""

    control_hz: float = CONTROL_HZ
    """Servo rate of the robot [Hz]."""
    policy_hz: float = 20.0
    """Policy rate [Hz]."""
    action_space: str | None = None
    """Required action space (None: accept the bundle's)."""
    gains: action_spaces.GainRanges | None = action_spaces.GainRanges()
    """Controller ranges the robot side is set up for (None: accept the bundle's)."""
    model_sha256: str | None = None
    """Digest of the robot model the wrapper drives (None: the model the bundle's scene builds)."""
    task: str | None = None
    """The task of the cell this deployment drives (``envs.names()``; None: the bundle's own).
    A policy of another task is refused: it can only start a run of this one
    (``train --set init_policy=BUNDLE``)."""
    hard_force_limit: float = 45.0
    """Measured force that stops the arm at once [N]."""
    hard_torque_limit: float = 4.5
    """Measured torque that stops the arm at once [N m]."""
    max_steps: int | None = None
    """Policy steps per episode (None: the bundle's episode length)."""
    sensors: SensorGuardConfig | None = None
    """Thresholds of the checks of every joint and wrench reading
    (:mod:`hybrid_assembly.deployment.sensor_guard`); None: the bundle env's ``sensor_guard``,
    the thresholds the env's own checks use when it injects faults."""
    fixture: FixtureCalibration | None = None
    """The fixture's measured pose in the robot base frame (None: the model's, as in training)."""


def check_bundle(b: bundle_lib.Bundle, cfg: DeployConfig) -> None:
    """Refuse a bundle that does not fit this deployment; the message names every difference."""
    env_cfg = b.env_config
    diffs = []
    if abs(1.0 / env_cfg.control_dt - cfg.control_hz) > 1e-6:
        diffs.append(f"control rate: bundle {1.0 / env_cfg.control_dt:g} Hz, robot {cfg.control_hz:g} Hz")
    if abs(1.0 / env_cfg.policy_dt - cfg.policy_hz) > 1e-6:
        diffs.append(f"policy rate: bundle {1.0 / env_cfg.policy_dt:g} Hz, wrapper {cfg.policy_hz:g} Hz")
    if cfg.action_space is not None and env_cfg.action_space != cfg.action_space:
        diffs.append(f"action space: bundle {env_cfg.action_space}, wrapper {cfg.action_space}")
    if cfg.gains is not None and env_cfg.gains != cfg.gains:
        fields = [f.name for f in dataclasses.fields(cfg.gains) if getattr(cfg.gains, f.name) != getattr(env_cfg.gains, f.name)]
        diffs.append(f"controller ranges differ in {fields}")
    task = env_cfg.task
    if cfg.task is not None and cfg.task != task:
        diffs.append(f"task: the bundle is a {task} policy, this cell is {cfg.task} (another task's policy can only "
                     f"initialise training: train --task {cfg.task} --set init_policy=BUNDLE)")
    if b.meta.get("model_sha256") is not None:
        want = cfg.model_sha256 or cell.model_digest(env_cfg.scene)
        if b.meta["model_sha256"] != want:
            diffs.append("robot model: the bundle was trained on a different MJCF (model_sha256 differs)")
    if diffs:
        raise bundle_lib.BundleError("bundle refused: " + "; ".join(diffs))


Actor = Callable[[np.ndarray, int], np.ndarray]
"""``actor(obs, step) -> action``: what acts in an episode instead of the bundle's policy."""


@dataclasses.dataclass(frozen=True)
class ActionLimits:
    """What every action must satisfy before its gains reach the controller."""

    max_change: float | None = None
    """Largest change of any action dimension from one policy step to the next (action units:
    the box is [-1, 1], so 0.5 takes a quarter of a gain's range per 50 ms step); None: no
    limit (deployment; robot training sets one)."""

    def __post_init__(self):
        if self.max_change is not None and not 0.0 < self.max_change <= 2.0:
            raise ValueError(f"max_change must be in (0, 2], got {self.max_change}")


def guard_action(action: np.ndarray, last: np.ndarray, limits: ActionLimits = ActionLimits()) -> tuple[np.ndarray, int]:
    """``(safe, code)``: the action the controller may get and why it differs from ``action``
    (``code`` bits of :data:`~hybrid_assembly.deployment.reports.FAILSAFE_BITS`). A non-finite
    action is held back whole (the last action repeats: 512); entries outside [-1, 1] are
    clipped (1024); with ``limits.max_change`` the change from ``last`` is clipped to it (2048).
    ``last`` is what the previous step executed, itself guarded, so ``safe`` is always finite."""
    action = np.asarray(action, np.float64)
    last = np.asarray(last, np.float64)
    code = 0
    if action.shape != last.shape or not np.all(np.isfinite(action)):
        return last.astype(np.float32), 512
    if np.any(np.abs(action) > 1.0):
        action, code = np.clip(action, -1.0, 1.0), code | 1024
    if limits.max_change is not None:
        lim = np.clip(action, last - limits.max_change, last + limits.max_change)
        if np.any(lim != action):
            action, code = lim, code | 2048
    return action.astype(np.float32), code


# ----------------------------------------------------------------------------- the wrapper


@dataclasses.dataclass(frozen=True)
class _Programs:
    """A bundle's env (its deployed world) and the jitted pieces of a policy step that run on it."""

    bundle: bundle_lib.Bundle  # kept so the id that keys the cache stays this bundle's
    env: env_lib.InsertionEnv
    policy_step: Callable
    observe_step: Callable
    gains_of: Callable
    tick: Callable
    seated: Callable
    measure: Callable


_PROGRAMS: dict[int, _Programs] = {}


def _programs(b: bundle_lib.Bundle) -> _Programs:
    """Built once per bundle object: every Deployer of it (one per robot, per stress condition
    of the same world, per session) shares the env and the traced, compiled functions."""
    if id(b) in _PROGRAMS:
        return _PROGRAMS[id(b)]
    env = env_lib.InsertionEnv(b.world_config)
    cfg, space = env.config, env.action_space
    lead = float(b.meta.get("lead", 1.0))
    fw, pol, ref, n, clip = b.framework, b.skill, b.reference, b.subgoal_every, b.subgoal_clip

    def observe_step(kin, raw, calib, target, last_action, step, wrench):
        meas = env.measure(kin, raw, calib)
        target = guidance.next_target(fw, pol, ref, n, lead, step, meas.p, target, clip=clip)
        obs = env.observe(target, meas.p, wrench, meas.p_dot, step, last_action)
        return obs, target, meas

    def gains_of(action, obs):  # the bundle's base rule (env.force_yield) reads the observation
        return action_spaces.action_to_gains(space, cfg.gains, env_lib.applied_action(cfg, action, obs))

    def policy_step(kin, raw, calib, target, last_action, step, wrench):
        obs, target, meas = observe_step(kin, raw, calib, target, last_action, step, wrench)
        action = b.act(obs)  # tanh: already in [-1, 1]
        return obs, action, gains_of(action, obs), target, meas

    def tick(kin, raw, tick_state, gains, target, calib):
        return env.control_tick(kin, raw, tick_state, gains, target, calib)

    _PROGRAMS[id(b)] = _Programs(b, env, jax.jit(policy_step), jax.jit(observe_step), jax.jit(gains_of), jax.jit(tick),
                                 jax.jit(env.seated), jax.jit(env.measure))
    return _PROGRAMS[id(b)]


class Deployer:
    """Runs a bundle on a :class:`Robot` at 500 Hz control / 20 Hz policy (see module doc)."""

    def __init__(self, b: bundle_lib.Bundle, robot: Robot | None = None, config: DeployConfig = DeployConfig()):
        check_bundle(b, config)
        self.bundle, self.config = b, config
        prog = _programs(b)
        self.env = prog.env
        m = self.env.mj_model
        self.robot = robot if robot is not None else MuJoCoRobot(m)
        self._kin = mujoco.MjData(m)
        self._fk_now = mujoco.MjData(m)
        self._flange = m.site("flange").id
        self._space = self.env.action_space
        self._policy_step, self._tick, self._seated = prog.policy_step, prog.tick, prog.seated
        self._observe_step, self._gains_of, self._measure = prog.observe_step, prog.gains_of, prog.measure
        cfg = self.env.config
        self.guard = SensorGuard(config.sensors if config.sensors is not None else cfg.sensor_guard)
        self._fixture_body = m.body("fixture").id
        self.fixture = config.fixture  # None: the model's fixture pose, as in training
        self.tool = ToolSetup.of_model(m)
        self.robot.configure(self.tool)

    def start_joints(self, p0: np.ndarray) -> np.ndarray:
        """Joints that put the part at task pose ``p0``, in the calibrated task frame."""
        fx = None if self.fixture is None else (np.asarray(self.fixture.position), self.fixture.matrix)
        return self.env.solve_ik_cpu(p0, fixture=fx)

    # -- kinematics ----------------------------------------------------------------
    def flange_rotation(self, q: np.ndarray) -> np.ndarray:
        """World orientation of the flange (sensor) frame at joints ``q`` (forward kinematics)."""
        m, d = self.env.mj_model, self._fk_now
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        return d.site_xmat[self._flange].reshape(3, 3).copy()

    def _raw_sensor(self, wrench: np.ndarray, q: np.ndarray) -> np.ndarray:
        """A reading in the sensor convention MuJoCo's F/T sensor uses (the wrist's force on the
        tool, sensor frame). A base-frame external TCP wrench (UR) is rotated with the flange
        orientation at the joints ``q`` it was read with."""
        if self.robot.wrench_frame == "sensor":
            return np.asarray(wrench, float)
        r = self.flange_rotation(q)
        return np.concatenate([-(r.T @ wrench[:3]), -(r.T @ wrench[3:])])

    def _kinematics(self, q_fk, q, qd) -> env_lib.Kinematics:
        """Forward kinematics of the joints ``q_fk`` (one 2 ms cycle old, as in training) with
        the joint readings ``q``, ``qd``."""
        m, d = self.env.mj_model, self._kin
        d.qpos[:] = q_fk
        mujoco.mj_kinematics(m, d)
        if self.fixture is not None:  # the task frame where the cell's calibration puts it
            d.xpos[self._fixture_body] = self.fixture.position
            d.xmat[self._fixture_body] = self.fixture.matrix.reshape(-1)
        return env_lib.Kinematics.from_mujoco(d, q, qd)

    def true_pose(self) -> np.ndarray | None:
        """L's true pose in the task frame where the robot is simulated (None on hardware)."""
        if not isinstance(self.robot, MuJoCoRobot):
            return None
        return np.asarray(self.env.true_pose(env_lib.Kinematics.from_mujoco(self.robot.data)))

    # -- one episode -----------------------------------------------------------------
    def run_episode(self, q0: np.ndarray, max_steps: int | None = None, video: VideoRecorder | None = None,
                    actor: Actor | None = None, limits: ActionLimits = ActionLimits()) -> EpisodeLog:
        """Reset to joints ``q0`` and run the policy until seated, stopped, or ``max_steps``
        (``video``: one frame per policy step, simulated robot only). ``actor(obs, step)``
        acts instead of the bundle's deterministic policy (robot training's learner); every
        action passes :func:`guard_action` with ``limits`` before its gains reach the controller.

        Any exception on the way, Ctrl-C included, stops the robot first; the exception then
        propagates with the episode's log up to that point as its ``episode_log`` attribute
        (outcome ``robot_error`` or ``interrupted``)."""
        ep = _Episode(self)
        try:
            return ep.run(q0, max_steps, video, actor, limits)
        except BaseException as e:
            try:
                self.robot.stop()
            finally:
                outcome = "interrupted" if isinstance(e, KeyboardInterrupt) else "robot_error"
                e.episode_log = ep.log(outcome, f"{type(e).__name__}: {e}")
            raise


class _Episode:
    """The state of one deployed episode (what its log is built from, also when it is cut short)."""

    def __init__(self, dep: Deployer):
        self.dep = dep
        self.logs = {k: [] for k in ("pose", "pose_error", "wrench", "target", "kp_pos", "kp_force", "s", "failsafe",
                                     "obs", "action", "p_cmd", "wrench_mean")}
        self.sent, self.peak_f, self.peak_t, self.success_step = [], 0.0, 0.0, None
        self.final_obs = self.final_pose = None
        self.guarded = {"rejected_actions": 0, "clipped_actions": 0, "rate_limited_steps": 0}

    def log(self, outcome: str, fault: str | None) -> EpisodeLog:
        dep, cfg, logs = self.dep, self.dep.env.config, self.logs
        n = len(logs["pose"])
        summary = {"outcome": outcome, "success": outcome == "seated",
                   "time_to_insert_s": self.success_step * cfg.policy_dt if self.success_step else None, "steps": n,
                   "peak_force_n": self.peak_f, "peak_torque_nm": self.peak_t,
                   "ik_refusals": int(sum(1 for c in logs["failsafe"] if c & 1)),
                   "speed_limited_steps": int(sum(1 for c in logs["failsafe"] if c & 2)),
                   "fault": fault, "sensor_faults": dict(dep.guard.counts), "overruns": int(dep.robot.overruns),
                   **self.guarded}
        if n == 0:
            z = np.zeros((0, 6))
            arr = {k: z for k in logs}
            arr.update(failsafe=np.zeros(0, int), obs=np.zeros((0, dep.env.observation_size)),
                       action=np.zeros((0, dep._space.size)))
        else:
            arr = {k: np.stack(v) for k, v in logs.items()}
        return EpisodeLog(time=np.arange(1, n + 1) * cfg.policy_dt,
                          q_targets=np.asarray(self.sent) if self.sent else np.zeros((0, 6)), summary=summary,
                          final_obs=self.final_obs, final_pose=self.final_pose, **arr)

    def run(self, q0, max_steps, video, actor=None, limits=None) -> EpisodeLog:
        dep = self.dep
        cfg = dep.env.config
        steps = max_steps or dep.config.max_steps or cfg.episode_length
        speed = np.asarray(cfg.failsafe.speed_limit)
        dt = cfg.control_dt
        robot = dep.robot
        robot.reset(np.asarray(q0, float))
        q, qd = robot.read_joints()
        first = dep.guard.reset(q, qd, robot.read_wrench(), robot.read_stamp())
        if first.stop is not None:  # nothing sensible to start from: stop before any command
            robot.stop()
            return self.log("sensor_fault", first.stop)
        unsafe = robot.safety_fault()
        if unsafe is not None:
            robot.stop()
            return self.log("robot_safety", unsafe)
        q_fk = q.copy()
        # MuJoCo's sensor is zeroed here in software, as the env does at reset; ur-rtde zeroes the
        # real sensor in Robot.reset (zeroFtSensor), so its readings arrive zeroed.
        raw = jnp.asarray(dep._raw_sensor(first.wrench, q))
        calib = env_lib.SensorCalibration.zeroed(raw if robot.wrench_frame == "sensor" else None)
        kin = dep._kinematics(q_fk, q, qd)
        meas0 = dep.env.measure(kin, raw, calib)
        tick = env_lib.TickState.start(meas0.p, q)
        target = jnp.zeros(6)
        last_action = jnp.zeros(dep._space.size)
        logs, sent = self.logs, self.sent
        outcome, fault = "timeout", None
        w_mean = meas0.wrench  # the step-mean wrench the observation carries (env.step averages likewise)
        limits = limits or ActionLimits()
        for step in range(steps):
            if actor is None:
                obs, action, gains, target, meas = dep._policy_step(kin, raw, calib, target, last_action,
                                                                    jnp.asarray(step, jnp.int32), w_mean)
            else:
                obs, target, meas = dep._observe_step(kin, raw, calib, target, last_action,
                                                      jnp.asarray(step, jnp.int32), w_mean)
                action = actor(np.asarray(obs), step)
            safe, code = guard_action(np.asarray(action), np.asarray(last_action), limits)
            for bit, k in ((512, "rejected_actions"), (1024, "clipped_actions"), (2048, "rate_limited_steps")):
                self.guarded[k] += bool(code & bit)
            if actor is not None or code:  # what the controller gets is the guarded action's gains
                action = jnp.asarray(safe, jnp.float32)
                gains = dep._gains_of(action, obs)
            w_sum = np.zeros(6)
            for _ in range(cfg.n_substeps):
                q_prev = np.asarray(tick.q_target, float)
                out = dep._tick(kin, raw, tick, gains, target, calib)
                tick = out.state
                # one transfer per tick for what the robot side reads of it
                w, ik_ok, jvel_limited, violated, q_cmd = jax.device_get(
                    (out.wrench, out.ik_ok, out.jvel_limited, out.violated, tick.q_target))
                w = np.asarray(w)
                w_sum += w
                f_n, t_n = float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:]))
                self.peak_f, self.peak_t = max(self.peak_f, f_n), max(self.peak_t, t_n)
                code |= (0 if ik_ok else 1) | (2 if jvel_limited else 0) | (4 if violated else 0)
                if f_n > dep.config.hard_force_limit or t_n > dep.config.hard_torque_limit:
                    robot.stop()
                    code |= 8
                    outcome = "hard_limit"
                    break
                q_cmd = np.asarray(q_cmd, float)
                # UR3e joint speed limits, enforced again on what is sent (against the last command,
                # as the fail-safe does; a no-op unless something upstream is wrong).
                q_cmd = q_prev + np.clip(q_cmd - q_prev, -speed * dt, speed * dt)
                if not SensorGuard.command_ok(q_cmd):
                    robot.stop()
                    code |= 64
                    outcome, fault = "sensor_fault", "non-finite joint command (not sent)"
                    break
                robot.send_joint_targets(q_cmd)
                sent.append(q_cmd)
                tick = tick.replace(q_target=np.asarray(q_cmd, np.float32))  # as jnp.asarray rounds it, no transfer
                q_fk = q
                unsafe = robot.safety_fault()
                if unsafe is not None:
                    robot.stop()
                    code |= 256
                    outcome, fault = "robot_safety", unsafe
                    break
                q_read, qd_read = robot.read_joints()
                chk = dep.guard.check(q_read, qd_read, robot.read_wrench(), q_cmd, q_prev, robot.read_stamp())
                code |= chk.code
                if chk.stop is not None:
                    robot.stop()
                    outcome, fault = "sensor_fault", chk.stop
                    break
                q, qd = chk.q, chk.qd
                kin = dep._kinematics(q_fk, q, qd)
                raw = np.asarray(dep._raw_sensor(chk.wrench, q), np.float32)
            last_action = action
            w_mean = jnp.asarray(w_sum / cfg.n_substeps, jnp.float32)
            if video is not None and isinstance(robot, MuJoCoRobot):
                video.capture(robot.data)
            p_e = np.asarray(env_lib.spatial.pose_error(target, meas.p))
            for k, v in (("pose", meas.p), ("pose_error", p_e), ("wrench", meas.wrench), ("target", target),
                         ("kp_pos", gains.kp_pos), ("kp_force", gains.kp_force), ("s", gains.s), ("failsafe", code),
                         ("obs", obs), ("action", action), ("p_cmd", tick.ctrl.p_cmd), ("wrench_mean", w_mean)):
                logs[k].append(np.asarray(v))
            if outcome in ("hard_limit", "sensor_fault", "robot_safety"):
                break
            if bool(tick.stopped):
                outcome = "force_failsafe"
                robot.stop()
                break
            tp = dep.true_pose()
            pose_now = tp if tp is not None else np.asarray(dep._measure(kin, raw, calib).p)
            if bool(dep._seated(jnp.asarray(pose_now, jnp.float32))[0]):  # the env's own criterion
                outcome, self.success_step = "seated", step + 1
                break
        if logs["obs"]:  # what follows the last step: the next observation (learning bootstraps from it)
            nxt, _, meas = dep._observe_step(kin, raw, calib, target, last_action,
                                             jnp.asarray(len(logs["obs"]), jnp.int32), w_mean)
            self.final_obs, self.final_pose = np.asarray(nxt), np.asarray(meas.p)
        return self.log(outcome, fault)


def deployers(bundle_path: pathlib.Path, world: dict | None = None, *, robot: str = "mujoco",
              host: str = "192.168.1.10", task: str | None = None, fixture: pathlib.Path | None = None,
              compare: pathlib.Path | None = None) -> tuple[Deployer, Deployer | None]:
    """``deploy run``'s deployers, built before any motion: the bundle at ``bundle_path`` on a
    cell with env config ``world`` (``--set`` pairs), driving the simulated UR3e (``robot``
    ``"mujoco"``) or the arm at ``host`` (``"ur-rtde"``) on the cell of ``task`` (default: the
    bundle's), the fixture where the calibration file ``fixture`` puts it; and the bundle at
    ``compare`` (same task, same settings, its own simulated robot) or None.

    A setup error (a bad bundle or file, ur-rtde missing, the robot unreachable) raises
    ``ValueError`` (a :class:`~hybrid_assembly.deployment.bundle.BundleError` is one) or ``OSError``."""
    try:
        b = bundle_lib.load(bundle_path).with_world(world or {})
        calib = FixtureCalibration.load(fixture) if fixture is not None else None
        arm = URRtdeRobot(host) if robot == "ur-rtde" else None
        task = task or b.env_config.task  # the compared policy must be one of the same task
        dep = Deployer(b, arm, DeployConfig(fixture=calib, task=task))
        other = Deployer(bundle_lib.load(compare), config=dep.config) if compare is not None else None
    except RuntimeError as e:  # ur-rtde missing or the robot unreachable: a setup error, before any motion
        raise ValueError(str(e)) from None
    return dep, other


def run_episodes(dep: Deployer, starts: np.ndarray, out: pathlib.Path, max_steps: int | None = None,
                 video: pathlib.Path | None = None, compare: Deployer | None = None, meta: dict | None = None,
                 log=print) -> dict:
    """``deploy run``: one episode per start pose (task frame, reached by IK), each logged to
    ``out/episode_NNN.npz`` and ``out/episode_NNN.txt`` (:meth:`EpisodeLog.report`, printed for
    every episode that did not seat); ``out/summary.json`` and ``out/fig8.png`` (the first
    episode, beside ``compare``'s from the same start if given); ``video`` films the first episode.

    The robot is closed (:meth:`Robot.close`) on every way out, errors and Ctrl-C included; an
    episode cut short by one is logged and reported before the exception propagates."""
    import time

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summaries, first = [], None

    def record(i, p0, ep, wall):
        ep.save(out / f"episode_{i:03d}.npz")
        (out / f"episode_{i:03d}.txt").write_text(ep.report(f"episode {i}") + "\n")
        s = {**ep.summary, "episode": i, "start_pose": [float(v) for v in p0], "wall_s": wall}
        summaries.append(s)
        return s

    try:
        for i, p0 in enumerate(starts):
            q0 = dep.start_joints(p0)
            rec = VideoRecorder(dep.env.mj_model, video) if (video is not None and i == 0) else None
            t0 = time.perf_counter()
            try:
                ep = dep.run_episode(q0, max_steps, video=rec)
            except BaseException as e:
                if getattr(e, "episode_log", None) is not None:
                    record(i, p0, e.episode_log, time.perf_counter() - t0)
                    log(e.episode_log.report(f"episode {i}"))
                    log(f"  logged to {out / f'episode_{i:03d}.txt'}")
                raise
            s = record(i, p0, ep, time.perf_counter() - t0)
            first = first or ep
            t_ins = f"{s['time_to_insert_s']:.2f} s" if s["time_to_insert_s"] else "-"
            log(f"  episode {i}: {s['outcome']:<14} time to insert {t_ins:>7}  peak force {s['peak_force_n']:.1f} N  "
                f"peak torque {s['peak_torque_nm']:.2f} N m  ({s['wall_s']:.1f} s wall)")
            if not s["success"]:
                log("\n".join("    " + line for line in ep.report(f"episode {i}").splitlines()[1:]))
            if rec is not None:
                log(f"  wrote {rec.write()}")
        cols = [("policy", first)]
        if compare is not None:
            cols = [("compared", compare.run_episode(compare.start_joints(starts[0]), max_steps)), ("policy", first)]
    finally:
        dep.robot.close()
        if compare is not None:
            compare.robot.close()
        if summaries:
            summary = {**(meta or {}), "success_rate": float(np.mean([s["success"] for s in summaries])),
                       "episodes": summaries}
            (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot_policy(out / "fig8.png", cols)
    return summary


# ----------------------------------------------------------------------------- start poses, video, eval


def sample_start_poses(env_cfg, n: int, seed: int = 0) -> np.ndarray:
    """``n`` start poses from the paper's distribution (uniform around ``start_pose``)."""
    rng = np.random.default_rng(seed)
    half = np.asarray(env_cfg.start_range)
    return np.asarray(env_cfg.start_pose) + rng.uniform(-half, half, (n, 6))


def make_mjx_evaluate(b: bundle_lib.Bundle, noise: bool = False):
    """Jitted ``evaluate(keys) -> dict`` of the bundle's policy in the MJX env (the training
    side of the sim-to-sim check): success, time to insert, peak force per episode."""
    from hybrid_assembly import envs

    cfg = b.world_config
    if not noise:
        cfg = dataclasses.replace(cfg, ft_noise_std=(0.0, 0.0))
    base = envs.load(cfg.task, config=cfg)
    genv = guidance.GuidedEnv(base, b.framework, policy=b.skill, reference=None if b.reference is None else np.asarray(b.reference),
                              subgoal_every=b.subgoal_every, lead=b.meta.get("lead"), subgoal_clip=b.subgoal_clip)

    v_reset, v_step = jax.vmap(genv.reset), jax.vmap(genv.step)

    def evaluate(keys):
        s0 = v_reset(keys)
        stats = rollout.run_episodes(v_step, lambda s: b.act(s.obs), s0, cfg.episode_length)
        return {"success": stats.success, "steps": stats.steps.astype(jnp.int32), "peak_force": stats.peak_force,
                "q0": s0.pipeline_state.data.qpos}

    return jax.jit(evaluate), base


def sim_to_sim(b: bundle_lib.Bundle, episodes: int, seed: int = 0, log=print) -> tuple[list[dict], dict]:
    """The same start poses in the MJX env and in the CPU wrapper; per-episode rows and a summary."""
    evaluate, base = make_mjx_evaluate(b)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    log(f"MJX: {episodes} episodes ...")
    mj = jax.device_get(evaluate(keys))
    dep = Deployer(b)
    rows = []
    for i in range(episodes):
        ep = dep.run_episode(np.asarray(mj["q0"][i]))
        rows.append({"episode": i, "mjx_success": bool(mj["success"][i]),
                     "mjx_time_s": float(mj["steps"][i]) * base.dt if mj["success"][i] else None,
                     "mjx_peak_force_n": float(mj["peak_force"][i]), "cpu_success": ep.summary["success"],
                     "cpu_time_s": ep.summary["time_to_insert_s"], "cpu_peak_force_n": ep.summary["peak_force_n"],
                     "cpu_outcome": ep.summary["outcome"]})
        log(f"  episode {i}: MJX {'seated' if rows[-1]['mjx_success'] else 'not seated'}, CPU {ep.summary['outcome']}")

    def agg(prefix):
        succ = [r[f"{prefix}_success"] for r in rows]
        times = [r[f"{prefix}_time_s"] for r in rows if r[f"{prefix}_time_s"] is not None]
        return {"success_rate": float(np.mean(succ)), "time_to_insert_s": float(np.mean(times)) if times else None,
                "peak_force_n": float(np.mean([r[f"{prefix}_peak_force_n"] for r in rows])),
                "max_peak_force_n": float(np.max([r[f"{prefix}_peak_force_n"] for r in rows]))}

    return rows, {"mjx": agg("mjx"), "cpu_mujoco": agg("cpu"), "episodes": episodes}
