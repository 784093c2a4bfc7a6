"""Training benchmark: our SAC against Brax's own SAC trainer on the same guided L-insertion env.

Both train HGCIL+SAC (or the configured framework) on :class:`~hybrid_assembly.imitation.guidance.GuidedEnv`
with the same env count, network sizes (256x256 actor and critics), batch size, updates per
env step, discount, learning rate, replay size and warm-up. Measured per trainer, in one
process on one device: env steps/s, gradient updates/s, wall-clock (compilation included) to
``success_target`` evaluation success, and the success reached. Ours runs under a wall-clock
budget; Brax's trainer has no such stop, so it gets the env steps ours reached in that budget.
Rows go to ``benchmarks/results.jsonl``. Timings belong on the GPU, never in tests.
"""

from __future__ import annotations

import functools
import pathlib
import tempfile
import time

from hybrid_assembly.learning import runs, train
from hybrid_assembly.sim import bench


def run_ours(cfg: train.TrainConfig, budget_s: float, log=print, run_dir: pathlib.Path | None = None) -> dict:
    if run_dir is not None:
        res = runs.start(cfg, run_dir, log=log, max_wall_s=budget_s, command={"bench": "train"})
    else:
        with tempfile.TemporaryDirectory() as d:
            res = runs.start(cfg, pathlib.Path(d) / "run", log=log, max_wall_s=budget_s)
    h = res.history
    epochs = sorted({r["epoch"] for r in h})
    steady = [r for r in h if r["epoch"] > epochs[0]] or h
    sps = sum(r["env_steps_per_s"] for r in steady) / len(steady)
    last = [r for r in h if r["epoch"] == epochs[-1]]
    evals = [r for r in h if r["eval_success"] == r["eval_success"]]
    env_steps = last[0]["env_steps"]
    grad = last[0]["grad_steps"]
    return {"trainer": "ours", "env_steps_per_s": sps, "env_steps": env_steps * cfg.num_seeds, "grad_steps": grad,
            "grad_updates_per_s": grad * cfg.num_seeds / res.wall_s, "wall_s": res.wall_s,
            "wall_to_target_s": res.first_target_wall_s, "env_steps_to_target": res.first_target_env_steps,
            "final_eval_success": max((r["eval_success"] for r in evals if r["epoch"] == evals[-1]["epoch"]), default=None),
            "best_eval_success": max((r["eval_success"] for r in evals), default=None)}


def run_brax(cfg: train.TrainConfig, num_timesteps: int, num_evals: int, log=print) -> dict:
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as brax_sac

    from hybrid_assembly.learning import brax_training

    t0 = time.perf_counter()
    pol, reference = train.trajectory_level(cfg, None, log)
    genv = train.build_env(cfg, pol, reference)
    points = []

    def progress(step, metrics):
        s = float(metrics.get("eval/episode_success", float("nan")))
        points.append((int(step), time.perf_counter() - t0, s))
        log(f"  brax sac: {step:>9,} env steps  eval success {s:.2f}  [{points[-1][1]:.0f} s]")

    sc = cfg.sac
    _, _, metrics = brax_sac.train(
        environment=genv, num_timesteps=num_timesteps, episode_length=cfg.env.episode_length, num_envs=cfg.num_envs,
        num_eval_envs=cfg.eval_envs, learning_rate=sc.actor_lr, discounting=sc.gamma, seed=cfg.seed,
        batch_size=sc.batch_size, num_evals=num_evals, normalize_observations=cfg.normalize_obs,
        reward_scaling=sc.reward_scale, tau=sc.tau, min_replay_size=cfg.learning_starts,
        max_replay_size=cfg.replay_capacity, grad_updates_per_step=cfg.updates_per_step, deterministic_eval=True,
        network_factory=functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=tuple(sc.hidden)),
        wrap_env_fn=brax_training.wrap, progress_fn=progress)
    wall = time.perf_counter() - t0
    hit = next((p for p in points if p[2] >= cfg.success_target), None)
    sps = float(metrics.get("training/sps", float("nan")))
    # Between the last two evaluations (after the first training epoch, which compiles).
    steady = ((points[-1][0] - points[-2][0]) / (points[-1][1] - points[-2][1])) if len(points) >= 3 else None
    grad_steps = num_timesteps // cfg.num_envs * cfg.updates_per_step
    return {"trainer": "brax_sac", "env_steps_per_s": sps, "env_steps_per_s_steady": steady, "env_steps": num_timesteps, "grad_steps": grad_steps,
            "grad_updates_per_s": grad_steps / wall, "wall_s": wall, "wall_to_target_s": hit[1] if hit else None,
            "env_steps_to_target": hit[0] if hit else None,
            "final_eval_success": points[-1][2] if points else None,
            "best_eval_success": max((p[2] for p in points), default=None)}


def run(cfg: train.TrainConfig, budget_s: float, out: pathlib.Path | None, brax: bool = True, tag: str = "",
        log=print, run_dir: pathlib.Path | None = None) -> list[dict]:
    """Both trainers, one after the other; ``run_dir`` keeps our run (checkpoints, metrics) on disk.

    In a multi-process run (:mod:`~hybrid_assembly.learning.distributed`) only ours runs, in
    ``run_dir`` (a folder every process sees), and the primary process logs and writes ``out``."""
    import jax

    from hybrid_assembly.learning import distributed

    if jax.process_count() > 1:
        if run_dir is None or brax:
            raise ValueError("bench train over several processes times our trainer alone: pass --no-brax and a "
                             "--run-dir on a file system every process shares")
        log = distributed.primary_log(log)
        out = out if distributed.is_primary() else None
    info = bench.environment_info()
    log(f"bench train on {info['device']}: {cfg.framework}+SAC {cfg.env.action_space}, {cfg.num_envs} envs, "
        f"budget {budget_s:.0f} s per trainer")
    common = {"benchmark": "train", "framework": cfg.framework, "action_space": cfg.env.action_space,
              "num_envs": cfg.num_envs, "batch_size": cfg.sac.batch_size, "updates_per_step": cfg.updates_per_step,
              "hidden": list(cfg.sac.hidden), "success_target": cfg.success_target, "budget_s": budget_s, "tag": tag}
    rows = [{**common, **run_ours(cfg, budget_s, log, run_dir), **info}]
    log(f"  ours: {rows[0]['env_steps_per_s']:,.0f} env steps/s, {rows[0]['grad_updates_per_s']:,.0f} updates/s, "
        f"best eval success {rows[0]['best_eval_success']}, to target {rows[0]['wall_to_target_s']} s")
    if out is not None:  # written now, so a Brax run cut short by a time limit keeps ours
        bench.append_results(out, rows[-1:])
    if brax:
        # At least 5 evaluations, so that a steady rate after the compiling first epoch exists.
        n_evals = max(5, rows[0]["env_steps"] // (cfg.steps_per_epoch_env * cfg.eval_every))
        rows.append({**common, **run_brax(cfg, rows[0]["env_steps"], min(n_evals, 20), log), **info})
        log(f"  brax: {rows[1]['env_steps_per_s']:,.0f} env steps/s, {rows[1]['grad_updates_per_s']:,.0f} updates/s, "
            f"best eval success {rows[1]['best_eval_success']}, to target {rows[1]['wall_to_target_s']} s")
        if out is not None:
            bench.append_results(out, rows[-1:])
    if out is not None:
        log(f"appended {len(rows)} rows to {out}")
    return rows
