"""Pose maths for one example (vmap for batches).

A pose is ``p = (x, y, z, phi, theta, psi)``: position in metres and Euler angles in radians
with ``R = Rz(psi) @ Ry(theta) @ Rx(phi)`` (roll-pitch-yaw about fixed axes). ``theta`` is
the rotation about the task frame's y axis, the insertion tilt of the L part.
"""

from __future__ import annotations

import jax.numpy as jnp


def rot_x(a):
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.array([[o, z, z], [z, c, -s], [z, s, c]])


def rot_y(a):
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.array([[c, z, s], [z, o, z], [-s, z, c]])


def rot_z(a):
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.array([[c, -s, z], [s, c, z], [z, z, o]])


def euler_to_mat(rpy):
    """Rotation matrix from ``(phi, theta, psi)``; ``R = Rz(psi) Ry(theta) Rx(phi)``."""
    return rot_z(rpy[2]) @ rot_y(rpy[1]) @ rot_x(rpy[0])


def mat_to_euler(r):
    """Inverse of :func:`euler_to_mat` for ``|theta| < pi/2``."""
    theta = jnp.arcsin(jnp.clip(-r[2, 0], -1.0, 1.0))
    phi = jnp.arctan2(r[2, 1], r[2, 2])
    psi = jnp.arctan2(r[1, 0], r[0, 0])
    return jnp.array([phi, theta, psi])


def rotvec_from_mat(r):
    """Axis-angle vector of a rotation matrix (angle in [0, pi))."""
    cos = jnp.clip((jnp.trace(r) - 1.0) * 0.5, -1.0, 1.0)
    angle = jnp.arccos(cos)
    axis = jnp.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    sin = jnp.sin(angle)
    # angle / (2 sin angle) -> 1/2 as angle -> 0 (first-order series keeps gradients finite).
    scale = jnp.where(angle < 1e-6, 0.5 + angle**2 / 12.0, angle / (2.0 * jnp.where(angle < 1e-6, 1.0, sin)))
    return axis * scale


def pose_error(p_target, p):
    """``p_e = p_target - p`` with angle differences wrapped to (-pi, pi]."""
    d = p_target - p
    ang = jnp.arctan2(jnp.sin(d[3:]), jnp.cos(d[3:]))
    return jnp.concatenate([d[:3], ang])
