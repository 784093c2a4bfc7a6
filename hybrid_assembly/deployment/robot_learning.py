"""Training on the robot (``hybrid-assembly robot train``): SAC continued from a policy bundle
through the :class:`~hybrid_assembly.deployment.robots.Robot` interface, as the paper continued
its simulation policies on the UR3e and trained tasks 2 and 3 there from the L policy.

The shape is SERL's (Luo et al. 2024): an **actor** drives the robot at its rates (the deployed
episode of :mod:`hybrid_assembly.deployment.deploy`, 500 Hz ticks, 20 Hz policy steps, every
safety check of deployment) and a **learner** updates SAC beside it, in its own thread
(``learner="thread"``) so the control loop never waits for a gradient step, or between episodes
(``"between"``: deterministic, for tests and exact resumes). The actor takes the newest
published policy at the start of each episode; a finished episode's transitions enter the
replay in one jitted write.

What keeps the robot safe while it learns, beyond deployment's fail-safe, hard wrench limit and
sensor checks (unchanged, every tick):

* every action passes :func:`~hybrid_assembly.deployment.deploy.guard_action` before its gains
  reach the controller: a non-finite action never leaves the actor (the last one is held), an
  out-of-range one is clipped, and no action dimension moves more than
  :attr:`RobotTrainConfig.max_action_change` from one step to the next;
* between episodes the arm retracts along the path it came in by (the joint targets it sent, in
  reverse, at :attr:`RobotTrainConfig.retract_speed`) to above the fixture, moves to the next
  start pose and re-zeros the F/T sensor (:meth:`Robot.reset`);
* an operator stop (Ctrl-C, SIGTERM, or a file ``RUN/STOP``) halts the arm at once, the learner
  is stopped and saved, and ``--resume`` continues the run.

The reward is eq. (1) as the robot measures it (its believed fixture frame, its zeroed sensor:
``reward.true_state=False``), seating judged as in deployment. Transitions carry no privileged
cell (a real cell has none to give), so the critics start fresh or come from a run whose
critic was not privileged.

A run folder::

    config.json        the resolved RobotTrainConfig, the bundle, robot and world
    start_bundle/      the bundle the run started from (export writes its policy into a copy)
    checkpoints/N/     orbax (N = training episodes done): learner state (SAC, replay,
                       normaliser statistics, key, counters), meta (history), policy
    metrics.csv        one row per training episode and per evaluation
    curves.png         held-out success and training return against robot time
    tb/                TensorBoard scalars
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import pathlib
import signal
import threading
import time
from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hybrid_assembly import configs
from hybrid_assembly.deployment import bundle as bundle_lib
from hybrid_assembly.deployment import deploy, robots, stress
from hybrid_assembly.deployment.reports import EpisodeLog
from hybrid_assembly.learning import checkpoints, replay, sac
from hybrid_assembly.learning.policy import Policy, RunningStats
from hybrid_assembly.learning.replay import Transition
from hybrid_assembly.robot import reward as reward_lib
from hybrid_assembly.robot import spatial
from hybrid_assembly.sim.rollout import wilson_interval

RUN_MARKER = "robot_run.json"
"""The file that marks a run folder as a robot-training run (``export`` reads it)."""
STOP_FILE = "STOP"
"""Creating ``RUN/STOP`` stops the run at the next policy step, like Ctrl-C."""
TERMINAL_OUTCOMES = ("seated", "force_failsafe", "hard_limit", "sensor_fault", "robot_safety")
"""Episode ends after which nothing follows (no bootstrap), as the env's terminal rule; a timeout
is a truncation."""
FORCE_OUTCOMES = ("force_failsafe", "hard_limit", "robot_safety")
"""Episode ends that earn eq. (1)'s force penalty."""


class OperatorStop(KeyboardInterrupt):
    """The operator stopped the run (a signal or the stop file)."""


@dataclasses.dataclass(frozen=True)
class RobotTrainConfig:
    """Everything that defines a robot-training run (written as ``config.json``)."""

    bundle: str = "assets/bundles/hgcil_sac_p14"
    """The policy bundle the actor and the observation normaliser start from."""
    task: str | None = None
    """The cell's task (``envs.names()``; default: the bundle's). A bundle of another task only
    starts the actor and its normaliser, as the paper started tasks 2 and 3 on the robot from the
    L policy (``train --set init_policy=``): the task's skill policy is then trained on its
    shipped demonstrations (or taken from ``skill_path``) before the first episode."""
    skill_path: str | None = None
    """With another task's bundle: a trained skill policy folder of this task (``skill train``)."""
    robot: Literal["mujoco", "ur-rtde"] = "mujoco"
    """The simulated UR3e (native MuJoCo) or the real arm through ur-rtde (never run on hardware)."""
    host: str = "192.168.1.10"
    """Robot IP for ur-rtde."""
    world: str = "nominal"
    """The simulated robot's world: a ``deploy stress`` condition (nominal, shifted_fixture,
    biased_sensor, tight_clearance, faulty_link, wide_starts): how the cell differs from what the
    policy believes. The MuJoCo robot only."""
    fixture_shift: tuple[float, float, float] | None = None
    """Overrides the world's fixture offset from where the robot believes it [m, base frame]."""
    sensor_bias: tuple[float, float, float, float, float, float] | None = None
    """Overrides the world's F/T drift after zeroing [N, N m, sensor frame]."""
    fixture: str | None = None
    """A fixture calibration file (``deploy run --fixture``): the fixture's measured pose."""
    run: str | None = None
    """A simulation run (``train``'s folder) whose last checkpoint also gives the learner its
    replay (the newest transitions, as prior data beside the robot's) and, where its critics saw
    only the observation (``privileged_critic=false``), its critics and temperature."""
    steps: int = 30_000
    """Training policy steps on the robot (the paper's robot budgets: 30K for task 2, 20K for task 3)."""
    episodes: int | None = None
    """Stop after this many training episodes instead (whichever comes first)."""
    learner: Literal["thread", "between"] = "thread"
    """Where SAC updates: in a thread beside the control loop (the robot never waits), or
    between episodes (deterministic)."""
    updates_per_step: float = 0.5
    """Gradient steps per robot step (the learner thread keeps at most this ratio)."""
    update_chunk: int = 8
    """Gradient steps per jitted learner call (the learner publishes its policy after each)."""
    learning_starts: int = 1_000
    """Robot steps in the replay before the first gradient step."""
    replay_capacity: int = 60_000
    """Replay slots."""
    n_step: int = 5
    """Steps of reward summed before bootstrapping (cut at episode ends)."""
    sac: sac.SACConfig = sac.SACConfig(init_alpha=0.05, critic_layer_norm=True, actor_delay=2_000)
    """SAC's settings: ``robot train`` starts from the bundle's training config (its networks)
    with the temperature at 0.05 and the critics learning alone for the first 2,000 gradient
    steps (they start fresh beside a policy that already works)."""
    init_obs_weight: float = 10_000.0
    """How many observations the bundle's normaliser counts for in the running statistics."""
    max_action_change: float = 0.5
    """Largest change of any action dimension per policy step (action units; the box is [-1, 1])."""
    eval_every: int = 25
    """Training episodes between held-out evaluations (0: at the start and the end only)."""
    eval_episodes: int = 16
    """Held-out evaluation episodes (deterministic policy, fixed starts no training episode uses)."""
    checkpoint_every: int = 10
    """Training episodes between checkpoints (and at the end, and on an operator stop)."""
    keep_checkpoints: int = 2
    """Checkpoints kept on disk."""
    seed: int = 0
    """Seed of the learner, the exploration and the start poses."""
    realtime: bool = False
    """Pace the MuJoCo robot at the servo rate (wall-clock), counting overruns; ur-rtde always is."""
    retract_speed: float = 0.5
    """Joint speed of the retraction between episodes [rad/s]."""
    max_steps: int | None = None
    """Policy steps per episode (default: the bundle's episode length)."""

    def __post_init__(self):
        for f in ("steps", "update_chunk", "replay_capacity", "n_step", "eval_episodes", "checkpoint_every",
                  "keep_checkpoints"):
            if getattr(self, f) < 1:
                raise ValueError(f"{f} must be >= 1, got {getattr(self, f)}")
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.updates_per_step < 0 or self.learning_starts < 0 or self.eval_every < 0:
            raise ValueError("updates_per_step, learning_starts and eval_every must be >= 0")
        if self.learner not in ("thread", "between"):
            raise ValueError(f"learner must be 'thread' or 'between', got {self.learner!r}")
        if self.robot not in ("mujoco", "ur-rtde"):
            raise ValueError(f"robot must be 'mujoco' or 'ur-rtde', got {self.robot!r}")
        if self.robot != "mujoco" and (self.world != "nominal" or self.fixture_shift or self.sensor_bias):
            raise ValueError("--world, --fixture-shift and --sensor-bias change the simulated robot's world; "
                             "a real cell is what it is")
        stress.conditions_named([self.world])  # raises naming the known ones
        if self.task is not None:
            from hybrid_assembly import envs

            if self.task not in envs.names():
                raise ValueError(f"unknown task {self.task!r}; choose from {envs.names()}")
        if not 0.0 < self.retract_speed <= 1.0:
            raise ValueError(f"retract_speed must be in (0, 1] rad/s, got {self.retract_speed}")
        deploy.ActionLimits(self.max_action_change)  # validates it

    @property
    def condition(self) -> stress.Condition:
        """The world as a ``deploy stress`` condition, with this config's overrides."""
        cond = stress.conditions_named([self.world])[0]
        if self.fixture_shift is not None:
            cond = dataclasses.replace(cond, name=f"{cond.name}+shift", fixture_shift=tuple(self.fixture_shift))
        if self.sensor_bias is not None:
            cond = dataclasses.replace(cond, name=f"{cond.name}+bias", sensor_bias=tuple(self.sensor_bias))
        return cond


def default_config(bundle: pathlib.Path | str, overrides: dict | None = None, **fields) -> RobotTrainConfig:
    """A run's config for ``bundle``: SAC's networks and losses as the bundle was trained with
    (its ``provenance.train_config.sac``), then ``fields`` and dotted-path ``overrides``."""
    meta = bundle_lib.read_meta(pathlib.Path(bundle))
    base = RobotTrainConfig().sac
    trained = ((meta.get("provenance") or {}).get("train_config") or {}).get("sac")
    if trained:
        got = configs.from_dict(sac.SACConfig, trained, "bundle.json:provenance.train_config.sac")
        base = dataclasses.replace(got, init_alpha=base.init_alpha, actor_delay=base.actor_delay,
                                   critic_layer_norm=got.critic_layer_norm)
    cfg = RobotTrainConfig(bundle=str(bundle), sac=base, **fields)
    return configs.override(cfg, overrides or {})


# ----------------------------------------------------------------------------- transitions


def _step_rewards(env_cfg):
    """Jitted ``rewards(p_e, f_e, success, force, steps, motion) -> [T]``: eq. (1) per step."""
    rcfg, ep_len = env_cfg.reward, env_cfg.episode_length

    def one(p_e, f_e, success, force, step, motion):
        return reward_lib.reward_terms(rcfg, p_e, f_e, success, force, step, ep_len, motion)["total"]

    return jax.jit(jax.vmap(one))


def transitions(env_cfg, log: EpisodeLog, rewards=None) -> Transition:
    """One finished episode's transitions (numpy, leading axis = its policy steps): observation,
    executed (guarded) action, eq. (1)'s reward from what the robot measured (the pose after each
    step against the sub-goal tracked during it, the step-mean wrench against ``f_goal``), the
    success bonus or force penalty on the last step by the episode's outcome, discount 0 after a
    terminal outcome (:data:`TERMINAL_OUTCOMES`; a timeout bootstraps) and ``last`` on the final step."""
    n = len(log.obs)
    if n == 0 or log.final_obs is None or log.wrench_mean is None:
        raise ValueError("an episode without steps, or a log without final_obs / wrench_mean, has no transitions")
    outcome = log.summary["outcome"]
    p_after = np.concatenate([log.pose[1:], log.final_pose[None]])
    p_e = np.asarray(jax.vmap(spatial.pose_error)(jnp.asarray(log.target), jnp.asarray(p_after)))
    f_e = np.asarray(env_cfg.f_goal)[None] - log.wrench_mean
    end = np.arange(n) == n - 1
    success = end & (outcome == "seated")
    force = end & (outcome in FORCE_OUTCOMES)
    rewards = rewards or _step_rewards(env_cfg)
    r = np.asarray(rewards(jnp.asarray(p_e, jnp.float32), jnp.asarray(f_e, jnp.float32), jnp.asarray(success),
                           jnp.asarray(force), jnp.arange(1, n + 1), jnp.asarray(log.action[:, :6], jnp.float32)))
    discount = np.where(end & (outcome in TERMINAL_OUTCOMES), 0.0, 1.0)
    next_obs = np.concatenate([log.obs[1:], log.final_obs[None]])
    return Transition(obs=log.obs.astype(np.float32), action=log.action.astype(np.float32), reward=r.astype(np.float32),
                      discount=discount.astype(np.float32), next_obs=next_obs.astype(np.float32),
                      last=end.astype(np.float32))


def episode_order(data: dict, size: int, position: int, stride: int) -> dict:
    """A lockstep replay's transitions (``stride`` envs wrote one step each into consecutive
    slots of a ring of ``size`` filled slots, next write at ``position``) laid out env after
    env, each env's steps in time order: the order a one-robot replay keeps (slot ``i + 1`` is
    the step after slot ``i``). Each env's last transition is marked ``last`` (an n-step chain
    stops there; its discount is untouched, so it bootstraps as a cut)."""
    cap = len(data["reward"])
    if size == 0:
        return {k: v[:0] for k, v in data.items()}
    if cap % stride or size % stride:
        raise ValueError(f"a replay of {size} filled of {cap} slots was not written by {stride} lockstep envs")
    order = np.arange(size) if size < cap else (position + np.arange(cap)) % cap  # oldest first
    per_env = order.reshape(-1, stride).T  # [env, step]
    idx = per_env.reshape(-1)
    out = {k: np.asarray(v)[idx] for k, v in data.items()}
    last = np.asarray(out["last"], np.float32).copy()
    last[np.arange(stride) * per_env.shape[1] + per_env.shape[1] - 1] = 1.0
    out["last"] = last
    return out


def prior_from_run(run_dir: pathlib.Path, bundle_meta: dict, obs_size: int, act_size: int, hidden,
                   capacity: int) -> tuple[dict, dict | None, str]:
    """``(transitions, critic_leaves or None, note)`` from a simulation run's last checkpoint:
    the newest ``capacity`` transitions of one seed's replay in :func:`episode_order`, and its
    critics, target critics, their optimiser state and temperature if they saw only the
    observation. The seed is the bundle's (its ``provenance.seed``) when the bundle came from
    this run, else the run's first."""
    from hybrid_assembly.learning import runs

    run_dir = pathlib.Path(run_dir)
    tcfg, _ = runs.read_config(run_dir)
    if capacity < tcfg.num_envs:
        raise ValueError(f"replay_capacity leaves room for {max(capacity, 0)} prior transitions beside 20 episodes of "
                         f"the robot's; raise it to use {run_dir}'s replay")
    prov = bundle_meta.get("provenance") or {}
    seeds = [tcfg.seed + i for i in range(tcfg.num_seeds)]
    same = pathlib.Path(str(prov.get("run_dir", ""))).resolve() == run_dir.resolve()
    seed = int(prov["seed"]) if same and prov.get("seed") in seeds else seeds[0]
    i = seeds.index(seed)
    epoch, arrays = checkpoints.load_checkpoint_arrays(run_dir, prefix="buffer.")
    data = {f: arrays[f"buffer.data.{f}"][i] for f in ("obs", "action", "reward", "discount", "next_obs", "last")
            if f"buffer.data.{f}" in arrays}
    if "last" not in data:
        raise checkpoints.RunError(f"{run_dir}: its replay has no episode ends ('last'); it is too old to use")
    if data["obs"].shape[-1] != obs_size or data["action"].shape[-1] != act_size:
        raise ValueError(f"{run_dir}: its transitions (obs {data['obs'].shape[-1]}, action {data['action'].shape[-1]}) "
                         f"do not fit the bundle (obs {obs_size}, action {act_size})")
    size, position = int(arrays["buffer.size"][i]), int(arrays["buffer.position"][i])
    ordered = episode_order(data, size, position, tcfg.num_envs)
    n, envs_ = len(ordered["reward"]), tcfg.num_envs
    if n > capacity:  # the newest steps of every env (each env's chain still ends at its own last step)
        steps, per = n // envs_, max(1, capacity // envs_)
        keep = np.concatenate([e * steps + np.arange(steps - per, steps) for e in range(envs_)])
        ordered = {k: v[keep] for k, v in ordered.items()}
    note = f"{len(ordered['reward'])} transitions of seed {seed} of {run_dir} (epoch {epoch})"
    if tcfg.privileged_critic:
        return ordered, None, note + "; its critics saw the true cell (privileged_critic), which a robot cannot " \
                                     "give, so the critics start fresh"
    if tuple(tcfg.sac.hidden) != tuple(hidden):
        return ordered, None, note + f"; its critics' layers {tuple(tcfg.sac.hidden)} differ, so they start fresh"
    _, crit = checkpoints.load_checkpoint_arrays(run_dir, epoch, prefix="sac.")
    leaves = {k: v[i] for k, v in crit.items()
              if k.startswith(("sac.critic_params", "sac.target_critic_params", "sac.critic_opt_state", "sac.log_alpha"))}
    return ordered, leaves, note + " and its critics and temperature"


# ----------------------------------------------------------------------------- the learner's state


@struct.dataclass
class LearnerState:
    """Everything a robot-training run needs to continue exactly."""

    sac: sac.SACState
    buffer: replay.ReplayState
    obs_stats: RunningStats
    key: jax.Array
    env_steps: jax.Array
    """Training steps on the robot so far (in the replay)."""
    episodes: jax.Array
    """Training episodes so far."""


def _masked_stats(stats: RunningStats, x: jax.Array, mask: jax.Array) -> RunningStats:
    """``stats`` with the rows of ``x`` where ``mask`` merged in (Chan et al.'s update)."""
    w = mask.astype(jnp.float32)[:, None]
    n = jnp.sum(mask).astype(jnp.float32)
    b_mean = jnp.sum(x * w, 0) / jnp.maximum(n, 1.0)
    b_m2 = jnp.sum(w * (x - b_mean) ** 2, 0)
    total = stats.count + n
    delta = b_mean - stats.mean
    mean = stats.mean + delta * n / jnp.maximum(total, 1.0)
    m2 = stats.m2 + b_m2 + delta**2 * stats.count * n / jnp.maximum(total, 1.0)
    return RunningStats(count=total, mean=mean, m2=m2)


_JITTED: dict = {}


class Learner:
    """The learner's jitted functions for one run: init, adding an episode, a chunk of updates."""

    def __init__(self, cfg: RobotTrainConfig, start: Policy, episode_length: int):
        self.cfg, self.start, self.pad = cfg, start, int(episode_length)
        obs_size, act_size = start.obs_size, int(start.action_size)
        if tuple(cfg.sac.hidden) != tuple(start.hidden):
            raise ValueError(f"sac.hidden {tuple(cfg.sac.hidden)} does not match the bundle's actor {tuple(start.hidden)}")
        if cfg.replay_capacity < self.pad:
            raise ValueError(f"replay_capacity ({cfg.replay_capacity}) must hold one episode ({self.pad} steps)")
        self.obs_size, self.act_size = obs_size, act_size
        # What the jitted functions read of this learner (static); learners that agree on it (the
        # runs of one process: a test's, a resume's) share one compilation.
        key = (cfg.sac, cfg.update_chunk, cfg.n_step, self.pad, obs_size, act_size, tuple(start.hidden),
               bool(start.normalize))
        if not start.normalize or key not in _JITTED:  # without normalisation the bundle's norm is baked in
            _JITTED[key] = (jax.jit(self._add_fn), jax.jit(self._learn_fn))
        self._add, self._learn = _JITTED[key]

    def init(self) -> LearnerState:
        cfg, pol = self.cfg, self.start
        k_sac, k_run = jax.random.split(jax.random.PRNGKey(cfg.seed))
        state = sac.init(k_sac, self.obs_size, self.act_size, cfg.sac)
        state = sac.with_actor(state, pol.actor_params)
        example = Transition(jnp.zeros(self.obs_size), jnp.zeros(self.act_size), jnp.zeros(()), jnp.zeros(()),
                             jnp.zeros(self.obs_size), last=jnp.zeros(()))
        w = jnp.asarray(cfg.init_obs_weight, jnp.float32)
        stats = RunningStats(count=w, mean=jnp.asarray(pol.norm.mean, jnp.float32),
                             m2=jnp.square(jnp.asarray(pol.norm.std, jnp.float32)) * (w - 1.0))
        return LearnerState(sac=state, buffer=replay.init(cfg.replay_capacity, example), obs_stats=stats, key=k_run,
                            env_steps=jnp.zeros((), jnp.int32), episodes=jnp.zeros((), jnp.int32))

    def with_prior(self, s: LearnerState, data: dict, critic: dict | None) -> LearnerState:
        """``s`` with prior transitions written to its replay (not counted as robot steps) and,
        if given, the critic leaves of a simulation run (named by tree path, ``sac.``...)."""
        n = len(data["reward"])
        if n:
            if n > s.buffer.capacity:
                raise ValueError(f"{n} prior transitions do not fit the replay's {s.buffer.capacity} slots")
            tr = Transition(obs=data["obs"], action=data["action"], reward=data["reward"], discount=data["discount"],
                            next_obs=data["next_obs"], last=data["last"])
            buf = replay.insert(s.buffer, jax.tree.map(jnp.asarray, tr))
            s = s.replace(buffer=buf)
        if critic:
            names = checkpoints.leaf_names(s)
            leaves = jax.tree_util.tree_leaves(s)
            have = dict(zip(names, range(len(names))))
            missing = [k for k in critic if k not in have]
            if missing:
                raise ValueError(f"the run's critic leaves {missing[:3]} have no place in this learner")
            for k, v in critic.items():
                j = have[k]
                if tuple(v.shape) != tuple(leaves[j].shape):
                    raise ValueError(f"the run's {k} is {v.shape}, this learner's {leaves[j].shape}")
                leaves[j] = jnp.asarray(v, leaves[j].dtype)
            s = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(s), leaves)
        return s

    def policy(self, s: LearnerState) -> Policy:
        """The policy the actor acts with: the current actor and normaliser."""
        p = self.start
        norm = s.obs_stats.normalizer() if p.normalize else p.norm
        return Policy(actor_params=s.sac.actor_params, norm=norm, hidden=p.hidden, action_size=p.action_size,
                      normalize=p.normalize)

    def add(self, s: LearnerState, tr: Transition) -> LearnerState:
        """``s`` with one episode's transitions written to the replay (one jitted call: the
        episode is padded to the episode length, so it compiles once)."""
        n = int(tr.reward.shape[0])
        if n > self.pad:
            raise ValueError(f"an episode of {n} steps is longer than the {self.pad} the learner was built for")
        padded = jax.tree.map(lambda x: np.concatenate([x, np.zeros((self.pad - n,) + x.shape[1:], x.dtype)]), tr)
        return self._add(s, padded, jnp.asarray(n, jnp.int32))

    def _add_fn(self, s: LearnerState, tr: Transition, n):
        buf = s.buffer
        cap = buf.capacity
        rows = jnp.arange(self.pad, dtype=jnp.int32)
        mask = rows < n
        idx = (buf.position + rows) % cap

        def write(b, x):
            keep = mask.reshape((-1,) + (1,) * (x.ndim - 1))
            return b.at[idx].set(jnp.where(keep, x.astype(b.dtype), b[idx]))

        data = jax.tree.map(write, buf.data, tr)
        buf = replay.ReplayState(data=data, position=(buf.position + n) % cap, size=jnp.minimum(buf.size + n, cap))
        stats = _masked_stats(s.obs_stats, tr.next_obs, mask) if self.start.normalize else s.obs_stats
        return s.replace(buffer=buf, obs_stats=stats, env_steps=s.env_steps + n, episodes=s.episodes + 1)

    def learn(self, s: LearnerState) -> tuple[LearnerState, dict]:
        """``update_chunk`` SAC gradient steps on n-step samples of the replay."""
        return self._learn(s)

    def _learn_fn(self, s: LearnerState):
        cfg, scfg = self.cfg, self.cfg.sac
        pol = self.policy(s)
        key, k = jax.random.split(s.key)

        def one(st, kk):
            k1, k2 = jax.random.split(kk)
            b = replay.sample_nstep(s.buffer, k1, scfg.batch_size, cfg.n_step, 1, scfg.gamma)
            b = b.replace(obs=pol.prepare(b.obs), next_obs=pol.prepare(b.next_obs))
            return sac.update(st, b, k2)

        st, m = jax.lax.scan(one, s.sac, jax.random.split(k, cfg.update_chunk))
        return s.replace(sac=st, key=key), {k_: jnp.mean(v) for k_, v in m.items()}

    def owed(self, s: LearnerState) -> int:
        """Gradient steps the learner is behind its ratio to the robot's steps."""
        due = self.cfg.updates_per_step * max(0, int(s.env_steps) - self.cfg.learning_starts)
        return int(math.floor(due)) - int(s.sac.step) if int(s.env_steps) >= self.cfg.learning_starts else 0


class _LearnerThread:
    """The learner beside the control loop: it takes the newest replay, runs chunks of updates
    while it owes any, and publishes the result; the actor never waits for it."""

    def __init__(self, learner: Learner, state: LearnerState):
        self.learner, self._state = learner, state
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.last_metrics: dict = {}

    @property
    def state(self) -> LearnerState:
        return self._state

    def add(self, tr: Transition) -> None:
        with self._lock:
            self._state = self.learner.add(self._state, tr)

    def _loop(self):
        try:
            while not self._stop.is_set():
                with self._lock:
                    s = self._state
                if self.learner.owed(s) < self.learner.cfg.update_chunk:
                    time.sleep(0.002)
                    continue
                new, m = self.learner.learn(s)
                jax.block_until_ready(new.sac.step)
                with self._lock:  # only SAC and the key are the learner's; the replay may have grown meanwhile
                    self._state = self._state.replace(sac=new.sac, key=new.key)
                self.last_metrics = m
        except BaseException as e:  # surfaces in the actor's thread at the next episode
            self.error = e

    def start(self):
        self._thread = threading.Thread(target=self._loop, name="sac-learner", daemon=True)
        self._thread.start()

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def snapshot(self) -> LearnerState:
        with self._lock:
            return self._state


# ----------------------------------------------------------------------------- the run


def start_poses(cfg: RobotTrainConfig, env_cfg, episode: int) -> np.ndarray:
    """Training episode ``episode``'s start pose (a function of seed and index: resumes draw the same)."""
    return stress.start_poses(env_cfg, cfg.condition, 1, seed=cfg.seed * 1_000_003 + 7919 * (episode + 1))[0]


def eval_starts(cfg: RobotTrainConfig, env_cfg) -> np.ndarray:
    """The held-out starts of every evaluation (another stream than any training episode's)."""
    return stress.start_poses(env_cfg, cfg.condition, cfg.eval_episodes, seed=cfg.seed + 424_242)


def make_robot(cfg: RobotTrainConfig, b: bundle_lib.Bundle) -> robots.Robot:
    """The robot the run drives: the MuJoCo UR3e in the world of ``cfg.condition``, or ur-rtde."""
    if cfg.robot == "ur-rtde":
        try:
            return robots.URRtdeRobot(cfg.host)
        except RuntimeError as e:
            raise ValueError(str(e)) from None
    return stress.world_for(b, cfg.condition, cfg.seed, realtime=cfg.realtime)


def retract(robot: robots.Robot, sent: np.ndarray, speed: float, dt: float, hard_force: float) -> int:
    """Back out along the joint targets the episode sent, in reverse, no joint faster than
    ``speed``; stops (and returns) early if the wrench passes ``hard_force``. Returns the ticks
    streamed."""
    if len(sent) == 0:
        return 0
    path = np.asarray(sent)[::-1]
    q = path[0]
    ticks = 0
    for target in path[1:]:
        step = target - q
        n = max(1, int(np.ceil(np.max(np.abs(step)) / (speed * dt))))
        if np.max(np.abs(step)) < 1e-7:
            continue
        for i in range(1, n + 1):
            robot.send_joint_targets(q + step * i / n)
            ticks += 1
        q = target
        w = np.asarray(robot.read_wrench(), float)
        if not np.all(np.isfinite(w)) or np.linalg.norm(w[:3]) > hard_force or robot.safety_fault() is not None:
            robot.stop()
            break
    return ticks


def start_bundle(cfg: RobotTrainConfig, out: pathlib.Path, log: Callable[[str], None] = print) -> bundle_lib.Bundle:
    """The bundle the run starts from, copied to ``out/start_bundle`` (what a resume and export
    read). With ``cfg.task`` another than the bundle's, a bundle of that task: its env config
    (nominal cell) and framework, its skill policy (trained on the task's demonstrations into
    ``out/skill``, or ``cfg.skill_path``) and the given bundle's actor and normaliser."""
    import shutil

    from hybrid_assembly import envs
    from hybrid_assembly.envs import cell
    from hybrid_assembly.learning import train

    src = bundle_lib.load(pathlib.Path(cfg.bundle))
    task = cfg.task or src.env_config.task
    if task not in envs.names():
        raise ValueError(f"unknown task {task!r}; choose from {envs.names()}")
    if task == src.env_config.task:
        if cfg.skill_path:
            raise ValueError("skill_path is for starting another task's cell from this bundle (--task)")
        shutil.copytree(pathlib.Path(cfg.bundle), out / "start_bundle", dirs_exist_ok=True)
        return bundle_lib.load(out / "start_bundle")
    tcfg = train.make_config("cpu", {"framework": src.framework, "subgoal_every": src.subgoal_every,
                                     "env.action_space": src.env_config.action_space, "skill_path": cfg.skill_path,
                                     "sac.hidden": tuple(src.policy.hidden), "normalize_obs": bool(src.policy.normalize)},
                             task=task, uncertainty="nominal")
    log(f"starting the {task} cell from the {src.env_config.task} policy {cfg.bundle}")
    pol, reference = train.trajectory_level(tcfg, out, log)
    genv = train.build_env(tcfg, pol, reference)
    train.check_init_policy(tcfg, src.policy, genv.observation_size, genv.action_size)
    bundle_lib.write(out / "start_bundle", env_config=tcfg.env, framework=tcfg.framework,
                     subgoal_every=tcfg.subgoal_every, policy=src.policy, skill_policy=pol, reference=reference,
                     lead=float(genv.lead), model_sha256=cell.model_digest(tcfg.env.scene),
                     subgoal_clip=tcfg.subgoal_clip,
                     provenance={"init_policy": cfg.bundle, "init_policy_task": src.env_config.task,
                                 "train_config": {**configs.to_dict(tcfg), "sac": configs.to_dict(cfg.sac)},
                                 "note": "another task's actor and normaliser with this task's skill policy"})
    return bundle_lib.load(out / "start_bundle")


def _summary_row(kind: str, episode: int, env_steps: int, policy_dt: float, wall: float, **kw) -> dict:
    """One metrics.csv row; robot time is the training steps at the policy rate."""
    return {"kind": kind, "episode": episode, "env_steps": env_steps, "robot_time_s": env_steps * policy_dt,
            "wall_s": round(wall, 2), **kw}


_act_deterministic = jax.jit(lambda p, o: p.act(o))
_act_sample = jax.jit(lambda p, o, k: p.act(o, k, deterministic=False))


def evaluate(dep: deploy.Deployer, policy: Policy, starts: np.ndarray, limits: deploy.ActionLimits,
             max_steps: int | None, stop: Callable[[], None], progress: Callable[[str], None] = lambda s: None) -> dict:
    """The deterministic policy from every held-out start: success with its 95 % interval, mean
    time to insert, peak force (mean and max), outcomes. ``progress`` gets a line every quarter."""

    def actor(obs, step):
        stop()
        return np.asarray(_act_deterministic(policy, jnp.asarray(obs)))

    eps, t0 = [], time.perf_counter()
    every = max(1, len(starts) // 4)
    for i, p0 in enumerate(starts):
        eps.append(dep.run_episode(dep.start_joints(p0), max_steps, actor=actor, limits=limits).summary)
        if (i + 1) % every == 0 and i + 1 < len(starts):
            progress(f"  held-out {i + 1}/{len(starts)}: {sum(e['success'] for e in eps)} seated "
                     f"({time.perf_counter() - t0:.0f} s)")
    k = sum(e["success"] for e in eps)
    lo, hi = wilson_interval(k, len(eps))
    times = [e["time_to_insert_s"] for e in eps if e["time_to_insert_s"]]
    return {"eval_success": k / len(eps), "eval_success_lo": float(lo), "eval_success_hi": float(hi),
            "eval_time_s": float(np.mean(times)) if times else float("nan"),
            "eval_peak_force": float(np.mean([e["peak_force_n"] for e in eps])),
            "eval_peak_force_max": float(np.max([e["peak_force_n"] for e in eps])),
            "eval_outcomes": {o: sum(e["outcome"] == o for e in eps) for o in sorted({e["outcome"] for e in eps})}}


CSV_FIELDS = ("kind", "episode", "env_steps", "robot_time_s", "wall_s", "outcome", "return", "steps", "peak_force",
              "grad_steps", "learner_owed", "rejected_actions", "clipped_actions", "rate_limited_steps", "overruns",
              "critic_loss", "actor_loss", "alpha", "eval_success", "eval_success_lo", "eval_success_hi", "eval_time_s",
              "eval_peak_force", "eval_peak_force_max", "eval_outcomes")


def write_csv(path: pathlib.Path, history: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in history:
            w.writerow({k: (json.dumps(v) if isinstance(v, dict) else v) for k, v in r.items()})


def plot_curves(path: pathlib.Path, history: list[dict], title: str) -> None:
    """Held-out success (with its interval) and training return against robot time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ev = [r for r in history if r["kind"] == "eval"]
    tr = [r for r in history if r["kind"] == "train"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    if ev:
        t = [r["robot_time_s"] / 60 for r in ev]
        a.plot(t, [r["eval_success"] for r in ev], "o-")
        a.fill_between(t, [r["eval_success_lo"] for r in ev], [r["eval_success_hi"] for r in ev], alpha=0.2)
    a.set(xlabel="robot time [min] (training steps at 20 Hz)", ylabel="held-out success", ylim=(-0.02, 1.02))
    a.grid(alpha=0.3)
    if tr:
        b.plot([r["robot_time_s"] / 60 for r in tr], [r["return"] for r in tr], ".", alpha=0.4)
    b.set(xlabel="robot time [min]", ylabel="training episode return")
    b.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@dataclasses.dataclass
class RunResult:
    run_dir: pathlib.Path
    history: list[dict]
    stopped: bool
    """True when an operator stop ended the run (it is resumable)."""


def _install_signals(flag: threading.Event):
    """SIGTERM becomes an operator stop (Ctrl-C already is); returns a restore function."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def on_term(signum, frame):
        flag.set()
        raise OperatorStop(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, on_term)
    return lambda: signal.signal(signal.SIGTERM, old)


def run(cfg: RobotTrainConfig, out: pathlib.Path, resume: bool = False, log: Callable[[str], None] = print,
        robot: robots.Robot | None = None, command: dict | None = None) -> RunResult:
    """Train on the robot (see the module doc); ``robot`` replaces the one ``cfg`` names (tests
    pass a stand-in). Returns when the budget is spent or the operator stops the run (the
    learner saved: ``resume=True`` continues it)."""
    from hybrid_assembly.learning.loggers import Loggers

    out = pathlib.Path(out)
    if resume:
        b = bundle_lib.load(out / "start_bundle")
    else:
        if checkpoints.checkpoint_epochs(out):
            raise checkpoints.RunError(f"{out} already holds a run; resume it with --resume or choose another --out")
        out.mkdir(parents=True, exist_ok=True)
        b = start_bundle(cfg, out, log)
    env_cfg = b.world_config
    calib = robots.FixtureCalibration.load(pathlib.Path(cfg.fixture)) if cfg.fixture else None
    arm = robot if robot is not None else make_robot(cfg, b)
    dep = deploy.Deployer(b, arm, deploy.DeployConfig(fixture=calib, max_steps=cfg.max_steps))
    ep_len = cfg.max_steps or env_cfg.episode_length
    learner = Learner(cfg, b.policy, ep_len)
    limits = deploy.ActionLimits(cfg.max_action_change)
    mngr = checkpoints.manager(out, cfg.keep_checkpoints)
    history: list[dict] = []
    if resume:
        done = checkpoints.checkpoint_epochs(out)
        if not done:
            raise checkpoints.RunError(f"{out} has no checkpoint to resume from")
        state, meta = checkpoints.restore_tree(mngr, done[-1], jax.eval_shape(learner.init))
        history = meta["history"]
        log(f"resumed {out} at training episode {int(state.episodes)} ({int(state.env_steps)} robot steps)")
    else:
        (out / "config.json").write_text(json.dumps({"config": configs.to_dict(cfg), "command": command or {}}, indent=1))
        (out / RUN_MARKER).write_text(json.dumps({"bundle": cfg.bundle, "task": env_cfg.task}) + "\n")
        state = learner.init()
        if cfg.run:
            data, critic, note = prior_from_run(pathlib.Path(cfg.run), b.meta, learner.obs_size, learner.act_size,
                                                cfg.sac.hidden, cfg.replay_capacity - ep_len * 20)
            state = learner.with_prior(state, data, critic)
            log(f"from the simulation run: {note}")
    rewards = _step_rewards(env_cfg)
    loggers = Loggers(out)
    loggers.config(configs.to_dict(cfg))
    stop_flag = threading.Event()
    restore_signals = _install_signals(stop_flag)
    thread = _LearnerThread(learner, state) if cfg.learner == "thread" else None
    stop_file = out / STOP_FILE
    if stop_file.exists():
        stop_file.unlink()
    held_out = eval_starts(cfg, env_cfg)
    t0 = time.perf_counter() - (history[-1]["wall_s"] if history else 0.0)
    dt = env_cfg.policy_dt
    stopped = False
    metrics: dict = {}

    def check_stop():
        if stop_flag.is_set() or stop_file.exists():
            raise OperatorStop("stop file" if stop_file.exists() else "signal")

    def spent(s: LearnerState) -> bool:  # the run's budget: robot steps, or training episodes
        return int(s.env_steps) >= cfg.steps or (cfg.episodes is not None and int(s.episodes) >= cfg.episodes)

    def current() -> LearnerState:
        return thread.snapshot() if thread is not None else state

    def save(s: LearnerState):
        pol = learner.policy(s)
        if int(s.episodes) in mngr.all_steps():  # an operator stop right after a checkpoint: replace it
            mngr.delete(int(s.episodes))
        checkpoints.save_checkpoint(mngr, int(s.episodes), s, {"history": history, "config": configs.to_dict(cfg)},
                                    policy=jax.tree.map(lambda x: jnp.asarray(x)[None], pol))

    def run_eval(s: LearnerState):
        t_e = time.perf_counter()
        res = evaluate(dep, learner.policy(s), held_out, limits, cfg.max_steps, check_stop, log)
        row = _summary_row("eval", int(s.episodes), int(s.env_steps), dt, time.perf_counter() - t0, **res)
        history.append(row)
        loggers.scalars(int(s.env_steps), {k: v for k, v in res.items() if isinstance(v, float)})
        log(f"[eval] episode {int(s.episodes):4d}  robot {row['robot_time_s'] / 60:5.1f} min  held-out success "
            f"{res['eval_success']:.2f} [{res['eval_success_lo']:.2f}-{res['eval_success_hi']:.2f}] of "
            f"{len(held_out)}  time {res['eval_time_s']:.2f} s  peak {res['eval_peak_force']:.1f} N "
            f"(max {res['eval_peak_force_max']:.1f})  {res['eval_outcomes']}  ({time.perf_counter() - t_e:.0f} s)")

    try:
        if not any(r["kind"] == "eval" for r in history):
            log(f"robot train: {cfg.bundle} on {cfg.robot}, {env_cfg.task} cell (world {cfg.condition.name}), "
                f"{cfg.steps} steps, learner "
                f"{cfg.learner}, {cfg.updates_per_step:g} updates per step; evaluating the start policy on "
                f"{len(held_out)} held-out starts ...")
            run_eval(state)
        if thread is not None:
            thread.start()
        while True:
            s = current()
            n_ep = int(s.episodes)
            if spent(s):
                break
            if thread is not None and thread.error is not None:
                raise RuntimeError(f"the learner failed: {thread.error!r}") from thread.error
            pol = learner.policy(s)  # the newest published policy, for the whole episode
            base_key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed + 77), n_ep)

            def actor(obs, step, pol=pol, base_key=base_key):
                check_stop()
                return np.asarray(_act_sample(pol, jnp.asarray(obs), jax.random.fold_in(base_key, step)))

            p0 = start_poses(cfg, env_cfg, n_ep)
            t_ep = time.perf_counter()
            ep = dep.run_episode(dep.start_joints(p0), cfg.max_steps, actor=actor, limits=limits)
            tr = transitions(env_cfg, ep, rewards)
            if thread is not None:
                thread.add(tr)
            else:
                state = learner.add(state, tr)
                while learner.owed(state) >= cfg.update_chunk:
                    state, metrics = learner.learn(state)
            s = current()
            m = thread.last_metrics if thread is not None else metrics
            summ = ep.summary
            row = _summary_row("train", int(s.episodes), int(s.env_steps), dt, time.perf_counter() - t0,
                               outcome=summ["outcome"], steps=summ["steps"], peak_force=round(summ["peak_force_n"], 2),
                               grad_steps=int(s.sac.step), learner_owed=max(0, learner.owed(s)),
                               rejected_actions=summ["rejected_actions"], clipped_actions=summ["clipped_actions"],
                               rate_limited_steps=summ["rate_limited_steps"], overruns=summ["overruns"],
                               **{"return": round(float(np.sum(tr.reward)), 3)},
                               **{k: float(m[k]) for k in ("critic_loss", "actor_loss", "alpha") if k in m})
            history.append(row)
            loggers.scalars(int(s.env_steps), {"train/return": row["return"], "train/success": float(summ["success"]),
                                               "train/peak_force": summ["peak_force_n"]})
            log(f"episode {int(s.episodes):4d}  steps {int(s.env_steps):6d}/{cfg.steps}  robot "
                f"{row['robot_time_s'] / 60:5.1f} min  {summ['outcome']:<14} return {row['return']:7.1f}  peak "
                f"{summ['peak_force_n']:5.1f} N  grad steps {int(s.sac.step)}"
                + (f" (owed {row['learner_owed']})" if row["learner_owed"] else "")
                + (f"  guarded {summ['rejected_actions']}/{summ['clipped_actions']}/{summ['rate_limited_steps']}"
                   if summ["rate_limited_steps"] or summ["rejected_actions"] or summ["clipped_actions"] else "")
                + f"  ({time.perf_counter() - t_ep:.1f} s)")
            retract(arm, ep.q_targets, cfg.retract_speed, env_cfg.control_dt, dep.config.hard_force_limit)
            finished = spent(s)
            if cfg.eval_every and int(s.episodes) % cfg.eval_every == 0 and not finished:
                run_eval(s)
            if int(s.episodes) % cfg.checkpoint_every == 0 and not finished:
                save(s)
                write_csv(out / "metrics.csv", history)
        if thread is not None:
            thread.stop()
        s = current()
        run_eval(s)
        save(s)
    except KeyboardInterrupt as e:  # Ctrl-C, SIGTERM or the stop file: the arm is already stopped
        stopped = True
        arm.stop()
        if thread is not None:
            thread.stop()
        s = current()
        # Only whole training episodes are in the state: the one cut short left nothing behind.
        save(s)
        log(f"stopped by the operator ({e or 'Ctrl-C'}): the arm was stopped, the learner saved at training episode "
            f"{int(s.episodes)}; continue with --resume {out}")
    finally:
        if thread is not None:
            thread.stop()
        restore_signals()
        try:
            arm.close()
        finally:
            loggers.close()
            if history:
                write_csv(out / "metrics.csv", history)
                plot_curves(out / "curves.png", history, f"robot train: {pathlib.Path(cfg.bundle).name}, "
                                                          f"world {cfg.condition.name}")
    if not stopped:
        ev = [r for r in history if r["kind"] == "eval"]
        first, last = ev[0], ev[-1]
        log(f"held-out success: start {first['eval_success']:.2f} [{first['eval_success_lo']:.2f}-"
            f"{first['eval_success_hi']:.2f}] -> final {last['eval_success']:.2f} [{last['eval_success_lo']:.2f}-"
            f"{last['eval_success_hi']:.2f}] after {int(current().env_steps)} robot steps "
            f"({int(current().env_steps) * dt / 60:.1f} min of robot time, {history[-1]['wall_s'] / 60:.1f} min wall)")
    return RunResult(out, history, stopped)


def read_config(run_dir: pathlib.Path) -> RobotTrainConfig:
    """The config a robot-training run was started with."""
    f = pathlib.Path(run_dir) / "config.json"
    try:
        data = json.loads(f.read_text())["config"]
    except (OSError, json.JSONDecodeError, KeyError) as e:
        raise checkpoints.RunError(f"{f}: cannot read the run's config ({e})") from None
    return configs.from_dict(RobotTrainConfig, data, str(f))


def is_robot_run(run_dir: pathlib.Path) -> bool:
    return (pathlib.Path(run_dir) / RUN_MARKER).exists()


def export(run_dir: pathlib.Path, out: pathlib.Path | None = None, epoch: int | str = "last", log=print) -> pathlib.Path:
    """A robot run's policy as a bundle: the start bundle's settings (env, framework, skill,
    reference) with the checkpoint's actor and normaliser; ``epoch``: ``"last"`` or a training
    episode count with a checkpoint (0 is not kept: the start bundle is the initial policy)."""
    run_dir = pathlib.Path(run_dir)
    cfg = read_config(run_dir)
    ckpts = checkpoints.checkpoint_epochs(run_dir)
    if not ckpts:
        raise bundle_lib.BundleError(f"{run_dir} has no checkpoint to export yet")
    if epoch == "best":
        raise bundle_lib.BundleError("a robot run exports its last policy or a checkpointed episode, not 'best'")
    ep = ckpts[-1] if epoch == "last" else int(epoch)
    if ep not in ckpts:
        raise bundle_lib.BundleError(f"{run_dir} has no checkpoint of training episode {ep} (on disk: {ckpts})")
    start = bundle_lib.load(run_dir / "start_bundle")
    _, pols, pmeta = checkpoints.load_policies(run_dir, ep)
    policy = jax.tree.map(lambda x: x[0], pols)
    _, meta = checkpoints.checkpoint_meta(run_dir, ep)
    history = meta.get("history", [])
    ev = [r for r in history if r["kind"] == "eval" and r["episode"] == ep]
    out = pathlib.Path(out) if out else run_dir / "bundle"
    prov = dict(start.meta.get("provenance") or {})
    prov["robot_training"] = {"run_dir": str(run_dir), "episodes": ep, "robot_steps": int(pmeta["env_steps"]),
                              "robot": cfg.robot, "world": cfg.condition.name, "config": configs.to_dict(cfg),
                              "last_eval": ev[-1] if ev else None, "start_bundle": cfg.bundle}
    bundle_lib.write(out, env_config=start.env_config, framework=start.framework, subgoal_every=start.subgoal_every,
                     policy=policy, skill_policy=start.skill,
                     reference=None if start.reference is None else np.asarray(start.reference), provenance=prov,
                     lead=float(start.meta.get("lead", 1.0)), model_sha256=start.meta.get("model_sha256"),
                     subgoal_clip=start.subgoal_clip)
    log(f"exported {run_dir} (training episode {ep}, {int(pmeta['env_steps'])} robot steps) to {out}")
    return out
