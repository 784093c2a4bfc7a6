"""Hierarchical execution: the skill level sets targets, the env's controller tracks them.

Per policy step (20 Hz), for a batch of envs in lockstep (``vmap``):

* HGCIL: every ``n`` steps (default 50, 10 % of an episode) ``p_l = pi_s(p, p_h)``, held for
  the phase (paper Fig. 2);
* GCBC-relabeling and BC: the policy's next pose ``p'`` sets the target every step. The
  nominal controller is a first-order lag of rate ``K_p / (1 + K_d)`` (2.9 /s at the stiffest
  PD), which would close only 14 % of a one-step move per step; so the target is led,
  ``p + (p' - p) / (1 - exp(-rate dt))``, and the part moves to ``p'`` within about a step
  (the motion level "transitioning from p to p_l" of Sec. IV-A);
* the controller tracks the target with fixed nominal gains (no RL yet).

A trial is scored with the paper's ``C = 1 - 20 e_pos - 3 e_rot`` (final position error in
metres and rotation error in radians to ``p_h``) and ends when ``C > 0.9`` or after
``max_steps`` steps (Sec. V-C). The state is frozen once a trial ends.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.imitation import demos_io, guidance, skill
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import rollout


def score(p: jnp.ndarray, p_h: jnp.ndarray, lam_pos: float = 20.0, lam_rot: float = 3.0) -> jnp.ndarray:
    """Trajectory score ``C = 1 - lam_pos e_pos - lam_rot e_rot``."""
    e = p - p_h
    ang = jnp.arctan2(jnp.sin(e[..., 3:]), jnp.cos(e[..., 3:]))
    return 1.0 - lam_pos * jnp.linalg.norm(e[..., :3], axis=-1) - lam_rot * jnp.linalg.norm(ang, axis=-1)


@dataclasses.dataclass(frozen=True)
class ExecConfig:
    """How the skill level drives the env."""

    max_steps: int = 500
    """Policy steps per trial."""
    subgoal_every: int = 50
    """n: steps between HGCIL sub-goals."""
    score_threshold: float = 0.9
    """A trial ends once C exceeds this."""
    s: float = 1.0
    """Selection value of the nominal controller (1: position control)."""
    pd: float = 1.0
    """PD gain exponent of the nominal controller."""
    lead: bool = True
    """Lead the next-pose targets of GCBC/BC to undo the controller's lag (see module doc)."""


def make_skill_rollout(env: env_lib.InsertionEnv, cfg: ExecConfig = ExecConfig()):
    """Jitted ``rollout(policy, keys, p_h) -> log`` for a batch of trials (one key each).

    ``log`` has per-step arrays ``[B, max_steps, ...]``: ``pose`` (true pose of L), ``target``,
    ``score``, ``done``, ``success`` and ``force_violation``.
    """
    action = action_spaces.nominal_action(env.action_space, s=cfg.s, pd=cfg.pd)
    lead = guidance.lead_factor(env, cfg.s, cfg.pd) if cfg.lead else 1.0

    def one(policy: skill.SkillPolicy, key, p_h):
        state = env.reset(key)
        p0 = env_lib.measure_state(env, state).p
        method = policy.config.method

        def step(state, i):
            p = env_lib.measure_state(env, state).p
            # The trajectory level's own rule (the one GuidedEnv and deployment use).
            target = guidance.next_target(method, policy, None, cfg.subgoal_every, lead, i, p, state.pipeline_state.target,
                                          p_h)
            return env.step(env_lib.set_target(state, target), action)

        def trial_score(s):
            return score(env.true_pose(s.pipeline_state.data), p_h)

        def record(nxt, ended, i):
            return {"pose": env.true_pose(nxt.pipeline_state.data), "target": nxt.pipeline_state.target,
                    "score": trial_score(nxt), "done": ended, "success": nxt.metrics["success"],
                    "force_violation": nxt.metrics["force_violation"]}

        _, log = rollout.rollout(step, state.replace(pipeline_state=state.pipeline_state.replace(target=p0)),
                                 cfg.max_steps, done_fn=lambda s: (trial_score(s) > cfg.score_threshold) | (s.done > 0),
                                 record=record)
        log["start"] = p0
        return log

    return jax.jit(jax.vmap(one, in_axes=(None, 0, None)))


@dataclasses.dataclass(frozen=True)
class TrialStats:
    """Per-trial results (numpy, leading axis = trial)."""

    final_score: np.ndarray
    reached: np.ndarray  # C > threshold at some step
    steps: np.ndarray  # steps until the trial ended
    path_length: np.ndarray  # metres travelled by L's origin
    deviation: np.ndarray  # mean distance of the path to the nearest demo sample [m]
    poses: np.ndarray  # [B, T, 6]
    starts: np.ndarray  # [B, 6]


def trial_stats(log: dict, demo_poses: list[np.ndarray], threshold: float = 0.9) -> TrialStats:
    """Summarise a batch of trials against the demonstrations (positions x, y, z)."""
    log = jax.tree.map(np.asarray, log)
    poses, scores, done = log["pose"], log["score"], log["done"]
    n, t = scores.shape
    end = np.where(done.any(1), done.argmax(1), t - 1)
    final = scores[np.arange(n), end]
    demo_pts = np.concatenate([d[:, :3] for d in demo_poses])
    path_len, dev = np.zeros(n), np.zeros(n)
    for b in range(n):
        path = np.concatenate([log["start"][b][None, :3], poses[b, : end[b] + 1, :3]])
        path_len[b] = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
        d = np.linalg.norm(path[:, None, :] - demo_pts[None, :, :], axis=-1).min(1)
        dev[b] = d.mean()
    return TrialStats(final_score=final, reached=(scores > threshold).any(1), steps=end + 1, path_length=path_len,
                      deviation=dev, poses=poses, starts=log["start"])


def trial_env(task: str, start_pose, collisions: bool, max_steps: int = 500) -> env_lib.InsertionEnv:
    """The env skill trials run in (``skill eval``, Result 3): the task's env with its start
    distribution centred on ``start_pose`` (e.g. a training demonstration's first pose),
    part-fixture contacts on or off, no F/T noise, and an episode one step longer than a trial."""
    from hybrid_assembly import envs

    return envs.load(task, config_overrides={
        "start_pose": tuple(float(v) for v in start_pose), "collisions": collisions, "ft_noise_std": (0.0, 0.0),
        "episode_length": max_steps + 1})


def evaluate(policy: skill.SkillPolicy, env: env_lib.InsertionEnv, demos: Sequence[demos_io.Demo], trials: int,
             seed: int = 0, cfg: ExecConfig = ExecConfig()) -> TrialStats:
    """``trials`` hierarchical trials of ``policy`` in ``env`` toward ``p_h = 0`` (start poses
    from the keys of ``seed + 1``), scored against ``demos`` resampled at the env's step."""
    log = make_skill_rollout(env, cfg)(policy, jax.random.split(jax.random.PRNGKey(seed + 1), trials),
                                       np.zeros(6, np.float32))
    return trial_stats(log, [demos_io.resample(d, env.dt).pose for d in demos])


def write_eval(out: pathlib.Path, stats: TrialStats, env: env_lib.InsertionEnv, command: dict) -> None:
    """``out/eval.csv`` and ``out/eval.png`` (:func:`hybrid_assembly.imitation.skill.write_eval`)
    and ``out/eval_config.json`` (the env's config and ``command``)."""
    from hybrid_assembly.sim import envtools

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    skill.write_eval(out, stats, env.dt)
    envtools.write_config(out / "eval_config.json", env.config, command=command)


def subgoal_chain(policy: skill.SkillPolicy, p0, phases: int = 10, p_h=None) -> np.ndarray:
    """HGCIL's sub-goal chain under perfect tracking: ``[p0, pi_s(p0), pi_s(pi_s(p0)), ...]``
    (``phases + 1`` poses, [phases + 1, 6]); each phase reaches its sub-goal before the next one
    is set, so the part moves along the straight segments between consecutive entries."""
    p_h = jnp.zeros(6) if p_h is None else jnp.asarray(p_h, jnp.float32)
    step = jax.jit(lambda p: policy(p, p_h))
    chain = [np.asarray(p0, np.float32)]
    for _ in range(phases):
        chain.append(np.asarray(step(jnp.asarray(chain[-1], jnp.float32))))
    return np.stack(chain)


def chain_clearance(env: env_lib.InsertionEnv, chain: np.ndarray, samples_per_move: int = 25) -> np.ndarray:
    """Smallest part-fixture signed distance [m] along each straight move of ``chain`` (one per
    move; ``inf`` where nothing is within contact range), placed by exact IK on the compiled
    model (:func:`hybrid_assembly.sim.scripted.kinematic_min_distance`)."""
    from hybrid_assembly.sim import scripted

    return np.array([scripted.kinematic_min_distance(env, chain[i:i + 2], samples_per_move)
                     for i in range(len(chain) - 1)])
