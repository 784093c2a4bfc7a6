"""Policy-free check: does exploration noise alone seat the part? The base gains (action 0)
with a fresh Gaussian sample each policy step, squashed as SAC's actor squashes it
(``a = tanh(sigma * eps)``), on the trainer's held-out evaluation episodes.

    python -m hybrid_assembly.experiments.noise_baseline --starts 64 [--skill DIR] [--uncertainty robust] [--corr 0.9]

``--corr RHO`` makes the noise of each env an AR(1) process over the policy steps, with the
standard normal as its marginal (``eps_t = rho eps_{t-1} + sqrt(1 - rho^2) xi_t``): the
behaviour of ``train --set exploration_corr=RHO`` at SAC's start.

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


def ar1_noise(key: jax.Array, steps: int, shape: tuple[int, ...], rho: float) -> jax.Array:
    """``[steps, *shape]`` standard-normal noise, correlated ``rho`` from one step to the next
    (each entry an AR(1) process started in its stationary law)."""
    if not 0.0 <= rho < 1.0:
        raise ValueError(f"rho must be in [0, 1), got {rho}")
    k0, k1 = jax.random.split(key)

    def step(eps, xi):
        nxt = rho * eps + jnp.sqrt(1.0 - rho**2) * xi
        return nxt, nxt

    first = jax.random.normal(k0, shape)
    _, rest = jax.lax.scan(step, first, jax.random.normal(k1, (steps - 1, *shape)))
    return jnp.concatenate([first[None], rest])


def run(cfg: train.TrainConfig, starts: int = 64, settings: dict | None = None, seed: int = 7, corr: float = 0.0,
        log=print) -> dict:
    """Each of ``settings`` on ``starts`` held-out episodes; ``corr``: the noise's correlation
    from one policy step to the next (0: a fresh sample per step, as SAC)."""
    settings = SETTINGS if settings is None else settings
    pol, ref = train.trajectory_level(cfg, None, log=log)
    genv = train.build_env(cfg, pol, ref)
    size = genv.unwrapped.action_size
    keys = train.eval_keys(cfg.seed, starts)
    v_reset, v_step = jax.vmap(genv.reset), jax.vmap(genv.step)
    sig = jnp.array([[a] * 6 + [g] * (size - 6) for a, g in settings.values()], jnp.float32)

    def one(s, k):
        seq = ar1_noise(k, cfg.env.episode_length, (starts, size), corr) if corr > 0 else None

        def act(st):
            # The envs run in lockstep and a finished one is frozen, so the policy step is the
            # largest step count of the batch (an env's own count stops when it ends).
            i = jnp.minimum(jnp.max(st.pipeline_state.step), cfg.env.episode_length - 1)
            eps = jax.random.normal(jax.random.fold_in(k, i), (starts, size)) if seq is None else seq[i]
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
    p.add_argument("--corr", type=float, default=0.0,
                   help="correlation of the noise from one policy step to the next, in [0, 1) (default 0)")
    p.add_argument("--settings", default=None,
                   help=f"comma-separated names of the settings to run (default all: {', '.join(SETTINGS)})")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/noise_baseline"))
    a = p.parse_args(argv)
    if a.starts < 1:
        p.error("--starts must be >= 1")
    if not 0.0 <= a.corr < 1.0:
        p.error(f"--corr must be in [0, 1), got {a.corr}")
    settings = None
    if a.settings:
        names = [n.strip() for n in a.settings.split(",")]
        unknown = [n for n in names if n not in SETTINGS]
        if unknown:
            p.error(f"unknown settings {unknown}; choose from {list(SETTINGS)}")
        settings = {n: SETTINGS[n] for n in names}
    cfg = train.make_config("cpu", {"skill_path": a.skill} if a.skill else {}, uncertainty=a.uncertainty)
    res = run(cfg, a.starts, settings=settings, corr=a.corr)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "noise_baseline.json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
