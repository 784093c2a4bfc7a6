"""What a run's deterministic policies do, action dimension by action dimension.

A learner whose success falls below its start can fail in many ways; this reads the actions
themselves. Each seed's policy of each ``--epochs`` entry (snapshots of a ``train`` run)
is rolled out deterministically on ``--starts`` held-out episodes (the trainer's evaluation
episodes of the run's first seed) and every live step's action is kept. Per dimension
of the action space (``a_p`` x y z roll pitch yaw, then the gains and selection of the run's
action space) it reports:

* ``mean``: the mean action (0 is the controller's base gains);
* ``sat``: the share of steps with ``|a| > 0.8`` (at or near the box's edges);
* ``lag1``: the correlation of each action with the one before it in the same episode
  (1: a held action; near 0 or below: an action that jumps from step to step);
* ``flip``: among consecutive steps that are both saturated, the share that change sign
  (bang-bang between the edges).

and, across the insertion axis (x and y), how the twist ``a_p`` answers the force it reads:
the derivative ``d a_p[x] / d f[x]`` and ``d a_p[y] / d f[y]`` of the action the controller
gets (the policy's, plus ``env.force_yield``'s rule where a run has it on; per N of the
step-mean F/T force in its observation) at every observation it acted on, as ``force_gain``
(mean), ``force_gain_q`` (10/50/90th percentiles) and ``force_yield`` (the share of steps below
-0.01 /N). A force-following rule such as ``experiment baselines --force-twist 0.2`` has -0.2 /N
until it clips; a policy that ignores the force, 0. (A regression of actions on forces would
mix this up with the force the previous, similar action caused.)

    python -m hybrid_assembly.experiments.policy_actions --run runs/r3_24k --epochs 0,30,60 --starts 16

Prints one block per policy and writes ``policy_actions.json`` to ``--out``. Measured
results: ``docs/learning.md``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from hybrid_assembly import configs
from hybrid_assembly.robot import action_spaces

SATURATED = 0.8
"""``|a|`` above which an action counts as at the box's edge."""


def action_stats(actions: np.ndarray, live: np.ndarray) -> dict[str, list[float]]:
    """Per-dimension statistics of ``actions [T, B, A]`` over the steps where ``live [T, B]``
    (the episode had not ended before the step): ``mean``, ``sat``, ``lag1`` and ``flip`` (see
    the module doc); a statistic without any step to count is NaN."""
    actions, live = np.asarray(actions, np.float64), np.asarray(live, bool)
    if actions.ndim != 3 or live.shape != actions.shape[:2]:
        raise ValueError(f"actions must be [T, B, A] and live [T, B], got {actions.shape} and {live.shape}")
    a = actions[live]
    pair = live[1:] & live[:-1]
    now, before = actions[1:][pair], actions[:-1][pair]
    out = {"mean": [], "sat": [], "lag1": [], "flip": []}
    for d in range(actions.shape[-1]):
        out["mean"].append(float(a[:, d].mean()) if len(a) else float("nan"))
        out["sat"].append(float((np.abs(a[:, d]) > SATURATED).mean()) if len(a) else float("nan"))
        x, y = now[:, d], before[:, d]
        ok = len(x) > 1 and x.std() > 1e-9 and y.std() > 1e-9
        out["lag1"].append(float(np.corrcoef(x, y)[0, 1]) if ok else float("nan"))
        both = (np.abs(x) > SATURATED) & (np.abs(y) > SATURATED)
        out["flip"].append(float((np.sign(x[both]) != np.sign(y[both])).mean()) if both.any() else float("nan"))
    return out


def force_response(gains: np.ndarray, live: np.ndarray) -> dict[str, list[float]]:
    """Statistics of ``gains [T, B, 2]``, the applied action's ``d a_p[d] / d f[d]``
    (per N, d = x, y) at the observations it acted on, over the live steps ``live [T, B]``:
    ``force_gain`` (the mean), ``force_gain_q`` (its 10th, 50th and 90th percentiles, flattened
    x then y) and ``force_yield`` (the share of steps where it is below -0.01 /N, the twist
    giving way to the push)."""
    gains, live = np.asarray(gains, np.float64), np.asarray(live, bool)
    if gains.shape != live.shape + (2,):
        raise ValueError(f"gains must be [T, B, 2] beside live [T, B], got {gains.shape} and {live.shape}")
    g = gains[live]
    if not len(g):
        nan = float("nan")
        return {"force_gain": [nan, nan], "force_gain_q": [nan] * 6, "force_yield": [nan, nan]}
    return {"force_gain": [float(v) for v in g.mean(0)],
            "force_gain_q": [float(v) for d in range(2) for v in np.percentile(g[:, d], [10, 50, 90])],
            "force_yield": [float(v) for v in (g < -0.01).mean(0)]}


def dimension_names(space_name: str) -> list[str]:
    """Names of the action's dimensions, in order (``a_p`` block, then ``K_p^p``, ``K_p^f``, ``S``)."""
    space = action_spaces.get_action_space(space_name)
    names = ["ap_x", "ap_y", "ap_z", "ap_roll", "ap_pitch", "ap_yaw"]
    for label, n in (("kp_pos", space.n_pd), ("kp_force", space.n_pi), ("sel", space.n_s)):
        names += [label] if n == 1 else [f"{label}_{i}" for i in range(n)]
    return names


def run(run_dir: pathlib.Path, epochs: list[int], starts: int, log=print) -> list[dict]:
    """Roll each seed's policy of each of ``epochs`` out on ``starts`` held-out episodes and
    return one ``{"epoch", "seed", "seated", "force_stops", **action_stats, **force_response}``
    per policy."""
    from hybrid_assembly.envs import insertion as env_lib
    from hybrid_assembly.learning import checkpoints, runs, train
    from hybrid_assembly.sim import rollout

    cfg, _ = runs.read_config(run_dir)
    if (run_dir / "skill").is_dir():
        cfg = configs.override(cfg, {"skill_path": str(run_dir / "skill")})
    pol, ref = train.trajectory_level(cfg, run_dir, log=log)
    genv = train.build_env(cfg, pol, ref)
    keys = train.eval_keys(cfg.seed, starts)
    v_reset, v_step = jax.vmap(genv.reset), jax.vmap(genv.step)
    n_act = genv.action_size
    f_max = jnp.asarray(cfg.env.reward.f_max[:2])
    w0 = env_lib.OBS_BLOCKS["wrench"].start

    def go(keys, policy):  # the policy is an argument: one compiled program for every policy
        def step(s, i):
            return v_step(s, policy.act(s.obs))

        def record(s, done, i):
            # The observation ends with the last action. The gain: d a_p[d] / d f[d] of the action
            # the controller gets (env.force_yield's rule included) at the observation the next
            # action is chosen on, per N (the obs holds f / f_max).
            applied = lambda o: env_lib.applied_action(cfg.env, policy.act(o), o)  # noqa: E731
            jac = jax.vmap(jax.jacfwd(applied))(s.obs)[:, :2, w0:w0 + 2]  # [B, a_p x y, f x y]
            gain = jnp.diagonal(jac, axis1=1, axis2=2) / f_max
            return {"action": s.obs[..., -n_act:], "gain": gain, "done": done}

        stats, trace = rollout.rollout(step, v_reset(keys), cfg.env.episode_length, record=record)
        return stats.success, stats.force_violation, trace

    if not cfg.env.obs_last_action:
        raise ValueError("the run's observation has no last action (env.obs_last_action=false): nothing to read")
    jitted = jax.jit(go)
    results = []
    for epoch in epochs:
        epoch, policies, _ = checkpoints.load_policies(run_dir, epoch)
        for i in range(cfg.num_seeds):
            t0 = time.perf_counter()
            policy = jax.tree.map(lambda x, i=i: jnp.asarray(x[i]), policies)
            success, trips, trace = jax.device_get(jitted(keys, policy))
            done = np.asarray(trace["done"])
            # A step is live if its episode had not ended before it; the recorded action is the
            # one that step applied.
            live = ~np.concatenate([np.zeros((1,) + done.shape[1:], bool), done[:-1]], axis=0)
            res = {"epoch": int(epoch), "seed": cfg.seed + i, "seated": float(np.mean(success)),
                   "force_stops": float(np.mean(trips)), **action_stats(np.asarray(trace["action"]), live),
                   # the gain recorded after step t is the one step t + 1 acts with
                   **force_response(np.asarray(trace["gain"])[:-1], live[1:])}
            results.append(res)
            log(format_block(res, dimension_names(cfg.env.action_space)) + f"   [{time.perf_counter() - t0:.0f} s]")
    return results


def format_block(res: dict, names: list[str]) -> str:
    """One policy's statistics as a small text table (one column per dimension)."""
    head = f"epoch {res['epoch']} seed {res['seed']}: seated {res['seated']:.2f}, force stops {res['force_stops']:.2f}"
    width = max(8, max(len(n) for n in names) + 1)
    rows = ["      " + "".join(f"{n:>{width}}" for n in names)]
    for key in ("mean", "sat", "lag1", "flip"):
        rows.append(f"{key:>6}" + "".join(f"{v:>+{width}.2f}" if key in ("mean", "lag1") else f"{v:>{width}.2f}"
                                          for v in res[key]))
    if "force_gain" in res:
        q = res["force_gain_q"]
        rows.append("  d a_p / d f across: " + ", ".join(
            f"{n} {res['force_gain'][d]:+.3f}/N (p10/50/90 {q[3 * d]:+.3f} {q[3 * d + 1]:+.3f} {q[3 * d + 2]:+.3f}), "
            f"yields on {res['force_yield'][d]:.0%}" for d, n in enumerate(("x", "y"))))
    return "\n".join([head, *rows])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=pathlib.Path, required=True, help="a training run folder")
    p.add_argument("--epochs", default=None,
                   help="comma-separated evaluated epochs (default: every policy snapshot of the run)")
    p.add_argument("--starts", type=int, default=16)
    p.add_argument("--out", type=pathlib.Path, default=None, help="where policy_actions.json goes (default: the run)")
    a = p.parse_args(argv)
    from hybrid_assembly.learning import checkpoints

    if a.starts < 1:
        p.error("--starts must be >= 1")
    try:
        have = checkpoints.snapshot_epochs(a.run)
        epochs = have if a.epochs is None else [int(e) for e in a.epochs.split(",")]
    except ValueError:
        p.error(f"--epochs takes comma-separated integers, got {a.epochs!r}")
    except checkpoints.RunError as e:
        p.error(str(e))
    missing = [e for e in epochs if e not in have]
    if missing or not epochs:
        p.error(f"{a.run} has policy snapshots at epochs {have}, not {missing or epochs}")
    try:
        results = run(a.run, epochs, a.starts)
    except (checkpoints.RunError, ValueError) as e:
        p.error(str(e))
    out = a.out or a.run
    out.mkdir(parents=True, exist_ok=True)
    (out / "policy_actions.json").write_text(json.dumps(results, indent=1))
    print(f"wrote {out / 'policy_actions.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
