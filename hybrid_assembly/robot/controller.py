"""Parallel position/force controller for one env (vmap it for a batch).

Per 2 ms tick (paper Fig. 1; DESIGN.md section 5)::

    p_e   = p_l - p                                   pose error (task frame)
    u_pd  = K_p^p * p_e - K_d^p * p_dot               PD on pose, K_d^p = 2 sqrt(K_p^p)
    f_e   = f_g - f                                   force error (f: the part's contact wrench)
    I    += (1 - S) f_e * dt                          time integral [N s, N m s]
    u_pi  = K_p^f * f_e + K_i^f * I                   PI on force, K_i^f = 0.01 K_p^f [1/s]
    delta = S (u_pd + a_p) + (I - S) u_pi             twist (m/s, rad/s)
    p_c  += delta * dt                                pose command, integrated

``delta`` is scaled down as a whole where an axis exceeds ``max_twist``; ``p_c`` is kept within
``max_lead`` of the measured pose (anti-windup: the UR3e's joint servos make a held part tens of
kN/m stiff, so a command that winds up against a wall is tens of newtons per millimetre) and
the integral is clipped to ``+-int_limit``.

``f`` is the wrench the part exerts on its environment and ``f_g`` the wrench it should exert
(0 for the L insertion, 10 N along the insertion axis for HDMI): a part pressed too hard into
a wall has ``f_e`` pointing away from the wall, so the force loop backs off. The integral is a
time integral as in a continuous PI (and the authors' later UR3e controller), so with
``K_i^f = 0.01 K_p^f`` it corrects a steady force error at 1 % of the proportional rate per
second and a small sensor offset cannot drive a force-controlled axis away.
Angular components treat Euler-angle rates as angular velocity, which holds near the
upright pose the L-insertion works in.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

from hybrid_assembly.robot.action_spaces import ControllerGains
from hybrid_assembly.robot.spatial import pose_error


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Static settings of the parallel controller."""

    max_twist: tuple[float, ...] = (0.05, 0.05, 0.05, 0.5, 0.5, 0.5)
    """Largest twist per axis [m/s, rad/s]; a larger delta is scaled down as a whole."""
    max_lead: tuple[float, ...] = (0.001, 0.001, 0.001, 0.004, 0.004, 0.004)
    """Largest allowed |p_c - p| per axis [m, rad]. The servo lag at 25 mm/s / 0.2 rad/s in
    free space; against a wall about 9 N (1 mm) and 1.2-2 N m (4 mrad of the wrist servos'
    300-500 N m/rad), below the fail-safe's 30 N / 3 N m (a 5 mm / 0.05 rad lead tripped it
    on every jam)."""
    int_limit: tuple[float, ...] = (20.0, 20.0, 20.0, 2.0, 2.0, 2.0)
    """Clip of the force-error integral I [N s, N m s]."""


@struct.dataclass
class ControllerState:
    """What the controller carries from tick to tick."""

    p_cmd: jnp.ndarray  # (6,) pose command in the task frame
    f_int: jnp.ndarray  # (6,) time integral of the force error [N s, N m s]


def init_state(p: jnp.ndarray) -> ControllerState:
    """Controller state at rest at pose ``p``."""
    return ControllerState(p_cmd=p, f_int=jnp.zeros(6, p.dtype))


def control_step(
    cfg: ControllerConfig,
    gains: ControllerGains,
    state: ControllerState,
    p_target: jnp.ndarray,
    p: jnp.ndarray,
    p_dot: jnp.ndarray,
    f: jnp.ndarray,
    f_goal: jnp.ndarray,
    dt: float,
) -> tuple[ControllerState, jnp.ndarray]:
    """One controller tick of period ``dt`` (the env's ``control_dt``: the scene's physics step).

    Args:
      cfg: static configuration.
      gains: controller parameters from the action (see :mod:`hybrid_assembly.robot.action_spaces`).
      state: previous controller state.
      p_target: tracking target p_l (6,).
      p: measured pose (6,).
      p_dot: measured twist (6,) [m/s, rad/s].
      f: measured contact wrench (6,) [N, N m] the part exerts, task frame.
      f_goal: reference wrench f_g (6,).
      dt: tick period [s].

    Returns:
      ``(new_state, delta)``: the new state (whose ``p_cmd`` is the pose command to send) and
      the twist ``delta`` that was integrated.
    """
    p_e = pose_error(p_target, p)
    u_pd = gains.kp_pos * p_e - gains.kd_pos * p_dot
    f_e = f_goal - f
    lim = jnp.asarray(cfg.int_limit)
    # Conditional integration: an axis accumulates only the share (1 - s) the force loop has
    # on it, so a position-controlled axis does not wind up an integral it cannot act on.
    f_int = jnp.clip(state.f_int + (1.0 - gains.s) * f_e * dt, -lim, lim)
    u_pi = gains.kp_force * f_e + gains.ki_force * f_int
    delta = gains.s * (u_pd + gains.a_p) + (1.0 - gains.s) * u_pi
    # One scale for the whole twist keeps its direction (a straight target stays straight).
    ratio = jnp.max(jnp.abs(delta) / jnp.asarray(cfg.max_twist))
    delta = delta / jnp.maximum(ratio, 1.0)
    lead = jnp.asarray(cfg.max_lead)
    p_cmd = state.p_cmd + delta * dt
    p_cmd = p + jnp.clip(pose_error(p_cmd, p), -lead, lead)
    return ControllerState(p_cmd=p_cmd, f_int=f_int), delta
