"""Metric loggers of a training run: TensorBoard always, Weights & Biases on request.

A run logs the same things to each: the resolved config once (TensorBoard's Text tab, W&B's
run config) and, every epoch, the seed-mean of every metric row (``mean/...``) plus, with
several vmapped seeds, each seed's evaluation success and returns (``seed<N>/...``), keyed by
env steps per seed.

W&B is optional (``pip install 'hybrid-assembly[wandb]'``) and off by default. Its default
mode is ``offline``: the run is written under ``RUN/wandb/`` with no network or account, and
``wandb sync RUN/wandb/offline-run-*`` uploads it later. The W&B run id is kept in
``RUN/wandb_run_id`` so that ``train --resume`` continues the same W&B run.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import uuid
from typing import Literal

import numpy as np


@dataclasses.dataclass(frozen=True)
class WandbSettings:
    """Where and how a run logs to Weights & Biases."""

    project: str = "hybrid-assembly"
    mode: Literal["offline", "online", "disabled"] = "offline"
    entity: str | None = None
    name: str | None = None
    """Run name in W&B (default: the run folder's name)."""

    def __post_init__(self):
        if self.mode not in ("offline", "online", "disabled"):
            raise ValueError(f"W&B mode must be 'offline', 'online' or 'disabled', got {self.mode!r}")
        if not self.project:
            raise ValueError("W&B project name must not be empty")


def require_wandb():
    """The ``wandb`` module, or a ValueError saying how to install the extra."""
    try:
        import wandb
    except ImportError as e:
        raise ValueError("W&B logging needs the optional dependency: pip install 'hybrid-assembly[wandb]'") from e
    return wandb


def epoch_scalars(rows: list[dict]) -> dict[str, float]:
    """One epoch's metric rows (one per seed) as the scalars every logger writes."""
    out = {}
    for k in rows[0]:
        if k in ("epoch", "seed", "env_steps"):
            continue
        vals = [r[k] for r in rows if not (isinstance(r[k], float) and math.isnan(r[k]))]
        if vals:
            out[f"mean/{k}"] = float(np.mean(vals))
    if len(rows) > 1:
        for r in rows:
            for k in ("eval_success", "eval_return", "train_return"):
                if not math.isnan(r[k]):
                    out[f"seed{r['seed']}/{k}"] = float(r[k])
    return out


class TensorBoardLogger:
    def __init__(self, run_dir: pathlib.Path):
        from tensorboardX import SummaryWriter

        self._w = SummaryWriter(str(pathlib.Path(run_dir) / "tb"))

    def config(self, cfg: dict) -> None:
        # The resolved config as text (TensorBoard's Text tab), so a curve can be traced to its settings.
        self._w.add_text("config", "```\n" + json.dumps(cfg, indent=1, default=str) + "\n```", 0)

    def scalars(self, step: int, values: dict[str, float]) -> None:
        for k, v in values.items():
            self._w.add_scalar(k, v, step)

    def close(self) -> None:
        self._w.close()


class WandbLogger:
    def __init__(self, run_dir: pathlib.Path, settings: WandbSettings):
        wandb = require_wandb()
        run_dir = pathlib.Path(run_dir)
        id_file = run_dir / "wandb_run_id"
        run_id = id_file.read_text().strip() if id_file.exists() else uuid.uuid4().hex[:12]
        id_file.write_text(run_id + "\n")
        self._run = wandb.init(project=settings.project, entity=settings.entity, mode=settings.mode,
                               name=settings.name or run_dir.name, id=run_id, resume="allow", dir=str(run_dir),
                               settings=wandb.Settings(console="off", silent=True))

    def config(self, cfg: dict) -> None:
        self._run.config.update(cfg, allow_val_change=True)

    def scalars(self, step: int, values: dict[str, float]) -> None:
        self._run.log(values, step=int(step))

    def close(self) -> None:
        self._run.finish()


class Loggers:
    """All of a run's loggers behind one call per event."""

    def __init__(self, run_dir: pathlib.Path, wandb: WandbSettings | None = None, enabled: bool = True):
        """``enabled=False``: log nothing (the processes of a multi-process run but the first)."""
        self._all = [TensorBoardLogger(run_dir)] if enabled else []
        if wandb is not None and enabled:
            try:
                self._all.append(WandbLogger(run_dir, wandb))
            except BaseException:
                self.close()
                raise

    def config(self, cfg: dict) -> None:
        for lg in self._all:
            lg.config(cfg)

    def scalars(self, step: int, values: dict[str, float]) -> None:
        """Named scalars at ``step`` (robot training's per-episode and evaluation values); NaN
        values (an evaluation with nothing seated has no time to insert) are left out."""
        values = {k: float(v) for k, v in values.items() if math.isfinite(v)}
        for lg in self._all:
            lg.scalars(step, values)

    def epoch(self, rows: list[dict]) -> None:
        values = epoch_scalars(rows)
        for lg in self._all:
            lg.scalars(rows[0]["env_steps"], values)

    def close(self) -> None:
        for lg in self._all:
            lg.close()
