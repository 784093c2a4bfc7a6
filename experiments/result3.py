"""Result 3 of the paper: trajectory learning alone, HGCIL vs GCBC-relabeling vs BC.

Trials start uniformly within +-10 mm (x), +-10 mm (z), +-6 deg (theta) around a
demonstration's start; each runs the skill policy hierarchically (``hybrid_assembly.imitation.hierarchy``)
with the env's nominal controller and ends when ``C = 1 - 20 e_pos - 3 e_rot > 0.9`` or after
500 steps. As in the paper the test runs with collisions off, and here also with collisions on.

Outputs in ``--out``: ``result3_table.csv`` (per method and collision setting: mean and std of
C, the fraction reaching C > 0.9, the fraction seated within the task's tolerance when the same
trial runs on to the env's own end, steps, path length, deviation from the demonstrations),
``result3_trials.csv``
(every trial), ``fig5_scores.png`` (the scores, Fig. 5), ``fig6a_paths.png`` (x-z paths with the
swept area of L, Fig. 6a) and ``fig6b_xztheta.png`` (x, z, theta of HGCIL against three
demonstrations, Fig. 6b). The same command scales to thousands of trials (``--trials``) on a GPU.
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib
import time

import jax
import numpy as np

from hybrid_assembly.imitation import demos_io, hierarchy, skill
from hybrid_assembly.paths import ASSETS_DIR


@dataclasses.dataclass(frozen=True)
class Result3Config:
    """Settings of the Result 3 experiment."""

    demos: pathlib.Path = ASSETS_DIR / "demos"
    """Folder of demonstrations (train/validation split from their headers)."""
    out: pathlib.Path = pathlib.Path("runs/result3")
    """Output folder."""
    trials: int = 20
    """Trials per group (paper: 20)."""
    methods: tuple[str, ...] = ("hgcil", "gcbc", "bc")
    """Skill methods to compare."""
    collisions: tuple[str, ...] = ("off", "on")
    """Collision settings to run ('off' as in the paper, 'on')."""
    skill_steps: int = 4000
    """Gradient steps per skill policy when training here."""
    skill_dir: pathlib.Path | None = None
    """Folder with pre-trained policies in sub-folders named by method (skips training)."""
    drop_dwells: bool = False
    """Train GCBC and BC with the demonstrations' dwells dropped (:attr:`SkillConfig.drop_dwells`)."""
    start_demo: int = 0
    """Index (among the training demos) of the demonstration whose start the trials surround."""
    max_steps: int = 500
    """Policy steps per trial."""
    seed: int = 0
    """Seed of the start poses and of training."""


def _policies(cfg: Result3Config, train, val, log):
    out = {}
    for m in cfg.methods:
        if cfg.skill_dir is not None:
            out[m] = skill.load(cfg.skill_dir / m)
            log(f"loaded {m} from {cfg.skill_dir / m}")
            continue
        sc = skill.SkillConfig(method=m, steps=cfg.skill_steps, eval_every=max(1, cfg.skill_steps // 8), seed=cfg.seed,
                               drop_dwells=cfg.drop_dwells)
        log(f"training {m} ({cfg.skill_steps} steps) ...")
        pol, hist = skill.train(sc, train, val, log=log)
        skill.save(pol, cfg.out / "skills" / m, hist)
        out[m] = pol
    return out


def run(cfg: Result3Config, log=print) -> list[dict]:
    """Run the experiment; returns the summary rows."""
    demos = demos_io.load_dir(cfg.demos)
    train, val = skill.split_demos(demos)
    if not 0 <= cfg.start_demo < len(train):
        raise ValueError(f"start_demo must index the {len(train)} training demos, got {cfg.start_demo}")
    cfg.out.mkdir(parents=True, exist_ok=True)
    import json

    (cfg.out / "config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=1, default=str))
    policies = _policies(cfg, train, val, log)
    start = train[cfg.start_demo].pose[0]
    demo_poses = [demos_io.resample(d, 0.05).pose for d in train]
    rows, trials, results = [], [], {}
    keys = jax.random.split(jax.random.PRNGKey(cfg.seed + 1), cfg.trials)
    for coll in cfg.collisions:
        if coll not in ("off", "on"):
            raise ValueError(f"collisions must be 'off' or 'on', got {coll!r}")
        env = hierarchy.trial_env("l_insertion", start, coll == "on", cfg.max_steps)
        rollout = hierarchy.make_skill_rollout(env, hierarchy.ExecConfig(max_steps=cfg.max_steps))
        # The same trials run on to the env's own end (seated, fail-safe or 500 steps): C > 0.9
        # allows 5 mm of error, so the fraction actually seated is measured separately.
        to_seat = hierarchy.make_skill_rollout(env, hierarchy.ExecConfig(max_steps=cfg.max_steps, score_threshold=2.0))
        for m in cfg.methods:
            t0 = time.perf_counter()
            logd = rollout(policies[m], keys, np.zeros(6, np.float32))
            st = hierarchy.trial_stats(logd, demo_poses)
            seated = np.asarray(to_seat(policies[m], keys, np.zeros(6, np.float32))["success"]).any(axis=1)
            results[(m, coll)] = st
            row = {"method": m, "collisions": coll, "trials": cfg.trials,
                   "score_mean": float(st.final_score.mean()), "score_std": float(st.final_score.std()),
                   "success_rate": float(st.reached.mean()), "seated_rate": float(seated.mean()),
                   "steps_mean": float(st.steps.mean()),
                   "path_length_mm": float(st.path_length.mean() * 1e3),
                   "deviation_mm": float(st.deviation.mean() * 1e3)}
            rows.append(row)
            for b in range(cfg.trials):
                trials.append({"method": m, "collisions": coll, "trial": b, "score": float(st.final_score[b]),
                               "reached": bool(st.reached[b]), "seated": bool(seated[b]), "steps": int(st.steps[b]),
                               "start_x": float(st.starts[b, 0]), "start_z": float(st.starts[b, 2]),
                               "start_theta": float(st.starts[b, 4])})
            log(f"  {m:<6} collisions {coll:<3}: C = {row['score_mean']:.3f} +- {row['score_std']:.3f}, "
                f"C > 0.9 {row['success_rate']:.0%}, seated {row['seated_rate']:.0%}, deviation {row['deviation_mm']:.2f} mm "
                f"({time.perf_counter() - t0:.0f} s)")
    for name, data in (("result3_table.csv", rows), ("result3_trials.csv", trials)):
        with open(cfg.out / name, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(data[0]))
            w.writeheader()
            w.writerows(data)
    plot_scores(cfg.out / "fig5_scores.png", results, cfg)
    plot_paths(cfg.out / "fig6a_paths.png", results, train[cfg.start_demo], start, cfg)
    plot_xztheta(cfg.out / "fig6b_xztheta.png", results, train[:3], cfg)
    log(f"wrote {cfg.out}/result3_table.csv, result3_trials.csv, fig5_scores.png, fig6a_paths.png, fig6b_xztheta.png")
    return rows


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_scores(path, results, cfg):
    plt = _plt()
    fig, axes = plt.subplots(1, len(cfg.collisions), figsize=(4.5 * len(cfg.collisions), 4), squeeze=False)
    for ax, coll in zip(axes[0], cfg.collisions):
        data = [results[(m, coll)].final_score for m in cfg.methods]
        ax.boxplot(data, tick_labels=[m.upper() for m in cfg.methods], showmeans=True)
        for i, d in enumerate(data):
            ax.scatter(np.full(len(d), i + 1) + np.random.default_rng(i).uniform(-0.12, 0.12, len(d)), d, s=10,
                       alpha=0.6)
        ax.axhline(0.9, color="g", ls="--", lw=1, label="C = 0.9")
        ax.set_title(f"collisions {coll}")
        ax.set_ylabel("score C")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left", fontsize=8)
    fig.suptitle(f"Trajectory score, {cfg.trials} trials per group (Fig. 5)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _l_outline(p, t=0.010, h=0.060, lf=0.020, tf=0.008):
    """Corners (x, z) of L's side-view outline at pose p."""
    pts = np.array([[-t / 2, 0], [t / 2 + lf, 0], [t / 2 + lf, tf], [t / 2, tf], [t / 2, h], [-t / 2, h]])
    c, s = np.cos(p[4]), np.sin(p[4])
    rot = np.array([[c, s], [-s, c]])  # rotation about +y in the x-z plane
    return pts @ rot.T + np.array([p[0], p[2]])


def plot_paths(path, results, demo, start, cfg):
    plt = _plt()
    from matplotlib.patches import Polygon

    coll = "off" if "off" in cfg.collisions else cfg.collisions[0]
    fig, axes = plt.subplots(1, len(cfg.methods) + 1, figsize=(3.6 * (len(cfg.methods) + 1), 4.2), sharey=True)
    d = demos_io.resample(demo, 0.05).pose
    series = [("DEMO", d)] + [(m.upper(), None) for m in cfg.methods]
    for ax, (name, poses) in zip(axes, series):
        if poses is None:
            st = results[(name.lower(), coll)]
            b = int(np.argmin(np.linalg.norm((st.starts - start)[:, [0, 2, 4]] * [1, 1, 0.1], axis=1)))
            end = int(st.steps[b])
            poses = np.concatenate([st.starts[b][None], st.poses[b, :end]])
        for k in range(0, len(poses), max(1, len(poses) // 40)):
            ax.add_patch(Polygon(_l_outline(poses[k]) * 1e3, closed=True, fc="gold", ec="none", alpha=0.08))
        ax.add_patch(Polygon(_l_outline(poses[-1]) * 1e3, closed=True, fc="limegreen", ec="g", alpha=0.5))
        ax.plot(poses[:, 0] * 1e3, poses[:, 2] * 1e3, "r-", lw=1.2)
        # The fixture (ridge, lip, end wall) as a position reference, from the default geometry.
        ax.add_patch(Polygon([[-20.5, 0], [-5.5, 0], [-5.5, 2], [-20.5, 2]], closed=True, fc="steelblue", alpha=0.6))
        ax.add_patch(Polygon([[19.5, 9], [25.5, 9], [25.5, 19], [19.5, 19]], closed=True, fc="steelblue", alpha=0.6))
        ax.add_patch(Polygon([[25.5, 0], [33.5, 0], [33.5, 19], [25.5, 19]], closed=True, fc="steelblue", alpha=0.6))
        ax.axhline(0, color="k", lw=0.8)
        ax.set_title(name)
        ax.set_xlabel("x [mm]")
        ax.set_aspect("equal")
        ax.set_xlim(-35, 40)
        ax.set_ylim(-5, 110)
    axes[0].set_ylabel("z [mm]")
    fig.suptitle(f"Paths of L's origin and swept area (collisions {coll}; Fig. 6a)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_xztheta(path, results, demos, cfg):
    plt = _plt()
    coll = "off" if "off" in cfg.collisions else cfg.collisions[0]
    st = results[("hgcil", coll)] if "hgcil" in cfg.methods else results[(cfg.methods[0], coll)]
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for d in demos:
        r = demos_io.resample(d, 0.05)
        for j, (k, s) in enumerate(((0, 1e3), (2, 1e3), (4, np.rad2deg(1)))):
            ax[j].plot(r.time - r.time[0], r.pose[:, k] * s, color="gray", lw=1, alpha=0.8,
                       label="DEMO" if d is demos[0] else None)
    end = int(st.steps[0])
    poses = np.concatenate([st.starts[0][None], st.poses[0, :end]])
    t = np.arange(len(poses)) * 0.05
    for j, (k, s, lab) in enumerate(((0, 1e3, "x [mm]"), (2, 1e3, "z [mm]"), (4, np.rad2deg(1), "theta [deg]"))):
        ax[j].plot(t, poses[:, k] * s, "r", lw=1.6, label="HGCIL" if j == 0 else None)
        ax[j].set_ylabel(lab)
        ax[j].grid(alpha=0.3)
    ax[0].legend(loc="upper right", fontsize=8)
    ax[2].set_xlabel("time [s]")
    fig.suptitle(f"HGCIL against {len(demos)} demonstrations (collisions {coll}; Fig. 6b)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
