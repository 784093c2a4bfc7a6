import jax.numpy as jnp
import numpy as np

from hybrid_assembly.robot import controller as C
from hybrid_assembly.robot.action_spaces import ControllerGains

DT = 0.002  # the 500 Hz tick (the env passes its scene's timestep)


def control_step(*args):
    return C.control_step(*args, DT)


def _gains(kp=4.0, kpf=0.002, s=1.0, a_p=0.0):
    return ControllerGains(a_p=jnp.full(6, a_p), kp_pos=jnp.full(6, kp), kp_force=jnp.full(6, kpf), s=jnp.full(6, s))


def test_pd_on_pose_hand_worked():
    cfg = C.ControllerConfig()
    p = jnp.zeros(6)
    st = C.init_state(p)
    p_target = jnp.array([0.01, 0, 0, 0, 0, 0])
    p_dot = jnp.array([0.001, 0, 0, 0, 0, 0])
    # K_p = 4, K_d = 2 sqrt(4) = 4: delta_x = 4 * 0.01 - 4 * 0.001 = 0.036 m/s.
    st2, delta = control_step(cfg, _gains(), st, p_target, p, p_dot, jnp.zeros(6), jnp.zeros(6))
    np.testing.assert_allclose(delta[0], 0.036, rtol=1e-6)
    np.testing.assert_allclose(delta[1:], 0.0, atol=1e-9)
    np.testing.assert_allclose(st2.p_cmd[0], 0.036 * 0.002, rtol=1e-6)


def test_pi_on_force_hand_worked():
    cfg = C.ControllerConfig()
    st = C.init_state(jnp.zeros(6))
    f = jnp.array([0, 0, 5.0, 0, 0, 0])  # the part pushes 5 N up into something, f_g = 0: f_e = -5
    # s = 0 (pure force): tick 1: I = -5 * 0.002 = -0.01 N s, u = 0.002 * -5 + 0.00002 * -0.01 m/s:
    # the loop moves the part down, away from what it pushes against.
    st, d1 = control_step(cfg, _gains(s=0.0), st, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    np.testing.assert_allclose(d1[2], -0.010 - 2e-7, rtol=1e-6)
    # tick 2: I = -0.02 N s.
    st, d2 = control_step(cfg, _gains(s=0.0), st, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    np.testing.assert_allclose(d2[2], -0.010 - 4e-7, rtol=1e-6)
    np.testing.assert_allclose(st.f_int[2], -0.02, rtol=1e-6)


def test_integral_only_where_the_force_loop_acts():
    cfg = C.ControllerConfig()
    st = C.init_state(jnp.zeros(6))
    f = jnp.full(6, 5.0)
    g = ControllerGains(a_p=jnp.zeros(6), kp_pos=jnp.full(6, 4.0), kp_force=jnp.full(6, 0.002),
                        s=jnp.array([1.0, 0.75, 0.5, 0.25, 0.0, 1.0]))
    st, _ = control_step(cfg, g, st, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    # I += (1 - s) f_e dt: a position-controlled axis (s = 1) winds nothing up.
    np.testing.assert_allclose(st.f_int, -5.0 * 0.002 * np.array([0.0, 0.25, 0.5, 0.75, 1.0, 0.0]), rtol=1e-6)


def test_selection_blends_the_two_loops():
    cfg = C.ControllerConfig(int_limit=(0.0,) * 6)  # no integral: its (1 - s) share is not linear in s
    st = C.init_state(jnp.zeros(6))
    p_target = jnp.array([0.01, 0, 0, 0, 0, 0])
    f = jnp.array([5.0, 0, 0, 0, 0, 0])
    _, d_pos = control_step(cfg, _gains(s=1.0), st, p_target, jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    _, d_frc = control_step(cfg, _gains(s=0.0), st, p_target, jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    _, d_mix = control_step(cfg, _gains(s=0.25), st, p_target, jnp.zeros(6), jnp.zeros(6), f, jnp.zeros(6))
    np.testing.assert_allclose(d_mix, 0.25 * d_pos + 0.75 * d_frc, rtol=1e-5, atol=1e-9)


def test_twist_scaled_as_a_whole_and_lead_clipped():
    cfg = C.ControllerConfig()
    st = C.init_state(jnp.zeros(6))
    # K_p = 100 on a 10 mm x / 5 mm z error asks 1.0 / 0.5 m/s; the 0.05 m/s limit scales both by 1/20.
    p_target = jnp.array([0.01, 0, 0.005, 0, 0, 0])
    _, delta = control_step(cfg, _gains(kp=100.0), st, p_target, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6),
                              jnp.zeros(6))
    np.testing.assert_allclose(np.asarray(delta)[[0, 2]], [0.05, 0.025], rtol=1e-5)
    # A command far ahead of the measured pose is pulled back to max_lead (1 mm, 4 mrad).
    st_far = C.ControllerState(p_cmd=jnp.array([0.02, 0, 0, 0, 0.1, 0]), f_int=jnp.zeros(6))
    st2, _ = control_step(cfg, _gains(kp=1.0), st_far, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6), jnp.zeros(6),
                            jnp.zeros(6))
    np.testing.assert_allclose(np.asarray(st2.p_cmd)[[0, 4]], [0.001, 0.004], rtol=1e-6)


def test_integral_clip():
    cfg = C.ControllerConfig(int_limit=(0.01,) * 6)
    st = C.init_state(jnp.zeros(6))
    for _ in range(5):  # -4 N * 2 ms = -0.008 N s per tick
        st, _ = control_step(cfg, _gains(s=0.0), st, jnp.zeros(6), jnp.zeros(6), jnp.zeros(6),
                               jnp.full(6, 4.0), jnp.zeros(6))
    np.testing.assert_allclose(st.f_int, -0.01)
