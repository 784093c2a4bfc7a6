"""Policy-free baselines: which constant controller settings seat L, under which trajectory level.

Before a learner is tuned, the task must be shown learnable: this experiment holds one P-14
action for a whole episode (no learning at all) and rolls it out from fixed starts of the
paper's start distribution (the same starts the trainer evaluates on, for the same seed) under
each trajectory framework. It reports, per (framework, action), the fraction seated within
the task's tolerance, the fraction ended by the force fail-safe, the time to insert, the peak
contact force and the return. SAC's evaluation is judged against these numbers.

    hybrid-assembly experiment baselines --out runs/baselines [--starts 32 --frameworks hgcil vanilla ...]

Writes ``baselines.csv`` (one row per framework and action), ``baselines.md`` (the table) and
``baselines.png`` (success and time to insert per action, one group per framework).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import pathlib
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from hybrid_assembly import configs
from hybrid_assembly.imitation import guidance
from hybrid_assembly.learning import train
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import rollout

# name -> (selection s, PD exponent, PI exponent): a = [a_p = 0, pd, pi, 2 s - 1] (Table I layout).
ACTIONS: dict[str, tuple[float, float, float]] = {
    "neutral a = 0 (s 0.5, K_p^p 10)": (0.5, 0.0, 0.0),
    "stiff position (s 1, K_p^p 40)": (1.0, 1.0, 0.0),
    "position (s 1, K_p^p 10)": (1.0, 0.0, 0.0),
    "compliant (s 0.25, K_p^p 10)": (0.25, 0.0, 0.0),
    "compliant stiff (s 0.25, K_p^p 40, K_p^f x5)": (0.25, 1.0, 1.0),
    "soft PD (s 0.5, K_p^p 2.5)": (0.5, -1.0, 0.0),
    "force only (s 0)": (0.0, 0.0, 0.0),
}
"""The constant actions tried (the mapping of actions to gains: :mod:`hybrid_assembly.robot.action_spaces`)."""

FRAMEWORKS = guidance.FRAMEWORKS

ORACLE_ACTIONS: dict[str, tuple] = {
    "position-leaning (s 0.75, K_p^p 10)": (0.75, 0.0, 0.0),
    "neutral a = 0 (s 0.5, K_p^p 10)": (0.5, 0.0, 0.0),
    "position but z 0.5, K_p^f x5 (s 1 1 0.5 1 1 1)": ((1.0, 1.0, 0.5, 1.0, 1.0, 1.0), 0.0, 1.0),
}
"""The constant actions of the scripted path that knows the true fixture: s 0.75 rides out
the unknown grasp (stiff position control fights a tilted part into its seat) and the F/T
offset (a softer mix lets it drive the part); the third holds position on every axis but z,
where it mixes force in with 5x the force gain (an insertion along z, HDMI's: a lateral F/T
offset cannot push the part into the walls). A selection per axis needs an action space with
six (P-14, P-24); on the others the row is skipped."""


PER_AXIS_ACTIONS: dict[str, tuple] = {
    "position but z 0.5, K_p^f x5 (s 1 1 0.5 1 1 1)": ((1.0, 1.0, 0.5, 1.0, 1.0, 1.0), 0.0, 1.0),
    "position but z 0.5 (s 1 1 0.5 1 1 1)": ((1.0, 1.0, 0.5, 1.0, 1.0, 1.0), 0.0, 0.0),
}
"""Constant actions with a selection per axis (``--per-axis``: P-14 and P-24 only): position
across the insertion axis and in rotation, a force-position mix along z. Under HGCIL on HDMI's
robust cells they seat far more than any single selection (docs/results.md)."""


def constant_action(space: action_spaces.ActionSpace, s: float, pd: float, pi: float) -> jnp.ndarray:
    """The P-9/14/19/24 action with no extra twist and the given selection and gain exponents."""
    return action_spaces.nominal_action(space, s=s, pd=pd, pi=pi)


def run(cfg: train.TrainConfig, frameworks=("hgcil", "vanilla", "recorded"), actions: dict | None = None,
        starts: int = 32, skills: dict[str, str] | None = None, log: Callable[[str], None] = print) -> list[dict]:
    """One row per (framework, action): success, trips, time to insert, peak force, return.

    The starts are the trainer's evaluation starts for ``cfg.seed`` (``starts`` of them).
    ``skills`` maps a skill method (hgcil, gcbc, bc) to a trained skill folder; skills not
    given are trained as ``hybrid-assembly train`` would."""
    actions = ACTIONS if actions is None else actions
    skills = skills or {}
    rows = []
    for fw in frameworks:
        method = train.guidance.SKILL_METHOD.get(fw)
        fcfg = dataclasses.replace(cfg, framework=fw, skill_path=skills.get(method))
        pol, ref = train.trajectory_level(fcfg, None, log=log)
        genv = train.build_env(fcfg, pol, ref)
        space = genv.unwrapped.action_space
        acts = jnp.stack([constant_action(space, *v) for v in actions.values()])
        keys = train.eval_keys(cfg.seed, starts)
        v_reset, v_step = jax.vmap(genv.reset), jax.vmap(genv.step)

        def one(a, v_step=v_step, v_reset=v_reset, keys=keys, dt=genv.dt):
            res = rollout.run_episodes(v_step, lambda st: jnp.broadcast_to(a, (starts, a.shape[0])), v_reset(keys),
                                       cfg.env.episode_length)
            return rollout.summarize(res, dt)

        t0 = time.perf_counter()
        out = jax.device_get(jax.jit(jax.vmap(one))(acts))
        log(f"  {fw}: {len(actions)} actions x {starts} starts in {time.perf_counter() - t0:.0f} s")
        for i, name in enumerate(actions):
            s, pd, pi = actions[name]
            row = {"framework": fw, "action": name, "s": s, "pd": pd, "pi": pi, "starts": starts}
            row.update({k: float(v[i]) for k, v in out.items()})
            rows.append(row)
            log(f"    {name:44s} seated {row['success']:5.0%}  tripped {row['force_violation']:5.0%}  "
                f"time {row['time_to_insert']:5.1f} s  peak {row['peak_force']:5.1f} N  return {row['return']:7.1f}")
    return rows


def run_oracle(cfg: train.TrainConfig, actions: dict | None = None, starts: int = 64,
               log: Callable[[str], None] = print) -> list[dict]:
    """Rows of the scripted path through the fixture laid in the fixture's TRUE frame
    (:func:`hybrid_assembly.sim.scripted.oracle_targets`): what seats when the belief error of
    the fixture pose is known. The other draws (F/T offset, clearance, friction, grasp, servos)
    stay unknown to it. The starts and cells are the trainer's evaluation ones, as for
    :func:`run`: if this path does not seat nearly everywhere, the distribution asks for
    more than a policy can feel."""
    from hybrid_assembly.envs import insertion as env_lib

    from hybrid_assembly import envs
    from hybrid_assembly.sim import scripted

    actions = ORACLE_ACTIONS if actions is None else actions
    env = envs.load(cfg.env.task, config=cfg.env)
    keys = train.eval_keys(cfg.seed, starts)
    state0 = jax.jit(jax.vmap(env.reset))(keys)
    p0 = jax.vmap(lambda st: env_lib.measure_state(env, st).p)(state0)
    length = cfg.env.episode_length
    targets = jnp.asarray(scripted.oracle_targets(env, p0, state0.pipeline_state.calib.fixture, length))
    v_step = jax.vmap(env.step)
    actions = {k: v for k, v in actions.items() if np.ndim(v[0]) == 0 or len(v[0]) == env.action_space.n_s}
    acts = jnp.stack([constant_action(env.action_space, *v) for v in actions.values()])

    def one(a):
        def step(st, i):
            return v_step(env_lib.set_target(st, targets[:, i]), jnp.broadcast_to(a, (starts, a.shape[0])))

        return rollout.summarize(rollout.rollout(step, state0, length)[0], env.dt)

    t0 = time.perf_counter()
    out = jax.device_get(jax.jit(jax.vmap(one))(acts))
    log(f"  scripted path, true fixture: {len(actions)} actions x {starts} starts in {time.perf_counter() - t0:.0f} s")
    rows = []
    for i, name in enumerate(actions):
        s_, pd, pi = actions[name]
        s_ = s_ if np.ndim(s_) == 0 else " ".join(f"{x:g}" for x in s_)
        row = {"framework": "scripted (true fixture)", "action": name, "s": s_, "pd": pd, "pi": pi, "starts": starts}
        row.update({k: float(v[i]) for k, v in out.items()})
        rows.append(row)
        log(f"    {name:44s} seated {row['success']:5.0%}  tripped {row['force_violation']:5.0%}")
    return rows


def write(out: pathlib.Path, rows: list[dict], cfg: train.TrainConfig) -> None:
    """``baselines.csv``, ``baselines.md``, ``baselines.png`` and ``config.json`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "baselines.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = ["| framework | constant action | seated [95 % interval] | force fail-safe | time to insert [s] | "
             "peak force [N] | return |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['framework']} | {r['action']} | {format_success(r)} | {r['force_violation']:.0%} | "
                     f"{format_ci(r, 'time_to_insert', '.1f')} | {format_ci(r, 'peak_force', '.1f')} | {r['return']:.1f} |")
    (out / "baselines.md").write_text("\n".join(lines) + "\n")
    (out / "config.json").write_text(json.dumps(configs.to_dict(cfg), indent=1))
    plot(out / "baselines.png", rows)


def format_success(r: dict, prefix: str = "") -> str:
    """``62 % [50-73]``: a success rate with its 95 % interval (Wilson), in percent."""
    return (f"{r[prefix + 'success']:.0%} [{100 * r[prefix + 'success_lo']:.0f}-"
            f"{100 * r[prefix + 'success_hi']:.0f}]")


def format_ci(r: dict, key: str, spec: str, prefix: str = "") -> str:
    """``7.3 ± 0.4``: a mean with the half-width of its 95 % interval (``-`` where undefined)."""
    m, ci = r[prefix + key], r.get(prefix + key + "_ci", float("nan"))
    if m != m:
        return "-"
    return format(m, spec) + ("" if ci != ci else f" ± {format(ci, spec)}")


def plot(path: pathlib.Path, rows: list[dict]) -> None:
    """Seated fraction (bars) and time to insert (dots) per constant action, grouped by framework."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fws = list(dict.fromkeys(r["framework"] for r in rows))
    acts = list(dict.fromkeys(r["action"] for r in rows))
    fig, ax = plt.subplots(figsize=(max(7, 1.6 * len(fws) * len(acts) / 3), 4.2))
    width = 0.8 / len(acts)
    for j, a in enumerate(acts):
        xs = [i + (j - (len(acts) - 1) / 2) * width for i in range(len(fws))]
        ys = [next((r["success"] for r in rows if r["framework"] == f and r["action"] == a), 0.0) for f in fws]
        ax.bar(xs, ys, width, label=a)
    ax.set_xticks(range(len(fws)), fws)
    ax.set_ylabel("fraction seated (no learning)")
    ax.set_ylim(0, 1.05)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("policy-free baselines: one constant P-14 action per episode")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(out: pathlib.Path, cfg: train.TrainConfig, frameworks, starts: int, skills: dict[str, str] | None = None,
         log=print, oracle: bool = True, per_axis: bool = False) -> list[dict]:
    cells = "the nominal cell" if cfg.env.uncertainty.nominal else "a cell of the run's uncertainty each"
    actions = dict(ACTIONS)
    if per_axis:
        if action_spaces.get_action_space(cfg.env.action_space).n_s != 6:
            raise ValueError(f"--per-axis needs an action space with a selection per axis (P-14, P-24), "
                             f"not {cfg.env.action_space}")
        actions.update(PER_AXIS_ACTIONS)
    log(f"policy-free baselines: {len(actions)} constant actions x {list(frameworks)} x {starts} episodes "
        f"(seed {cfg.seed}; {cells}), collisions {'on' if cfg.env.scene.collisions else 'off'}")
    rows = run(cfg, frameworks, actions=actions, starts=starts, skills=skills, log=log)
    if oracle:
        rows += run_oracle(cfg, starts=starts, log=log)
    write(pathlib.Path(out), rows, cfg)
    log(f"wrote {out}/baselines.csv, baselines.md, baselines.png")
    return rows
