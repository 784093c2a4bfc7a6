"""Training runs on disk: the run driver (start, resume, the epoch loop), progress lines,
metrics and curves, and exact resume.

A run directory holds::

    config.json        the resolved TrainConfig (+ command, git SHA, versions)
    skill/             the skill policy the run uses (trained at start unless given)
    checkpoints/N/     orbax CheckpointManager steps (N = epochs done): the whole TrainState
                       (actor, critics, targets, temperature, optimiser states, observation
                       normaliser, replay buffer, env states, RNG keys, counters) + JSON meta
    policies/          the seeds' policies at every evaluated epoch
    metrics.csv        one row per epoch and seed: progress, losses, training episodes, evaluations
    tb/                TensorBoard event files (tensorboardX)
    curves.png         evaluation success and return against env steps and wall-clock
    final.json         summary written when the run completes

:func:`start` begins a run, :func:`resume` continues the latest checkpoint of one; a run
killed at any point and resumed continues exactly as the uninterrupted run would (bit for
bit on the CPU: the state, including every RNG key, is restored and the same compiled
program continues).

The checkpoints and policy snapshots are written and read by :mod:`~hybrid_assembly.learning.checkpoints`.
"""

from __future__ import annotations

import concurrent.futures
import csv
import dataclasses
import hashlib
import json
import math
import pathlib
import time
from collections.abc import Callable

import jax
import numpy as np

from hybrid_assembly import configs, envs
from hybrid_assembly.imitation import skill
from hybrid_assembly.learning import checkpoints, distributed, loggers, programs, train
from hybrid_assembly.learning.checkpoints import RunError  # what start and resume raise
from hybrid_assembly.sim import bench

RUN_FORMAT = "hybrid-assembly-run"
RUN_VERSION = 3
"""3: every episode carries its cell draw (the run's uncertainty), transitions their episode
end (n-step returns) and the state the behaviour noise (correlated exploration). 2: the env
state carries named tick and calibration pytrees (TickState, SensorCalibration) and
checkpoints a policy item. A run of an older version cannot be resumed; its bundles, once
written, still load."""

_TRAINERS: dict[str, train.Trainer] = {}


@dataclasses.dataclass
class RunResult:
    """What a finished (or stopped) call of :func:`start` / :func:`resume` leaves."""

    run_dir: pathlib.Path
    history: list[dict]
    epochs_done: int
    finished: bool
    wall_s: float
    first_target_wall_s: float | None
    first_target_env_steps: int | None
    state: train.TrainState | None = None


def _skill_digest(pol: skill.SkillPolicy | None) -> str:
    if pol is None:
        return "none"
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves((pol.params, pol.norm, pol.out)):
        h.update(np.ascontiguousarray(np.asarray(leaf, np.float32)).tobytes())
    return h.hexdigest()[:16]


def get_trainer(cfg: train.TrainConfig, pol, reference) -> train.Trainer:
    """The jitted trainer for this config and trajectory level, cached in-process.

    Configs that differ only in the seed, where the skill policy came from, or in the
    Python-loop settings (evaluation/checkpoint cadence) share one compiled program.
    """
    neutral = cfg.program_config()
    key = json.dumps(configs.to_dict(neutral), sort_keys=True) + _skill_digest(pol) + str(
        None if reference is None else hashlib.sha256(np.asarray(reference).tobytes()).hexdigest())
    if key not in _TRAINERS:
        _TRAINERS[key] = train.make_trainer(neutral, train.build_env(cfg, pol, reference))
        _PROGRAM_KEYS[id(_TRAINERS[key])] = key
    return _TRAINERS[key]


_PROGRAM_KEYS: dict[int, str] = {}
"""What each cached trainer's programs depend on beyond their arguments (the key of
:data:`_TRAINERS`), for :mod:`programs`' stored modules."""


LOSS_KEYS = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "actor_mean_sq", "q1")
"""SAC metrics of an epoch kept in ``metrics.csv`` (means over the steps that learned)."""


def _no_training(ts, cfg: train.TrainConfig) -> dict:
    """Epoch metrics of the initial state (no episodes, no updates yet)."""
    n = cfg.num_seeds
    nan = np.full(n, np.nan, np.float32)
    return {"episodes": np.zeros(n), "return_sum": np.zeros(n), "successes": np.zeros(n),
            "force_violations": np.zeros(n), "env_steps": np.asarray(ts.env_steps), "grad_steps": np.asarray(ts.sac.step),
            **{k: nan for k in LOSS_KEYS}}


# ----------------------------------------------------------------------------- logging


def _fmt(v: float, spec: str = ".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _rows(epoch: int, wall: float, sps: float, m: dict, ev: dict | None, cfg: train.TrainConfig) -> list[dict]:
    m = jax.tree.map(np.asarray, m)
    rows = []
    for i in range(cfg.num_seeds):
        eps = float(m["episodes"][i])
        row = {"epoch": epoch, "seed": cfg.seed + i, "env_steps": int(m["env_steps"][i]), "wall_s": round(wall, 3),
               "env_steps_per_s": round(sps, 1), "grad_steps": int(m["grad_steps"][i]), "train_episodes": int(eps),
               "train_return": float(m["return_sum"][i] / eps) if eps else float("nan"),
               "train_success": float(m["successes"][i] / eps) if eps else float("nan"),
               "train_force_violation": float(m["force_violations"][i] / eps) if eps else float("nan")}
        for k in LOSS_KEYS:
            row[k] = float(m[k][i])
        for k in train.EVAL_KEYS:
            row["eval_" + k] = float(np.asarray(ev[k])[i]) if ev is not None else float("nan")
        rows.append(row)
    return rows


def write_csv(path: pathlib.Path, history: list[dict]) -> None:
    if not history:
        return
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(history[0]))
        w.writeheader()
        for r in history:
            w.writerow(r)
    tmp.replace(path)


def plot_curves(path: pathlib.Path, history: list[dict], title: str) -> None:
    """Evaluation success and return against env steps and wall-clock, one line per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in history if not math.isnan(r["eval_success"])]
    if not rows:
        return
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharey="row")
    for seed in sorted({r["seed"] for r in rows}):
        rs = [r for r in rows if r["seed"] == seed]
        for col, xk in enumerate(("env_steps", "wall_s")):
            x = [r[xk] for r in rs]
            axes[0, col].plot(x, [r["eval_success"] for r in rs], marker=".", label=f"seed {seed}")
            axes[1, col].plot(x, [r["eval_return"] for r in rs], marker=".")
    for col, xl in enumerate(("env steps (per seed)", "wall-clock [s]")):
        axes[1, col].set_xlabel(xl)
    axes[0, 0].set_ylabel("evaluation success rate"); axes[1, 0].set_ylabel("evaluation return")
    axes[0, 0].legend(fontsize=8)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- loop


def as_written(config: dict) -> dict:
    """A stored ``TrainConfig`` dict as this version writes it (read back and written again):
    a checkpoint of an older version (its env's scene without the task tag, fields migrated
    since) compares equal to the config that ``config.json`` holds. A dict that does not read
    back is returned as it is."""
    try:
        return configs.to_dict(configs.from_dict(train.TrainConfig, config))
    except (TypeError, ValueError):
        return config


def read_config(run_dir: pathlib.Path) -> tuple[train.TrainConfig, dict]:
    f = run_dir / "config.json"
    if not f.exists():
        raise RunError(f"{run_dir} is not a training run (no config.json); start one with hybrid-assembly train --out "
                       f"{run_dir}")
    meta = json.loads(f.read_text())
    if meta.get("format") != RUN_FORMAT:
        raise RunError(f"{f} is not a hybrid-assembly training run config")
    if meta.get("version") != RUN_VERSION:
        raise RunError(f"{f} has run format version {meta.get('version')}; this code reads version {RUN_VERSION} "
                       f"(the training state's layout changed; a bundle exported from it still loads)")
    return configs.from_dict(train.TrainConfig, meta["config"], str(f)), meta


def start(cfg: train.TrainConfig, out: pathlib.Path, log: Callable[[str], None] = print, max_epochs: int | None = None,
          command: dict | None = None, max_wall_s: float | None = None,
          wandb: loggers.WandbSettings | None = None, init_policy=None) -> RunResult:
    """Begin a run in ``out`` (which must not hold one) and train; see :func:`resume`.

    ``wandb`` also logs to Weights & Biases (the ``[wandb]`` extra; offline by default).
    ``init_policy`` (a :class:`hybrid_assembly.learning.policy.Policy`, e.g. a loaded bundle's
    ``.policy``) starts SAC's actor and normaliser from it; ``cfg.init_policy`` names where it
    came from and is required with it (the CLI loads the bundle it names)."""
    out = pathlib.Path(out)
    if (out / "config.json").exists():
        raise RunError(f"{out} already holds a run; continue it with hybrid-assembly train --resume {out}, or choose "
                       f"another --out")
    # Inputs are checked before anything is written, so a bad one leaves no half-made run behind.
    if cfg.skill_path is not None:
        skill.load(cfg.skill_path)  # FileNotFoundError / ValueError naming the folder
    if cfg.demos is not None and not pathlib.Path(cfg.demos).is_dir():
        raise RunError(f"demonstration folder {cfg.demos} not found")
    if wandb is not None:
        loggers.require_wandb()
    if (cfg.init_policy is None) != (init_policy is None):
        raise RunError("init_policy names the bundle a run starts from: pass the loaded policy with it "
                       "(hybrid-assembly train --set init_policy=BUNDLE loads it)")
    if init_policy is not None:
        env = envs.load(cfg.env.task, config=cfg.env)
        try:
            train.check_init_policy(cfg, init_policy, env.observation_size, env.action_size)
        except ValueError as e:
            raise RunError(f"{cfg.init_policy}: {e}") from None
    # Every process of a multi-process run has checked (none sees the primary's config.json).
    distributed.barrier("run-start-checked")
    if distributed.is_primary():
        _write_config(out, cfg, command)
    return _run(cfg, out, log, max_epochs, resume=False, max_wall_s=max_wall_s, wandb=wandb, init_policy=init_policy)


def _write_config(out: pathlib.Path, cfg: train.TrainConfig, command: dict | None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    info = bench.environment_info()
    (out / "config.json").write_text(json.dumps({"format": RUN_FORMAT, "version": RUN_VERSION,
                                                 "config": configs.to_dict(cfg), "command": command or {},
                                                 "environment": info}, indent=1, default=str))


def resume(run_dir: pathlib.Path, log: Callable[[str], None] = print, max_epochs: int | None = None,
           wandb: loggers.WandbSettings | None = None) -> RunResult:
    """Continue the latest checkpoint of ``run_dir`` until the run's ``total_steps``.

    Raises :class:`RunError` when the run is finished, has no checkpoint yet, or its
    checkpoint does not match its config.
    """
    run_dir = pathlib.Path(run_dir)
    cfg, _ = read_config(run_dir)
    if wandb is not None:
        loggers.require_wandb()
    return _run(cfg, run_dir, log, max_epochs, resume=True, wandb=wandb)


_COMPILED: dict[int, tuple] = {}


COMPILE_WORKERS = 2
"""Programs of a run (epoch, evaluation) compiled at once, each in its own thread."""


def compiled(trainer: train.Trainer, ts, cfg: train.TrainConfig, log: Callable[[str], None] = lambda s: None):
    """``(run_epoch, run_eval)``: the trainer's epoch and evaluation as every run executes them
    (through the stored module, :mod:`programs`), compiled once per cached trainer. Code that
    evaluates a trainer's state outside a run should call these rather than ``trainer.epoch`` /
    ``trainer.evaluate``, which compile a second, separately rounded program."""
    return _compiled(trainer, ts, cfg, log)


def _compiled(trainer: train.Trainer, ts, cfg: train.TrainConfig, log):
    """The trainer's epoch and evaluation compiled ahead of time (once per cached trainer), so
    the wait before the first progress line is named and timed."""
    key = id(trainer)
    if key not in _COMPILED:
        log(f"compiling the training epoch ({cfg.steps_per_epoch} steps of {cfg.num_envs} envs x {cfg.num_seeds} "
            f"seed(s), {cfg.updates_per_step} updates each) and the evaluation ({cfg.eval_envs} episodes) with XLA ...")
        pkey = _PROGRAM_KEYS.get(key)
        # A trainer not built by get_trainer has nothing to key a stored module by; a
        # multi-process program is compiled in every process (no stored modules across hosts).
        if pkey is None or jax.process_count() > 1:
            tc = time.perf_counter()
            run_epoch = trainer.epoch.lower(ts).compile()
            log(f"  training epoch compiled in {time.perf_counter() - tc:.0f} s")
            tc = time.perf_counter()
            run_eval = trainer.evaluate.lower(ts).compile()
            log(f"  evaluation compiled in {time.perf_counter() - tc:.0f} s")
        else:
            # The two programs compile side by side (XLA releases the GIL while it compiles): on
            # 2 CPU cores the tiny preset's pair took 128 s this way against 81 + 60 s one after
            # the other (XLA already spreads some of one module's work over the cores).
            with concurrent.futures.ThreadPoolExecutor(max_workers=COMPILE_WORKERS) as pool:
                f_epoch = pool.submit(programs.timed_compile, "epoch", trainer.epoch, (ts,), pkey, donate=True,
                                      log=log, label="training epoch")
                f_eval = pool.submit(programs.timed_compile, "evaluate", trainer.evaluate, (ts,), pkey, log=log,
                                     label="evaluation")
                run_epoch, run_eval = f_epoch.result(), f_eval.result()
        _COMPILED[key] = (trainer, run_epoch, run_eval)  # the trainer is kept so its id stays unique
    return _COMPILED[key][1:]


def _run(cfg: train.TrainConfig, run_dir: pathlib.Path, log, max_epochs, resume: bool,
         max_wall_s: float | None = None, wandb: loggers.WandbSettings | None = None, init_policy=None) -> RunResult:
    t0 = time.perf_counter()
    primary = distributed.is_primary()
    log = distributed.primary_log(log)
    mngr = checkpoints.manager(run_dir, cfg.keep_checkpoints)
    latest = mngr.latest_step()
    if resume:
        if latest is None:
            raise RunError(f"{run_dir} has no checkpoint yet (it stopped before its first one); start it again with "
                           f"hybrid-assembly train --out {run_dir} after removing the folder")
        if latest >= cfg.num_epochs:
            raise RunError(f"{run_dir} is finished ({latest}/{cfg.num_epochs} epochs, {cfg.total_steps} env steps per "
                           f"seed); nothing to resume. Export it with hybrid-assembly export {run_dir}")
    if resume:
        meta = checkpoints.read_meta(mngr, latest)
        stored = as_written(meta.get("config", {}))
        if stored != configs.to_dict(cfg):
            a, b = _flat(stored), _flat(configs.to_dict(cfg))
            diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            raise RunError(f"{run_dir}: the checkpoint was written by a different config than config.json "
                           f"(fields differ: {diff}); it cannot be resumed")
    # The primary process trains (or reads) the skill and reference and saves them in the run
    # folder; the others read them from there, so every process compiles the same program.
    if not primary:
        distributed.barrier("run-trajectory-level")
    pol, reference = train.trajectory_level(cfg, run_dir, log)
    if primary:
        if pol is not None and not (run_dir / "skill" / "skill.msgpack").exists():
            skill.save(pol, run_dir / "skill")
        distributed.barrier("run-trajectory-level")
    trainer = get_trainer(cfg, pol, reference)
    ndev = len(trainer.mesh.devices.ravel())
    log(f"run {run_dir}: {cfg.framework} + SAC, {cfg.env.action_space}, {cfg.num_seeds} seed(s) x {cfg.num_envs} envs "
        f"on {ndev} {jax.devices()[0].platform} device(s), {cfg.num_epochs} epochs of {cfg.steps_per_epoch_env} env "
        f"steps per seed")
    if resume:
        ts, meta = checkpoints.restore_checkpoint(mngr, latest, trainer)
        history, start_epoch = meta["history"], int(meta["epoch"])
        wall_offset, first = float(meta["wall_s"]), meta.get("first_target")
        log(f"resuming from epoch {start_epoch} ({history[-1]['env_steps'] if history else 0} env steps per seed)")
    else:
        ts = trainer.init(cfg.seed)
        if init_policy is not None:
            ts = jax.device_put(train.start_from(cfg, ts, init_policy), trainer.shardings)
            log(f"SAC's actor and normaliser start from {cfg.init_policy}")
        history, start_epoch, wall_offset, first = [], 0, 0.0, None
    writer = loggers.Loggers(run_dir, wandb, enabled=primary)
    writer.config(configs.to_dict(cfg))
    end = cfg.num_epochs if max_epochs is None else min(cfg.num_epochs, start_epoch + max_epochs)
    epoch = start_epoch
    run_epoch, run_eval = _compiled(trainer, ts, cfg, log)
    durations: list[float] = []
    if not resume and cfg.eval_initial:  # the policy SAC starts from, evaluated on the same starts
        ev = jax.device_get(run_eval(ts))
        wall = time.perf_counter() - t0
        rows = _rows(0, wall, float("nan"), _no_training(ts, cfg), ev, cfg)
        history.extend(rows)
        if max(r["eval_success"] for r in rows) >= cfg.success_target:
            first = {"wall_s": wall, "env_steps": 0, "epoch": 0}
        _log_epoch(log, 0, cfg, rows, True, wall)
        writer.epoch(rows)
        _snapshot(run_dir, 0, cfg, ts, trainer, primary)
    progress = _progress_bar(end - start_epoch)
    try:
        for epoch in range(start_epoch + 1, end + 1):
            te = time.perf_counter()
            ts, m = run_epoch(ts)
            m = jax.device_get(m)
            dt = time.perf_counter() - te
            sps = cfg.steps_per_epoch_env * cfg.num_seeds / dt
            ev = None
            if epoch % cfg.eval_every == 0 or epoch == cfg.num_epochs:
                ev = jax.device_get(run_eval(ts))
            wall = wall_offset + time.perf_counter() - t0
            durations.append(time.perf_counter() - te)
            rows = _rows(epoch, wall, sps, m, ev, cfg)
            history.extend(rows)
            if ev is not None:
                _snapshot(run_dir, epoch, cfg, ts, trainer, primary)
            if ev is not None and first is None:
                best = max(r["eval_success"] for r in rows)
                if best >= cfg.success_target:
                    first = {"wall_s": wall, "env_steps": rows[0]["env_steps"], "epoch": epoch}
            # ETA from the recent epochs (evaluations included, at their share of the epochs).
            recent = durations[-max(cfg.eval_every, 10):]
            eta = (end - epoch) * float(np.mean(recent))
            _log_epoch(log, epoch, cfg, rows, ev is not None, wall, eta)
            if progress is not None:
                progress.update(progress.task_ids[0], completed=epoch - start_epoch)
            writer.epoch(rows)
            out_of_time = max_wall_s is not None and wall >= max_wall_s
            if epoch % cfg.checkpoint_every == 0 or epoch == cfg.num_epochs or epoch == end or out_of_time:
                checkpoints.save_checkpoint(mngr, epoch, ts, {"epoch": epoch, "wall_s": wall, "history": history,
                                                              "first_target": first, "config": configs.to_dict(cfg)},
                                            policy=checkpoints.seed_policies(cfg, ts), lead=trainer.env.lead)
                if primary:
                    write_csv(run_dir / "metrics.csv", history)
            if out_of_time:
                log(f"stopping: wall-clock budget of {max_wall_s:.0f} s used (resume with --resume {run_dir})")
                break
    finally:
        writer.close()
        if progress is not None:
            progress.stop()
    wall = wall_offset + time.perf_counter() - t0
    finished = epoch >= cfg.num_epochs
    if primary:
        write_csv(run_dir / "metrics.csv", history)
        plot_curves(run_dir / "curves.png", history, f"{cfg.framework} + SAC, {cfg.env.action_space}")
    if finished:
        last = [r for r in history if r["epoch"] == cfg.num_epochs]
        init = [r for r in history if r["epoch"] == 0 and not math.isnan(r["eval_success"])]
        summary = {"epochs": cfg.num_epochs, "env_steps_per_seed": last[0]["env_steps"] if last else None,
                   "wall_s": wall, "first_target": first, "success_target": cfg.success_target,
                   "final_eval": {k: [r["eval_" + k] for r in last] for k in train.EVAL_KEYS},
                   "initial_eval": ({k: [r["eval_" + k] for r in init] for k in train.EVAL_KEYS} if init else None),
                   "final_success_mean": float(np.mean([r["eval_success"] for r in last])) if last else None}
        if primary:
            (run_dir / "final.json").write_text(json.dumps(summary, indent=1))
        log(f"done in {wall:.0f} s: final evaluation success {summary['final_success_mean']:.2f} (mean of "
            f"{cfg.num_seeds} seed(s)); " + (f"{cfg.success_target:.0%} first reached at {first['wall_s']:.0f} s, "
                                              f"{first['env_steps']} env steps" if first else
                                              f"{cfg.success_target:.0%} success not reached"))
        for line in initial_vs_final(history, cfg):
            log(line)
    return RunResult(run_dir=run_dir, history=history, epochs_done=epoch, finished=finished, wall_s=wall,
                     first_target_wall_s=first["wall_s"] if first else None,
                     first_target_env_steps=first["env_steps"] if first else None, state=ts)


def _snapshot(run_dir, epoch: int, cfg: train.TrainConfig, ts, trainer: train.Trainer, primary: bool) -> None:
    """The seeds' policies of an evaluated epoch: gathered by every process (a computation on
    the global state), written by the primary one."""
    policies, env_steps = jax.device_get((checkpoints.seed_policies(cfg, ts), ts.env_steps))
    if primary:
        checkpoints.save_policy_snapshot(run_dir, epoch, policies, trainer.env.lead, env_steps)


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, prefix + k + "."))
        else:
            out[prefix + k] = v
    return out


def _progress_bar(total: int):
    """A rich progress bar (epochs, elapsed, ETA) on an interactive terminal; None otherwise (logs
    and CI get the per-epoch lines, which carry their own ETA)."""
    import sys

    if not sys.stderr.isatty():
        return None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

    p = Progress("training", BarColumn(), MofNCompleteColumn(), "epochs", TimeElapsedColumn(), "ETA",
                 TimeRemainingColumn(), transient=True)
    p.add_task("epochs", total=total)
    p.start()
    return p


def _fmt_eta(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else \
        f"{seconds // 60}:{seconds % 60:02d}"


def eval_summary(r: dict) -> str:
    """One seed's evaluation as ``0.62 [0.45-0.76], insert 8.1 ± 0.9 s, peak 14.2 ± 1.0 N``
    (95 % intervals: Wilson for success, normal for the means)."""
    out = f"{r['eval_success']:.2f} [{r['eval_success_lo']:.2f}-{r['eval_success_hi']:.2f}]"
    t, tci = r["eval_time_to_insert"], r["eval_time_to_insert_ci"]
    if not math.isnan(t):
        out += f", insert {t:.1f}" + ("" if math.isnan(tci) else f" ± {tci:.1f}") + " s"
    pk, pci = r["eval_peak_force"], r["eval_peak_force_ci"]
    return out + f", peak {pk:.1f}" + ("" if math.isnan(pci) else f" ± {pci:.1f}") + " N"


def _log_epoch(log, epoch, cfg, rows, evaluated, wall, eta: float | None = None):
    mean = lambda k: float(np.nanmean([r[k] for r in rows])) if any(not math.isnan(r[k]) for r in rows) else float("nan")
    line = (f"epoch {epoch:>4}/{cfg.num_epochs}  steps {rows[0]['env_steps']:>9,}  {rows[0]['env_steps_per_s']:>9,.0f}/s  "
            f"train return {_fmt(mean('train_return'), '7.1f')} success {_fmt(mean('train_success'))}  "
            f"alpha {_fmt(mean('alpha'), '.3f')}")
    if evaluated:
        if len(rows) == 1:
            line += f"  | eval success {eval_summary(rows[0])}"
        else:
            line += (f"  | eval success {mean('eval_success'):.2f} (seeds " +
                     " ".join(f"{r['eval_success']:.2f}" for r in rows) + f") peak {_fmt(mean('eval_peak_force'), '.1f')} N")
    log(line + f"  [{wall:.0f} s" + (f", ETA {_fmt_eta(eta)}]" if eta is not None else "]"))


def initial_vs_final(history: list[dict], cfg: train.TrainConfig) -> list[str]:
    """Per seed: the initial policy's evaluation (epoch 0) against the final one's, with their
    95 % intervals and the change in success (points). Empty where either is missing."""
    lines = []
    for i in range(cfg.num_seeds):
        seed = cfg.seed + i
        ev = [r for r in history if r["seed"] == seed and not math.isnan(r["eval_success"])]
        first = next((r for r in ev if r["epoch"] == 0), None)
        last = next((r for r in ev if r["epoch"] == cfg.num_epochs), None)
        if first is None or last is None:
            continue
        gain = 100 * (last["eval_success"] - first["eval_success"])
        lines.append(f"seed {seed}: initial policy {eval_summary(first)}; final policy {eval_summary(last)} "
                     f"({gain:+.0f} points, {cfg.eval_envs} held-out episodes)")
    return lines
