"""How few solver iterations the L-insertion contacts need: measured, not guessed.

Replays the joint-servo targets of two contact-rich scripted rollouts (the straight line
jammed into the lip, and the insertion pressed 1 mm into its seat; both recorded from the MJX
env with the force fail-safe lifted) open-loop in native MuJoCo under each solver setting,
and compares with a converged reference (100 iterations, 50 line-search iterations):

* ``pen_mm``: deepest penetration seen (negative contact distance),
* ``force_rms_n``: RMS difference of the flange force sensor from the reference,
* ``pose_mm``: largest difference of the part position from the reference,
* ``stable``: no NaN and no warning.

Run: ``python benchmarks/solver_sweep.py [--out benchmarks/solver_sweep.csv]`` (CPU, about a
minute). The chosen default is recorded in ``envs/l_insertion/scene.py`` (SceneConfig).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import pathlib

import mujoco
import numpy as np
from hybrid_assembly.envs.l_insertion import scene

import hybrid_assembly  # noqa: F401
from hybrid_assembly import envs
from hybrid_assembly.sim import scripted

SETTINGS = [(1, 1), (1, 3), (2, 3), (2, 6), (3, 6), (4, 6), (6, 10), (10, 20), (100, 50)]


def record_controls() -> tuple[np.ndarray, list[np.ndarray]]:
    env, s0, logs = scripted.contact_rich_logs(noise=False)
    ctrls = [np.repeat(logs[k]["ctrl"], env.config.n_substeps, axis=0) for k in ("straight", "insertion")]  # per tick
    return np.asarray(s0.pipeline_state.data.qpos), ctrls


def replay(cfg: scene.SceneConfig, q0: np.ndarray, ctrl: np.ndarray):
    m = scene.build_model(cfg)
    d = mujoco.MjData(m)
    d.qpos[:], d.ctrl[:] = q0, ctrl[0]
    mujoco.mj_forward(m, d)
    sid = m.site("part").id
    force, pos, pen = [], [], 0.0
    for u in ctrl:
        d.ctrl[:] = u
        mujoco.mj_step(m, d)
        force.append(d.sensordata[:3].copy())
        pos.append(d.site_xpos[sid].copy())
        if d.ncon:
            pen = max(pen, -min(d.contact[i].dist for i in range(d.ncon)))
    stable = bool(np.isfinite(d.qpos).all()) and not any(w.number for w in d.warning)
    return np.array(force), np.array(pos), pen, stable


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("benchmarks/solver_sweep.csv"))
    args = ap.parse_args()
    q0, ctrls = record_controls()
    base = envs.default_config("l_insertion").scene
    ref = [replay(dataclasses.replace(base, iterations=100, ls_iterations=50), q0, c) for c in ctrls]
    rows = []
    for it, ls in SETTINGS:
        cfg = dataclasses.replace(base, iterations=it, ls_iterations=ls)
        for name, c, r in zip(("straight_jam", "insertion_pressed"), ctrls, ref):
            f, p, pen, stable = replay(cfg, q0, c)
            rows.append({"iterations": it, "ls_iterations": ls, "rollout": name, "pen_mm": round(pen * 1e3, 4),
                         "force_rms_n": round(float(np.sqrt(np.mean((f - r[0]) ** 2))), 4),
                         "force_peak_ref_n": round(float(np.abs(r[0]).max()), 2),
                         "pose_mm": round(float(np.abs(p - r[1]).max() * 1e3), 4), "stable": stable})
            print(rows[-1])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
