"""Bring a run folder written by an older version up to today's format.

``export`` is a copy and a check: it reads a checkpoint's ``policy`` item or a policy snapshot,
the run's ``skill/`` and its :data:`~hybrid_assembly.learning.train.REFERENCE_FILE`, and builds
no trainer and loads no demonstrations. Older run folders lack some of these:

* checkpoints without a ``policy`` item (before the policy store): the whole training state is
  restored once here, on a trainer of the run's own config, and each such epoch's policies are
  written as a policy snapshot (``policies/epoch_NNNNN``, the format of every evaluated epoch);
* runs of a framework that tracks a recorded reference (``recorded``, ``vanilla``) without the
  reference file: it is rebuilt from the run's demonstrations as training built it.

:func:`migrate` is idempotent (a current folder is left as it is) and never rewrites a
checkpoint; ``hybrid-assembly checkpoint migrate RUN`` is its command.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Callable

import jax
import numpy as np

from hybrid_assembly.imitation import guidance
from hybrid_assembly.imitation import skill as skill_lib
from hybrid_assembly.learning import checkpoints, runs, train


@dataclasses.dataclass(frozen=True)
class Migration:
    """What :func:`migrate` wrote: the epochs given a policy snapshot and whether the
    reference file was written."""

    snapshots: tuple[int, ...]
    reference: bool

    @property
    def changed(self) -> bool:
        return bool(self.snapshots) or self.reference


def needs_migration(run_dir: pathlib.Path) -> list[str]:
    """What ``export`` would miss in ``run_dir`` (empty when the folder is current)."""
    run_dir = pathlib.Path(run_dir)
    cfg, _ = runs.read_config(run_dir)
    missing = []
    if guidance.TABLE[cfg.framework].needs_reference and not (run_dir / train.REFERENCE_FILE).exists():
        missing.append(train.REFERENCE_FILE)
    snaps = set(checkpoints.snapshot_epochs(run_dir))
    for e in checkpoints.checkpoint_epochs(run_dir):
        if e not in snaps and "policy" not in checkpoints.checkpoint_meta(run_dir, e)[1]:
            missing.append(f"the policies of checkpoint {e}")
    return missing


def migrate(run_dir: pathlib.Path, log: Callable[[str], None] = print) -> Migration:
    """Write what today's ``export`` reads into an older run folder (module doc)."""
    run_dir = pathlib.Path(run_dir)
    cfg, _ = runs.read_config(run_dir)
    reference, wrote_ref = None, False
    ref_file = run_dir / train.REFERENCE_FILE
    if guidance.TABLE[cfg.framework].needs_reference:
        if ref_file.exists():
            reference = np.load(ref_file)
        else:
            reference = train.reference_trajectory(train.load_demos(cfg)[0], cfg.env.policy_dt)
            np.save(ref_file, reference)
            wrote_ref = True
            log(f"wrote {ref_file} (the reference trajectory, rebuilt from the run's demonstrations)")
    snaps = set(checkpoints.snapshot_epochs(run_dir))
    old = [e for e in checkpoints.checkpoint_epochs(run_dir)
           if e not in snaps and "policy" not in checkpoints.checkpoint_meta(run_dir, e)[1]]
    if old:
        method = guidance.SKILL_METHOD.get(cfg.framework)
        skill_dir = run_dir / "skill"
        if method is not None and not (skill_dir / "skill.msgpack").exists():
            raise checkpoints.RunError(f"{run_dir} has no skill/ folder, which its {cfg.framework} policy needs")
        pol = skill_lib.load(skill_dir) if method is not None else None
        log(f"{run_dir}: checkpoints {old} predate the policy item; restoring each on a trainer of the run's config")
        trainer = runs.get_trainer(cfg, pol, reference)
        mngr = checkpoints.manager(run_dir, cfg.keep_checkpoints)
        for e in old:
            ts, _ = checkpoints.restore_checkpoint(mngr, e, trainer)
            policies = jax.device_get(checkpoints.seed_policies(cfg, ts))
            base = checkpoints.save_policy_snapshot(run_dir, e, policies, trainer.env.lead, jax.device_get(ts.env_steps))
            log(f"  wrote {base}.msgpack")
    m = Migration(snapshots=tuple(old), reference=wrote_ref)
    if not m.changed:
        log(f"{run_dir} is current: nothing to migrate")
    return m
