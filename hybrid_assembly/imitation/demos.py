"""Human-like demonstrations of an assembly task, executed physically in MuJoCo MJX.

A demonstration is what an operator's hand would do through bilateral teleoperation (poses
every 4 ms) or what AR markers on a hand-held part would record (every 10 ms): the target
path of the part is a perturbed version of the insertion path of :mod:`scripted`, tracked by
the env's own controller through the real fixture geometry, and the recorded poses are those
of L itself. So every recorded pose is physically reachable (no penetration beyond the
contact solver's) and every demonstration really seats. Human-like, in the ways the paper
describes (Sec. V-C, Result 3):

* start poses that differ (the env's start distribution: +-10 mm in x and z, +-6 deg theta),
* speed that varies (per-segment speed factors, bell-shaped velocity within a segment),
* hesitations (extra pauses at some waypoints),
* a slightly wrong insertion angle that is then fixed (descend too upright, stop, re-tilt),
* corrective wiggles and redundant movements in free space (oscillations in x and theta, and a
  detour above the fixture).

Generation is deterministic for a seed; a candidate demo that does not seat, or trips the
force fail-safe, is redrawn from the next sub-seed (the number of redraws is recorded).
"""

from __future__ import annotations

import dataclasses
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from hybrid_assembly import envs
from hybrid_assembly.envs.insertion import measure_state
from hybrid_assembly.imitation import demos_io
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import scripted

MM = 1e-3


@dataclasses.dataclass(frozen=True)
class DemoGenConfig:
    """How demonstrations are generated."""

    n_demos: int = 10
    """Number of demonstrations."""
    n_validation: int = 2
    """How many of them are the validation split (the last ones)."""
    source: str = "bilateral"
    """'bilateral' (poses every 4 ms) or 'ar_marker' (every 10 ms, with marker noise)."""
    marker_noise: tuple[float, float] = (0.0002, 0.003)
    """AR-marker noise std (position [m], angle [rad]); bilateral recordings are exact."""
    min_dwell: float = 1.2
    """Shortest stop at a waypoint [s], so the controller settles (see scripted.time_parameterize)."""
    seat_tol: tuple[float, float] = (0.0003, 0.005)
    """A demonstration ends once L is within this of p_h (position [m], rotation [rad])."""
    max_tries: int = 20
    """Redraws allowed per demonstration before giving up."""
    hold_after_seat: float = 2.0
    """Recording continues this long after L is home [s] (the operator holds it before letting
    go): the skill policy's data then pins its fixed point at the goal."""

    @property
    def dt(self) -> float:
        if self.source == "bilateral":
            return 0.004
        if self.source == "ar_marker":
            return 0.010
        raise ValueError(f"source must be 'bilateral' or 'ar_marker', got {self.source!r}")


@dataclasses.dataclass(frozen=True)
class HumanStyle:
    """Where a task's operator makes the free-space movements of :func:`human_targets` (task
    frame, in millimetres and radians; the tight part of the path is the task's own scripted
    waypoints)."""

    detour_z_mm: tuple[float, float] = (30.0, 40.0)
    """Height range of the redundant detour above the fixture [mm]."""
    wrong_angle_x_mm: float = -15.0
    """x of the slightly wrong approach before the first waypoint [mm] ..."""
    wrong_angle_z_mm: tuple[float, float] = (13.5, 16.0)
    """... its height range [mm] ..."""
    wrong_angle_theta: tuple[float, float] = (0.0, 0.03)
    """... and its (wrong) theta range [rad]."""
    free_height_mm: float = 22.0
    """Above this the part cannot touch the fixture: wiggles happen only there [mm]."""


STYLES: dict[str, HumanStyle] = {
    "l_insertion": HumanStyle(),
    "condenser": HumanStyle(),
    # The plug starts behind a 30 mm obstacle: every free movement stays above it, and the
    # wrong approach is a tilt over the port that the operator squares up.
    "hdmi": HumanStyle(detour_z_mm=(42.0, 52.0), wrong_angle_x_mm=0.0, wrong_angle_z_mm=(40.0, 46.0),
                       wrong_angle_theta=(-0.06, 0.06), free_height_mm=36.0),
}
"""The demonstrator's habits per task (``envs.names()``)."""


def _ease(n: int) -> np.ndarray:
    """Bell-shaped (minimum-jerk) progress from 0 to 1 over n steps."""
    tau = np.arange(1, n + 1) / n
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def human_targets(p0: np.ndarray, rng: np.random.Generator, dt: float, min_dwell: float, scene=None,
                  style: HumanStyle | None = None) -> np.ndarray:
    """A human-like target path (N, 6) from ``p0`` through the fixture, one row per ``dt``:
    the task's scripted waypoints (``scene.insertion_waypoints()``; default the L insertion's)
    with an operator's free-space habits (``style``, default the task's :data:`STYLES`)."""
    def pose(x, z, t):
        return np.array([x, 0.0, z, 0.0, t, 0.0])

    task = "l_insertion" if scene is None else type(scene).task
    style = style or STYLES[task]
    wps, speeds, kinds = [np.asarray(p0, float)], [], []
    # Redundant movement: a detour above the fixture before approaching.
    if rng.random() < 0.7:
        wps.append(pose(p0[0] + rng.uniform(-6, 6) * MM, rng.uniform(*style.detour_z_mm) * MM,
                        p0[4] + rng.uniform(-0.05, 0.05)))
        speeds.append(0.02); kinds.append("free")
    # A slightly wrong insertion angle, then fixed.
    if rng.random() < 0.6:
        wps.append(pose(style.wrong_angle_x_mm * MM, rng.uniform(*style.wrong_angle_z_mm) * MM,
                        rng.uniform(*style.wrong_angle_theta)))
        speeds.append(0.02); kinds.append("free")
    base = scripted.INSERTION_WAYPOINTS if scene is None else scene.insertion_waypoints()
    seg_speeds = scripted.SEGMENT_SPEEDS if scene is None else scene.segment_speeds()
    for i, (x, z, t) in enumerate(base):
        if i == 0:  # above the mouth: a little spread in where the operator stops
            x, z = x + rng.uniform(-1.0, 0.5) * MM, z + rng.uniform(-0.5, 1.0) * MM
        wps.append(pose(x, z, t))
        speeds.append(seg_speeds[i]); kinds.append("free" if i == 0 else "tight")
    out = [wps[0]]
    for i in range(len(wps) - 1):
        a, b = wps[i], wps[i + 1]
        dist = np.linalg.norm((b - a) * [1, 1, 1, 0.1, 0.1, 0.1])
        # Speed varies a lot in free space, less in the tight part, where an operator is careful.
        v = speeds[i] * (rng.uniform(0.6, 1.5) if kinds[i] == "free" else rng.uniform(0.85, 1.15))
        n = max(2, int(np.ceil(dist / (v * dt))))
        seg = a + (b - a) * _ease(n)[:, None]
        if kinds[i] == "free" and min(a[2], b[2]) > style.free_height_mm * MM and rng.random() < 0.8:
            # Corrective wiggles well above the fixture: slow x and theta oscillations that
            # fade in and out (slow enough to survive the controller's tracking lag).
            f = rng.uniform(0.3, 0.8)
            tt = np.arange(1, n + 1) * dt
            env_ = np.sin(np.pi * np.arange(1, n + 1) / n)
            seg[:, 0] += rng.uniform(1.0, 2.5) * MM * env_ * np.sin(2 * np.pi * f * tt)
            seg[:, 4] += rng.uniform(0.01, 0.04) * env_ * np.sin(2 * np.pi * f * tt + 1.0)
        out.extend(seg)
        dwell = min_dwell + (rng.uniform(0.2, 1.0) if rng.random() < 0.5 else 0.0)  # hesitations
        hold = np.repeat(b[None], int(round(dwell / dt)), axis=0)
        if kinds[i] == "free" and b[2] > style.free_height_mm * MM and rng.random() < 0.7:
            # Corrective wiggle while holding well above the fixture: the operator rocks the
            # part in x and theta before committing (slow enough to pass the tracking lag).
            k = int(round(rng.uniform(1.5, 2.5) / dt))
            tt = np.arange(k) * dt
            f = rng.uniform(0.4, 0.8)
            env_ = np.sin(np.pi * np.arange(k) / k) ** 2
            wig = np.repeat(b[None], k, axis=0)
            wig[:, 0] += rng.uniform(1.5, 3.0) * MM * env_ * np.sin(2 * np.pi * f * tt)
            wig[:, 4] += rng.uniform(0.02, 0.05) * env_ * np.sin(2 * np.pi * f * tt + 1.0)
            hold = np.concatenate([wig, hold])
        out.extend(hold)
    return np.stack(out)


def generate(seed: int, cfg: DemoGenConfig = DemoGenConfig(), log=print, task: str = "l_insertion") -> list[demos_io.Demo]:
    """Generate ``cfg.n_demos`` demonstrations of ``task`` (``envs.names()``), deterministic for ``seed``.

    All candidates of one round run in lockstep (``vmap`` over envs, one ``lax.scan``).
    """
    if task not in STYLES:
        raise ValueError(f"no demonstrator for task {task!r}; known: {sorted(STYLES)}")
    dt = cfg.dt
    base_cfg = envs.default_config(task)
    n_sub = int(round(dt / base_cfg.scene.timestep))  # controller ticks per demo sample
    # The operator stops only once the part is fully home (tighter than the env's success
    # test), so every demonstration ends at the seated goal p_h.
    env = envs.load(task, config_overrides={"n_substeps": n_sub, "episode_length": 1_000_000,
                                            "ft_noise_std": (0.0, 0.0),
                                            "goal_tol_pos": min(cfg.seat_tol[0], base_cfg.goal_tol_pos),
                                            "goal_tol_rot": cfg.seat_tol[1]})
    scene = env.config.scene
    action = action_spaces.nominal_action(env.action_space, s=1.0, pd=1.0)
    rollout = jax.jit(jax.vmap(scripted.make_rollout(env), in_axes=(0, 0, None)))
    reset = jax.jit(jax.vmap(env.reset))
    demos: list[demos_io.Demo | None] = [None] * cfg.n_demos
    tries = [0] * cfg.n_demos
    master = np.random.SeedSequence(seed)
    sub = master.spawn(cfg.n_demos)
    streams = [np.random.default_rng(s) for s in sub]
    while any(d is None for d in demos):
        todo = [i for i, d in enumerate(demos) if d is None]
        for i in todo:
            tries[i] += 1
            if tries[i] > cfg.max_tries:
                raise RuntimeError(f"demo {i}: no seated demonstration in {cfg.max_tries} tries (seed {seed})")
        keys = jnp.stack([jax.random.PRNGKey(int(streams[i].integers(2**31))) for i in todo])
        state = reset(keys)
        p0 = np.asarray(jax.vmap(lambda s: measure_state(env, s).p)(state))
        paths = [human_targets(p0[k], streams[i], dt, cfg.min_dwell, scene) for k, i in enumerate(todo)]
        n = max(len(p) for p in paths)
        n += int(round(cfg.hold_after_seat / dt)) + 1  # room to keep recording after the last waypoint
        targets = np.stack([np.concatenate([p, np.repeat(p[-1:], n - len(p), 0)]) for p in paths])
        log(f"  executing {len(todo)} demonstration(s) of up to {n * dt:.1f} s in MJX ...")
        _, out = rollout(state, jnp.asarray(targets, jnp.float32), action)
        out = jax.tree.map(np.asarray, out)
        for k, i in enumerate(todo):
            succ = out["success"][k]
            if not succ.any() or out["force_violation"][k].any():
                continue
            end = int(np.flatnonzero(succ)[0])
            # Keep recording a while after seating, like an operator holding the part before letting go.
            end = min(end + int(round(cfg.hold_after_seat / dt)), len(succ) - 1)
            pose = np.concatenate([p0[k][None], out["pose"][k, : end + 1]])
            if cfg.source == "ar_marker":
                noise = streams[i].normal(size=pose.shape) * np.repeat(cfg.marker_noise, 3)
                pose = pose + noise
            time = np.arange(len(pose)) * dt
            split = "validation" if i >= cfg.n_demos - cfg.n_validation else "train"
            demos[i] = demos_io.Demo(time=time, pose=pose, source=cfg.source, name=f"demo_{i:02d}",
                                     meta={"seed": seed, "index": i, "tries": tries[i], "split": split,
                                           "rate_hz": 1.0 / dt, "generator": "hybrid_assembly.imitation.demos",
                                           "task": task,
                                           "time_to_seat_s": float(np.flatnonzero(succ)[0] * dt)})
            log(f"  demo_{i:02d}: seated after {demos[i].meta['time_to_seat_s']:.2f} s, "
                f"{len(pose)} samples ({split}, try {tries[i]})")
    return [d for d in demos if d is not None]


def save(demos: list[demos_io.Demo], out: pathlib.Path, fmt: str = "npz") -> list[pathlib.Path]:
    """Write demos to ``out`` as NPZ (with JSON header) or CSV; returns the paths."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for d in demos:
        p = out / f"{d.name}.{fmt}"
        if fmt == "npz":
            demos_io.save_npz(d, p, split=d.meta.get("split"))
        elif fmt == "csv":
            demos_io.save_csv(d, p)
        else:
            raise ValueError(f"format must be 'npz' or 'csv', got {fmt!r}")
        paths.append(p)
    return paths
