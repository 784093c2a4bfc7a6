"""Sensor faults: the checks every 2 ms reading passes before the controller sees it, and the
faults the simulator can inject to exercise them.

A real cell delivers readings the simulator never does: a packet that did not arrive (the
same readings again), a one-cycle spike, a non-finite value, an encoder that stops updating.
:func:`guard_check` gives each a defined reaction, so none reaches the controller as an
exception or an unbounded command:

==========================  ===========================================  =======================
fault                       detected as                                  reaction
==========================  ===========================================  =======================
non-finite reading          NaN or inf in joints, joint speeds or wrench  stop at once
stale reading (dropout)     the reading is not fresh (the robot's stamp   hold the last good
                            did not advance)                              reading for up to
                                                                          ``max_stale_ticks``,
                                                                          then stop
wrench spike                a one-tick jump beyond ``spike_force`` /      keep the last good
                            ``spike_torque``                              reading; believe the
                                                                          jump once it persists
                                                                          ``max_spike_ticks``
                                                                          (the force limits then
                                                                          act on it)
frozen joint reading        one joint repeats bit for bit for more than   stop
                            ``max_frozen_ticks`` while its own commands
                            move by more than ``min_motion``
robot not following         a joint lags its command by more than         stop
                            ``max_joint_lag``
==========================  ===========================================  =======================

The checks are pure ``jnp`` functions over a :class:`GuardState`: the MJX env runs them inside
its jitted tick when fault injection is on (``InsertionConfig.sensor_faults``), and the CPU
deployment wrapper (:class:`hybrid_assembly.deployment.sensor_guard.SensorGuard`) runs the same
functions on every reading of the robot, so a reaction tested in one holds in the other.

:func:`inject` is the simulator's side: from the true readings and a key it draws dropouts,
spikes, NaN readings and a frozen joint at the rates of :class:`SensorFaultConfig`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

CODES = {"stale": 16, "spike": 32, "nonfinite": 64, "joints": 128}
"""Fail-safe log bits of sensor faults (the controller's own are 1, 2, 4 and the hard limit 8)."""

STOP_REASONS = ("", "nonfinite", "stale", "frozen", "lag")
"""``GuardOutput.stop`` indexes this: 0 is "no stop"."""


@dataclasses.dataclass(frozen=True)
class SensorGuardConfig:
    """Thresholds of the sensor checks (at the 500 Hz control rate)."""

    max_stale_ticks: int = 5
    """Ticks without a fresh reading held before stopping (10 ms)."""
    spike_force: float = 25.0
    """A force change within one tick above this [N] is an outlier (contact builds up at most
    about 5 N per tick at the servos' stiffness and the controller's 1 mm lead)."""
    spike_torque: float = 2.5
    """The same for the torque [N m]."""
    max_spike_ticks: int = 3
    """Outliers in a row rejected before the new level is believed."""
    max_frozen_ticks: int = 25
    """Bit-identical readings of one joint in a row (fresh packets), while its commands move,
    before stopping (50 ms)."""
    min_motion: float = 1e-3
    """Commanded motion of a joint [rad, summed over its frozen ticks] that a live encoder must show."""
    max_joint_lag: float = 0.05
    """Largest |command - reading| of any joint [rad] before stopping (the servos track within
    a few mrad at the fail-safe's speeds)."""

    def __post_init__(self):
        for f in ("max_stale_ticks", "max_spike_ticks", "max_frozen_ticks"):
            if getattr(self, f) < 0:
                raise ValueError(f"{f} must be >= 0, got {getattr(self, f)}")
        for f in ("spike_force", "spike_torque", "max_joint_lag", "min_motion"):
            if not getattr(self, f) > 0:
                raise ValueError(f"{f} must be > 0, got {getattr(self, f)}")


@struct.dataclass
class GuardState:
    """What the checks remember between ticks (one robot)."""

    good_wrench: jnp.ndarray  # (6,) last believed wrench reading
    last_q: jnp.ndarray  # (6,) last joint reading
    stale: jnp.ndarray  # int32 ticks in a row without a fresh reading
    spike: jnp.ndarray  # int32 outliers in a row
    frozen: jnp.ndarray  # (6,) int32 bit-identical readings in a row, per joint
    moved: jnp.ndarray  # (6,) commanded motion over each joint's frozen ticks [rad]
    counts: jnp.ndarray  # (4,) int32 ticks with each fault, in the order of CODES

    @classmethod
    def start(cls, q, wrench) -> GuardState:
        """The state after an episode's first (finite) readings."""
        z6 = jnp.zeros(6, jnp.int32)
        return cls(good_wrench=jnp.asarray(wrench, jnp.float32), last_q=jnp.asarray(q, jnp.float32),
                   stale=jnp.zeros((), jnp.int32), spike=jnp.zeros((), jnp.int32), frozen=z6,
                   moved=jnp.zeros(6), counts=jnp.zeros(4, jnp.int32))


@struct.dataclass
class GuardOutput:
    """One checked tick: the readings the controller may use, the log bits and a stop."""

    state: GuardState
    q: jnp.ndarray
    qd: jnp.ndarray
    wrench: jnp.ndarray
    code: jnp.ndarray  # int32 bits of CODES seen this tick
    stop: jnp.ndarray  # int32 index into STOP_REASONS (0: go on)
    lag: jnp.ndarray  # largest |command - reading| this tick [rad] (for the stop message)
    held: jnp.ndarray  # bool: ``q`` is the last good joint reading, not this tick's
    replaced: jnp.ndarray  # bool: ``wrench`` is the last good wrench, not this tick's
    believed: jnp.ndarray  # bool: this tick's wrench is the new last good one
    live: jnp.ndarray  # bool: this tick's joints are the new last reading


def finite(q, qd, wrench) -> jnp.ndarray:
    """Whether all readings are finite (the check of an episode's first reading)."""
    return jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qd)) & jnp.all(jnp.isfinite(wrench))


def guard_check(cfg: SensorGuardConfig, gs: GuardState, q, qd, wrench, fresh, q_sent, q_sent_before) -> GuardOutput:
    """Check readings taken after sending ``q_sent`` (the command before it: ``q_sent_before``).

    ``fresh`` is False when no new packet arrived (the robot's stamp did not advance, or an
    injected dropout). The checks run in the module table's order and the first that stops
    decides; a stop hands back the last good readings (joint speeds zeroed on a non-finite one).
    """
    q, qd, wrench = (jnp.asarray(x, jnp.float32) for x in (q, qd, wrench))
    q_sent, q_sent_before = jnp.asarray(q_sent, jnp.float32), jnp.asarray(q_sent_before, jnp.float32)
    i32 = lambda x: jnp.asarray(x, jnp.int32)  # noqa: E731
    ok = finite(q, qd, wrench)
    stale_now = ok & ~fresh
    live = ok & fresh  # readings the joint and wrench checks look at
    # Dropout: the last good readings stand in, for a while.
    stale = jnp.where(live, 0, gs.stale + i32(stale_now))
    stale_stop = stale_now & (stale > cfg.max_stale_ticks)
    # Joints: a frozen encoder (bit-identical while its commands move) or a robot not following.
    step = jnp.abs(q_sent - q_sent_before)
    same = q == gs.last_q
    frozen = jnp.where(live, jnp.where(same, gs.frozen + 1, 0), gs.frozen)
    moved = jnp.where(live, jnp.where(same, gs.moved + step, 0.0), gs.moved)
    frozen_stop = live & jnp.any((frozen > cfg.max_frozen_ticks) & (moved > cfg.min_motion))
    lag = jnp.max(jnp.abs(q_sent - q))
    lag_stop = live & ~frozen_stop & (lag > cfg.max_joint_lag)
    joints_stop = frozen_stop | lag_stop
    # Wrench spikes: one-tick outliers are replaced by the last good reading.
    jump_f = jnp.linalg.norm(wrench[:3] - gs.good_wrench[:3])
    jump_t = jnp.linalg.norm(wrench[3:] - gs.good_wrench[3:])
    outlier = live & ~joints_stop & ((jump_f > cfg.spike_force) | (jump_t > cfg.spike_torque))
    spike = jnp.where(outlier, gs.spike + 1, 0)
    rejected = outlier & (spike <= cfg.max_spike_ticks)
    # A persisting jump is believed and the count starts again; stale or stopped ticks keep it.
    spike = jnp.where(live & ~joints_stop, jnp.where(rejected, spike, 0), gs.spike)
    believe = live & ~joints_stop & ~rejected
    good_wrench = jnp.where(believe, wrench, gs.good_wrench)
    last_q = jnp.where(live, q, gs.last_q)

    stop = jnp.select([~ok, stale_stop, frozen_stop, lag_stop], [i32(1), i32(2), i32(3), i32(4)], i32(0))
    hold_q = ~ok | stale_now  # readings replaced by the last good ones
    q_out = jnp.where(hold_q, gs.last_q, q)
    qd_out = jnp.where(~ok, jnp.zeros_like(qd), qd)
    replaced = hold_q | rejected | joints_stop
    w_out = jnp.where(replaced, gs.good_wrench, wrench)
    flags = jnp.stack([stale_now, outlier, ~ok, joints_stop])
    code = jnp.sum(jnp.where(flags, jnp.asarray([CODES[k] for k in CODES], jnp.int32), 0))
    new = GuardState(good_wrench=good_wrench, last_q=last_q, stale=stale, spike=spike, frozen=frozen,
                     moved=moved, counts=gs.counts + flags.astype(jnp.int32))
    return GuardOutput(state=new, q=q_out, qd=qd_out, wrench=w_out, code=code, stop=stop, lag=lag, held=hold_q,
                       replaced=replaced, believed=believe, live=live)


# ----------------------------------------------------------------------------- injection


@dataclasses.dataclass(frozen=True)
class SensorFaultConfig:
    """Sensor faults the MJX env injects into the readings its controller sees (all off by
    default; with all rates 0 the env's tick is the plain one, without the checks)."""

    dropout_prob: float = 0.0
    """Per-tick probability that a dropout starts: the readings repeat, not fresh."""
    dropout_ticks: int = 3
    """Ticks one dropout lasts."""
    spike_prob: float = 0.0
    """Per-tick probability of a one-tick wrench spike."""
    spike_force: float = 100.0
    """Size of a spike's force [N], in a random direction."""
    spike_torque: float = 5.0
    """Size of a spike's torque [N m], in a random direction."""
    nan_prob: float = 0.0
    """Per-tick probability that the wrench reading is NaN."""
    freeze_prob: float = 0.0
    """Per-episode probability that one joint's encoder freezes (at a uniformly drawn tick of
    the episode, on a uniformly drawn joint; it stays frozen)."""

    def __post_init__(self):
        for f in ("dropout_prob", "spike_prob", "nan_prob", "freeze_prob"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"sensor_faults.{f} must be in [0, 1], got {v}")
        if self.dropout_ticks < 1:
            raise ValueError(f"sensor_faults.dropout_ticks must be >= 1, got {self.dropout_ticks}")
        if self.spike_force < 0 or self.spike_torque < 0:
            raise ValueError("sensor_faults.spike_force and spike_torque must be >= 0")

    @property
    def enabled(self) -> bool:
        """Whether any fault is injected (then the env runs the checks in its tick)."""
        return any(getattr(self, f) > 0 for f in ("dropout_prob", "spike_prob", "nan_prob", "freeze_prob"))


@struct.dataclass
class FaultState:
    """The simulated sensor's fault state and the controller-side checks of one env."""

    guard: GuardState
    rates: jnp.ndarray  # (3,) this episode's per-tick dropout, spike and NaN probabilities
    dropout_ticks: jnp.ndarray  # int32 ticks one dropout lasts
    last_q: jnp.ndarray  # (6,) last delivered joint reading (repeated in a dropout)
    last_qd: jnp.ndarray  # (6,)
    last_wrench: jnp.ndarray  # (6,) last delivered raw wrench reading
    dropout_left: jnp.ndarray  # int32 ticks of the current dropout still to come
    freeze_joint: jnp.ndarray  # int32 joint whose encoder freezes (-1: none this episode)
    freeze_tick: jnp.ndarray  # int32 episode tick at which it freezes
    frozen_value: jnp.ndarray  # float the frozen joint reads from then on
    q_sent_before: jnp.ndarray  # (6,) the command sent before the last one
    tick: jnp.ndarray  # int32 ticks since reset
    stopped: jnp.ndarray  # bool: the checks stopped the arm (latched)
    code: jnp.ndarray  # int32 bits of CODES seen since the last policy step
    reason: jnp.ndarray  # int32 STOP_REASONS index of the stop (0: none)

    @classmethod
    def start(cls, cfg: SensorFaultConfig, key, q, qd, raw_wrench, episode_ticks: int) -> FaultState:
        """The state at reset: a clean first reading, the config's rates, and this episode's
        frozen joint drawn (a test may replace the rates or the frozen joint of one env)."""
        k_f, k_j, k_t = jax.random.split(key, 3)
        freezes = jax.random.uniform(k_f) < cfg.freeze_prob
        joint = jnp.where(freezes, jax.random.randint(k_j, (), 0, 6), -1)
        q = jnp.asarray(q, jnp.float32)
        rates = jnp.asarray([cfg.dropout_prob, cfg.spike_prob, cfg.nan_prob], jnp.float32)
        return cls(guard=GuardState.start(q, raw_wrench), rates=rates,
                   dropout_ticks=jnp.asarray(cfg.dropout_ticks, jnp.int32), last_q=q, last_qd=jnp.asarray(qd, jnp.float32),
                   last_wrench=jnp.asarray(raw_wrench, jnp.float32), dropout_left=jnp.zeros((), jnp.int32),
                   freeze_joint=joint.astype(jnp.int32), freeze_tick=jax.random.randint(k_t, (), 0, episode_ticks),
                   frozen_value=jnp.zeros(()), q_sent_before=q, tick=jnp.zeros((), jnp.int32),
                   stopped=jnp.zeros((), bool), code=jnp.zeros((), jnp.int32), reason=jnp.zeros((), jnp.int32))


def inject(cfg: SensorFaultConfig, fs: FaultState, key, q, qd, raw_wrench):
    """The readings a faulty sensor delivers this tick, from the true ones, at the episode's
    rates (``fs.rates``, from ``cfg`` at reset; ``cfg`` gives the spike sizes).

    Returns ``(fault_state, q, qd, raw_wrench, fresh)``; the fault state's ``tick`` advances.
    """
    k_d, k_s, k_dir, k_n = jax.random.split(key, 4)
    q, qd, w = (jnp.asarray(x, jnp.float32) for x in (q, qd, raw_wrench))
    # A frozen encoder: from its tick on, one joint reads the value it had then.
    at_freeze = (fs.tick == fs.freeze_tick) & (fs.freeze_joint >= 0)
    frozen_value = jnp.where(at_freeze, q[jnp.maximum(fs.freeze_joint, 0)], fs.frozen_value)
    is_frozen = (jnp.arange(6) == fs.freeze_joint) & (fs.tick >= fs.freeze_tick)
    q = jnp.where(is_frozen, frozen_value, q)
    # A wrench spike (one tick) or a NaN reading.
    spike = jax.random.uniform(k_s) < fs.rates[1]
    dirs = jax.random.normal(k_dir, (2, 3))
    dirs = dirs / jnp.linalg.norm(dirs, axis=-1, keepdims=True)
    w = w + jnp.where(spike, jnp.concatenate([cfg.spike_force * dirs[0], cfg.spike_torque * dirs[1]]), 0.0)
    w = jnp.where(jax.random.uniform(k_n) < fs.rates[2], jnp.nan, w)
    # A dropout: the last delivered readings again, not fresh.
    starts = (fs.dropout_left == 0) & (jax.random.uniform(k_d) < fs.rates[0])
    left = jnp.where(starts, fs.dropout_ticks, fs.dropout_left)
    stale = left > 0
    q = jnp.where(stale, fs.last_q, q)
    qd = jnp.where(stale, fs.last_qd, qd)
    w = jnp.where(stale, fs.last_wrench, w)
    fs = fs.replace(last_q=q, last_qd=qd, last_wrench=w, dropout_left=jnp.maximum(left - 1, 0),
                    frozen_value=frozen_value, tick=fs.tick + 1)
    return fs, q, qd, w, ~stale
