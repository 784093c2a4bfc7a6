"""Combined learning (paper Sec. IV-C): a trajectory framework sets ``p_l``, SAC learns the rest.

One program trains ``num_seeds`` independent agents (``vmap``), each acting in ``num_envs``
envs in lockstep; the env batch is sharded over all local devices (``jax.sharding``, one
mesh axis ``"envs"``), learner state and replay buffer are replicated.

One *training step*, per seed: the actor acts in all N envs (uniform random actions before
``learning_starts`` env steps), the N transitions go into the on-device replay ring, finished
envs restart from a pool of fresh resets drawn at the start of the epoch, and
``updates_per_step`` SAC gradient steps run in a ``lax.scan``. One *epoch* is
``steps_per_epoch`` training steps in a ``lax.scan``: one jitted, donated call. The Python
loop outside only evaluates (deterministic policy, fixed start poses drawn from the paper's
distribution), logs (a progress line, CSV, TensorBoard) and checkpoints (orbax).

Transitions store raw observations; the policy (:class:`hybrid_assembly.learning.policy.Policy`: the
running observation normaliser of ``normalize_obs`` + the actor, :func:`policy_of`) acts, and its
normaliser is applied to sampled batches, with the current statistics.
Terminal transitions (seated, force fail-safe, a stop of the sensor checks, non-finite state:
:func:`hybrid_assembly.envs.insertion.terminal_rule`) have ``discount = 0``; the 500-step cut
is a truncation (``discount = 1``), read from the env's ``state.info['truncation']``.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from hybrid_assembly import envs, paths
from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.envs import uncertainty
from hybrid_assembly.imitation import demos_io, guidance, skill
from hybrid_assembly.learning import replay, sac
from hybrid_assembly.learning.policy import Policy, RunningStats
from hybrid_assembly.learning.replay import Transition
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import rollout

_LOOP = {"loop": True}
"""Field metadata: a setting of the Python loop or of where inputs come from, not of the
compiled training program (runs that differ only in such fields share one compile)."""


TRAIN_MAX_CONTACT_POINTS = 8
"""``scene.max_contact_points`` of the env training runs and evaluates on: MJX keeps at most 8
contacts per colliding geom pair. As accurate as all contacts on the accuracy check (HGCIL with
the base gains on 32 starts: the same success, time, force and return to the second digit,
docs/results.md) and faster: 2.5-3x on a GPU, and on 2 CPU cores the two training programs
compile in about 120 s instead of 195 s and the evaluation runs about 1.5x as fast. The
initial policy (the base gains) on the quickstart's 64 held-out robust episodes seats 0.28 with
8 and with all contacts. The policy-free baselines (``experiment baselines``, built by
:func:`make_config`) measure in this env too; the env's own default, the parity checks and the
CPU deployment wrapper (native MuJoCo) keep every contact."""


def training_env(task: str = "l_insertion", uncertainty: str = "robust") -> env_lib.InsertionConfig:
    """Task ``task``'s env config on its ``uncertainty`` distribution, as training uses it
    (:data:`TRAIN_MAX_CONTACT_POINTS`)."""
    cfg = envs.default_config(task, uncertainty)
    return dataclasses.replace(cfg, scene=dataclasses.replace(cfg.scene, max_contact_points=TRAIN_MAX_CONTACT_POINTS))


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a combined-learning run (written as ``config.json``)."""

    env: env_lib.InsertionConfig = training_env("l_insertion", "robust")
    """The task (action space: ``env.action_space``) and the distribution of cells it trains
    and evaluates on (``env.uncertainty``; default the L insertion's ``robust`` one:
    :func:`make_config` takes another task's, or ``nominal``), at most 8 contacts per geom pair
    (:data:`TRAIN_MAX_CONTACT_POINTS`)."""
    framework: str = "hgcil"
    """Trajectory framework: hgcil (ours), gcbc, bc, recorded or vanilla (no trajectory learning)."""
    subgoal_every: int = 50
    """n: policy steps between HGCIL sub-goals."""
    subgoal_clip: bool = False
    """Clip the trajectory level's target, per axis, to the box between the measured pose and
    the goal at every step (:func:`hybrid_assembly.imitation.guidance.clip_to_goal`): never past
    the goal, never behind the pose. Off as in the paper; HDMI's skill sets sub-goals past the
    seat that the stiff lateral axes follow into the walls (docs/tasks.md). Bundles store it."""
    skill: skill.SkillConfig = skill.SkillConfig(steps=5_000, eval_every=1_000)
    """Skill-policy training when no ``skill_path`` is given (its method follows the framework)."""
    init_policy: str | None = dataclasses.field(default=None, metadata=_LOOP)
    """A policy bundle whose actor and observation normaliser SAC starts from, instead of the
    actor at action 0 (the paper starts tasks 2 and 3 from the L insertion's learned policy):
    ``hybrid-assembly train --set init_policy=assets/bundles/hgcil_sac_p14``. Its sizes must fit
    (every task has the same observation and action layout); another task's policy is
    accepted only here, as an initialisation. The critics start fresh."""
    anchor_to_start: bool = False
    """The mean regulariser (``sac.actor_mean_reg``) pulls the actor's pre-squash mean toward
    the start policy's (:attr:`init_policy`'s actor, held fixed; without one the fresh actor,
    whose mean is ~0 at ``actor_init_scale=0.01``) instead of toward 0, the base gains. For a
    run started from another task's policy, whose actions are far from 0, or from a constant
    action (``sac.actor_init_action``, which needs this or no regulariser): the regulariser then
    holds the learner near what it started from, not near the base gains."""
    init_obs_weight: float = dataclasses.field(default=10_000.0, metadata=_LOOP)
    """How many observations the initial policy's normaliser counts for in the running
    statistics (so the new task's observations move it gradually)."""
    skill_path: str | None = dataclasses.field(default=None, metadata=_LOOP)
    """A trained skill policy folder (``hybrid-assembly skill train``) instead of training one."""
    demos: str | None = dataclasses.field(default=None, metadata=_LOOP)
    """Demonstration folder (default: the task's shipped set, :func:`demos_folder`)."""
    sac: sac.SACConfig = sac.SACConfig(init_alpha=0.1, actor_init_scale=0.01, critic_layer_norm=True,
                                       actor_mean_reg=2.0)
    """SAC hyperparameters. Ours differ from the SAC paper's defaults (``SACConfig()``) in four
    places, each measured (docs/learning.md): the actor starts at action 0 (the controller's
    base gains, which seat L under HGCIL sub-goals without any learning) with std 1 before the
    tanh, the temperature starts at 0.1 (at 1 the entropy bonus outweighs the reward for the
    first ~10K updates), the critics use LayerNorm (without it Q rose to about 120 on episodes
    that returned -40 and the actor climbed to the action box's edges), and the actor's
    pre-squash mean is held toward the base gains (``actor_mean_reg=2``: without it the mean
    leaves for the box's edges on every dimension within ~1,600 updates of an untrained
    critic; with it, 6 of 6 seeds end at 0.91-0.98 on the robust L distribution at the paper's
    budget, against 3 seeds of which two end below their start)."""
    num_envs: int = 16
    """Envs per seed, in lockstep (sharded over the local devices)."""
    num_seeds: int = 1
    """Independent agents trained in one program (vmap); seed i uses ``seed + i``."""
    seed: int = dataclasses.field(default=0, metadata=_LOOP)
    """First seed."""
    total_steps: int = dataclasses.field(default=12_000, metadata=_LOOP)
    """Env steps per seed (the paper: 100K per model)."""
    steps_per_epoch: int = 25
    """Training steps (each: N env steps + updates) per jitted epoch."""
    updates_per_step: int = 16
    """SAC gradient steps per training step (16 with 16 envs: one per env step, as the paper's SAC)."""
    learning_starts: int = 1_000
    """Env steps per seed before the first gradient step."""
    random_warmup: bool = False
    """Act uniformly at random until ``learning_starts`` (else with the initial policy, whose
    samples already spread over the action box)."""
    exploration_corr: float = 0.0
    """Correlation rho of the behaviour policy's noise from one step to the next in each env
    (an AR(1) process with the standard normal as its marginal: ``eps_t = rho eps_{t-1} +
    sqrt(1 - rho^2) xi_t``): 0 is SAC's independent sample per step; 0.9 holds a push for
    about 10 policy steps (0.5 s), long enough to move a jammed part (colored-noise exploration,
    Eberhard et al. 2023). Only what the envs act with changes; the losses are SAC's."""
    deterministic_envs: int = 0
    """Envs (of ``num_envs``) that act with the deterministic policy ``tanh(mean)`` instead of a
    sample; their transitions enter the replay like the others (SAC is off-policy), so the
    critics also learn the returns of the policy that evaluation and deployment run."""
    replay_capacity: int = 100_000
    """Replay slots per seed (with ``n_step > 1`` rounded down to whole env steps:
    :attr:`replay_slots`)."""
    normalize_obs: bool = True
    """Running mean/std normalisation of observations for actor and critics."""
    n_step: int = 5
    """Steps of reward summed in the critics' target before bootstrapping (n-step returns,
    cut at episode ends; :func:`hybrid_assembly.learning.replay.sample_nstep`). 5 (1 is
    SAC's): the push that unjams a part on the fixture's lip pays off several steps later."""
    privileged_critic: bool = True
    """The critics also see the episode's true cell (fixture belief error, F/T offset,
    clearance, friction, grasp, servos; :func:`hybrid_assembly.envs.uncertainty.privileged`),
    which the actor never does (an asymmetric critic): acting and deployment are unchanged.
    On (with ``n_step=5``) since it was the one change of the robust runs that gained
    (docs/learning.md); ``false`` is the paper's symmetric critic."""
    eval_every: int = dataclasses.field(default=30, metadata=_LOOP)
    """Epochs between evaluations (and the last epoch always)."""
    eval_envs: int = 64
    """Evaluation episodes (deterministic policy, fixed held-out start poses and cells): 64 give
    a 95 % interval of about +-12 points at 50 % success (8 episodes: +-30)."""
    checkpoint_every: int = dataclasses.field(default=10, metadata=_LOOP)
    """Epochs between checkpoints (and the last epoch always); with ``eval_every`` equal, every
    evaluated state is on disk for ``export`` to pick the best of."""
    keep_checkpoints: int = dataclasses.field(default=3, metadata=_LOOP)
    """Checkpoints kept on disk (the newest)."""
    success_target: float = dataclasses.field(default=0.9, metadata=_LOOP)
    """Evaluation success rate whose first crossing is reported (wall-clock to target)."""
    eval_initial: bool = dataclasses.field(default=True, metadata=_LOOP)
    """Evaluate the initial policy too (epoch 0, before any learning): the baseline SAC starts
    from, and a candidate for ``export`` (the best evaluated policy is never worse than it on
    the evaluation starts)."""

    def __post_init__(self):
        guidance.check_framework(self.framework)
        positive = ("subgoal_every", "num_envs", "num_seeds", "total_steps", "steps_per_epoch", "updates_per_step",
                    "replay_capacity", "eval_every", "eval_envs", "checkpoint_every", "keep_checkpoints", "n_step")
        for f in positive:
            if getattr(self, f) < 1:
                raise ValueError(f"{f} must be >= 1, got {getattr(self, f)}")
        if self.learning_starts < 0:
            raise ValueError("learning_starts must be >= 0")
        if self.anchor_to_start and self.sac.actor_mean_reg <= 0:
            raise ValueError("anchor_to_start needs the mean regulariser on (sac.actor_mean_reg > 0)")
        if self.sac.actor_init_action is not None and self.init_policy is not None:
            raise ValueError("sac.actor_init_action and init_policy both set where the actor starts: choose one")
        if self.sac.actor_init_action is not None:
            size = action_spaces.get_action_space(self.env.action_space).size
            if len(self.sac.actor_init_action) != size:
                raise ValueError(f"sac.actor_init_action has {len(self.sac.actor_init_action)} entries; "
                                 f"{self.env.action_space} actions have {size}")
            if self.sac.actor_mean_reg > 0 and not self.anchor_to_start:
                raise ValueError("sac.actor_init_action starts the actor away from action 0, but the mean regulariser "
                                 "(sac.actor_mean_reg > 0) pulls it back to 0: set anchor_to_start=true (hold it at "
                                 "the start action) or sac.actor_mean_reg=0")
        if not 0.0 <= self.exploration_corr < 1.0:
            raise ValueError(f"exploration_corr must be in [0, 1), got {self.exploration_corr}")
        if not 0 <= self.deterministic_envs <= self.num_envs:
            raise ValueError(f"deterministic_envs must be in [0, num_envs={self.num_envs}], got {self.deterministic_envs}")
        if self.replay_capacity < self.num_envs:
            raise ValueError(f"replay_capacity ({self.replay_capacity}) must hold one step of {self.num_envs} envs")
        if not math.isclose(self.skill.policy_dt, self.env.policy_dt, rel_tol=1e-9):
            raise ValueError(f"skill.policy_dt ({self.skill.policy_dt:g} s) must equal the env's policy step "
                             f"(env.scene.timestep x env.n_substeps = {self.env.policy_dt:g} s): the skill's "
                             f"demonstrations are resampled to the step it sets sub-goals at")

    @property
    def replay_slots(self) -> int:
        """Slots the replay ring holds: ``replay_capacity``, rounded down to whole steps of the
        ``num_envs`` lockstep envs when ``n_step > 1`` (the n-step chains walk the ring one env
        step, ``num_envs`` slots, at a time)."""
        if self.n_step == 1:
            return self.replay_capacity
        return self.replay_capacity - self.replay_capacity % self.num_envs

    @property
    def steps_per_epoch_env(self) -> int:
        """Env steps per seed per epoch."""
        return self.num_envs * self.steps_per_epoch

    def program_config(self) -> TrainConfig:
        """This config with every loop-only field (metadata ``loop``) at its default: what the
        compiled program depends on (the trajectory level's content is keyed separately)."""
        return dataclasses.replace(self, **{f.name: f.default for f in dataclasses.fields(self) if f.metadata.get("loop")})

    @property
    def num_epochs(self) -> int:
        return -(-self.total_steps // self.steps_per_epoch_env)


PRESETS: dict[str, dict[str, Any]] = {
    "tiny": {"num_envs": 4, "total_steps": 48, "steps_per_epoch": 4, "updates_per_step": 2, "learning_starts": 16,
             "eval_envs": 2, "sac.hidden": (32, 32), "sac.batch_size": 32, "replay_capacity": 1000, "eval_every": 1,
             "checkpoint_every": 1, "skill.steps": 200, "skill.eval_every": 100, "env.episode_length": 12,
             "env.scene.collisions": False},
    "cpu": {},
    "paper": {"total_steps": 100_000, "num_seeds": 3, "num_envs": 64, "updates_per_step": 32,
              "replay_capacity": 102_400, "eval_every": 21, "eval_envs": 64, "checkpoint_every": 7,
              "keep_checkpoints": 10},
    "gpu": {"num_envs": 1024, "total_steps": 2_000_000, "steps_per_epoch": 20, "updates_per_step": 16,
            "sac.batch_size": 512, "learning_starts": 20_480, "replay_capacity": 1_048_576, "eval_every": 5,
            "eval_envs": 128, "checkpoint_every": 10},
}
"""Starting points, overridable field by field: ``tiny`` (a smoke test of the whole pipeline:
4 envs, 48 steps, small networks, contacts off so MJX compiles fast; learns nothing), ``cpu``
(the defaults: 16 envs, 12K env steps, 64 evaluation episodes at the start and the end,
about 9.5 minutes on 2 CPU cores with the skill and the compilations), ``paper`` (the paper's
budget of 100K env steps per seed, rounded up to whole epochs: 100.8K; 3 vmapped seeds x 64
envs, 32 updates of 256 per step of 64 envs, evaluated at the start and every 33.6K env steps:
the recipe whose 6 of 6 seeds end at 0.91-0.98 on one GPU; on 2 CPU cores its 3 seeds take
70 minutes and end at 0.81 / 0.92 / 0.98, docs/learning.md) and ``gpu`` (1024 envs per seed, 2M env steps, 16 updates of
512 per step)."""


TASK_DEFAULTS: dict[str, dict[str, Any]] = {"hdmi": {"subgoal_clip": True}}
"""Where a task's training departs from :class:`TrainConfig`'s defaults (applied before the
preset and the overrides, so ``--set`` still wins). HDMI clips the trajectory level's target
at the goal: its skill sets sub-goals past the seat (docs/tasks.md, "HDMI: the problem
questioned"); on L the clip changes little and L's results were measured without it."""


def make_config(preset: str = "cpu", overrides: dict[str, Any] | None = None, task: str = "l_insertion",
                uncertainty: str = "robust") -> TrainConfig:
    """A :class:`TrainConfig` for ``task`` (``envs.names()``: its env config on its
    ``uncertainty`` distribution, ``robust`` or ``nominal``, is the starting point, with the
    task's :data:`TASK_DEFAULTS`) from a preset and dotted-path overrides."""
    from hybrid_assembly import configs

    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    base = configs.override(TrainConfig(env=training_env(task, uncertainty)), TASK_DEFAULTS.get(task, {}))
    return configs.override(configs.override(base, PRESETS[preset]), overrides or {})


# ----------------------------------------------------------------------------- state


@struct.dataclass
class TrainState:
    """Everything a run needs to continue exactly (one seed; the program vmaps a leading axis)."""

    sac: sac.SACState
    buffer: replay.ReplayState
    obs_stats: RunningStats
    env_state: Any
    """Batched ``brax.envs.base.State`` of the N envs."""
    ep_return: jax.Array
    """[N] return of the running episodes."""
    key: jax.Array
    env_steps: jax.Array
    """int32 env steps taken (all N envs)."""
    epoch: jax.Array
    """int32 epochs done."""
    eval_keys: jax.Array
    """[eval_envs] reset keys of the evaluation episodes (the same start poses at every evaluation)."""
    noise: jax.Array
    """[N, action] the behaviour policy's standard-normal noise of the last step (its AR(1)
    state with ``exploration_corr``)."""


EPISODE_KEYS = ("episodes", "return_sum", "successes", "force_violations")
EVAL_KEYS = ("return", "success", "success_lo", "success_hi", "time_to_insert", "time_to_insert_ci", "peak_force",
             "peak_force_ci", "max_peak_force", "force_violation", "ik_fail", "jvel_limited", "episode_steps")
"""What every evaluation reports (:func:`hybrid_assembly.sim.rollout.summarize`): the 95 %
intervals of success (``_lo``/``_hi``), time to insert and peak force (``_ci``: half-widths)."""


def check_init_policy(cfg: TrainConfig, init: Policy, obs_size: int, action_size: int) -> None:
    """Raise ``ValueError`` naming what of policy ``init`` does not fit a run of ``cfg`` whose
    env has these observation and action sizes."""
    want = (obs_size, action_size, tuple(cfg.sac.hidden), bool(cfg.normalize_obs))
    got = (init.obs_size, int(init.action_size), tuple(init.hidden), bool(init.normalize))
    names = ("observation size", "action size", "actor hidden layers", "observation normalisation")
    bad = [f"{n} {g} (this run: {w})" for n, w, g in zip(names, want, got) if w != g]
    if bad:
        raise ValueError(f"the initial policy does not fit this run: {', '.join(bad)}")


def start_from(cfg: TrainConfig, ts: TrainState, init: Policy) -> TrainState:
    """``ts`` (a run's initial state, seeds on the leading axis) with every seed's actor and
    observation statistics taken from policy ``init`` (:attr:`TrainConfig.init_policy`); raises
    ``ValueError`` naming what does not fit."""
    check_init_policy(cfg, init, int(ts.obs_stats.mean.shape[-1]), int(ts.sac.action_size))
    n = ts.obs_stats.mean.shape[0]

    def per_seed(x):
        return jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x))

    w = jnp.asarray(cfg.init_obs_weight, jnp.float32)
    stats = RunningStats(count=per_seed(w), mean=per_seed(init.norm.mean),
                         m2=per_seed(jnp.square(init.norm.std) * (w - 1.0)))
    actor = jax.tree.map(lambda a, b: per_seed(b).astype(a.dtype), ts.sac.actor_params, init.actor_params)
    anchor = None if ts.sac.anchor_params is None else jax.tree.map(jnp.copy, actor)  # anchor_to_start
    return ts.replace(sac=ts.sac.replace(actor_params=actor, anchor_params=anchor), obs_stats=stats)


def policy_of(cfg: TrainConfig, ts: TrainState) -> Policy:
    """The policy of one seed's train state: its current observation statistics and actor
    (``jax.vmap(lambda t: policy_of(cfg, t))`` for the seeds of a run's state)."""
    return Policy(actor_params=ts.sac.actor_params, norm=ts.obs_stats.normalizer(), hidden=tuple(cfg.sac.hidden),
                  action_size=ts.sac.action_size, normalize=cfg.normalize_obs)


def behaviour_actions(cfg: TrainConfig, pol: Policy, obs: jax.Array, keys: tuple[jax.Array, jax.Array],
                      env_steps, noise: jax.Array | None = None) -> tuple[jax.Array, jax.Array | None]:
    """``(actions, noise)``: the actions training takes in its ``[num_envs, obs]`` envs and the
    noise it took them with. Samples of the policy (key ``keys[0]``; with
    ``cfg.exploration_corr`` the noise continues ``noise``, the last step's, as an AR(1)
    process), but ``tanh(mean)`` in the first ``cfg.deterministic_envs`` envs, and uniform
    noise (key ``keys[1]``) everywhere while ``env_steps < learning_starts`` if ``cfg.random_warmup``."""
    k_act, k_rand = keys
    if cfg.exploration_corr > 0:
        rho = cfg.exploration_corr
        xi = jax.random.normal(k_act, (obs.shape[0], pol.action_size))
        noise = rho * noise + jnp.sqrt(1.0 - rho**2) * xi
        action = pol.act_with_noise(obs, noise)
    else:
        action = pol.act(obs, k_act, deterministic=False)
    if cfg.deterministic_envs:
        det = jnp.arange(obs.shape[0])[:, None] < cfg.deterministic_envs
        action = jnp.where(det, pol.act(obs), action)
    a_rand = jax.random.uniform(k_rand, action.shape, minval=-1.0, maxval=1.0)
    return jnp.where(cfg.random_warmup & (env_steps < cfg.learning_starts), a_rand, action), noise


def eval_keys(seed, n: int) -> jax.Array:
    """Reset keys of the ``n`` fixed evaluation starts of seed ``seed`` (the same at every
    evaluation, and for the policy-free baselines of ``experiments/baselines.py``)."""
    return jax.random.split(jax.random.PRNGKey(seed + 1_000_003), n)


def build_env(cfg: TrainConfig, policy: skill.SkillPolicy | None, reference: np.ndarray | None) -> guidance.GuidedEnv:
    base = envs.load(cfg.env.task, config=cfg.env)
    return guidance.GuidedEnv(base, cfg.framework, policy=policy, reference=reference, subgoal_every=cfg.subgoal_every,
                              subgoal_clip=cfg.subgoal_clip)


class Trainer(NamedTuple):
    """Jitted functions of a run over the ``[num_seeds, ...]`` state."""

    init: Callable[[], TrainState]
    epoch: Callable[[TrainState], tuple[TrainState, dict]]
    evaluate: Callable[[TrainState], dict]
    mesh: Mesh
    shardings: Any
    env: guidance.GuidedEnv


def make_mesh(num_envs: int, num_devices: int | None = None) -> Mesh:
    """A 1-D mesh ``("envs",)`` over the first ``num_devices`` devices (default: the most of them
    that ``num_envs`` splits evenly over); ``num_envs`` must split evenly over them. The devices
    are this process's, or in a multi-process run (:mod:`~hybrid_assembly.learning.distributed`)
    every process's: the env batch is then sharded across processes, and all of them are used."""
    devices = jax.local_devices() if jax.process_count() == 1 else jax.devices()
    if jax.process_count() > 1 and num_devices is None:
        num_devices = len(devices)
    if num_devices is None:
        num_devices = max(d for d in range(1, len(devices) + 1) if num_envs % d == 0)
    if not 1 <= num_devices <= len(devices):
        raise ValueError(f"num_devices={num_devices}, but {len(devices)} local devices exist")
    devices = devices[:num_devices]
    if num_envs % len(devices):
        raise ValueError(f"num_envs={num_envs} does not split over {len(devices)} devices; use a multiple of "
                         f"{len(devices)}")
    return Mesh(np.asarray(devices), ("envs",))


def make_trainer(cfg: TrainConfig, genv: guidance.GuidedEnv, num_devices: int | None = None) -> Trainer:
    """Builds the jitted ``init``, ``epoch`` and ``evaluate`` for ``cfg`` on ``genv``, the env
    batch sharded over ``num_devices`` local devices (default: all)."""
    n, act_size = cfg.num_envs, genv.action_size
    obs_size = genv.observation_size
    scfg = cfg.sac
    # Training and evaluation step the same env: every episode draws its own cell from the run's
    # uncertainty (``cfg.env.uncertainty``); the evaluation's cells come from its fixed keys.
    v_reset, v_step = jax.vmap(genv.reset), jax.vmap(genv.step)
    base = genv.unwrapped
    priv_size = uncertainty.PRIVILEGED_SIZE
    ep_len = cfg.env.episode_length

    def init_one(seed):
        key = jax.random.PRNGKey(seed)
        k_sac, k_env, k_run = jax.random.split(key, 3)
        example = Transition(jnp.zeros(obs_size), jnp.zeros(act_size), jnp.zeros(()), jnp.zeros(()), jnp.zeros(obs_size),
                             last=jnp.zeros(()), priv=jnp.zeros(priv_size) if cfg.privileged_critic else None)
        env_state = v_reset(jax.random.split(k_env, n))
        sac_state = sac.init(k_sac, obs_size, act_size, scfg, priv_size if cfg.privileged_critic else 0)
        if cfg.anchor_to_start:
            sac_state = sac_state.replace(anchor_params=jax.tree.map(jnp.copy, sac_state.actor_params))
        return TrainState(
            sac=sac_state,
            buffer=replay.init(cfg.replay_slots, example),
            obs_stats=RunningStats.create(obs_size).update(env_state.obs),
            env_state=env_state,
            ep_return=jnp.zeros(n),
            key=k_run,
            env_steps=jnp.zeros((), jnp.int32),
            epoch=jnp.zeros((), jnp.int32),
            eval_keys=eval_keys(seed, cfg.eval_envs),
            noise=jax.random.normal(jax.random.fold_in(k_run, 7), (n, act_size)),
        )

    def update_fn(sac_state, buffer, pol: Policy, key):
        def one(s, k):
            k1, k2 = jax.random.split(k)
            if cfg.n_step > 1:
                b = replay.sample_nstep(buffer, k1, scfg.batch_size, cfg.n_step, n, scfg.gamma)
            else:
                b = replay.sample(buffer, k1, scfg.batch_size)
            b = b.replace(obs=pol.prepare(b.obs), next_obs=pol.prepare(b.next_obs))
            return sac.update(s, b, k2)

        return jax.lax.scan(one, sac_state, jax.random.split(key, cfg.updates_per_step))

    def train_step(ts: TrainState, pool):
        key, k_act, k_rand, k_upd = jax.random.split(ts.key, 4)
        obs = ts.env_state.obs
        action, noise = behaviour_actions(cfg, policy_of(cfg, ts), obs, (k_act, k_rand), ts.env_steps, ts.noise)
        nxt = v_step(ts.env_state, action)
        m = nxt.metrics
        terminal = (nxt.done > 0) & (nxt.info["truncation"] == 0)  # the env's own end: not the time limit
        priv = jax.vmap(base.privileged)(ts.env_state.pipeline_state) if cfg.privileged_critic else None
        tr = Transition(obs=obs, action=action, reward=nxt.reward, discount=1.0 - terminal.astype(jnp.float32),
                        next_obs=nxt.obs, last=nxt.done, priv=priv)
        buffer = replay.insert(ts.buffer, tr)
        obs_stats = ts.obs_stats.update(nxt.obs) if cfg.normalize_obs else ts.obs_stats
        done = nxt.done > 0
        ep_ret = ts.ep_return + nxt.reward
        ep = {"episodes": jnp.sum(done), "return_sum": jnp.sum(jnp.where(done, ep_ret, 0.0)),
              "successes": jnp.sum(done & (m["success"] > 0)),
              "force_violations": jnp.sum(done & (m["force_violation"] > 0))}
        env_state = rollout.where_done(done, pool, nxt)
        env_steps = ts.env_steps + n
        ts = ts.replace(buffer=buffer, obs_stats=obs_stats, env_state=env_state, ep_return=jnp.where(done, 0.0, ep_ret),
                        key=key, env_steps=env_steps, noise=ts.noise if noise is None else noise)
        pol = policy_of(cfg, ts)

        def learn(s):
            return update_fn(s, buffer, pol, k_upd)

        def skip(s):
            shapes = jax.eval_shape(learn, s)[1]
            return s, jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)

        sac_state, losses = jax.lax.cond(env_steps >= cfg.learning_starts, learn, skip, ts.sac)
        learned = (env_steps >= cfg.learning_starts).astype(jnp.float32)
        return ts.replace(sac=sac_state), ({k: jnp.mean(v) for k, v in losses.items()}, ep, learned)

    def epoch_one(ts: TrainState):
        key, k_pool = jax.random.split(ts.key)
        pool = v_reset(jax.random.split(k_pool, n))
        ts = ts.replace(key=key)
        ts, (losses, ep, learned) = jax.lax.scan(lambda c, _: train_step(c, pool), ts, None,
                                                 length=cfg.steps_per_epoch)
        w = jnp.sum(learned)
        # Loss metrics average the steps that learned; NaN for an epoch of warm-up only.
        out = {k: jnp.where(w > 0, jnp.sum(v * learned) / jnp.maximum(w, 1.0), jnp.nan) for k, v in losses.items()}
        out.update({k: jnp.sum(v).astype(jnp.float32) for k, v in ep.items()})
        out["env_steps"] = ts.env_steps
        out["grad_steps"] = ts.sac.step
        return ts.replace(epoch=ts.epoch + 1), out

    def evaluate_one(ts: TrainState):
        pol = policy_of(cfg, ts)

        def act(state):
            return pol.act(state.obs)

        start = v_reset(ts.eval_keys)
        if cfg.eval_envs % mesh.size == 0:  # the evaluation's episodes split over the devices too
            start = jax.lax.with_sharding_constraint(start, NamedSharding(mesh, P("envs")))
        res = rollout.run_episodes(v_step, act, start, ep_len)
        return rollout.summarize(res, genv.dt)

    mesh = make_mesh(n, num_devices)
    seeds = jnp.arange(cfg.seed, cfg.seed + cfg.num_seeds, dtype=jnp.int32)
    abstract = jax.eval_shape(jax.vmap(init_one), seeds)
    rep = NamedSharding(mesh, P())
    env_sh = NamedSharding(mesh, P(None, "envs"))

    def sharding_of(path, leaf):
        top = path[0].name if hasattr(path[0], "name") else str(path[0])
        # Empty leaves (a model without equality constraints, ...) stay replicated: XLA hands
        # them back so, and a sharded spec on them would not match the next call's arguments.
        split = top in ("env_state", "ep_return") and leaf.ndim >= 2 and math.prod(leaf.shape) > 0
        return env_sh if split else rep

    shardings = jax.tree_util.tree_map_with_path(sharding_of, abstract)
    init_seeds = jax.jit(jax.vmap(init_one), out_shardings=shardings)
    first = cfg.seed

    def init(first_seed: int | None = None):
        """The initial state of seeds ``first_seed ..`` (default ``cfg.seed``): the compiled
        program does not depend on the seed, so runs that differ only in it share it."""
        s0 = first if first_seed is None else first_seed
        return init_seeds(jnp.arange(s0, s0 + cfg.num_seeds, dtype=jnp.int32))

    epoch = jax.jit(jax.vmap(epoch_one), in_shardings=(shardings,), out_shardings=(shardings, rep), donate_argnums=0)
    evaluate = jax.jit(jax.vmap(evaluate_one), in_shardings=(shardings,), out_shardings=rep)
    return Trainer(init=init, epoch=epoch, evaluate=evaluate, mesh=mesh, shardings=shardings, env=genv)


# ----------------------------------------------------------------------------- trajectory level


def demos_folder(task: str) -> pathlib.Path:
    """The shipped demonstrations of ``task``: ``assets/demos`` (the L insertion) or
    ``assets/demos/<task>``."""
    folder = paths.ASSETS_DIR / "demos" if task == "l_insertion" else paths.ASSETS_DIR / "demos" / task
    if not any(folder.glob("*.npz")):
        raise ValueError(f"no demonstrations are shipped for the {task!r} task ({folder}); pass --set demos=DIR")
    return folder


def load_demos(cfg: TrainConfig) -> tuple[list, list]:
    folder = pathlib.Path(cfg.demos) if cfg.demos else demos_folder(cfg.env.task)
    return skill.split_demos(demos_io.load_dir(folder))


def reference_trajectory(train_demos, dt: float) -> np.ndarray:
    """The recorded trajectory of ``recorded``: the first training demo at the policy rate."""
    return np.asarray(demos_io.resample(train_demos[0], dt).pose, np.float32)


REFERENCE_FILE = "reference.npy"
"""A run folder's recorded reference trajectory (frameworks that track one), written at its start."""


def trajectory_level(cfg: TrainConfig, run_dir: pathlib.Path | None, log: Callable[[str], None] = print):
    """The skill policy (trained, loaded, or reused from ``run_dir/skill``) and reference.

    With a ``run_dir`` both are saved there the first time (``skill/``, :data:`REFERENCE_FILE`)
    and read back from there afterwards, so a resume, ``export`` and deployment use exactly what
    training used, without the demonstrations."""
    method = guidance.SKILL_METHOD.get(cfg.framework)
    demos = None

    def get_demos():
        nonlocal demos
        demos = load_demos(cfg) if demos is None else demos
        return demos

    reference = None
    if guidance.TABLE[cfg.framework].needs_reference:
        saved_ref = run_dir / REFERENCE_FILE if run_dir is not None else None
        if saved_ref is not None and saved_ref.exists():
            reference = np.load(saved_ref)
        else:
            reference = reference_trajectory(get_demos()[0], cfg.env.policy_dt)
            if saved_ref is not None:
                saved_ref.parent.mkdir(parents=True, exist_ok=True)
                np.save(saved_ref, reference)
    if method is None:
        return None, reference
    saved = run_dir / "skill" if run_dir is not None else None
    if saved is not None and (saved / "skill.msgpack").exists():
        pol = skill.load(saved)
    elif cfg.skill_path:
        pol = skill.load(pathlib.Path(cfg.skill_path))
    else:
        scfg = dataclasses.replace(cfg.skill, method=method)
        train_demos, val_demos = get_demos()
        log(f"training the {method} skill policy ({scfg.steps} steps) on {len(train_demos)} demos ...")
        pol, hist = skill.train(scfg, train_demos, val_demos, log=lambda s: None)
        log(f"  best validation loss {hist['best_val_loss']:.3e}")
        if saved is not None:
            skill.save(pol, saved, hist)
    if pol.config.method != method:
        raise ValueError(f"framework {cfg.framework!r} needs a {method} skill policy; {cfg.skill_path} is "
                         f"{pol.config.method}")
    return pol, reference
