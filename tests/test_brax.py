"""The env runs under Brax's training wrappers (batch >= 2), with domain randomisation."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training
from hybrid_assembly.envs.l_insertion import randomize

from hybrid_assembly import envs


@pytest.mark.slow
def test_brax_training_wrappers_with_domain_randomisation():
    env = envs.load("l_insertion", config_overrides={"episode_length": 3})
    n = 3
    fn = randomize.make_randomization_fn(env.mj_model, env.config.scene)
    wrapped = training.wrap(env, episode_length=3, action_repeat=1,
                            randomization_fn=functools.partial(fn, rng=jax.random.split(jax.random.PRNGKey(1), n)))
    reset, step = jax.jit(wrapped.reset), jax.jit(wrapped.step)
    s = reset(jax.random.split(jax.random.PRNGKey(0), n))
    assert s.obs.shape == (n, env.observation_size)
    a = jnp.zeros((n, env.action_size))
    rewards = []
    for _ in range(4):
        s = step(s, a)
        rewards.append(np.asarray(s.reward))
    # Episode length 3: the third step is done (truncated), the fourth starts a fresh episode.
    assert int(s.info["steps"][0]) == 1
    assert np.isfinite(np.stack(rewards)).all()
    assert step._cache_size() == 1


def test_randomisation_changes_the_model():
    env = envs.load("l_insertion")
    fn = randomize.make_randomization_fn(env.mj_model, env.config.scene)
    sys_v, in_axes = fn(env.sys, jax.random.split(jax.random.PRNGKey(0), 8))
    lip = env.mj_model.geom("fix_lip").id
    z_lip_bottom = np.asarray(sys_v.geom_pos[:, lip, 2] - sys_v.geom_size[:, lip, 2])
    clearance = z_lip_bottom - env.config.scene.foot_thickness
    assert (clearance >= 0.0006 - 1e-7).all() and (clearance <= 0.001 + 1e-7).all() and clearance.std() > 0
    mu = np.asarray(sys_v.pair_friction[:, :, 0])
    assert (mu >= 0.2).all() and (mu <= 0.5).all() and mu[:, 0].std() > 0
    part = env.mj_model.body("part").id
    assert np.abs(np.asarray(sys_v.body_pos[:, part]) - env.mj_model.body_pos[part]).max() <= 0.0005 + 1e-7
    assert in_axes.geom_pos == 0 and in_axes.pair_friction == 0 and in_axes.body_mass is None
    # Servo stiffness: kp scaled by one factor per env in [0.8, 1.2], in the gain and the bias alike.
    g = np.asarray(sys_v.actuator_gainprm[:, :, 0]) / env.mj_model.actuator_gainprm[:, 0]
    np.testing.assert_allclose(np.asarray(sys_v.actuator_biasprm[:, :, 1]) / env.mj_model.actuator_biasprm[:, 1], g,
                               rtol=1e-6)
    assert (g >= 0.8 - 1e-6).all() and (g <= 1.2 + 1e-6).all() and g[:, 0].std() > 0 and np.ptp(g, axis=1).max() < 1e-6


def _slot_starts(wrapped, n, steps):
    reset, step = jax.jit(wrapped.reset), jax.jit(wrapped.step)
    s = reset(jax.random.split(jax.random.PRNGKey(0), n))
    qpos = [np.asarray(s.pipeline_state.data.qpos)]
    a = jnp.zeros((n, wrapped.action_size))
    dones, truncs = [], []
    for _ in range(steps):
        s = step(s, a)
        dones.append(np.asarray(s.done)); truncs.append(np.asarray(s.info["truncation"]))
        if dones[-1].any():
            qpos.append(np.asarray(s.pipeline_state.data.qpos))
    return qpos, np.stack(dones), np.stack(truncs)


def test_brax_wrap_truncates_timeouts_and_resets_to_fresh_starts():
    from hybrid_assembly.learning import brax_training

    env = envs.load("l_insertion", config_overrides={"episode_length": 2, "scene.collisions": False})
    qpos, dones, truncs = _slot_starts(brax_training.wrap(env, episode_length=2), n=2, steps=4)
    # Both time limits (the env's and EpisodeWrapper's) are truncations, not terminal states.
    np.testing.assert_array_equal(dones[[1, 3]], 1.0)
    np.testing.assert_array_equal(truncs[[1, 3]], 1.0)
    np.testing.assert_array_equal(truncs[[0, 2]], 0.0)
    # Three consecutive episodes of each slot start from three different poses.
    assert len(qpos) == 3
    for a, b in ((0, 1), (1, 2), (0, 2)):
        assert np.abs(qpos[a] - qpos[b]).max(axis=1).min() > 1e-4
    # (Brax's own training.wrap replays qpos[0] at every restart and reports truncation 0 at
    # the env's own time limit: what this wrapper is for.)


def test_device_put_replicated_is_supplied_at_import():
    """jax >= 0.10 removed jax.device_put_replicated, which Brax's trainers call;
    importing hybrid_assembly supplies the pmap migration guide's replacement."""
    from hybrid_assembly import compat

    assert hasattr(jax, "device_put_replicated")
    x = {"w": jnp.arange(3.0), "b": jnp.float32(2.0)}
    devs = jax.local_devices()
    y = compat.device_put_replicated(x, devs)
    assert y["w"].shape == (len(devs), 3) and y["b"].shape == (len(devs),)
    np.testing.assert_array_equal(np.asarray(y["w"])[0], [0.0, 1.0, 2.0])
    assert set(y["w"].sharding.device_set) == set(devs)
    with pytest.raises(ValueError, match="at least one device"):
        compat.device_put_replicated(x, [])


@pytest.mark.slow
def test_brax_sac_and_ppo_train_on_the_env_from_a_plain_import():
    """Brax's own SAC and PPO train on the env with brax_training.wrap (a few steps; about 10
    minutes on 2 CPU cores, nearly all of it compiling the MJX step into Brax's programs)."""
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac

    from hybrid_assembly.learning import brax_training

    env = envs.load("l_insertion", config_overrides={"episode_length": 4, "scene.collisions": False})
    _, params, m = sac.train(
        environment=env, num_timesteps=32, episode_length=4, num_envs=4, num_eval_envs=4, batch_size=8,
        min_replay_size=8, max_replay_size=64, grad_updates_per_step=1, num_evals=2, seed=0,
        wrap_env_fn=brax_training.wrap,
        network_factory=functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=(16, 16)))
    assert np.isfinite(float(m["eval/episode_reward"]))
    _, params, m = ppo.train(
        environment=env, num_timesteps=64, episode_length=4, num_envs=4, num_eval_envs=4, batch_size=4,
        num_minibatches=1, unroll_length=4, num_updates_per_batch=1, num_evals=2, seed=0,
        wrap_env_fn=brax_training.wrap,
        network_factory=functools.partial(ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=(16, 16),
                                          value_hidden_layer_sizes=(16, 16)))
    assert np.isfinite(float(m["eval/episode_reward"]))
