"""Trajectory guidance for force learning: who sets the tracking target ``p_l`` (Sec. IV-C).

Combined learning (CL) puts a trajectory level above the SAC agent: the trajectory level
moves ``p_l``, SAC observes the env's observation (pose error to ``p_l``, wrench, twist, last
action) and outputs the extra twist ``a_p`` and the controller parameters ``a_cp`` of the
chosen action space. The frameworks of the paper's Results 1 and 2, one flag:

=============  =================================================================================
framework      target ``p_l`` at each policy step
=============  =================================================================================
hgcil          ``pi_s(p, p_h)`` every ``n`` steps (default 50), held in between (ours, Fig. 2)
gcbc           the GCBC-relabeling policy's next pose, led against the controller lag, every step
bc             the BC policy's next pose, led likewise, every step
recorded       a recorded demonstration, time-indexed: ``tau[min(t + 1, T - 1)]`` at step ``t``
vanilla        the goal ``p_h`` itself (vanilla RL: no trajectory learning)
=============  =================================================================================

:class:`GuidedEnv` is a Brax ``Env`` wrapping the L-insertion env, so our SAC and Brax's own
trainer train on exactly the same task, and the deployment wrapper runs the same functions.
The phase counter is the env's own step counter (``pipeline_state.step``), which Brax's
``AutoResetWrapper`` restores with the rest of the state.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_base

from hybrid_assembly import hierarchy, skill
from hybrid_assembly.envs.l_insertion import env as env_lib

FRAMEWORKS = ("hgcil", "gcbc", "bc", "recorded", "vanilla")
"""Names accepted by :class:`GuidedEnv` (and ``--framework``)."""

SKILL_METHOD = {"hgcil": "hgcil", "gcbc": "gcbc", "bc": "bc"}
"""The skill-policy method each framework needs (the others need none)."""


def check_framework(name: str) -> str:
    if name not in FRAMEWORKS:
        raise ValueError(f"unknown framework {name!r}; choose one of {FRAMEWORKS}")
    return name


class GuidedEnv(brax_base.Env):
    """The L-insertion env with its target ``p_l`` driven by a trajectory framework.

    Args:
      env: The L-insertion env (its ``p_h`` is the task-frame origin).
      framework: One of :data:`FRAMEWORKS`.
      policy: The trained skill policy for hgcil, gcbc and bc (method must match).
      reference: ``[T, 6]`` recorded poses at the policy rate, for ``recorded``.
      subgoal_every: ``n``, steps between HGCIL sub-goals.
      lead_pd: PD exponent whose controller lag the next-pose targets of gcbc/bc are led against
        (:func:`hybrid_assembly.hierarchy.lead_factor`).
      lead: The lead factor itself (overrides ``lead_pd``; bundles store it).
    """

    def __init__(self, env: env_lib.LInsertion, framework: str = "hgcil", policy: skill.SkillPolicy | None = None,
                 reference: np.ndarray | None = None, subgoal_every: int = 50, lead_pd: float = 1.0,
                 lead: float | None = None):
        check_framework(framework)
        need = SKILL_METHOD.get(framework)
        if need is not None:
            if policy is None:
                raise ValueError(f"framework {framework!r} needs a trained {need} skill policy")
            if policy.config.method != need:
                raise ValueError(f"framework {framework!r} needs a {need} skill policy, got {policy.config.method}")
        if framework == "recorded":
            if reference is None or np.ndim(reference) != 2 or np.shape(reference)[1] != 6 or len(reference) < 2:
                raise ValueError("framework 'recorded' needs a [T >= 2, 6] reference trajectory")
        if subgoal_every < 1:
            raise ValueError(f"subgoal_every must be >= 1, got {subgoal_every}")
        self._env = env
        self._framework = framework
        self._policy = policy
        self._reference = None if reference is None else jnp.asarray(reference, jnp.float32)
        self._n = int(subgoal_every)
        if lead is None:
            lead = float(hierarchy.lead_factor(env, 1.0, lead_pd)) if framework in ("gcbc", "bc") else 1.0
        self._lead = float(lead)
        self._p_h = jnp.zeros(6)

    # Brax Env API ---------------------------------------------------------------
    @property
    def unwrapped(self) -> env_lib.LInsertion:
        return self._env

    @property
    def framework(self) -> str:
        return self._framework

    @property
    def observation_size(self) -> int:
        return self._env.observation_size

    @property
    def action_size(self) -> int:
        return self._env.action_size

    @property
    def backend(self) -> str:
        return self._env.backend

    @property
    def dt(self):
        return self._env.dt

    @property
    def sys(self):
        return self._env.sys

    @property
    def lead(self) -> float:
        return self._lead

    def target(self, state: brax_base.State) -> jax.Array:
        """The target ``p_l`` the framework sets for this (unbatched) state."""
        ps = state.pipeline_state
        p = env_lib.measure_state(self._env, state).p
        return next_target(self._framework, self._policy, self._reference, self._n, self._lead, ps.step, p, ps.target)


    def reset(self, rng: jax.Array) -> brax_base.State:
        state = self._env.reset(rng)
        return self._env.retarget(state, self.target(state))

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        nxt = self._env.step(state, action)
        return self._env.retarget(nxt, self.target(nxt))


def next_target(framework: str, policy, reference, subgoal_every: int, lead: float, step, p, current, p_h=None):
    """The framework's target ``p_l`` after ``step`` policy steps at measured pose ``p``
    (``current``: the target held so far). Training (:class:`GuidedEnv`) and the CPU
    deployment wrapper both call this."""
    p_h = jnp.zeros(6) if p_h is None else p_h
    if framework == "vanilla":
        return p_h
    if framework == "recorded":
        return reference[jnp.minimum(step + 1, reference.shape[0] - 1)]
    new = policy(p, p_h)
    if framework == "hgcil":
        return jnp.where(step % subgoal_every == 0, new, current)
    return p + lead * (new - p)
