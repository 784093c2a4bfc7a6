"""Sensor faults during deployment: every 2 ms reading is checked before the controller sees it.

:class:`SensorGuard` runs the checks of :mod:`hybrid_assembly.robot.sensor_faults` (the same
``jnp`` functions the MJX env runs in its tick when fault injection is on) on the robot's
readings, and turns their verdicts into the deploy log's bit codes (:data:`CODES`) and, for a
stop, a sentence, which ends the episode with outcome ``sensor_fault``. The faults and their
reactions (hold, reject, stop) are tabled in that module's docstring. A non-finite command is
checked here too (:meth:`SensorGuard.command_ok`): it is never sent.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from hybrid_assembly.robot import sensor_faults as sf
from hybrid_assembly.robot.sensor_faults import CODES, SensorGuardConfig

__all__ = ["CODES", "GuardResult", "SensorGuard", "SensorGuardConfig"]


@dataclasses.dataclass
class GuardResult:
    """One checked tick: the readings the controller may use, log bits and a stop reason."""

    q: np.ndarray
    qd: np.ndarray
    wrench: np.ndarray
    code: int = 0
    stop: str | None = None


def _finite(*xs) -> bool:
    """Whether every reading is finite (:func:`hybrid_assembly.robot.sensor_faults.finite`, in numpy
    on the robot's side of every tick)."""
    return all(bool(np.all(np.isfinite(x))) for x in xs)


class SensorGuard:
    """Per-episode state of the checks; :meth:`reset` at each episode's start."""

    def __init__(self, config: SensorGuardConfig | None = None):
        self.config = config = config if config is not None else SensorGuardConfig()
        self.counts = {k: 0 for k in CODES}
        self._state: sf.GuardState | None = None
        self._stamp = None
        self._good = self._last_q = None  # the last good readings at the robot's precision
        self._check = jax.jit(lambda gs, q, qd, w, fresh, q_sent, q_before:
                              sf.guard_check(config, gs, q, qd, w, fresh, q_sent, q_before))

    def reset(self, q, qd, wrench, stamp=None) -> GuardResult:
        """The first readings of an episode (zeroing happens on these); ``stamp``: the robot's
        reading time stamp (None: the robot gives none, no dropout check)."""
        self.counts = {k: 0 for k in CODES}
        self._stamp = stamp
        q, qd, w = (np.asarray(x, float) for x in (q, qd, wrench))
        if not _finite(q, qd, w):
            self.counts["nonfinite"] += 1
            self._state = None
            return GuardResult(q, qd, w, CODES["nonfinite"], "non-finite reading at the episode's start")
        self._state = sf.GuardState.start(q, w)
        self._good, self._last_q = w.copy(), q.copy()
        return GuardResult(q, qd, w)

    def check(self, q, qd, wrench, q_sent, q_sent_before, stamp=None) -> GuardResult:
        """Readings taken after sending ``q_sent`` (the command before it: ``q_sent_before``),
        with the robot's reading stamp (None: no dropout check)."""
        if self._state is None:
            raise RuntimeError("SensorGuard.check before a successful reset")
        fresh = stamp is None or self._stamp is None or stamp != self._stamp
        q, qd, w = (np.asarray(x, float) for x in (q, qd, wrench))
        f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
        out = self._check(self._state, f32(q), f32(qd), f32(w), np.bool_(fresh), f32(q_sent), f32(q_sent_before))
        self._state = out.state
        out = jax.device_get(out)  # one transfer for every verdict below
        if fresh and _finite(q, qd, w):
            self._stamp = stamp
        code, stop = int(out.code), int(out.stop)
        for k, bit in CODES.items():
            self.counts[k] += int(bool(code & bit))
        # The checks decide in float32; what passes through keeps the robot's float64 readings.
        q_out = self._last_q if bool(out.held) else q
        qd_out = np.zeros_like(qd) if stop == sf.STOP_REASONS.index("nonfinite") else qd
        w_out = self._good if bool(out.replaced) else w
        if bool(out.believed):
            self._good = w.copy()
        if bool(out.live):
            self._last_q = q.copy()
        return GuardResult(q_out.copy(), qd_out, w_out.copy(), code, self._message(stop, q, qd, w, out))

    def _message(self, stop: int, q, qd, w, out: sf.GuardOutput) -> str | None:
        reason = sf.STOP_REASONS[stop]
        if not reason:
            return None
        gs = out.state
        if reason == "nonfinite":
            which = [n for n, x in (("joints", q), ("joint speeds", qd), ("wrench", w)) if not np.all(np.isfinite(x))]
            return f"non-finite {', '.join(which)} reading"
        if reason == "stale":
            return f"no new reading for {int(gs.stale)} ticks (dropout)"
        if reason == "frozen":
            frozen, moved = np.asarray(gs.frozen), np.asarray(gs.moved)
            j = int(np.argmax(np.where(moved > self.config.min_motion, frozen, -1)))
            return f"joint {j} reading frozen for {int(frozen[j])} ticks while commanded {float(moved[j]):.4f} rad"
        return f"a joint lags its command by {float(out.lag):.3f} rad (limit {self.config.max_joint_lag})"

    @staticmethod
    def command_ok(q_cmd) -> bool:
        return bool(np.all(np.isfinite(np.asarray(q_cmd, float))))
