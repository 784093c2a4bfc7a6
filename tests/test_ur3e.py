import mujoco
import numpy as np
from hybrid_assembly.envs.l_insertion import scene

from hybrid_assembly.robot import ur3e


def test_mjcf_chain_matches_dh_table():
    m = scene.build_model()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 6)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        t = ur3e.forward_kinematics(q)
        np.testing.assert_allclose(d.site("flange").xpos, t[:3, 3], atol=1e-9)
        np.testing.assert_allclose(d.site("flange").xmat.reshape(3, 3), t[:3, :3], atol=1e-9)


def test_ur_zero_and_sign():
    # q = 0: the arm stretched along -x of the base: x = a2 + a3, y = -(d4 + d6), z = d1 - d5.
    t = ur3e.forward_kinematics(np.zeros(6))
    np.testing.assert_allclose(t[:3, 3], [-0.24355 - 0.2132, -(0.13105 + 0.0921), 0.15185 - 0.08535], atol=1e-9)
    # +90 deg on the shoulder pan turns that reach from -x to -y (counter-clockwise seen from above).
    t90 = ur3e.forward_kinematics(np.array([np.pi / 2, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(t90[:2, 3], [0.13105 + 0.0921, -0.24355 - 0.2132], atol=1e-9)


def test_masses_limits_and_sensors():
    m = scene.build_model()
    link_mass = [m.body(n).mass[0] for n in ur3e.LINK_NAMES]
    np.testing.assert_allclose(link_mass, ur3e.LINK_MASS)
    np.testing.assert_allclose(np.rad2deg(ur3e.SPEED_LIMIT), [180, 180, 180, 360, 360, 360])
    assert m.nu == 6 and all(m.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED for i in range(6))
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], ur3e.TORQUE_LIMIT)
    assert {m.sensor(i).name for i in range(m.nsensor)} == {"ft_force", "ft_torque"}
    assert m.site_bodyid[m.site("flange").id] == m.body("tool").id
    # The arm links never collide: only explicit part-vs-fixture pairs do.
    assert (m.geom_contype == 0).all() and (m.geom_conaffinity == 0).all()
    assert m.npair == len(scene.CONTACT_PAIRS)
