"""A tiny JAX continuous-control task for the SAC tests: a 2-D point mass and a fully jitted
training loop (one jitted call per epoch). Test code only: the package's learner is
:mod:`hybrid_assembly.learning.sac`, acting through :class:`hybrid_assembly.learning.policy.Policy`."""

from collections.abc import Callable
from functools import partial

import jax
import jax.numpy as jnp
from flax import struct

from hybrid_assembly.learning import replay
from hybrid_assembly.learning.policy import Normalizer, Policy
from hybrid_assembly.learning.replay import Transition
from hybrid_assembly.learning.sac import SACConfig, SACState, init, update


@struct.dataclass
class PointMassState:
    """State of a batch of 2-D point-mass environments."""

    pos: jax.Array
    """Positions ``[N, 2]``."""
    vel: jax.Array
    """Velocities ``[N, 2]``."""
    goal: jax.Array
    """Goals ``[N, 2]``."""


POINT_MASS_OBS = 4
"""Observation size of the point mass: ``(goal - pos, vel)``."""
POINT_MASS_ACT = 2
"""Action size of the point mass: force in ``[-1, 1]^2``."""
POINT_MASS_STEPS = 50
"""Episode length of the point mass."""


def point_mass_obs(s: PointMassState) -> jax.Array:
    """Observation ``concat(goal - pos, vel)``, ``[N, 4]``."""
    return jnp.concatenate([s.goal - s.pos, s.vel], axis=-1)


def point_mass_reset(key: jax.Array, num_envs: int) -> PointMassState:
    """Start and goal uniform in ``[-1, 1]^2``, at rest."""
    k_pos, k_goal = jax.random.split(key)
    return PointMassState(
        pos=jax.random.uniform(k_pos, (num_envs, 2), minval=-1.0, maxval=1.0),
        vel=jnp.zeros((num_envs, 2)),
        goal=jax.random.uniform(k_goal, (num_envs, 2), minval=-1.0, maxval=1.0),
    )


def point_mass_step(s: PointMassState, action: jax.Array) -> tuple[PointMassState, jax.Array]:
    """Damped double integrator: ``v' = 0.9 v + 0.2 clip(a)``, ``p' = clip(p + 0.1 v', -2, 2)``.

    Returns:
      ``(next_state, reward)`` with reward ``-||p' - goal||``, ``[N]``.
    """
    vel = 0.9 * s.vel + 0.2 * jnp.clip(action, -1.0, 1.0)
    pos = jnp.clip(s.pos + 0.1 * vel, -2.0, 2.0)
    nxt = s.replace(pos=pos, vel=vel)
    return nxt, -jnp.linalg.norm(pos - s.goal, axis=-1)


def _rollout(policy: Callable, key: jax.Array, num_envs: int):
    """One episode of ``num_envs`` point masses in lockstep; returns (transitions [T, N], returns [N])."""
    k_reset, k_act = jax.random.split(key)
    s0 = point_mass_reset(k_reset, num_envs)

    def step(s, k):
        obs = point_mass_obs(s)
        action = policy(obs, k)
        nxt, reward = point_mass_step(s, action)
        # Episodes end on a time limit, not a terminal: discount stays 1.
        t = Transition(obs, action, reward, jnp.ones_like(reward), point_mass_obs(nxt))
        return nxt, t

    _, traj = jax.lax.scan(step, s0, jax.random.split(k_act, POINT_MASS_STEPS))
    return traj, jnp.sum(traj.reward, axis=0)


@partial(jax.jit, static_argnames=("policy", "num_envs"))
def evaluate_point_mass(policy: Callable, key: jax.Array, num_envs: int = 64) -> jax.Array:
    """Mean undiscounted episode return of ``policy(obs [N, 4], key) -> action [N, 2]``."""
    return jnp.mean(_rollout(policy, key, num_envs)[1])


def random_policy(obs: jax.Array, key: jax.Array) -> jax.Array:
    """Uniform random actions in ``[-1, 1]^2``."""
    return jax.random.uniform(key, obs.shape[:-1] + (POINT_MASS_ACT,), minval=-1.0, maxval=1.0)


def _policy(state: SACState, config: SACConfig) -> Policy:
    return Policy(actor_params=state.actor_params, norm=Normalizer.identity(POINT_MASS_OBS), hidden=config.hidden,
                  action_size=POINT_MASS_ACT, normalize=False)


def train_point_mass(
    seed: int = 0,
    num_envs: int = 16,
    num_epochs: int = 30,
    updates_per_epoch: int = 100,
    warmup_epochs: int = 1,
    config: SACConfig = SACConfig(hidden=(64, 64)),  # noqa: B008  (frozen dataclass)
    capacity: int = 100_000,
    eval_envs: int = 64,
) -> tuple[float, SACState]:
    """Trains SAC on the point mass; returns the deterministic policy's evaluation return.

    Each epoch is one jitted call: an episode of ``num_envs`` envs in lockstep (uniform
    random actions during the first ``warmup_epochs``), inserted into the replay buffer,
    then ``updates_per_epoch`` :func:`update` steps under ``lax.scan``.

    Args:
      seed: PRNG seed.
      num_envs: Parallel environments.
      num_epochs: Number of epochs.
      updates_per_epoch: Gradient steps per epoch.
      warmup_epochs: Leading epochs collected with the random policy.
      config: SAC hyperparameters.
      capacity: Replay capacity.
      eval_envs: Episodes in the final evaluation.

    Returns:
      ``(mean evaluation return, final SACState)``.
    """
    key = jax.random.PRNGKey(seed)
    key, k_init = jax.random.split(key)
    state = init(k_init, POINT_MASS_OBS, POINT_MASS_ACT, config)
    example = Transition(
        jnp.zeros(POINT_MASS_OBS), jnp.zeros(POINT_MASS_ACT), jnp.zeros(()), jnp.zeros(()), jnp.zeros(POINT_MASS_OBS)
    )
    buffer = replay.init(capacity, example)

    @jax.jit
    def epoch(state, buffer, key, explore_randomly):
        k_roll, k_upd = jax.random.split(key)

        def policy(obs, k):
            a = _policy(state, config).act(obs, k, deterministic=False)
            return jnp.where(explore_randomly, random_policy(obs, k), a)

        traj, returns = _rollout(policy, k_roll, num_envs)
        buffer = replay.insert(buffer, jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), traj))

        def one_update(state, k):
            k_sample, k_step = jax.random.split(k)
            batch = replay.sample(buffer, k_sample, config.batch_size)
            return update(state, batch, k_step)

        state, metrics = jax.lax.scan(one_update, state, jax.random.split(k_upd, updates_per_epoch))
        return state, buffer, jnp.mean(returns), jax.tree_util.tree_map(jnp.mean, metrics)

    for i in range(num_epochs):
        key, k = jax.random.split(key)
        state, buffer, _, _ = epoch(state, buffer, k, jnp.asarray(i < warmup_epochs))

    key, k_eval = jax.random.split(key)
    pol = _policy(state, config)
    eval_return = evaluate_point_mass(lambda o, k: pol.act(o), k_eval, eval_envs)
    return float(eval_return), state
