"""Skill policies and their hierarchical execution."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybrid_assembly import envs
from hybrid_assembly.imitation import demos_io, hierarchy, skill
from hybrid_assembly.paths import ASSETS_DIR


@pytest.fixture(scope="module")
def demo_split():
    return skill.split_demos(demos_io.load_dir(ASSETS_DIR / "demos"))


@pytest.fixture(scope="module")
def hgcil(demo_split):
    train, val = demo_split
    return skill.train(skill.SkillConfig(method="hgcil", steps=1500, eval_every=500), train, val, log=lambda s: None)


def test_config_is_checked():
    with pytest.raises(ValueError, match="method"):
        skill.SkillConfig(method="dagger")
    assert skill.SkillConfig(method="bc").input_size == 6
    assert skill.SkillConfig(method="gcbc").input_size == 12


def test_training_learns_and_keeps_the_best(hgcil):
    pol, hist = hgcil
    # The loss is in target-std units summed over the 6 outputs: predicting the mean scores
    # about 6, so < 0.6 explains over 90 % of the sub-goals' variance on held-out demos.
    assert hist["best_val_loss"] < 0.6, hist["val_loss"]
    assert hist["train_loss"][-1] < hist["train_loss"][0]
    assert hist["best_val_loss"] == min(hist["val_loss"])
    assert hist["dataset_size"] > 100_000  # Algorithm 1 on 8 demos at 20 Hz
    # Network as in the paper: 3 hidden layers of 256, 12 -> 6.
    shapes = [v["kernel"].shape for v in pol.params.values()]
    assert shapes == [(12, 256), (256, 256), (256, 256), (256, 6)]


def test_save_load_round_trip(hgcil, tmp_path):
    pol, hist = hgcil
    skill.save(pol, tmp_path / "p", hist)
    back = skill.load(tmp_path / "p")
    x = jnp.array([-0.005, 0, 0.01, 0, 0.05, 0])
    np.testing.assert_allclose(back(x, jnp.zeros(6)), pol(x, jnp.zeros(6)), rtol=1e-6)
    with pytest.raises(FileNotFoundError, match="skill train"):
        skill.load(tmp_path / "missing")


def test_score_hand_worked():
    # 5 mm and 0.02 rad off: C = 1 - 20 * 0.005 - 3 * 0.02 = 0.84
    c = hierarchy.score(jnp.array([0.003, 0, 0.004, 0, 0.02, 0]), jnp.zeros(6))
    np.testing.assert_allclose(c, 0.84, rtol=1e-5)


@pytest.mark.slow  # CI time (about a minute of MJX compilation on 2 cores)
def test_hgcil_sets_subgoals_every_n_steps_and_reaches_the_goal(hgcil, demo_split):
    pol, _ = hgcil
    train, _ = demo_split
    env = envs.load("l_insertion", config_overrides={
        "start_pose": tuple(float(v) for v in train[0].pose[0]), "collisions": False, "ft_noise_std": (0.0, 0.0),
        "episode_length": 121})
    ex = hierarchy.ExecConfig(max_steps=120, subgoal_every=50, score_threshold=2.0)  # never ends early
    log = hierarchy.make_skill_rollout(env, ex)(pol, jax.random.split(jax.random.PRNGKey(0), 2), jnp.zeros(6))
    tg = np.asarray(log["target"])
    change = np.flatnonzero(np.abs(np.diff(tg[0], axis=0)).max(1) > 0) + 1
    assert set(change) <= {50, 100} and len(change) >= 1  # new sub-goals only at multiples of n
    score = np.asarray(log["score"])
    assert (score[:, -1] > score[:, 0]).all()  # moving towards the goal


def test_next_pose_methods_drop_the_dwells_of_the_demos():
    """A dwelling sample's next pose is itself (a fixed point for GCBC/BC); the dwells go, the
    moving samples, the first and the last stay; HGCIL keeps every sample."""
    import numpy as np

    from hybrid_assembly.imitation import demos_io

    move = np.linspace(0, 0.01, 11)  # 1 mm steps along x
    pose = np.zeros((11 + 5 + 3, 6))
    pose[:11, 0] = move
    pose[11:16, 0] = 0.01 + np.array([1e-6, -2e-6, 3e-6, 0.0, 1e-6])  # a dwell with 3 um jitter
    pose[16:, 0] = 0.01 + np.array([0.001, 0.002, 0.002])
    pose[16:, 4] = np.array([0.0, 0.0, 0.01])  # the last step only rotates
    kept = skill.drop_dwells(pose, 5e-5, 5e-4)
    np.testing.assert_array_equal(kept[:, 0], np.r_[move, 0.011, 0.012, 0.012])
    assert kept[-1, 4] == 0.01 and len(kept) == 14
    demo = demos_io.Demo(time=np.arange(len(pose)) * 0.05, pose=pose, source="user", name="dwell")
    for method, n in (("gcbc", 14), ("bc", 14), ("hgcil", len(pose))):
        _, lengths = skill.prepare([demo], 0.05, skill.SkillConfig(method=method, drop_dwells=True))
        assert int(lengths[0]) + 1 == n, method
    _, lengths = skill.prepare([demo], 0.05, skill.SkillConfig(method="gcbc"))  # off by default
    assert int(lengths[0]) + 1 == len(pose)
