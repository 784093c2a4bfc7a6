"""SAC learns on the L-insertion env under a sensor offset: a CI-sized run beats the base gains.

The CI variant is the cheapest slice of the robust distribution that still needs learning,
sized for two CPU cores: collisions off (so the fixture's pose error, the clearance and the
friction, which only contacts reveal, are left out; `tests/test_slow.py` holds the full task),
the goal itself as the target (vanilla framework, no skill to train), a 3-second episode, and
the robust distribution's F/T offset after zeroing (±2 N, ±0.1 N m per axis) in every episode.
Seating within 1 mm / 0.02 rad from the paper's start distribution (about 40 mm away) in 60
steps needs more than the controller's base gains (action 0: s = 0.5 mixes the PD with a
force loop that now chases the sensor's offset): they seat about 6 % of the 32 held-out starts
and cells. SAC, starting exactly at the base gains (``sac.actor_init_scale = 0``), must find
stiffer, position-led gains from reward alone. Measured on the CPU (jax 0.10.2, git 2031be5+):
0.06 at epoch 0, 1.00 at 1,280 env steps, 0.41 at 2,560, 0.94 at 3,840 (the final policy);
about 205 s, most of it compiling the two programs. It evaluates only the base gains and the
final policy (the evaluation draws no key from training, so the run is the same).
"""

from hybrid_assembly.learning import runs, train

VARIANT = {
    "framework": "vanilla",
    "env.scene.collisions": False,
    "env.episode_length": 60,
    # The robust distribution's sensor offset alone (the model-varying draws compile slower).
    "env.uncertainty.fixture_xy": (0.0, 0.0),
    "env.uncertainty.fixture_yaw": 0.0,
    "env.uncertainty.clearance_range": None,
    "env.uncertainty.friction_range": None,
    "env.uncertainty.grasp_pos": (0.0, 0.0, 0.0),
    "env.uncertainty.grasp_tilt": 0.0,
    "env.uncertainty.servo_gain": None,
    "num_envs": 16,
    "total_steps": 3_840,
    "steps_per_epoch": 40,
    "updates_per_step": 16,
    "learning_starts": 640,
    "sac.hidden": (64, 64),
    "sac.actor_init_scale": 0.0,
    "replay_capacity": 8_000,
    "eval_envs": 32,
    "eval_every": 6,  # the base gains (epoch 0) and the final policy: the two the test reads
    "checkpoint_every": 8,
}


def test_sac_beats_the_base_gains_under_a_sensor_offset(tmp_path):
    cfg = train.make_config("cpu", VARIANT)
    assert cfg.env.uncertainty.ft_bias == train.make_config("cpu").env.uncertainty.ft_bias == (2.0, 0.1)
    res = runs.start(cfg, tmp_path / "run", log=print)
    evals = {r["epoch"]: r["eval_success"] for r in res.history if r["eval_success"] == r["eval_success"]}
    base, final = evals[0], evals[cfg.num_epochs]
    print(f"base gains (epoch 0) {base:.2f}; deterministic evaluations {evals}")
    # Epoch 0 is the base gains exactly: the actor's output layer starts at zero.
    assert base <= 0.15
    # The final policy (the last epoch, what export ships), not the best of the evaluations.
    # +50 points: on one 2-core machine the same code gives 0.625 (20 of 32) where CI's gave
    # more; floating-point differences between hosts move this run by an episode or two.
    assert final >= base + 0.5
