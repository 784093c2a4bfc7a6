"""Steps/sec harness for the L-insertion env (``hybrid-assembly bench env``).

Measures, in one run on one machine:

* ``mjx_env``: the full env step (25 controller ticks with IK, fail-safe and physics per
  policy step) under ``jit(vmap)``, for each batch size: policy steps/s and controller
  ticks/s;
* ``mjx_physics``: bare ``mjx.step`` of the same model at the same batch sizes (what the
  controller costs is the difference);
* ``cpu_mujoco``: native MuJoCo stepping the same scene from the same contact-rich states
  on all CPU cores with ``mujoco.rollout``.

Programs are compiled ahead of time (``.lower().compile()``) and only execution is timed,
with ``block_until_ready``. Each figure is appended as one JSON object per line to the
results file with the device, versions, batch size and git SHA.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import pathlib
import platform
import subprocess
import time

import jax
import mujoco
import numpy as np
from mujoco import mjx

from hybrid_assembly import envs
from hybrid_assembly.sim import scripted, tick_profile


def git_sha() -> str:
    if os.environ.get("HYBRID_ASSEMBLY_GIT_SHA"):
        return os.environ["HYBRID_ASSEMBLY_GIT_SHA"]
    try:
        return subprocess.check_output(["git", "rev-parse", "HEAD"], cwd=pathlib.Path(__file__).parent,
                                       stderr=subprocess.DEVNULL, text=True).strip()
    except Exception:  # noqa: BLE001
        return "unknown"


def environment_info() -> dict:
    dev = jax.devices()[0]
    try:
        import importlib.metadata as md

        mjx_version = md.version("mujoco-mjx")
    except Exception:  # noqa: BLE001
        mjx_version = "unknown"
    return {
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', dev.platform)}",
        "num_devices": jax.device_count(),
        "cpu_cores": os.cpu_count(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "mujoco_mjx": mjx_version,
        "python": platform.python_version(),
        "git_sha": git_sha(),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


@dataclasses.dataclass(frozen=True)
class EnvBenchResult:
    batch: int
    policy_steps_per_s: float
    ticks_per_s: float
    compile_s: float
    physics_ticks_per_s: float | None = None
    memory: dict | None = None
    """XLA's byte counts of the compiled program (argument, output, temp, generated_code)."""


def time_env(env, batch: int, steps: int, repeats: int = 2, seed: int = 0) -> EnvBenchResult:
    """Time ``steps`` policy steps of ``batch`` envs with random actions in one jitted scan."""
    size = env.action_size

    def run(state, key):
        def body(carry, _):
            s, k = carry
            k, ka = jax.random.split(k)
            a = jax.random.uniform(ka, (batch, size), minval=-1.0, maxval=1.0)
            s = jax.vmap(env.step)(s, a)
            return (s, k), s.reward.mean()

        (state, _), r = jax.lax.scan(body, (state, key), None, length=steps)
        return state, r

    keys = jax.random.split(jax.random.PRNGKey(seed), batch)
    state = jax.jit(jax.vmap(env.reset))(keys)
    t0 = time.perf_counter()
    compiled = jax.jit(run, donate_argnums=0).lower(state, jax.random.PRNGKey(1)).compile()
    compile_s = time.perf_counter() - t0
    memory = tick_profile.memory_of(compiled)
    state, r = compiled(state, jax.random.PRNGKey(1))
    jax.block_until_ready(r)
    best = float("inf")
    for i in range(repeats):
        t0 = time.perf_counter()
        state, r = compiled(state, jax.random.PRNGKey(2 + i))
        jax.block_until_ready(r)
        best = min(best, time.perf_counter() - t0)
    sps = batch * steps / best
    return EnvBenchResult(batch=batch, policy_steps_per_s=sps, ticks_per_s=sps * env.config.n_substeps,
                          compile_s=compile_s, memory=memory)


def time_physics(env, batch: int, ticks: int, repeats: int = 2) -> float:
    """Bare ``mjx.step`` ticks/s of the env's model at ``batch`` from the reset states."""
    sys = env.sys
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    data = jax.jit(jax.vmap(env.reset))(keys).pipeline_state.data

    def run(d):
        d = jax.lax.fori_loop(0, ticks, lambda _, d: jax.vmap(lambda x: mjx.step(sys, x))(d), d)
        return d

    compiled = jax.jit(run, donate_argnums=0).lower(data).compile()
    data = compiled(data)
    jax.block_until_ready(data.qpos)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        data = compiled(data)
        jax.block_until_ready(data.qpos)
        best = min(best, time.perf_counter() - t0)
    return batch * ticks / best


CHECKS: dict[str, bool] = {}


def contact_states(env, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Full physics states (n, nstate) and their controls, all with the part in contact.

    They come from two scripted rollouts with the force fail-safe lifted: half from the
    straight-line path jammed against the lip, half from the insertion path pressed 1 mm
    into its seat, so native MuJoCo is timed on contact-rich physics (MJX computes every
    candidate contact every step whatever the state).
    """
    m = env.mj_model
    _, _, logs = scripted.contact_rich_logs()
    picked = []
    for kind, log in logs.items():
        picked.append((log["qpos"], log["qvel"], log["ctrl"]))
        # The same rollouts double as a correctness check on the benchmarked device.
        CHECKS[f"scripted_{kind}_seated"] = bool(log["success"].any())
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states, ctrls = [], []
    for qpos, qvel, ctrl in picked:
        for i in range(len(qpos)):
            d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[i], qvel[i], ctrl[i]
            mujoco.mj_forward(m, d)
            if d.ncon > 0:
                st = np.zeros(mujoco.mj_stateSize(m, spec))
                mujoco.mj_getState(m, d, st, spec)
                states.append(st)
                ctrls.append(ctrl[i].copy())
    if not states:
        raise RuntimeError("no contact state found along the scripted rollouts")
    idx = np.linspace(0, len(states) - 1, n).astype(int)
    return np.stack(states)[idx], np.stack(ctrls)[idx]


def time_cpu_mujoco(env, nroll: int, nstep: int, threads: int | None = None) -> tuple[float, float]:
    """Native MuJoCo ticks/s on ``threads`` cores (all by default) with ``mujoco.rollout``.

    Returns:
      ``(ticks_per_s, mean_contacts)``.
    """
    from mujoco import rollout

    m = env.mj_model
    threads = threads or os.cpu_count() or 1
    states, ctrl = contact_states(env, nroll)
    control = np.repeat(ctrl[:, None, :], nstep, axis=1)
    datas = [mujoco.MjData(m) for _ in range(threads)]
    rollout.rollout(m, datas, states[:threads], control[:threads, :10])  # warm up the thread pool
    t0 = time.perf_counter()
    rollout.rollout(m, datas, states, control)
    dt = time.perf_counter() - t0
    d = mujoco.MjData(m)
    ncon = []
    for s in states:
        mujoco.mj_setState(m, d, s, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(m, d)
        ncon.append(d.ncon)
    return nroll * nstep / dt, float(np.mean(ncon))


def _per_env(memory: dict | None, batch: int) -> float | None:
    """Device bytes per env of a compiled env program: its arguments (the batched state) and
    temporaries, over the batch; ``None`` where XLA reports none."""
    if not memory:
        return None
    return (memory.get("argument", 0) + memory.get("temp", 0)) / batch


def run_tick_profile(batch_sizes, steps: int, out: pathlib.Path | None, repeats: int = 3,
                     overrides: dict | None = None, tag: str = "", log=print,
                     parts: tuple[str, ...] = tick_profile.PARTS) -> list[dict]:
    """:func:`hybrid_assembly.sim.tick_profile.profile` at each batch size (removing ``parts`` in
    turn); each batch's rows are appended to ``out`` as soon as it is measured."""
    env = envs.load("l_insertion", config_overrides=overrides)
    info = environment_info()
    log(f"device {info['device']}  jax {info['jax']}  mujoco {info['mujoco']}  mjx {info['mujoco_mjx']}  "
        f"sha {info['git_sha'][:10]}  ik_solver {env.config.ik_solver}")
    rows = []
    for b in batch_sizes:
        log(f"batch {b}:")
        prof = tick_profile.profile(env, b, steps=steps, repeats=repeats, parts=parts, log=log)
        log(tick_profile.table(prof))
        new = [{"benchmark": "tick_profile", "steps": steps, "overrides": overrides or {}, "tag": tag,
                "ik_solver": env.config.ik_solver, **r, **info} for r in prof]
        if out is not None:
            append_results(out, new)
            log(f"appended {len(new)} rows to {out}")
        rows += new
    return rows


def append_results(path: pathlib.Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")


def run_env_benchmark(batch_sizes, steps: int, out: pathlib.Path | None, cpu_mujoco: bool = True,
                      cpu_rollouts: int = 256, cpu_steps: int = 500, overrides: dict | None = None,
                      physics: bool = True, tag: str = "", log=print) -> list[dict]:
    """Run the whole benchmark; returns the rows (also appended to ``out`` if given)."""
    env = envs.load("l_insertion", config_overrides=overrides)
    info = environment_info()
    cfg_info = {"action_space": env.config.action_space, "n_substeps": env.config.n_substeps,
                "iterations": env.config.scene.iterations, "ls_iterations": env.config.scene.ls_iterations,
                "solver": env.config.scene.solver, "cone": env.config.scene.cone, "overrides": overrides or {},
                "tag": tag}
    rows = []
    log(f"device {info['device']}  jax {info['jax']}  mujoco {info['mujoco']}  mjx {info['mujoco_mjx']}  "
        f"sha {info['git_sha'][:10]}")
    for b in batch_sizes:
        r = time_env(env, b, steps)
        row = {"benchmark": "mjx_env", "batch": b, "value": r.policy_steps_per_s, "unit": "policy_steps/s",
               "ticks_per_s": r.ticks_per_s, "compile_s": r.compile_s, "steps": steps, "memory_bytes": r.memory,
               "memory_bytes_per_env": _per_env(r.memory, b), **cfg_info, **info}
        if physics:
            row["physics_ticks_per_s"] = time_physics(env, b, ticks=env.config.n_substeps * max(2, steps // 4))
        rows.append(row)
        if out is not None:  # row by row: a run cut short keeps what it measured
            append_results(out, [row])
        mem = row["memory_bytes_per_env"]
        log(f"  mjx_env batch {b:>6}: {r.policy_steps_per_s:>12,.0f} policy steps/s  {r.ticks_per_s:>14,.0f} ticks/s"
            + (f"  (bare mjx.step {row['physics_ticks_per_s']:>14,.0f} ticks/s)" if physics else "")
            + f"  compile {r.compile_s:.1f}s" + (f"  {mem / 1024:.1f} KiB per env" if mem else ""))
    if cpu_mujoco:
        tps, ncon = time_cpu_mujoco(env, cpu_rollouts, cpu_steps)
        rows.append({"benchmark": "cpu_mujoco", "batch": cpu_rollouts, "value": tps, "unit": "ticks/s",
                     "policy_steps_per_s_equiv": tps / env.config.n_substeps, "threads": os.cpu_count(),
                     "nstep": cpu_steps, "mean_contacts": ncon, "checks": dict(CHECKS), **cfg_info, **info})
        log(f"  checks on this device: {CHECKS} (expected: insertion seated, straight line not)")
        log(f"  cpu_mujoco ({os.cpu_count()} threads, {cpu_rollouts} rollouts x {cpu_steps} steps, "
            f"{ncon:.1f} contacts): {tps:,.0f} ticks/s = {tps / env.config.n_substeps:,.0f} policy-step equivalents/s")
        if out is not None:
            append_results(out, rows[-1:])
    if out is not None:
        log(f"appended {len(rows)} rows to {out}")
    return rows


def scaling_series(rows: list[dict]) -> dict[str, list[dict]]:
    """The ``mjx_env`` rows of a results file grouped into series of one device, build and
    setting (the env overrides besides the action space), each sorted by batch; only series
    with at least two batch sizes (a row measured twice keeps its last figure)."""
    series: dict[str, dict[int, dict]] = {}
    for r in rows:
        if r.get("benchmark") != "mjx_env" or not r.get("batch"):
            continue
        ov = {k: v for k, v in (r.get("overrides") or {}).items() if k != "action_space"}
        setting = " ".join(f"{k.split('.')[-1]}={v}" for k, v in sorted(ov.items())) or "defaults"
        device = str(r.get("device", "?")).split(":", 1)[-1].replace("NVIDIA ", "").replace(" 80GB HBM3", "")
        label = f"{device}, {setting} (git {str(r.get('git_sha', '?'))[:7]})"
        series.setdefault(label, {})[int(r["batch"])] = r
    return {k: [v[b] for b in sorted(v)] for k, v in series.items() if len(v) >= 2}


def plot_scaling(results: pathlib.Path, out: pathlib.Path, target: float = 150_000.0) -> dict[str, list[dict]]:
    """Policy steps/s and XLA's memory per env against batch size, one line per series of
    :func:`scaling_series` (``hybrid-assembly bench plot``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = pathlib.Path(results)
    if not results.exists():
        raise ValueError(f"results file {results} not found")
    rows = [json.loads(line) for line in results.read_text().splitlines() if line.strip()]
    series = scaling_series(rows)
    if not series:
        raise ValueError(f"{results}: no mjx_env series with two or more batch sizes")
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for j, (label, rs) in enumerate(series.items()):
        b = [r["batch"] for r in rs]
        a1.plot(b, [r["value"] / 1e3 for r in rs], "o-", color=f"C{j % 10}", label=label)
        mem = [(r["batch"], r["memory_bytes_per_env"] / 1024) for r in rs if r.get("memory_bytes_per_env")]
        if mem:
            a2.plot(*zip(*mem), "o-", color=f"C{j % 10}")
    a1.axhline(target / 1e3, color="k", ls="--", lw=0.8, label=f"target {target / 1e3:.0f}K")
    for ax in (a1, a2):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("envs in the batch")
        ax.grid(alpha=0.3, which="both")
    a1.set_ylabel("policy steps/s [thousands] (25 ticks each)")
    a2.set_ylabel("XLA memory per env [KiB] (arguments + temporaries)")
    a2.set_yscale("log")
    a1.legend(fontsize=7)
    fig.suptitle(f"MJX env step against batch size ({results.name})")
    fig.tight_layout()
    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return series
