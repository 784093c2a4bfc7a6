"""The policy-free baselines' feedback rule and row bookkeeping (experiments/baselines.py), on
synthetic observations: no env is compiled here (the rollouts themselves run in
``hybrid-assembly experiment baselines``; the CLI's refusals are in test_cli.py)."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from hybrid_assembly import envs
from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.experiments import baselines as bl
from hybrid_assembly.robot import action_spaces


def _obs(env_cfg, z_mm, f_xy):
    """Observations with the part ``z_mm`` above the goal reading the wrench ``f_xy`` [N] across."""
    blk = env_lib.OBS_BLOCKS
    obs = np.zeros((len(z_mm), 39), np.float32)
    obs[:, blk["goal_pose"].start + 2] = np.asarray(z_mm) * 1e-3 / env_cfg.reward.p_max[2]
    obs[:, blk["wrench"].start:blk["wrench"].start + 2] = np.asarray(f_xy) / np.asarray(env_cfg.reward.f_max[:2])
    return jnp.asarray(obs)


def test_force_twist_yields_to_the_measured_push_only_inside_the_channel():
    env_cfg = envs.default_config("hdmi", "robust")
    a0 = bl.constant_action(action_spaces.get_action_space("P-14"), *bl.PER_AXIS_ACTIONS[bl.PER_AXIS_TWIST_ON])
    # env 0: 3 mm above the seat pressed +5 N along x and -2 N along y; env 1: the same force 20 mm
    # up (above the mouth: untouched); env 2: inside with 200 N (the twist saturates at the box).
    obs = _obs(env_cfg, [3.0, 20.0, 3.0], [[5.0, -2.0], [5.0, -2.0], [200.0, 0.0]])
    a = np.asarray(bl.ForceTwist(gain=0.02, below=0.007).act(a0, obs, env_cfg))
    np.testing.assert_allclose(a[0, :2], [-0.1, 0.04], rtol=1e-5)  # a_p = -gain * f
    np.testing.assert_allclose(a[1], np.asarray(a0))
    np.testing.assert_allclose(a[2, :2], [-1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(a[:, 2:], np.broadcast_to(np.asarray(a0)[2:], (3, 12)))  # gains, selection kept
    # Without a height it acts everywhere; a gain of 0 is the constant action itself (the plain rows).
    always = np.asarray(bl.ForceTwist(gain=0.02, below=None).act(a0, obs, env_cfg))
    np.testing.assert_allclose(always[1, :2], [-0.1, 0.04], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(bl.force_twist(a0, obs, 0.0, jnp.inf, env_cfg)),
                               np.broadcast_to(np.asarray(a0), (3, 14)))
    assert bl.ForceTwist(0.05, 0.007).label() == "force twist 0.05/N below 7 mm"
    with pytest.raises(ValueError, match="gain must be >= 0"):
        bl.ForceTwist(gain=-0.1)
    with pytest.raises(ValueError, match="below must be > 0"):
        bl.ForceTwist(below=0.0)


def test_rows_add_one_twisted_row_per_gain_in_one_program():
    space = action_spaces.get_action_space("P-14")
    twists = (bl.ForceTwist(0.01, 0.007), bl.ForceTwist(0.05))
    rows = bl._rows(bl.PER_AXIS_ACTIONS, twists, bl.PER_AXIS_TWIST_ON)
    assert [r[0] for r in rows] == [*bl.PER_AXIS_ACTIONS, f"{bl.PER_AXIS_TWIST_ON} + force twist 0.01/N below 7 mm",
                                    f"{bl.PER_AXIS_TWIST_ON} + force twist 0.05/N"]
    acts, gains, below = bl._programs(space, rows)
    n = len(bl.PER_AXIS_ACTIONS)
    assert acts.shape == (n + 2, 14)
    np.testing.assert_allclose(np.asarray(gains), [0.0] * n + [0.01, 0.05])
    assert float(below[n]) == pytest.approx(0.007)
    assert np.isinf(np.delete(np.asarray(below), n)).all()
    on = list(bl.PER_AXIS_ACTIONS).index(bl.PER_AXIS_TWIST_ON)
    for i in (n, n + 1):  # the twisted rows act on twist_on
        np.testing.assert_allclose(np.asarray(acts[i]), np.asarray(acts[on]))
    assert bl.ForceTwist().below is None  # by default it acts everywhere: on a lead-in, from the mouth on
    with pytest.raises(ValueError, match="acts on one of the actions"):
        bl._rows(bl.ACTIONS, twists, "no such action")
    assert bl.default_twist_on("P-14") == bl.PER_AXIS_TWIST_ON and bl.default_twist_on("P-9") == bl.NEUTRAL
    assert bl.NEUTRAL in bl.ACTIONS and bl.PER_AXIS_TWIST_ON in bl.ORACLE_ACTIONS


def test_the_target_probe_follows_a_sub_goal_at_its_speed_and_never_past_the_goal():
    from hybrid_assembly.experiments import target_probe as tp

    p = jnp.asarray([-0.020, 0.0, 0.030, 0.0, 0.05, 0.0])  # 20 mm left of and 30 mm above the goal
    target = p
    # A sub-goal 10 mm below the floor and 2 mm past the goal across (HGCIL's extrapolation).
    sub = jnp.asarray([0.002, 0.0, -0.010, 0.0, 0.0, 0.0])
    step = jnp.asarray([0.0005] * 3 + [0.005] * 3)  # 10 mm/s and 0.1 rad/s at 20 Hz
    np.testing.assert_allclose(tp.follow(target, sub, p, step, False), p + jnp.asarray([5e-4, 0, -5e-4, 0, -5e-3, 0]),
                               atol=1e-9)
    np.testing.assert_allclose(tp.follow(target, sub, p, jnp.inf, False), sub, atol=1e-9)  # speed 0: HGCIL's jump
    np.testing.assert_allclose(tp.follow(target, sub, p, jnp.inf, True), [0.0, 0.0, 0.0, 0.0, 0.0, 0.0], atol=1e-12)
    # Clipped to the box between the pose and the goal: a sub-goal on the way stays as it is.
    on_way = jnp.asarray([-0.010, 0.0, 0.020, 0.0, 0.02, 0.0])
    np.testing.assert_allclose(tp.follow(target, on_way, p, jnp.inf, True), on_way, atol=1e-9)


def test_the_envs_base_rule_is_the_force_twist_on_the_policys_action():
    """``env.force_yield`` (a residual policy's base rule, applied where actions become gains in
    training and deployment) is the baselines' always-acting force twist, action for action."""
    env_cfg = envs.default_config("hdmi", "robust")
    a0 = bl.constant_action(action_spaces.get_action_space("P-14"), *bl.PER_AXIS_ACTIONS[bl.PER_AXIS_TWIST_ON])
    obs = _obs(env_cfg, [3.0, 20.0, 3.0], [[5.0, -2.0], [0.0, 0.0], [200.0, 0.0]])
    a = jnp.broadcast_to(a0, (3, 14))
    assert env_lib.applied_action(env_cfg, a, obs) is a  # off by default: the policy's action as it is
    on = dataclasses.replace(env_cfg, force_yield=(0.2, 0.2))
    np.testing.assert_allclose(np.asarray(env_lib.applied_action(on, a, obs)),
                               np.asarray(bl.ForceTwist(gain=0.2).act(a0, obs, env_cfg)), atol=1e-6)
    per_axis = np.asarray(env_lib.applied_action(dataclasses.replace(env_cfg, force_yield=(0.1, 0.0)), a, obs))
    np.testing.assert_allclose(per_axis[0, :2], [-0.5, 0.0], atol=1e-6)  # x only; y untouched
    with pytest.raises(ValueError, match="force_yield takes 2 finite gains"):
        dataclasses.replace(env_cfg, force_yield=(-0.1, 0.0))
    with pytest.raises(ValueError, match="force_yield takes 2 finite gains"):
        dataclasses.replace(env_cfg, force_yield=(0.1,))
