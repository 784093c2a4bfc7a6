import jax.numpy as jnp
import numpy as np

from hybrid_assembly import reward as R


def test_l12_norm_hand_worked():
    # z = (0.5, 0, ...): 0.5 * 0.25 + sqrt(1e-4 + 0.25) = 0.125 + 0.50010 = 0.62510
    np.testing.assert_allclose(R.l12_norm(jnp.array([0.5, 0, 0, 0, 0, 0]), 1e-4), 0.6250999, rtol=1e-5)


def test_reward_at_known_points():
    cfg = R.RewardConfig()
    zero = R.reward_terms(cfg, jnp.zeros(6), jnp.zeros(6), False, False)
    np.testing.assert_allclose(zero["total"], cfg.w1 + cfg.w2)  # L = 1 on both terms: 1 + 2
    worst = R.reward_terms(cfg, 10 * jnp.asarray(cfg.p_max), 10 * jnp.asarray(cfg.f_max), False, False)
    np.testing.assert_allclose(worst["total"], 0.0, atol=1e-6)
    # Half the max force on one axis: ||z|| = 0.5, L = 1 - 0.5 / sqrt(6) = 0.795876, times w2 = 2.
    half = R.reward_terms(cfg, jnp.zeros(6), jnp.array([15.0, 0, 0, 0, 0, 0]), False, False)
    np.testing.assert_allclose(half["r_force"], 2 * (1 - 0.5 / np.sqrt(6)), rtol=1e-5)
    # Pose: z = (0.5, 0, ...): L = (y_max - 0.62510) / (y_max - 0.01), y_max = 3 + sqrt(6.0001) = 5.449510.
    y_max = 0.5 * 6 + np.sqrt(1e-4 + 6)
    pose = R.reward_terms(cfg, jnp.array([0.015, 0, 0, 0, 0, 0]), jnp.zeros(6), False, False)
    np.testing.assert_allclose(pose["r_pose"], (y_max - 0.6250999) / (y_max - 0.01), rtol=1e-5)


def test_gamma():
    cfg = R.RewardConfig()
    assert float(R.reward_terms(cfg, jnp.zeros(6), jnp.zeros(6), True, False)["r_gamma"]) == 100.0
    assert float(R.reward_terms(cfg, jnp.zeros(6), jnp.zeros(6), False, True)["r_gamma"]) == -50.0
    # Excessive force wins over success in the same step.
    assert float(R.reward_terms(cfg, jnp.zeros(6), jnp.zeros(6), True, True)["r_gamma"]) == -50.0
    assert float(R.reward_terms(cfg, jnp.zeros(6), jnp.zeros(6), False, False)["r_gamma"]) == 0.0
