"""Deployment: replay an exported bundle on the UR3e at its real rates, CPU only.

The wrapper runs the *same* ``jnp`` functions as training, jitted for the CPU: the
framework's target rule (:func:`hybrid_assembly.imitation.guidance.next_target`), the observation
(``LInsertion.observe``), the actor (:meth:`hybrid_assembly.deployment.bundle.Bundle.act`) and the 2 ms
controller tick with IK and fail-safe (:meth:`LInsertion.control_tick`). Kinematics come
from native MuJoCo forward kinematics of the robot's joint readings (on hardware, the same
model is the robot's FK); as in training, each tick sees kinematics one 2 ms cycle old.

A :class:`Robot` reads joints and the wrist wrench and takes a joint target every 2 ms.
:class:`MuJoCoRobot` simulates the UR3e in native MuJoCo; :class:`URRtdeRobot` drives the real
arm through ``ur-rtde`` (``servoJ`` at 500 Hz, TCP force from RTDE, F/T zeroed at reset). The
hardware class has only been run against a recording stand-in of the ``ur-rtde`` interfaces
(tests), never on a robot.

Safety on top of the training fail-safe: a hard wrench limit that stops the arm at once and
ends the episode (``hard_limit``), the UR3e joint speed limits enforced on every command, and
a check of every reading (dropouts, spikes, non-finite values, a frozen encoder, a robot not
following: :mod:`hybrid_assembly.deployment.sensor_guard`), each fault held, rejected or
ending the episode as ``sensor_fault``.
"""

from __future__ import annotations

import abc
import dataclasses
import json
import pathlib
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from hybrid_assembly.deployment import bundle as bundle_lib
from hybrid_assembly.deployment.sensor_guard import SensorGuard, SensorGuardConfig
from hybrid_assembly.envs.l_insertion import env as env_lib
from hybrid_assembly.envs.l_insertion import scene as scene_lib
from hybrid_assembly.imitation import guidance
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import rollout


@dataclasses.dataclass(frozen=True)
class DeployConfig:
    """What the deployment side expects of a bundle, and its extra safety limits."""

    control_hz: float = 500.0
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
    task = type(env_cfg.scene).task
    if cfg.task is not None and cfg.task != task:
        diffs.append(f"task: the bundle is a {task} policy, this cell is {cfg.task} (another task's policy can only "
                     f"initialise training: train --task {cfg.task} --set init_policy=BUNDLE)")
    if b.meta.get("model_sha256") is not None:
        want = cfg.model_sha256 or scene_lib.model_digest(env_cfg.scene)
        if b.meta["model_sha256"] != want:
            diffs.append("robot model: the bundle was trained on a different MJCF (model_sha256 differs)")
    if diffs:
        raise bundle_lib.BundleError("bundle refused: " + "; ".join(diffs))


# ----------------------------------------------------------------------------- robots


class Robot(abc.ABC):
    """The hardware interface the wrapper needs (one 2 ms servo cycle per ``send_joint_targets``)."""

    wrench_frame: str = "sensor"
    """Frame of :meth:`read_wrench`: 'sensor' (raw F/T reading, MuJoCo's convention: the force the
    wrist exerts on the tool) or 'base' (external wrench on the TCP in the robot base frame, UR's)."""

    @abc.abstractmethod
    def reset(self, q0: np.ndarray) -> None:
        """Move to joint configuration ``q0`` and zero the F/T sensor."""

    @abc.abstractmethod
    def read_joints(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions [rad] and velocities [rad/s]."""

    @abc.abstractmethod
    def read_wrench(self) -> np.ndarray:
        """Force [N] and torque [N m] at the flange, in :attr:`wrench_frame`."""

    @abc.abstractmethod
    def send_joint_targets(self, q: np.ndarray) -> None:
        """Command joint targets for the next 2 ms cycle (blocks for the cycle)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop motion now."""

    def read_stamp(self) -> float | None:
        """Time stamp of the latest readings (a new value per fresh packet), or None where the
        interface gives none (then dropouts cannot be told from a steady state)."""
        return None

    def configure(self, tool: ToolSetup) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Tell the robot what it carries (TCP and payload) before the first episode; the
        simulated robot's model already has them."""

    def safety_fault(self) -> str | None:
        """Why the robot's own safety system forbids motion now (a protective or emergency stop,
        a safety fault, repeated control-cycle overruns), or None. Checked every 2 ms cycle."""
        return None

    @property
    def overruns(self) -> int:
        """Control cycles that took longer than their period so far (0 where not timed)."""
        return 0

    def close(self) -> None:
        """Stop and release the robot: called on every exit of a session, errors and Ctrl-C included."""
        self.stop()


@dataclasses.dataclass(frozen=True)
class ToolSetup:
    """What the robot carries, from the bundle's scene: the tool centre point (the part frame
    in the flange frame, UR's pose vector ``[x, y, z, rx, ry, rz]``, metres and a rotation vector)
    and the payload (mass [kg], centre of gravity in the flange frame [m])."""

    tcp: tuple[float, ...]
    payload_kg: float
    cog: tuple[float, float, float]

    @classmethod
    def of_model(cls, model: mujoco.MjModel) -> ToolSetup:
        """From the robot model: the nominal part frame (site ``part_nominal``, the grasp the
        policy was trained with) and the bodies below the flange (gripper and part)."""
        d = mujoco.MjData(model)
        mujoco.mj_forward(model, d)
        fl, part = model.site("flange").id, model.site("part_nominal").id
        r_fl = d.site_xmat[fl].reshape(3, 3)
        pos = r_fl.T @ (d.site_xpos[part] - d.site_xpos[fl])
        rel = r_fl.T @ d.site_xmat[part].reshape(3, 3)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rel.reshape(-1))
        rotvec = np.zeros(3)
        mujoco.mju_quat2Vel(rotvec, quat, 1.0)
        tool = model.site_bodyid[fl]
        mass = float(model.body_subtreemass[tool])
        cog = r_fl.T @ (d.subtree_com[tool] - d.site_xpos[fl]) if mass > 0 else np.zeros(3)
        return cls(tcp=tuple(float(v) for v in np.concatenate([pos, rotvec])), payload_kg=mass,
                   cog=tuple(float(v) for v in cog))


@dataclasses.dataclass(frozen=True)
class FixtureCalibration:
    """Where the fixture (the task frame) is in the robot's base frame, as measured in the cell.

    Training uses the model's constant; on a real cell the fixture is wherever it was bolted
    down, so ``deploy run --fixture FILE`` gives its measured pose: a JSON object
    ``{"position": [x, y, z], "quaternion": [w, x, y, z]}`` (metres; or ``"rpy": [roll, pitch,
    yaw]`` in radians, fixed axes x-y-z, instead of the quaternion). Everything the robot
    believes about the task (measured pose, IK of the start pose and of every command) then
    uses it; in simulation a calibration that differs from the model's is a mis-measured fixture.
    """

    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    """Unit quaternion ``w, x, y, z``."""

    def __post_init__(self):
        pos, q = np.asarray(self.position, float), np.asarray(self.quaternion, float)
        if pos.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(pos)) and np.all(np.isfinite(q))):
            raise ValueError("fixture calibration: position needs 3 finite numbers and quaternion 4")
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise ValueError(f"fixture calibration: the quaternion must have unit norm, got {np.linalg.norm(q):.4f}")
        if np.linalg.norm(pos) > 2.0:
            raise ValueError(f"fixture calibration: position {pos.tolist()} is {np.linalg.norm(pos):.2f} m from the "
                             f"base, beyond any UR3e reach (metres expected, not millimetres)")

    @property
    def matrix(self) -> np.ndarray:
        q = np.asarray(self.quaternion, float)
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, q / np.linalg.norm(q))
        return m.reshape(3, 3)

    @classmethod
    def load(cls, path: pathlib.Path) -> FixtureCalibration:
        """Read and check a calibration file (errors name the file and the problem)."""
        path = pathlib.Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"fixture calibration {path}: no such file") from None
        except json.JSONDecodeError as e:
            raise ValueError(f"fixture calibration {path}: not JSON ({e})") from None
        if not isinstance(data, dict) or "position" not in data or ("quaternion" in data) == ("rpy" in data):
            raise ValueError(f"fixture calibration {path}: needs 'position' and one of 'quaternion' or 'rpy'")
        unknown = set(data) - {"position", "quaternion", "rpy", "comment"}
        if unknown:
            raise ValueError(f"fixture calibration {path}: unknown keys {sorted(unknown)}")
        if "rpy" in data:
            rpy = np.asarray(data["rpy"], float)
            if rpy.shape != (3,):
                raise ValueError(f"fixture calibration {path}: rpy needs 3 angles")
            quat = np.zeros(4)
            mujoco.mju_euler2Quat(quat, rpy, "XYZ")
        else:
            quat = np.asarray(data["quaternion"], float)
        try:
            return cls(position=tuple(float(v) for v in data["position"]), quaternion=tuple(float(v) for v in quat))
        except (ValueError, TypeError) as e:
            raise ValueError(f"{path}: {e}") from None

    @classmethod
    def of_model(cls, model: mujoco.MjModel) -> FixtureCalibration:
        """The fixture pose the model (and training) has."""
        d = mujoco.MjData(model)
        mujoco.mj_kinematics(model, d)
        b = model.body("fixture").id
        return cls(position=tuple(float(v) for v in d.xpos[b]), quaternion=tuple(float(v) for v in d.xquat[b]))


class MuJoCoRobot(Robot):
    """The UR3e in native MuJoCo (CPU): position servos, a wrist F/T sensor, 2 ms steps."""

    wrench_frame = "sensor"

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.data = mujoco.MjData(model)
        self._f = int(model.sensor_adr[model.sensor("ft_force").id])
        self._t = int(model.sensor_adr[model.sensor("ft_torque").id])
        self.stopped = False

    def reset(self, q0):
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.ctrl[:] = q0
        mujoco.mj_forward(self.model, self.data)
        self.stopped = False

    def read_joints(self):
        return self.data.qpos.copy(), self.data.qvel.copy()

    def read_wrench(self):
        d = self.data
        return np.concatenate([d.sensordata[self._f:self._f + 3], d.sensordata[self._t:self._t + 3]])

    def send_joint_targets(self, q):
        if not self.stopped:
            self.data.ctrl[:] = q
        mujoco.mj_step(self.model, self.data)

    def read_stamp(self):
        return float(self.data.time)

    def stop(self):
        self.data.ctrl[:] = self.data.qpos
        self.stopped = True


class URRtdeRobot(Robot):
    """A UR3e through ``ur-rtde`` (optional extra ``[ur]``); NOT run on hardware yet.

    ``servoJ(q, 0, 0, 1 / control_hz, lookahead, gain)`` every cycle, paced with ``initPeriod`` /
    ``waitPeriod``; joints from ``getActualQ`` / ``getActualQd``; the wrench from
    ``getActualTCPForce`` (base frame, TCP set to the flange); ``zeroFtSensor`` at reset.
    ``control`` and ``receive`` may be injected (tests pass a recording stand-in), and so may
    ``clock`` (seconds, monotonic).

    The habits of real UR drivers: :meth:`configure` sets the TCP and payload of the bundle's
    grasp (``setTcp``, ``setPayload``); :meth:`safety_fault` reads the protective and emergency
    stops and the safety status bits every cycle; every cycle is timed from one ``initPeriod``
    to the next, a cycle longer than ``overrun_tolerance`` periods counts as an overrun, and
    ``max_overruns`` of them in a row stop the arm; :meth:`close` (``servoStop``,
    ``stopScript``, ``disconnect`` of both interfaces) runs on every exit of a session.
    """

    wrench_frame = "base"
    FAULT_BITS = {2: "protective stop", 3: "recovery mode", 4: "safeguard stop", 5: "system emergency stop",
                  6: "robot emergency stop", 7: "emergency stop", 8: "safety violation", 9: "safety fault",
                  10: "stopped due to safety"}
    """Safety status bits (RTDE ``safety_status_bits``) that forbid motion; bits 0 and 1 are the
    normal and reduced modes."""

    def __init__(self, host: str = "192.168.1.10", control: Any = None, receive: Any = None, lookahead: float = 0.1,
                 gain: float = 300.0, move_speed: float = 0.3, move_accel: float = 0.5,
                 control_hz: float = DeployConfig.control_hz, overrun_tolerance: float = 1.5, max_overruns: int = 5,
                 clock: Any = None):
        if control is None or receive is None:
            try:
                import rtde_control
                import rtde_receive
            except ImportError:
                raise RuntimeError("the ur-rtde robot needs the optional extra: pip install 'hybrid-assembly[ur]'") from None
            control = control or rtde_control.RTDEControlInterface(host)
            receive = receive or rtde_receive.RTDEReceiveInterface(host)
        import time

        self.control, self.receive = control, receive
        self.lookahead, self.gain = lookahead, gain
        self.move_speed, self.move_accel = move_speed, move_accel
        self.dt = 1.0 / control_hz  # the servo period, as DeployConfig checks the bundle against
        self.overrun_tolerance, self.max_overruns = overrun_tolerance, max_overruns
        self.clock = clock or time.perf_counter
        self._last_cycle: float | None = None
        self._overruns = self._in_a_row = 0
        self.closed = False

    def configure(self, tool: ToolSetup) -> None:
        self.control.setTcp(list(tool.tcp))
        self.control.setPayload(float(tool.payload_kg), list(tool.cog))

    def reset(self, q0):
        self.control.moveJ(list(map(float, q0)), self.move_speed, self.move_accel)
        self.control.zeroFtSensor()
        self._last_cycle, self._in_a_row = None, 0

    def read_joints(self):
        return np.asarray(self.receive.getActualQ(), float), np.asarray(self.receive.getActualQd(), float)

    def read_wrench(self):
        return np.asarray(self.receive.getActualTCPForce(), float)

    def read_stamp(self):
        return float(self.receive.getTimestamp())

    def send_joint_targets(self, q):
        t0 = self.control.initPeriod()
        now = self.clock()
        if self._last_cycle is not None:
            if now - self._last_cycle > self.overrun_tolerance * self.dt:
                self._overruns += 1
                self._in_a_row += 1
            else:
                self._in_a_row = 0
        self._last_cycle = now
        self.control.servoJ(list(map(float, q)), 0.0, 0.0, self.dt, self.lookahead, self.gain)
        self.control.waitPeriod(t0)

    @property
    def overruns(self) -> int:
        return self._overruns

    def safety_fault(self) -> str | None:
        r = self.receive
        if r.isEmergencyStopped():
            return "emergency stop"
        if r.isProtectiveStopped():
            return "protective stop"
        bits = int(r.getSafetyStatusBits())
        named = [name for bit, name in self.FAULT_BITS.items() if bits >> bit & 1]
        if named:
            return "safety status: " + ", ".join(named)
        if self._in_a_row >= self.max_overruns:
            return (f"{self._in_a_row} control cycles in a row over {self.overrun_tolerance:g} x the "
                    f"{1e3 * self.dt:g} ms period")
        return None

    def stop(self):
        self.control.servoStop()
        self.control.stopScript()

    def close(self):
        if self.closed:
            return
        self.closed = True
        try:
            self.stop()
        finally:
            try:
                self.control.disconnect()
            finally:
                self.receive.disconnect()


# ----------------------------------------------------------------------------- the wrapper


@dataclasses.dataclass
class EpisodeLog:
    """Per policy step arrays of one deployed episode, plus its summary."""

    time: np.ndarray
    pose: np.ndarray  # measured pose p (task frame)
    pose_error: np.ndarray  # p_e = p_l - p
    wrench: np.ndarray
    target: np.ndarray  # p_l (sub-goal)
    kp_pos: np.ndarray
    kp_force: np.ndarray
    s: np.ndarray
    failsafe: np.ndarray  # bit codes per policy step: FAILSAFE_BITS
    obs: np.ndarray  # policy input (before normalisation)
    action: np.ndarray
    p_cmd: np.ndarray  # controller pose command at the end of the step
    q_targets: np.ndarray  # [ticks, 6] joint targets sent
    summary: dict

    def save(self, path: pathlib.Path) -> None:
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: getattr(self, k) for k in ("time", "pose", "pose_error", "wrench", "target", "kp_pos", "kp_force",
                                                 "s", "failsafe", "obs", "action", "p_cmd", "q_targets")}
        np.savez_compressed(path, summary=np.asarray(json.dumps(self.summary)), **arrays)

    @classmethod
    def load(cls, path: pathlib.Path) -> EpisodeLog:
        z = np.load(path)
        return cls(**{k: z[k] for k in z.files if k != "summary"}, summary=json.loads(str(z["summary"])))

    def report(self, title: str = "episode") -> str:
        """A page a person can read after a failure: how and why the episode ended, the last
        wrench, pose error and joint command, and the fail-safe history step by step."""
        s = self.summary
        lines = [f"{title}: {s['outcome']}" + (f" - {s['fault']}" if s.get("fault") else "")]
        n = len(self.time)
        t_end = float(self.time[-1]) if n else 0.0
        lines.append(f"  policy steps {n} ({t_end:.2f} s), joint commands sent {len(self.q_targets)}"
                     + (f", time to insert {s['time_to_insert_s']:.2f} s" if s.get("time_to_insert_s") else ""))
        lines.append(f"  peak force {s['peak_force_n']:.1f} N, peak torque {s['peak_torque_nm']:.2f} N m")
        if n:
            w, e = self.wrench[-1], self.pose_error[-1]
            lines.append(f"  last wrench (task frame): f = [{', '.join(f'{v:+.2f}' for v in w[:3])}] N, "
                         f"tau = [{', '.join(f'{v:+.3f}' for v in w[3:])}] N m")
            lines.append(f"  last pose error p_l - p: [{', '.join(f'{1e3 * v:+.2f}' for v in e[:3])}] mm, "
                         f"[{', '.join(f'{1e3 * v:+.1f}' for v in e[3:])}] mrad")
            lines.append(f"  last gains: K_p^p {float(np.mean(self.kp_pos[-1])):.2f}, "
                         f"K_p^f {float(np.mean(self.kp_force[-1])):.4f}, S [{', '.join(f'{v:.2f}' for v in self.s[-1])}]")
        if len(self.q_targets):
            lines.append(f"  last joint command: [{', '.join(f'{v:+.4f}' for v in self.q_targets[-1])}] rad")
        if s.get("overruns"):
            lines.append(f"  control-cycle overruns: {s['overruns']}")
        codes = np.asarray(self.failsafe, int)
        history = []
        for bit, name in FAILSAFE_BITS.items():
            steps = np.flatnonzero(codes & bit)
            if len(steps):
                history.append(f"    {name}: {len(steps)} step(s), first at step {steps[0]} "
                               f"({float(self.time[steps[0]]):.2f} s), last at step {steps[-1]}")
        lines.append("  fail-safe history:" + ("" if history else " nothing fired"))
        lines += history
        faults = {k: v for k, v in (s.get("sensor_faults") or {}).items() if v}
        if faults:
            lines.append("  sensor checks: " + ", ".join(f"{k} {v} tick(s)" for k, v in faults.items()))
        return "\n".join(lines)


FAILSAFE_BITS = {1: "IK step refused", 2: "joint speed limited", 4: "force fail-safe stop", 8: "hard wrench limit",
                 16: "stale wrench held", 32: "wrench spike rejected", 64: "non-finite reading or command",
                 128: "joints frozen or lagging", 256: "robot safety stop"}
"""What each bit of :attr:`EpisodeLog.failsafe` means."""


@dataclasses.dataclass(frozen=True)
class _Programs:
    """A bundle's env (its deployed world) and the jitted pieces of a policy step that run on it."""

    bundle: bundle_lib.Bundle  # kept so the id that keys the cache stays this bundle's
    env: env_lib.LInsertion
    policy_step: Callable
    tick: Callable
    seated: Callable


_PROGRAMS: dict[int, _Programs] = {}


def _programs(b: bundle_lib.Bundle) -> _Programs:
    """Built once per bundle object: every Deployer of it (one per robot, per stress condition
    of the same world, per session) shares the env and the traced, compiled functions."""
    if id(b) in _PROGRAMS:
        return _PROGRAMS[id(b)]
    env = env_lib.LInsertion(b.world_config)
    cfg, space = env.config, env.action_space
    lead = float(b.meta.get("lead", 1.0))
    fw, pol, ref, n = b.framework, b.skill, b.reference, b.subgoal_every

    def policy_step(kin, raw, calib, target, last_action, step, wrench):
        meas = env.measure(kin, raw, calib)
        target = guidance.next_target(fw, pol, ref, n, lead, step, meas.p, target)
        obs = env.observe(target, meas.p, wrench, meas.p_dot, step, last_action)
        action = b.act(obs)  # tanh: already in [-1, 1]
        gains = action_spaces.action_to_gains(space, cfg.gains, action)
        return obs, action, gains, target, meas

    def tick(kin, raw, tick_state, gains, target, calib):
        return env.control_tick(kin, raw, tick_state, gains, target, calib)

    _PROGRAMS[id(b)] = _Programs(b, env, jax.jit(policy_step), jax.jit(tick), jax.jit(env.seated))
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
    def run_episode(self, q0: np.ndarray, max_steps: int | None = None, video: VideoRecorder | None = None) -> EpisodeLog:
        """Reset to joints ``q0`` and run the policy until seated, stopped, or ``max_steps``
        (``video``: one frame per policy step, simulated robot only).

        Any exception on the way, Ctrl-C included, stops the robot first; the exception then
        propagates with the episode's log up to that point as its ``episode_log`` attribute
        (outcome ``robot_error`` or ``interrupted``)."""
        ep = _Episode(self)
        try:
            return ep.run(q0, max_steps, video)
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
                                     "obs", "action", "p_cmd")}
        self.sent, self.peak_f, self.peak_t, self.success_step = [], 0.0, 0.0, None

    def log(self, outcome: str, fault: str | None) -> EpisodeLog:
        dep, cfg, logs = self.dep, self.dep.env.config, self.logs
        n = len(logs["pose"])
        summary = {"outcome": outcome, "success": outcome == "seated",
                   "time_to_insert_s": self.success_step * cfg.policy_dt if self.success_step else None, "steps": n,
                   "peak_force_n": self.peak_f, "peak_torque_nm": self.peak_t,
                   "ik_refusals": int(sum(1 for c in logs["failsafe"] if c & 1)),
                   "speed_limited_steps": int(sum(1 for c in logs["failsafe"] if c & 2)),
                   "fault": fault, "sensor_faults": dict(dep.guard.counts), "overruns": int(dep.robot.overruns)}
        if n == 0:
            z = np.zeros((0, 6))
            arr = {k: z for k in logs}
            arr.update(failsafe=np.zeros(0, int), obs=np.zeros((0, dep.env.observation_size)),
                       action=np.zeros((0, dep._space.size)))
        else:
            arr = {k: np.stack(v) for k, v in logs.items()}
        return EpisodeLog(time=np.arange(1, n + 1) * cfg.policy_dt,
                          q_targets=np.asarray(self.sent) if self.sent else np.zeros((0, 6)), summary=summary, **arr)

    def run(self, q0, max_steps, video) -> EpisodeLog:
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
        for step in range(steps):
            obs, action, gains, target, meas = dep._policy_step(kin, raw, calib, target, last_action,
                                                                jnp.asarray(step, jnp.int32), w_mean)
            code = 0
            w_sum = np.zeros(6)
            for _ in range(cfg.n_substeps):
                out = dep._tick(kin, raw, tick, gains, target, calib)
                q_prev = np.asarray(tick.q_target, float)
                tick = out.state
                w = np.asarray(out.wrench)
                w_sum += w
                f_n, t_n = float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:]))
                self.peak_f, self.peak_t = max(self.peak_f, f_n), max(self.peak_t, t_n)
                code |= (0 if bool(out.ik_ok) else 1) | (2 if bool(out.jvel_limited) else 0) | (4 if bool(out.violated) else 0)
                if f_n > dep.config.hard_force_limit or t_n > dep.config.hard_torque_limit:
                    robot.stop()
                    code |= 8
                    outcome = "hard_limit"
                    break
                q_cmd = np.asarray(tick.q_target, float)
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
                tick = tick.replace(q_target=jnp.asarray(q_cmd))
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
                raw = jnp.asarray(dep._raw_sensor(chk.wrench, q))
            last_action = action
            w_mean = jnp.asarray(w_sum / cfg.n_substeps, jnp.float32)
            if video is not None and isinstance(robot, MuJoCoRobot):
                video.capture(robot.data)
            p_e = np.asarray(env_lib.spatial.pose_error(target, meas.p))
            for k, v in (("pose", meas.p), ("pose_error", p_e), ("wrench", meas.wrench), ("target", target),
                         ("kp_pos", gains.kp_pos), ("kp_force", gains.kp_force), ("s", gains.s), ("failsafe", code),
                         ("obs", obs), ("action", action), ("p_cmd", tick.ctrl.p_cmd)):
                logs[k].append(np.asarray(v))
            if outcome in ("hard_limit", "sensor_fault", "robot_safety"):
                break
            if bool(tick.stopped):
                outcome = "force_failsafe"
                robot.stop()
                break
            tp = dep.true_pose()
            pose_now = tp if tp is not None else np.asarray(dep.env.measure(kin, raw, calib).p)
            if bool(dep._seated(jnp.asarray(pose_now, jnp.float32))[0]):  # the env's own criterion
                outcome, self.success_step = "seated", step + 1
                break
        return self.log(outcome, fault)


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


def plot_policy(path: pathlib.Path, logs: list[tuple[str, EpisodeLog]]) -> None:
    """Fig. 8: p_e, f, tau, K_p^p and K_p^f against time, one column per episode (e.g. initial
    and learned policy side by side)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = (("pose_error", slice(0, 3), "p_e pos [mm]", 1e3), ("pose_error", slice(3, 6), "p_e rot [rad]", 1.0),
            ("wrench", slice(0, 3), "f [N]", 1.0), ("wrench", slice(3, 6), "tau [N m]", 1.0),
            ("kp_pos", slice(0, 6), "K_p^p [1/s]", 1.0), ("kp_force", slice(0, 6), "K_p^f", 1.0))
    fig, axes = plt.subplots(len(rows), len(logs), figsize=(5 * len(logs), 11), sharex="col", squeeze=False)
    names = ("x", "y", "z")
    for c, (label, log) in enumerate(logs):
        for r, (key, sl, ylabel, scale) in enumerate(rows):
            ax = axes[r, c]
            data = getattr(log, key)
            if data.size:
                for j, col in enumerate(range(sl.start, sl.stop)):
                    ax.plot(log.time, data[:, col] * scale, lw=1, label=(names + names)[j] if key in ("pose_error", "wrench") else None)
            ax.set_ylabel(ylabel, fontsize=8)
            ax.grid(alpha=0.3)
            if r == 0:
                ax.set_title(f"{label}: {log.summary['outcome']}", fontsize=9)
        axes[-1, c].set_xlabel("time [s]")
        axes[0, c].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ----------------------------------------------------------------------------- start poses, video, eval


def sample_start_poses(env_cfg, n: int, seed: int = 0) -> np.ndarray:
    """``n`` start poses from the paper's distribution (uniform around ``start_pose``)."""
    rng = np.random.default_rng(seed)
    half = np.asarray(env_cfg.start_range)
    return np.asarray(env_cfg.start_pose) + rng.uniform(-half, half, (n, 6))


class VideoRecorder:
    """Off-screen frames with ``mujoco.Renderer`` (EGL/OSMesa), written as .gif (Pillow) or
    .mp4 (``imageio`` + ``imageio-ffmpeg``, the optional extra ``[video]``)."""

    def __init__(self, model: mujoco.MjModel, path: pathlib.Path, fps: int = 20, size: tuple[int, int] = (480, 640)):
        self.path = pathlib.Path(path)
        if self.path.suffix not in (".gif", ".mp4"):
            raise ValueError(f"video must end in .gif or .mp4, got {self.path.name}")
        if self.path.suffix == ".mp4":
            try:
                import imageio_ffmpeg  # noqa: F401
            except ImportError:
                raise RuntimeError("mp4 needs imageio and imageio-ffmpeg: pip install 'hybrid-assembly[video]' "
                                   "(or write a .gif)") from None
        try:
            self.renderer = mujoco.Renderer(model, *size)
        except Exception as e:  # noqa: BLE001
            raise RuntimeError(f"off-screen rendering failed ({e}); set MUJOCO_GL=egl (GPU/EGL) or osmesa") from None
        self.fps, self.frames = fps, []
        self.cam = mujoco.MjvCamera()
        self.cam.lookat[:] = model.body("fixture").pos if model.body("fixture").pos.any() else (0.3, 0.0, 0.1)
        self.cam.distance, self.cam.azimuth, self.cam.elevation = 0.35, 90.0, -15.0

    def capture(self, data: mujoco.MjData) -> None:
        self.renderer.update_scene(data, self.cam)
        self.frames.append(self.renderer.render().copy())

    def write(self) -> pathlib.Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.suffix == ".gif":
            from PIL import Image

            imgs = [Image.fromarray(f) for f in self.frames]
            imgs[0].save(self.path, save_all=True, append_images=imgs[1:], duration=int(1000 / self.fps), loop=0)
        else:
            import imageio

            imageio.mimwrite(self.path, self.frames, fps=self.fps)
        return self.path


def make_mjx_evaluate(b: bundle_lib.Bundle, noise: bool = False):
    """Jitted ``evaluate(keys) -> dict`` of the bundle's policy in the MJX env (the training
    side of the sim-to-sim check): success, time to insert, peak force per episode."""
    from hybrid_assembly import envs

    cfg = b.world_config
    if not noise:
        cfg = dataclasses.replace(cfg, ft_noise_std=(0.0, 0.0))
    base = envs.load("l_insertion", config=cfg)
    genv = guidance.GuidedEnv(base, b.framework, policy=b.skill, reference=None if b.reference is None else np.asarray(b.reference),
                              subgoal_every=b.subgoal_every, lead=b.meta.get("lead"))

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
