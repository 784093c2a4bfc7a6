"""The robot side of deployment: the interface the wrapper drives and its two implementations.

A :class:`Robot` reads joints and the wrist wrench and takes a joint target every 2 ms.
:class:`MuJoCoRobot` simulates the UR3e in native MuJoCo; :class:`URRtdeRobot` drives the real
arm through ``ur-rtde`` (``servoJ`` at 500 Hz, TCP force from RTDE, F/T zeroed at reset). The
hardware class has only been run against a recording stand-in of the ``ur-rtde`` interfaces
(tests), never on a robot. :class:`ToolSetup` is the tool's mass and frame as the robot's
controller is told them, :class:`FixtureCalibration` a measured fixture pose. The episode
that runs a policy on a robot is :mod:`hybrid_assembly.deployment.deploy`.
"""

from __future__ import annotations

import abc
import dataclasses
import json
import pathlib
from typing import Any

import mujoco
import numpy as np

CONTROL_HZ = 500.0
"""The UR3e's servo rate [Hz] (RTDE ``servoJ``)."""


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
    """The UR3e in native MuJoCo (CPU): position servos, a wrist F/T sensor, 2 ms steps.

    By default it steps as fast as the CPU allows (robot time is simulated time). With
    ``realtime=True`` every :meth:`send_joint_targets` waits for its 2 ms slot of wall-clock, as
    the real servo loop does, and a cycle that ends more than ``overrun_tolerance`` periods after
    the previous one counts as an overrun (:attr:`overruns`): how a computer that cannot keep
    the rate shows up on a real arm."""

    wrench_frame = "sensor"

    def __init__(self, model: mujoco.MjModel, realtime: bool = False, overrun_tolerance: float = 1.5):
        self.model = model
        self.data = mujoco.MjData(model)
        self._f = int(model.sensor_adr[model.sensor("ft_force").id])
        self._t = int(model.sensor_adr[model.sensor("ft_torque").id])
        self.stopped = False
        self.realtime, self.overrun_tolerance = realtime, overrun_tolerance
        self._next: float | None = None
        self._last: float | None = None
        self._overruns = 0

    @property
    def overruns(self) -> int:
        return self._overruns

    def _pace(self) -> None:
        import time

        dt = float(self.model.opt.timestep)
        now = time.perf_counter()
        if self._last is not None and now - self._last > self.overrun_tolerance * dt:
            self._overruns += 1
        if self._next is None or now > self._next + dt:  # late (or the first cycle): restart the clock
            self._next = now + dt
        else:
            while time.perf_counter() < self._next:
                pass
            self._next += dt
        self._last = time.perf_counter()

    def reset(self, q0):
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.ctrl[:] = q0
        mujoco.mj_forward(self.model, self.data)
        self.stopped = False
        self._next = self._last = None  # a reset is not a servo cycle

    def read_joints(self):
        return self.data.qpos.copy(), self.data.qvel.copy()

    def read_wrench(self):
        d = self.data
        return np.concatenate([d.sensordata[self._f:self._f + 3], d.sensordata[self._t:self._t + 3]])

    def send_joint_targets(self, q):
        if self.realtime:
            self._pace()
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
                 control_hz: float = CONTROL_HZ, overrun_tolerance: float = 1.5, max_overruns: int = 5,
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
        self.dt = 1.0 / control_hz  # the servo period, as deploy.DeployConfig checks the bundle against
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
