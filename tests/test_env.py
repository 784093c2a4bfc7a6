"""The env API: registry, config overrides, spaces, observation, reward terms, termination."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hybrid_assembly.envs.insertion import InsertionConfig, measure_state, set_target

from hybrid_assembly import envs
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import scripted


def test_registry():
    assert "l_insertion" in envs.names()
    assert isinstance(envs.default_config("l_insertion"), InsertionConfig)
    with pytest.raises(ValueError, match="registered"):
        envs.load("peg_in_hole")


def test_overrides_are_checked():
    with pytest.raises(ValueError, match="unknown config field"):
        envs.load("l_insertion", config_overrides={"clearence": 0.001})
    with pytest.raises(ValueError, match="unknown action space"):
        envs.load("l_insertion", config_overrides={"action_space": "P-10"})
    e = envs.load("l_insertion", config_overrides={"scene.friction": 0.5, "episode_length": 100})
    assert e.config.scene.friction == 0.5 and e.config.episode_length == 100


@pytest.mark.parametrize("name,size", [("P-9", 9), ("P-14", 14), ("P-19", 19), ("P-24", 24)])
def test_action_and_observation_sizes(name, size):
    e = envs.load("l_insertion", config_overrides={"action_space": name})
    assert e.action_size == size
    assert e.observation_size == 25 + size


def test_default_is_p14_and_rates(env):
    assert env.action_size == 14
    assert env.config.n_substeps == 25 and env.config.control_dt == 0.002
    assert env.dt == pytest.approx(0.05)  # 20 Hz policy
    assert env.mj_model.opt.timestep <= 0.002


def test_reset_observation_and_target(env, jit_env):
    reset, step = jit_env
    s = reset(jax.random.PRNGKey(0))
    meas = measure_state(env, s)
    np.testing.assert_allclose(meas.p, env.config.start_pose, atol=2e-5)  # IK at reset hits the start
    np.testing.assert_allclose(meas.wrench, 0.0, atol=1e-4)  # sensor zeroed at reset
    # Observation block 0:6 is p_e / p_max with p_l = p_h = 0.
    np.testing.assert_allclose(s.obs[:6], -meas.p / np.asarray(env.config.reward.p_max), atol=1e-3)
    s2 = set_target(s, jnp.array([0.001, 0, 0.002, 0, 0, 0]))
    np.testing.assert_allclose(s2.pipeline_state.target, [0.001, 0, 0.002, 0, 0, 0])


def test_step_metrics_and_no_recompile(env, jit_env):
    reset, step = jit_env
    s = reset(jax.random.PRNGKey(0))
    a = action_spaces.nominal_action(env.action_space, s=1.0)
    s = step(s, a)
    n = step._cache_size()
    s = step(s, a)
    s = step(s, a)
    assert step._cache_size() == n  # a second step does not recompile
    for k in ("r_pose", "r_force", "r_gamma", "success", "force_violation", "ik_fail", "jvel_limited", "peak_force"):
        assert k in s.metrics
    rc = env.config.reward
    dense = s.metrics["r_pose"] + s.metrics["r_force"] - (rc.w1 + rc.w2)
    np.testing.assert_allclose(s.reward, rc.scale(env.config.episode_length) * dense + s.metrics["r_gamma"], rtol=1e-5)
    assert np.isfinite(np.asarray(s.obs)).all() and s.obs.shape == (env.observation_size,)
    assert int(s.pipeline_state.step) == 3


def test_moves_towards_the_target(env, jit_env):
    reset, step = jit_env
    s = reset(jax.random.PRNGKey(0))
    p0 = np.asarray(measure_state(env, s).p)
    target = p0 + np.array([0.004, 0, -0.004, 0, 0, 0])
    s = set_target(s, jnp.asarray(target, jnp.float32))
    a = action_spaces.nominal_action(env.action_space, s=1.0, pd=1.0)
    for _ in range(30):
        s = step(s, a)
    p = np.asarray(measure_state(env, s).p)
    assert np.linalg.norm(p[:3] - target[:3]) < 0.0005
    assert not bool(s.done)


def test_nan_ends_the_episode(env, jit_env):
    reset, step = jit_env
    s = reset(jax.random.PRNGKey(0))
    ps = s.pipeline_state
    bad = s.replace(pipeline_state=ps.replace(data=ps.data.replace(qvel=ps.data.qvel.at[0].set(jnp.nan))))
    out = step(bad, jnp.zeros(env.action_size))
    assert float(out.done) == 1.0 and float(out.metrics["nan"]) == 1.0
    assert np.isfinite(np.asarray(out.obs)).all() and np.isfinite(float(out.reward))


def test_the_time_limit_alone_is_a_truncation_in_info(env, jit_env):
    """``state.info['truncation']`` as Brax's wrappers read it: 1 only for an end by the time
    limit; a terminal end (here a non-finite state) on the same last step is not one."""
    reset, step = jit_env
    s = reset(jax.random.PRNGKey(0))
    a = jnp.zeros(env.action_size)
    assert float(s.info["truncation"]) == 0.0
    mid = step(s, a)
    assert float(mid.done) == 0.0 and float(mid.info["truncation"]) == 0.0
    ps = s.pipeline_state
    last = s.replace(pipeline_state=ps.replace(step=jnp.asarray(env.config.episode_length - 1, ps.step.dtype)))
    out = step(last, a)
    assert float(out.done) == 1.0 and float(out.metrics["success"]) == 0.0 and float(out.info["truncation"]) == 1.0
    bad = last.replace(pipeline_state=last.pipeline_state.replace(
        data=ps.data.replace(qvel=ps.data.qvel.at[0].set(jnp.nan))))
    out = step(bad, a)
    assert float(out.done) == 1.0 and float(out.info["truncation"]) == 0.0


def test_fixture_belief_error_moves_the_task_frame_not_the_fixture():
    """With a fixture belief error in the uncertainty every episode draws where the robot
    believes the fixture is: the start pose and the measurement are in that believed frame, the
    part's true pose (what "seated" is judged on) in the real fixture's frame, offset by the draw.
    The start poses follow the paper's distribution (x, z within 10 mm, theta within 6 degrees
    of the start pose, in the believed frame)."""
    e = envs.load("l_insertion", config_overrides={"ft_noise_std": (0.0, 0.0),
                                                      "uncertainty.fixture_xy": (0.002, 0.002),
                                                      "uncertainty.fixture_yaw": 0.02})
    s = jax.jit(jax.vmap(e.reset))(jax.random.split(jax.random.PRNGKey(5), 4))
    fx = np.asarray(s.pipeline_state.calib.fixture)
    assert np.all(np.abs(fx[:, :2]) <= 0.002) and np.all(np.abs(fx[:, 2]) <= 0.02)
    assert np.abs(fx[:, :2]).min() > 1e-5 and np.abs(fx - fx[0]).max() > 1e-4  # drawn per episode
    meas_p = np.asarray(jax.jit(jax.vmap(lambda st: measure_state(e, st).p))(s))
    true_p = np.asarray(jax.jit(jax.vmap(lambda st: e.true_pose(st.pipeline_state.data)))(s))
    dev = np.abs(meas_p - np.asarray(e.config.start_pose))  # the start distribution, in the believed frame
    assert (dev[:, [0, 2]] <= 0.010 + 1e-4).all() and (dev[:, 4] <= np.deg2rad(6) + 1e-3).all()
    assert dev[:, [0, 2, 4]].std(axis=0).min() > 0  # really random
    # A believed frame at (dx, dy, yaw) in the true one: true = offset + Rz(yaw) @ believed.
    c, sn = np.cos(fx[:, 2]), np.sin(fx[:, 2])
    bx, by = meas_p[:, 0], meas_p[:, 1]
    np.testing.assert_allclose(true_p[:, 0], fx[:, 0] + c * bx - sn * by, atol=5e-5)
    np.testing.assert_allclose(true_p[:, 1], fx[:, 1] + sn * bx + c * by, atol=5e-5)
    np.testing.assert_allclose(true_p[:, 2], meas_p[:, 2], atol=5e-5)
    # The scripted oracle's frame maps are each other's inverse and match the env's.
    np.testing.assert_allclose(scripted.believed_to_true(meas_p, fx)[:, :3], true_p[:, :3], atol=5e-5)
    np.testing.assert_allclose(scripted.true_to_believed(scripted.believed_to_true(meas_p, fx), fx), meas_p, atol=1e-9)
    # The reward's dense terms: on the true state by default (the part in the real fixture's
    # frame, the wrench less the sensor's offset), on the measured one with true_state off.
    ps = s.pipeline_state
    ps = ps.replace(wrench=ps.wrench + jnp.array([1.0, -2.0, 3.0, 0.1, 0.0, -0.1]),
                    calib=ps.calib.replace(bias=jnp.tile(jnp.array([0.5, 0.0, -1.0, 0.0, 0.02, 0.0]), (4, 1))))
    p_rew, f_rew = jax.jit(jax.vmap(e.reward_inputs))(ps, jnp.asarray(meas_p))
    np.testing.assert_allclose(p_rew, true_p, atol=1e-6)
    np.testing.assert_allclose(f_rew, np.asarray(ps.wrench - ps.calib.bias), atol=1e-6)
    measured = envs.load("l_insertion", config=dataclasses.replace(
        e.config, reward=dataclasses.replace(e.config.reward, true_state=False)))
    p_m, f_m = jax.jit(jax.vmap(measured.reward_inputs))(ps, jnp.asarray(meas_p))
    np.testing.assert_array_equal(p_m, meas_p)
    np.testing.assert_array_equal(f_m, np.asarray(ps.wrench))
    with pytest.raises(ValueError, match="half-widths"):
        envs.load("l_insertion", config_overrides={"uncertainty.fixture_xy": (-0.001, 0.0)})


def test_force_loop_backs_off_from_a_wall(env, jit_env):
    """Regression: the force loop once had the wrong sign and drove a pressed part harder into
    the fixture (100 N within a second). Press the leg onto the ridge under position control,
    then hand every axis to the force loop: the contact force must fall, not grow."""
    reset, step = jit_env
    s = reset(jax.random.PRNGKey(0))
    p0 = np.asarray(measure_state(env, s).p)
    s = set_target(s, jnp.asarray(p0 + np.array([0, 0, -0.045, 0, 0, 0]), jnp.float32))  # below the ridge top
    a_pos = action_spaces.nominal_action(env.action_space, s=1.0)
    for _ in range(40):
        s = step(s, a_pos)
    w = np.asarray(measure_state(env, s).wrench)
    assert w[2] < -3.0  # pressing down: the part's force on the fixture points down
    assert np.linalg.norm(w[:3]) < env.config.failsafe.force_limit and not bool(s.done)  # the lead cap bounds it
    a_force = action_spaces.nominal_action(env.action_space, s=0.0)
    for _ in range(10):
        s = step(s, a_force)
    w2 = np.asarray(measure_state(env, s).wrench)
    assert np.linalg.norm(w2[:3]) < 0.2 * np.linalg.norm(w[:3]), (w, w2)
    assert not bool(s.done)


def test_tick_profile_stand_ins_remove_only_their_part():
    """`bench tick` times the tick with one part swapped for a stand-in: each stand-in must
    change the tick (else its cost would read as zero), keep the shapes, and be undone after."""
    env = envs.load("l_insertion")  # with sensor noise
    import mujoco
    import numpy as np
    from hybrid_assembly.envs import insertion as env_lib

    from hybrid_assembly.robot import action_spaces, ur3e
    from hybrid_assembly.sim import tick_profile

    d = mujoco.MjData(env.mj_model)
    d.qpos[:6] = ur3e.HOME_Q
    mujoco.mj_forward(env.mj_model, d)
    kin = env_lib.Kinematics.from_mujoco(d)
    # A light contact, and one beyond the force limit (where the fail-safe acts).
    raws = [np.array([2.0, 0.0, 3.0, 0.0, 0.1, 0.0]), np.array([30.0, 0.0, 40.0, 0.0, 0.0, 0.0])]
    calib = env_lib.SensorCalibration.zeroed()
    p0 = env.measure(kin, raws[0], calib).p
    tick = env_lib.TickState.start(p0, np.asarray(d.qpos[:6]))
    gains = action_spaces.action_to_gains(env.action_space, env.config.gains, np.zeros(env.action_size))
    target = p0 + np.array([0.002, 0.0, -0.002, 0.0, 0.01, 0.0])
    key = jax.random.PRNGKey(0)

    def run():
        outs = [env.control_tick(kin, raw, tick, gains, target, calib, env._noise(key)) for raw in raws]
        return np.stack([np.concatenate([np.asarray(o.state.q_target), np.asarray(o.wrench),
                                         np.asarray(o.state.ctrl.p_cmd), [float(o.violated)]]) for o in outs])

    full = run()
    for part in tick_profile.PARTS:
        with tick_profile.without(env, part):
            changed = run()
        assert changed.shape == full.shape
        assert not np.allclose(changed, full, rtol=0, atol=1e-9), part
        np.testing.assert_array_equal(run(), full)
    with pytest.raises(ValueError, match="unknown part"):
        with tick_profile.without(env, "physics"):
            pass


def test_the_terminal_rule_is_the_envs_and_only_the_time_limit_truncates():
    """One rule for how an episode ends for good (seated, force stop, sensor stop, non-finite):
    what training's discount reads and what the Brax wrappers' truncation complements."""
    from types import SimpleNamespace

    from hybrid_assembly.envs import insertion as env_lib

    f = np.array
    # seated, force stop, sensor stop, non-finite, and a time limit with nothing else
    m = {"success": f([1.0, 0, 0, 0, 0]), "nan": f([0.0, 0, 0, 1, 0]), "sensor_stop": f([0.0, 0, 1, 0, 0])}
    state = SimpleNamespace(metrics=m, pipeline_state=SimpleNamespace(tick=SimpleNamespace(stopped=f([0, 1, 0, 0, 0], bool))))
    np.testing.assert_array_equal(np.asarray(env_lib.InsertionEnv.terminal(state)), [True, True, True, True, False])
    # Without sensor faults there is no sensor_stop metric: the rule reads it as never.
    del m["sensor_stop"]
    np.testing.assert_array_equal(np.asarray(env_lib.InsertionEnv.terminal(state)), [True, True, False, True, False])
    np.testing.assert_array_equal(np.asarray(env_lib.terminal_rule(f([0, 0]), f([0, 0]), f([0, 1]), f([0, 0]))), [0, 1])


def test_seated_is_the_goal_tolerance_on_the_true_pose(env):
    """``InsertionEnv.seated``: the success criterion the step and the deployed episode share."""
    tol_p, tol_r = env.config.goal_tol_pos, env.config.goal_tol_rot
    ok, pe, re = env.seated(jnp.zeros(6))
    assert bool(ok) and float(pe) == 0.0 and float(re) == 0.0
    assert bool(env.seated(jnp.array([0.9 * tol_p, 0, 0, 0, 0, 0]))[0])
    assert not bool(env.seated(jnp.array([0, 0, 1.1 * tol_p, 0, 0, 0]))[0])
    assert not bool(env.seated(jnp.array([0, 0, 0, 0, 1.1 * tol_r, 0]))[0])
