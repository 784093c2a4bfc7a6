"""Parallel position/force controller for one env (vmap it for a batch).

Per 2 ms tick (paper Fig. 1; DESIGN.md section 5)::

    p_e   = p_l - p                                   pose error (task frame)
    u_pd  = K_p^p * p_e - K_d^p * p_dot               PD on pose, K_d^p = 2 sqrt(K_p^p)
    f_e   = f_g - f                                   force error
    I    += f_e                                       running sum, one term per tick
    u_pi  = K_p^f * f_e + K_i^f * I                   PI on force, K_i^f = 0.01 K_p^f
    delta = S (u_pd + a_p) + (I - S) u_pi             twist (m/s, rad/s)
    p_c  += delta * dt                                pose command, integrated

``delta`` is scaled down as a whole where an axis exceeds ``max_twist``; ``p_c`` is kept within ``max_lead`` of the measured pose (anti-windup, so a blocked axis
cannot wind its command up without bound) and the integral is clipped to ``+-int_limit``.
Angular components treat Euler-angle rates as angular velocity, which holds near the
upright pose the L-insertion works in.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

from hybrid_assembly.action_spaces import ControllerGains
from hybrid_assembly.spatial import pose_error


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Static settings of the parallel controller."""

    dt: float = 0.002
    """Controller period [s] (500 Hz as on the UR3e)."""
    max_twist: tuple[float, ...] = (0.05, 0.05, 0.05, 0.5, 0.5, 0.5)
    """Largest twist per axis [m/s, rad/s]; a larger delta is scaled down as a whole."""
    max_lead: tuple[float, ...] = (0.005, 0.005, 0.005, 0.05, 0.05, 0.05)
    """Largest allowed |p_c - p| per axis [m, rad]."""
    int_limit: tuple[float, ...] = (2000.0, 2000.0, 2000.0, 200.0, 200.0, 200.0)
    """Clip of the force-error sum I [N ticks, N m ticks]."""


@struct.dataclass
class ControllerState:
    """What the controller carries from tick to tick."""

    p_cmd: jnp.ndarray  # (6,) pose command in the task frame
    f_int: jnp.ndarray  # (6,) running sum of the force error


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
) -> tuple[ControllerState, jnp.ndarray]:
    """One controller tick.

    Args:
      cfg: static configuration.
      gains: controller parameters from the action (see :mod:`hybrid_assembly.action_spaces`).
      state: previous controller state.
      p_target: tracking target p_l (6,).
      p: measured pose (6,).
      p_dot: measured twist (6,) [m/s, rad/s].
      f: measured wrench (6,) [N, N m] on the part, task frame.
      f_goal: reference wrench f_g (6,).

    Returns:
      ``(new_state, delta)``: the new state (whose ``p_cmd`` is the pose command to send) and
      the twist ``delta`` that was integrated.
    """
    p_e = pose_error(p_target, p)
    u_pd = gains.kp_pos * p_e - gains.kd_pos * p_dot
    f_e = f_goal - f
    lim = jnp.asarray(cfg.int_limit)
    f_int = jnp.clip(state.f_int + f_e, -lim, lim)
    u_pi = gains.kp_force * f_e + gains.ki_force * f_int
    delta = gains.s * (u_pd + gains.a_p) + (1.0 - gains.s) * u_pi
    # One scale for the whole twist keeps its direction (a straight target stays straight).
    ratio = jnp.max(jnp.abs(delta) / jnp.asarray(cfg.max_twist))
    delta = delta / jnp.maximum(ratio, 1.0)
    lead = jnp.asarray(cfg.max_lead)
    p_cmd = state.p_cmd + delta * cfg.dt
    p_cmd = p + jnp.clip(pose_error(p_cmd, p), -lead, lead)
    return ControllerState(p_cmd=p_cmd, f_int=f_int), delta
