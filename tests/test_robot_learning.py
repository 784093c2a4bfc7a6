"""Robot training (``robot train``): the action guard, the transitions an episode gives, the
learner beside the control loop, the operator stop and an exact resume, export."""

import json

import jax
import numpy as np
import pytest

from hybrid_assembly import cli
from hybrid_assembly.deployment import bundle, deploy, robot_learning, robots
from hybrid_assembly.learning import checkpoints
from hybrid_assembly.robot import reward as reward_lib
from hybrid_assembly.robot import spatial


@pytest.fixture(scope="module")
def tiny_bundle(full_run, tmp_path_factory):
    run_dir, _ = full_run
    out = bundle.export_run(run_dir / "full", tmp_path_factory.mktemp("bundle") / "b", log=lambda s: None)
    return out, bundle.load(out)


def small_config(path, **kw):
    """A run of a few short episodes on the tiny bundle (32-unit networks)."""
    fields = dict(episodes=3, eval_episodes=1, eval_every=0, checkpoint_every=1, max_steps=6, learning_starts=6,
                  update_chunk=2, replay_capacity=64, n_step=2, learner="between")
    fields.update(kw)
    return robot_learning.default_config(path, {"sac.batch_size": 8, "sac.actor_delay": 2}, **fields)


def test_guard_action_holds_back_non_finite_clips_and_rate_limits():
    last = np.zeros(3, np.float32)
    safe, code = deploy.guard_action(np.array([np.nan, 0.1, 0.2]), last)
    assert code == 512 and np.array_equal(safe, last)
    safe, code = deploy.guard_action(np.array([5.0, -3.0, 0.5]), last)
    assert code == 1024 and np.allclose(safe, [1.0, -1.0, 0.5])
    safe, code = deploy.guard_action(np.array([0.9, -0.9, 0.1]), last, deploy.ActionLimits(0.25))
    assert code == 2048 and np.allclose(safe, [0.25, -0.25, 0.1])
    safe, code = deploy.guard_action(np.array([0.1, 0.0, -0.2]), last, deploy.ActionLimits(0.25))
    assert code == 0 and np.allclose(safe, [0.1, 0.0, -0.2])
    with pytest.raises(ValueError, match="max_change"):
        deploy.ActionLimits(0.0)


class RecordingRobot(robots.MuJoCoRobot):
    """The simulated UR3e keeping every joint target it was sent."""

    def __init__(self, model):
        super().__init__(model)
        self.sent, self.stops = [], 0

    def send_joint_targets(self, q):
        self.sent.append(np.array(q, float))
        super().send_joint_targets(q)

    def stop(self):
        self.stops += 1
        super().stop()


def test_a_learner_that_emits_nan_or_out_of_range_actions_never_reaches_the_servos(tiny_bundle):
    b = tiny_bundle[1]
    arm = RecordingRobot(deploy.Deployer(b).env.mj_model)
    dep = deploy.Deployer(b, arm)
    bad = {1: np.nan, 3: 7.0, 4: -np.inf}

    def actor(obs, step):
        a = np.full(b.policy.action_size, 0.3, np.float32)
        return np.full_like(a, bad[step]) if step in bad else a

    log = dep.run_episode(dep.start_joints(np.asarray(b.env_config.start_pose)), max_steps=6, actor=actor,
                          limits=deploy.ActionLimits(0.2))
    assert np.all(np.isfinite(np.asarray(arm.sent))) and len(arm.sent) == 6 * b.env_config.n_substeps
    assert np.all(np.isfinite(log.action)) and np.all(np.abs(log.action) <= 1.0)
    # steps 1 and 4 hold the last action; step 3's 7.0 is clipped, then rate-limited to +0.2 a step
    assert log.summary["rejected_actions"] == 2 and log.summary["clipped_actions"] == 1
    assert np.allclose(log.action[0], 0.2) and np.allclose(log.action[1], log.action[0])
    assert np.allclose(log.action[3], log.action[2] + 0.2) and np.allclose(log.action[4], log.action[3])
    assert np.all(np.abs(np.diff(log.action, axis=0)) <= 0.2 + 1e-6)
    assert log.failsafe[1] & 512 and log.failsafe[3] & 1024 and log.failsafe[0] & 2048


def test_an_episode_gives_the_transitions_of_eq_1_as_the_robot_measures_it(tiny_bundle):
    b = tiny_bundle[1]
    dep = deploy.Deployer(b)
    log = dep.run_episode(dep.start_joints(np.asarray(b.env_config.start_pose)), max_steps=5,
                          actor=lambda obs, step: np.zeros(b.policy.action_size, np.float32))
    cfg = b.world_config
    tr = robot_learning.transitions(cfg, log)
    n = len(log.obs)
    assert n == 5 and log.summary["outcome"] == "timeout"
    assert tr.obs.shape == (n, b.policy.obs_size) and tr.reward.shape == (n,)
    assert np.array_equal(tr.next_obs[:-1], log.obs[1:]) and np.array_equal(tr.next_obs[-1], log.final_obs)
    assert tr.last.tolist() == [0, 0, 0, 0, 1] and tr.discount.tolist() == [1] * 5  # a timeout bootstraps
    t = 2  # one step by hand: the pose after it against the sub-goal tracked during it, the step-mean wrench
    terms = reward_lib.reward_terms(cfg.reward, spatial.pose_error(log.target[t], log.pose[t + 1]),
                                    np.asarray(cfg.f_goal) - log.wrench_mean[t], False, False, t + 1,
                                    cfg.episode_length, log.action[t, :6])
    assert np.isclose(tr.reward[t], float(terms["total"]), atol=1e-5)
    log.summary["outcome"] = "seated"
    seated = robot_learning.transitions(cfg, log)
    assert seated.discount[-1] == 0 and seated.reward[-1] > tr.reward[-1] + 100  # the success bonus
    log.summary["outcome"] = "force_failsafe"
    tripped = robot_learning.transitions(cfg, log)
    assert tripped.discount[-1] == 0 and np.isclose(tripped.reward[-1], tr.reward[-1] + cfg.reward.force_penalty)


class StopAt(robots.MuJoCoRobot):
    """The simulated UR3e whose operator creates the stop file ``after`` servo cycles into the
    episode that starts with its ``at_reset``-th reset."""

    def __init__(self, model, stop_file, at_reset, after):
        super().__init__(model)
        self.stop_file, self.at_reset, self.after = stop_file, at_reset, after
        self.resets, self.cycles, self.stopped_at = 0, 0, None

    def reset(self, q0):
        self.resets += 1
        self.cycles = 0
        super().reset(q0)

    def send_joint_targets(self, q):
        self.cycles += 1
        if self.resets == self.at_reset and self.cycles == self.after:
            self.stop_file.write_text("stop\n")
        super().send_joint_targets(q)

    def stop(self):
        if self.stopped_at is None and self.resets == self.at_reset:
            self.stopped_at = self.cycles
        super().stop()


def _state_leaves(run_dir):
    ep = checkpoints.checkpoint_epochs(run_dir)[-1]
    _, arrays = checkpoints.load_checkpoint_arrays(run_dir, ep)
    return ep, arrays


@pytest.mark.slow
def test_robot_train_stops_on_the_operator_and_resumes_to_the_same_result(tiny_bundle, tmp_path):
    path = tiny_bundle[0]
    cfg = small_config(path)
    model = deploy.Deployer(tiny_bundle[1]).env.mj_model
    whole = robot_learning.run(cfg, tmp_path / "whole", log=lambda s: None)
    assert not whole.stopped
    rows = [r for r in whole.history if r["kind"] == "train"]
    assert [r["episode"] for r in rows] == [1, 2, 3] and rows[-1]["grad_steps"] > 0
    # Cut in the second training episode (the third reset: the start evaluation's, then episode 1's).
    cut = tmp_path / "cut"
    ticks = tiny_bundle[1].env_config.n_substeps
    arm = StopAt(model, cut / robot_learning.STOP_FILE, at_reset=3, after=2 * ticks + 5)
    res = robot_learning.run(cfg, cut, log=lambda s: None, robot=arm)
    assert res.stopped and arm.stopped_at == 3 * ticks  # the arm stopped at the next policy step
    assert checkpoints.checkpoint_epochs(cut)[-1] == 1  # the learner saved with its one whole episode
    again = robot_learning.run(cfg, cut, resume=True, log=lambda s: None)
    assert not again.stopped
    ep_a, a = _state_leaves(tmp_path / "whole")
    ep_b, b = _state_leaves(cut)
    assert ep_a == ep_b == 3 and a.keys() == b.keys()
    for k in a:
        np.testing.assert_allclose(np.asarray(b[k]), np.asarray(a[k]), rtol=1e-5, atol=1e-6, err_msg=k)
    m_a = [r["return"] for r in whole.history if r["kind"] == "train"]
    m_b = [r["return"] for r in again.history if r["kind"] == "train"]
    assert np.allclose(m_a, m_b, atol=1e-4)
    assert (cut / "metrics.csv").exists() and (cut / "curves.png").exists()


def test_robot_train_cli_thread_learner_then_export(tiny_bundle, tmp_path, capsys):
    path = tiny_bundle[0]
    out = tmp_path / "rt"
    rc = cli.main(["robot", "train", "--bundle", str(path), "--episodes", "3", "--eval-episodes", "1",
                   "--eval-every", "2", "--world", "biased_sensor", "--out", str(out), "--set", "max_steps=6",
                   "learning_starts=6", "update_chunk=2", "replay_capacity=64", "n_step=2", "sac.batch_size=8"])
    text = capsys.readouterr().out
    assert rc == 0 and "held-out success: start" in text and "[eval] episode    2" in text
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert cfg["learner"] == "thread" and cfg["world"] == "biased_sensor"
    rows = list(open(out / "metrics.csv"))[1:]
    assert sum(r.startswith("train") for r in rows) == 3 and sum(r.startswith("eval") for r in rows) == 3
    assert cli.main(["export", str(out)]) == 0
    b = bundle.load(out / "bundle")
    start = tiny_bundle[1]
    assert b.meta["provenance"]["robot_training"]["episodes"] == 3 and b.framework == start.framework
    assert b.env_config == start.env_config  # the same deployment settings as the bundle it started from
    deploy.Deployer(b)  # passes deployment's bundle checks
    # bad input is one line and exit 2
    assert cli.main(["robot", "train", "--bundle", str(path), "--robot", "ur-rtde", "--armed", "--world",
                     "shifted_fixture", "--out", str(tmp_path / "x")]) == 2
    assert "a real cell is what it is" in capsys.readouterr().err
    assert cli.main(["robot", "train", "--resume", str(tmp_path / "none")]) == 2
    assert cli.main(["robot", "train", "--bundle", str(path), "--robot", "ur-rtde", "--out", str(tmp_path / "y")]) == 2
    assert "workspace is clear" in capsys.readouterr().err and not (tmp_path / "y").exists()  # moves nothing


def test_retract_backs_out_along_the_sent_path(tiny_bundle):
    b = tiny_bundle[1]
    arm = RecordingRobot(deploy.Deployer(b).env.mj_model)
    dep = deploy.Deployer(b, arm)
    q0 = dep.start_joints(np.asarray(b.env_config.start_pose))
    log = dep.run_episode(q0, max_steps=6, actor=lambda obs, step: np.zeros(b.policy.action_size, np.float32))
    n = len(arm.sent)
    dt = b.env_config.control_dt
    ticks = robot_learning.retract(arm, log.q_targets, 0.5, dt, 45.0)
    back = np.asarray(arm.sent[n:])
    assert ticks == len(back) > 0
    assert np.all(np.abs(np.diff(back, axis=0)) <= 0.5 * dt + 1e-9)  # no joint faster than the retract speed
    assert np.allclose(back[-1], log.q_targets[0])  # back where the episode's first command was
    jax.block_until_ready(jax.numpy.zeros(()))


def test_a_lockstep_replay_is_laid_out_env_after_env():
    # 2 envs, 3 steps each, written in lockstep into a full ring of 6 whose next write is slot 2:
    # the oldest step is at slots 2-3 (env 0, env 1), then 4-5, then 0-1.
    step = np.array([2, 2, 0, 0, 1, 1])
    env = np.array([0, 1, 0, 1, 0, 1])
    data = {"reward": 10.0 * env + step, "last": np.zeros(6)}
    out = robot_learning.episode_order(data, size=6, position=2, stride=2)
    assert out["reward"].tolist() == [0, 1, 2, 10, 11, 12]
    assert out["last"].tolist() == [0, 0, 1, 0, 0, 1]
    with pytest.raises(ValueError, match="lockstep"):
        robot_learning.episode_order(data, size=5, position=5, stride=2)


def test_a_simulation_runs_replay_seeds_the_learner_and_its_privileged_critics_stay_behind(tiny_bundle, full_run):
    path, b = tiny_bundle
    run_dir = full_run[0] / "full"
    cfg = small_config(path, run=str(run_dir), replay_capacity=400)
    data, critic, note = robot_learning.prior_from_run(run_dir, b.meta, b.policy.obs_size, b.policy.action_size,
                                                       cfg.sac.hidden, 300)
    assert critic is None and "privileged" in note  # the tiny preset's critic sees the true cell
    n = len(data["reward"])
    assert 0 < n <= 300 and data["obs"].shape == (n, b.policy.obs_size)
    learner = robot_learning.Learner(cfg, b.policy, 6)
    s = learner.with_prior(learner.init(), data, None)
    assert int(s.buffer.size) == n and int(s.env_steps) == 0  # prior data are not robot steps
    np.testing.assert_array_equal(np.asarray(s.buffer.data.reward[:n]), data["reward"])


def test_another_tasks_bundle_starts_the_actor_on_this_tasks_cell(tiny_bundle, full_run, tmp_path):
    path, b = tiny_bundle
    skill_dir = full_run[0] / "full" / "skill"
    cfg = small_config(path, task="condenser", skill_path=str(skill_dir))
    start = robot_learning.start_bundle(cfg, tmp_path, log=lambda s: None)
    assert start.env_config.task == "condenser" and b.env_config.task == "l_insertion"
    assert start.meta["provenance"]["init_policy"] == str(path)
    for x, y in zip(jax.tree_util.tree_leaves(start.policy.arrays()), jax.tree_util.tree_leaves(b.policy.arrays())):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))  # the L actor and normaliser, unchanged
    deploy.Deployer(start)  # a condenser bundle now: deployment's checks pass on the condenser cell
    with pytest.raises(ValueError, match="unknown task"):
        small_config(path, task="peg")
