import jax.numpy as jnp
import numpy as np

from hybrid_assembly import controller as C
from hybrid_assembly.action_spaces import ControllerGains


def _gains(kp=4.0, kpf=0.002, s=1.0, a_p=0.0):
    return ControllerGains(a_p=jnp.full(6, a_p), kp_pos=jnp.full(6, kp), kp_force=jnp.full(6, kpf), s=jnp.full(6, s))


def test_pd_on_pose_hand_worked():
    cfg = C.ControllerConfig()
    p = jnp.zeros(6)
    st = C.init_state(p)
    p_target = jnp.array([0.01, 0, 0, 0, 0, 0])
    p_dot = jnp.array([0.001, 0, 0, 0, 0, 0])
    # K_p = 4, K_d = 2 sqrt(4) = 4: delta_x = 4 * 0.01 - 4 * 0.001 = 0.036 m/s.
    st2, delta = C.control_step(cfg, _gains(), st, p_target, p, p_dot, jnp.zeros(6), jnp.zeros(6))
    np.testing.assert_allclose(delta[0], 0.036, rtol=1e-6)
    np.testing.assert_allclose(delta[1:], 0.0, atol=1e-9)
    np.testing.assert_allclose(st2.p_cmd[0], 0.036 * 0.002, rtol=1e-6)


def test_pi_on_force_hand_worked():
    cfg = C.ControllerConfig()
    st = C.init_state(jnp.zeros(6))
    f = jnp.array([0, 0, 5.0, 0, 0, 0])  # 5 N pushing the part up, f_g = 0: f_e = -5
    # s = 0 (pure force): tick 1: I = -5, u = 0.002 * -5 + 0.00002 * -5 = -0.0101 m/s.
    st, d1 = C.control_step(cfg, _gains(s=0.0), st, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    np.testing.assert_allclose(d1[2], -0.0101, rtol=1e-6)
    # tick 2: I = -10: u = -0.01 - 0.0002 = -0.0102.
    st, d2 = C.control_step(cfg, _gains(s=0.0), st, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    np.testing.assert_allclose(d2[2], -0.0102, rtol=1e-6)
    np.testing.assert_allclose(st.f_int[2], -10.0)


def test_selection_blends_the_two_loops():
    cfg = C.ControllerConfig()
    st = C.init_state(jnp.zeros(6))
    p_target = jnp.array([0.01, 0, 0, 0, 0, 0])
    f = jnp.array([5.0, 0, 0, 0, 0, 0])
    _, d_pos = C.control_step(cfg, _gains(s=1.0), st, p_target, jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    _, d_frc = C.control_step(cfg, _gains(s=0.0), st, p_target, jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    _, d_mix = C.control_step(cfg, _gains(s=0.25), st, p_target, jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    np.testing.assert_allclose(d_mix, 0.25 * d_pos + 0.75 * d_frc, rtol=1e-5, atol=1e-9)


def test_twist_scaled_as_a_whole_and_lead_clipped():
    cfg = C.ControllerConfig()
    st = C.init_state(jnp.zeros(6))
    # K_p = 100 on a 10 mm x / 5 mm z error asks 1.0 / 0.5 m/s; the 0.05 m/s limit scales both by 1/20.
    p_target = jnp.array([0.01, 0, 0.005, 0, 0, 0])
    _, delta = C.control_step(cfg, _gains(kp=100.0), st, p_target, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6),
                              jnp.zeros(6))
    np.testing.assert_allclose(np.asarray(delta)[[0, 2]], [0.05, 0.025], rtol=1e-5)
    # A command far ahead of the measured pose is pulled back to max_lead (5 mm).
    st_far = C.ControllerState(p_cmd=jnp.array([0.02, 0, 0, 0, 0, 0]), f_int=jnp.zeros(6))
    st2, _ = C.control_step(cfg, _gains(kp=1.0), st_far, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6), jnp.zeros(6),
                            jnp.zeros(6))
    np.testing.assert_allclose(st2.p_cmd[0], 0.005, rtol=1e-6)


def test_integral_clip():
    cfg = C.ControllerConfig(int_limit=(10.0,) * 6)
    st = C.init_state(jnp.zeros(6))
    for _ in range(5):
        st, _ = C.control_step(cfg, _gains(s=0.0), st, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6),
                               jnp.full(6, 4.0), jnp.zeros(6))
    np.testing.assert_allclose(st.f_int, -10.0)
