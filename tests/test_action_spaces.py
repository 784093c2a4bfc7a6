import jax.numpy as jnp
import numpy as np
import pytest

from hybrid_assembly.robot import action_spaces as A


@pytest.mark.parametrize("name,size", [("P-9", 9), ("P-14", 14), ("P-19", 19), ("P-24", 24)])
def test_sizes(name, size):
    assert A.get_action_space(name).size == size


def test_unknown_space():
    with pytest.raises(ValueError, match="P-14"):
        A.get_action_space("P-15")


def test_mapping_ranges():
    r = A.GainRanges()
    sp = A.get_action_space("P-14")
    g0 = A.action_to_gains(sp, r, jnp.zeros(14))
    np.testing.assert_allclose(g0.kp_pos, r.pd_base)
    np.testing.assert_allclose(g0.kp_force, r.pi_base, rtol=1e-6)
    np.testing.assert_allclose(g0.s, 0.5)
    np.testing.assert_allclose(g0.a_p, 0.0)
    g1 = A.action_to_gains(sp, r, jnp.ones(14))
    np.testing.assert_allclose(g1.kp_pos, np.asarray(r.pd_base) * r.pd_range, rtol=1e-6)
    np.testing.assert_allclose(g1.kp_force, np.asarray(r.pi_base) * r.pi_range, rtol=1e-6)
    np.testing.assert_allclose(g1.s, 1.0)
    np.testing.assert_allclose(g1.a_p, r.pose_scale)
    gm = A.action_to_gains(sp, r, -jnp.ones(14) * 3.0)  # clipped to -1
    np.testing.assert_allclose(gm.kp_pos, np.asarray(r.pd_base) / r.pd_range, rtol=1e-6)
    np.testing.assert_allclose(gm.s, 0.0)
    # Paper relations: K_d = 2 sqrt(K_p), K_i = 0.01 K_p. With K_p = 10: K_d = 6.3246.
    np.testing.assert_allclose(g0.kd_pos, 2 * np.sqrt(10.0), rtol=1e-6)
    np.testing.assert_allclose(g0.ki_force, 0.01 * np.asarray(r.pi_base), rtol=1e-6)


def test_shared_and_per_axis_blocks():
    r = A.GainRanges()
    # P-19: per-axis PD and PI, one shared S. Layout [a_p 6, pd 6, pi 6, s 1].
    a = jnp.concatenate([jnp.zeros(6), jnp.linspace(-1, 1, 6), jnp.zeros(6), jnp.array([1.0])])
    g = A.action_to_gains(A.get_action_space("P-19"), r, a)
    np.testing.assert_allclose(g.kp_pos, np.asarray(r.pd_base) * r.pd_range ** np.linspace(-1, 1, 6), rtol=1e-5)
    np.testing.assert_allclose(g.s, np.ones(6))
    # P-9: everything shared.
    g9 = A.action_to_gains(A.get_action_space("P-9"), r, jnp.array([0, 0, 0, 0, 0, 0, 1.0, -1.0, -1.0]))
    np.testing.assert_allclose(g9.kp_pos, np.full(6, r.pd_base[0] * r.pd_range), rtol=1e-6)
    np.testing.assert_allclose(g9.s, 0.0)


def test_wrong_action_size():
    with pytest.raises(ValueError, match="size 14"):
        A.action_to_gains(A.get_action_space("P-14"), A.GainRanges(), jnp.zeros(9))


def test_nominal_action():
    sp = A.get_action_space("P-24")
    a = A.nominal_action(sp, s=0.75, pd=0.5)
    g = A.action_to_gains(sp, A.GainRanges(), a)
    np.testing.assert_allclose(g.s, 0.75)
    np.testing.assert_allclose(g.kp_pos, 10.0 * 4.0**0.5, rtol=1e-6)
    with pytest.raises(ValueError):
        A.nominal_action(sp, s=1.5)
    # One selection per axis (P-14 has six): position across, a force-position mix along z.
    p14 = A.get_action_space("P-14")
    g = A.action_to_gains(p14, A.GainRanges(), A.nominal_action(p14, s=(1, 1, 0.5, 1, 1, 1), pi=1.0))
    np.testing.assert_allclose(g.s, [1, 1, 0.5, 1, 1, 1])
    np.testing.assert_allclose(g.kp_pos, 10.0, rtol=1e-6)
    with pytest.raises(ValueError, match="one value or 6"):
        A.nominal_action(p14, s=(1, 0.5))
    with pytest.raises(ValueError, match="one value or 1"):
        A.nominal_action(A.get_action_space("P-9"), s=(1, 1, 1, 1, 1, 1))
