"""SAC learns on the L-insertion env: a CI-sized run beats the zero-action baseline.

The variant is easier than the paper's task so that it fits the CI budget on two CPU cores:
collisions off, the goal itself as the target (vanilla framework, no skill to train) and a
3-second episode. Seating within 1 mm / 0.02 rad from the paper's start distribution
(about 40 mm away) in 60 steps needs more than the controller's base gains: the zero action
(s = 0.5 mixes the PD with an idle force loop, K_p^p = 10) closes only about 87 % of the
distance in 3 s and seats about 6 % of the starts, while position control (s -> 1) or stiffer
gains seat all of them. SAC must find that from reward alone (measured on the CPU: 0.06 with
the zero action; deterministic evaluations of 1.00 from 1,280 env steps on, interleaved with
collapses; the stochastic policy seats every training episode from about 2,500 env steps).

The full task's learning evidence (100K env steps, 32 starts, 3 seeds) is in the README; the
README's main job is held by ``tests/test_slow.py``.
"""

import jax
import jax.numpy as jnp

from hybrid_assembly.learning import runs, train

VARIANT = {
    "framework": "vanilla",
    "env.scene.collisions": False,
    "env.episode_length": 60,
    "num_envs": 16,
    "total_steps": 5_120,
    "steps_per_epoch": 40,
    "updates_per_step": 16,
    "learning_starts": 640,
    "sac.hidden": (64, 64),
    "replay_capacity": 8_000,
    "eval_envs": 16,
    "eval_every": 4,
    "checkpoint_every": 8,
}


def _zero_action_success(cfg) -> float:
    """The trainer's own evaluation (same 16 fixed starts, same compiled program) of an actor
    whose output layer is zero: the deterministic action is tanh(0) = 0 on every step."""
    trainer = runs.get_trainer(cfg, None, None)
    ts = trainer.init(cfg.seed)
    last = f"Dense_{len(cfg.sac.hidden)}"
    params = jax.tree_util.tree_map_with_path(
        lambda path, x: jnp.zeros_like(x) if any(getattr(k, "key", None) == last for k in path) else x,
        ts.sac.actor_params)
    assert jax.tree.leaves(params) and any(float(jnp.abs(x).max()) == 0 for x in jax.tree.leaves(params))
    ts = ts.replace(sac=ts.sac.replace(actor_params=params))
    run_eval = runs.compiled(trainer, ts, cfg)[1]  # the run's own program: compiled once for both
    return float(jax.device_get(run_eval(ts))["success"][0])


def test_sac_beats_the_zero_action_baseline(tmp_path):
    cfg = train.make_config("cpu", VARIANT, uncertainty="nominal")
    baseline = _zero_action_success(cfg)
    res = runs.start(cfg, tmp_path / "run", log=print)
    # Learned evaluations only (epoch 0 is the initial policy, evaluated before any update).
    evals = {r["epoch"]: r["eval_success"] for r in res.history
             if r["epoch"] > 0 and r["eval_success"] == r["eval_success"]}
    final = [r for r in res.history if r["epoch"] == cfg.num_epochs][0]
    print(f"zero action {baseline:.2f}; SAC's deterministic evaluations {evals}; training success (stochastic) "
          f"in the last epoch {final['train_success']:.2f}")
    assert baseline <= 0.1
    # The policy export ships (the best evaluated checkpoint) beats the baseline clearly, and the
    # stochastic policy seats nearly every training episode by the end. The deterministic policy
    # of the last epoch alone is not asserted: it swings between evaluations. Measured with an
    # evaluation after every epoch of 640 env steps, to 7,680: 0.25 1.00 1.00 1.00 0.69 1.00 1.00
    # 1.00 0.69 1.00 1.00 0.00 for this program's float rounding, 0.25 1.00 0.56 0.12 0.00 1.00
    # 1.00 1.00 1.00 1.00 0.00 1.00 for the previous program's: the instability the README reports.
    assert max(evals.values()) >= baseline + 0.6
    assert final["train_success"] >= 0.9
    assert sum(v >= baseline + 0.6 for v in evals.values()) >= len(evals) // 2
