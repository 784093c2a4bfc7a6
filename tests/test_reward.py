import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybrid_assembly.robot import reward as R


def test_l12_norm_hand_worked():
    # z = (0.5, 0, ...): 0.5 * 0.25 + sqrt(1e-4 + 0.25) = 0.125 + 0.50010 = 0.62510
    np.testing.assert_allclose(R.l12_norm(jnp.array([0.5, 0, 0, 0, 0, 0]), 1e-4), 0.6250999, rtol=1e-5)


def test_reward_at_known_points():
    cfg = R.RewardConfig()
    scale = 200.0 / 500
    zero = R.reward_terms(cfg, jnp.zeros(6), jnp.zeros(6), False, False, 10, 500)
    np.testing.assert_allclose([zero["r_pose"], zero["r_force"]], [cfg.w1, cfg.w2])  # L = 1 on both terms
    np.testing.assert_allclose(zero["total"], 0.0, atol=1e-6)  # a perfect step costs nothing ...
    worst = R.reward_terms(cfg, 10 * jnp.asarray(cfg.p_max), 10 * jnp.asarray(cfg.f_max), False, False, 10, 500)
    np.testing.assert_allclose(worst["total"], -scale * (cfg.w1 + cfg.w2), rtol=1e-6)  # ... the worst 1.2
    # Half the max force on one axis: ||z|| = 0.5, L = 1 - 0.5 / sqrt(6) = 0.795876, times w2 = 2.
    half = R.reward_terms(cfg, jnp.zeros(6), jnp.array([15.0, 0, 0, 0, 0, 0]), False, False)
    np.testing.assert_allclose(half["r_force"], 2 * (1 - 0.5 / np.sqrt(6)), rtol=1e-5)
    np.testing.assert_allclose(half["total"], scale * (half["r_force"] - 2), rtol=1e-5)
    # Pose: z = (0.5, 0, ...): L = (y_max - 0.62510) / (y_max - 0.01), y_max = 3 + sqrt(6.0001) = 5.449510.
    y_max = 0.5 * 6 + np.sqrt(1e-4 + 6)
    pose = R.reward_terms(cfg, jnp.array([0.015, 0, 0, 0, 0, 0]), jnp.zeros(6), False, False)
    np.testing.assert_allclose(pose["r_pose"], (y_max - 0.6250999) / (y_max - 0.01), rtol=1e-5)


def test_gamma():
    cfg = R.RewardConfig()
    g = lambda succ, trip, t=0: float(R.reward_terms(cfg, jnp.zeros(6), jnp.zeros(6), succ, trip, t, 500)["r_gamma"])
    assert g(True, False, 0) == 200.0  # 100 + 100 (1 - 0 / 500)
    assert g(True, False, 250) == 150.0
    assert g(True, False, 500) == 100.0  # the paper's +100 at the last step
    assert g(False, True) == -50.0
    assert g(True, True) == -50.0  # excessive force wins over success in the same step
    assert g(False, False) == 0.0
    literal = dataclasses.replace(cfg, time_bonus=0.0, dense_scale=1.0, dense_as_cost=False)
    z = R.reward_terms(literal, jnp.zeros(6), jnp.zeros(6), True, False, 100, 500)
    assert float(z["r_gamma"]) == 100.0 and float(z["total"]) == pytest.approx(103.0)  # eq. (1) as printed


# Episodes as the env produces them (its reward_terms call, its step counting): the pose error to
# the target shrinks from 20 mm, a few newtons of contact on the way in.
T = 500


def _episode(cfg, kind):
    steps = {"seat_early": 100, "seat_late": 400, "hover": T, "stall": T, "trip": 120}[kind]
    p_e, f_e, succ, trip = [], [], [], []
    for t in range(1, steps + 1):
        frac = min(t / 80.0, 1.0) if kind != "stall" else 0.0  # stall: stuck 20 mm from the target
        err = 0.020 * (1 - frac) + (0.002 if kind in ("hover", "seat_late") else 0.0005)
        p_e.append([err, 0, err / 2, 0, 0.05 * (1 - frac), 0])
        f_e.append([0, 0, -3.0 if 40 < t < 90 else -0.3, 0, 0, 0])
        succ.append(kind.startswith("seat") and t == steps)
        trip.append(kind == "trip" and t == steps)
    terms = jax.vmap(lambda pe, fe, s, v, t: R.reward_terms(cfg, pe, fe, s, v, t, T))(
        jnp.asarray(p_e), jnp.asarray(f_e), jnp.asarray(succ), jnp.asarray(trip), jnp.arange(1, steps + 1))
    return np.asarray(terms["total"])


def _returns(cfg, gamma=None):
    out = {}
    for kind in ("seat_early", "seat_late", "hover", "stall", "trip"):
        r = _episode(cfg, kind)
        w = np.ones_like(r) if gamma is None else gamma ** np.arange(len(r))
        out[kind] = float(np.sum(w * r))
    return out


@pytest.mark.parametrize("gamma", [None, 0.99])
def test_return_makes_seating_early_optimal(gamma):
    ret = _returns(R.RewardConfig(), gamma)
    table = " | ".join(f"{k} {v:8.2f}" for k, v in ret.items())
    print(f"\nreturn (discount {gamma}): {table}")
    assert ret["seat_early"] > ret["seat_late"] > ret["hover"] > ret["stall"] > ret["trip"], table


def test_literal_eq1_makes_hovering_optimal():
    """Why the scale: with eq. (1) as printed, hovering 500 steps beats seating."""
    literal = R.RewardConfig(time_bonus=0.0, dense_scale=1.0, dense_as_cost=False)
    for gamma in (None, 0.99):
        ret = _returns(literal, gamma)
        assert ret["hover"] > ret["seat_late"], ret


def test_wilson_interval_known_values_and_bounds():
    """The evaluation's 95 % success interval: Wilson's score interval (5 of 10: 0.237-0.763),
    never outside [0, 1] at 0 and n successes, where the normal approximation collapses."""
    import numpy as np

    from hybrid_assembly.sim import rollout

    lo, hi = rollout.wilson_interval(5, 10)
    np.testing.assert_allclose([lo, hi], [0.2366, 0.7634], atol=1e-4)
    for k, n in ((0, 2), (2, 2), (0, 64), (64, 64)):
        lo, hi = (float(v) for v in rollout.wilson_interval(k, n))
        assert 0.0 <= lo < hi <= 1.0
    assert float(rollout.wilson_interval(0, 64)[0]) == 0.0 and float(rollout.wilson_interval(64, 64)[1]) == 1.0
