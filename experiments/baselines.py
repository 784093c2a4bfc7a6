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
from hybrid_assembly.envs import insertion as env_lib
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
    "position across, z and rotation 0.5, K_p^f x5 (s 1 1 0.5 0.5 0.5 0.5)": ((1.0, 1.0, 0.5, 0.5, 0.5, 0.5), 0.0, 1.0),
    "across and z 0.5, rotation position, K_p^f x5 (s 0.5 0.5 0.5 1 1 1)": ((0.5, 0.5, 0.5, 1.0, 1.0, 1.0), 0.0, 1.0),
}
"""Constant actions with a selection per axis (``--per-axis``: P-14 and P-24 only): position or
a mix across the insertion axis (a lead-in chamfer steers a compliant part), a force-position
mix along z, in rotation position or the mix (a part tilted in the hand needs to turn as the
walls straighten it). Under HGCIL on HDMI's
robust cells they seat far more than any single selection (docs/results.md)."""

CONSTANTS: dict[str, tuple] = {**ACTIONS, **PER_AXIS_ACTIONS}
"""Every named constant action (the single-selection ones and the per-axis ones), for tools that
take one by name (``cell_breakdown``, ``target_probe``)."""


@dataclasses.dataclass(frozen=True)
class ForceTwist:
    """A memoryless force-feedback rule on top of a constant action, reading only the observation.

    Once the part is less than ``below`` above the goal (the observation's goal-relative z, in
    the believed frame), the extra twist across the insertion axis is ``a_p[x, y] = -gain * f[x, y]``
    of the step-mean wrench as the policy reads it (noisy, with the sensor's offset), clipped to
    the action box: the part yields to a wall's push. On an axis under position control the PD
    loop settles where ``K_p^p p_e = -a_p * pose_scale``, so the target moves
    ``gain * pose_scale / K_p^p`` per newton (0.02 mm/N at gain 0.02 with the base gains). What
    it seats, a learned memoryless policy can seat: it is a lower bound on what learning can
    reach where no constant action does."""

    gain: float = 0.02
    """a_p per newton of measured force (a_p in [-1, 1]; 1 is the action space's pose_scale, 10 mm/s)."""
    below: float | None = None
    """Height above the goal [m] under which the rule acts (None, the default: always). On
    HDMI's port with its lead-in the part meets the chamfer 7.2-8 mm above the goal, so a rule
    held to below 7 mm (1 mm into the channel; this default until git f55f40a) never acts where
    it is needed: 25 % of the 64 robust episodes against 61-66 % acting always (docs/tasks.md)."""

    def __post_init__(self):
        if not self.gain >= 0:
            raise ValueError(f"ForceTwist gain must be >= 0 (a_p per N), got {self.gain}")
        if self.below is not None and not self.below > 0:
            raise ValueError(f"ForceTwist below must be > 0 [m] or None, got {self.below}")

    def act(self, a0: jax.Array, obs: jax.Array, env_cfg) -> jax.Array:
        """``a0`` (``[A]`` or ``[B, A]``, a_p first) with the twist across where the rule acts; ``obs`` ``[B, obs]``."""
        return force_twist(a0, obs, self.gain, jnp.inf if self.below is None else self.below, env_cfg)

    def label(self) -> str:
        where = "" if self.below is None else f" below {self.below * 1e3:g} mm"
        return f"force twist {self.gain:g}/N{where}"


def force_twist(a0: jax.Array, obs: jax.Array, gain, below, env_cfg) -> jax.Array:
    """:meth:`ForceTwist.act` with ``gain`` and ``below`` as (traceable) numbers: a row of
    baselines with gain 0 is the constant action itself, so rows with and without the rule share
    one compiled program (``below = inf``: always)."""
    rel_z = obs[:, env_lib.OBS_BLOCKS["goal_pose"]][:, 2] * env_cfg.reward.p_max[2]
    a0 = jnp.broadcast_to(a0, (obs.shape[0], a0.shape[-1]))
    return jnp.where((rel_z < below)[:, None], env_lib.yield_to_force(env_cfg, a0, obs, gain), a0)


def constant_action(space: action_spaces.ActionSpace, s: float, pd: float, pi: float) -> jnp.ndarray:
    """The P-9/14/19/24 action with no extra twist and the given selection and gain exponents."""
    return action_spaces.nominal_action(space, s=s, pd=pd, pi=pi)


Row = tuple[str, tuple, "ForceTwist | None"]
"""One baseline row to roll out: (name, (s, pd, pi) of :func:`constant_action`, feedback rule or None)."""


def _rows(actions: dict, twists=(), twist_on: str | None = None) -> list[Row]:
    rows = [(name, v, None) for name, v in actions.items()]
    if twists:
        if twist_on not in actions:
            raise ValueError(f"the force twist acts on one of the actions {sorted(actions)}, got {twist_on!r}")
        rows += [(f"{twist_on} + {t.label()}", actions[twist_on], t) for t in twists]
    return rows


def _programs(space, rows: list[Row]):
    """The rows as batched arrays for one vmapped program: actions ``[R, A]``, gains and heights ``[R]``."""
    acts = jnp.stack([constant_action(space, *v) for _, v, _ in rows])
    gains = jnp.asarray([0.0 if t is None else t.gain for _, _, t in rows], jnp.float32)
    below = jnp.asarray([jnp.inf if t is None or t.below is None else t.below for _, _, t in rows], jnp.float32)
    return acts, gains, below


def _row(framework: str, name: str, v: tuple, twist, starts: int, out: dict, i: int) -> dict:
    s_, pd, pi = v
    s_ = s_ if np.ndim(s_) == 0 else " ".join(f"{x:g}" for x in s_)
    row = {"framework": framework, "action": name, "s": s_, "pd": pd, "pi": pi,
           "twist_gain": 0.0 if twist is None else twist.gain,
           "twist_below": "" if twist is None or twist.below is None else twist.below, "starts": starts}
    row.update({k: float(val[i]) for k, val in out.items()})
    return row


def _log_row(log, row: dict) -> None:
    log(f"    {row['action']:44s} seated {format_success(row):13s} tripped {row['force_violation']:5.0%}  "
        f"time {row['time_to_insert']:5.1f} s  peak {row['peak_force']:5.1f} N  return {row['return']:7.1f}")


def run(cfg: train.TrainConfig, frameworks=("hgcil", "vanilla", "recorded"), actions: dict | None = None,
        starts: int = 32, skills: dict[str, str] | None = None, log: Callable[[str], None] = print,
        twists: tuple[ForceTwist, ...] = (), twist_on: str | None = None) -> list[dict]:
    """One row per (framework, action): success, trips, time to insert, peak force, return.

    The starts are the trainer's evaluation starts for ``cfg.seed`` (``starts`` of them).
    ``skills`` maps a skill method (hgcil, gcbc, bc) to a trained skill folder; skills not
    given are trained as ``hybrid-assembly train`` would. Each of ``twists`` adds a row of the
    action ``twist_on`` with that :class:`ForceTwist` rule on top (same program, same episodes)."""
    actions = ACTIONS if actions is None else actions
    todo = _rows(actions, twists, twist_on)
    if not todo:
        return []
    skills = skills or {}
    rows = []
    for fw in frameworks:
        method = train.guidance.SKILL_METHOD.get(fw)
        fcfg = dataclasses.replace(cfg, framework=fw, skill_path=skills.get(method))
        pol, ref = train.trajectory_level(fcfg, None, log=log)
        genv = train.build_env(fcfg, pol, ref)
        acts, gains, below = _programs(genv.unwrapped.action_space, todo)
        keys = train.eval_keys(cfg.seed, starts)
        v_reset, v_step = jax.vmap(genv.reset), jax.vmap(genv.step)

        def one(a, g, b, v_step=v_step, v_reset=v_reset, keys=keys, dt=genv.dt):
            res = rollout.run_episodes(v_step, lambda st: force_twist(a, st.obs, g, b, cfg.env), v_reset(keys),
                                       cfg.env.episode_length)
            return rollout.summarize(res, dt)

        t0 = time.perf_counter()
        out = jax.device_get(jax.jit(jax.vmap(one))(acts, gains, below))
        log(f"  {fw}: {len(todo)} actions x {starts} starts in {time.perf_counter() - t0:.0f} s")
        for i, (name, v, tw) in enumerate(todo):
            rows.append(_row(fw, name, v, tw, starts, out, i))
            _log_row(log, rows[-1])
    return rows


SCRIPTED_FRAMES = {"true": "scripted (true fixture)", "believed": "scripted (believed frame)"}
"""Where :func:`run_scripted` lays the task's scripted path, and the framework name of its rows."""


def run_scripted(cfg: train.TrainConfig, frame: str = "true", actions: dict | None = None, starts: int = 64,
                 log: Callable[[str], None] = print, twists: tuple[ForceTwist, ...] = (),
                 twist_on: str | None = None) -> list[dict]:
    """Rows of the task's scripted path (its waypoints at its segment speeds,
    :func:`hybrid_assembly.sim.scripted.oracle_targets`) laid in the fixture's ``frame``:

    - ``"true"``: where the fixture truly is. What seats when the belief error of the fixture
      pose is known; the other draws (F/T offset, clearance, friction, grasp, servos) stay
      unknown to it. If this does not seat nearly everywhere, the distribution asks for more
      than a policy can feel.
    - ``"believed"``: where the robot believes it is, as a blind robot would lay it. The gap
      between the two is what the belief error costs the ideal path; a policy that sees only
      the believed frame has to win it back from the forces it reads.

    The starts and cells are the trainer's evaluation ones, as for :func:`run`; ``twists`` as there."""
    from hybrid_assembly import envs
    from hybrid_assembly.sim import scripted

    if frame not in SCRIPTED_FRAMES:
        raise ValueError(f"frame must be one of {sorted(SCRIPTED_FRAMES)}, got {frame!r}")
    actions = ORACLE_ACTIONS if actions is None else actions
    env = envs.load(cfg.env.task, config=cfg.env)
    keys = train.eval_keys(cfg.seed, starts)
    state0 = jax.jit(jax.vmap(env.reset))(keys)
    p0 = jax.vmap(lambda st: env_lib.measure_state(env, st).p)(state0)
    length = cfg.env.episode_length
    fixtures = np.asarray(state0.pipeline_state.calib.fixture)
    if frame == "believed":
        fixtures = np.zeros_like(fixtures)
    targets = jnp.asarray(scripted.oracle_targets(env, p0, fixtures, length))
    v_step = jax.vmap(env.step)
    actions = {k: v for k, v in actions.items() if np.ndim(v[0]) == 0 or len(v[0]) == env.action_space.n_s}
    if twist_on is not None and twist_on not in actions:
        twists = ()  # the action it would act on does not fit this action space (skipped with it)
    todo = _rows(actions, twists, twist_on)
    if not todo:
        return []
    acts, gains, below = _programs(env.action_space, todo)

    def one(a, g, b):
        def step(st, i):
            return v_step(env_lib.set_target(st, targets[:, i]), force_twist(a, st.obs, g, b, cfg.env))

        return rollout.summarize(rollout.rollout(step, state0, length)[0], env.dt)

    t0 = time.perf_counter()
    out = jax.device_get(jax.jit(jax.vmap(one))(acts, gains, below))
    fw = SCRIPTED_FRAMES[frame]
    log(f"  {fw}: {len(todo)} actions x {starts} starts in {time.perf_counter() - t0:.0f} s")
    rows = []
    for i, (name, v, tw) in enumerate(todo):
        rows.append(_row(fw, name, v, tw, starts, out, i))
        _log_row(log, rows[-1])
    return rows


def run_oracle(cfg: train.TrainConfig, actions: dict | None = None, starts: int = 64,
               log: Callable[[str], None] = print) -> list[dict]:
    """:func:`run_scripted` in the fixture's true frame (is the distribution feasible?)."""
    return run_scripted(cfg, "true", actions, starts, log)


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
    fig, ax = plt.subplots(figsize=(max(7, 1.6 * len(fws) * len(acts) / 3), 4.2 + 0.16 * len(acts)))
    width = 0.8 / len(acts)
    colours = plt.get_cmap("tab20" if len(acts) > 10 else "tab10")
    for j, a in enumerate(acts):  # one colour per action; a feedback rule on top of one is hatched
        xs = [i + (j - (len(acts) - 1) / 2) * width for i in range(len(fws))]
        ys = [next((r["success"] for r in rows if r["framework"] == f and r["action"] == a), 0.0) for f in fws]
        ax.bar(xs, ys, width, label=a, color=colours(j % colours.N), hatch="//" if " + " in a else None,
               edgecolor="black" if " + " in a else None, linewidth=0.5)
    ax.set_xticks(range(len(fws)), fws)
    ax.set_ylabel("fraction seated (no learning)")
    ax.set_ylim(0, 1.05)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2 if len(acts) > 4 else 1)
    ax.set_title("policy-free baselines: constant actions and feedback rules, no learning")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


PER_AXIS_TWIST_ON = "position but z 0.5, K_p^f x5 (s 1 1 0.5 1 1 1)"
NEUTRAL = "neutral a = 0 (s 0.5, K_p^p 10)"


def default_twist_on(space_name: str) -> str:
    """The action a force twist acts on by default: the per-axis constant where the action space
    has a selection per axis (P-14, P-24), else the base gains."""
    return PER_AXIS_TWIST_ON if action_spaces.get_action_space(space_name).n_s == 6 else NEUTRAL


def main(out: pathlib.Path, cfg: train.TrainConfig, frameworks, starts: int, skills: dict[str, str] | None = None,
         log=print, oracle: bool = True, per_axis: bool = False, blind: bool = False,
         twists: tuple[ForceTwist, ...] = (), twist_on: str | None = None, only: tuple[str, ...] = ()) -> list[dict]:
    """The whole table: constant actions (``per_axis``: also :data:`PER_AXIS_ACTIONS`) under each
    framework, the scripted path in the true frame (``oracle``) and in the believed one
    (``blind``), each with the ``twists`` rules on ``twist_on`` (default
    :func:`default_twist_on`); ``only``: just these actions (by name) in every table. Written to ``out``."""
    cells = "the nominal cell" if cfg.env.uncertainty.nominal else "a cell of the run's uncertainty each"
    actions = dict(ACTIONS)
    if per_axis:
        if action_spaces.get_action_space(cfg.env.action_space).n_s != 6:
            raise ValueError(f"--per-axis needs an action space with a selection per axis (P-14, P-24), "
                             f"not {cfg.env.action_space}")
        actions.update(PER_AXIS_ACTIONS)
    if twists:
        twist_on = twist_on or default_twist_on(cfg.env.action_space)
        if twist_on in PER_AXIS_ACTIONS and twist_on not in actions:
            if action_spaces.get_action_space(cfg.env.action_space).n_s != 6:
                raise ValueError(f"--twist-on {twist_on!r} needs an action space with a selection per axis "
                                 f"(P-14, P-24), not {cfg.env.action_space}")
            actions[twist_on] = PER_AXIS_ACTIONS[twist_on]
        if twist_on not in actions:
            raise ValueError(f"--twist-on must name one of the table's actions {sorted(actions)}, got {twist_on!r}")
    scripted_actions = dict(ORACLE_ACTIONS)
    if set(only) & set(PER_AXIS_ACTIONS) - set(actions):  # naming a per-axis action asks for it
        if action_spaces.get_action_space(cfg.env.action_space).n_s != 6:
            raise ValueError(f"--actions: the per-axis actions need an action space with a selection per axis "
                             f"(P-14, P-24), not {cfg.env.action_space}")
        actions.update({k: v for k, v in PER_AXIS_ACTIONS.items() if k in only})
    if only:
        unknown = sorted(set(only) - set(actions) - set(scripted_actions))
        if unknown:
            raise ValueError(f"--actions: unknown {unknown}; the table's actions are {sorted(actions)}, the "
                             f"scripted path's {sorted(scripted_actions)}")
        keep = set(only) | ({twist_on} if twists else set())
        actions = {k: v for k, v in actions.items() if k in keep}
        scripted_actions = {k: v for k, v in scripted_actions.items() if k in keep}
    log(f"policy-free baselines: {len(actions)} constant actions x {list(frameworks)} x {starts} episodes "
        f"(seed {cfg.seed}; {cells}), collisions {'on' if cfg.env.scene.collisions else 'off'}"
        + (f"; force twists {[t.gain for t in twists]} on {twist_on!r}" if twists else ""))
    rows = run(cfg, frameworks, actions=actions, starts=starts, skills=skills, log=log, twists=twists,
               twist_on=twist_on)
    for frame, on in (("true", oracle), ("believed", blind)):
        if on:
            rows += run_scripted(cfg, frame, scripted_actions, starts=starts, log=log, twists=twists,
                                 twist_on=twist_on)
    write(pathlib.Path(out), rows, cfg)
    log(f"wrote {out}/baselines.csv, baselines.md, baselines.png")
    return rows
