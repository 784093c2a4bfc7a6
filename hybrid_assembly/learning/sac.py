"""Soft Actor-Critic (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications").

Equation numbers refer to that paper (arXiv:1812.05905):

* soft Q target (eq. 3, sampled as in eq. 8 with a target critic)::

      y = reward_scale * r + gamma * d * (min_i Q_target_i(s', a') - alpha * log pi(a'|s')),
      a' ~ pi(.|s')

* critic loss (eq. 5), summed over the twin critics::

      J_Q = sum_i 0.5 * (Q_i(s, a) - stop_gradient(y))^2

* actor loss (eq. 7, reparameterised as in eq. 9-11)::

      J_pi = stop_gradient(alpha) * log pi(a~|s) - min_i Q_i(s, a~),  a~ = tanh(mu + sigma * eps)

* temperature loss (eq. 18), on ``log alpha``::

      J(alpha) = -log_alpha * stop_gradient(log pi(a~|s) + target_entropy)

Actions are squashed into ``[-1, 1]`` by ``tanh``; the change of variables (paper
appendix C, eq. 26) subtracts ``sum_j log(1 - tanh(u_j)^2)``, computed stably as
``2 * (log 2 - u - softplus(-2 u))``.

Each loss is written for ONE transition and :func:`make_losses` returns those; the
batched versions in :func:`batch_losses` vmap them over the batch (one PRNG key per
transition, ``jax.random.split(key, batch)``) and average. All state is the named pytree
:class:`SACState`; :func:`update` is one jitted gradient step of critic, actor and
temperature followed by the Polyak target update.

Acting (normaliser + actor, stochastic or deterministic) is :class:`hybrid_assembly.learning.policy.Policy`;
the tests check that this learner learns on a 2-D point mass (``tests/point_mass.py``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from hybrid_assembly.learning.replay import Transition

LOG_STD_MIN = -5.0
"""Lower clip of the actor's log standard deviation."""
LOG_STD_MAX = 2.0
"""Upper clip of the actor's log standard deviation."""
INIT_ACTION_LIMIT = 0.999
"""How close to the box's edges :attr:`SACConfig.actor_init_action` may start the mean action
(``atanh(0.999) = 3.8``). Close, because an edge can matter: HDMI's per-axis constant holds
pure position (``s = 1``) across the port, and at 0.95 (``s = 0.975``) the 2.5 % force share
integrates the F/T offset into a lateral drift: seed 0's start seated 0.23 of its 64 held-out
episodes against 0.56 at the edge."""


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """Hyperparameters of SAC (defaults: paper Table 1)."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of actor and each critic."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics."""
    alpha_lr: float = 3e-4
    """Adam learning rate of ``log alpha``."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak target smoothing coefficient: ``target <- tau * online + (1 - tau) * target``."""
    batch_size: int = 256
    """Minibatch size per gradient step."""
    init_alpha: float = 1.0
    """Initial temperature ``alpha``."""
    target_entropy: float | None = None
    """Entropy target of eq. 18; ``None`` means ``-action_size``."""
    reward_scale: float = 1.0
    """Multiplier on rewards in the soft Q target."""
    actor_init_scale: float = 1.0
    """Multiplier on the actor's output layer's weights at initialisation (its bias is set:
    :attr:`actor_init_action`, :attr:`actor_init_log_std`). A small
    value starts the policy's mean at action 0 everywhere, e.g. a controller's base gains."""
    actor_init_log_std: float = 0.0
    """Initial bias of the actor's log-std outputs (0: std 1 before the tanh)."""
    actor_init_action: tuple[float, ...] | None = None
    """The deterministic action the fresh actor starts at: its mean outputs' bias is
    ``atanh(a)``, ``a`` clipped to ``+-INIT_ACTION_LIMIT`` (``tanh`` reaches the box's edges only
    at infinity), so with a small :attr:`actor_init_scale` the policy starts as that constant
    action everywhere, e.g. a per-axis selection that seats more than the base gains; the
    learner is then a residual around it (with ``TrainConfig.anchor_to_start`` the mean
    regulariser holds it there too). None: the bias is 0, action 0 (the base gains)."""
    critic_layer_norm: bool = False
    """LayerNorm in the critics' hidden layers: bounds how far Q extrapolates to actions the
    replay has not seen (Ball et al. 2023, RLPD; Nauman et al. 2024), the overestimation that
    the actor otherwise climbs to the edges of the action box."""
    actor_delay: int = 0
    """Gradient steps of the critics alone before the actor and the temperature start to learn:
    an actor that starts from a good policy (the base gains) is otherwise moved by a critic that
    has not fit the returns yet."""
    actor_mean_reg: float = 0.0
    """Weight of ``0.5 * sum(mean**2)`` (the pre-squash mean) in the actor loss: the mean
    regulariser of the SAC authors' reference implementation (``policy_mean_reg_weight``).
    It keeps ``tanh(mean)``, the deterministic action, off the box's edges where it and the
    sampled actions the critic was trained on part ways; action 0 is the controller's base gains.
    Measured on the L insertion (docs/learning.md): on the robust distribution a weight of 2
    stops the mean's early run to the box's edges and every seed learns (training's default,
    ``TrainConfig.sac``); 20 or more holds the policy at the base gains and stops the vanilla
    framework from learning the stiffer gains it needs. 0 here (the SAC paper's)."""

    actor_smoothness: float = 0.0
    """Weight of a spatial smoothness term in the actor loss (CAPS, Mysore et al. 2021):
    ``sum((tanh(mean(s)) - tanh(mean(s + sigma eps)))**2)``, ``eps`` standard normal on the
    (normalised) observation, ``sigma`` = :attr:`actor_smoothness_std`. It bounds how far the
    deterministic action moves for an observation change of sensor-noise size: measured on
    the robust L distribution (docs/learning.md), an unregularised final policy swings its
    action between the box's edges from one policy step to the next on every dimension. 0: off
    (the PRNG stream is then exactly SAC's)."""
    actor_smoothness_std: float = 0.1
    """``sigma`` of :attr:`actor_smoothness`, in units of the observation normaliser's std."""
    actor_lr_final: float = 1.0
    """The actor's learning rate after :attr:`actor_lr_decay_steps` gradient steps, as a
    fraction of :attr:`actor_lr`: held at 1 until :attr:`actor_lr_decay_start`, then falling
    linearly to this fraction, then held (a learning-rate schedule, as PPO's and SB3's linear
    one). Below 1 the late policy moves less from one update to the next, so the final policy,
    the one a run ships, is less a draw from where the actor happens to be on its last update.
    1: a constant rate (the SAC paper's). The critics and the temperature keep their rates."""
    actor_lr_decay_start: int = 0
    """Gradient step at which the actor's rate starts to fall (0: from the first)."""
    actor_lr_decay_steps: int = 0
    """Gradient step at which the actor's rate reaches :attr:`actor_lr_final` (e.g. the run's
    last: the ``paper`` preset takes about 50,000 per seed, ``(total_steps - learning_starts) /
    num_envs * updates_per_step``). Needed, above :attr:`actor_lr_decay_start`, when
    ``actor_lr_final < 1``."""

    def __post_init__(self):
        if self.actor_init_action is not None and not all(-1.0 <= a <= 1.0 for a in self.actor_init_action):
            raise ValueError(f"actor_init_action must lie in [-1, 1] (an action), got {self.actor_init_action}")
        if self.actor_smoothness < 0 or self.actor_smoothness_std <= 0:
            raise ValueError("actor_smoothness must be >= 0 and actor_smoothness_std > 0")
        if not 0.0 <= self.actor_lr_final <= 1.0:
            raise ValueError(f"actor_lr_final is a fraction of actor_lr in [0, 1], got {self.actor_lr_final}")
        if self.actor_lr_final < 1.0 and not 0 <= self.actor_lr_decay_start < self.actor_lr_decay_steps:
            raise ValueError(f"actor_lr_final={self.actor_lr_final} needs 0 <= actor_lr_decay_start < "
                             f"actor_lr_decay_steps (the gradient steps it falls between), got "
                             f"{self.actor_lr_decay_start} and {self.actor_lr_decay_steps}")

    def entropy_target(self, action_size: int) -> float:
        """The effective target entropy (``-action_size`` unless set)."""
        return -float(action_size) if self.target_entropy is None else float(self.target_entropy)


# ----------------------------------------------------------------------------- networks


class Actor(nn.Module):
    """Tanh-Gaussian policy head: ``obs -> (mean, log_std)`` of the pre-squash Gaussian."""

    hidden: tuple[int, ...]
    """Hidden layer widths."""
    action_size: int
    """Action dimension."""

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = obs
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        out = nn.Dense(2 * self.action_size)(x)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class _QNet(nn.Module):
    hidden: tuple[int, ...]
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.Dense(width)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = nn.relu(x)
        return nn.Dense(1)(x)[..., 0]


class TwinCritic(nn.Module):
    """Twin soft Q-functions: ``(obs, action) -> [Q_1, Q_2]`` (last axis of size 2)."""

    hidden: tuple[int, ...]
    """Hidden layer widths of each Q network."""
    layer_norm: bool = False
    """LayerNorm after each hidden Dense layer (before the ReLU)."""

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs, action], axis=-1)
        return jnp.stack([_QNet(self.hidden, self.layer_norm, name="q1")(x),
                          _QNet(self.hidden, self.layer_norm, name="q2")(x)], axis=-1)


class SACNetworks(NamedTuple):
    """The actor and critic modules."""

    actor: Actor
    critic: TwinCritic


def make_networks(action_size: int, config: SACConfig) -> SACNetworks:
    """Builds actor and twin critic with ``config.hidden`` layers."""
    hidden = tuple(config.hidden)
    return SACNetworks(actor=Actor(hidden, action_size), critic=TwinCritic(hidden, config.critic_layer_norm))


def tanh_log_det_jacobian(u: jax.Array) -> jax.Array:
    """``log(1 - tanh(u)^2)`` elementwise, stably: ``2 * (log 2 - u - softplus(-2 u))``."""
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def sample_action(mean: jax.Array, log_std: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Reparameterised sample from the tanh-Gaussian and its log-density (eq. 11, eq. 26).

    ``u = mean + exp(log_std) * eps`` with ``eps = jax.random.normal(key, mean.shape)``,
    ``a = tanh(u)``, and ``log pi(a|s) = sum_j [log N(u_j; mean_j, std_j) - log(1 - tanh(u_j)^2)]``.

    Args:
      mean: Pre-squash mean ``[..., A]``.
      log_std: Pre-squash log standard deviation ``[..., A]``.
      key: PRNG key.

    Returns:
      ``(action, log_prob)`` with shapes ``[..., A]`` and ``[...]``.
    """
    eps = jax.random.normal(key, mean.shape, mean.dtype)
    u = mean + jnp.exp(log_std) * eps
    gauss = -0.5 * eps**2 - log_std - 0.5 * math.log(2.0 * math.pi)
    log_prob = jnp.sum(gauss - tanh_log_det_jacobian(u), axis=-1)
    return jnp.tanh(u), log_prob


# ----------------------------------------------------------------------------- losses


def make_losses(networks: SACNetworks, config: SACConfig) -> tuple[Callable, Callable, Callable]:
    """Per-transition SAC losses.

    Args:
      networks: Actor and twin critic.
      config: Hyperparameters (``gamma``, ``reward_scale``, ``target_entropy``).

    Returns:
      ``(critic_loss, actor_loss, alpha_loss)``, each for ONE unbatched transition,
      returning ``(loss, metrics)``:

      * ``critic_loss(critic_params, target_critic_params, actor_params, log_alpha, t, key)``
        (eq. 3/5/8; ``key`` samples ``a' ~ pi(.|s')``),
      * ``actor_loss(actor_params, critic_params, log_alpha, anchor_params, t, key)`` (eq. 7/9;
        ``key`` samples ``a~ ~ pi(.|s)``; ``anchor_params``: the actor whose mean
        :attr:`SACConfig.actor_mean_reg` pulls toward, None for the mean 0),
      * ``alpha_loss(log_alpha, actor_params, t, key)`` (eq. 18; ``key`` samples ``a~``).
    """
    actor, critic = networks
    action_size = actor.action_size
    target_entropy = config.entropy_target(action_size)

    def seen(obs, t: Transition):
        """The critic's input: the observation, and what only the critic sees (``t.priv``)."""
        return obs if t.priv is None else jnp.concatenate([obs, t.priv], axis=-1)

    def critic_loss(critic_params, target_critic_params, actor_params, log_alpha, t: Transition, key):
        alpha = jnp.exp(log_alpha)
        mean, log_std = actor.apply(actor_params, t.next_obs)
        next_action, next_log_prob = sample_action(mean, log_std, key)
        q_next = jnp.min(critic.apply(target_critic_params, seen(t.next_obs, t), next_action))
        target = config.reward_scale * t.reward + config.gamma * t.discount * (q_next - alpha * next_log_prob)
        target = jax.lax.stop_gradient(target)
        q = critic.apply(critic_params, seen(t.obs, t), t.action)
        loss = 0.5 * jnp.sum((q - target) ** 2)
        return loss, {"critic_loss": loss, "q1": q[0], "q2": q[1], "q_target": target}

    def actor_loss(actor_params, critic_params, log_alpha, anchor_params, t: Transition, key):
        alpha = jax.lax.stop_gradient(jnp.exp(log_alpha))
        if config.actor_smoothness > 0:
            key, k_smooth = jax.random.split(key)
        mean, log_std = actor.apply(actor_params, t.obs)
        action, log_prob = sample_action(mean, log_std, key)
        q = jnp.min(critic.apply(critic_params, seen(t.obs, t), action))
        ref = 0.0 if anchor_params is None else jax.lax.stop_gradient(actor.apply(anchor_params, t.obs)[0])
        mean_sq = 0.5 * jnp.sum((mean - ref) ** 2)
        loss = alpha * log_prob - q + config.actor_mean_reg * mean_sq
        if config.actor_smoothness > 0:
            loss = loss + config.actor_smoothness * smoothness(actor_params, t.obs, k_smooth, mean)
        return loss, {"actor_loss": loss, "entropy": -log_prob, "actor_mean_sq": mean_sq}

    def smoothness(actor_params, obs, key, mean):
        """CAPS's spatial term: how far the deterministic action moves for a perturbed observation."""
        noisy = obs + config.actor_smoothness_std * jax.random.normal(key, obs.shape, obs.dtype)
        mean_noisy, _ = actor.apply(actor_params, noisy)
        return jnp.sum((jnp.tanh(mean) - jnp.tanh(mean_noisy)) ** 2)

    def alpha_loss(log_alpha, actor_params, t: Transition, key):
        mean, log_std = actor.apply(actor_params, t.obs)
        _, log_prob = sample_action(mean, log_std, key)
        loss = -log_alpha * jax.lax.stop_gradient(log_prob + target_entropy)
        return loss, {"alpha_loss": loss, "alpha": jnp.exp(log_alpha)}

    return critic_loss, actor_loss, alpha_loss


def batched(loss_fn: Callable, num_params: int) -> Callable:
    """Vmaps a per-transition loss over a batch and averages loss and metrics.

    Args:
      loss_fn: ``loss_fn(*params, transition, key) -> (loss, metrics)`` for one transition.
      num_params: How many leading arguments are shared (not vmapped) parameters.

    Returns:
      ``fn(*params, batch, key) -> (mean_loss, mean_metrics)``; transition ``i`` gets key
      ``jax.random.split(key, batch)[i]``.
    """

    def fn(*args):
        params, batch, key = args[:num_params], args[num_params], args[num_params + 1]
        n = jax.tree_util.tree_leaves(batch)[0].shape[0]
        keys = jax.random.split(key, n)
        in_axes = (None,) * num_params + (0, 0)
        loss, metrics = jax.vmap(loss_fn, in_axes=in_axes)(*params, batch, keys)
        return jnp.mean(loss), jax.tree_util.tree_map(jnp.mean, metrics)

    return fn


def batch_losses(networks: SACNetworks, config: SACConfig) -> tuple[Callable, Callable, Callable]:
    """The losses of :func:`make_losses`, vmapped and averaged over a batch (see :func:`batched`)."""
    critic_loss, actor_loss, alpha_loss = make_losses(networks, config)
    return batched(critic_loss, 4), batched(actor_loss, 4), batched(alpha_loss, 2)


# ----------------------------------------------------------------------------- state


@struct.dataclass
class SACState:
    """All learner state of SAC."""

    actor_params: Any
    """Policy parameters."""
    actor_opt_state: Any
    """Adam state of the policy."""
    critic_params: Any
    """Twin critic parameters."""
    critic_opt_state: Any
    """Adam state of the critics."""
    target_critic_params: Any
    """Polyak-averaged target critic parameters."""
    log_alpha: jax.Array
    """Log temperature ``log alpha``."""
    alpha_opt_state: Any
    """Adam state of ``log alpha``."""
    step: jax.Array
    """Number of gradient steps taken."""
    config: SACConfig = struct.field(pytree_node=False)
    """Hyperparameters (static)."""
    action_size: int = struct.field(pytree_node=False)
    """Action dimension (static)."""
    anchor_params: Any = None
    """The actor whose pre-squash mean :attr:`SACConfig.actor_mean_reg` pulls the actor's
    toward (held fixed; ``TrainConfig.anchor_to_start``: the policy a run starts from);
    None: toward 0, the controller's base gains."""


def _optimizers(config: SACConfig):
    return optax.adam(config.actor_lr), optax.adam(config.critic_lr), optax.adam(config.alpha_lr)


def init(key: jax.Array, obs_size: int, action_size: int, config: SACConfig = SACConfig(),
         priv_size: int = 0) -> SACState:
    """Initialises networks, optimisers and temperature; the target critic copies the critic.

    Args:
      key: PRNG key.
      obs_size: Observation dimension.
      action_size: Action dimension.
      config: Hyperparameters.
      priv_size: Length of what only the critic sees (``Transition.priv``; 0: nothing).

    Returns:
      The initial :class:`SACState` (``step = 0``, ``log_alpha = log(init_alpha)``).
    """
    actor, critic = make_networks(action_size, config)
    k_actor, k_critic = jax.random.split(key)
    obs, act = jnp.zeros((obs_size,)), jnp.zeros((action_size,))
    actor_params = actor.init(k_actor, obs)
    mean_bias = jnp.zeros(action_size)
    if config.actor_init_action is not None:
        if len(config.actor_init_action) != action_size:
            raise ValueError(f"actor_init_action has {len(config.actor_init_action)} entries; the action has {action_size}")
        a = jnp.clip(jnp.asarray(config.actor_init_action, jnp.float32), -INIT_ACTION_LIMIT, INIT_ACTION_LIMIT)
        mean_bias = jnp.arctanh(a)
    if config.actor_init_scale != 1.0 or config.actor_init_log_std != 0.0 or config.actor_init_action is not None:
        last = f"Dense_{len(tuple(config.hidden))}"
        layer = actor_params["params"][last]
        bias = jnp.concatenate([mean_bias, jnp.full(action_size, config.actor_init_log_std)])
        actor_params = {"params": {**actor_params["params"], last: {
            "kernel": layer["kernel"] * config.actor_init_scale, "bias": bias.astype(layer["bias"].dtype)}}}
    critic_params = critic.init(k_critic, jnp.zeros((obs_size + priv_size,)), act)
    log_alpha = jnp.asarray(math.log(config.init_alpha), jnp.float32)
    actor_opt, critic_opt, alpha_opt = _optimizers(config)
    return SACState(
        actor_params=actor_params,
        actor_opt_state=actor_opt.init(actor_params),
        critic_params=critic_params,
        critic_opt_state=critic_opt.init(critic_params),
        target_critic_params=jax.tree_util.tree_map(jnp.copy, critic_params),
        log_alpha=log_alpha,
        alpha_opt_state=alpha_opt.init(log_alpha),
        step=jnp.zeros((), jnp.int32),
        config=config,
        action_size=action_size,
    )


def with_actor(state: SACState, actor_params: Any) -> SACState:
    """``state`` with the actor's parameters replaced by ``actor_params`` (cast to its dtypes)
    and a fresh Adam state for them: a learner that starts from another policy's actor."""
    params = jax.tree.map(lambda a, b: jnp.asarray(b, a.dtype), state.actor_params, actor_params)
    return state.replace(actor_params=params, actor_opt_state=_optimizers(state.config)[0].init(params))


def actor_lr_scale(config: SACConfig, step: jax.Array) -> jax.Array:
    """The actor's learning rate at gradient step ``step`` as a fraction of ``actor_lr``: 1
    until :attr:`SACConfig.actor_lr_decay_start`, linear from there to
    :attr:`SACConfig.actor_lr_final` at :attr:`SACConfig.actor_lr_decay_steps`, then held
    (Adam's step is scaled, its moments are not, so this is the rate itself)."""
    if config.actor_lr_final >= 1.0:
        return jnp.ones((), jnp.float32)
    start, span = config.actor_lr_decay_start, config.actor_lr_decay_steps - config.actor_lr_decay_start
    frac = jnp.clip((jnp.asarray(step, jnp.float32) - start) / span, 0.0, 1.0)
    return 1.0 - (1.0 - config.actor_lr_final) * frac


def polyak(online: Any, target: Any, tau: float) -> Any:
    """Polyak averaging ``target <- tau * online + (1 - tau) * target`` (paper Alg. 1)."""
    return jax.tree_util.tree_map(lambda o, t: tau * o + (1.0 - tau) * t, online, target)


@jax.jit
def update(state: SACState, batch: Transition, key: jax.Array) -> tuple[SACState, dict]:
    """One SAC gradient step (paper Algorithm 1, inner loop).

    In order: a critic step on eq. 5 (targets from the target critic and the current
    actor), an actor step on eq. 7 against the *updated* critic, a temperature step on
    eq. 18 with the *pre-update* actor's samples, then the Polyak target update with the
    updated critic.

    Args:
      state: Learner state.
      batch: Batch of transitions, leading axis ``[B]``.
      key: PRNG key.

    Returns:
      ``(new_state, metrics)``, metrics averaged over the batch.
    """
    config = state.config
    networks = make_networks(state.action_size, config)
    critic_loss, actor_loss, alpha_loss = batch_losses(networks, config)
    actor_opt, critic_opt, alpha_opt = _optimizers(config)
    k_critic, k_actor, k_alpha = jax.random.split(key, 3)

    (_, c_metrics), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(
        state.critic_params, state.target_critic_params, state.actor_params, state.log_alpha, batch, k_critic
    )
    c_updates, critic_opt_state = critic_opt.update(c_grads, state.critic_opt_state, state.critic_params)
    critic_params = optax.apply_updates(state.critic_params, c_updates)

    (_, al_metrics), al_grad = jax.value_and_grad(alpha_loss, has_aux=True)(
        state.log_alpha, state.actor_params, batch, k_alpha
    )
    al_updates, alpha_opt_state = alpha_opt.update(al_grad, state.alpha_opt_state, state.log_alpha)
    log_alpha = optax.apply_updates(state.log_alpha, al_updates)

    (_, a_metrics), a_grads = jax.value_and_grad(actor_loss, has_aux=True)(
        state.actor_params, critic_params, state.log_alpha, state.anchor_params, batch, k_actor
    )
    a_updates, actor_opt_state = actor_opt.update(a_grads, state.actor_opt_state, state.actor_params)
    if config.actor_lr_final < 1.0:
        a_updates = jax.tree.map(lambda u: u * actor_lr_scale(config, state.step), a_updates)
    actor_params = optax.apply_updates(state.actor_params, a_updates)
    if config.actor_delay > 0:
        # The critics learn alone for the first ``actor_delay`` steps (actor, temperature and
        # their optimiser states held).
        live = state.step >= config.actor_delay
        keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(live, n, o), new, old)  # noqa: E731
        actor_params, actor_opt_state = keep(actor_params, state.actor_params), keep(actor_opt_state,
                                                                                    state.actor_opt_state)
        log_alpha, alpha_opt_state = keep(log_alpha, state.log_alpha), keep(alpha_opt_state, state.alpha_opt_state)

    new_state = state.replace(
        actor_params=actor_params,
        actor_opt_state=actor_opt_state,
        critic_params=critic_params,
        critic_opt_state=critic_opt_state,
        target_critic_params=polyak(critic_params, state.target_critic_params, config.tau),
        log_alpha=log_alpha,
        alpha_opt_state=alpha_opt_state,
        step=state.step + 1,
    )
    return new_state, {**c_metrics, **a_metrics, **al_metrics}
