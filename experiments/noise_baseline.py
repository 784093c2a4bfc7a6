"""Policy-free check: does exploration noise alone seat the part? The base gains (action 0)
with a fresh Gaussian sample each policy step, squashed as SAC's actor squashes it
(``a = tanh(sigma * eps)``), on the trainer's held-out evaluation episodes.

    python -m hybrid_assembly.experiments.noise_baseline --starts 64 [--skill DIR] [--uncertainty robust]

Prints one line per noise setting (seated with its 95 % interval, fail-safe trips, time to
insert, peak force) and writes ``noise_baseline.json`` to ``--out``. Measured results are in
``docs/learning.md``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp

from hybrid_assembly.learning import train
from hybrid_assembly.sim import rollout

SETTINGS: dict[str, tuple[float, float]] = {
    "none": (0.0, 0.0), "all 1.0": (1.0, 1.0), "all 0.5": (0.5, 0.5),
    "twist 1.0": (1.0, 0.0), "twist 0.5": (0.5, 0.0), "gains 1.0": (0.0, 1.0),
}
"""name -> (sigma on the twist block a_p, sigma on the controller-parameter block)."""


def run(cfg: train.TrainConfig, starts: int = 64, settings: dict | None = None, seed: int = 7, log=print) -> dict:
    settings = SETTINGS if settings is None else settings
    pol, ref = train.trajectory_level(cfg, None, log=log)
    genv = train.build_env(cfg, pol, ref)
    size = genv.unwrapped.action_size
    keys = train.eval_keys(cfg.seed, starts)
    v_reset, v_step = jax.vmap(genv.reset), jax.vmap(genv.step)
    sig = jnp.array([[a] * 6 + [g] * (size - 6) for a, g in settings.values()], jnp.float32)

    def one(s, k):
        def act(st):  # the envs run in lockstep: one key per policy step
            eps = jax.random.normal(jax.random.fold_in(k, st.pipeline_state.step[0]), (starts, size))
            return jnp.tanh(s * eps)

        return rollout.summarize(rollout.run_episodes(v_step, act, v_reset(keys), cfg.env.episode_length), genv.dt)

    t0 = time.perf_counter()
    out = jax.device_get(jax.jit(jax.vmap(one))(sig, jax.random.split(jax.random.PRNGKey(seed), len(settings))))
    log(f"{len(settings)} settings x {starts} episodes in {time.perf_counter() - t0:.0f} s")
    res = {}
    for i, name in enumerate(settings):
        r = res[name] = {k: float(v[i]) for k, v in out.items()}
        log(f"  {name:10s} seated {r['success']:.2f} [{r['success_lo']:.2f}-{r['success_hi']:.2f}]  "
            f"tripped {r['force_violation']:.2f}  time {r['time_to_insert']:.1f} s  peak {r['peak_force']:.1f} N")
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--starts", type=int, default=64)
    p.add_argument("--skill", default=None, help="a trained skill folder (default: train one)")
    p.add_argument("--uncertainty", choices=("robust", "nominal"), default="robust")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/noise_baseline"))
    a = p.parse_args(argv)
    if a.starts < 1:
        p.error("--starts must be >= 1")
    cfg = train.make_config("cpu", {"skill_path": a.skill} if a.skill else {}, uncertainty=a.uncertainty)
    res = run(cfg, a.starts)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "noise_baseline.json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
