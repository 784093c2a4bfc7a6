"""Sensor faults during deployment: every 2 ms reading is checked before the controller sees it.

A real cell delivers readings the simulator never does: a packet that did not arrive (the
same F/T reading again), a one-cycle spike, a non-finite value, an encoder that stops
updating. :class:`SensorGuard` gives each a defined reaction, so none reaches the controller
as an exception or an unbounded command:

==========================  ===========================================  =======================
fault                       detected as                                  reaction
==========================  ===========================================  =======================
non-finite reading          NaN or inf in joints, joint speeds or wrench  stop at once
stale reading (dropout)     the robot's reading stamp does not advance    hold the last good
                                                                          reading for up to
                                                                          ``max_stale_ticks``,
                                                                          then stop
wrench spike                a one-tick jump beyond ``spike_force`` /      keep the last good
                            ``spike_torque``                              reading; believe the
                                                                          jump once it persists
                                                                          ``max_spike_ticks``
                                                                          (the hard limit then
                                                                          acts on it)
frozen joint reading        joints repeat bit for bit for more than      stop
                            ``max_frozen_ticks`` while the commands
                            move by more than ``min_motion``
robot not following         a joint lags its command by more than         stop
                            ``max_joint_lag``
non-finite command          NaN or inf in what would be sent             stop (never sent)
==========================  ===========================================  =======================

Each checked tick returns bit codes for the episode log (:data:`CODES`) and, for a stop, the
reason, which ends the episode with outcome ``sensor_fault``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

CODES = {"stale": 16, "spike": 32, "nonfinite": 64, "joints": 128}
"""Fail-safe log bits of sensor faults (the controller's own are 1, 2, 4 and the hard limit 8)."""


@dataclasses.dataclass(frozen=True)
class SensorGuardConfig:
    """Thresholds of the deployment-side sensor checks (at the 500 Hz control rate)."""

    max_stale_ticks: int = 5
    """Ticks without a new reading (the robot's stamp unchanged) held before stopping (10 ms)."""
    spike_force: float = 25.0
    """A force change within one tick above this [N] is an outlier (contact builds up at most
    about 5 N per tick at the servos' stiffness and the controller's 1 mm lead)."""
    spike_torque: float = 2.5
    """The same for the torque [N m]."""
    max_spike_ticks: int = 3
    """Outliers in a row rejected before the new level is believed."""
    max_frozen_ticks: int = 25
    """Bit-identical joint readings in a row (with fresh stamps), while the commands move, before
    stopping (50 ms)."""
    min_motion: float = 1e-3
    """Commanded motion [rad, summed over the frozen ticks] that a live encoder must show."""
    max_joint_lag: float = 0.05
    """Largest |command - reading| of any joint [rad] before stopping (the servos track within
    a few mrad at the fail-safe's speeds)."""

    def __post_init__(self):
        for f in ("max_stale_ticks", "max_spike_ticks", "max_frozen_ticks"):
            if getattr(self, f) < 0:
                raise ValueError(f"{f} must be >= 0")
        for f in ("spike_force", "spike_torque", "max_joint_lag", "min_motion"):
            if not getattr(self, f) > 0:
                raise ValueError(f"{f} must be > 0")


@dataclasses.dataclass
class GuardResult:
    """One checked tick: the readings the controller may use, log bits and a stop reason."""

    q: np.ndarray
    qd: np.ndarray
    wrench: np.ndarray
    code: int = 0
    stop: str | None = None


class SensorGuard:
    """Per-episode state of the checks (see module doc); :meth:`reset` at each episode's start."""

    def __init__(self, config: SensorGuardConfig = SensorGuardConfig()):
        self.config = config
        self.counts = {k: 0 for k in CODES}
        self._stamp = self._good = self._last_q = None
        self._stale = self._spike = self._frozen = 0
        self._moved = 0.0

    def reset(self, q, qd, wrench, stamp=None) -> GuardResult:
        """The first readings of an episode (zeroing happens on these); ``stamp``: the robot's
        reading time stamp (None: the robot gives none, no dropout check)."""
        self.counts = {k: 0 for k in CODES}
        self._stale = self._spike = self._frozen = 0
        self._moved = 0.0
        self._stamp = stamp
        q, qd, w = (np.asarray(x, float) for x in (q, qd, wrench))
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(w))):
            self.counts["nonfinite"] += 1
            return GuardResult(q, qd, w, CODES["nonfinite"], "non-finite reading at the episode's start")
        self._good, self._last_q = w.copy(), q.copy()
        return GuardResult(q, qd, w)

    def check(self, q, qd, wrench, q_sent, q_sent_before, stamp=None) -> GuardResult:
        """Readings taken after sending ``q_sent`` (the command before it: ``q_sent_before``),
        with the robot's reading stamp (None: no dropout check)."""
        c = self.config
        q, qd, w = (np.asarray(x, float) for x in (q, qd, wrench))
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(w))):
            self.counts["nonfinite"] += 1
            which = [n for n, x in (("joints", q), ("joint speeds", qd), ("wrench", w)) if not np.all(np.isfinite(x))]
            return GuardResult(self._last_q, np.zeros_like(qd), self._good, CODES["nonfinite"],
                               f"non-finite {', '.join(which)} reading")
        code = 0
        # Dropout: no new packet. The last good readings stand in, for a while.
        if stamp is not None and self._stamp is not None and stamp == self._stamp:
            self._stale += 1
            self.counts["stale"] += 1
            if self._stale > c.max_stale_ticks:
                return GuardResult(self._last_q, qd, self._good, CODES["stale"],
                                   f"no new reading for {self._stale} ticks (dropout)")
            return GuardResult(self._last_q, qd, self._good, CODES["stale"])
        self._stale = 0
        self._stamp = stamp
        # Joints: a frozen encoder (bit-identical while the commands move) or a robot not following.
        step = float(np.max(np.abs(np.asarray(q_sent, float) - np.asarray(q_sent_before, float))))
        if np.array_equal(q, self._last_q):
            self._frozen += 1
            self._moved += step
        else:
            self._frozen, self._moved = 0, 0.0
        self._last_q = q.copy()
        if self._frozen > c.max_frozen_ticks and self._moved > c.min_motion:
            self.counts["joints"] += 1
            return GuardResult(q, qd, self._good, CODES["joints"],
                               f"joint reading frozen for {self._frozen} ticks while commanded {self._moved:.4f} rad")
        lag = float(np.max(np.abs(np.asarray(q_sent, float) - q)))
        if lag > c.max_joint_lag:
            self.counts["joints"] += 1
            return GuardResult(q, qd, self._good, CODES["joints"],
                               f"a joint lags its command by {lag:.3f} rad (limit {c.max_joint_lag})")
        # Wrench spikes: one-tick outliers are replaced by the last good reading.
        jump_f = float(np.linalg.norm(w[:3] - self._good[:3]))
        jump_t = float(np.linalg.norm(w[3:] - self._good[3:]))
        if jump_f > c.spike_force or jump_t > c.spike_torque:
            self._spike += 1
            self.counts["spike"] += 1
            if self._spike <= c.max_spike_ticks:
                return GuardResult(q, qd, self._good, CODES["spike"])
            code |= CODES["spike"]  # persisted: a real change, believed
        self._spike = 0
        self._good = w.copy()
        return GuardResult(q, qd, w, code)

    @staticmethod
    def command_ok(q_cmd) -> bool:
        return bool(np.all(np.isfinite(np.asarray(q_cmd, float))))
