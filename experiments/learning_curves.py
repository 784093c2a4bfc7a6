"""The paper's Results 1 and 2: SAC learning curves under combined learning (Fig. 4).

* Result 1: action spaces P-9, P-14, P-19, P-24, each with CL (HGCIL + SAC) and with vanilla
  RL (SAC tracking ``p_h`` with no trajectory learning).
* Result 2: the trajectory frameworks with SAC on P-14: HGCIL, GCBC-relabeling, BC and a
  recorded trajectory.

Each is a sweep (:mod:`hybrid_assembly.learning.sweep`, so an interrupted experiment resumes) with
``seeds`` vmapped seeds per variant. Outputs: ``curves.png`` (evaluation return and success
against env steps and against wall-clock, smoothed with an exponential moving average as in
Fig. 4, mean over seeds with the seed range shaded), ``curves.csv`` (every evaluation of every
seed, raw and smoothed), ``final.csv`` (success rate at the end per variant) and the sweep's
``results.csv`` / ``summary.png``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import pathlib
from collections.abc import Callable

import numpy as np

from hybrid_assembly.learning import sweep


@dataclasses.dataclass(frozen=True)
class CurvesConfig:
    """Settings shared by Results 1 and 2."""

    out: pathlib.Path = pathlib.Path("runs/result1")
    """Output folder."""
    seeds: int = 3
    """Seeds per variant (vmapped in one program)."""
    total_steps: int = 100_000
    """Env steps per seed (the paper's budget)."""
    base: tuple[tuple[str, object], ...] = ()
    """More TrainConfig overrides as (dotted path, value) pairs."""
    ema: float = 0.6
    """Smoothing factor of the exponential moving average (weight of the previous value)."""


GRIDS = {
    "result1": {"env.action_space": ["P-9", "P-14", "P-19", "P-24"], "framework": ["hgcil", "vanilla"]},
    "result2": {"framework": ["hgcil", "gcbc", "bc", "recorded"]},
}


def ema(x: np.ndarray, a: float) -> np.ndarray:
    """``y_t = a y_{t-1} + (1 - a) x_t`` with ``y_0 = x_0`` (NaNs carry the last value)."""
    out, prev = np.empty(len(x)), None
    for i, v in enumerate(x):
        if math.isnan(v):
            out[i] = np.nan if prev is None else prev
            continue
        prev = v if prev is None else a * prev + (1 - a) * v
        out[i] = prev
    return out


def spec_for(which: str, cfg: CurvesConfig, spec_path: pathlib.Path | None = None) -> dict:
    """The sweep of ``which``: from ``cfg`` (its budget, seeds and overrides on the result's
    grid), or the sweep file ``spec_path`` as it is (``experiments/result1_paper.json``), whose
    grid must vary what the result compares."""
    if which not in GRIDS:
        raise ValueError(f"unknown experiment {which!r}; choose one of {sorted(GRIDS)}")
    if spec_path is not None:
        spec = sweep.load_spec(spec_path)
        spec.pop("out", None)
        grid = spec.get("grid", {})
        for k, vals in GRIDS[which].items():
            if sorted(grid.get(k, [])) != sorted(vals):
                raise ValueError(f"{spec_path}: {which} compares {k} over {vals}; the file's grid has "
                                 f"{grid.get(k)}")
        return spec
    base = {"total_steps": cfg.total_steps, **dict(cfg.base)}
    if which == "result2":
        base.setdefault("env.action_space", "P-14")
    return {"base": base, "grid": {**GRIDS[which], "seed": list(range(cfg.seeds))}}


def run(which: str, cfg: CurvesConfig, log: Callable[[str], None] = print, spec_path: pathlib.Path | None = None,
        only: tuple[str, ...] = (), jobs: int = 1, train: bool = True) -> pathlib.Path:
    """Run (or continue) Result 1 or 2 (``only`` / ``jobs`` as in :func:`sweep.run`; with
    ``train`` False nothing runs), then draw and tabulate every program that has evaluations,
    finished or not (a program cut by a time limit is marked ``partial`` with the env steps it
    reached)."""
    spec = spec_for(which, cfg, spec_path)
    out = pathlib.Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    spec_file = out / "sweep_spec.json"
    spec_file.write_text(json.dumps(spec, indent=1))
    variants = sweep.expand(spec)
    if train:
        sweep.run(spec_file, out, log, only=only, jobs=jobs)
    else:
        rows = sweep.collect(out, variants, log)
        if rows:
            sweep.write_table(out / "results.csv", rows)
    curves = write_curves(out, variants, cfg.ema)
    if not curves:
        log(f"no program of {out} has an evaluation yet: no curves")
        return out
    finished = {_label(v): (out / v.name / "final.json").exists() for v in variants}
    total = max(v.config.total_steps for v in variants)
    for label in list(curves):
        if not finished[label]:
            reached = int(min(rs[-1]["env_steps"] for rs in curves[label]))
            curves[f"{label} (partial, {reached // 1000}K)"] = curves.pop(label)
    plot_curves(out / "curves.png", curves, which)
    finals = [{"variant": v, "seeds": len(rs), "final_success_mean": float(np.mean([r[-1]["eval_success"] for r in rs])),
               "final_success_per_seed": " ".join(f"{r[-1]['eval_success']:.2f}" for r in rs),
               "final_return_mean": float(np.mean([r[-1]["eval_return"] for r in rs])),
               "best_success_mean": float(np.mean([max(x["eval_success"] for x in r) for r in rs])),
               "env_steps": int(min(r[-1]["env_steps"] for r in rs)), "budget": total}
              for v, rs in curves.items()]
    with open(out / "final.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(finals[0]))
        w.writeheader(); w.writerows(finals)
    for r in finals:
        log(f"  {r['variant']:<36} final success {r['final_success_mean']:.2f} (seeds {r['final_success_per_seed']}), "
            f"return {r['final_return_mean']:.1f}")
    log(f"wrote {out / 'curves.png'}, curves.csv and final.csv")
    return out


def _label(v: sweep.Variant) -> str:
    return " ".join(str(x) for x in v.overrides.values()) or "base"


def run_curves(run_dir: pathlib.Path, seeds, a: float) -> list[list[dict]]:
    """Per seed of ``seeds``: the evaluation rows of the run in ``run_dir`` (its
    ``metrics.csv``), numbers as floats, with EMA columns added."""
    with open(pathlib.Path(run_dir) / "metrics.csv") as f:
        hist = [r for r in csv.DictReader(f) if r["eval_success"] not in ("", "nan")]
    out = []
    for seed in seeds:
        rs = [{k: (float(x) if k not in ("seed",) else int(x)) for k, x in r.items()} for r in hist
              if int(r["seed"]) == seed]
        succ, ret = ema(np.array([r["eval_success"] for r in rs]), a), ema(np.array([r["eval_return"] for r in rs]), a)
        for r, sv, q in zip(rs, succ, ret):
            r["eval_success_ema"], r["eval_return_ema"] = float(sv), float(q)
        out.append(rs)
    return out


def _write_csv(path: pathlib.Path, curves: dict[str, list[list[dict]]]) -> None:
    keys = ("env_steps", "wall_s", "eval_success", "eval_return", "eval_success_ema", "eval_return_ema")
    rows = [{"variant": label, "seed": r["seed"], **{k: (int(r[k]) if k == "env_steps" else r[k]) for k in keys}}
            for label, seeds in curves.items() for rs in seeds for r in rs]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader(); w.writerows(rows)


def write_curves(out: pathlib.Path, variants, a: float) -> dict[str, list[list[dict]]]:
    """Per variant, per seed: the evaluation rows of its run with EMA columns added."""
    curves: dict[str, list[list[dict]]] = {}
    for v in variants:
        if not (out / v.name / "metrics.csv").exists():
            continue
        seeds = range(v.config.seed, v.config.seed + v.config.num_seeds)
        rs = [r for r in run_curves(out / v.name, seeds, a) if r]
        if rs:
            curves.setdefault(_label(v), []).extend(rs)
    if curves:
        _write_csv(out / "curves.csv", curves)
    return curves


def compare_runs(out: pathlib.Path, runs: list[tuple[str, pathlib.Path]], a: float = 0.6,
                 title: str = "runs compared") -> pathlib.Path:
    """Learning curves of finished or running runs side by side (e.g. a task trained from scratch
    and from another task's policy; runs given the same label pool their seeds into one
    curve): ``curves.png`` (EMA ``a``, 0: the evaluations as they are; seed range shaded), ``curves.csv``
    and ``final.csv`` (per run: evaluations, best and last deterministic success, first env steps
    at the best) in ``out``. A folder without a ``metrics.csv`` is refused (``ValueError``)
    before anything is written."""
    for _, run_dir in runs:
        if not (pathlib.Path(run_dir) / "metrics.csv").exists():
            raise ValueError(f"{run_dir} holds no run (no metrics.csv)")
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    curves: dict[str, list[list[dict]]] = {}
    for label, run_dir in runs:
        cfg = json.loads((pathlib.Path(run_dir) / "config.json").read_text())["config"]
        seeds = range(int(cfg.get("seed", 0)), int(cfg.get("seed", 0)) + int(cfg.get("num_seeds", 1)))
        got = run_curves(run_dir, seeds, a)
        if not any(got):
            raise ValueError(f"{run_dir}: no evaluation rows in metrics.csv yet")
        have = {rs[0]["seed"] for rs in curves.get(label, []) if rs}
        clash = sorted(have & {rs[0]["seed"] for rs in got if rs})
        if clash:
            raise ValueError(f"{run_dir}: seed(s) {clash} already in the runs labelled {label!r}; runs pooled "
                             "under one label must hold different seeds")
        curves.setdefault(label, []).extend(got)  # runs with one label pool their seeds
    _write_csv(out / "curves.csv", curves)
    plot_curves(out / "curves.png", curves, title, smoothed=a > 0)
    with open(out / "final.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", "seed", "evaluations", "best_success", "best_at_env_steps", "last_success", "last_env_steps"])
        for label, seeds in curves.items():
            for rs in seeds:
                best = max(rs, key=lambda r: (r["eval_success"], r["eval_return"]))
                w.writerow([label, rs[0]["seed"], len(rs), best["eval_success"], int(best["env_steps"]),
                            rs[-1]["eval_success"], int(rs[-1]["env_steps"])])
    return out


def plot_curves(path: pathlib.Path, curves: dict, title: str, smoothed: bool = True) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey="row")
    for j, (label, seeds) in enumerate(curves.items()):
        color = f"C{j % 10}"
        for col, xk in enumerate(("env_steps", "wall_s")):
            for row, yk in enumerate(("eval_return_ema", "eval_success_ema")):
                n = min(len(s) for s in seeds)
                x = np.mean([[r[xk] for r in s[:n]] for s in seeds], 0)
                y = np.array([[r[yk] for r in s[:n]] for s in seeds])
                ax = axes[row, col]
                ax.plot(x, y.mean(0), color=color, label=label if (row, col) == (0, 0) else None)
                ax.fill_between(x, y.min(0), y.max(0), color=color, alpha=0.15)
    how = " (EMA)" if smoothed else ""
    axes[0, 0].set_ylabel(f"evaluation return{how}"); axes[1, 0].set_ylabel(f"evaluation success{how}")
    axes[1, 0].set_xlabel("env steps per seed"); axes[1, 1].set_xlabel("wall-clock [s]")
    axes[0, 0].legend(fontsize=8)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title}: SAC learning curves (mean of seeds, range shaded)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
