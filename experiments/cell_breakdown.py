"""Which part of a cell's uncertainty defeats a policy-free controller: success by factor.

Before tuning a learner on the robust distribution, find out what the distribution asks for.
This rolls a constant action (default: the base gains, action 0, under the trainer's
trajectory framework) out on ``--starts`` held-out episodes of the distribution, each its own
start and cell, reads every episode's draw back from its final state (fixture belief error
x, y, yaw; F/T offset per axis; clearance; friction; grasp offset and tilt; servo stiffness)
and reports, for each factor, the success rate in the low / middle / high third of its range
(with 95 % Wilson intervals), so a factor that decides seating shows as a slope.

    python -m hybrid_assembly.experiments.cell_breakdown --starts 128 [--skill DIR] [--action NAME] [--task T --preset P]
    python -m hybrid_assembly.experiments.cell_breakdown --starts 128 --run RUN_DIR [--epoch N]   (a learner)
    python -m hybrid_assembly.experiments.cell_breakdown --starts 128 --lip-rule [zmin=1.2,fz=-3,...]

``--lip-rule`` is a policy-free *feedback* baseline (:class:`LipRule`): the base gains, and,
whenever the observation says the part is stalled on the fixture's lip, a soft push toward
+x. It reads only what a deployed policy reads, so what it seats a memoryless learned policy
can seat.

Prints the table, writes ``cell_breakdown.json`` (every episode's factors and outcome),
``cell_breakdown.md`` and ``cell_breakdown.png`` (success per third, one panel per factor)
to ``--out``. Measured results: ``docs/uncertainty.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from hybrid_assembly import configs, envs
from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.experiments import baselines
from hybrid_assembly.learning import train
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import rollout


@dataclasses.dataclass(frozen=True)
class LipRule:
    """A hand-written state-feedback rule on the policy's observation (no privileged input).

    It acts with the base gains until the part is *held on the lip*: more than ``zmin`` above
    the goal in the believed frame, moving slower than ``vmax``, pressing down harder than
    ``-fz`` on the (biased) wrist sensor, after policy step ``after``. Then it adds the twist
    ``push`` along +x (a_p x, 1 = the action space's full 10 mm/s) and softens the position
    gain to ``pd`` (the K_p^p exponent: -1 is base / pd_range). Under the robust
    distribution the base gains jam there whenever the fixture is believed on the -x side."""

    zmin: float = 1.2
    """Height above the goal [mm] (observation's goal-relative z)."""
    vmax: float = 1.0
    """Speed below which the part counts as stalled [mm/s] (observation's twist)."""
    fz: float = -3.0
    """Measured contact force along z below which it counts as pressing [N]."""
    push: float = 1.0
    """a_p x while held [-1, 1]."""
    pd: float = -1.0
    """K_p^p action while held [-1, 1]."""
    after: int = 100
    """Policy steps before the rule may act (the approach)."""

    def __post_init__(self):
        if not (-1.0 <= self.push <= 1.0 and -1.0 <= self.pd <= 1.0):
            raise ValueError(f"push and pd are actions in [-1, 1], got push={self.push}, pd={self.pd}")
        if self.vmax <= 0:
            raise ValueError(f"vmax must be > 0, got {self.vmax}")

    @classmethod
    def parse(cls, text: str) -> LipRule:
        """``"zmin=1.0,fz=-2"`` (any of the fields; empty: the defaults)."""
        names = sorted(f.name for f in dataclasses.fields(cls))
        kw = {}
        for item in filter(None, (t.strip() for t in text.split(","))):
            k, eq, v = (t.strip() for t in item.partition("="))
            if not eq or k not in names:
                raise ValueError(f"--lip-rule takes name=value pairs of {names}, got {item!r}")
            try:
                kw[k] = int(v) if k == "after" else float(v)
            except ValueError:
                raise ValueError(f"--lip-rule: {k} takes a number, got {v!r}") from None
        return cls(**kw)

    def held(self, obs: jax.Array, step: jax.Array, env_cfg) -> jax.Array:
        """Per env: is the part held on the lip? ``obs`` [B, obs], laid out as
        :data:`~hybrid_assembly.envs.insertion.OBS_BLOCKS` (each block scaled as the env's
        ``observe`` scales it)."""
        blk = env_lib.OBS_BLOCKS
        rel_z = obs[:, blk["goal_pose"]][:, 2] * env_cfg.reward.p_max[2] * 1e3
        speed = jnp.linalg.norm(obs[:, blk["twist"]][:, :3] * jnp.asarray(env_cfg.obs_vel_scale[:3]), axis=1) * 1e3
        f_z = obs[:, blk["wrench"]][:, 2] * env_cfg.reward.f_max[2]
        return (rel_z > self.zmin) & (speed < self.vmax) & (f_z < self.fz) & (step > self.after)

    def act(self, a0: jax.Array, obs: jax.Array, step: jax.Array, env_cfg) -> jax.Array:
        """The base action ``a0`` (``[A]`` or ``[B, A]``, layout ``[a_p (6), K_p^p, ...]``), pushed where held."""
        pushed = a0.at[..., 0].set(self.push).at[..., 6].set(self.pd)
        return jnp.where(self.held(obs, step, env_cfg)[:, None], pushed, a0)

    def label(self) -> str:
        d = dataclasses.asdict(self)
        return "lip rule (" + ", ".join(f"{k} {v:g}" for k, v in d.items()) + ")"


def factors(final_state) -> dict[str, np.ndarray]:
    """Every episode's draw (leading axis: the batch) by factor name, in readable units."""
    ps = final_state.pipeline_state
    fx, bias, cell = np.asarray(ps.calib.fixture), np.asarray(ps.calib.bias), ps.cell
    out = {"fixture x [mm]": fx[:, 0] * 1e3, "fixture y [mm]": fx[:, 1] * 1e3, "fixture yaw [mrad]": fx[:, 2] * 1e3}
    for i, ax in enumerate("xyz"):
        out[f"F/T offset f{ax} [N]"] = bias[:, i]
    for i, ax in enumerate("xyz"):
        out[f"F/T offset t{ax} [N m]"] = bias[:, 3 + i]
    gp = np.asarray(cell.grasp_pos) * 1e3
    out.update({"clearance [mm]": np.asarray(cell.clearance) * 1e3, "friction": np.asarray(cell.friction),
                "grasp x [mm]": gp[:, 0], "grasp y [mm]": gp[:, 1], "grasp z [mm]": gp[:, 2],
                "grasp tilt [deg]": np.degrees(np.asarray(cell.grasp_tilt)),
                "servo stiffness x": np.asarray(cell.servo_gain)})
    return {k: np.broadcast_to(v, fx[:, 0].shape) for k, v in out.items()}


def by_thirds(values: np.ndarray, success: np.ndarray) -> list[dict] | None:
    """Success in the low / middle / high third of ``values``' observed range (None if it does
    not vary)."""
    lo, hi = float(np.min(values)), float(np.max(values))
    if hi - lo < 1e-9:
        return None
    edges = np.linspace(lo, hi, 4)
    rows = []
    for i in range(3):
        m = (values >= edges[i]) & ((values < edges[i + 1]) if i < 2 else (values <= edges[i + 1]))
        k, n = int(np.sum(success[m])), int(np.sum(m))
        ci = rollout.wilson_interval(k, n)
        rows.append({"from": float(edges[i]), "to": float(edges[i + 1]), "n": n, "success": k / max(n, 1),
                     "lo": float(ci[0]), "hi": float(ci[1])})
    return rows


def run(cfg: train.TrainConfig, starts: int = 128, action: str = "neutral a = 0 (s 0.5, K_p^p 10)",
        out: pathlib.Path | None = None, policies=None, labels=None, twist=None, twist_from: int = 0,
        rule: LipRule | None = None, log=print) -> list[dict]:
    """Roll ``action`` (a name of :data:`baselines.ACTIONS`) or each of ``policies``
    (:class:`~hybrid_assembly.learning.policy.Policy` objects, deterministic; one compiled
    program for all, the policy is its argument), or ``action`` under the feedback ``rule``,
    out on ``starts`` held-out episodes (the
    trainer's evaluation episodes for ``cfg.seed``); returns one ``{"episodes": ..., "factors":
    {name: thirds}, "summary": ...}`` per policy (one for the action). A skill trained here is
    kept in ``out/skill`` (and reused from there)."""
    policy = None if not policies else policies[0]
    known = baselines.CONSTANTS
    if policy is None and action not in known:
        raise ValueError(f"unknown action {action!r}; choose one of {sorted(known)}")
    pol, ref = train.trajectory_level(cfg, out, log=log)
    genv = train.build_env(cfg, pol, ref)
    space = action_spaces.get_action_space(cfg.env.action_space)
    a = a0 = baselines.constant_action(space, *known[action]) if policy is None else None
    if twist is not None and a is not None:  # a steady extra twist a_p (in [-1, 1] per axis) on top
        a = a.at[:6].set(jnp.asarray(twist, jnp.float32))
    keys = train.eval_keys(cfg.seed, starts)
    v_reset, v_step = jax.vmap(genv.reset), jax.vmap(genv.step)

    def go(keys, pol):  # the policy is an argument: the seeds of a run share one compiled program
        def act(s):
            if pol is not None:
                return pol.act(s.obs)
            if rule is not None:
                return rule.act(jnp.broadcast_to(a0, (s.obs.shape[0], a0.shape[0])), s.obs,
                                s.pipeline_state.step, cfg.env)
            # The twist from policy step ``twist_from`` on (an open-loop, blind rule: no reading used).
            late = (s.pipeline_state.step >= twist_from)[:, None]
            return jnp.where(late, a, a0)

        stats = rollout.run_episodes(v_step, act, v_reset(keys), cfg.env.episode_length)
        # Where each episode ended: the part's true pose in the real fixture's frame.
        return stats, jax.vmap(genv.unwrapped.true_pose)(stats.final_state.pipeline_state.data)

    jitted = jax.jit(go)
    results = []
    for k, pol_k in enumerate(policies or [None]):
        name = (labels[k] if labels else None) or (action if twist is None else f"{action} + a_p {list(twist)}"
                                                    + (f" from step {twist_from}" if twist_from else ""))
        if rule is not None and pol_k is None:
            name = f"{action} + {rule.label()}"
        t0 = time.perf_counter()
        stats, end_pose = jax.device_get(jitted(keys, pol_k))
        log(f"{starts} episodes of {name!r} in {time.perf_counter() - t0:.0f} s")
        success = np.asarray(stats.success)
        f = factors(stats.final_state)
        summary = {k2: float(v) for k2, v in jax.device_get(rollout.summarize(stats, genv.dt)).items()}
        table = {n: by_thirds(v, success) for n, v in f.items()}
        episodes = [{"success": bool(success[i]), "force_stop": bool(stats.force_violation[i]),
                     "steps": int(stats.steps[i]), "end_x_mm": float(end_pose[i, 0] * 1e3),
                     "end_z_mm": float(end_pose[i, 2] * 1e3), "end_theta_mrad": float(end_pose[i, 4] * 1e3),
                     **{k2: float(v[i]) for k2, v in f.items()}} for i in range(starts)]
        results.append({"action": name, "starts": starts, "summary": summary,
                        "factors": {k2: v for k2, v in table.items() if v}, "episodes": episodes})
    return results


def format_table(res: dict) -> str:
    s = res["summary"]
    lines = [f"{res['action']} on {res['starts']} held-out episodes: seated {s['success']:.2f} "
             f"[{s['success_lo']:.2f}-{s['success_hi']:.2f}], force stops {s['force_violation']:.2f}", "",
             "| factor | low third | middle third | high third | spread |", "|---|---|---|---|---|"]
    rows = sorted(res["factors"].items(), key=lambda kv: -(max(r["success"] for r in kv[1]) - min(r["success"] for r in kv[1])))
    for name, thirds in rows:
        cells = [f"{r['success']:.2f} [{r['lo']:.2f}-{r['hi']:.2f}] ({r['from']:+.2f}..{r['to']:+.2f}, n {r['n']})"
                 for r in thirds]
        spread = max(r["success"] for r in thirds) - min(r["success"] for r in thirds)
        lines.append(f"| {name} | {' | '.join(cells)} | {spread:.2f} |")
    failed = [e for e in res["episodes"] if not e["success"] and "end_x_mm" in e]
    if failed:
        med = {k: float(np.median([e[k] for e in failed])) for k in ("end_x_mm", "end_z_mm", "end_theta_mrad")}
        lines += ["", f"{len(failed)} unseated episodes end (median, true fixture frame, goal at 0) at x "
                  f"{med['end_x_mm']:+.2f} mm, z {med['end_z_mm']:+.2f} mm, theta {med['end_theta_mrad']:+.1f} mrad"]
    return "\n".join(lines)


def plot(path: pathlib.Path, res: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = list(res["factors"].items())
    cols = 4
    fig, axes = plt.subplots(-(-len(items) // cols), cols, figsize=(3.2 * cols, 2.4 * -(-len(items) // cols)),
                             squeeze=False, sharey=True)
    for ax, (name, thirds) in zip(axes.flat, items):
        x = [(r["from"] + r["to"]) / 2 for r in thirds]
        y = np.array([r["success"] for r in thirds])
        err = np.array([[r["success"] - r["lo"] for r in thirds], [r["hi"] - r["success"] for r in thirds]])
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3)
        ax.set_title(name, fontsize=9)
        ax.set_ylim(-0.05, 1.05)
    for ax in list(axes.flat)[len(items):]:
        ax.axis("off")
    fig.suptitle(f"{res['action']}: seated by thirds of each factor ({res['starts']} episodes, 95 % intervals)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--starts", type=int, default=128)
    p.add_argument("--skill", default=None, help="a trained skill folder (default: train one)")
    p.add_argument("--action", default="neutral a = 0 (s 0.5, K_p^p 10)",
                   choices=sorted(baselines.CONSTANTS),
                   help="the constant action (the per-axis ones need P-14 or P-24)")
    p.add_argument("--task", default="l_insertion", choices=sorted(envs.TASKS),
                   help="task of the constant action's episodes (a --run brings its own)")
    p.add_argument("--preset", default="cpu", choices=sorted(train.PRESETS),
                   help="training preset whose env and skill settings are used (default cpu)")
    p.add_argument("--framework", default=None, choices=baselines.FRAMEWORKS)
    p.add_argument("--twist", default=None,
                   help="a steady extra twist on the constant action: six numbers in [-1, 1], comma-separated "
                        "(a_p, scaled by the action space's pose_scale: 1 = 10 mm/s or 0.1 rad/s)")
    p.add_argument("--twist-from", type=int, default=0, help="apply --twist from this policy step on (default 0)")
    p.add_argument("--lip-rule", nargs="?", const="", default=None, metavar="NAME=VALUE,...",
                   help="the feedback baseline LipRule on top of the action (optionally its fields, e.g. "
                        "'zmin=1.2,fz=-3,push=1,pd=-1'); not with --twist")
    p.add_argument("--run", type=pathlib.Path, default=None,
                   help="a training run: each seed's policy of --epoch instead of a constant action")
    p.add_argument("--epoch", type=int, default=None, help="with --run: an evaluated epoch (default: the last)")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/cell_breakdown"))
    a = p.parse_args(argv)
    if a.starts < 3:
        p.error("--starts must be >= 3 (one per third)")
    twist = None
    if a.twist is not None:
        try:
            twist = [float(v) for v in a.twist.split(",")]
        except ValueError:
            p.error(f"--twist takes six numbers, got {a.twist!r}")
        if len(twist) != 6 or max(abs(v) for v in twist) > 1:
            p.error(f"--twist takes six numbers in [-1, 1], got {a.twist!r}")
    rule = None
    if a.lip_rule is not None:
        if twist is not None or a.run is not None:
            p.error("--lip-rule acts on a constant action: not with --twist or --run")
        try:
            rule = LipRule.parse(a.lip_rule)
        except ValueError as e:
            p.error(str(e))
    a.out.mkdir(parents=True, exist_ok=True)
    if a.run is not None:
        from hybrid_assembly.learning import checkpoints, runs

        try:
            cfg, _ = runs.read_config(a.run)
            epoch = a.epoch if a.epoch is not None else max(checkpoints.snapshot_epochs(a.run) or [None])
            epoch, policies, _ = checkpoints.load_policies(a.run, epoch)
        except (checkpoints.RunError, ValueError) as e:
            p.error(str(e))
        # The run's own skill and the trainer's held-out episodes of its first seed.
        cfg = configs.override(cfg, {"skill_path": str(a.run / "skill")}) if (a.run / "skill").is_dir() else cfg
        seeds = [jax.tree.map(lambda x, i=i: jnp.asarray(x[i]), policies) for i in range(cfg.num_seeds)]
        results = run(cfg, a.starts, out=None, policies=seeds,
                      labels=[f"{a.run.name} seed {cfg.seed + i} epoch {epoch}" for i in range(cfg.num_seeds)])
    else:
        over = {"skill_path": a.skill} if a.skill else {}
        if a.framework:
            over["framework"] = a.framework
        results = run(train.make_config(a.preset, over, task=a.task, uncertainty="robust"), a.starts, a.action, out=a.out,
                      twist=twist, twist_from=a.twist_from, rule=rule)
    tables = "\n\n".join(format_table(r) for r in results)
    print(tables)
    (a.out / "cell_breakdown.json").write_text(json.dumps(results if len(results) > 1 else results[0], indent=1))
    (a.out / "cell_breakdown.md").write_text(tables + "\n")
    for i, r in enumerate(results):
        plot(a.out / ("cell_breakdown.png" if len(results) == 1 else f"cell_breakdown_{i}.png"), r)
    print(f"wrote {a.out}/cell_breakdown.{{json,md,png}}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
