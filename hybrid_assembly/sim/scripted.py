"""Scripted insertions: a hand-designed x-z-theta path through the fixture, and a straight line.

The path (task frame, metres and radians; see ``envs/l_insertion/scene.py`` for the geometry)
brings L, tilted (foot tip down), low over the ridge left of the mouth, lowers it to sliding
height, slides the foot through the mouth and under the lip with the leg just over the ridge,
and only then rotates upright and seats. Coming in low from the left keeps the approach nearly
horizontal where the corridor is tight (about 0.7 mm at the mouth): a straight chord from the
low waypoint to the end of the slide passes under the lip's corner, which a vertical descent at
the mouth does not allow (HGCIL's sub-goals, about 30 % of a demonstration apart, are joined
by such chords). A straight line from the same start to the goal runs the foot into the lip.

Both are rolled out with the env's own controller and fixed gains, the whole episode one
``lax.scan`` under ``jit``.
"""

from __future__ import annotations

import dataclasses
import weakref

import jax
import jax.numpy as jnp
import numpy as np

from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.envs.l_insertion import scene as l_scene
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import rollout as rollout_lib

MM = 1e-3

# The L insertion's path (each task's scene config holds its own: ``insertion_waypoints()``).
INSERTION_WAYPOINTS = l_scene.INSERTION_WAYPOINTS
SEGMENT_SPEEDS = l_scene.SEGMENT_SPEEDS


def _pose(xzt) -> np.ndarray:
    x, z, t = xzt
    return np.array([x, 0.0, z, 0.0, t, 0.0])


def waypoints(start_pose, kind: str = "insertion", scene=None) -> np.ndarray:
    """Waypoint poses (K, 6) from ``start_pose`` to the goal: ``insertion`` (the task's path,
    ``scene.insertion_waypoints()``; default the L insertion's) or ``straight``."""
    start = np.asarray(start_pose, float)
    if kind == "insertion":
        wps = INSERTION_WAYPOINTS if scene is None else scene.insertion_waypoints()
        return np.stack([start] + [_pose(w) for w in wps])
    if kind == "straight":
        return np.stack([start, np.zeros(6)])
    raise ValueError(f"unknown path kind {kind!r}; choose 'insertion' or 'straight'")


def time_parameterize(wps: np.ndarray, speeds, dt: float, dwell_steps: int = 30) -> np.ndarray:
    """Targets (N, 6) one per policy step along the waypoints at the given segment speeds.

    Each waypoint is held for ``dwell_steps`` steps so the controller settles before the next
    segment: the PD's tracking lag then stays on the straight segments (every axis has the
    same first-order response) instead of cutting the corners.
    """
    metric = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1])
    out = [wps[0]]
    for i in range(len(wps) - 1):
        a, b = wps[i], wps[i + 1]
        dist = np.linalg.norm((b - a) * metric)
        v = speeds[min(i, len(speeds) - 1)]
        n = max(1, int(np.ceil(dist / (v * dt))))
        for k in range(1, n + 1):
            out.append(a + (b - a) * k / n)
        out.extend([b] * dwell_steps)
    return np.stack(out)


@dataclasses.dataclass(frozen=True)
class ScriptedResult:
    """Per-step log of a scripted rollout (numpy arrays, leading axis = policy step)."""

    time: np.ndarray
    target: np.ndarray
    pose: np.ndarray
    pose_error: np.ndarray
    wrench: np.ndarray
    reward: np.ndarray
    success: np.ndarray
    force_violation: np.ndarray
    peak_force: np.ndarray
    done: np.ndarray

    @property
    def succeeded(self) -> bool:
        return bool(self.success.any())

    @property
    def time_to_insert(self) -> float:
        """Seconds to the first seated step (nan if never)."""
        idx = np.flatnonzero(self.success > 0)
        return float(self.time[idx[0]]) if idx.size else float("nan")

    @property
    def episode_end(self) -> int:
        """Index of the step that ended the episode (or the last step)."""
        idx = np.flatnonzero(self.done > 0)
        return int(idx[0]) if idx.size else len(self.done) - 1


_ROLLOUTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def make_rollout(env: env_lib.InsertionEnv):
    """A jitted ``rollout(state, targets, action) -> (final_state, log)`` tracking ``targets``.

    ``action`` is held for the whole rollout. ``log`` holds per-step arrays: target, pose,
    wrench, reward, done and the env metrics. Once an episode is done the state is frozen (no
    auto-reset), so the log shows where it ended (:func:`hybrid_assembly.sim.rollout.rollout`).
    One jitted function per env, so repeated rollouts of the same length compile once.
    """
    if env in _ROLLOUTS:
        return _ROLLOUTS[env]

    def run_targets(state, targets, action):
        def step(s, i):
            return env.step(env_lib.set_target(s, targets[i]), action)

        def record(nxt, done, i):
            meas = env_lib.measure_state(env, nxt)
            d = nxt.pipeline_state.data
            return {"target": targets[i], "pose": meas.p, "wrench": meas.wrench, "reward": nxt.reward,
                    "done": nxt.done, "qpos": d.qpos, "qvel": d.qvel, "ctrl": d.ctrl, **nxt.metrics}

        stats, log = rollout_lib.rollout(step, state, targets.shape[0], record=record)
        return stats.final_state, log

    _ROLLOUTS[env] = jax.jit(run_targets)
    return _ROLLOUTS[env]


def run(env: env_lib.InsertionEnv, rng: jax.Array, kind: str = "insertion", s: float = 1.0,
        pd: float = 1.0, pi: float = 0.0) -> ScriptedResult:
    """Roll out a scripted path from the env's sampled start pose with fixed gains.

    Args:
      env: the L-insertion env.
      rng: reset key (sets the start pose within ``start_range``).
      kind: ``insertion`` (the path through the fixture) or ``straight`` (a line to the goal).
      s: selection value on every axis (1: pure position control).
      pd, pi: gain exponents in [-1, 1] (0: the base gains; pd = 1 is the stiffest PD).
    """
    state = jax.jit(env.reset)(rng)
    p0 = np.asarray(env_lib.measure_state(env, state).p)
    targets = time_parameterize(waypoints(p0, kind, env.config.scene), env.config.scene.segment_speeds(), env.dt)
    action = action_spaces.nominal_action(env.action_space, s=s, pd=pd, pi=pi)
    _, log = make_rollout(env)(state, jnp.asarray(targets, jnp.float32), action)
    log = jax.tree.map(np.asarray, log)
    n = len(targets)
    return ScriptedResult(
        time=np.arange(1, n + 1) * env.dt,
        target=targets,
        pose=log["pose"],
        pose_error=log["target"] - log["pose"],
        wrench=log["wrench"],
        reward=log["reward"],
        success=log["success"],
        force_violation=log["force_violation"],
        peak_force=log["peak_force"],
        done=log["done"],
    )


def believed_to_true(pose, fixture) -> np.ndarray:
    """Task-frame poses ``[..., 6]`` in the frame where the robot believes the fixture is, as
    poses in the true fixture's frame, for belief errors ``fixture = (dx, dy, yaw)`` (the
    episode's :attr:`~hybrid_assembly.envs.insertion.SensorCalibration.fixture`: the
    believed frame sits at ``(dx, dy)``, turned by ``yaw`` about z, in the true one)."""
    pose = np.asarray(pose, float)
    dx, dy, yaw = (np.asarray(f, float)[..., None] for f in np.moveaxis(np.asarray(fixture, float), -1, 0))
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = pose[..., 0:1], pose[..., 1:2]
    return np.concatenate([dx + c * x - s * y, dy + s * x + c * y, pose[..., 2:5], pose[..., 5:6] + yaw], axis=-1)


def true_to_believed(pose, fixture) -> np.ndarray:
    """The inverse of :func:`believed_to_true`."""
    pose = np.asarray(pose, float)
    dx, dy, yaw = (np.asarray(f, float)[..., None] for f in np.moveaxis(np.asarray(fixture, float), -1, 0))
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = pose[..., 0:1] - dx, pose[..., 1:2] - dy
    return np.concatenate([c * x + s * y, -s * x + c * y, pose[..., 2:5], pose[..., 5:6] - yaw], axis=-1)


def oracle_targets(env: env_lib.InsertionEnv, start_poses, fixtures, length: int) -> np.ndarray:
    """``[B, length, 6]`` tracking targets of the scripted path of a robot that knows where the
    fixture truly is: each episode's path (the task's waypoints at its segment speeds) is laid
    in the true fixture's frame from the episode's start and expressed in the frame the robot
    works in. ``start_poses [B, 6]`` are the measured (believed-frame) starts, ``fixtures
    [B, 3]`` the episodes' belief errors. The path's last target is held to ``length``."""
    cfg = env.config
    out = []
    for p0, fx in zip(np.asarray(start_poses), np.asarray(fixtures)):
        wps = waypoints(believed_to_true(p0, fx), "insertion", cfg.scene)
        t = time_parameterize(wps, cfg.scene.segment_speeds(), env.dt)
        t = np.concatenate([t, np.repeat(t[-1:], max(0, length - len(t)), axis=0)])[:length]
        out.append(true_to_believed(t, fx))
    return np.asarray(out, np.float32)


def kinematic_min_distance(env: env_lib.InsertionEnv, wps: np.ndarray, samples_per_segment: int = 40) -> float:
    """Smallest part-fixture signed distance [m] along a waypoint path placed by exact IK.

    Geometry only (CPU MuJoCo, no dynamics): a negative value means the path goes through the
    fixture, so no controller could follow it without contact.
    """
    import mujoco

    m = env.mj_model
    d = mujoco.MjData(m)
    q = env.solve_ik_cpu(wps[0])
    worst = np.inf
    for i in range(len(wps) - 1):
        for s in np.linspace(0.0, 1.0, samples_per_segment):
            q = env.solve_ik_cpu((1 - s) * wps[i] + s * wps[i + 1], q0=q, iters=50)
            d.qpos[:] = q
            mujoco.mj_forward(m, d)
            for k in range(d.ncon):
                worst = min(worst, d.contact[k].dist)
    return float(worst) if np.isfinite(worst) else float("inf")


def contact_rich_logs(noise: bool = True):
    """Two contact-rich scripted rollouts with the force fail-safe lifted (for benchmarks).

    ``straight``: the straight line jammed against the lip; ``insertion``: the insertion path
    followed by 2 s pressed 1 mm into the seat. Returns ``(env, initial_state, {kind: log})``
    with the per-step logs of :func:`make_rollout` as numpy arrays.
    """
    from hybrid_assembly import envs

    ov = {"start_range": (0.0,) * 6, "failsafe.force_limit": 1e4, "failsafe.torque_limit": 1e4,
          "episode_length": 10_000}
    if not noise:
        ov["ft_noise_std"] = (0.0, 0.0)
    env = envs.load("l_insertion", config_overrides=ov)
    state0 = jax.jit(env.reset)(jax.random.PRNGKey(0))
    p0 = np.asarray(env_lib.measure_state(env, state0).p)
    action = action_spaces.nominal_action(env.action_space, s=1.0, pd=1.0)
    roll = make_rollout(env)
    logs = {}
    for kind in ("straight", "insertion"):
        targets = time_parameterize(waypoints(p0, kind, env.config.scene), env.config.scene.segment_speeds(), env.dt)
        if kind == "insertion":
            targets = np.concatenate([targets, np.tile([[0, 0, -0.001, 0, 0, 0]], (40, 1))])
        _, log = roll(state0, jnp.asarray(targets, jnp.float32), action)
        logs[kind] = jax.tree.map(np.asarray, log)
    return env, state0, logs
