"""What a deployed episode leaves behind: its per-step log and summary, the fail-safe bits,
Fig. 8 (the policy's pose error, wrench and gains against time) and an off-screen video; and
the files and table of the sim-to-sim check (``deploy eval``).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import pathlib

import mujoco
import numpy as np


@dataclasses.dataclass
class EpisodeLog:
    """Per policy step arrays of one deployed episode, plus its summary."""

    time: np.ndarray
    pose: np.ndarray  # measured pose p (task frame)
    pose_error: np.ndarray  # p_e = p_l - p
    wrench: np.ndarray
    target: np.ndarray  # p_l (sub-goal)
    kp_pos: np.ndarray
    kp_force: np.ndarray
    s: np.ndarray
    failsafe: np.ndarray  # bit codes per policy step: FAILSAFE_BITS
    obs: np.ndarray  # policy input (before normalisation)
    action: np.ndarray
    p_cmd: np.ndarray  # controller pose command at the end of the step
    q_targets: np.ndarray  # [ticks, 6] joint targets sent
    summary: dict
    wrench_mean: np.ndarray | None = None  # the step-mean wrench (task frame) the next observation carries
    final_obs: np.ndarray | None = None  # the observation after the last step (what learning bootstraps from)
    final_pose: np.ndarray | None = None  # the measured pose after the last step

    def save(self, path: pathlib.Path) -> None:
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: getattr(self, k) for k in ("time", "pose", "pose_error", "wrench", "target", "kp_pos", "kp_force",
                                                 "s", "failsafe", "obs", "action", "p_cmd", "q_targets", "wrench_mean",
                                                 "final_obs", "final_pose") if getattr(self, k) is not None}
        np.savez_compressed(path, summary=np.asarray(json.dumps(self.summary)), **arrays)

    @classmethod
    def load(cls, path: pathlib.Path) -> EpisodeLog:
        z = np.load(path)
        return cls(**{k: z[k] for k in z.files if k != "summary"}, summary=json.loads(str(z["summary"])))

    def report(self, title: str = "episode") -> str:
        """A page a person can read after a failure: how and why the episode ended, the last
        wrench, pose error and joint command, and the fail-safe history step by step."""
        s = self.summary
        lines = [f"{title}: {s['outcome']}" + (f" - {s['fault']}" if s.get("fault") else "")]
        n = len(self.time)
        t_end = float(self.time[-1]) if n else 0.0
        lines.append(f"  policy steps {n} ({t_end:.2f} s), joint commands sent {len(self.q_targets)}"
                     + (f", time to insert {s['time_to_insert_s']:.2f} s" if s.get("time_to_insert_s") else ""))
        lines.append(f"  peak force {s['peak_force_n']:.1f} N, peak torque {s['peak_torque_nm']:.2f} N m")
        if n:
            w, e = self.wrench[-1], self.pose_error[-1]
            lines.append(f"  last wrench (task frame): f = [{', '.join(f'{v:+.2f}' for v in w[:3])}] N, "
                         f"tau = [{', '.join(f'{v:+.3f}' for v in w[3:])}] N m")
            lines.append(f"  last pose error p_l - p: [{', '.join(f'{1e3 * v:+.2f}' for v in e[:3])}] mm, "
                         f"[{', '.join(f'{1e3 * v:+.1f}' for v in e[3:])}] mrad")
            lines.append(f"  last gains: K_p^p {float(np.mean(self.kp_pos[-1])):.2f}, "
                         f"K_p^f {float(np.mean(self.kp_force[-1])):.4f}, S [{', '.join(f'{v:.2f}' for v in self.s[-1])}]")
        if len(self.q_targets):
            lines.append(f"  last joint command: [{', '.join(f'{v:+.4f}' for v in self.q_targets[-1])}] rad")
        if s.get("overruns"):
            lines.append(f"  control-cycle overruns: {s['overruns']}")
        codes = np.asarray(self.failsafe, int)
        history = []
        for bit, name in FAILSAFE_BITS.items():
            steps = np.flatnonzero(codes & bit)
            if len(steps):
                history.append(f"    {name}: {len(steps)} step(s), first at step {steps[0]} "
                               f"({float(self.time[steps[0]]):.2f} s), last at step {steps[-1]}")
        lines.append("  fail-safe history:" + ("" if history else " nothing fired"))
        lines += history
        faults = {k: v for k, v in (s.get("sensor_faults") or {}).items() if v}
        if faults:
            lines.append("  sensor checks: " + ", ".join(f"{k} {v} tick(s)" for k, v in faults.items()))
        return "\n".join(lines)


FAILSAFE_BITS = {1: "IK step refused", 2: "joint speed limited", 4: "force fail-safe stop", 8: "hard wrench limit",
                 16: "stale wrench held", 32: "wrench spike rejected", 64: "non-finite reading or command",
                 128: "joints frozen or lagging", 256: "robot safety stop", 512: "non-finite action held back",
                 1024: "out-of-range action clipped", 2048: "action change rate-limited"}
"""What each bit of :attr:`EpisodeLog.failsafe` means."""



def plot_policy(path: pathlib.Path, logs: list[tuple[str, EpisodeLog]]) -> None:
    """Fig. 8: p_e, f, tau, K_p^p and K_p^f against time, one column per episode (e.g. initial
    and learned policy side by side); ``path``'s folder is made if missing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = (("pose_error", slice(0, 3), "p_e pos [mm]", 1e3), ("pose_error", slice(3, 6), "p_e rot [rad]", 1.0),
            ("wrench", slice(0, 3), "f [N]", 1.0), ("wrench", slice(3, 6), "tau [N m]", 1.0),
            ("kp_pos", slice(0, 6), "K_p^p [1/s]", 1.0), ("kp_force", slice(0, 6), "K_p^f", 1.0))
    fig, axes = plt.subplots(len(rows), len(logs), figsize=(5 * len(logs), 11), sharex="col", squeeze=False)
    names = ("x", "y", "z")
    for c, (label, log) in enumerate(logs):
        for r, (key, sl, ylabel, scale) in enumerate(rows):
            ax = axes[r, c]
            data = getattr(log, key)
            if data.size:
                for j, col in enumerate(range(sl.start, sl.stop)):
                    ax.plot(log.time, data[:, col] * scale, lw=1, label=(names + names)[j] if key in ("pose_error", "wrench") else None)
            ax.set_ylabel(ylabel, fontsize=8)
            ax.grid(alpha=0.3)
            if r == 0:
                ax.set_title(f"{label}: {log.summary['outcome']}", fontsize=9)
        axes[-1, c].set_xlabel("time [s]")
        axes[0, c].legend(fontsize=7)
    fig.tight_layout()
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_sim_to_sim(out: pathlib.Path, rows: list[dict], summary: dict, bundle: pathlib.Path) -> None:
    """``deploy eval``'s files: ``out/sim_to_sim.csv`` (the per-episode rows of
    :func:`hybrid_assembly.deployment.deploy.sim_to_sim`) and ``out/summary.json`` (the bundle's
    path and the summary)."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "sim_to_sim.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "summary.json").write_text(json.dumps({"bundle": str(bundle), **summary}, indent=1))


def sim_to_sim_markdown(summary: dict) -> str:
    """The sim-to-sim summary as a Markdown table: success, time to insert and peak force in
    the MJX env and in the CPU wrapper."""
    fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
    lines = ["| simulator | success | time to insert [s] | peak force, mean / max [N] |", "|---|---|---|---|"]
    for name, key in (("MJX (training)", "mjx"), ("MuJoCo CPU (deploy wrapper)", "cpu_mujoco")):
        r = summary[key]
        lines.append(f"| {name} | {r['success_rate']:.0%} | {fmt(r['time_to_insert_s'], '.2f')} | "
                     f"{fmt(r['peak_force_n'], '.1f')} / {fmt(r['max_peak_force_n'], '.1f')} |")
    return "\n".join(lines)


class VideoRecorder:
    """Off-screen frames with ``mujoco.Renderer`` (EGL/OSMesa), written as .gif (Pillow) or
    .mp4 (``imageio`` + ``imageio-ffmpeg``, the optional extra ``[video]``)."""

    def __init__(self, model: mujoco.MjModel, path: pathlib.Path, fps: int = 20, size: tuple[int, int] = (480, 640)):
        self.path = pathlib.Path(path)
        if self.path.suffix not in (".gif", ".mp4"):
            raise ValueError(f"video must end in .gif or .mp4, got {self.path.name}")
        if self.path.suffix == ".mp4":
            try:
                import imageio_ffmpeg  # noqa: F401
            except ImportError:
                raise RuntimeError("mp4 needs imageio and imageio-ffmpeg: pip install 'hybrid-assembly[video]' "
                                   "(or write a .gif)") from None
        try:
            self.renderer = mujoco.Renderer(model, *size)
        except Exception as e:  # noqa: BLE001
            raise RuntimeError(f"off-screen rendering failed ({e}); set MUJOCO_GL=egl (GPU/EGL) or osmesa") from None
        self.fps, self.frames = fps, []
        self.cam = mujoco.MjvCamera()
        self.cam.lookat[:] = model.body("fixture").pos if model.body("fixture").pos.any() else (0.3, 0.0, 0.1)
        self.cam.distance, self.cam.azimuth, self.cam.elevation = 0.35, 90.0, -15.0

    def capture(self, data: mujoco.MjData) -> None:
        self.renderer.update_scene(data, self.cam)
        self.frames.append(self.renderer.render().copy())

    def write(self) -> pathlib.Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.suffix == ".gif":
            from PIL import Image

            imgs = [Image.fromarray(f) for f in self.frames]
            imgs[0].save(self.path, save_all=True, append_images=imgs[1:], duration=int(1000 / self.fps), loop=0)
        else:
            import imageio

            imageio.mimwrite(self.path, self.frames, fps=self.fps)
        return self.path
