"""The env runs under Brax's training wrappers (batch >= 2), with domain randomisation."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.wrappers import training

import envs
from envs.l_insertion import randomize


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
