"""The reward of the paper's eq. (1) for one step, scaled so that seating early is optimal.

Eq. (1)'s terms::

    r_pose  = w1 L(||p_e / p_max||_{1,2})        r_force = w2 L(||f_e / f_max||_2)

* ``||z||_{1,2} = 0.5 ||z||^2 + sqrt(alpha + ||z||^2)`` (Levine et al. 2016).
* ``z`` is the error divided by its maximum per axis and clipped to ``[-1, 1]``, so each norm
  runs between its value at ``z = 0`` and its value at ``|z_i| = 1`` on all six axes; ``L``
  maps that interval linearly onto ``[1, 0]`` (1 at zero error).
* ``gamma = +100`` on reaching the goal, ``-50`` on excessive force, ``0`` otherwise.

The paper leaves the scale of the dense terms open, and its literal reading (``r = r_pose +
r_force + gamma``, every step worth up to 3) makes hovering optimal: 500 steps of about 2.95
outweigh the +100 for seating, and under a discount of 0.99 hovering is worth about 295
against about 100 for seating now. We scale the step as the second author's later UR3e code
does (cambel/ur3, ``cost_utils.py``): the dense terms are multiplied by ``200 / T`` and the
success bonus grows with the time left, ``100 + 100 (1 - t / T)``. We also read the dense terms
as costs, ``r_pose + r_force - (w1 + w2)`` (0 at zero error), so that no amount of hovering
earns anything::

    total = dense_scale * (r_pose + r_force - w1 - w2 - w_motion mean|a_p|) + gamma
    gamma = goal_bonus + time_bonus * (1 - t / T)  on success,  force_penalty  on a trip

Seating early then beats seating late, which beats hovering, which beats a fail-safe trip
(``tests/test_reward.py`` tabulates these episode returns). ``dense_as_cost=False``,
``dense_scale=1`` and ``time_bonus=0`` give the literal eq. (1).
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
    """gamma on reaching the goal (paper: +100)."""
    force_penalty: float = -50.0
    """gamma on excessive force (paper: -50)."""
    time_bonus: float = 100.0
    """Extra success bonus ``time_bonus * (1 - t / T)`` for the time left (0: the paper's constant +100)."""
    dense_scale: float | None = None
    """Multiplier on the dense terms; ``None`` means ``200 / episode_length`` (0.4 for 500 steps)."""
    dense_as_cost: bool = True
    """Subtract ``w1 + w2`` from the dense terms so a step earns at most 0."""
    w_motion: float = 0.0
    """Weight of a cost on the motion command, ``w_motion * mean |a_p|`` (action units, in [0, 1]),
    scaled with the dense terms: the authors' later UR3e reward charges the size of the
    agent's motion command (``cost_utils.actions``)."""
    true_state: bool = True
    """The dense terms from the simulator's true state: the pose error of the part itself in
    the real fixture's frame and the wrench without the sensor's offset after zeroing (what
    seating is judged on). ``False``: from what the robot measures (its believed fixture frame,
    its biased sensor), as a reward computed on a real cell would be. On the nominal cell both
    are the same; under a cell's uncertainty the measured terms pay for tracking a goal the
    fixture is not at and for cancelling a force that is not there (docs/learning.md)."""
    alpha: float = 1e-4
    """The l12 norm's smoothing constant."""
    p_max: tuple[float, ...] = (0.03, 0.03, 0.03, 0.3, 0.3, 0.3)
    """Pose error that maps to L = 0 per axis [m, rad]."""
    f_max: tuple[float, ...] = (30.0, 30.0, 30.0, 3.0, 3.0, 3.0)
    """Force error that maps to L = 0 per axis [N, N m]."""

    def scale(self, episode_length: int) -> float:
        """The dense terms' multiplier for episodes of ``episode_length`` steps."""
        return 200.0 / episode_length if self.dense_scale is None else float(self.dense_scale)


def l12_norm(z: jnp.ndarray, alpha: float) -> jnp.ndarray:
    """``0.5 ||z||^2 + sqrt(alpha + ||z||^2)``."""
    sq = jnp.sum(z**2)
    return 0.5 * sq + jnp.sqrt(alpha + sq)


def linear_map(y, y_best, y_worst):
    """Map ``y`` linearly from ``[y_best, y_worst]`` onto ``[1, 0]`` (clipped)."""
    return jnp.clip((y_worst - y) / (y_worst - y_best), 0.0, 1.0)


def reward_terms(cfg: RewardConfig, p_e, f_e, success, force_violation, step=0,
                 episode_length: int = 500, motion=None) -> dict[str, jnp.ndarray]:
    """Each term by name: eq. (1)'s ``r_pose`` and ``r_force`` (in ``[0, w]``), ``r_gamma``,
    ``r_motion`` and the step's ``total`` (see the module doc); ``step`` is the policy step
    count after the step (``t``), ``episode_length`` is ``T``, ``motion`` the action's
    ``a_p`` block in [-1, 1] (``None``: no motion cost)."""
    zp = jnp.clip(p_e / jnp.asarray(cfg.p_max), -1.0, 1.0)
    zf = jnp.clip(f_e / jnp.asarray(cfg.f_max), -1.0, 1.0)
    n = p_e.shape[-1]
    r_pose = cfg.w1 * linear_map(l12_norm(zp, cfg.alpha), l12_norm(jnp.zeros(n), cfg.alpha), l12_norm(jnp.ones(n), cfg.alpha))
    r_force = cfg.w2 * linear_map(jnp.linalg.norm(zf), 0.0, jnp.sqrt(float(n)))
    left = jnp.clip(1.0 - jnp.asarray(step, jnp.float32) / episode_length, 0.0, 1.0)
    bonus = cfg.goal_bonus + cfg.time_bonus * left
    gamma = jnp.where(force_violation, cfg.force_penalty, jnp.where(success, bonus, 0.0))
    r_motion = jnp.zeros(()) if motion is None else -cfg.w_motion * jnp.mean(jnp.abs(motion))
    dense = r_pose + r_force + r_motion - ((cfg.w1 + cfg.w2) if cfg.dense_as_cost else 0.0)
    total = cfg.scale(episode_length) * dense + gamma
    return {"r_pose": r_pose, "r_force": r_force, "r_gamma": gamma, "r_motion": r_motion, "total": total}
