"""The insertion env on MuJoCo MJX: a UR3e with a wrist F/T sensor inserts a part into its
fixture G. It knows no task: its config's ``scene`` (a task's scene config,
:class:`hybrid_assembly.envs.cell.Scene`) is the cell, and each task (``envs/<task>/task.py``,
registered in :mod:`hybrid_assembly.envs`) sets the scene with its start distribution,
tolerances and reference wrench (``envs.load(task)``).

Rates are the real robot's: the policy acts at 20 Hz, the parallel position/force controller
and the physics run at 500 Hz (``n_substeps = 25`` controller ticks per policy step, one 2 ms
physics step per tick), the ticks inside ``lax.scan``.

Observation (``observation_size = 25 + action_size``), all in the task frame:

=========  ================================================  ===========================
slice      quantity                                          normalised by
=========  ================================================  ===========================
0:6        pose error p_e = p_l - p to the tracking target   ``reward.p_max``
6:12       contact wrench f, mean over the last step's ticks  ``reward.f_max``
12:18      part twist p_dot                                  ``obs_vel_scale``
18:24      pose relative to the goal, p - p_h                ``reward.p_max``
24         phase t / episode_length                          (in [0, 1])
25:        last action                                       (already in [-1, 1])
=========  ================================================  ===========================

The paper's observation is the first three blocks and the last action. The goal-relative pose
and the phase are ours: the reward's success bonus grows with the time left (see
:mod:`hybrid_assembly.robot.reward`), so the value of a state depends on the time, and the wrench
block averages the 25 readings of a policy step (one 2 ms reading carries the sensor's full
noise, 1 N per reading).

The tracking target ``p_l`` lives in the state (``state.pipeline_state.target``); it is the
goal ``p_h = 0`` unless a trajectory level passes a ``retarget`` rule to :meth:`InsertionEnv.reset`
and :meth:`InsertionEnv.step` (the skill level's sub-goals, set before each observation is
built), or :func:`set_target` sets it. Reward is the paper's eq. (1) (:mod:`hybrid_assembly.robot.reward`), its terms in
``state.metrics``. An episode ends on success (seated within ``goal_tol_pos`` /
``goal_tol_rot`` of ``p_h``), on excessive force (fail-safe, gamma = -50), on a non-finite
state, or after ``episode_length`` steps; ``state.info['truncation']`` is 1 when an episode ends
by that time limit alone (the value of what follows is bootstrapped), as Brax's wrappers read it.

The class implements Brax's ``Env`` interface, so Brax's wrappers and trainers run on it. All
per-env state is in ``pipeline_state`` (:class:`InsertionState`: physics, the controller's
:class:`TickState`, the :class:`SensorCalibration`, target, noise key, step count). The 2 ms
tick (:meth:`InsertionEnv.control_tick`) and the measurement (:meth:`InsertionEnv.measure`) take
:class:`Kinematics`-shaped inputs and a raw F/T reading, so the CPU deployment wrapper calls
them with what a robot has. For Brax's trainers pass ``wrap_env_fn=hybrid_assembly.learning.brax_training.wrap``:
it reports the env's own time limit as a truncation (this env's ``done`` covers timeouts too)
and resets a finished slot to a fresh start with fresh sensor noise, where Brax's
``AutoResetWrapper`` would replay the slot's first state.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Annotated, Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs import base as brax_base
from flax import struct
from hybrid_assembly.envs import cell
from hybrid_assembly.envs import uncertainty as unc_lib
from mujoco import mjx

from hybrid_assembly import configs
from hybrid_assembly.robot import action_spaces, controller, failsafe, ik, reward, spatial, ur3e
from hybrid_assembly.robot import sensor_faults as faults_lib


def _scene_classes() -> dict[str, type]:
    from hybrid_assembly import envs  # the registry (its package imports this module's tasks)

    return envs.scene_classes()


SceneField = Annotated[cell.Scene, configs.Tagged("task", _scene_classes)]
"""The type of :attr:`InsertionConfig.scene`: any registered task's scene config, written to
JSON with its task's tag (``{"task": "hdmi", ...}``) and read back as the class the tag names;
a scene written without the tag (older JSON) is read as the first registered task's scene
class that accepts its fields (:class:`hybrid_assembly.configs.Tagged`)."""

@dataclasses.dataclass(frozen=True)
class InsertionConfig:
    """Everything that defines an insertion env. The defaults beside the scene are the paper's
    setting (its rates, controller, fail-safe and the L insertion's start distribution); each
    task's ``default_config`` (``envs.default_config(task)``) sets what differs."""

    scene: SceneField
    """Geometry, friction and solver settings of the cell: the task (a registered task's scene
    config; ``envs.load("hdmi")`` sets its own, with the start distribution and reference
    wrench that go with it)."""
    action_space: str = "P-14"
    """Table I action space: P-9, P-14, P-19 or P-24."""
    gains: action_spaces.GainRanges = action_spaces.GainRanges()
    """Ranges that actions are mapped onto."""
    controller: controller.ControllerConfig = controller.ControllerConfig()
    """Parallel position/force controller settings."""
    failsafe: failsafe.FailSafeConfig = failsafe.FailSafeConfig()
    """Fail-safe thresholds."""
    reward: reward.RewardConfig = reward.RewardConfig()
    """Eq. (1) weights and scales."""
    n_substeps: int = 25
    """Controller ticks per policy step (500 Hz / 20 Hz)."""
    episode_length: int = 500
    """Policy steps before an episode is cut."""
    start_pose: tuple[float, ...] = (-0.010, 0.0, 0.040, 0.0, 0.12, 0.0)
    """Nominal start pose of the part frame in the task frame [m, rad]."""
    start_range: tuple[float, ...] = (0.010, 0.0, 0.010, 0.0, float(np.deg2rad(6.0)), 0.0)
    """Half-widths of the uniform start-pose distribution (paper: +-10 mm x, z, +-6 deg theta)."""
    goal_tol_pos: float = 0.001
    """Seated when the position error to p_h is below this [m] ..."""
    goal_tol_rot: float = 0.02
    """... and the rotation error below this [rad]."""
    f_goal: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    """Reference wrench f_g (default 0: no push; the HDMI task's is 10 N down)."""
    ik_damping: float = 0.01
    """Damping lambda of the DLS IK."""
    ik_solver: str = "lu"
    """How the DLS IK solves its 6x6 system each tick: ``lu`` or ``cholesky`` (the same step up
    to rounding; a speed lever, ``hybrid-assembly bench tick``)."""
    ft_noise_std: tuple[float, float] = (1.0, 0.05)
    """Per-reading Gaussian noise of the F/T sensor (force [N], torque [N m])."""
    uncertainty: unc_lib.Uncertainty = unc_lib.NOMINAL
    """What the cell does not tell the robot, drawn anew every episode
    (:mod:`hybrid_assembly.envs.uncertainty`): the belief error of the fixture's pose (the
    robot plans, measures and commands in the believed task frame while the part seats in the
    true fixture), the F/T offset after zeroing, the clearance, the friction, the grasp and the
    servo stiffness. Nominal (all known) by default; training's default is the task's
    ``robust`` distribution."""
    obs_vel_scale: tuple[float, ...] = (0.05, 0.05, 0.05, 0.5, 0.5, 0.5)
    """Twist that maps to 1 in the observation [m/s, rad/s]."""
    obs_last_action: bool = True
    """Append the last action to the observation."""
    force_yield: tuple[float, float] = (0.0, 0.0)
    """A base rule the policy's action is a residual on (residual RL, Johannink et al. 2019;
    Silver et al. 2018): before the action is mapped to gains, its twist across the insertion
    axis gets ``a_p[x, y] -= force_yield * f[x, y]``, ``f`` the step-mean F/T force of the
    observation the policy acted on [N] (offset and noise included), clipped to the box. The
    memoryless force-following rule of ``experiment baselines --force-twist G`` is
    ``force_yield = (G, G)`` on a constant action. Applied by :func:`applied_action`, which
    training's step and the deployment wrapper both call; the observation's last action and
    the replay keep the policy's own action. (0, 0), the default: the paper's action, off."""
    sensor_faults: faults_lib.SensorFaultConfig = faults_lib.SensorFaultConfig()
    """Sensor faults injected into the readings the controller sees (dropouts, spikes, NaN
    readings, a frozen joint encoder); all off by default. When any is on, every tick runs the
    checks of :mod:`hybrid_assembly.robot.sensor_faults` (thresholds ``sensor_guard``) as the
    deployment wrapper does, and a stop ends the episode (metric ``sensor_stop``)."""
    sensor_guard: faults_lib.SensorGuardConfig = faults_lib.SensorGuardConfig()
    """Thresholds of the sensor checks, in the env (with faults on) and in deployment."""

    def __post_init__(self):
        action_spaces.get_action_space(self.action_space)
        if self.ik_solver not in ik.IK_SOLVERS:
            raise ValueError(f"ik_solver must be one of {ik.IK_SOLVERS}, got {self.ik_solver!r}")
        if self.n_substeps < 1 or self.episode_length < 1:
            raise ValueError("n_substeps and episode_length must be >= 1")
        if len(self.force_yield) != 2 or not all(math.isfinite(float(g)) and float(g) >= 0 for g in self.force_yield):
            raise ValueError(f"force_yield takes 2 finite gains >= 0 (a_p per N across: x, y), got {tuple(self.force_yield)}")
        for f in ("start_pose", "start_range", "f_goal", "obs_vel_scale"):
            if len(getattr(self, f)) != 6:
                raise ValueError(f"{f} must have 6 entries (x, y, z, phi, theta, psi)")
            if not all(math.isfinite(float(v)) for v in getattr(self, f)):
                raise ValueError(f"{f} must be finite, got {tuple(getattr(self, f))}")

    @classmethod
    def migrate_dict(cls, data: dict) -> dict:
        """Read the config dicts of older versions: ``controller.dt`` (the controller period,
        now always the scene's physics step) is dropped where it agrees with the timestep;
        ``ft_bias_range`` and ``fixture_error_range`` (position, yaw) move into ``uncertainty``."""
        if "ft_bias_range" in data or "fixture_error_range" in data:
            data = dict(data)
            bias = data.pop("ft_bias_range", (0.0, 0.0))
            pos, yaw = data.pop("fixture_error_range", (0.0, 0.0))
            data["uncertainty"] = {**(data.get("uncertainty") or {}), "ft_bias": list(bias),
                                   "fixture_xy": [pos, pos], "fixture_yaw": yaw}
        ctrl = data.get("controller")
        if isinstance(ctrl, dict) and "dt" in ctrl:
            step = (data.get("scene") or {}).get("timestep", cell.CellConfig().timestep)
            if abs(float(ctrl["dt"]) - float(step)) > 1e-12:
                raise ValueError(f"controller.dt = {ctrl['dt']} differs from scene.timestep = {step}; the controller "
                                 f"ticks once per physics step")
            data = {**data, "controller": {k: v for k, v in ctrl.items() if k != "dt"}}
        return data

    @property
    def task(self) -> str:
        """The task this config is of: its scene's tag (``envs.load(cfg.task, config=cfg)``)."""
        return self.scene.task

    @property
    def control_dt(self) -> float:
        """The controller period: one tick per physics step (500 Hz as on the UR3e)."""
        return self.scene.timestep

    @property
    def policy_dt(self) -> float:
        return self.scene.timestep * self.n_substeps


def apply_overrides(cfg: InsertionConfig, overrides: dict[str, Any] | None) -> InsertionConfig:
    """Return ``cfg`` with ``overrides`` applied.

    Keys are field paths (``"scene.clearance"``, ``"action_space"``) or, where unambiguous, a
    nested field's own name (``"clearance"``); see :func:`hybrid_assembly.configs.override`.
    """
    return configs.override(cfg, overrides)


@struct.dataclass
class SensorCalibration:
    """How the robot's readings become measurements. The F/T reading: ``zero`` (the raw
    reading at reset, sensor frame) is subtracted, ``bias`` (a residual offset after zeroing,
    task frame) added. The task frame: ``fixture`` (x, y [m], yaw [rad]) is where the robot
    believes the fixture is, in the true fixture's frame (0: calibrated exactly)."""

    zero: jnp.ndarray
    bias: jnp.ndarray
    fixture: jnp.ndarray = dataclasses.field(default_factory=lambda: jnp.zeros(3))

    @classmethod
    def zeroed(cls, zero=None) -> SensorCalibration:
        """Zeroed against ``zero`` (default none), no residual bias: what a deployed robot has."""
        return cls(zero=jnp.zeros(6) if zero is None else jnp.asarray(zero, jnp.float32), bias=jnp.zeros(6))


@struct.dataclass
class TickState:
    """What the 2 ms controller tick carries from one tick to the next."""

    ctrl: controller.ControllerState
    q_target: jnp.ndarray  # (6,) joint target last sent to the servos
    stopped: jnp.ndarray  # bool: the force fail-safe stopped the arm

    @classmethod
    def start(cls, p, q) -> TickState:
        """At rest at measured pose ``p`` and joints ``q``."""
        return cls(ctrl=controller.init_state(p), q_target=jnp.asarray(q), stopped=jnp.zeros((), bool))


@struct.dataclass
class InsertionState:
    """Per-env state carried in ``brax.envs.base.State.pipeline_state``."""

    data: mjx.Data
    tick: TickState
    calib: SensorCalibration
    target: jnp.ndarray  # (6,) tracking target p_l, task frame
    rng: jnp.ndarray
    step: jnp.ndarray  # int32 policy steps since reset
    last_action: jnp.ndarray
    wrench: jnp.ndarray  # (6,) mean measured contact wrench over the last policy step's ticks
    cell: unc_lib.CellDraw  # the episode's model-level draw (clearance, friction, grasp, servos)
    faults: faults_lib.FaultState | None = None  # the faulty sensor and its checks (None: faults off)


@struct.dataclass
class Kinematics:
    """The kinematic fields of MJX ``Data`` that :meth:`InsertionEnv.measure`,
    :meth:`InsertionEnv.control_tick` and :meth:`InsertionEnv.true_pose` read (rotation
    matrices ``[.., 3, 3]``); ``mjx.Data`` itself has them all."""

    xpos: jnp.ndarray
    xmat: jnp.ndarray
    site_xpos: jnp.ndarray
    site_xmat: jnp.ndarray
    xanchor: jnp.ndarray
    xaxis: jnp.ndarray
    qpos: jnp.ndarray
    qvel: jnp.ndarray

    @classmethod
    def from_mujoco(cls, d: mujoco.MjData, qpos=None, qvel=None) -> Kinematics:
        """Native MuJoCo's forward kinematics (after ``mj_kinematics``), with the joint readings
        ``qpos``/``qvel`` (default: ``d``'s own)."""
        # float32 numpy copies (what jnp.asarray would make, without a device transfer per field:
        # the deployed tick builds one of these every 2 ms and hands it to jitted functions).
        f = lambda x: np.array(x, np.float32)  # noqa: E731
        return cls(xpos=f(d.xpos), xmat=f(d.xmat.reshape(-1, 3, 3)), site_xpos=f(d.site_xpos),
                   site_xmat=f(d.site_xmat.reshape(-1, 3, 3)), xanchor=f(d.xanchor), xaxis=f(d.xaxis),
                   qpos=f(d.qpos if qpos is None else qpos), qvel=f(d.qvel if qvel is None else qvel))


@struct.dataclass
class Measurement:
    """What the controller sees in one tick (task frame)."""

    p: jnp.ndarray
    p_dot: jnp.ndarray
    wrench: jnp.ndarray
    jac: jnp.ndarray  # (6, 6) world-frame Jacobian of the part frame
    pos: jnp.ndarray  # world position of the part frame
    mat: jnp.ndarray  # world orientation of the part frame


@struct.dataclass
class TickOutput:
    """What one controller tick decides (see :meth:`InsertionEnv.control_tick`)."""

    state: TickState  # the next tick's state; state.q_target is the joint target to send
    ik_ok: jnp.ndarray
    jvel_limited: jnp.ndarray
    violated: jnp.ndarray  # force limit exceeded in this tick
    wrench: jnp.ndarray  # measured wrench (task frame)
    p: jnp.ndarray  # measured pose (task frame)


Retarget = Callable[[InsertionState, jnp.ndarray], jnp.ndarray]
"""``retarget(pipeline_state, p) -> p_l``: a trajectory level's rule for the next tracking target."""

OBS_BLOCKS = {"pose_error": slice(0, 6), "wrench": slice(6, 12), "twist": slice(12, 18),
              "goal_pose": slice(18, 24), "phase": slice(24, 25)}
"""Where each block of the observation sits (the module doc's table; the last action follows
``phase``), for code that reads an observation by name rather than by index."""

METRIC_KEYS = ("r_pose", "r_force", "r_gamma", "r_motion", "success", "force_violation", "ik_fail", "jvel_limited",
               "peak_force", "pos_error", "rot_error", "nan")
FAULT_METRIC_KEYS = ("sensor_code", "sensor_stop")
"""Metrics added when sensor faults are injected: the fault bits of the step's ticks
(:data:`hybrid_assembly.robot.sensor_faults.CODES`) and whether the checks stopped the arm."""


def applied_action(cfg: InsertionConfig, action: jax.Array, obs: jax.Array) -> jax.Array:
    """The action the controller maps to gains for the policy's ``action`` chosen on ``obs``
    (both ``[..., n]``): ``action`` itself unless :attr:`InsertionConfig.force_yield` is on,
    then with ``a_p[x, y] - force_yield * f[x, y]`` (the observation's step-mean force, in N)
    clipped to ``[-1, 1]``. Training's step and the deployment wrapper both call it."""
    if not any(float(g) for g in cfg.force_yield):
        return action
    return yield_to_force(cfg, action, obs, jnp.asarray(cfg.force_yield, action.dtype))


def yield_to_force(cfg: InsertionConfig, action: jax.Array, obs: jax.Array, gain) -> jax.Array:
    """``action`` with ``a_p[x, y] - gain * f[x, y]`` clipped to ``[-1, 1]``, ``f`` the step-mean
    force across in ``obs`` [N] (``gain``: one value or one per axis, traceable). The one
    force-following twist: :func:`applied_action`'s rule and the baselines' ``ForceTwist``."""
    f_xy = obs[..., OBS_BLOCKS["wrench"]][..., :2] * jnp.asarray(cfg.reward.f_max[:2])
    a_xy = jnp.clip(action[..., :2] - gain * f_xy, -1.0, 1.0)
    return jnp.concatenate([a_xy, action[..., 2:]], axis=-1)


class InsertionEnv(brax_base.Env):
    """UR3e part insertion on MJX with the parallel position/force controller (Brax ``Env``), on
    the cell of its config's scene."""

    def __init__(self, config: InsertionConfig, config_overrides: dict[str, Any] | None = None):
        cfg = apply_overrides(config, config_overrides)
        self._config = cfg
        self._space = action_spaces.get_action_space(cfg.action_space)
        self._mj_model = cell.build_model(cfg.scene)
        # On this process's first device: MJX's default, jax.devices()[0], is process 0's in a
        # multi-process run, and a program may not close over another process's arrays.
        self.sys = mjx.put_model(self._mj_model, device=jax.local_devices()[0])
        m = self._mj_model
        self._part_site = m.site("part_nominal").id
        self._true_part_site = m.site("part").id
        self._flange_site = m.site("flange").id
        self._fixture_body = m.body("fixture").id
        self._force_adr = int(m.sensor_adr[m.sensor("ft_force").id])
        self._torque_adr = int(m.sensor_adr[m.sensor("ft_torque").id])
        self._joint_range = jnp.asarray(m.jnt_range)
        self._cell_model = unc_lib.CellModel(m, cfg.scene, cfg.uncertainty)
        self._q_seed = jnp.asarray(self.solve_ik_cpu(np.asarray(cfg.start_pose)))

    # ------------------------------------------------------------------ properties
    @property
    def config(self) -> InsertionConfig:
        return self._config

    @property
    def mj_model(self) -> mujoco.MjModel:
        return self._mj_model

    @property
    def action_space(self) -> action_spaces.ActionSpace:
        return self._space

    @property
    def action_size(self) -> int:
        return self._space.size

    @property
    def observation_size(self) -> int:
        return int(jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs.shape[-1])

    @property
    def metric_keys(self) -> tuple[str, ...]:
        """The keys of ``state.metrics`` (:data:`METRIC_KEYS`, and :data:`FAULT_METRIC_KEYS`
        when sensor faults are injected)."""
        return METRIC_KEYS + (FAULT_METRIC_KEYS if self._config.sensor_faults.enabled else ())

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self._config.policy_dt

    # ------------------------------------------------------------------ helpers
    def cell_sys(self, draw: unc_lib.CellDraw):
        """The MJX model of an episode's cell draw (``self.sys`` on the nominal cell)."""
        return self._cell_model.sys_for(self.sys, draw)

    def privileged(self, ps: InsertionState) -> jnp.ndarray:
        """The episode's true cell as a vector (:func:`hybrid_assembly.envs.uncertainty.privileged`),
        for a critic that may see what the policy cannot."""
        return unc_lib.privileged(self._config.uncertainty, self._config.scene, ps.cell, ps.calib.fixture,
                                  ps.calib.bias)

    def solve_ik_cpu(self, p, q0=ur3e.HOME_Q, iters: int = 200, fixture=None) -> np.ndarray:
        """Joint vector that puts the part frame at task pose ``p`` (CPU MuJoCo, setup only);
        ``fixture = (position, rotation matrix)`` puts the task frame there instead of the model's."""
        m = self._mj_model
        d = mujoco.MjData(m)
        q = np.array(q0, float)
        for _ in range(iters):
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            pos_c, mat_c = self.task_to_world_np(d, p, fixture)
            pos, mat = d.site_xpos[self._part_site], d.site_xmat[self._part_site].reshape(3, 3)
            err = np.asarray(ik.pose_error_world(pos_c, mat_c, pos, mat))
            if np.linalg.norm(err) < 1e-10:
                break
            jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, jr, self._part_site)
            jac = np.vstack([jp, jr])
            q = q + jac.T @ np.linalg.solve(jac @ jac.T + 1e-8 * np.eye(6), err)
        return q

    def task_to_world_np(self, d: mujoco.MjData, p, fixture=None) -> tuple[np.ndarray, np.ndarray]:
        """World position and orientation of task pose ``p`` (task frame: the model's fixture,
        or ``fixture = (position, rotation matrix)``)."""
        if fixture is None:
            tpos, tmat = d.xpos[self._fixture_body], d.xmat[self._fixture_body].reshape(3, 3)
        else:
            tpos, tmat = np.asarray(fixture[0], float), np.asarray(fixture[1], float).reshape(3, 3)
        return tpos + tmat @ np.asarray(p[:3]), tmat @ np.asarray(spatial.euler_to_mat(jnp.asarray(p[3:])))

    def task_frame(self, kin, calib: SensorCalibration | None = None) -> tuple[jnp.ndarray, jnp.ndarray]:
        """The task frame the robot works in: the fixture body's pose in ``kin`` (position,
        rotation matrix), moved by the belief error ``calib.fixture`` when the env config
        draws it (``uncertainty.fixture_xy`` / ``fixture_yaw``; otherwise the fixture's pose as it is)."""
        tpos, tmat = kin.xpos[self._fixture_body], kin.xmat[self._fixture_body]
        if calib is None or not self._config.uncertainty.fixture_varies:
            return tpos, tmat
        dx, dy, yaw = calib.fixture[0], calib.fixture[1], calib.fixture[2]
        c, s = jnp.cos(yaw), jnp.sin(yaw)
        rz = jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return tpos + tmat @ jnp.array([dx, dy, 0.0]), tmat @ rz

    def true_pose(self, d: mjx.Data) -> jnp.ndarray:
        """Pose of the part itself in the true fixture's frame (differs from the measured one by the grasp
        error and the fixture belief error)."""
        tpos, tmat = self.task_frame(d)
        pos, mat = d.site_xpos[self._true_part_site], d.site_xmat[self._true_part_site]
        return jnp.concatenate([tmat.T @ (pos - tpos), spatial.mat_to_euler(tmat.T @ mat)])

    def reward_inputs(self, ps: InsertionState, measured_p) -> tuple[jnp.ndarray, jnp.ndarray]:
        """``(pose, wrench)`` the reward's dense terms are taken on, after a step: with
        ``reward.true_state`` the part's pose in the real fixture's frame and the step's mean
        wrench less the sensor's offset after zeroing; otherwise the measured pose
        (``measured_p``, the believed frame) and the measured wrench."""
        if self._config.reward.true_state:
            return self.true_pose(ps.data), ps.wrench - ps.calib.bias
        return measured_p, ps.wrench

    def read_sensor(self, d) -> jnp.ndarray:
        """The raw F/T reading (force, torque; sensor frame, MuJoCo's convention: the force the
        wrist exerts on the tool) in a physics state's ``sensordata``."""
        return jnp.concatenate([d.sensordata[self._force_adr:self._force_adr + 3],
                                d.sensordata[self._torque_adr:self._torque_adr + 3]])

    def measure(self, kin, raw_wrench, calib: SensorCalibration, noise=None) -> Measurement:
        """Pose, twist, Jacobian and wrench (task frame) from kinematics and a raw F/T reading.

        ``kin`` is anything with MJX ``Data``'s kinematic fields (``xpos``, ``xmat [.., 3, 3]``,
        ``site_xpos``, ``site_xmat``, ``xanchor``, ``xaxis``, ``qvel``): the env passes
        ``mjx.Data``, deployment a :class:`Kinematics` of native MuJoCo's forward kinematics.
        ``raw_wrench`` is the sensor's reading (:meth:`read_sensor` in simulation, the robot's
        F/T readout when deployed); ``noise`` (default none) is added to the measured wrench.

        The pose is the robot's belief: forward kinematics of the nominal grasp (site
        ``part_nominal``), as on the real robot.

        The wrench is the contact wrench the part exerts on its environment (the paper's
        ``f``, whose reference ``f_g`` is the force to apply), about the part frame's origin:
        the flange sensor reading, zeroed against ``ft_zero``, rotated into the task frame,
        plus ``calib.bias`` and ``noise``. Pressing the part down onto the floor reads
        ``f_z < 0``; the force loop ``K_p^f (f_g - f)`` then moves it up, away from the
        contact (a negative feedback loop).
        """
        d = kin
        tpos, tmat = self.task_frame(d, calib)
        pos, mat = d.site_xpos[self._part_site], d.site_xmat[self._part_site]
        p = jnp.concatenate([tmat.T @ (pos - tpos), spatial.mat_to_euler(tmat.T @ mat)])
        jac = ik.hinge_jacobian(d.xanchor, d.xaxis, pos)
        twist_w = jac @ d.qvel
        p_dot = jnp.concatenate([tmat.T @ twist_w[:3], tmat.T @ twist_w[3:]])
        raw = jnp.asarray(raw_wrench) - calib.zero
        smat = d.site_xmat[self._flange_site]
        # The sensor gives the force the wrist exerts on the tool. With the tool quasi-static,
        # the environment's force on the part is its negative, and the part's force on the
        # environment (what the controller regulates) is the reading itself, moved from the
        # flange to the part frame's origin.
        f_w = smat @ raw[:3]
        tau_flange_w = smat @ raw[3:]
        tau_w = tau_flange_w + jnp.cross(d.site_xpos[self._flange_site] - pos, f_w)
        wrench = jnp.concatenate([tmat.T @ f_w, tmat.T @ tau_w]) + calib.bias
        if noise is not None:
            wrench = wrench + noise
        return Measurement(p=p, p_dot=p_dot, wrench=wrench, jac=jac, pos=pos, mat=mat)

    def _noise(self, key):
        std = jnp.repeat(jnp.asarray(self._config.ft_noise_std), 3)
        return std * jax.random.normal(key, (6,))

    def _ik_reset(self, sys, d, p, calib: SensorCalibration | None = None, iters: int = 12):
        """Iterative DLS IK on MJX for the sampled start pose in the (believed) task frame
        (runs at reset only)."""
        def body(_, q):
            dd = mjx.kinematics(sys, d.replace(qpos=q))
            tpos, tmat = self.task_frame(dd, calib)
            pos_c = tpos + tmat @ p[:3]
            mat_c = tmat @ spatial.euler_to_mat(p[3:])
            pos, mat = dd.site_xpos[self._part_site], dd.site_xmat[self._part_site]
            err = ik.pose_error_world(pos_c, mat_c, pos, mat)
            jac = ik.hinge_jacobian(dd.xanchor, dd.xaxis, pos)
            dq, _ = ik.dls_step(jac, err, 1e-4)
            return q + dq

        return jax.lax.fori_loop(0, iters, body, self._q_seed)

    # ------------------------------------------------------------------ Env API
    def reset(self, rng: jax.Array, retarget: Retarget | None = None) -> brax_base.State:
        """A fresh episode from a start pose drawn with ``rng``; ``retarget`` (see :meth:`step`)
        sets the first target before the observation is built."""
        cfg = self._config
        rng, k_start, k_bias, k_noise = jax.random.split(rng, 4)
        half = jnp.asarray(cfg.start_range)
        p0 = jnp.asarray(cfg.start_pose) + jax.random.uniform(k_start, (6,), minval=-half, maxval=half)
        # The episode's cell: the beliefs from the bias key (the fixture error folded from it),
        # the model-level draw folded from it too, so each draw is independent of the others.
        fixture, bias = unc_lib.sample_beliefs(cfg.uncertainty, k_bias)
        cell_draw = (unc_lib.sample(cfg.uncertainty, cfg.scene, jax.random.fold_in(k_bias, 3))
                     if cfg.uncertainty.model_varies else unc_lib.CellDraw.of_scene(cfg.scene))
        sys = self.cell_sys(cell_draw)
        d = mjx.make_data(sys)
        q0 = self._ik_reset(sys, d, p0, SensorCalibration(zero=jnp.zeros(6), bias=jnp.zeros(6), fixture=fixture))
        d = d.replace(qpos=q0, qvel=jnp.zeros_like(d.qvel), ctrl=q0)
        d = mjx.forward(sys, d)
        calib = SensorCalibration(zero=self.read_sensor(d), bias=bias, fixture=fixture)
        meas = self.measure(d, self.read_sensor(d), calib, self._noise(k_noise))
        faults = None
        if cfg.sensor_faults.enabled:  # its key is folded from the bias key too
            faults = faults_lib.FaultState.start(cfg.sensor_faults, jax.random.fold_in(k_bias, 2), q0, d.qvel,
                                                 self.read_sensor(d), cfg.episode_length * cfg.n_substeps)
        ps = InsertionState(
            faults=faults,
            wrench=meas.wrench,
            data=d,
            tick=TickState.start(meas.p, q0),
            calib=calib,
            target=jnp.zeros(6),
            rng=rng,
            step=jnp.zeros((), jnp.int32),
            last_action=jnp.zeros(self.action_size),
            cell=cell_draw,
        )
        if retarget is not None:
            ps = ps.replace(target=retarget(ps, self.measure(d, self.read_sensor(d), calib).p))
        obs = self.observe(ps.target, meas.p, ps.wrench, meas.p_dot, ps.step, ps.last_action)
        metrics = {k: jnp.zeros((), jnp.float32) for k in self.metric_keys}
        return brax_base.State(pipeline_state=ps, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                               metrics=metrics, info={"truncation": jnp.zeros((), jnp.float32)})

    def observe(self, target, p, wrench, p_dot, step, last_action) -> jnp.ndarray:
        """The policy's observation (layout in the module doc) from what a robot has: the
        tracking target, the measured pose, the step's mean wrench, the twist, the policy
        step count and the last action. Training and the deployment wrapper both call it."""
        cfg = self._config
        p_max = jnp.asarray(cfg.reward.p_max)
        blocks = {"pose_error": spatial.pose_error(target, p) / p_max,
                  "wrench": wrench / jnp.asarray(cfg.reward.f_max),
                  "twist": p_dot / jnp.asarray(cfg.obs_vel_scale),
                  "goal_pose": spatial.pose_error(p, jnp.zeros(6)) / p_max,
                  "phase": jnp.asarray(step, jnp.float32)[None] / cfg.episode_length}
        assert all(blocks[k].shape[-1] == sl.stop - sl.start for k, sl in OBS_BLOCKS.items())  # trace time
        obs = jnp.concatenate([blocks[k] for k in OBS_BLOCKS]
                              + [last_action if cfg.obs_last_action else jnp.zeros((0,), jnp.float32)])
        return jnp.nan_to_num(obs, nan=0.0, posinf=10.0, neginf=-10.0)

    def control_tick(self, kin, raw_wrench, tick: TickState, gains, target, calib: SensorCalibration,
                     noise=None) -> TickOutput:
        """One 2 ms controller tick: measure, parallel controller, one DLS IK step, fail-safe.

        ``kin`` and ``raw_wrench`` as for :meth:`measure` (plus ``kin.qpos``): the env passes
        ``mjx.Data`` and its sensor reading, the CPU deployment wrapper native MuJoCo's
        kinematics and the robot's reading, so training and deployment run this same function.
        Returns the next tick state (its ``q_target`` is the joint target to send) and the
        tick's fail-safe flags.
        """
        cfg = self._config
        fs = cfg.failsafe
        d = kin
        q_target, stopped = tick.q_target, tick.stopped
        meas = self.measure(d, raw_wrench, calib, noise)
        ctrl, _ = controller.control_step(cfg.controller, gains, tick.ctrl, target, meas.p, meas.p_dot, meas.wrench,
                                          jnp.asarray(cfg.f_goal), cfg.control_dt)
        # Pose command (task frame) -> world -> one DLS step from the measured joints.
        tpos, tmat = self.task_frame(d, calib)
        pos_c = tpos + tmat @ ctrl.p_cmd[:3]
        mat_c = tmat @ spatial.euler_to_mat(ctrl.p_cmd[3:])
        err = ik.pose_error_world(pos_c, mat_c, meas.pos, meas.mat)
        dq, residual = ik.dls_step(meas.jac, err, cfg.ik_damping, cfg.ik_solver)
        q_new = d.qpos + dq
        # Fail-safe 1: IK solution.
        ik_ok = failsafe.check_ik(q_new, residual, self._joint_range, fs.ik_tol)
        q_new = jnp.where(ik_ok, q_new, q_target)
        # Fail-safe 2: joint velocity.
        q_new, v_lim = failsafe.limit_joint_velocity(q_new, q_target, jnp.asarray(fs.speed_limit), cfg.control_dt)
        # Fail-safe 3: contact force (reactive): stop where the arm is.
        violated = failsafe.force_exceeded(meas.wrench, fs.force_limit, fs.torque_limit)
        newly = violated & ~stopped
        stopped = stopped | violated
        q_hold = jnp.where(newly, d.qpos, q_target)
        q_new = jnp.where(stopped, q_hold, q_new)
        return TickOutput(state=TickState(ctrl=ctrl, q_target=q_new, stopped=stopped), ik_ok=ik_ok, jvel_limited=v_lim,
                          violated=violated, wrench=meas.wrench, p=meas.p)

    def run_ticks(self, ps: InsertionState, gains, key: jax.Array):
        """One policy step's ``n_substeps`` controller ticks and physics steps from ``ps`` with
        ``gains`` (sensor noise keys from ``key``): ``(data, tick state, _TickStats, fault state)``
        (the last ``None`` with sensor faults off). The tick loop of :meth:`step` (``bench
        tick`` times it alone)."""
        keys = jax.random.split(key, self._config.n_substeps)
        sys = self.cell_sys(ps.cell)
        if ps.faults is not None:
            return self._run_faulty_ticks(sys, ps, gains, keys)

        def tick(carry, k):
            d, tick_state, stats = carry
            out = self.control_tick(d, self.read_sensor(d), tick_state, gains, ps.target, ps.calib, self._noise(k))
            d = mjx.step(sys, d.replace(ctrl=out.state.q_target))
            return (d, out.state, stats.add(out)), None

        (d, tick_state, stats), _ = jax.lax.scan(tick, (ps.data, ps.tick, _TickStats.zero()), keys)
        return d, tick_state, stats, None

    def _run_faulty_ticks(self, sys, ps: InsertionState, gains, keys):
        """:meth:`run_ticks` with sensor faults: each tick's readings pass the fault injection
        and then the checks (:func:`hybrid_assembly.robot.sensor_faults.guard_check`) before the
        controller sees them. A stop holds the last command for the rest of the step. The frozen or held joint reading
        is what the IK step starts from; the pose is measured from the true joints (the checks
        stop a frozen encoder within ``sensor_guard.max_frozen_ticks``)."""
        cfg = self._config

        def tick(carry, k):
            d, tick_state, stats, fs = carry
            fs, q, qd, raw, fresh = faults_lib.inject(cfg.sensor_faults, fs, jax.random.fold_in(k, 1), d.qpos,
                                                      d.qvel, self.read_sensor(d))
            g = faults_lib.guard_check(cfg.sensor_guard, fs.guard, q, qd, raw, fresh, tick_state.q_target,
                                       fs.q_sent_before)
            stop = fs.stopped | (g.stop > 0)
            out = self.control_tick(d.replace(qpos=g.q, qvel=g.qd), g.wrench, tick_state, gains, ps.target, ps.calib,
                                    self._noise(k))
            out = out.replace(state=out.state.replace(q_target=jnp.where(stop, tick_state.q_target,
                                                                         out.state.q_target)))
            # After a stop the checks rest: the state, bits and reason stay those of the stopping tick.
            live = ~fs.stopped
            fs = fs.replace(guard=jax.tree.map(lambda n, o: jnp.where(live, n, o), g.state, fs.guard),
                            q_sent_before=tick_state.q_target, stopped=stop,
                            code=fs.code | jnp.where(live, g.code, 0), reason=jnp.where(live, g.stop, fs.reason))
            d = mjx.step(sys, d.replace(ctrl=out.state.q_target))
            return (d, out.state, stats.add(out), fs), None

        fs0 = ps.faults.replace(code=jnp.zeros((), jnp.int32))
        (d, tick_state, stats, fs), _ = jax.lax.scan(tick, (ps.data, ps.tick, _TickStats.zero(), fs0), keys)
        return d, tick_state, stats, fs

    def seated(self, true_pose: jax.Array):
        """``(seated, position error [m], rotation error [rad])`` of the part's true pose (task
        frame) against the goal: the task's success criterion, within ``goal_tol_pos`` /
        ``goal_tol_rot``. The env's step and the deployed episode both judge seating with it."""
        goal_err = spatial.pose_error(jnp.zeros(6), jnp.asarray(true_pose))
        pos_err, rot_err = jnp.linalg.norm(goal_err[:3]), jnp.linalg.norm(goal_err[3:])
        return (pos_err < self._config.goal_tol_pos) & (rot_err < self._config.goal_tol_rot), pos_err, rot_err

    @staticmethod
    def terminal(state: brax_base.State) -> jax.Array:
        """Whether each episode that ``state`` ends, ends in a terminal state (no bootstrap:
        :func:`terminal_rule`, from ``state.metrics``); an end that is not terminal is the time
        limit, a truncation. :meth:`step` writes the same as ``state.info['truncation']``, which
        training's discount reads; Brax's EpisodeWrapper overwrites that key with its own rule,
        so :class:`hybrid_assembly.learning.brax_training.TruncationWrapper` restores it from this."""
        m = state.metrics
        sensor_stop = m["sensor_stop"] > 0 if "sensor_stop" in m else jnp.zeros_like(m["success"], bool)
        return terminal_rule(m["success"] > 0, state.pipeline_state.tick.stopped, sensor_stop, m["nan"] > 0)

    def step(self, state: brax_base.State, action: jax.Array, retarget: Retarget | None = None) -> brax_base.State:
        """One 20 Hz policy step: ``n_substeps`` controller ticks and physics steps.

        ``retarget(ps, p) -> p_l`` (a trajectory level, e.g. :class:`hybrid_assembly.imitation.guidance.GuidedEnv`)
        sets the tracking target for the next step from the new state and its noise-free
        measured pose, before the observation is built. The reward is that of the target
        tracked during this step.
        """
        cfg = self._config
        ps: InsertionState = state.pipeline_state
        action = jnp.clip(action, -1.0, 1.0)
        gains = action_spaces.action_to_gains(self._space, cfg.gains, applied_action(cfg, action, state.obs))
        f_goal = jnp.asarray(cfg.f_goal)
        rng, k_ticks = jax.random.split(ps.rng)
        d, tick_state, stats, faults = self.run_ticks(ps, gains, k_ticks)

        ps = ps.replace(data=d, tick=tick_state, rng=rng, step=ps.step + 1, last_action=action,
                        wrench=stats.wrench_sum / cfg.n_substeps, faults=faults)
        stopped = tick_state.stopped
        sensor_stop = jnp.zeros((), bool) if faults is None else faults.stopped
        meas = self.measure(d, self.read_sensor(d), ps.calib)
        seated, pos_err, rot_err = self.seated(self.true_pose(d))
        nan = ~(jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel)))
        force_violation = stopped & ~state.pipeline_state.tick.stopped
        success = seated & ~stopped & ~nan & ~sensor_stop
        p_rew, f_rew = self.reward_inputs(ps, meas.p)
        terms = reward.reward_terms(cfg.reward, spatial.pose_error(ps.target, p_rew), f_goal - f_rew,
                                    success, force_violation, ps.step, cfg.episode_length, action[:6])
        terminal = terminal_rule(success, stopped, sensor_stop, nan)
        done = terminal | (ps.step >= cfg.episode_length)
        r = jnp.where(nan, 0.0, terms["total"])
        metrics = {
            "r_pose": terms["r_pose"], "r_force": terms["r_force"], "r_gamma": terms["r_gamma"], "r_motion": terms["r_motion"],
            "success": success, "force_violation": force_violation, "ik_fail": stats.n_ik, "jvel_limited": stats.n_v,
            "peak_force": stats.peak, "pos_error": pos_err, "rot_error": rot_err, "nan": nan,
        }
        if faults is not None:
            metrics.update(sensor_code=faults.code, sensor_stop=sensor_stop)
        # Same dtypes (and no weak types) as reset's, so a jitted step never retraces.
        # Keys that wrappers added (Brax's EvalWrapper adds "reward") pass through unchanged.
        metrics = {**state.metrics, **{k: jnp.asarray(metrics[k], jnp.float32) for k in self.metric_keys}}
        if retarget is not None:
            ps = ps.replace(target=retarget(ps, meas.p))
        obs = self.observe(ps.target, meas.p, ps.wrench, meas.p_dot, ps.step, ps.last_action)
        # ``truncation`` as Brax's wrappers read it: an end that is not terminal (the time limit).
        info = {**state.info, "truncation": (done & ~terminal).astype(jnp.float32)}
        return state.replace(pipeline_state=ps, obs=obs, reward=jnp.asarray(r, jnp.float32),
                             done=done.astype(jnp.float32), metrics=metrics, info=info)


@struct.dataclass
class _TickStats:
    """Fail-safe counts, peak force and wrench sum over one policy step's ticks."""

    n_ik: jnp.ndarray
    n_v: jnp.ndarray
    peak: jnp.ndarray
    wrench_sum: jnp.ndarray

    @classmethod
    def zero(cls) -> _TickStats:
        return cls(n_ik=jnp.zeros((), jnp.int32), n_v=jnp.zeros((), jnp.int32), peak=jnp.zeros(()),
                   wrench_sum=jnp.zeros(6))

    def add(self, out: TickOutput) -> _TickStats:
        return _TickStats(n_ik=self.n_ik + (~out.ik_ok), n_v=self.n_v + out.jvel_limited,
                          peak=jnp.maximum(self.peak, jnp.linalg.norm(out.wrench[:3])),
                          wrench_sum=self.wrench_sum + out.wrench)


def set_target(state: brax_base.State, target: jax.Array) -> brax_base.State:
    """Set the tracking target ``p_l`` (task frame) of one env's state, or a batch's."""
    ps = state.pipeline_state
    target = jnp.broadcast_to(jnp.asarray(target, ps.target.dtype), ps.target.shape)
    return state.replace(pipeline_state=ps.replace(target=target))


def terminal_rule(seated, force_stop, sensor_stop, nonfinite):
    """The one rule for how an episode ends for good: seated, stopped by the force fail-safe,
    stopped by the sensor checks, or a non-finite physics state. The step's ``done`` is this or
    the time limit; only the time limit is a truncation (the value of what follows is
    bootstrapped). :meth:`InsertionEnv.step`, training's discount and the Brax wrappers go through
    it; the deployed episode stops on the same four (seating judged by :meth:`InsertionEnv.seated`)
    and on its hardware's own limits."""
    return seated | force_stop | sensor_stop | nonfinite


def measure_state(env: InsertionEnv, state: brax_base.State) -> Measurement:
    """Noise-free measurement of one env's state (for logging and tools)."""
    ps = state.pipeline_state
    return env.measure(ps.data, env.read_sensor(ps.data), ps.calib)

