"""The fail-safe, checked in the paper's order on every controller tick (Sec. IV-B).

1. IK solution: a solution that is not finite, leaves joint limits, or leaves a residual
   above ``ik_tol`` is refused and the previous joint target is kept (the command is skipped).
2. Joint velocity: a joint step faster than the UR3e's speed limit is scaled down, all
   joints together so the direction is kept.
3. Contact force: a measured force (or torque) beyond its limit stops the arm where it is
   and ends the episode with the paper's gamma = -50.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from hybrid_assembly.robot import ur3e


@dataclasses.dataclass(frozen=True)
class FailSafeConfig:
    """Thresholds of the fail-safe."""

    ik_tol: float = 0.002
    """Largest accepted first-order IK residual ||J dq - e|| (m and rad mixed)."""
    speed_limit: tuple[float, ...] = tuple(float(v) for v in ur3e.SPEED_LIMIT)
    """Joint speed limits [rad/s]."""
    force_limit: float = 30.0
    """Largest accepted contact force magnitude [N] (the F/T sensor's range)."""
    torque_limit: float = 3.0
    """Largest accepted contact torque magnitude about the part frame [N m]."""


def check_ik(q_new, residual, joint_range, tol) -> jnp.ndarray:
    """True where the IK solution is acceptable."""
    finite = jnp.all(jnp.isfinite(q_new)) & jnp.isfinite(residual)
    in_range = jnp.all((q_new >= joint_range[:, 0]) & (q_new <= joint_range[:, 1]))
    return finite & in_range & (residual <= tol)


def limit_joint_velocity(q_new, q_prev, speed_limit, dt) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Scale the step ``q_new - q_prev`` so that no joint exceeds its speed limit.

    Returns:
      ``(q_limited, was_limited)``.
    """
    step = q_new - q_prev
    ratio = jnp.max(jnp.abs(step) / (jnp.asarray(speed_limit) * dt))
    scale = jnp.where(ratio > 1.0, 1.0 / ratio, 1.0)
    return q_prev + step * scale, ratio > 1.0


def force_exceeded(wrench, force_limit, torque_limit) -> jnp.ndarray:
    """True where the measured wrench is beyond the limits."""
    return (jnp.linalg.norm(wrench[:3]) > force_limit) | (jnp.linalg.norm(wrench[3:]) > torque_limit)
