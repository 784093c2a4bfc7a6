"""The env runs under Brax's training wrappers (batch >= 2), on its robust distribution too."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training

from hybrid_assembly import envs


@pytest.mark.slow
def test_brax_training_wrappers_on_the_robust_distribution():
    """Brax's own wrappers step the env on its robust distribution: every episode draws its cell
    at reset, so no ``randomization_fn`` is needed."""
    env = envs.load("l_insertion", config=envs.default_config("l_insertion", "robust"),
                    config_overrides={"episode_length": 3})
    n = 3
    wrapped = training.wrap(env, episode_length=3, action_repeat=1)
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


@pytest.mark.slow  # CI time (about a minute of MJX compilation on 2 cores)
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
