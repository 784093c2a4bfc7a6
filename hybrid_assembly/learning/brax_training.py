"""Brax's training wrappers, fixed for our envs: pass ``wrap_env_fn=brax_training.wrap`` to
Brax's ``sac.train`` or ``ppo.train``.

>>> from brax.training.agents.sac import train as sac
>>> from hybrid_assembly.learning import brax_training
>>> sac.train(environment=envs.load("l_insertion"), wrap_env_fn=brax_training.wrap, ...)

Two things differ from ``brax.envs.wrappers.training.wrap``:

* **Timeouts are truncations.** The env ends an episode at its own ``episode_length`` (its
  ``done`` covers success, the fail-safe and the time limit alike), so Brax's EpisodeWrapper
  would report ``truncation = 0`` for a timeout and Brax's SAC would treat it as a terminal
  state. Here ``truncation`` is 1 for every episode end that is not terminal (the env's one
  rule: not seated, not stopped by the force fail-safe or the sensor checks, not a NaN state).
* **Every reset is fresh.** Brax's AutoResetWrapper restores the first state of each env slot,
  so a slot replays the same start pose and sensor-noise key forever. Here a done slot is reset
  with a new key (split from the slot's own key chain): a new start pose from the paper's
  distribution and new noise. The reset only runs on steps where some slot is done.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers import training as brax_wrappers

from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.sim import rollout


class TruncationWrapper(Wrapper):
    """``info['truncation']``: the episode ended for any reason but a terminal one (the env's
    own rule, :func:`hybrid_assembly.envs.insertion.terminal_rule`)."""

    def step(self, state: State, action: jax.Array) -> State:
        state = self.env.step(state, action)
        terminal = env_lib.InsertionEnv.terminal(state)
        state.info["truncation"] = jnp.where((state.done > 0) & ~terminal, 1.0, 0.0).astype(state.done.dtype)
        return state


class FreshAutoResetWrapper(Wrapper):
    """Resets done slots with a new key (new start, new noise) instead of their first state."""

    def reset(self, rng: jax.Array) -> State:
        keys = jax.vmap(jax.random.split)(rng)  # (N, 2, key): chain, reset
        state = self.env.reset(keys[:, 1])
        state.info["reset_key"] = keys[:, 0]
        return state

    def step(self, state: State, action: jax.Array) -> State:
        if "steps" in state.info:
            state.info.update(steps=jnp.where(state.done > 0, jnp.zeros_like(state.info["steps"]), state.info["steps"]))
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        done = state.done > 0
        split = jax.vmap(jax.random.split)(state.info["reset_key"])
        chain, fresh_keys = split[:, 0], split[:, 1]

        def reset_done(s: State) -> State:
            fresh = self.env.reset(fresh_keys)
            return s.replace(pipeline_state=rollout.where_done(done, fresh.pipeline_state, s.pipeline_state),
                             obs=rollout.where_done(done, fresh.obs, s.obs))

        state = jax.lax.cond(jnp.any(done), reset_done, lambda s: s, state)
        state.info["reset_key"] = jnp.where(done[:, None], chain, state.info["reset_key"])
        return state


def wrap(env: Env, episode_length: int = 1000, action_repeat: int = 1,
         randomization_fn: Callable | None = None) -> Wrapper:
    """Brax's training wrapper stack (vmap or domain randomisation, episode, auto-reset) with
    timeouts as truncations and fresh resets; the signature of ``brax.envs.training.wrap``."""
    if randomization_fn is None:
        env = brax_wrappers.VmapWrapper(env)
    else:
        env = brax_wrappers.DomainRandomizationVmapWrapper(env, randomization_fn)
    env = brax_wrappers.EpisodeWrapper(env, episode_length, action_repeat)
    env = TruncationWrapper(env)
    return FreshAutoResetWrapper(env)
