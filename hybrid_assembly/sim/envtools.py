"""What ``hybrid-assembly env info`` and ``env rollout`` print and draw."""

from __future__ import annotations

import csv
import dataclasses
import pathlib
import time

import jax
import mujoco
import numpy as np

from hybrid_assembly.envs import cell
from hybrid_assembly.envs import insertion as env_lib
from hybrid_assembly.robot import ur3e
from hybrid_assembly.sim import scripted

TASK_TITLES = {"l_insertion": "L insertion", "condenser": "Condenser assembly", "hdmi": "HDMI insertion with an obstacle"}

_GEOM_TYPES = {int(v): k for k, v in mujoco.mjtGeom.__members__.items()}


def model_summary(env: env_lib.InsertionEnv) -> str:
    """A human-readable summary of the env's model, rates and spaces."""
    cfg = env.config
    m = env.mj_model
    task = cfg.task
    lines = [f"{TASK_TITLES.get(task, task)}: UR3e + part + fixture ({m.nq} DoF, {m.nbody} bodies, {m.ngeom} geoms)", ""]
    lines.append("Joints (UR controller zero and sign):")
    lines.append(f"  {'name':<14} {'range [deg]':>18} {'speed [deg/s]':>14} {'torque [N m]':>13} {'servo kp/kv':>14}")
    for i, name in enumerate(ur3e.JOINT_NAMES):
        lo, hi = np.rad2deg(m.jnt_range[i])
        lines.append(f"  {name:<14} {lo:>8.0f} .. {hi:<7.0f} {np.rad2deg(ur3e.SPEED_LIMIT[i]):>14.0f} "
                     f"{ur3e.TORQUE_LIMIT[i]:>13.0f} {ur3e.SERVO_KP[i]:>8.0f}/{ur3e.SERVO_KV[i]:<5.0f}")
    lines.append("")
    lines.append("Colliding geoms (part / fixture), all others visual only:")
    for name in [*cfg.scene.part_boxes(), "fix_floor", *cfg.scene.fixture_boxes(), *cell.rotated_boxes(cfg.scene)]:
        g = m.geom(name)
        size = " x ".join(f"{2e3 * s:.1f}" for s in g.size) if _GEOM_TYPES[int(g.type[0])] == "mjGEOM_BOX" else "-"
        lines.append(f"  {name:<14} {_GEOM_TYPES[int(g.type[0])][7:].lower():<6} size [mm] {size}")
    lines.append(f"Contact pairs ({m.npair}): " + ", ".join(f"{m.geom(int(m.pair_geom1[i])).name}-"
                                                        f"{m.geom(int(m.pair_geom2[i])).name}" for i in range(m.npair)))
    lines.append("")
    lines.append(f"Clearance (config {cfg.scene.clearance * 1e3:.2f} mm total), gaps of the seated part [mm]:")
    for k, v in cfg.scene.seated_clearances().items():
        lines.append(f"  {k:<22} {v * 1e3:.3f}")
    lines.append("")
    lines.append(f"Rates: physics {1 / m.opt.timestep:.0f} Hz (dt {m.opt.timestep * 1e3:.1f} ms), controller "
                 f"{1 / cfg.control_dt:.0f} Hz, policy {1 / cfg.policy_dt:.0f} Hz ({cfg.n_substeps} ticks/step), "
                 f"episode {cfg.episode_length} steps ({cfg.episode_length * cfg.policy_dt:.0f} s)")
    cone = "pyramidal" if m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL else "elliptic"
    lines.append(f"Solver: {cfg.scene.solver}, {m.opt.iterations} iterations, {m.opt.ls_iterations} line-search, "
                 f"{cone} cone, friction {cfg.scene.friction}")
    space = env.action_space
    g = cfg.gains
    lines.append("")
    lines.append(f"Action space {space.name}: size {space.size} = a_p 6 + K_p^p {space.n_pd} + K_p^f {space.n_pi} "
                 f"+ S {space.n_s}, each in [-1, 1]")
    lines.append(f"  a_p   -> +-{g.pose_scale} m/s, rad/s (extra twist)")
    lines.append(f"  K_p^p -> {g.pd_base[0]} * {g.pd_range}^a  [1/s]   K_d^p = 2 sqrt(K_p^p)")
    lines.append(f"  K_p^f -> {g.pi_base} * {g.pi_range}^a   K_i^f = 0.01 K_p^f")
    lines.append("  S     -> (a + 1) / 2 in [0, 1]   (1 = position, 0 = force)")
    last = space.size if cfg.obs_last_action else 0
    lines.append(f"Observation: size {env.observation_size} = p_e 6 + wrench 6 + p_dot 6 + p - p_h 6 + phase 1"
                 f" + last action {last}")
    if any(cfg.f_goal):
        lines.append(f"Reference wrench f_g = {tuple(cfg.f_goal)} [N, N m] (the part's push on the fixture)")
    lines.append(f"Start pose {cfg.start_pose} +- {tuple(round(v, 4) for v in cfg.start_range)}; goal p_h = 0; "
                 f"seated within {cfg.goal_tol_pos * 1e3:.1f} mm / {cfg.goal_tol_rot:.3f} rad")
    lines.append(f"Fail-safe: IK residual <= {cfg.failsafe.ik_tol}, joint speed limits, |f| <= "
                 f"{cfg.failsafe.force_limit} N, |tau| <= {cfg.failsafe.torque_limit} N m")
    return "\n".join(lines)


@dataclasses.dataclass(frozen=True)
class RolloutReport:
    """What ``env rollout`` reports of a scripted rollout (:func:`scripted_rollout`)."""

    result: scripted.ScriptedResult
    """The per-step log."""
    wall_s: float
    """Wall-clock seconds of the rollout, compilation included."""
    end: int
    """Index of the step that ended the episode (or the last step)."""
    end_time_s: float
    """Simulated time at the end of that step."""
    force_violation: bool
    """The fail-safe's force limit was hit."""
    contact_peak_n: float
    """Peak of the contact force's norm up to the end [N] (no sensor noise)."""
    sensed_peak_n: float
    """Peak force as the sensor read it up to the end [N]."""
    sensor_noise_n: float
    """The env's F/T force noise (standard deviation) [N]."""
    force_limit_n: float
    """The fail-safe's force limit [N]."""
    pos_error_mm: float
    """Final position error to the goal [mm]."""
    theta_deg: float
    """Final theta (the L's tilt; 0 at the goal) [deg]."""

    @property
    def succeeded(self) -> bool:
        return self.result.succeeded

    @property
    def time_to_insert(self) -> float:
        """Simulated seconds to the first seated step (nan if never)."""
        return self.result.time_to_insert


def scripted_rollout(env: env_lib.InsertionEnv, seed: int, path: str = "insertion", s: float = 1.0,
                     pd: float = 1.0) -> RolloutReport:
    """Roll out the scripted ``path`` (``insertion`` or ``straight``) from the reset of key
    ``seed`` with fixed gains (:func:`hybrid_assembly.sim.scripted.run`) and summarise it."""
    t0 = time.perf_counter()
    res = scripted.run(env, jax.random.PRNGKey(seed), kind=path, s=s, pd=pd)
    wall = time.perf_counter() - t0
    end = res.episode_end
    return RolloutReport(
        result=res, wall_s=wall, end=end, end_time_s=float(res.time[end]),
        force_violation=bool(res.force_violation.any()),
        contact_peak_n=float(np.linalg.norm(res.wrench[:end + 1, :3], axis=1).max()),
        sensed_peak_n=float(res.peak_force[:end + 1].max()), sensor_noise_n=env.config.ft_noise_std[0],
        force_limit_n=env.config.failsafe.force_limit, pos_error_mm=float(np.linalg.norm(res.pose[end, :3]) * 1e3),
        theta_deg=float(np.rad2deg(res.pose[end, 4])))


def write_rollout(out: pathlib.Path, env: env_lib.InsertionEnv, result: scripted.ScriptedResult,
                  command: dict) -> tuple[pathlib.Path, pathlib.Path]:
    """``out/rollout.csv`` (:func:`write_rollout_csv`) and ``out/config.json`` (the env's config
    and ``command``); returns their paths."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_rollout_csv(out / "rollout.csv", result)
    write_config(out / "config.json", env.config, command=command)
    return out / "rollout.csv", out / "config.json"


def write_config(path: pathlib.Path, cfg, **extra) -> None:
    """The resolved (frozen dataclass) config as JSON beside a run's outputs."""
    import json

    path.write_text(json.dumps({"config": dataclasses.asdict(cfg), **extra}, indent=1, default=str))


def write_rollout_csv(path: pathlib.Path, result) -> None:
    """One row per policy step of a :class:`~hybrid_assembly.sim.scripted.ScriptedResult`."""
    names = ["x", "y", "z", "phi", "theta", "psi"]
    header = (["time"] + [f"target_{n}" for n in names] + [f"pose_{n}" for n in names]
              + [f"p_e_{n}" for n in names] + ["fx", "fy", "fz", "tx", "ty", "tz", "reward", "success",
                                                 "force_violation", "done"])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for i in range(len(result.time)):
            w.writerow([f"{result.time[i]:.3f}"] + [f"{v:.6g}" for v in np.concatenate(
                [result.target[i], result.pose[i], result.pose_error[i], result.wrench[i]])]
                       + [f"{result.reward[i]:.4f}", int(result.success[i]), int(result.force_violation[i]),
                          int(result.done[i])])


def plot_rollout(path: pathlib.Path, result, title: str) -> None:
    """Pose error and wrench against time, one figure with four panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    end = result.episode_end + 1
    t = result.time[:end]
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for j, n in enumerate("xyz"):
        ax[0].plot(t, 1e3 * result.pose_error[:end, j], label=f"e_{n}")
    ax[0].set_ylabel("position error [mm]")
    for j, n in enumerate(["phi", "theta", "psi"]):
        ax[1].plot(t, np.rad2deg(result.pose_error[:end, 3 + j]), label=f"e_{n}")
    ax[1].set_ylabel("rotation error [deg]")
    for j, n in enumerate("xyz"):
        ax[2].plot(t, result.wrench[:end, j], label=f"f_{n}")
    ax[2].set_ylabel("force [N]")
    for j, n in enumerate("xyz"):
        ax[3].plot(t, result.wrench[:end, 3 + j], label=f"tau_{n}")
    ax[3].set_ylabel("torque [N m]")
    ax[3].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="upper right", fontsize=8, ncol=3)
    if result.succeeded:
        for a in ax:
            a.axvline(result.time_to_insert, color="g", ls="--", lw=1)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
