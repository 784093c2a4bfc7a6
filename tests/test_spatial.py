import jax.numpy as jnp
import numpy as np

from hybrid_assembly.robot import spatial


def test_euler_round_trip_and_convention():
    rpy = jnp.array([0.1, -0.3, 0.7])
    r = spatial.euler_to_mat(rpy)
    np.testing.assert_allclose(spatial.mat_to_euler(r), rpy, atol=1e-6)
    # R = Rz(psi) Ry(theta) Rx(phi): a pure theta rotates +z towards +x.
    r_theta = np.asarray(spatial.euler_to_mat(jnp.array([0.0, np.pi / 2, 0.0])))
    np.testing.assert_allclose(r_theta @ [0, 0, 1], [1, 0, 0], atol=1e-6)


def test_rotvec_from_mat():
    axis = np.array([1.0, 2.0, -1.0]) / np.sqrt(6)
    r = spatial.euler_to_mat(jnp.zeros(3))
    np.testing.assert_allclose(spatial.rotvec_from_mat(r), 0.0, atol=1e-7)
    # 0.3 rad about ``axis`` via Rodrigues.
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rm = np.eye(3) + np.sin(0.3) * k + (1 - np.cos(0.3)) * k @ k
    np.testing.assert_allclose(spatial.rotvec_from_mat(jnp.asarray(rm, jnp.float32)), 0.3 * axis, atol=1e-5)


def test_pose_error_wraps_angles():
    e = spatial.pose_error(jnp.array([0.01, 0, 0, 0, 0, 3.1]), jnp.array([0, 0, 0, 0, 0, -3.1]))
    np.testing.assert_allclose(e[0], 0.01, atol=1e-7)
    np.testing.assert_allclose(e[5], 6.2 - 2 * np.pi, atol=1e-5)  # short way round
