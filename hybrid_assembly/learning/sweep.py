"""Batch sweeps: a grid over any TrainConfig fields, run locally, resumable, one results table.

A sweep file is JSON::

    {
      "out": "runs/sweep",                       (optional; --out wins)
      "preset": "paper",                         (optional; a train preset, default cpu)
      "base": {"num_envs": 16, "total_steps": 20000},   dotted TrainConfig paths -> values
      "grid": {"env.action_space": ["P-9", "P-14"], "seed": [0, 1, 2]}
    }

The base config is the preset with ``base`` applied on top, then each grid point's values.
``experiments/sweep_action_spaces.json`` is an example (Result 1's action spaces at the
paper's budget).

Every grid point becomes a run directory ``out/<name>``; grid points that differ only in a
contiguous run of ``seed`` values are one program with ``num_seeds`` vmapped seeds (seed
``s + i`` in a vmapped run is the run with ``seed = s + i`` alone, up to float rounding of
the batched matrix products). A finished run
(``final.json``) is skipped, an interrupted one resumes from its checkpoint, so re-running
the same command after a crash continues where it stopped. At the end: ``results.csv``
(one row per seed) and ``summary.png`` (final evaluation success and return per variant).
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import pathlib
from collections.abc import Callable
from typing import Any

import numpy as np

from hybrid_assembly import configs
from hybrid_assembly.learning import runs, train


@dataclasses.dataclass(frozen=True)
class Variant:
    """One program of the sweep: a config (with ``num_seeds``) and its folder name."""

    name: str
    overrides: dict
    config: train.TrainConfig


def _slug(v: Any) -> str:
    s = json.dumps(v) if not isinstance(v, str) else v
    return "".join(c if c.isalnum() or c in "-._" else "_" for c in s)


def load_spec(path: pathlib.Path) -> dict:
    path = pathlib.Path(path)
    if not path.exists():
        raise ValueError(f"sweep file {path} not found")
    try:
        spec = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    unknown = sorted(set(spec) - {"out", "preset", "base", "grid"})
    if unknown:
        raise ValueError(f"{path}: unknown keys {unknown} (expected out, preset, base, grid)")
    if "preset" in spec and spec["preset"] not in train.PRESETS:
        raise ValueError(f"{path}: unknown preset {spec['preset']!r}; choose one of {sorted(train.PRESETS)}")
    grid = spec.get("grid", {})
    if not isinstance(grid, dict) or any(not isinstance(v, list) or not v for v in grid.values()):
        raise ValueError(f"{path}: 'grid' must map field paths to non-empty lists")
    return spec


def expand(spec: dict) -> list[Variant]:
    """The sweep's programs, seeds folded into ``num_seeds`` where they are contiguous."""
    base_cfg = train.make_config(spec.get("preset", "cpu"), spec.get("base", {}))
    grid = dict(spec.get("grid", {}))
    seeds = grid.pop("seed", [base_cfg.seed])
    keys = [configs.resolve_path(base_cfg, k) for k in grid]
    if "num_seeds" in keys:
        raise ValueError("sweep over 'seed' values, not num_seeds")
    seeds = sorted(int(s) for s in seeds)
    groups, cur = [], [seeds[0]]
    for s in seeds[1:]:
        if s == cur[-1] + 1:
            cur.append(s)
        else:
            groups.append(cur); cur = [s]
    groups.append(cur)
    out = []
    for values in itertools.product(*grid.values()) if grid else [()]:
        ov = dict(zip(keys, values))
        cfg = configs.override(base_cfg, ov)
        for g in groups:
            c = dataclasses.replace(cfg, seed=g[0], num_seeds=len(g))
            name = "_".join(f"{k.split('.')[-1]}={_slug(v)}" for k, v in ov.items()) or "base"
            name += f"_seed={g[0]}" + (f"-{g[-1]}" if len(g) > 1 else "")
            out.append(Variant(name=name, overrides=ov, config=c))
    return out


def run(spec_path: pathlib.Path, out: pathlib.Path | None = None, log: Callable[[str], None] = print) -> pathlib.Path:
    """Run (or continue) a sweep; returns the sweep folder."""
    spec = load_spec(spec_path)
    out = pathlib.Path(out or spec.get("out") or "runs/sweep")
    variants = expand(spec)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps({"spec": spec, "programs": [v.name for v in variants]}, indent=1))
    n_runs = sum(v.config.num_seeds for v in variants)
    log(f"sweep {spec_path}: {len(variants)} programs ({n_runs} seeded runs) into {out}")
    for i, v in enumerate(variants, 1):
        d = out / v.name
        tag = f"[{i}/{len(variants)}] {v.name}"
        if (d / "final.json").exists():
            log(f"{tag}: done already, skipped")
            continue
        prefix = lambda s, tag=tag: log(f"{tag}  {s}")
        if (d / "config.json").exists() and runs._manager(d, v.config.keep_checkpoints).latest_step() is not None:
            prefix("resuming")
            runs.resume(d, log=prefix)
        else:
            if (d / "config.json").exists():
                import shutil

                shutil.rmtree(d)
            runs.start(v.config, d, log=prefix, command={"sweep": str(spec_path), "overrides": v.overrides})
    rows = collect(out, variants)
    write_table(out / "results.csv", rows)
    plot_summary(out / "summary.png", rows)
    log(f"sweep done: {out / 'results.csv'} ({len(rows)} rows) and {out / 'summary.png'}")
    return out


def collect(out: pathlib.Path, variants: list[Variant]) -> list[dict]:
    rows = []
    for v in variants:
        d = out / v.name
        final = json.loads((d / "final.json").read_text())
        for i in range(v.config.num_seeds):
            row = {"program": v.name, **{k: v.overrides[k] for k in v.overrides}, "seed": v.config.seed + i,
                   "env_steps": final["env_steps_per_seed"], "wall_s": round(final["wall_s"], 1),
                   "first_target_wall_s": (final["first_target"] or {}).get("wall_s")}
            for k, vals in final["final_eval"].items():
                row["eval_" + k] = vals[i]
            rows.append(row)
    return rows


def write_table(path: pathlib.Path, rows: list[dict]) -> None:
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def plot_summary(path: pathlib.Path, rows: list[dict]) -> None:
    """Final evaluation success and return per variant (mean and seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["program"].rsplit("_seed=", 1)[0] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(max(6, 1.2 * len(names) + 3), 4))
    for ax, key, label in ((axes[0], "eval_success", "final evaluation success"), (axes[1], "eval_return", "final evaluation return")):
        for j, n in enumerate(names):
            vals = [r[key] for r in rows if r["program"].rsplit("_seed=", 1)[0] == n and not math.isnan(r[key])]
            if vals:
                ax.bar(j, np.mean(vals), color="C0", alpha=0.6)
                ax.scatter([j] * len(vals), vals, color="k", s=10, zorder=3)
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
