"""Tests of the per-dimension action statistics of experiments/policy_actions.py (no env compiled)."""
import numpy as np
import pytest
from hybrid_assembly.experiments import policy_actions as pa


def test_held_and_bang_bang_actions_are_told_apart():
    T, B = 40, 3
    held = np.full((T, B), 0.9)                          # saturated, never changes
    bang = np.where(np.arange(T)[:, None] % 2 == 0, 1.0, -1.0) * np.ones((T, B))  # edge to edge every step
    ramp = np.linspace(-0.5, 0.5, T)[:, None] * np.ones((T, B))                   # smooth, never saturated
    stats = pa.action_stats(np.stack([held, bang, ramp], axis=-1), np.ones((T, B), bool))
    assert stats["mean"][0] == pytest.approx(0.9) and stats["mean"][1] == pytest.approx(0.0, abs=1e-12)
    assert stats["sat"] == pytest.approx([1.0, 1.0, 0.0])
    assert np.isnan(stats["lag1"][0])                    # a constant has no correlation
    assert stats["lag1"][1] == pytest.approx(-1.0) and stats["lag1"][2] == pytest.approx(1.0)
    assert stats["flip"][0] == 0.0 and stats["flip"][1] == 1.0 and np.isnan(stats["flip"][2])


def test_steps_after_an_episode_ended_are_not_counted():
    T, B = 10, 2
    a = np.zeros((T, B, 1))
    a[5:, 0, 0] = 1.0                                    # episode 0 "ended" at step 5: what follows is frozen
    live = np.ones((T, B), bool)
    live[5:, 0] = False
    stats = pa.action_stats(a, live)
    assert stats["sat"] == [0.0] and stats["mean"] == [0.0]
    with pytest.raises(ValueError, match="T, B, A"):
        pa.action_stats(np.zeros((T, B)), live)


def test_dimension_names_follow_the_action_space():
    assert pa.dimension_names("P-9") == ["ap_x", "ap_y", "ap_z", "ap_roll", "ap_pitch", "ap_yaw", "kp_pos", "kp_force", "sel"]
    names = pa.dimension_names("P-14")
    assert len(names) == 14 and names[-6:] == [f"sel_{i}" for i in range(6)]


def test_force_response_reports_the_policys_gain_on_the_force():
    T, B = 20, 3
    gains = np.zeros((T, B, 2))
    gains[..., 0] = -0.2                                 # x yields 0.2 per N everywhere
    gains[: T // 2, :, 1] = 0.05                         # y pushes along for half the steps ...
    live = np.ones((T, B), bool)
    live[T // 2:, 0] = False                             # ... and one episode ended halfway
    gains[T // 2:, 0, 1] = -5.0                          # what follows its end is not counted
    r = pa.force_response(gains, live)
    assert r["force_gain"][0] == pytest.approx(-0.2) and r["force_yield"][0] == 1.0
    n_live = live.sum()
    assert r["force_gain"][1] == pytest.approx(0.05 * (T // 2) * B / n_live)
    assert r["force_yield"][1] == 0.0 and r["force_gain_q"][:3] == pytest.approx([-0.2] * 3)
    with pytest.raises(ValueError, match="gains must be"):
        pa.force_response(gains[..., :1], live)
