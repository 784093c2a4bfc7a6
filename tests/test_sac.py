"""Tests of the SAC learner (hybrid_assembly.learning.sac) and the replay buffer (hybrid_assembly.learning.replay)."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import point_mass
import pytest

from hybrid_assembly.learning import replay, sac
from hybrid_assembly.learning.replay import Transition

OBS, ACT, B = 3, 2, 4
TINY = sac.SACConfig(hidden=(5,), gamma=0.9, reward_scale=2.0, init_alpha=0.7, batch_size=B)


def _batch(key, n=B):
    ks = jax.random.split(key, 5)
    return Transition(
        obs=jax.random.normal(ks[0], (n, OBS)),
        action=jax.random.uniform(ks[1], (n, ACT), minval=-1, maxval=1),
        reward=jax.random.normal(ks[2], (n,)),
        discount=jnp.array([1.0, 0.0, 1.0, 1.0])[:n],
        next_obs=jax.random.normal(ks[3], (n, OBS)),
    )


def _np_tanh_gauss(mean, log_std, key):
    """Direct float64 numpy tanh-Gaussian sample and log-density (naive formula)."""
    eps = np.asarray(jax.random.normal(key, mean.shape), np.float64)
    mean, log_std = np.asarray(mean, np.float64), np.asarray(log_std, np.float64)
    std = np.exp(log_std)
    u = mean + std * eps
    logn = -0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * np.log(2 * np.pi)
    return np.tanh(u), np.sum(logn - np.log(1 - np.tanh(u) ** 2))


@pytest.fixture(scope="module")
def tiny():
    state = sac.init(jax.random.PRNGKey(0), OBS, ACT, TINY)
    nets = sac.make_networks(ACT, TINY)
    # A distinct target critic, so target and online are not confused.
    target = jax.tree_util.tree_map(lambda x: 0.5 * x + 0.1, state.critic_params)
    return state.replace(target_critic_params=target), nets


def test_critic_loss_matches_numpy(tiny):
    state, nets = tiny
    batch, key = _batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2)
    critic_loss, _, _ = sac.batch_losses(nets, TINY)
    loss, metrics = critic_loss(state.critic_params, state.target_critic_params, state.actor_params, state.log_alpha, batch, key)
    alpha = 0.7
    expected = []
    for i, k in enumerate(jax.random.split(key, B)):
        mean, log_std = nets.actor.apply(state.actor_params, batch.next_obs[i])
        a_next, logp = _np_tanh_gauss(mean, log_std, k)
        qt = np.asarray(nets.critic.apply(state.target_critic_params, batch.next_obs[i], jnp.asarray(a_next, jnp.float32)))
        y = 2.0 * float(batch.reward[i]) + 0.9 * float(batch.discount[i]) * (qt.min() - alpha * logp)
        q = np.asarray(nets.critic.apply(state.critic_params, batch.obs[i], batch.action[i]))
        expected.append(0.5 * np.sum((q - y) ** 2))
    np.testing.assert_allclose(float(loss), np.mean(expected), rtol=1e-4)
    # The target is a stop-gradient: no gradient flows into target critic or actor.
    grads = jax.grad(lambda tp, ap: critic_loss(state.critic_params, tp, ap, state.log_alpha, batch, key)[0], (0, 1))(
        state.target_critic_params, state.actor_params
    )
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree_util.tree_leaves(grads))
    assert set(metrics) >= {"critic_loss", "q1", "q2", "q_target"}


def test_actor_and_alpha_losses_match_numpy(tiny):
    state, nets = tiny
    batch, key = _batch(jax.random.PRNGKey(3)), jax.random.PRNGKey(4)
    _, actor_loss, alpha_loss = sac.batch_losses(nets, TINY)
    a_loss, _ = actor_loss(state.actor_params, state.critic_params, state.log_alpha, None, batch, key)
    al_loss, _ = alpha_loss(state.log_alpha, state.actor_params, batch, key)
    alpha, log_alpha, target_entropy = 0.7, math.log(0.7), -ACT
    exp_actor, exp_alpha = [], []
    for i, k in enumerate(jax.random.split(key, B)):
        mean, log_std = nets.actor.apply(state.actor_params, batch.obs[i])
        a, logp = _np_tanh_gauss(mean, log_std, k)
        q = np.asarray(nets.critic.apply(state.critic_params, batch.obs[i], jnp.asarray(a, jnp.float32)))
        exp_actor.append(alpha * logp - q.min())
        exp_alpha.append(-log_alpha * (logp + target_entropy))
    np.testing.assert_allclose(float(a_loss), np.mean(exp_actor), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(float(al_loss), np.mean(exp_alpha), rtol=1e-4, atol=1e-6)
    # Actor loss does not differentiate through alpha; alpha loss not through the actor.
    g_alpha = jax.grad(lambda la: actor_loss(state.actor_params, state.critic_params, la, None, batch, key)[0])(state.log_alpha)
    g_actor = jax.grad(lambda ap: alpha_loss(state.log_alpha, ap, batch, key)[0])(state.actor_params)
    assert float(g_alpha) == 0.0
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree_util.tree_leaves(g_actor))


def test_losses_with_known_outputs():
    """Zero weights make every output a bias: Q = (q1, q2), mean = m, log_std = l."""
    cfg = sac.SACConfig(hidden=(3,), gamma=0.5, init_alpha=2.0)
    nets = sac.make_networks(1, cfg)
    state = sac.init(jax.random.PRNGKey(0), 1, 1, cfg)
    zero = lambda p: jax.tree_util.tree_map(jnp.zeros_like, p)  # noqa: E731
    actor_p = zero(state.actor_params)
    actor_p["params"]["Dense_1"]["bias"] = jnp.array([0.3, -1.0])  # mean 0.3, log_std -1
    critic_p = zero(state.critic_params)
    critic_p["params"]["q1"]["Dense_1"]["bias"] = jnp.array([1.0])
    critic_p["params"]["q2"]["Dense_1"]["bias"] = jnp.array([3.0])
    target_p = zero(state.critic_params)
    target_p["params"]["q1"]["Dense_1"]["bias"] = jnp.array([5.0])
    target_p["params"]["q2"]["Dense_1"]["bias"] = jnp.array([4.0])
    t = Transition(jnp.zeros(1), jnp.zeros(1), jnp.asarray(1.0), jnp.asarray(1.0), jnp.zeros(1))
    key = jax.random.PRNGKey(7)
    eps = float(jax.random.normal(key, (1,))[0])
    u = 0.3 + math.exp(-1.0) * eps
    logp = -0.5 * eps**2 + 1.0 - 0.5 * math.log(2 * math.pi) - math.log(1 - math.tanh(u) ** 2)
    critic_loss, actor_loss, alpha_loss = sac.make_losses(nets, cfg)
    y = 1.0 + 0.5 * (4.0 - 2.0 * logp)
    c, _ = critic_loss(critic_p, target_p, actor_p, jnp.log(2.0), t, key)
    np.testing.assert_allclose(float(c), 0.5 * ((1 - y) ** 2 + (3 - y) ** 2), rtol=1e-5)
    a, _ = actor_loss(actor_p, critic_p, jnp.log(2.0), None, t, key)
    np.testing.assert_allclose(float(a), 2.0 * logp - 1.0, rtol=1e-5)
    al, _ = alpha_loss(jnp.log(2.0), actor_p, t, key)
    np.testing.assert_allclose(float(al), -math.log(2.0) * (logp - 1.0), rtol=1e-5)
    # The mean regulariser pulls the mean (0.3) toward 0, or toward an anchor actor's mean (-0.2),
    # with no gradient into the anchor.
    _, reg_loss, _ = sac.make_losses(nets, dataclasses.replace(cfg, actor_mean_reg=4.0))
    anchor_p = zero(state.actor_params)
    anchor_p["params"]["Dense_1"]["bias"] = jnp.array([-0.2, 5.0])
    a0, _ = reg_loss(actor_p, critic_p, jnp.log(2.0), None, t, key)
    np.testing.assert_allclose(float(a0), 2.0 * logp - 1.0 + 4.0 * 0.5 * 0.3**2, rtol=1e-5)
    a1, m1 = reg_loss(actor_p, critic_p, jnp.log(2.0), anchor_p, t, key)
    np.testing.assert_allclose(float(a1), 2.0 * logp - 1.0 + 4.0 * 0.5 * 0.5**2, rtol=1e-5)
    np.testing.assert_allclose(float(m1["actor_mean_sq"]), 0.5 * 0.5**2, rtol=1e-5)
    g = jax.grad(lambda ap: reg_loss(actor_p, critic_p, jnp.log(2.0), ap, t, key)[0])(anchor_p)
    assert all(float(jnp.abs(x).max()) == 0.0 for x in jax.tree_util.tree_leaves(g))


def test_target_entropy_and_alpha_sign():
    assert sac.SACConfig().entropy_target(ACT) == -ACT
    assert sac.SACConfig(target_entropy=-0.5).entropy_target(ACT) == -0.5
    cfg = sac.SACConfig(hidden=(8,), batch_size=B, alpha_lr=1e-2)
    state = sac.init(jax.random.PRNGKey(0), OBS, ACT, cfg)
    batch = _batch(jax.random.PRNGKey(1))
    nets = sac.make_networks(ACT, cfg)
    _, _, alpha_loss = sac.batch_losses(nets, cfg)
    # The fresh policy (log_std ~ 0) has entropy well above -ACT ...
    _, metrics = sac.batch_losses(nets, cfg)[1](state.actor_params, state.critic_params, state.log_alpha, None, batch, jax.random.PRNGKey(2))
    assert float(metrics["entropy"]) > -ACT + 1.0
    # ... so d J / d log_alpha = -(log pi + target) > 0 and one step lowers alpha.
    g = jax.grad(lambda la: alpha_loss(la, state.actor_params, batch, jax.random.PRNGKey(2))[0])(state.log_alpha)
    assert float(g) > 0
    new, m = sac.update(state, batch, jax.random.PRNGKey(3))
    assert float(new.log_alpha) < float(state.log_alpha)
    assert int(new.step) == 1 and np.isfinite(float(m["critic_loss"]))
    # With an unreachable entropy target the temperature rises instead.
    hi = sac.init(jax.random.PRNGKey(0), OBS, ACT, cfg.__class__(**{**cfg.__dict__, "target_entropy": 10.0}))
    assert float(sac.update(hi, batch, jax.random.PRNGKey(3))[0].log_alpha) > float(hi.log_alpha)


def test_polyak_update_exact():
    cfg = sac.SACConfig(hidden=(8,), batch_size=B, tau=0.25)
    state = sac.init(jax.random.PRNGKey(0), OBS, ACT, cfg)
    state = state.replace(target_critic_params=jax.tree_util.tree_map(lambda x: x - 1.0, state.critic_params))
    new, _ = sac.update(state, _batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2))
    expected = jax.tree_util.tree_map(lambda o, t: 0.25 * o + 0.75 * t, new.critic_params, state.target_critic_params)
    for got, want in zip(jax.tree_util.tree_leaves(new.target_critic_params), jax.tree_util.tree_leaves(expected)):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    # The critic itself did move, so the check is not vacuous.
    assert any(float(jnp.abs(a - b).max()) > 0 for a, b in zip(jax.tree_util.tree_leaves(new.critic_params), jax.tree_util.tree_leaves(state.critic_params)))


def test_tanh_log_prob_matches_change_of_variables():
    # Stable correction equals the naive one where the naive one is accurate ...
    u = jnp.linspace(-4.0, 4.0, 81)
    np.testing.assert_allclose(np.asarray(sac.tanh_log_det_jacobian(u)), np.log(1 - np.tanh(np.asarray(u, np.float64)) ** 2), atol=1e-5)
    # ... stays finite far into saturation (naive float32 gives -inf) ...
    assert np.all(np.isfinite(np.asarray(sac.tanh_log_det_jacobian(jnp.array([-30.0, 30.0])))))
    # ... and the density of a = tanh(u) matches a histogram (numerical change of variables).
    mean, log_std = jnp.array([0.4]), jnp.array([0.2])
    keys = jax.random.split(jax.random.PRNGKey(0), 400_000)
    a, logp = jax.vmap(lambda k: sac.sample_action(mean, log_std, k))(keys)
    a, logp = np.asarray(a[:, 0]), np.asarray(logp)
    edges = np.linspace(-0.9, 0.9, 19)
    hist, _ = np.histogram(a, bins=edges)
    empirical = hist / (len(a) * np.diff(edges))
    centers = 0.5 * (edges[1:] + edges[:-1])
    # Analytic density at bin centres via the model's own log-prob formula.
    u_c = np.arctanh(centers)
    std = math.exp(0.2)
    analytic = np.exp(-0.5 * ((u_c - 0.4) / std) ** 2) / (std * math.sqrt(2 * math.pi)) / (1 - centers**2)
    np.testing.assert_allclose(empirical, analytic, rtol=0.05)
    # The returned log-prob is that density evaluated at the samples.
    u_s = np.arctanh(np.clip(a.astype(np.float64), -0.999999, 0.999999))
    ref = -0.5 * ((u_s - 0.4) / std) ** 2 - math.log(std * math.sqrt(2 * math.pi)) - np.log(1 - a.astype(np.float64) ** 2)
    mask = np.abs(a) < 0.99
    np.testing.assert_allclose(logp[mask], ref[mask], atol=2e-3)


def test_replay_wraparound_and_uniform_sampling():
    ex = Transition(jnp.zeros(2), jnp.zeros(1), jnp.zeros(()), jnp.zeros(()), jnp.zeros(2))
    buf = replay.init(5, ex)
    assert buf.capacity == 5 and int(buf.size) == 0
    mk = lambda lo, hi: Transition(  # noqa: E731
        jnp.arange(lo, hi, dtype=jnp.float32)[:, None].repeat(2, 1), jnp.zeros((hi - lo, 1)),
        jnp.arange(lo, hi, dtype=jnp.float32), jnp.ones(hi - lo), jnp.zeros((hi - lo, 2)),
    )
    ins = jax.jit(replay.insert)
    buf = ins(buf, mk(0, 3))
    assert int(buf.size) == 3 and int(buf.position) == 3
    # Only the filled part is sampled, uniformly.
    s = replay.sample(buf, jax.random.PRNGKey(0), 30_000)
    counts = np.bincount(np.asarray(s.reward, int), minlength=5)
    assert counts[3:].sum() == 0
    np.testing.assert_allclose(counts[:3] / 30_000, 1 / 3, atol=0.015)
    # Wraparound: items 3, 4 fill the end, 5, 6 overwrite slots 0, 1.
    buf = ins(buf, mk(3, 7))
    assert int(buf.size) == 5 and int(buf.position) == 2
    np.testing.assert_array_equal(np.asarray(buf.data.reward), [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(np.asarray(buf.data.obs[:, 1]), [5, 6, 2, 3, 4])
    s = replay.sample(buf, jax.random.PRNGKey(1), 50_000)
    counts = np.bincount(np.asarray(s.reward, int), minlength=7)
    assert counts[:2].sum() == 0
    np.testing.assert_allclose(counts[2:] / 50_000, 0.2, atol=0.01)
    with pytest.raises(ValueError):
        replay.insert(buf, mk(0, 6))


def test_nstep_returns_follow_each_env_and_stop_at_episode_ends():
    """Two lockstep envs fill a ring of 8 (4 steps each); rewards 1, 2, 3, ... per env, env 0's
    episode ends at its second step (terminal), env 1's at its third (cut, discount 1)."""
    gamma = 0.5
    ex = Transition(jnp.zeros(1), jnp.zeros(1), jnp.zeros(()), jnp.zeros(()), jnp.zeros(1), last=jnp.zeros(()))
    buf = replay.init(8, ex)
    for t in range(4):
        last = jnp.array([t == 1, t == 2], jnp.float32)
        disc = jnp.array([0.0 if t == 1 else 1.0, 1.0])
        buf = replay.insert(buf, Transition(obs=jnp.array([[t], [t]], jnp.float32), action=jnp.zeros((2, 1)),
                                            reward=jnp.array([t + 1.0, 10.0 * (t + 1)]), discount=disc,
                                            next_obs=jnp.array([[t + 1], [t + 1]], jnp.float32), last=last))
    got = replay.sample_nstep(buf, jax.random.PRNGKey(0), 400, 3, 2, gamma)
    seen = {}
    for o, r, d, nx, e in zip(np.asarray(got.obs[:, 0]), np.asarray(got.reward), np.asarray(got.discount),
                              np.asarray(got.next_obs[:, 0]), np.asarray(got.reward) >= 10):
        seen[(int(e), int(o))] = (float(r), float(d), float(nx))
    assert len(seen) == 8
    # env 0 from step 0: 1 + 0.5 * 2, stops at its terminal: bootstrap weight 0.
    assert seen[(0, 0)] == (2.0, 0.0, 2.0)
    # env 0 from step 2 (a new episode): 3 + 0.5 * 4, the data end after 2 steps: gamma^1 * 1.
    assert seen[(0, 2)] == (5.0, 0.5, 4.0)
    # env 1 from step 0: three steps, the last one the cut: 10 + 0.5 * 20 + 0.25 * 30, weight gamma^2 * 1.
    assert seen[(1, 0)] == (27.5, 0.25, 3.0)
    # env 1 from step 3: one step only (the newest).
    assert seen[(1, 3)] == (40.0, 1.0, 4.0)
    # n = 1 is plain sampling with the same key.
    one = replay.sample_nstep(buf, jax.random.PRNGKey(3), 16, 1, 2, gamma)
    plain = replay.sample(buf, jax.random.PRNGKey(3), 16)
    np.testing.assert_array_equal(np.asarray(one.reward), np.asarray(plain.reward))
    np.testing.assert_array_equal(np.asarray(one.discount), np.asarray(plain.discount))


def test_sac_learns_point_mass():
    random_return = float(point_mass.evaluate_point_mass(point_mass.random_policy, jax.random.PRNGKey(123), 64))
    learned_return, state = point_mass.train_point_mass(seed=0, num_epochs=30)
    print(f"point mass: random {random_return:.2f}, learned {learned_return:.2f}")
    assert int(state.step) == 30 * 100
    assert random_return < -45.0
    assert learned_return > -20.0
    assert learned_return > random_return + 30.0


def test_actor_mean_regulariser_adds_half_the_squared_mean(tiny):
    """``actor_mean_reg`` adds ``w * 0.5 * sum(mean**2)`` of the pre-squash mean, nothing else."""
    state, nets = tiny
    batch, key = _batch(jax.random.PRNGKey(3)), jax.random.PRNGKey(4)
    reg = dataclasses.replace(TINY, actor_mean_reg=2.5)
    _, plain, _ = sac.batch_losses(nets, TINY)
    _, regd, _ = sac.batch_losses(nets, reg)
    l0, m0 = plain(state.actor_params, state.critic_params, state.log_alpha, None, batch, key)
    l1, m1 = regd(state.actor_params, state.critic_params, state.log_alpha, None, batch, key)
    mean, _ = jax.vmap(lambda o: nets.actor.apply(state.actor_params, o))(batch.obs)
    expected = float(jnp.mean(0.5 * jnp.sum(mean**2, axis=-1)))
    assert expected > 0
    np.testing.assert_allclose(float(l1 - l0), 2.5 * expected, rtol=1e-5)
    np.testing.assert_allclose(float(m1["actor_mean_sq"]), expected, rtol=1e-5)


def test_actor_smoothness_adds_the_caps_spatial_term(tiny):
    """``actor_smoothness`` adds ``w * sum((tanh(mean(s)) - tanh(mean(s + sigma eps)))**2)``,
    each transition's key split once into the policy sample's and the perturbation's."""
    state, nets = tiny
    batch, key = _batch(jax.random.PRNGKey(3)), jax.random.PRNGKey(4)
    cfg = dataclasses.replace(TINY, actor_smoothness=3.0, actor_smoothness_std=0.2)
    _, smooth_loss, _ = sac.batch_losses(nets, cfg)
    got, _ = smooth_loss(state.actor_params, state.critic_params, state.log_alpha, None, batch, key)
    alpha = float(jnp.exp(state.log_alpha))
    expected, terms = [], []
    for i, k in enumerate(jax.random.split(key, B)):
        k_pi, k_s = jax.random.split(k)
        obs = batch.obs[i]
        mean, log_std = nets.actor.apply(state.actor_params, obs)
        action, log_prob = sac.sample_action(mean, log_std, k_pi)
        q = float(jnp.min(nets.critic.apply(state.critic_params, obs, action)))
        noisy_mean, _ = nets.actor.apply(state.actor_params, obs + 0.2 * jax.random.normal(k_s, obs.shape))
        term = float(jnp.sum((jnp.tanh(mean) - jnp.tanh(noisy_mean)) ** 2))
        terms.append(term)
        expected.append(alpha * float(log_prob) - q + 3.0 * term)
    assert min(terms) > 0
    np.testing.assert_allclose(float(got), np.mean(expected), rtol=1e-5)
    with pytest.raises(ValueError, match="actor_smoothness"):
        dataclasses.replace(TINY, actor_smoothness=-1.0)


def test_actor_delay_holds_actor_and_temperature_while_the_critic_learns():
    cfg = dataclasses.replace(TINY, actor_delay=3)
    state = sac.init(jax.random.PRNGKey(0), OBS, ACT, cfg)
    start = state
    for i in range(3):
        state, _ = sac.update(state, _batch(jax.random.PRNGKey(10 + i)), jax.random.PRNGKey(20 + i))
    same = lambda a, b: all(bool(jnp.array_equal(x, y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))  # noqa: E731
    assert same(state.actor_params, start.actor_params) and same(state.actor_opt_state, start.actor_opt_state)
    assert float(state.log_alpha) == float(start.log_alpha)
    assert not same(state.critic_params, start.critic_params)
    state, _ = sac.update(state, _batch(jax.random.PRNGKey(13)), jax.random.PRNGKey(23))
    assert not same(state.actor_params, start.actor_params)
    assert float(state.log_alpha) != float(start.log_alpha)


def test_actor_init_action_starts_the_deterministic_action_at_that_constant():
    """``actor_init_action`` sets the mean outputs' bias to ``atanh(a)`` (``a`` clipped to
    ``+-INIT_ACTION_LIMIT``): with the output weights at 0 the deterministic action is that
    constant at every observation, the log-std the configured one; bad inputs are refused."""
    target = (1.0, -0.3)
    cfg = dataclasses.replace(TINY, actor_init_scale=0.0, actor_init_log_std=-0.5, actor_init_action=target)
    state = sac.init(jax.random.PRNGKey(0), OBS, ACT, cfg)
    nets = sac.make_networks(ACT, cfg)
    obs = jax.random.normal(jax.random.PRNGKey(1), (7, OBS)) * 3.0
    mean, log_std = jax.vmap(lambda o: nets.actor.apply(state.actor_params, o))(obs)
    np.testing.assert_allclose(np.tanh(np.asarray(mean)), np.broadcast_to([sac.INIT_ACTION_LIMIT, -0.3], (7, 2)), atol=1e-6)
    np.testing.assert_allclose(log_std, -0.5, atol=1e-6)
    # Without it, the same init starts at action 0 (the base gains).
    plain = sac.init(jax.random.PRNGKey(0), OBS, ACT, dataclasses.replace(cfg, actor_init_action=None))
    np.testing.assert_allclose(nets.actor.apply(plain.actor_params, obs[0])[0], 0.0, atol=1e-7)
    with pytest.raises(ValueError, match="actor_init_action has 3 entries; the action has 2"):
        sac.init(jax.random.PRNGKey(0), OBS, ACT, dataclasses.replace(cfg, actor_init_action=(0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match=r"must lie in \[-1, 1\]"):
        dataclasses.replace(TINY, actor_init_action=(1.5, 0.0))


def test_actor_lr_schedule_scales_the_actors_step_alone():
    """``actor_lr_final`` < 1: the actor's Adam step is scaled by a rate held at 1 until
    ``actor_lr_decay_start``, falling linearly to that fraction at ``actor_lr_decay_steps``,
    then held; the critics and the temperature step exactly as at a constant rate."""
    cfg = dataclasses.replace(TINY, actor_lr_final=0.25, actor_lr_decay_steps=4)
    assert [float(sac.actor_lr_scale(cfg, s)) for s in (0, 2, 4, 9)] == [1.0, 0.625, 0.25, 0.25]
    late = dataclasses.replace(cfg, actor_lr_decay_start=2, actor_lr_decay_steps=6)
    assert [float(sac.actor_lr_scale(late, s)) for s in (0, 2, 4, 6, 9)] == [1.0, 1.0, 0.625, 0.25, 0.25]
    assert float(sac.actor_lr_scale(TINY, 10**6)) == 1.0
    state = sac.init(jax.random.PRNGKey(0), OBS, ACT, cfg)
    plain = sac.init(jax.random.PRNGKey(0), OBS, ACT, TINY)
    for i, step in enumerate((0, 2, 6)):
        s, p = state.replace(step=jnp.asarray(step, jnp.int32)), plain.replace(step=jnp.asarray(step, jnp.int32))
        batch, key = _batch(jax.random.PRNGKey(30 + i)), jax.random.PRNGKey(40 + i)
        (new, _), (ref, _) = sac.update(s, batch, key), sac.update(p, batch, key)
        scale = float(sac.actor_lr_scale(cfg, step))
        for a, b, start in zip(jax.tree.leaves(new.actor_params), jax.tree.leaves(ref.actor_params),
                               jax.tree.leaves(state.actor_params)):
            np.testing.assert_allclose(a - start, scale * (b - start), rtol=1e-4, atol=1e-7)
        for a, b in zip(jax.tree.leaves(new.critic_params), jax.tree.leaves(ref.critic_params)):
            np.testing.assert_array_equal(a, b)
        assert float(new.log_alpha) == float(ref.log_alpha)
    with pytest.raises(ValueError, match="needs 0 <= actor_lr_decay_start < actor_lr_decay_steps"):
        dataclasses.replace(TINY, actor_lr_final=0.5)
    with pytest.raises(ValueError, match="needs 0 <= actor_lr_decay_start < actor_lr_decay_steps"):
        dataclasses.replace(TINY, actor_lr_final=0.5, actor_lr_decay_start=10, actor_lr_decay_steps=10)
    with pytest.raises(ValueError, match=r"fraction of actor_lr in \[0, 1\]"):
        dataclasses.replace(TINY, actor_lr_final=1.5, actor_lr_decay_steps=10)
