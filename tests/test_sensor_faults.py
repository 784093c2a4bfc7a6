"""Sensor faults: the jnp checks (shared by the MJX env and deployment) and the env's injection."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybrid_assembly import envs
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.robot import sensor_faults as sf

CFG = sf.SensorGuardConfig()
_check = jax.jit(lambda gs, q, qd, w, fresh, q_sent, q_before: sf.guard_check(CFG, gs, q, qd, w, fresh, q_sent, q_before))

Q0 = np.array([0.1, -1.2, 1.4, -1.8, -1.57, 0.0], np.float32)
W0 = np.array([1.0, -2.0, 3.0, 0.1, 0.0, -0.1], np.float32)


def _run(readings):
    """Feed ``(q, qd, wrench, fresh, q_sent, q_before)`` tuples through the checks from a clean start."""
    gs, outs = sf.GuardState.start(Q0, W0), []
    for r in readings:
        out = _check(gs, *r)
        gs = out.state
        outs.append(out)
    return outs


def _moving(n, dq=1e-4, joint=None):
    """``n`` ticks of live readings following commands that move (every joint, or ``joint``)."""
    rows, q_before = [], Q0.copy()
    for k in range(1, n + 1):
        step = np.zeros(6, np.float32)
        step[slice(None) if joint is None else joint] = dq
        q_sent = q_before + step
        rows.append((q_sent.copy(), np.zeros(6, np.float32), W0 + 0.01 * k, True, q_sent, q_before.copy()))
        q_before = q_sent
    return rows


def test_clean_readings_pass_through_unchanged():
    rows = _moving(30)
    for r, out in zip(rows, _run(rows)):
        assert int(out.code) == 0 and int(out.stop) == 0
        np.testing.assert_array_equal(out.q, r[0])
        np.testing.assert_array_equal(out.wrench, r[2])


def test_non_finite_reading_stops_with_the_last_good_readings():
    rows = _moving(5)
    q, qd, w, fresh, q_sent, q_before = rows[-1]
    rows[-1] = (q, qd, np.where(np.arange(6) == 2, np.nan, w).astype(np.float32), fresh, q_sent, q_before)
    outs = _run(rows)
    last = outs[-1]
    assert int(last.stop) == sf.STOP_REASONS.index("nonfinite") and int(last.code) & sf.CODES["nonfinite"]
    np.testing.assert_array_equal(last.wrench, rows[-2][2])  # the last good reading, finite
    np.testing.assert_array_equal(last.q, rows[-2][0])
    assert np.all(np.asarray(last.qd) == 0)


def test_dropout_is_held_then_stops():
    rows = _moving(3)
    q, qd, w, _, q_sent, q_before = rows[-1]
    stale = [(q, qd, w, False, q_sent, q_sent)] * (CFG.max_stale_ticks + 1)
    outs = _run(rows + stale)
    held = outs[3:3 + CFG.max_stale_ticks]
    assert all(int(o.stop) == 0 and int(o.code) == sf.CODES["stale"] for o in held)
    np.testing.assert_array_equal(held[-1].wrench, w)
    assert int(outs[-1].stop) == sf.STOP_REASONS.index("stale") and int(outs[-1].state.stale) == CFG.max_stale_ticks + 1
    # A fresh reading ends the dropout: the count starts again.
    recovered = _run(rows + stale[:2] + _moving(1))
    assert int(recovered[-1].state.stale) == 0 and int(recovered[-1].stop) == 0


def test_a_one_tick_spike_is_rejected_and_a_lasting_jump_believed():
    rows = _moving(3)
    q, qd, w, fresh, q_sent, q_before = rows[-1]
    jump = (w + np.array([200.0, 0, 0, 0, 0, 0], np.float32)).astype(np.float32)
    one = _run(rows + [(q, qd, jump, fresh, q_sent, q_before), rows[-1]])
    assert int(one[3].code) == sf.CODES["spike"] and int(one[3].stop) == 0
    np.testing.assert_array_equal(one[3].wrench, w)  # replaced by the last good reading
    np.testing.assert_array_equal(one[4].wrench, w)
    lasting = _run(rows + [(q, qd, jump, fresh, q_sent, q_before)] * (CFG.max_spike_ticks + 1))
    for o in lasting[3:3 + CFG.max_spike_ticks]:
        np.testing.assert_array_equal(o.wrench, w)
    np.testing.assert_array_equal(lasting[-1].wrench, jump)  # persisted: believed
    assert int(lasting[-1].state.spike) == 0 and int(lasting[-1].state.counts[1]) == CFG.max_spike_ticks + 1


def test_a_frozen_joint_stops_only_while_its_commands_move():
    n = CFG.max_frozen_ticks + 2
    rows = []
    for q, qd, w, fresh, q_sent, q_before in _moving(n):
        q = q.copy()
        q[2] = Q0[2]  # joint 2's encoder stopped at the start
        rows.append((q, qd, w, fresh, q_sent, q_before))
    outs = _run(rows)
    stops = [int(o.stop) for o in outs]
    first = stops.index(sf.STOP_REASONS.index("frozen"))
    assert first == CFG.max_frozen_ticks and int(outs[first].code) & sf.CODES["joints"]
    assert int(outs[first].state.frozen[2]) == CFG.max_frozen_ticks + 1
    # A joint that is not commanded to move may read the same value for ever.
    still = _run(_moving(3 * CFG.max_frozen_ticks, joint=0))
    assert all(int(o.stop) == 0 for o in still)


def test_a_joint_lagging_its_command_stops():
    rows = _moving(2)
    q, qd, w, fresh, q_sent, q_before = rows[-1]
    far = q_sent + np.array([0, 0, 0, CFG.max_joint_lag + 0.01, 0, 0], np.float32)
    out = _run(rows + [(q, qd, w, fresh, far.astype(np.float32), q_sent)])[-1]
    assert int(out.stop) == sf.STOP_REASONS.index("lag") and float(out.lag) == pytest.approx(CFG.max_joint_lag + 0.01)


def test_injection_draws_each_fault():
    cfg = sf.SensorFaultConfig(dropout_prob=0.3, dropout_ticks=3, spike_prob=0.3, nan_prob=0.05, freeze_prob=1.0,
                               spike_force=100.0, spike_torque=5.0)
    fs = sf.FaultState.start(cfg, jax.random.PRNGKey(0), Q0, np.zeros(6), W0, 200)
    fs = fs.replace(freeze_joint=jnp.asarray(1, jnp.int32), freeze_tick=jnp.asarray(10, jnp.int32))
    inject = jax.jit(lambda fs, k, q: sf.inject(cfg, fs, k, q, jnp.zeros(6), W0))
    fresh, spikes, nans, frozen = [], 0, 0, []
    q_last = None
    for k in range(200):
        q_true = Q0 + 1e-3 * k
        fs, q, _, w, f = inject(fs, jax.random.PRNGKey(k + 1), q_true)
        f, w, q = bool(f), np.asarray(w), np.asarray(q)
        fresh.append(f)
        if not f:  # a dropout repeats the last delivered readings
            np.testing.assert_array_equal(q, q_last)
        elif np.any(np.isnan(w)):
            nans += 1
        elif np.linalg.norm(w[:3] - W0[:3]) > 1.0:
            assert np.linalg.norm(w[:3] - W0[:3]) == pytest.approx(100.0, rel=1e-4)
            spikes += 1
        if f and k >= 10:
            frozen.append(q[1])
        q_last = q
    runs = np.diff(np.flatnonzero(np.diff(np.r_[1, np.asarray(fresh, int), 1]) != 0))[::2]
    # Dropouts of 3 ticks (back-to-back ones join; the last may be cut by the end of the record).
    assert len(runs) > 5 and np.all(runs[:-1] % 3 == 0)
    assert spikes > 10 and nans > 2
    assert len(set(frozen)) == 1 and frozen[0] == pytest.approx(Q0[1] + 1e-2)  # joint 1 froze at tick 10


@pytest.mark.slow  # CI time (about a minute of MJX compilation on 2 cores)
def test_env_faults_end_in_defined_reactions():
    """In the MJX env, each injected fault ends in its reaction: a NaN reading stops, spikes are
    rejected (no fail-safe trip), short dropouts are held, long ones stop, a frozen encoder
    stops; commands and state stay finite throughout."""
    env = envs.load("l_insertion", config_overrides={
        "sensor_faults.dropout_prob": 0.01, "sensor_faults.spike_prob": 0.02, "sensor_faults.nan_prob": 0.001,
        "sensor_faults.freeze_prob": 0.0, "sensor_faults.dropout_ticks": 2, "ft_noise_std": (0.0, 0.0)})
    assert env.metric_keys[-2:] == ("sensor_code", "sensor_stop")
    n = 8
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
    fs = state.pipeline_state.faults
    # Per env: which fault it sees (rows: dropout, spike, NaN probabilities per tick).
    rates = np.array([[0, 0, 0.02], [0, 0, 0.02], [0, 0.05, 0], [0, 0.05, 0],
                      [0.02, 0, 0], [0.02, 0, 0], [0, 0, 0], [0, 0, 0]], np.float32)
    ticks = np.array([2, 2, 2, 2, 2, 12, 2, 2], np.int32)
    freeze = np.array([-1, -1, -1, -1, -1, -1, 1, 2], np.int32)  # shoulder lift, elbow: they move on the approach
    fs = fs.replace(rates=jnp.asarray(rates), dropout_ticks=jnp.asarray(ticks), freeze_joint=jnp.asarray(freeze),
                    freeze_tick=jnp.full(n, 25, jnp.int32))
    state = state.replace(pipeline_state=state.pipeline_state.replace(faults=fs))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, None)))
    action = action_spaces.nominal_action(env.action_space, s=1.0)
    codes, stop_step = np.zeros(n, int), np.full(n, -1)
    violations = 0.0
    for i in range(12):
        state = step(state, action)
        live = stop_step < 0
        codes |= np.where(live, np.asarray(state.metrics["sensor_code"]).astype(int), 0)
        violations += float(np.sum(np.asarray(state.metrics["force_violation"]) * live))
        stop_step = np.where(live & (np.asarray(state.metrics["sensor_stop"]) > 0), i, stop_step)
        assert np.all(np.isfinite(np.asarray(state.pipeline_state.data.ctrl)))
        assert np.all(np.isfinite(np.asarray(state.pipeline_state.data.qpos)))
    fs = state.pipeline_state.faults
    reason = [sf.STOP_REASONS[r] for r in np.asarray(fs.reason)]
    counts = np.asarray(fs.guard.counts)
    assert violations == 0  # no spike reached the force fail-safe
    assert reason[:2] == ["nonfinite"] * 2 and np.all(codes[:2] & sf.CODES["nonfinite"])
    assert reason[2:4] == [""] * 2 and np.all(counts[2:4, 1] > 5) and np.all(codes[2:4] & sf.CODES["spike"])
    assert reason[4] == "" and counts[4, 0] > 0  # short dropouts held
    assert reason[5] == "stale" and codes[5] & sf.CODES["stale"]  # a 24 ms one stops
    assert reason[6:8] == ["frozen"] * 2 and np.all(codes[6:8] & sf.CODES["joints"])
    assert np.all(np.asarray(state.done)[[0, 1, 5, 6, 7]] > 0)  # every stop ended its episode
