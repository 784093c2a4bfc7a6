"""What a real assembly cell does not tell the robot: the uncertainty every episode draws anew.

On the nominal cell (every width zero) the robot knows the fixture's pose exactly, its F/T
sensor reads true after zeroing, and the part, the fit and the servos are as modelled. A real
cell is not like that (the paper's robot located its parts by calibration and AR markers, and
its wrist sensor drifted); :class:`Uncertainty` says how far each quantity may be off, and
every ``reset`` draws one :class:`CellDraw` from it, uniformly:

* the **belief error of the fixture's pose** (x and y along the fixture [m], yaw [rad]): the
  robot plans, measures and commands in the believed frame, the part seats in the true one;
* the **F/T offset after zeroing** (force [N], torque [N m], per axis, task frame);
* the **clearance** of the fit (the fixture's boxes moved and resized exactly as the scene
  config would build them: their corners are linear in the clearance);
* the **friction** of every part-fixture pair;
* the **grasp**: the part's position offset in the hand and a tilt about its y axis (the robot
  keeps believing the nominal grasp, so this is an unobserved error);
* the **servo stiffness**: the joints' position-servo ``kp`` scaled (the arm follows its
  targets more or less tightly than modelled).

The first two live in the episode's :class:`~hybrid_assembly.envs.insertion.SensorCalibration`
(what the robot believes), the rest in the episode's model: :class:`CellModel` builds the MJX
model of a draw from the env's own (``sys.tree_replace`` of the fields that vary, so a batch
of episodes steps a batch of models under ``vmap``, as Brax's domain randomisation does). A
config whose widths are all zero is the nominal cell and changes nothing: not a draw, not a
model field, not a compiled program.

Each task names its distributions (``nominal`` and ``robust``, :func:`named`); the ranges of
``robust`` and why they are what they are: ``docs/uncertainty.md``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """Half-widths (or ranges) of what a cell does not tell the robot; zero: known exactly."""

    fixture_xy: tuple[float, float] = (0.0, 0.0)
    """Half-widths of the belief error of the fixture's position along its x and y [m]."""
    fixture_yaw: float = 0.0
    """Half-width of the belief error of the fixture's yaw about its z [rad]."""
    ft_bias: tuple[float, float] = (0.0, 0.0)
    """Half-widths of the F/T offset after zeroing, per axis (force [N], torque [N m])."""
    clearance_range: tuple[float, float] | None = None
    """Range of the fit's total clearance [m] (None: the scene's own ``clearance``; the
    ``_range`` keeps the scene field's short name for ``--set``)."""
    friction_range: tuple[float, float] | None = None
    """Range of the part-fixture sliding friction (None: the scene's own ``friction``)."""
    grasp_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Half-widths of the part's position offset in the hand along the part's own axes (x along
    the foot, y across, z up the leg: the task frame's axes when seated) [m]."""
    grasp_tilt: float = 0.0
    """Half-width of the part's tilt in the hand about its y axis [rad]."""
    servo_gain: tuple[float, float] | None = None
    """Range of the multiplier on the joint servos' stiffness (None: as modelled)."""

    def __post_init__(self):
        if len(self.fixture_xy) != 2 or len(self.ft_bias) != 2 or len(self.grasp_pos) != 3:
            raise ValueError("fixture_xy and ft_bias take 2 half-widths, grasp_pos 3")
        widths = (*self.fixture_xy, self.fixture_yaw, *self.ft_bias, *self.grasp_pos, self.grasp_tilt)
        if min(widths) < 0:
            raise ValueError(f"half-widths must be >= 0, got {self}")
        for name in ("clearance_range", "friction_range", "servo_gain"):
            r = getattr(self, name)
            if r is not None and not (len(r) == 2 and 0 < r[0] <= r[1]):
                raise ValueError(f"{name} must be a range (lo, hi) with 0 < lo <= hi, got {r}")
        if self.clearance_range is not None and self.clearance_range[1] > 0.005:
            raise ValueError(f"clearance_range must stay within 5 mm, got {self.clearance_range}")

    @property
    def fixture_varies(self) -> bool:
        return any(self.fixture_xy) or self.fixture_yaw > 0

    @property
    def model_varies(self) -> bool:
        """Whether a draw changes the MJX model (clearance, friction, grasp or servos)."""
        return (self.clearance_range is not None or self.friction_range is not None or any(self.grasp_pos)
                or self.grasp_tilt > 0 or self.servo_gain is not None)

    @property
    def nominal(self) -> bool:
        return not (self.fixture_varies or any(self.ft_bias) or self.model_varies)


NOMINAL = Uncertainty()
"""The nominal cell: everything known exactly (the paper's simulation; tests and parity)."""


@struct.dataclass
class CellDraw:
    """One episode's model-level draw (the belief errors are in the episode's calibration)."""

    clearance: jax.Array
    """Total clearance of the fit [m]."""
    friction: jax.Array
    """Part-fixture sliding friction."""
    grasp_pos: jax.Array
    """(3,) offset of the part in the hand [m]."""
    grasp_tilt: jax.Array
    """Tilt of the part in the hand about its y axis [rad]."""
    servo_gain: jax.Array
    """Multiplier on the servos' stiffness."""

    @classmethod
    def of_scene(cls, scene) -> CellDraw:
        """The nominal draw: the scene as built."""
        return cls(clearance=jnp.asarray(scene.clearance, jnp.float32), friction=jnp.asarray(scene.friction, jnp.float32),
                   grasp_pos=jnp.zeros(3), grasp_tilt=jnp.zeros(()), servo_gain=jnp.ones(()))


def _uniform(key, rng, default):
    if rng is None:
        return jnp.asarray(default, jnp.float32)
    return jax.random.uniform(key, minval=rng[0], maxval=rng[1])


def sample(unc: Uncertainty, scene, key: jax.Array) -> CellDraw:
    """One episode's model-level draw (uniform in every range; the scene's values where none)."""
    k_c, k_f, k_gp, k_gt, k_s = jax.random.split(key, 5)
    gp = jnp.asarray(unc.grasp_pos)
    return CellDraw(clearance=_uniform(k_c, unc.clearance_range, scene.clearance),
                    friction=_uniform(k_f, unc.friction_range, scene.friction),
                    grasp_pos=jax.random.uniform(k_gp, (3,), minval=-gp, maxval=gp),
                    grasp_tilt=jax.random.uniform(k_gt, minval=-unc.grasp_tilt, maxval=unc.grasp_tilt),
                    servo_gain=_uniform(k_s, unc.servo_gain, 1.0))


def sample_beliefs(unc: Uncertainty, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(fixture (3,), ft_bias (6,))``: one episode's belief error of the fixture pose
    (x, y [m], yaw [rad]) and F/T offset (force, torque per axis). ``key`` draws the offset,
    ``fold_in(key, 1)`` the fixture error."""
    half = jnp.asarray([*unc.fixture_xy, unc.fixture_yaw], jnp.float32)
    fixture = jax.random.uniform(jax.random.fold_in(key, 1), (3,), minval=-half, maxval=half)
    bias_half = jnp.repeat(jnp.asarray(unc.ft_bias, jnp.float32), 3)
    return fixture, jax.random.uniform(key, (6,), minval=-bias_half, maxval=bias_half)


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return jnp.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                      w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


class CellModel:
    """Builds the MJX model of a :class:`CellDraw` from a task's nominal model."""

    def __init__(self, mj_model: mujoco.MjModel, scene, unc: Uncertainty):
        self.unc = unc
        from hybrid_assembly.envs import cell

        wider = dataclasses.replace(scene, clearance=scene.clearance + 1e-3)
        boxes0, boxes1 = scene.fixture_boxes(), wider.fixture_boxes()
        rot0, rot1 = cell.rotated_boxes(scene), cell.rotated_boxes(wider)
        self._ids = np.array([mj_model.geom(n).id for n in [*boxes0, *rot0]])

        def pos(b, r):
            return np.stack([(lo + hi) / 2 for lo, hi in b.values()] + [c for c, _, _ in r.values()])

        def size(b, r):
            return np.stack([(hi - lo) / 2 for lo, hi in b.values()] + [h for _, h, _ in r.values()])

        self._c0 = float(scene.clearance)
        self._pos0, self._size0 = pos(boxes0, rot0), size(boxes0, rot0)
        # Exact: every corner (and a turned box's centre and size) is linear in the clearance.
        self._dpos = (pos(boxes1, rot1) - self._pos0) / 1e-3
        self._dsize = (size(boxes1, rot1) - self._size0) / 1e-3
        self._part = mj_model.body("part").id
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, mj_model.body_quat[self._part])
        self._part_axes = rot.reshape(3, 3)  # the part's axes in its parent's (the tool's) frame

    def sys_for(self, sys, draw: CellDraw):
        """``sys`` (the nominal MJX model) with the fields of ``draw`` that this distribution
        varies; ``sys`` itself on the nominal cell."""
        u = self.unc
        if not u.model_varies:
            return sys
        fields = {}
        if u.clearance_range is not None:
            dc = draw.clearance - self._c0
            fields["geom_pos"] = sys.geom_pos.at[self._ids].set(self._pos0 + dc * self._dpos)
            fields["geom_size"] = sys.geom_size.at[self._ids].set(self._size0 + dc * self._dsize)
        if u.friction_range is not None:
            fields["pair_friction"] = sys.pair_friction.at[:, 0:2].set(draw.friction)
        if any(u.grasp_pos) or u.grasp_tilt > 0:
            fields["body_pos"] = sys.body_pos.at[self._part].add(jnp.asarray(self._part_axes, jnp.float32) @ draw.grasp_pos)
            # The part's y axis is the flange's x axis: tilt about it, in the part's own frame.
            t = draw.grasp_tilt
            q_tilt = jnp.array([jnp.cos(t / 2), 0.0, jnp.sin(t / 2), 0.0])
            fields["body_quat"] = sys.body_quat.at[self._part].set(_quat_mul(sys.body_quat[self._part], q_tilt))
        if u.servo_gain is not None:
            # Position servos: force = kp * ctrl - kp * q - kv * qd (gainprm[0] = kp, biasprm[1] = -kp).
            fields["actuator_gainprm"] = sys.actuator_gainprm.at[:, 0].multiply(draw.servo_gain)
            fields["actuator_biasprm"] = sys.actuator_biasprm.at[:, 1].multiply(draw.servo_gain)
        return sys.tree_replace(fields)


def privileged(unc: Uncertainty, scene, draw: CellDraw, fixture: jax.Array, ft_bias: jax.Array) -> jax.Array:
    """The episode's true cell as a vector in about [-1, 1] (0: nominal) for a critic that may
    see what the policy cannot (an asymmetric critic): fixture error (3), F/T offset (6),
    clearance, friction, grasp offset (3) and tilt, servo gain; each divided by its width (a
    quantity the distribution holds fixed reads 0)."""
    def scaled(x, half):
        half = jnp.asarray(half, jnp.float32)
        return jnp.where(half > 0, x / jnp.where(half > 0, half, 1.0), 0.0)

    def centred(x, rng, default):
        if rng is None:
            return jnp.zeros(jnp.shape(x))
        mid, half = (rng[0] + rng[1]) / 2, (rng[1] - rng[0]) / 2
        return (x - mid) / half if half > 0 else jnp.zeros(jnp.shape(x))

    return jnp.concatenate([
        scaled(fixture, [*unc.fixture_xy, unc.fixture_yaw]),
        scaled(ft_bias, np.repeat(unc.ft_bias, 3)),
        jnp.stack([centred(draw.clearance, unc.clearance_range, scene.clearance),
                   centred(draw.friction, unc.friction_range, scene.friction)]),
        scaled(draw.grasp_pos, unc.grasp_pos),
        scaled(draw.grasp_tilt, unc.grasp_tilt)[None],
        centred(draw.servo_gain, unc.servo_gain, 1.0)[None],
    ])


PRIVILEGED_SIZE = 16
"""Length of :func:`privileged`'s vector."""

__all__ = ["Uncertainty", "NOMINAL", "CellDraw", "CellModel", "sample", "sample_beliefs", "privileged",
           "PRIVILEGED_SIZE"]
