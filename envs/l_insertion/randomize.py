"""Domain randomisation of an assembly cell's model (any task's), Brax ``randomization_fn`` style.

``domain_randomize(sys, rng)`` takes the MJX model and a batch of keys (one per env) and
returns ``(batched_sys, in_axes)`` for ``brax.envs.wrappers.training.wrap(...,
randomization_fn=...)`` or ``DomainRandomizationVmapWrapper``:

* clearance of the fit (fixture boxes moved and resized exactly as ``SceneConfig.clearance``
  would build them: their corners are linear in the clearance),
* friction of every part-fixture pair,
* grasp: L's pose in the hand (position offset and a tilt about the part's y axis); the
  robot keeps believing the nominal grasp, so this is an unobserved error,
* servo gain: the joints' position-servo stiffness ``kp`` scaled (the arm follows its targets
  more or less tightly than modelled).

The F/T sensor's noise and offset and the error of the robot's belief of the fixture pose
are per-reading and per-episode quantities, not model fields: set ``ft_noise_std``,
``ft_bias_range`` and ``fixture_error_range`` in the env config and every reset samples them
(training's ``domain_randomization`` sets the last two from :attr:`RandomizationConfig.ft_bias`
and :attr:`RandomizationConfig.fixture_error`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from hybrid_assembly.envs.l_insertion import scene as scene_lib


@dataclasses.dataclass(frozen=True)
class RandomizationConfig:
    """Ranges of the randomised model fields (uniform)."""

    clearance_range: tuple[float, float] = (0.0006, 0.001)
    """Total clearance of the fit [m] (``_range``: the scene's own ``clearance`` keeps its short name in ``--set``)."""
    friction_range: tuple[float, float] = (0.2, 0.5)
    """Sliding friction of the part-fixture pairs."""
    grasp_pos: float = 0.0005
    """Half-width of the grasp position offset per axis [m]."""
    grasp_tilt: float = float(np.deg2rad(1.0))
    """Half-width of the grasp tilt about the part's y axis [rad]."""
    servo_gain: tuple[float, float] = (0.8, 1.2)
    """Range of the multiplier on the joint servos' stiffness ``kp``."""
    ft_bias: tuple[float, float] = (0.5, 0.02)
    """Half-width of the per-episode F/T offset after zeroing (force [N], torque [N m]), which
    training with domain randomisation puts into the env's ``ft_bias_range``."""
    fixture_error: tuple[float, float] = (0.001, 0.01)
    """Half-width of the per-episode error of the believed fixture pose (position along the
    fixture's x and y [m], yaw [rad]), which training with domain randomisation puts into the
    env's ``fixture_error_range``: the robot works in the believed frame, the part seats in the
    true one."""


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return jnp.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                      w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _fixture_geometry(mj_model: mujoco.MjModel, scene_cfg: scene_lib.SceneConfig, clearance: float):
    boxes = dataclasses.replace(scene_cfg, clearance=clearance).fixture_boxes()
    ids = np.array([mj_model.geom(n).id for n in boxes])
    pos = np.stack([(lo + hi) / 2 for lo, hi in boxes.values()])
    size = np.stack([(hi - lo) / 2 for lo, hi in boxes.values()])
    return ids, pos, size


def make_randomization_fn(mj_model: mujoco.MjModel, scene_cfg: scene_lib.SceneConfig,
                          cfg: RandomizationConfig = RandomizationConfig()):
    """Build ``randomize(sys, rng) -> (sys_v, in_axes)`` for this model."""
    lo_c, hi_c = cfg.clearance_range
    if not 0 < lo_c <= hi_c:
        raise ValueError(f"clearance range must satisfy 0 < lo <= hi, got {cfg.clearance_range}")
    ids, pos0, size0 = _fixture_geometry(mj_model, scene_cfg, lo_c)
    _, pos1, size1 = _fixture_geometry(mj_model, scene_cfg, lo_c + 1e-3)
    dpos, dsize = (pos1 - pos0) / 1e-3, (size1 - size0) / 1e-3  # exact: corners are linear in c
    part_body = mj_model.body("part").id
    lo_g, hi_g = cfg.servo_gain
    if not 0 < lo_g <= hi_g:
        raise ValueError(f"servo gain range must satisfy 0 < lo <= hi, got {cfg.servo_gain}")

    def randomize(sys, rng):
        @jax.vmap
        def one(key):
            k_c, k_f, k_gp, k_gt, k_s = jax.random.split(key, 5)
            c = jax.random.uniform(k_c, minval=lo_c, maxval=hi_c)
            geom_pos = sys.geom_pos.at[ids].set(pos0 + (c - lo_c) * dpos)
            geom_size = sys.geom_size.at[ids].set(size0 + (c - lo_c) * dsize)
            mu = jax.random.uniform(k_f, minval=cfg.friction_range[0], maxval=cfg.friction_range[1])
            pair_friction = sys.pair_friction.at[:, 0:2].set(mu)
            off = jax.random.uniform(k_gp, (3,), minval=-cfg.grasp_pos, maxval=cfg.grasp_pos)
            tilt = jax.random.uniform(k_gt, minval=-cfg.grasp_tilt, maxval=cfg.grasp_tilt)
            body_pos = sys.body_pos.at[part_body].add(off)
            # The part's y axis is the flange's x axis: tilt about it, in the part's own frame.
            q_tilt = jnp.array([jnp.cos(tilt / 2), 0.0, jnp.sin(tilt / 2), 0.0])
            body_quat = sys.body_quat.at[part_body].set(_quat_mul(sys.body_quat[part_body], q_tilt))
            # Position servos: force = kp * ctrl - kp * q - kv * qd (gainprm[0] = kp, biasprm[1] = -kp).
            g = jax.random.uniform(k_s, minval=lo_g, maxval=hi_g)
            gainprm = sys.actuator_gainprm.at[:, 0].multiply(g)
            biasprm = sys.actuator_biasprm.at[:, 1].multiply(g)
            return geom_pos, geom_size, pair_friction, body_pos, body_quat, gainprm, biasprm

        geom_pos, geom_size, pair_friction, body_pos, body_quat, gainprm, biasprm = one(rng)
        fields = {"geom_pos": geom_pos, "geom_size": geom_size, "pair_friction": pair_friction,
                  "body_pos": body_pos, "body_quat": body_quat, "actuator_gainprm": gainprm,
                  "actuator_biasprm": biasprm}
        in_axes = jax.tree.map(lambda _: None, sys)
        in_axes = in_axes.tree_replace({k: 0 for k in fields})
        sys_v = sys.tree_replace(fields)
        return sys_v, in_axes

    return randomize


def domain_randomize(env, rng, cfg: RandomizationConfig = RandomizationConfig()):
    """Randomise ``env.sys`` over a batch of keys ``rng`` (shape ``(n, 2)``)."""
    return make_randomization_fn(env.mj_model, env.config.scene, cfg)(env.sys, rng)


__all__ = ["RandomizationConfig", "make_randomization_fn", "domain_randomize"]
