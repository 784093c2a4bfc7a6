"""Damped-least-squares inverse kinematics on the MJX kinematics (one env).

The Jacobian of a serial chain of hinges is built from MJX's joint anchors and axes
(``d.xanchor``, ``d.xaxis``), which ``mjx.kinematics`` (and so ``mjx.step``) computes; no
extra pass over the model is needed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from hybrid_assembly.robot.spatial import rotvec_from_mat


def hinge_jacobian(xanchor: jnp.ndarray, xaxis: jnp.ndarray, point: jnp.ndarray) -> jnp.ndarray:
    """6 x n world-frame Jacobian of ``point`` for a chain of n hinges (rows: v, w)."""
    jp = jnp.cross(xaxis, point[None, :] - xanchor)  # (n, 3)
    return jnp.concatenate([jp.T, xaxis.T], axis=0)


def pose_error_world(pos_cmd, mat_cmd, pos, mat) -> jnp.ndarray:
    """6-vector (position error, rotation vector of ``mat_cmd @ mat.T``) in the world frame."""
    return jnp.concatenate([pos_cmd - pos, rotvec_from_mat(mat_cmd @ mat.T)])


IK_SOLVERS = ("lu", "cholesky")
"""How :func:`dls_step` solves its 6x6 system: LU with pivoting (``jnp.linalg.solve``) or
Cholesky (the matrix ``J J^T + lambda^2 I`` is symmetric positive definite)."""


def dls_step(jac: jnp.ndarray, err: jnp.ndarray, damping: float, solver: str = "lu") -> tuple[jnp.ndarray, jnp.ndarray]:
    """Damped least squares ``dq = J^T (J J^T + lambda^2 I)^-1 e``.

    ``solver`` is one of :data:`IK_SOLVERS`; both give the same step up to rounding.

    Returns:
      ``(dq, residual)`` with ``residual = ||J dq - e||``, the error the step leaves
      uncorrected to first order (large near singularities or for unreachable commands).
    """
    a = jac @ jac.T + (damping**2) * jnp.eye(jac.shape[0], dtype=jac.dtype)
    if solver == "lu":
        y = jnp.linalg.solve(a, err)
    elif solver == "cholesky":
        y = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(a, lower=True), err)
    else:
        raise ValueError(f"unknown IK solver {solver!r}; choose one of {IK_SOLVERS}")
    dq = jac.T @ y
    residual = jnp.linalg.norm(jac @ dq - err)
    return dq, residual
