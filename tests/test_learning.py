"""SAC learns on the L-insertion env: a CI-sized run beats the zero-action baseline.

The variant is easier than the paper's task so that it fits the CI budget on two CPU cores:
collisions off, the goal itself as the target (vanilla framework, no skill to train) and a
2-second episode. Reaching the goal within 1 mm / 0.02 rad in 40 steps needs more than the
controller's base gains: the zero action (K_p^p = 10, s = 0.5) closes the 40 mm from the
paper's start distribution too slowly and never succeeds, while stiffer gains, a higher
selection value or a motion command toward the goal do. SAC must find that from reward alone.

The full task's learning evidence (100K env steps, 32 starts, 3 seeds) is in the README and
``tests/test_slow.py``.
"""

import jax
import jax.numpy as jnp
import numpy as np

from hybrid_assembly import rollout, runs, train

VARIANT = {
    "framework": "vanilla",
    "env.scene.collisions": False,
    "env.episode_length": 40,
    "num_envs": 8,
    "total_steps": 6_400,
    "steps_per_epoch": 40,
    "updates_per_step": 8,
    "learning_starts": 320,
    "sac.hidden": (64, 64),
    "eval_envs": 16,
    "eval_every": 20,
    "checkpoint_every": 20,
}


def _zero_action_success(cfg):
    genv = train.build_env(cfg, None, None)
    v_reset, v_step = jax.vmap(genv.reset), jax.vmap(genv.step)
    zero = jnp.zeros((cfg.eval_envs, genv.action_size))
    res = jax.jit(lambda keys: rollout.run_episodes(v_step, lambda s: zero, v_reset(keys), cfg.env.episode_length))(
        train.eval_keys(cfg.seed, cfg.eval_envs))
    return float(np.mean(res.success))


def test_sac_beats_the_zero_action_baseline(tmp_path):
    cfg = train.make_config("cpu", VARIANT)
    baseline = _zero_action_success(cfg)  # the same 16 evaluation starts the trainer uses
    res = runs.start(cfg, tmp_path / "run", log=print)
    final = [r for r in res.history if r["epoch"] == cfg.num_epochs][0]
    print(f"zero action {baseline:.2f}, SAC after {cfg.total_steps} env steps {final['eval_success']:.2f}")
    assert baseline <= 0.1
    assert final["eval_success"] >= baseline + 0.6
