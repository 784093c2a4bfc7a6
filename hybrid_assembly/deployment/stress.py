"""Deployment under conditions harder than training (``hybrid-assembly deploy stress``).

Each condition changes the simulated cell, not what the policy believes about it: the bundle
is deployed unchanged (its own model, gains and fixture pose) on a UR3e in native MuJoCo whose
world differs from training in one way:

* ``nominal``: the training distribution (the reference row);
* ``wide_starts``: start poses from 1.5 x the training range (x, z +-15 mm, theta +-9 deg);
* ``tight_clearance``: the fit narrowed to half the clearance the bundle was trained on (the L
  insertion: 0.5 mm of 1 mm; HDMI: 0.2 mm of 0.4 mm);
* ``shifted_fixture``: the fixture 2 mm further along x than the robot believes (a
  calibration error; ``deploy run --fixture`` is how a measured pose reaches the robot);
* ``biased_sensor``: the F/T reading drifts by 3 N along z and 0.1 N m about y after it was
  zeroed (a warm sensor);
* ``faulty_link``: 1 % of the 2 ms packets start a 2-tick dropout (the previous readings and
  stamp again) and 0.5 % of the F/T readings carry a 100 N spike; the wrapper's sensor checks
  (:mod:`hybrid_assembly.robot.sensor_faults`) hold the dropouts and reject the spikes.

Every condition runs the same start poses (drawn from the condition's range) for every
bundle, so rows compare policies; the table has success, time to insert and peak force.
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib

import numpy as np

from hybrid_assembly.deployment import bundle as bundle_lib
from hybrid_assembly.deployment import deploy, robots
from hybrid_assembly.envs import insertion as env_lib


@dataclasses.dataclass(frozen=True)
class Condition:
    """One way the cell differs from training."""

    name: str
    doc: str
    start_scale: float = 1.0
    """Start-range multiplier."""
    clearance_scale: float = 1.0
    """The world's clearance as a multiple of the bundle's (the task's fit, whatever it is)."""
    fixture_shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Where the world's fixture is, relative to where the robot believes it [m, base frame]."""
    sensor_bias: tuple[float, ...] = (0.0,) * 6
    """Added to every reading after the first (sensor frame, N and N m)."""
    dropout_prob: float = 0.0
    """Per-tick probability that a 2-tick dropout of the readings starts."""
    spike_prob: float = 0.0
    """Per-tick probability of a 100 N spike on the force reading (random direction)."""


CONDITIONS = (
    Condition("nominal", "the training distribution"),
    Condition("wide_starts", "starts from 1.5 x the training range", start_scale=1.5),
    Condition("tight_clearance", "half the trained clearance (L: 0.5 mm of 1 mm)", clearance_scale=0.5),
    Condition("shifted_fixture", "fixture 2 mm along x from where the robot believes", fixture_shift=(0.002, 0.0, 0.0)),
    Condition("biased_sensor", "F/T drift of 3 N (z) and 0.1 N m (y) after zeroing",
              sensor_bias=(0.0, 0.0, 3.0, 0.0, 0.1, 0.0)),
    Condition("faulty_link", "2-tick dropouts at 1 % and 100 N spikes at 0.5 % of the ticks", dropout_prob=0.01,
              spike_prob=0.005),
)
"""The conditions of ``deploy stress``, in table order."""


class _DriftingMuJoCo(robots.MuJoCoRobot):
    """The simulated UR3e whose F/T reading drifts by ``bias`` after the zeroing reading."""

    def __init__(self, model, bias, realtime: bool = False):
        super().__init__(model, realtime=realtime)
        self.bias, self._fresh = np.asarray(bias, float), True

    def reset(self, q0):
        super().reset(q0)
        self._fresh = True

    def read_wrench(self):
        w = super().read_wrench()
        if self._fresh:  # the reading the wrapper zeroes against
            self._fresh = False
            return w
        return w + self.bias


class _FaultyLinkMuJoCo(robots.MuJoCoRobot):
    """The simulated UR3e whose readings arrive over a faulty link: dropouts repeat the last
    packet (stamp included), spikes add 100 N to one force reading. The first reading of an
    episode (the zeroing one) is clean; the faults are drawn from ``seed``."""

    DROPOUT_TICKS = 2
    SPIKE_N = 100.0

    def __init__(self, model, dropout_prob: float, spike_prob: float, seed: int = 0, realtime: bool = False):
        super().__init__(model, realtime=realtime)
        self.dropout_prob, self.spike_prob = dropout_prob, spike_prob
        self.rng = np.random.default_rng(seed)
        self._packet, self._left = None, 0

    def reset(self, q0):
        super().reset(q0)
        q, qd = super().read_joints()
        self._packet, self._left = (q, qd, super().read_wrench(), float(self.data.time)), 0

    def send_joint_targets(self, q):
        super().send_joint_targets(q)
        if self._left == 0 and self.rng.random() < self.dropout_prob:
            self._left = self.DROPOUT_TICKS
        if self._left > 0:  # no new packet this tick
            self._left -= 1
            return
        q_now, qd = super().read_joints()
        w = super().read_wrench()
        if self.rng.random() < self.spike_prob:
            d = self.rng.normal(size=3)
            w = w + np.concatenate([self.SPIKE_N * d / np.linalg.norm(d), np.zeros(3)])
        self._packet = (q_now, qd, w, float(self.data.time))

    def read_joints(self):
        return self._packet[0].copy(), self._packet[1].copy()

    def read_wrench(self):
        return self._packet[2].copy()

    def read_stamp(self):
        return self._packet[3]


def world_for(b: bundle_lib.Bundle, cond: Condition, seed: int = 0, realtime: bool = False) -> robots.MuJoCoRobot:
    """The simulated robot of ``cond``: the bundle's cell with ``cond``'s changes. The robot's
    belief stays the bundle's (its model's fixture pose, a zeroed sensor), so a moved fixture
    is a calibration error and a drift an unmodelled bias. ``realtime``: paced at the servo
    rate (:class:`~hybrid_assembly.deployment.robots.MuJoCoRobot`)."""
    cfg = b.world_config
    if cond.clearance_scale != 1.0:
        cfg = dataclasses.replace(cfg, scene=dataclasses.replace(cfg.scene, clearance=cfg.scene.clearance * cond.clearance_scale))
    model = env_lib.InsertionEnv(cfg).mj_model
    if any(cond.fixture_shift):
        model.body_pos[model.body("fixture").id] += np.asarray(cond.fixture_shift)
    if cond.dropout_prob > 0 or cond.spike_prob > 0:
        return _FaultyLinkMuJoCo(model, cond.dropout_prob, cond.spike_prob, seed, realtime=realtime)
    if any(cond.sensor_bias):
        return _DriftingMuJoCo(model, cond.sensor_bias, realtime=realtime)
    return robots.MuJoCoRobot(model, realtime=realtime)


def conditions_named(names) -> tuple[Condition, ...]:
    """The conditions of these names, in their order (every condition for none); raises
    ``ValueError`` naming the unknown ones."""
    known = {c.name: c for c in CONDITIONS}
    unknown = [c for c in names if c not in known]
    if unknown:
        raise ValueError(f"unknown condition(s) {unknown}; choose from {list(known)}")
    return tuple(known[c] for c in names) or CONDITIONS


def load_bundles(paths) -> dict[str, bundle_lib.Bundle]:
    """Label (:func:`hybrid_assembly.deployment.bundle.label`) -> loaded bundle, in order; raises
    ``ValueError`` when two labels clash (the label names the table's rows and the log folders)."""
    labels = [bundle_lib.label(p) for p in paths]
    if len(set(labels)) != len(labels):
        raise ValueError(f"bundles need distinct folder names, got {labels}")
    return {lab: bundle_lib.load(p) for lab, p in zip(labels, paths)}


def start_poses(env_cfg, cond: Condition, n: int, seed: int) -> np.ndarray:
    cfg = dataclasses.replace(env_cfg, start_range=tuple(cond.start_scale * np.asarray(env_cfg.start_range)))
    return deploy.sample_start_poses(cfg, n, seed)


def run(bundles: dict[str, bundle_lib.Bundle], episodes: int, out: pathlib.Path, conditions=CONDITIONS, seed: int = 0,
        max_steps: int | None = None, log=print) -> list[dict]:
    """Every bundle under every condition, ``episodes`` each; writes ``out/stress.csv`` (one row
    per episode), ``out/stress.md`` (the table) and the episode logs and reports under
    ``out/<bundle>/<condition>/``. Returns the table's rows."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    per_episode, table = [], []
    for label, b in bundles.items():
        dep = deploy.Deployer(b)
        for cond in conditions:
            dep.robot = world_for(b, cond, seed)
            starts = start_poses(b.env_config, cond, episodes, seed)
            log(f"{label} / {cond.name} ({cond.doc}): {episodes} episode(s)")
            summary = deploy.run_episodes(dep, starts, out / label / cond.name, max_steps=max_steps,
                                          meta={"bundle": label, "condition": cond.name}, log=lambda s: None)
            eps = summary["episodes"]
            for e in eps:
                per_episode.append({"bundle": label, "condition": cond.name, "episode": e["episode"],
                                    "outcome": e["outcome"], "success": e["success"],
                                    "time_to_insert_s": e["time_to_insert_s"], "peak_force_n": e["peak_force_n"]})
            times = [e["time_to_insert_s"] for e in eps if e["time_to_insert_s"] is not None]
            row = {"bundle": label, "condition": cond.name, "episodes": len(eps),
                   "success_rate": float(np.mean([e["success"] for e in eps])),
                   "time_to_insert_s": float(np.mean(times)) if times else None,
                   "peak_force_n": float(np.mean([e["peak_force_n"] for e in eps])),
                   "max_peak_force_n": float(np.max([e["peak_force_n"] for e in eps])),
                   "outcomes": {o: sum(e["outcome"] == o for e in eps) for o in sorted({e["outcome"] for e in eps})}}
            table.append(row)
            t = f"{row['time_to_insert_s']:.2f} s" if row["time_to_insert_s"] is not None else "-"
            log(f"  success {row['success_rate']:.0%}, time to insert {t}, peak force {row['peak_force_n']:.1f} N "
                f"(max {row['max_peak_force_n']:.1f}), {row['outcomes']}")
    with open(out / "stress.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(per_episode[0]))
        w.writeheader()
        w.writerows(per_episode)
    (out / "stress.md").write_text(markdown(table) + "\n")
    return table


def markdown(table: list[dict]) -> str:
    docs = {c.name: c.doc for c in CONDITIONS}
    lines = ["| policy | condition | success | time to insert [s] | peak force, mean / max [N] | outcomes |",
             "|---|---|---|---|---|---|"]
    for r in table:
        t = f"{r['time_to_insert_s']:.2f}" if r["time_to_insert_s"] is not None else "-"
        outcomes = ", ".join(f"{k} {v}" for k, v in r["outcomes"].items())
        lines.append(f"| {r['bundle']} | {r['condition']} ({docs.get(r['condition'], '')}) | "
                     f"{100 * r['success_rate']:.0f} % | {t} | {r['peak_force_n']:.1f} / {r['max_peak_force_n']:.1f} | "
                     f"{outcomes} |")
    return "\n".join(lines)
