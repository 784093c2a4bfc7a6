"""Batch sweeps: a grid over any TrainConfig fields, run locally, resumable, one results table.

A sweep file is JSON::

    {
      "out": "runs/sweep",                       (optional; --out wins)
      "preset": "paper",                         (optional; a train preset, default cpu)
      "task": "hdmi", "uncertainty": "robust",   (optional; train's --task and --uncertainty)
      "base": {"num_envs": 16, "total_steps": 20000},   dotted TrainConfig paths -> values
      "grid": {"env.action_space": ["P-9", "P-14"], "seed": [0, 1, 2]},
      "variants": {"defaults": {}, "privileged": {"privileged_critic": true}}   (optional)
    }

The base config is the preset with ``base`` applied on top, then each grid point's values;
``variants`` (named sets of overrides that belong together) multiply the grid, each program's
folder name starting with its variant's name.
``experiments/sweep_action_spaces.json`` is an example (Result 1's action spaces at the
paper's budget).

Every grid point becomes a run directory ``out/<name>``; grid points that differ only in a
contiguous run of ``seed`` values are one program with ``num_seeds`` vmapped seeds (seed
``s + i`` in a vmapped run is the run with ``seed = s + i`` alone, up to float rounding of
the batched matrix products). A finished run
(``final.json``) is skipped, an interrupted one resumes from its checkpoint, so re-running
the same command after a crash continues where it stopped. At the end: ``results.csv``
(one row per seed) and ``summary.png`` (final evaluation success and return per variant).

``only`` runs the programs whose names contain one of its strings (the others are left as
they are); ``shard=(i, n)`` runs share ``i`` of ``n`` (:func:`shard`: every ``n``-th program of
the sweep's order, from the ``i``-th), so ``n`` machines sharing a file system (a SLURM array,
``scripts/slurm_sweep.sh``) run one sweep between them, and :func:`collect_all` (``sweep FILE
--collect``) writes the table of all shares once they are done; ``jobs > 1`` runs that many programs at once, each in its own process on the same
device (:func:`run_parallel`): at the paper's 16 envs a program leaves a GPU mostly idle
(latency-bound) and compiles on one host core, so several fit side by side. Programs not
finished when the table is written (a sweep cut by a time limit) are listed and left out of
it.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import os
import pathlib
from collections.abc import Callable
from typing import Any

import numpy as np

from hybrid_assembly import configs, envs
from hybrid_assembly.learning import checkpoints, runs, train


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
    keys = ("out", "preset", "task", "uncertainty", "base", "grid", "variants")
    unknown = sorted(set(spec) - set(keys))
    if unknown:
        raise ValueError(f"{path}: unknown keys {unknown} (expected {', '.join(keys)})")
    if "task" in spec and spec["task"] not in envs.names():
        raise ValueError(f"{path}: unknown task {spec['task']!r}; choose one of {list(envs.names())}")
    if spec.get("uncertainty", "robust") not in ("robust", "nominal"):
        raise ValueError(f"{path}: uncertainty must be 'robust' or 'nominal', got {spec['uncertainty']!r}")
    variants = spec.get("variants", {})
    if not isinstance(variants, dict) or any(not isinstance(v, dict) for v in variants.values()):
        raise ValueError(f"{path}: 'variants' must map names to objects of field overrides")
    if "preset" in spec and spec["preset"] not in train.PRESETS:
        raise ValueError(f"{path}: unknown preset {spec['preset']!r}; choose one of {sorted(train.PRESETS)}")
    grid = spec.get("grid", {})
    if not isinstance(grid, dict) or any(not isinstance(v, list) or not v for v in grid.values()):
        raise ValueError(f"{path}: 'grid' must map field paths to non-empty lists")
    return spec


def expand(spec: dict) -> list[Variant]:
    """The sweep's programs, seeds folded into ``num_seeds`` where they are contiguous."""
    base_cfg = train.make_config(spec.get("preset", "cpu"), spec.get("base", {}),
                                 task=spec.get("task", "l_insertion"), uncertainty=spec.get("uncertainty", "robust"))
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
    named = spec.get("variants") or {None: {}}
    out = []
    for vname, vov in named.items():
        vov = {configs.resolve_path(base_cfg, k): v for k, v in vov.items()}
        for values in itertools.product(*grid.values()) if grid else [()]:
            gov = dict(zip(keys, values))
            ov = {**vov, **gov}
            cfg = configs.override(base_cfg, ov)
            for g in groups:
                c = dataclasses.replace(cfg, seed=g[0], num_seeds=len(g))
                parts = ([_slug(vname)] if vname is not None else []) + [f"{k.split('.')[-1]}={_slug(v)}"
                                                                        for k, v in gov.items()]
                name = "_".join(parts) or "base"
                name += f"_seed={g[0]}" + (f"-{g[-1]}" if len(g) > 1 else "")
                out.append(Variant(name=name, overrides=ov, config=c))
    return out


def select(variants: list[Variant], only: tuple[str, ...] | list[str] = ()) -> list[Variant]:
    """The programs that ``only`` names (all of them when it is empty): a string that is a
    program's whole name picks that one alone (``base_seed=1`` is not also ``base_seed=10-11``;
    the parallel children are chosen so), any other picks every name containing it; a string
    that matches none is an error naming the programs."""
    if not only:
        return list(variants)
    names = [v.name for v in variants]
    missing = [o for o in only if not any(o in n for n in names)]
    if missing:
        raise ValueError(f"--only {missing} matches no program of this sweep; its programs: {names}")
    return [v for v in variants if any(o == v.name or (o not in names and o in v.name) for o in only)]


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` -> ``(I, N)``: share ``I`` (0-based, as ``SLURM_ARRAY_TASK_ID`` of ``--array=0-N-1``) of ``N``."""
    try:
        i, n = (int(x) for x in str(text).split("/"))
    except ValueError:
        raise ValueError(f"--shard takes I/N (share I of N, 0 <= I < N), got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"--shard {text}: I must be in 0..N-1 and N at least 1")
    return i, n


def shard(variants: list[Variant], i: int, n: int) -> list[Variant]:
    """Share ``i`` of ``n`` of a sweep's programs: every ``n``-th of them in the sweep's own
    order (:func:`expand`, fixed by the file), starting from the ``i``-th. The ``n`` shares are
    disjoint, cover the sweep, and every machine computes the same ones."""
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"share {i} of {n}: need 0 <= i < n")
    return variants[i::n]


def _write_atomic(path: pathlib.Path, text: str) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")  # shares may write it at once
    tmp.write_text(text)
    tmp.replace(path)


def run(spec_path: pathlib.Path, out: pathlib.Path | None = None, log: Callable[[str], None] = print,
        only: tuple[str, ...] | list[str] = (), jobs: int = 1, table: bool = True,
        share: tuple[int, int] | None = None) -> pathlib.Path:
    """Run (or continue) a sweep, or the programs of it that ``only`` names, ``jobs`` at a time,
    then write the table of the finished ones (unless ``table`` is False); returns the sweep
    folder. ``share=(i, n)`` runs only that share (:func:`shard`) and writes no table: all
    shares' table is :func:`collect_all`'s."""
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    spec = load_spec(spec_path)
    out = pathlib.Path(out or spec.get("out") or "runs/sweep")
    variants = expand(spec)
    chosen = select(variants, only)
    if share is not None:
        mine = {v.name for v in shard(variants, *share)}
        chosen = [v for v in chosen if v.name in mine]
    out.mkdir(parents=True, exist_ok=True)
    _write_atomic(out / "sweep.json", json.dumps({"spec": spec, "programs": [v.name for v in variants]}, indent=1))
    n_runs = sum(v.config.num_seeds for v in chosen)
    log(f"sweep {spec_path}: {len(chosen)} of {len(variants)} programs ({n_runs} seeded runs) into {out}"
        + (f", share {share[0]} of {share[1]}" if share is not None else "")
        + (f", {jobs} at a time" if jobs > 1 else ""))
    todo = []
    for v in chosen:
        tag = f"[{variants.index(v) + 1}/{len(variants)}] {v.name}"
        if (out / v.name / "final.json").exists():
            log(f"{tag}: done already, skipped")
        else:
            todo.append((tag, v))
    if jobs > 1 and len(todo) > 1:
        run_parallel(pathlib.Path(spec_path), out, [v.name for _, v in todo], jobs, log)
    else:
        for tag, v in todo:
            run_program(spec_path, out, v, tag, log)
    if share is not None:
        log(f"sweep: share {share[0]}/{share[1]} done; once every share is, `hybrid-assembly sweep {spec_path} "
            f"--out {out} --collect` writes the table")
        return out
    if not table:
        return out
    return _table(out, variants, log)


def collect_all(spec_path: pathlib.Path, out: pathlib.Path | None = None, log: Callable[[str], None] = print) -> pathlib.Path:
    """The table (``results.csv``, ``summary.png``) of every finished program of the sweep in
    ``out``, whichever machine or share ran it; trains nothing."""
    spec = load_spec(spec_path)
    out = pathlib.Path(out or spec.get("out") or "runs/sweep")
    if not out.is_dir():
        raise ValueError(f"sweep folder {out} not found (run the sweep, or its shares, first)")
    return _table(out, expand(spec), log)


def _table(out: pathlib.Path, variants: list[Variant], log: Callable[[str], None]) -> pathlib.Path:
    rows = collect(out, variants, log)
    if rows:
        write_table(out / "results.csv", rows)
        plot_summary(out / "summary.png", rows)
        log(f"sweep done: {out / 'results.csv'} ({len(rows)} rows) and {out / 'summary.png'}")
    else:
        log("sweep: no program has finished yet, so no results table")
    return out


def run_program(spec_path: pathlib.Path, out: pathlib.Path, v: Variant, tag: str, log: Callable[[str], None]) -> None:
    """Start, or resume from its last checkpoint, one program of a sweep in this process."""
    d = out / v.name
    prefix = lambda s: log(f"{tag}  {s}")
    if (d / "config.json").exists() and checkpoints.manager(d, v.config.keep_checkpoints).latest_step() is not None:
        prefix("resuming")
        runs.resume(d, log=prefix)
    else:
        if (d / "config.json").exists():
            import shutil

            shutil.rmtree(d)
        runs.start(v.config, d, log=prefix, command={"sweep": str(spec_path), "overrides": v.overrides})


def run_parallel(spec_path: pathlib.Path, out: pathlib.Path, names: list[str], jobs: int,
                 log: Callable[[str], None]) -> None:
    """Run the named programs ``jobs`` at a time, each as ``hybrid-assembly sweep SPEC --only
    NAME`` in its own process; their output lines come through ``log`` as they are printed
    (each is tagged with its program) and into ``out/NAME.log``. The children do not
    preallocate device memory (``XLA_PYTHON_CLIENT_PREALLOCATE=false`` unless set), so they
    share one GPU. A child that fails is reported and the others go on."""
    import os
    import subprocess
    import sys
    import threading
    import time

    env = dict(os.environ)
    env.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    env["PYTHONUNBUFFERED"] = "1"
    pending, running, failed = list(names), [], []
    lock = threading.Lock()

    def pump(proc, name):
        with open(out / f"{name}.log", "a") as f:
            for line in proc.stdout:
                f.write(line)
                if not line.startswith("sweep "):  # the child's own header and table lines
                    with lock:
                        log(line.rstrip("\n"))

    while pending or running:
        while pending and len(running) < jobs:
            name = pending.pop(0)
            cmd = [sys.executable, "-m", "hybrid_assembly.cli", "sweep", str(spec_path), "--out", str(out),
                   "--only", name, "--no-table"]
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
            t = threading.Thread(target=pump, args=(proc, name), daemon=True)
            t.start()
            running.append((name, proc, t))
            log(f"sweep: started {name} (pid {proc.pid}; {len(running)} running, {len(pending)} waiting)")
        for name, proc, t in list(running):
            if proc.poll() is not None:
                t.join()
                running.remove((name, proc, t))
                if proc.returncode != 0:
                    failed.append(name)
                log(f"sweep: {name} " + ("finished" if proc.returncode == 0 else
                                         f"failed (exit {proc.returncode}; its log: {out / (name + '.log')})"))
        if running:
            time.sleep(0.5)
    if failed:
        log(f"sweep: {len(failed)} program(s) failed: {failed}")


def collect(out: pathlib.Path, variants: list[Variant], log: Callable[[str], None] = print) -> list[dict]:
    """One row per seed of every finished program (those without ``final.json`` are named and
    left out)."""
    rows, unfinished = [], []
    for v in variants:
        d = out / v.name
        if not (d / "final.json").exists():
            unfinished.append(v.name)
            continue
        final = json.loads((d / "final.json").read_text())
        for i in range(v.config.num_seeds):
            row = {"program": v.name, **{k: v.overrides[k] for k in v.overrides}, "seed": v.config.seed + i,
                   "env_steps": final["env_steps_per_seed"], "wall_s": round(final["wall_s"], 1),
                   "first_target_wall_s": (final["first_target"] or {}).get("wall_s")}
            for k, vals in final["final_eval"].items():
                row["eval_" + k] = vals[i]
            rows.append(row)
    if unfinished:
        log(f"sweep: {len(unfinished)} program(s) not finished, left out of the table: {unfinished}")
    return rows


def write_table(path: pathlib.Path, rows: list[dict]) -> None:
    fields = list(dict.fromkeys(k for r in rows for k in r))
    tmp = path.with_name(path.name + ".tmp")  # whole or not at all: parallel programs may write it too
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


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
