"""The reward of the paper's eq. (1) for one step.

    r = w1 L(||p_e / p_max||_{1,2}) + w2 L(||f_e / f_max||_2) + gamma

* ``||z||_{1,2} = 0.5 ||z||^2 + sqrt(alpha + ||z||^2)`` (Levine et al. 2016).
* ``z`` is the error divided by its maximum per axis and clipped to ``[-1, 1]``, so each norm
  runs between its value at ``z = 0`` and its value at ``|z_i| = 1`` on all six axes; ``L``
  maps that interval linearly onto ``[1, 0]`` (1 at zero error).
* ``gamma = +100`` on reaching the goal, ``-50`` on excessive force, ``0`` otherwise.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Weights and scales of eq. (1)."""

    w1: float = 1.0
    w2: float = 2.0
    goal_bonus: float = 100.0
    force_penalty: float = -50.0
    alpha: float = 1e-4
    """The l12 norm's smoothing constant."""
    p_max: tuple[float, ...] = (0.03, 0.03, 0.03, 0.3, 0.3, 0.3)
    """Pose error that maps to L = 0 per axis [m, rad]."""
    f_max: tuple[float, ...] = (30.0, 30.0, 30.0, 3.0, 3.0, 3.0)
    """Force error that maps to L = 0 per axis [N, N m]."""


def l12_norm(z: jnp.ndarray, alpha: float) -> jnp.ndarray:
    """``0.5 ||z||^2 + sqrt(alpha + ||z||^2)``."""
    sq = jnp.sum(z**2)
    return 0.5 * sq + jnp.sqrt(alpha + sq)


def linear_map(y, y_best, y_worst):
    """Map ``y`` linearly from ``[y_best, y_worst]`` onto ``[1, 0]`` (clipped)."""
    return jnp.clip((y_worst - y) / (y_worst - y_best), 0.0, 1.0)


def reward_terms(cfg: RewardConfig, p_e, f_e, success, force_violation) -> dict[str, jnp.ndarray]:
    """Each term of eq. (1) by name; ``total`` is their sum."""
    zp = jnp.clip(p_e / jnp.asarray(cfg.p_max), -1.0, 1.0)
    zf = jnp.clip(f_e / jnp.asarray(cfg.f_max), -1.0, 1.0)
    n = p_e.shape[-1]
    r_pose = cfg.w1 * linear_map(l12_norm(zp, cfg.alpha), l12_norm(jnp.zeros(n), cfg.alpha), l12_norm(jnp.ones(n), cfg.alpha))
    r_force = cfg.w2 * linear_map(jnp.linalg.norm(zf), 0.0, jnp.sqrt(float(n)))
    gamma = jnp.where(force_violation, cfg.force_penalty, jnp.where(success, cfg.goal_bonus, 0.0))
    return {"r_pose": r_pose, "r_force": r_force, "r_gamma": gamma, "total": r_pose + r_force + gamma}
