"""The task distributions: what each episode draws, how a draw changes the model, the nominal cell."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hybrid_assembly.envs import uncertainty as unc

from hybrid_assembly import envs

WIDE = unc.Uncertainty(fixture_xy=(0.002, 0.0003), fixture_yaw=0.01, ft_bias=(2.0, 0.1), clearance_range=(0.0006, 0.001),
                       friction_range=(0.2, 0.5), grasp_pos=(0.0005, 0.0005, 0.0005), grasp_tilt=0.02, servo_gain=(0.8, 1.2))


def _draws(env, n=8, seed=0):
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    return [unc.sample(env.config.uncertainty, env.config.scene, k) for k in keys]


def test_a_draw_changes_the_model_as_the_scene_would_build_it():
    env = envs.load("l_insertion", config_overrides={"uncertainty": dataclasses.asdict(WIDE)})
    draws = _draws(env)
    sys_v = [env.cell_sys(d) for d in draws]
    m = env.mj_model
    for d, sys in zip(draws, sys_v):
        c = float(d.clearance)
        assert 0.0006 - 1e-7 <= c <= 0.001 + 1e-7
        # The lip's underside sits the clearance above the foot, exactly as a scene of that clearance builds it.
        lip = m.geom("fix_lip").id
        built = dataclasses.replace(env.config.scene, clearance=c).fixture_boxes()["fix_lip"]
        np.testing.assert_allclose(np.asarray(sys.geom_pos[lip] - sys.geom_size[lip])[2], built[0][2], atol=1e-7)
        np.testing.assert_allclose(np.asarray(sys.pair_friction[:, 0]), float(d.friction), rtol=1e-6)
        part = m.body("part").id
        axes = np.zeros(9)
        mujoco.mju_quat2Mat(axes, m.body_quat[part])  # the offset is along the part's own axes
        np.testing.assert_allclose(axes.reshape(3, 3).T @ (np.asarray(sys.body_pos[part]) - m.body_pos[part]),
                                   np.asarray(d.grasp_pos), atol=1e-7)
        # Servo stiffness: kp scaled by the draw's factor in the gain and the bias alike.
        g = np.asarray(sys.actuator_gainprm[:, 0]) / m.actuator_gainprm[:, 0]
        np.testing.assert_allclose(g, float(d.servo_gain), rtol=1e-6)
        np.testing.assert_allclose(np.asarray(sys.actuator_biasprm[:, 1]) / m.actuator_biasprm[:, 1], g, rtol=1e-6)
    for f in ("clearance", "friction", "grasp_tilt", "servo_gain"):
        assert np.std([float(getattr(d, f)) for d in draws]) > 0, f
    # The part itself is not resized.
    leg = m.geom("part_leg").id
    assert max(np.abs(np.asarray(s.geom_size[leg]) - np.asarray(env.sys.geom_size[leg])).max() for s in sys_v) == 0


@pytest.mark.parametrize("name", ["condenser", "hdmi"])
def test_each_task_draws_its_own_fixture(name):
    env = envs.load(name, config_overrides={"uncertainty.clearance_range": (0.0003, 0.0009)})
    ids = [env.mj_model.geom(g).id for g in env.config.scene.fixture_boxes()]
    sizes = np.stack([np.asarray(env.cell_sys(d).geom_size)[ids] for d in _draws(env, 3)])
    assert np.ptp(sizes, axis=0).max() > 1e-5


def test_the_nominal_cell_changes_nothing():
    """Zero widths: no draw reaches the model (the same object), the beliefs are exact, and
    the reset of a nominal env equals that of an env built before uncertainty existed (its
    start, noise and sensor zero draws are unchanged)."""
    env = envs.load("l_insertion")
    assert env.config.uncertainty.nominal and env.cell_sys(unc.CellDraw.of_scene(env.config.scene)) is env.sys
    s = jax.jit(env.reset)(jax.random.PRNGKey(3))
    assert float(jnp.abs(s.pipeline_state.calib.fixture).max()) == 0 == float(jnp.abs(s.pipeline_state.calib.bias).max())
    np.testing.assert_array_equal(np.asarray(env.privileged(s.pipeline_state)), np.zeros(unc.PRIVILEGED_SIZE))
    # Every named distribution exists for every task; robust differs from nominal.
    for name in envs.names():
        assert envs.get_uncertainty(name, "nominal").nominal and not envs.get_uncertainty(name, "robust").nominal
    with pytest.raises(ValueError, match="uncertainty"):
        envs.get_uncertainty("l_insertion", "harsh")


def test_every_episode_draws_its_own_cell_and_the_privileged_vector_reads_it():
    env = envs.load("l_insertion", config_overrides={"uncertainty": dataclasses.asdict(WIDE),
                                                      "ft_noise_std": (0.0, 0.0)})
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 6))
    ps = s.pipeline_state
    for leaf in (ps.cell.clearance, ps.cell.friction, ps.calib.fixture[:, 0], ps.calib.bias[:, 2]):
        assert np.std(np.asarray(leaf)) > 0
    priv = np.asarray(jax.vmap(env.privileged)(ps))
    assert priv.shape == (6, unc.PRIVILEGED_SIZE) and np.abs(priv).max() <= 1 + 1e-5
    np.testing.assert_allclose(priv[:, 0], np.asarray(ps.calib.fixture[:, 0]) / 0.002, rtol=1e-5)
    np.testing.assert_allclose(priv[:, 9], (np.asarray(ps.cell.clearance) - 0.0008) / 0.0002, rtol=1e-4, atol=1e-5)
    # Old configs (separate bias and fixture ranges) read back into the uncertainty.
    from hybrid_assembly.envs.insertion import InsertionConfig

    from hybrid_assembly import configs

    old = configs.to_dict(envs.default_config("l_insertion"))
    del old["uncertainty"]
    old.update(ft_bias_range=[0.5, 0.02], fixture_error_range=[0.001, 0.01])
    cfg = configs.from_dict(InsertionConfig, old)
    assert cfg.uncertainty == unc.Uncertainty(fixture_xy=(0.001, 0.001), fixture_yaw=0.01, ft_bias=(0.5, 0.02))
    with pytest.raises(ValueError, match="range"):
        unc.Uncertainty(friction_range=(0.5, 0.2))


def test_hdmis_lateral_budget_needs_the_lead_in_and_fits_it():
    """HDMI's robust errors across the port (fixture belief, grasp offset, yaw at the tip's
    corner, tilt at its end) add to more than the channel's clearance a side, so a blind
    policy meets the chamfer, and to no more than the lead-in catches, so it can slide in."""
    from hybrid_assembly.envs.hdmi import task as hdmi

    u, sc = hdmi.ROBUST, hdmi.HDMIScene()
    corner = np.hypot(sc.tip_thickness, sc.tip_width) / 2
    worst = max(u.fixture_xy) + max(u.grasp_pos[:2]) + u.fixture_yaw * corner + np.tan(u.grasp_tilt) * sc.tip_length
    assert sc.clearance / 2 < worst <= sc.lead_in + sc.clearance / 2
