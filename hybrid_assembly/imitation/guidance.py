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

``subgoal_clip`` (off by default, on for HDMI: ``TrainConfig.subgoal_clip``) clips every target,
per axis, to the box between the measured pose and the goal: the target never lies past the
goal and never behind the pose (:func:`clip_to_goal`). A departure from the paper, whose skill
sets sub-goals unclipped: near the seat HGCIL's skill extrapolates past it (on HDMI up to 39 mm
below the port's floor), and the position-controlled axes follow into the walls
(``docs/tasks.md``, "HDMI: the problem questioned").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_base

from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.imitation import skill
from hybrid_assembly.robot import action_spaces


def _goal(fw, policy, reference, n, lead, step, p, current, p_h):
    return p_h


def _recorded(fw, policy, reference, n, lead, step, p, current, p_h):
    return reference[jnp.minimum(step + 1, reference.shape[0] - 1)]


def _subgoal(fw, policy, reference, n, lead, step, p, current, p_h):
    return jnp.where(step % n == 0, policy(p, p_h), current)


def _led_next_pose(fw, policy, reference, n, lead, step, p, current, p_h):
    return p + lead * (policy(p, p_h) - p)


@dataclasses.dataclass(frozen=True)
class Framework:
    """One trajectory framework: what it needs and its target rule."""

    name: str
    skill_method: str | None
    """The skill-policy method it needs (None: no skill)."""
    needs_reference: bool
    """It follows a recorded trajectory."""
    led: bool
    """Its next-pose targets are led against the controller's lag (:func:`lead_factor`)."""
    rule: Callable
    """``rule(framework, policy, reference, n, lead, step, p, current, p_h) -> p_l``."""


TABLE: dict[str, Framework] = {f.name: f for f in (
    Framework("hgcil", "hgcil", False, False, _subgoal),
    Framework("gcbc", "gcbc", False, True, _led_next_pose),
    Framework("bc", "bc", False, True, _led_next_pose),
    Framework("recorded", None, True, False, _recorded),
    Framework("vanilla", None, False, False, _goal),
)}
"""The frameworks of the module table, by name: the one place that says what each needs."""

FRAMEWORKS = tuple(TABLE)
"""Names accepted by :class:`GuidedEnv` (and ``--framework``)."""

SKILL_METHOD = {n: f.skill_method for n, f in TABLE.items() if f.skill_method is not None}
"""The skill-policy method each framework needs (the others need none)."""


def check_framework(name: str) -> str:
    if name not in FRAMEWORKS:
        raise ValueError(f"unknown framework {name!r}; choose one of {FRAMEWORKS}")
    return name


class GuidedEnv(brax_base.Wrapper):
    """The L-insertion env with its target ``p_l`` driven by a trajectory framework (a Brax
    ``Wrapper``: everything but ``reset``/``step`` is the wrapped env's).

    The framework's rule is handed to the env's ``reset``/``step`` as its ``retarget``, so the
    target is set from the new state before the observation is built.

    Args:
      env: The L-insertion env (its ``p_h`` is the task-frame origin).
      framework: One of :data:`FRAMEWORKS`.
      policy: The trained skill policy for hgcil, gcbc and bc (method must match).
      reference: ``[T, 6]`` recorded poses at the policy rate, for ``recorded``.
      subgoal_every: ``n``, steps between HGCIL sub-goals.
      lead_pd: PD exponent whose controller lag the next-pose targets of gcbc/bc are led against
        (:func:`lead_factor`).
      lead: The lead factor itself (overrides ``lead_pd``; bundles store it).
      subgoal_clip: Clip every target to the box between the pose and the goal (:func:`clip_to_goal`).
    """

    def __init__(self, env: env_lib.InsertionEnv, framework: str = "hgcil", policy: skill.SkillPolicy | None = None,
                 reference: np.ndarray | None = None, subgoal_every: int = 50, lead_pd: float = 1.0,
                 lead: float | None = None, subgoal_clip: bool = False):
        check_framework(framework)
        need = SKILL_METHOD.get(framework)
        if need is not None:
            if policy is None:
                raise ValueError(f"framework {framework!r} needs a trained {need} skill policy")
            if policy.config.method != need:
                raise ValueError(f"framework {framework!r} needs a {need} skill policy, got {policy.config.method}")
        if TABLE[framework].needs_reference:
            if reference is None or np.ndim(reference) != 2 or np.shape(reference)[1] != 6 or len(reference) < 2:
                raise ValueError("framework 'recorded' needs a [T >= 2, 6] reference trajectory")
        if subgoal_every < 1:
            raise ValueError(f"subgoal_every must be >= 1, got {subgoal_every}")
        super().__init__(env)
        self._framework = framework
        self._policy = policy
        self._reference = None if reference is None else jnp.asarray(reference, jnp.float32)
        self._n = int(subgoal_every)
        if lead is None:
            lead = float(lead_factor(env, 1.0, lead_pd)) if TABLE[framework].led else 1.0
        self._lead = float(lead)
        self._clip = bool(subgoal_clip)

    def around(self, env: env_lib.InsertionEnv) -> GuidedEnv:
        """The same trajectory level (framework, skill, reference, n, lead, clip) around another env."""
        return GuidedEnv(env, self._framework, policy=self._policy, reference=self._reference, subgoal_every=self._n,
                         lead=self._lead, subgoal_clip=self._clip)

    @property
    def framework(self) -> str:
        return self._framework

    @property
    def lead(self) -> float:
        return self._lead

    @property
    def subgoal_clip(self) -> bool:
        return self._clip

    def retarget(self, ps: env_lib.InsertionState, p: jax.Array) -> jax.Array:
        """The target ``p_l`` the framework sets for one env's state at measured pose ``p``."""
        return next_target(self._framework, self._policy, self._reference, self._n, self._lead, ps.step, p, ps.target,
                           clip=self._clip)

    def target(self, state: brax_base.State) -> jax.Array:
        """The target the framework sets for this (unbatched) Brax state."""
        return self.retarget(state.pipeline_state, env_lib.measure_state(self.unwrapped, state).p)

    def reset(self, rng: jax.Array) -> brax_base.State:
        return self.env.reset(rng, retarget=self.retarget)

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        return self.env.step(state, action, retarget=self.retarget)


def next_target(framework: str, policy, reference, subgoal_every: int, lead: float, step, p, current, p_h=None,
                clip: bool = False):
    """The framework's target ``p_l`` after ``step`` policy steps at measured pose ``p``
    (``current``: the target held so far), with ``clip`` held inside the box between ``p`` and
    the goal (:func:`clip_to_goal`). Training (:class:`GuidedEnv`) and the CPU deployment
    wrapper both call this."""
    p_h = jnp.zeros(6) if p_h is None else p_h
    t = TABLE[check_framework(framework)].rule(framework, policy, reference, subgoal_every, lead, step, p, current, p_h)
    return clip_to_goal(t, p, p_h) if clip else t


def clip_to_goal(target, p, p_h):
    """``target`` clipped, per axis, to the box between the pose ``p`` and the goal ``p_h``
    (shapes ``[..., 6]``): never past the goal, never behind the pose. Applied to the held
    target at every step, the box shrinks as the part advances, so an axis the force term has
    pushed past its target takes the pose as its target instead of being pulled back."""
    return jnp.clip(target, jnp.minimum(p, p_h), jnp.maximum(p, p_h))


def lead_factor(env: env_lib.InsertionEnv, s: float = 1.0, pd: float = 1.0) -> float:
    """``1 / (1 - exp(-rate dt))``: how far to lead a next-pose target so that the nominal
    controller (selection ``s``, PD exponent ``pd``), a first-order lag of rate
    ``K_p / (1 + K_d)``, closes the move within about one policy step (see :mod:`hybrid_assembly.imitation.hierarchy`)."""
    action = action_spaces.nominal_action(env.action_space, s=s, pd=pd)
    gains = action_spaces.action_to_gains(env.action_space, env.config.gains, action)
    rate = float(np.min(np.asarray(gains.kp_pos / (1.0 + gains.kd_pos))))
    return 1.0 / (1.0 - np.exp(-rate * env.dt))
