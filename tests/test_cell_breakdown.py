"""The per-factor breakdown of a rollout's success (experiments/cell_breakdown.py), on
synthetic episodes: no env is compiled here."""

from types import SimpleNamespace

import numpy as np

from hybrid_assembly.experiments import cell_breakdown as cb


def _final_state(n, rng):
    calib = SimpleNamespace(fixture=rng.uniform(-1, 1, (n, 3)) * [0.002, 0.00015, 0.004],
                            bias=rng.uniform(-1, 1, (n, 6)) * [2, 2, 2, 0.1, 0.1, 0.1])
    cell = SimpleNamespace(clearance=np.full(n, 0.0009), friction=rng.uniform(0.2, 0.6, n),
                           grasp_pos=np.zeros((n, 3)), grasp_tilt=np.zeros(n), servo_gain=np.ones(n))
    return SimpleNamespace(pipeline_state=SimpleNamespace(calib=calib, cell=cell))


def test_factors_are_read_in_readable_units():
    rng = np.random.default_rng(0)
    st = _final_state(10, rng)
    f = cb.factors(st)
    np.testing.assert_allclose(f["fixture x [mm]"], st.pipeline_state.calib.fixture[:, 0] * 1e3)
    np.testing.assert_allclose(f["F/T offset fz [N]"], st.pipeline_state.calib.bias[:, 2])
    np.testing.assert_allclose(f["clearance [mm]"], 0.9)
    assert all(v.shape == (10,) for v in f.values())


def test_thirds_show_the_factor_that_decides_and_skip_the_constant_ones():
    rng = np.random.default_rng(1)
    n = 300
    st = _final_state(n, rng)
    f = cb.factors(st)
    success = f["fixture x [mm]"] > -0.66  # seats unless the fixture is believed 0.66 mm or more in -x
    thirds = cb.by_thirds(f["fixture x [mm]"], success)
    assert [r["success"] for r in thirds][0] < 0.05 and thirds[1]["success"] > 0.9 and thirds[2]["success"] == 1.0
    assert sum(r["n"] for r in thirds) == n
    assert all(r["lo"] <= r["success"] <= r["hi"] for r in thirds)
    assert cb.by_thirds(f["clearance [mm]"], success) is None  # does not vary: no row
    res = {"action": "base gains", "starts": n, "episodes": [],
           "summary": {"success": float(success.mean()), "success_lo": 0.0, "success_hi": 1.0, "force_violation": 0.0},
           "factors": {k: t for k, v in f.items() if (t := cb.by_thirds(v, success))}}
    table = cb.format_table(res)
    rows = [line for line in table.splitlines() if line.startswith("| ") and "factor" not in line]
    assert rows[0].startswith("| fixture x [mm] |")  # the largest spread first
    assert "clearance" not in table


def test_lip_rule_pushes_only_a_part_held_on_the_lip():
    import jax.numpy as jnp
    import pytest

    from hybrid_assembly import envs
    from hybrid_assembly.envs import insertion as env_lib

    env_cfg = envs.default_config("l_insertion", "robust")
    rule = cb.LipRule()
    obs = np.zeros((4, 39), np.float32)
    # env 0: 2.4 mm above the goal, still, pressing 7 N down (the -x jam); env 1: the same but
    # moving at 5 mm/s (on its way); env 2: resting at the goal's height; env 3: held, but early.
    blk = env_lib.OBS_BLOCKS
    obs[:, blk["goal_pose"].start + 2] = [2.4e-3 / env_cfg.reward.p_max[2]] * 2 + [0.0, 2.4e-3 / env_cfg.reward.p_max[2]]
    obs[1, blk["twist"].start] = 5e-3 / env_cfg.obs_vel_scale[0]
    obs[:, blk["wrench"].start + 2] = -7.0 / env_cfg.reward.f_max[2]
    step = jnp.asarray([300, 300, 300, 50])
    a0 = jnp.zeros((4, 14))
    held = np.asarray(rule.held(jnp.asarray(obs), step, env_cfg))
    assert held.tolist() == [True, False, False, False]
    a = np.asarray(rule.act(a0, jnp.asarray(obs), step, env_cfg))
    assert a[0, 0] == 1.0 and a[0, 6] == -1.0 and np.count_nonzero(a[0]) == 2
    assert not np.any(a[1:])
    assert cb.LipRule.parse("zmin=1.0, fz=-2,after=50") == cb.LipRule(zmin=1.0, fz=-2.0, after=50)
    assert cb.LipRule.parse("") == cb.LipRule()
    with pytest.raises(ValueError, match="name=value"):
        cb.LipRule.parse("height=3")
    with pytest.raises(ValueError, match="takes a number"):
        cb.LipRule.parse("zmin=high")
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        cb.LipRule(push=2.0)


def test_a_constant_action_must_be_one_of_the_baselines():
    import pytest

    from hybrid_assembly.learning import train

    cfg = train.make_config("tiny", {}, task="hdmi", uncertainty="robust")
    with pytest.raises(ValueError, match="unknown action 'bogus'.*position but z 0.5"):
        cb.run(cfg, 3, action="bogus")
