"""MJX and native CPU MuJoCo agree on the same scene, state and servo targets."""

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx


@pytest.mark.parametrize("case", ["free", "pressed"])
def test_mjx_matches_cpu_mujoco(env, case):
    m = env.mj_model
    if case == "free":  # moving in free space above the fixture
        q0 = env.solve_ik_cpu(np.array([-0.01, 0, 0.04, 0, 0.12, 0]))
        qc = env.solve_ik_cpu(np.array([-0.005, 0, 0.035, 0, 0.14, 0]), q0)
    else:  # seated and pushed 0.5 mm into the floor: contacts and a wrench on the sensor
        q0 = env.solve_ik_cpu(np.zeros(6))
        qc = env.solve_ik_cpu(np.array([0, 0, -0.0005, 0, 0, 0]), q0)
    d = mujoco.MjData(m)
    d.qpos[:], d.ctrl[:] = q0, qc
    mujoco.mj_forward(m, d)
    dx = mjx.put_data(m, d)
    dx = jax.jit(lambda d: jax.lax.fori_loop(0, 100, lambda i, d: mjx.step(env.sys, d), d))(dx)
    for _ in range(100):  # 0.2 s at 2 ms
        mujoco.mj_step(m, d)
    # Tolerances: float32 MJX vs float64 MuJoCo over 100 steps.
    np.testing.assert_allclose(np.asarray(dx.qpos), d.qpos, atol=1e-4)
    np.testing.assert_allclose(np.asarray(dx.site_xpos[m.site("part").id]), d.site("part").xpos, atol=2e-5)
    np.testing.assert_allclose(np.asarray(dx.sensordata), d.sensordata, atol=0.1)
    if case == "pressed":
        assert d.ncon > 0 and abs(d.sensordata[2]) > 1.0  # really in contact
