import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybrid_assembly import envs
from hybrid_assembly.robot import action_spaces, ur3e
from hybrid_assembly.robot import failsafe as F

RANGE = jnp.asarray(ur3e.JOINT_RANGE)


def test_check_ik_branches():
    q = jnp.zeros(6)
    assert bool(F.check_ik(q, jnp.asarray(1e-4), RANGE, 1e-3))
    assert not bool(F.check_ik(q, jnp.asarray(1e-2), RANGE, 1e-3))  # residual too large
    assert not bool(F.check_ik(q.at[2].set(jnp.nan), jnp.asarray(0.0), RANGE, 1e-3))  # not finite
    assert not bool(F.check_ik(q.at[2].set(3.5), jnp.asarray(0.0), RANGE, 1e-3))  # elbow beyond +-pi


def test_joint_velocity_scaling_hand_worked():
    # Joint 1 asks 0.02 rad in 2 ms = 10 rad/s against pi rad/s: scale 0.0062832 / 0.02 = 0.314159.
    q_prev = jnp.zeros(6)
    q_new = jnp.array([0.02, 0.001, 0, 0, 0, 0])
    q, limited = F.limit_joint_velocity(q_new, q_prev, ur3e.SPEED_LIMIT, 0.002)
    assert bool(limited)
    np.testing.assert_allclose(q, q_new * (np.pi * 0.002 / 0.02), rtol=1e-5)
    q2, limited2 = F.limit_joint_velocity(q_new * 0.1, q_prev, ur3e.SPEED_LIMIT, 0.002)
    assert not bool(limited2)
    np.testing.assert_allclose(q2, q_new * 0.1)


def test_force_exceeded():
    assert bool(F.force_exceeded(jnp.array([20.0, 25.0, 0, 0, 0, 0]), 30.0, 3.0))  # |f| = 32 N
    assert not bool(F.force_exceeded(jnp.array([20.0, 20.0, 0, 0, 0, 0]), 30.0, 3.0))
    assert bool(F.force_exceeded(jnp.array([0, 0, 0, 0, 3.5, 0.0]), 30.0, 3.0))


@pytest.mark.slow
def test_force_failsafe_ends_the_episode():
    """The straight line presses on the lip with about 13 N (the lead cap keeps it under the
    default 30 N). With the force limit at 8 N the check stops the arm there and pays -50."""
    from hybrid_assembly.sim import scripted

    limit = 8.0
    env = envs.load("l_insertion", config_overrides={"failsafe.force_limit": limit})
    res = scripted.run(env, jax.random.PRNGKey(0), kind="straight")
    end = res.episode_end
    # The log freezes at the end of the episode: the first violation is the step that ended it.
    assert res.force_violation[end] == 1 and np.flatnonzero(res.force_violation)[0] == end
    assert res.done[end] == 1 and not res.succeeded
    assert res.peak_force[end] > limit
    assert res.reward[end] < -45.0  # the trip's -50 dominates the step's dense terms


@pytest.mark.slow
def test_ik_failsafe_skips_commands():
    """With an impossible IK tolerance every command is refused: counted, and the arm holds."""
    env = envs.load("l_insertion", config_overrides={"failsafe.ik_tol": -1.0, "start_range": (0.0,) * 6})
    s0 = jax.jit(env.reset)(jax.random.PRNGKey(0))
    s1 = jax.jit(env.step)(s0, action_spaces.nominal_action(env.action_space, s=1.0, pd=1.0))
    assert float(s1.metrics["ik_fail"]) == env.config.n_substeps
    np.testing.assert_allclose(s1.pipeline_state.tick.q_target, s0.pipeline_state.tick.q_target)
    np.testing.assert_allclose(s1.pipeline_state.data.qpos, s0.pipeline_state.data.qpos, atol=2e-4)


@pytest.mark.slow
def test_joint_velocity_failsafe_scales_steps():
    """With a 0.05 rad/s speed limit the servo targets move at most 0.1 mrad per 2 ms tick."""
    env = envs.load("l_insertion", config_overrides={"failsafe.speed_limit": (0.05,) * 6, "start_range": (0.0,) * 6})
    s0 = jax.jit(env.reset)(jax.random.PRNGKey(0))
    s1 = jax.jit(env.step)(s0, action_spaces.nominal_action(env.action_space, s=1.0, pd=1.0))
    assert float(s1.metrics["jvel_limited"]) == env.config.n_substeps
    moved = np.abs(np.asarray(s1.pipeline_state.tick.q_target - s0.pipeline_state.tick.q_target))
    assert moved.max() <= 0.05 * 0.002 * env.config.n_substeps * (1 + 1e-3)  # float32 round-off
    assert moved.max() > 0.5 * 0.05 * 0.002 * env.config.n_substeps  # it did move, at the limit
