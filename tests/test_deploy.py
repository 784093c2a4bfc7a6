"""Deployment wrapper: parity with the MJX env, bundle refusal, safety, ur-rtde command stream, CLI."""

import dataclasses
import json

import jax
import numpy as np
import pytest
from hybrid_assembly.envs import insertion

from hybrid_assembly import cli, envs
from hybrid_assembly.deployment import bundle, deploy, reports, robots
from hybrid_assembly.imitation import guidance


@pytest.fixture(scope="module")
def tiny_bundle(full_run, tmp_path_factory):
    run_dir, _ = full_run
    out = bundle.export_run(run_dir / "full", tmp_path_factory.mktemp("bundle") / "b", log=lambda s: None)
    return out, bundle.load(out)


@pytest.fixture(scope="module")
def deployer(tiny_bundle):
    return deploy.Deployer(tiny_bundle[1])


def test_parity_with_the_mjx_env(tiny_bundle, deployer):
    """One seeded state through the MJX env and through the CPU wrapper: observation, action,
    controller output and joint targets agree (MJX vs native MuJoCo physics over 25 ticks)."""
    b = tiny_bundle[1]
    cfg = dataclasses.replace(b.world_config, ft_noise_std=(0.0, 0.0))
    genv = guidance.GuidedEnv(envs.load("l_insertion", config=cfg), b.framework, policy=b.skill,
                              subgoal_every=b.subgoal_every, lead=b.meta["lead"])
    step = jax.jit(genv.step)
    s0 = jax.jit(genv.reset)(jax.random.PRNGKey(4))
    a0 = b.act(s0.obs)
    s1 = step(s0, a0)
    s2 = step(s1, b.act(s1.obs))
    log = deployer.run_episode(np.asarray(s0.pipeline_state.data.qpos), max_steps=2)
    # Tolerances: MJX computes in float32, the wrapper's native MuJoCo kinematics in float64; the
    # skill network amplifies pose differences (its y/phi/psi inputs are scaled by 1/1e-3).
    ps0 = s0.pipeline_state
    p0 = insertion.measure_state(genv.unwrapped, s0).p
    np.testing.assert_allclose(log.pose[0], p0, atol=1e-6)  # m / rad
    np.testing.assert_allclose(log.target[0], ps0.target, atol=2e-5)
    np.testing.assert_allclose(log.obs[0], s0.obs, atol=1e-3)
    np.testing.assert_allclose(log.action[0], a0, atol=1e-3)
    np.testing.assert_allclose(log.p_cmd[0], s1.pipeline_state.tick.ctrl.p_cmd, atol=5e-5)
    np.testing.assert_allclose(log.q_targets[24], s1.pipeline_state.tick.q_target, atol=1e-4)  # rad
    np.testing.assert_allclose(log.obs[1], s1.obs, atol=3e-3)
    np.testing.assert_allclose(log.q_targets[49], s2.pipeline_state.tick.q_target, atol=2e-4)
    assert log.q_targets.shape == (50, 6)
    assert np.abs(log.q_targets[49] - log.q_targets[0]).max() > 1e-4  # the arm moved


def test_mismatched_bundles_are_refused(tiny_bundle):
    b = tiny_bundle[1]
    with pytest.raises(bundle.BundleError, match="action space: bundle P-14, wrapper P-9"):
        deploy.check_bundle(b, deploy.DeployConfig(action_space="P-9"))
    with pytest.raises(bundle.BundleError, match=r"controller ranges differ in \['pd_range'\]"):
        deploy.check_bundle(b, deploy.DeployConfig(gains=dataclasses.replace(deploy.DeployConfig().gains, pd_range=2.0)))
    with pytest.raises(bundle.BundleError, match="policy rate: bundle 25 Hz"):
        deploy.check_bundle(b.replace(meta={**b.meta, "env": {**b.meta["env"], "n_substeps": 20}}), deploy.DeployConfig())
    with pytest.raises(bundle.BundleError, match="robot model"):
        deploy.check_bundle(b, deploy.DeployConfig(model_sha256="0" * 64))
    # A policy of another task: refused by that task's deployment (it may only initialise training).
    with pytest.raises(bundle.BundleError, match="task: the bundle is a l_insertion policy, this cell is hdmi"):
        deploy.check_bundle(b, deploy.DeployConfig(task="hdmi"))
    deploy.check_bundle(b, deploy.DeployConfig(action_space="P-14", task="l_insertion"))  # the matching one passes


def test_hard_wrench_limit_stops_at_once(tiny_bundle):
    dep = deploy.Deployer(tiny_bundle[1], config=deploy.DeployConfig(hard_force_limit=1e-3))
    q0 = dep.env.solve_ik_cpu(np.asarray(dep.env.config.start_pose))
    log = dep.run_episode(q0, max_steps=10)
    assert log.summary["outcome"] == "hard_limit" and not log.summary["success"]
    assert log.failsafe[-1] & 8 and dep.robot.stopped
    assert len(log.q_targets) < 10 * 25


class _RecordingMuJoCo(robots.MuJoCoRobot):
    def __init__(self, model):
        super().__init__(model)
        self.q, self.qd, self.raw = [], [], []

    def _rec(self):
        self.q.append(self.data.qpos.copy()); self.qd.append(self.data.qvel.copy()); self.raw.append(self.read_wrench())

    def reset(self, q0):
        super().reset(q0)
        self._rec()

    def send_joint_targets(self, q):
        super().send_joint_targets(q)
        self._rec()


class _FakeRTDE:
    """Stand-in for rtde_control.RTDEControlInterface + rtde_receive.RTDEReceiveInterface that
    replays recorded readings (one per 2 ms cycle) and records every command."""

    def __init__(self, q, qd, tcp):
        self.q, self.qd, self.tcp, self.k = q, qd, tcp, 0
        self.calls = []
        # Faults to inject, by servo cycle: the robot's protective stop, an exception from the
        # interface (a lost connection), and slow cycles (seconds added to the clock).
        self.protective_at = self.raise_at = None
        self.slow_cycles, self.slow_s, self.now = set(), 0.0, 0.0

    def clock(self):
        return self.now

    def setTcp(self, pose):
        self.calls.append(("setTcp", list(pose)))

    def setPayload(self, mass, cog):
        self.calls.append(("setPayload", mass, list(cog)))

    def disconnect(self):
        self.calls.append(("disconnect",))

    def isProtectiveStopped(self):
        return self.protective_at is not None and self.k >= self.protective_at

    def isEmergencyStopped(self):
        return False

    def getSafetyStatusBits(self):
        return 1 | (4 if self.isProtectiveStopped() else 0)  # normal mode, + protective stop

    def moveJ(self, q, speed, accel):
        self.calls.append(("moveJ", list(q), speed, accel))

    def zeroFtSensor(self):
        self.calls.append(("zeroFtSensor",))

    def initPeriod(self):
        self.now += 0.002 + (self.slow_s if self.k in self.slow_cycles else 0.0)
        self.calls.append(("initPeriod",)); return self.k

    def waitPeriod(self, t):
        self.calls.append(("waitPeriod", t))

    def servoJ(self, q, v, a, t, lookahead, gain):
        self.calls.append(("servoJ", list(q), v, a, t, lookahead, gain)); self.k += 1

    def servoStop(self):
        self.calls.append(("servoStop",))

    def stopScript(self):
        self.calls.append(("stopScript",))

    def getActualQ(self):
        if self.raise_at is not None and self.k >= self.raise_at:
            raise RuntimeError("RTDE receive: connection lost")
        return list(self.q[self.k])

    def getActualQd(self):
        return list(self.qd[self.k])

    def getActualTCPForce(self):
        return list(self.tcp[self.k])

    def getTimestamp(self):
        return self.k * 0.002


def _recorded_stream(b, p0, steps=4):
    """A short MuJoCo episode from task pose ``p0`` and what the UR would report along it (the
    zeroed external wrench on the TCP in the base frame): ``(deployer, q0, log, q, qd, tcp)``."""
    sim = deploy.Deployer(b)
    rec = _RecordingMuJoCo(sim.env.mj_model)
    sim.robot = rec
    q0 = sim.start_joints(p0)
    ref = sim.run_episode(q0, max_steps=steps)
    zero = rec.raw[0]
    tcp = []
    for q, raw in zip(rec.q, rec.raw):
        r = sim.flange_rotation(q)
        z = raw - zero
        tcp.append(np.concatenate([-(r @ z[:3]), -(r @ z[3:])]))
    return sim, q0, ref, rec.q, rec.qd, tcp


def test_ur_rtde_replays_the_exact_command_stream(tiny_bundle):
    b = tiny_bundle[1]
    p0 = np.asarray(b.env_config.start_pose) + np.array([0.002, 0, 0.003, 0, 0.02, 0])
    sim, q0, ref, q, qd, tcp = _recorded_stream(b, p0)
    fake = _FakeRTDE(q, qd, tcp)
    # The fake's clock, not the wall clock: on a loaded CI machine a 2 ms cycle of this Python
    # loop overruns, and five in a row stop the arm (the fault the overrun test checks).
    ur = robots.URRtdeRobot(control=fake, receive=fake, clock=fake.clock)
    got = deploy.Deployer(b, ur).run_episode(q0, max_steps=4)
    servo = [c for c in fake.calls if c[0] == "servoJ"]
    assert [c[0] for c in fake.calls[:4]] == ["setTcp", "setPayload", "moveJ", "zeroFtSensor"]
    np.testing.assert_allclose(fake.calls[2][1], q0)
    assert len(servo) == len(ref.q_targets) == 100
    assert all(c[2:] == (0.0, 0.0, 0.002, 0.1, 300.0) for c in servo)
    assert sum(c[0] == "initPeriod" for c in fake.calls) == sum(c[0] == "waitPeriod" for c in fake.calls) == 100
    # The same stream up to float32 rounding: the controller runs in float32 and the UR's wrench
    # goes through a base -> sensor frame change (a few ulps, 1.2e-7 rad seen).
    np.testing.assert_allclose(np.array([c[1] for c in servo]), ref.q_targets, atol=1e-6, rtol=0)
    np.testing.assert_allclose(got.wrench, ref.wrench, atol=1e-4)
    ur.close()
    assert fake.calls[-4:] == [("servoStop",), ("stopScript",), ("disconnect",), ("disconnect",)]


def test_ur_rtde_safety_habits(tiny_bundle, tmp_path):
    """TCP and payload from the grasp; the robot's protective stop, repeated control-cycle
    overruns, an interface error and Ctrl-C mid-episode each stop the arm, and every way out of
    a session ends in servoStop, stopScript and disconnect, with a readable log on disk."""
    b = tiny_bundle[1]
    p0 = np.asarray(b.env_config.start_pose)
    sim, _, _, q, qd, tcp = _recorded_stream(b, p0)
    tool = sim.tool
    # The part frame sits below the flange by the tool length; the payload is the part.
    assert tool.payload_kg == pytest.approx(b.env_config.scene.part_mass)
    assert np.linalg.norm(tool.tcp[:3]) > 0.01 and np.all(np.isfinite(tool.tcp))

    def session(**faults):
        fake = _FakeRTDE(q, qd, tcp)
        for k, v in faults.items():
            setattr(fake, k, v)
        ur = robots.URRtdeRobot(control=fake, receive=fake, clock=fake.clock)
        dep = deploy.Deployer(b, ur)
        out = tmp_path / f"s{len(list(tmp_path.iterdir()))}"
        err = None
        try:
            summary = deploy.run_episodes(dep, p0[None], out, max_steps=4, log=lambda s: None)
        except BaseException as e:  # noqa: BLE001
            err, summary = e, json.loads((out / "summary.json").read_text())
        names = [c[0] for c in fake.calls]
        assert names[-4:] == ["servoStop", "stopScript", "disconnect", "disconnect"], names[-6:]
        assert names[:2] == ["setTcp", "setPayload"] and fake.calls[0][1] == list(tool.tcp)
        assert fake.calls[1][1:] == (tool.payload_kg, list(tool.cog))
        report = (out / "episode_000.txt").read_text()
        return summary["episodes"][0], names, err, report

    ep, names, err, report = session()
    assert err is None and ep["outcome"] == "timeout" and names.count("servoJ") == 100 and ep["overruns"] == 0
    assert "fail-safe history" in report and "last joint command" in report
    ep, names, err, report = session(protective_at=30)  # the UR stops itself: we stop sending at once
    assert ep["outcome"] == "robot_safety" and "protective stop" in ep["fault"] and names.count("servoJ") == 30
    assert "robot safety stop: 1 step(s)" in report and "protective stop" in report.splitlines()[0]
    slow = set(range(40, 60))  # 20 cycles of 4 ms: more than 1.5 periods each
    ep, names, err, report = session(slow_cycles=slow, slow_s=0.002)
    assert ep["outcome"] == "robot_safety" and "5 control cycles in a row" in ep["fault"]
    assert names.count("servoJ") == 45 and ep["overruns"] == 5 and "control-cycle overruns: 5" in report
    ep, names, err, report = session(slow_cycles={20, 50}, slow_s=0.002)  # isolated overruns are counted only
    assert ep["outcome"] == "timeout" and ep["overruns"] == 2
    ep, names, err, report = session(raise_at=12)  # the connection drops mid-episode
    assert isinstance(err, RuntimeError) and "connection lost" in str(err)
    assert ep["outcome"] == "robot_error" and "connection lost" in ep["fault"] and names.count("servoJ") == 12
    assert names[-5] != "servoStop" or names.count("servoStop") >= 2  # stopped at the error, and again at close
    assert "robot_error - RuntimeError: RTDE receive: connection lost" in report

    class CtrlC(_FakeRTDE):
        def servoJ(self, *a):
            super().servoJ(*a)
            if self.k == 7:
                raise KeyboardInterrupt
    fake = CtrlC(q, qd, tcp)
    dep = deploy.Deployer(b, robots.URRtdeRobot(control=fake, receive=fake, clock=fake.clock))
    with pytest.raises(KeyboardInterrupt):
        deploy.run_episodes(dep, p0[None], tmp_path / "ctrlc", max_steps=4, log=lambda s: None)
    assert [c[0] for c in fake.calls][-4:] == ["servoStop", "stopScript", "disconnect", "disconnect"]
    saved = json.loads((tmp_path / "ctrlc" / "summary.json").read_text())["episodes"][0]
    assert saved["outcome"] == "interrupted" and saved["steps"] == 0


def test_fixture_calibration(tiny_bundle, tmp_path):
    """The fixture's measured pose replaces the model's: the model's own pose changes nothing,
    a shifted one moves the start (and every command) with it; bad files are refused with the reason."""
    b = tiny_bundle[1]
    base = deploy.Deployer(b)
    model_fx = robots.FixtureCalibration.of_model(base.env.mj_model)
    p0 = np.asarray(base.env.config.start_pose)
    q_model = base.start_joints(p0)
    same = deploy.Deployer(b, config=deploy.DeployConfig(fixture=model_fx))
    np.testing.assert_allclose(same.start_joints(p0), q_model, atol=1e-9)
    shifted = dataclasses.replace(model_fx, position=tuple(np.asarray(model_fx.position) + [0.004, 0.0, 0.0]))
    dep = deploy.Deployer(b, config=deploy.DeployConfig(fixture=shifted))
    q_shift = dep.start_joints(p0)
    # The start joints put the part 4 mm further along x in the world...
    import mujoco
    m = base.env.mj_model
    d = mujoco.MjData(m)
    site = m.site("part_nominal").id
    pos = []
    for qq in (q_model, q_shift):
        d.qpos[:] = qq
        mujoco.mj_kinematics(m, d)
        pos.append(d.site_xpos[site].copy())
    np.testing.assert_allclose(pos[1] - pos[0], [0.004, 0, 0], atol=1e-6)
    # ... and in the shifted task frame the robot measures the part at the start pose itself.
    kin = dep._kinematics(q_shift, q_shift, np.zeros(6))
    meas = dep.env.measure(kin, np.zeros(6), insertion.SensorCalibration.zeroed())
    np.testing.assert_allclose(np.asarray(meas.p), p0, atol=1e-5)
    # Files: quaternion or rpy; errors say what is wrong.
    f = tmp_path / "fixture.json"
    f.write_text(json.dumps({"position": list(model_fx.position), "rpy": [0.0, 0.0, 0.0]}))
    assert robots.FixtureCalibration.load(f).quaternion == (1.0, 0.0, 0.0, 0.0)
    for bad, msg in ((json.dumps({"position": [0.3, 0, 0]}), "one of 'quaternion' or 'rpy'"),
                     (json.dumps({"position": [300, 0, 0], "rpy": [0, 0, 0]}), "millimetres"),
                     (json.dumps({"position": [0.3, 0, 0], "quaternion": [1, 1, 0, 0]}), "unit norm"),
                     (json.dumps({"position": [0.3, 0, 0], "rpy": [0, 0, 0], "scale": 2}), "unknown keys"),
                     ("{not json", "not JSON")):
        f.write_text(bad)
        with pytest.raises(ValueError, match=msg):
            robots.FixtureCalibration.load(f)
    with pytest.raises(ValueError, match="no such file"):
        robots.FixtureCalibration.load(tmp_path / "missing.json")


class _FaultyMuJoCo(robots.MuJoCoRobot):
    """The simulated UR3e with one sensor fault from 2 ms tick ``at`` on, for ``ticks`` ticks."""

    def __init__(self, model):
        super().__init__(model)
        self.fault, self.at, self.ticks, self.k, self._last = None, 30, 1, 0, None

    def reset(self, q0):
        super().reset(q0)
        self.k, self._last = 0, None

    def send_joint_targets(self, q):
        super().send_joint_targets(q)
        self.k += 1

    def _on(self):
        return self.fault is not None and self.at <= self.k < self.at + self.ticks

    def _fresh(self):
        q, qd = super().read_joints()
        return q, qd, super().read_wrench(), float(self.data.time)

    def _packet(self):
        if self.fault == "dropout" and self._on() and self._last is not None:
            return self._last  # the previous packet again, stamp included
        q, qd, w, t = self._fresh()
        if self._on() and self.fault == "nan":
            w = w.copy()
            w[2] = np.nan
        if self._on() and self.fault == "spike":
            w = w + np.array([0.0, 0.0, 200.0, 0.0, 0.0, 0.0])
        if self.fault == "frozen" and self.k >= self.at:
            q, qd = self._last[0], self._last[1]
        self._last = (q, qd, w, t)
        return self._last

    def read_joints(self):
        return self._packet()[:2]

    def read_wrench(self):
        return self._last[2] if self._last is not None else self._packet()[2]

    def read_stamp(self):
        return self._last[3] if self._last is not None else self._packet()[3]


def test_sensor_faults_end_in_defined_reactions(tiny_bundle):
    """Dropouts, spikes, a NaN reading and a frozen encoder: each is held, rejected or stops the
    arm; never an exception, never a non-finite or unbounded command."""
    b = tiny_bundle[1]
    robot = _FaultyMuJoCo(deploy.Deployer(b).env.mj_model)
    dep = deploy.Deployer(b, robot)
    q0 = dep.env.solve_ik_cpu(np.asarray(dep.env.config.start_pose))
    speed = np.asarray(dep.env.config.failsafe.speed_limit) * dep.env.config.control_dt

    def run(fault=None, at=30, ticks=1):
        robot.fault, robot.at, robot.ticks = fault, at, ticks
        log = dep.run_episode(q0, max_steps=4)
        sent = np.concatenate([q0[None], log.q_targets]) if len(log.q_targets) else q0[None]
        assert np.all(np.isfinite(sent)) and np.all(np.abs(np.diff(sent, axis=0)) <= speed * (1 + 1e-6))
        codes = int(np.bitwise_or.reduce(log.failsafe)) if len(log.failsafe) else 0
        return log.summary, codes, len(log.q_targets)

    clean, codes, n = run()
    assert clean["outcome"] == "timeout" and clean["fault"] is None and n == 100 and codes & (16 | 32 | 64 | 128) == 0
    s, codes, n = run("nan")  # the NaN arrives after the 30th command: nothing more is sent
    assert s["outcome"] == "sensor_fault" and "non-finite wrench" in s["fault"] and n == 30 and codes & 64
    assert robot.stopped
    s, codes, n = run("spike")  # a one-tick 200 N outlier is replaced by the last good reading
    assert s["outcome"] == "timeout" and codes & 32 and s["peak_force_n"] < 45 and s["sensor_faults"]["spike"] == 1
    s, codes, n = run("spike", ticks=20)  # a lasting jump is believed after 3 ticks: the hard limit stops
    assert s["outcome"] == "hard_limit" and n <= 34
    s, codes, n = run("dropout", ticks=3)  # three missed packets are bridged with the last good one
    assert s["outcome"] == "timeout" and codes & 16 and s["sensor_faults"]["stale"] == 3 and n == 100
    s, codes, n = run("dropout", ticks=20)  # a lasting dropout stops after 5 held ticks
    assert s["outcome"] == "sensor_fault" and "no new reading" in s["fault"] and n == 30 + 5
    s, codes, n = run("frozen")  # the encoder stops updating while the arm is commanded to move
    assert s["outcome"] == "sensor_fault" and "joint" in s["fault"] and codes & 128 and n < 100
    # A faulty first reading: the episode does not start (no command at all).
    robot.fault, robot.at, robot.ticks = "nan", 0, 1
    log = dep.run_episode(q0, max_steps=4)
    assert log.summary["outcome"] == "sensor_fault" and len(log.q_targets) == 0 and robot.stopped


def test_missing_ur_rtde_says_how_to_install():
    try:
        import rtde_control  # noqa: F401
        pytest.skip("ur-rtde is installed")
    except ImportError:
        pass
    with pytest.raises(RuntimeError, match=r"hybrid-assembly\[ur\]"):
        robots.URRtdeRobot("10.0.0.1")


def test_episode_log_round_trip_and_fig8(deployer, tmp_path):
    q0 = deployer.env.solve_ik_cpu(np.asarray(deployer.env.config.start_pose))
    log = deployer.run_episode(q0, max_steps=3)
    log.save(tmp_path / "ep.npz")
    back = reports.EpisodeLog.load(tmp_path / "ep.npz")
    np.testing.assert_array_equal(back.q_targets, log.q_targets)
    assert back.summary == log.summary and back.kp_pos.shape == (3, 6)
    reports.plot_policy(tmp_path / "fig8.png", [("a", log), ("b", back)])
    assert (tmp_path / "fig8.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_deploy_run_eval_plot(tiny_bundle, tmp_path, capsys):
    path = tiny_bundle[0]
    out = tmp_path / "dep"
    assert cli.main(["deploy", "run", "--bundle", str(path), "--episodes", "2", "--max-steps", "3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "episode 1:" in text and "peak force" in text
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["episodes"]) == 2 and (out / "fig8.png").exists() and (out / "episode_001.npz").exists()
    assert cli.main(["deploy", "plot", "--logs", str(out / "episode_000.npz"), str(out / "episode_001.npz"),
                     "--out", str(tmp_path / "f.png")]) == 0
    assert (tmp_path / "f.png").exists()
    # deploy eval (MJX against the CPU wrapper) runs in tests/test_slow.py on the shipped bundle.
    assert cli.main(["deploy", "run", "--bundle", str(tmp_path)]) == 2
    assert "no bundle.json" in capsys.readouterr().err


def test_video_off_screen(deployer, tmp_path):
    """Frames rendered off-screen (EGL without a display: the package chooses it before MuJoCo
    loads) and written as an animated GIF, one frame per policy step."""
    try:
        rec = reports.VideoRecorder(deployer.env.mj_model, tmp_path / "v.gif")
    except RuntimeError as e:
        pytest.skip(f"no off-screen OpenGL on this machine: {e}")
    q0 = deployer.env.solve_ik_cpu(np.asarray(deployer.env.config.start_pose))
    deployer.run_episode(q0, max_steps=3, video=rec)
    from PIL import Image

    img = Image.open(rec.write())
    assert img.n_frames == 3 and img.size == (640, 480)
    frames = np.stack([np.asarray(f) for f in rec.frames])
    assert frames.std() > 5.0  # a rendered scene, not a blank image
    with pytest.raises(ValueError, match=".gif or .mp4"):
        reports.VideoRecorder(deployer.env.mj_model, tmp_path / "v.avi")


def test_deploy_stress_conditions_change_the_world_not_the_belief(tiny_bundle, tmp_path, capsys):
    """Each harder condition changes the simulated cell in its one way (and nothing the policy
    sees of the bundle); `deploy stress` writes the table, the CSV and the episode reports."""
    from hybrid_assembly.deployment import stress

    path, b = tiny_bundle
    conds = {c.name: c for c in stress.CONDITIONS}
    nominal = stress.world_for(b, conds["nominal"]).model
    fid = nominal.body("fixture").id
    shifted = stress.world_for(b, conds["shifted_fixture"]).model
    np.testing.assert_allclose(shifted.body_pos[fid] - nominal.body_pos[fid], [0.002, 0, 0])
    tight = stress.world_for(b, conds["tight_clearance"]).model
    assert not np.allclose(tight.geom_size, nominal.geom_size) or not np.allclose(tight.geom_pos, nominal.geom_pos)
    # Half the bundle's own clearance (not a fixed 0.5 mm): the model of that scene exactly.
    half = dataclasses.replace(b.env_config.scene, clearance=b.env_config.scene.clearance / 2)
    want = insertion.InsertionEnv(dataclasses.replace(b.env_config, scene=half)).mj_model
    np.testing.assert_allclose(tight.geom_size, want.geom_size)
    np.testing.assert_allclose(tight.geom_pos, want.geom_pos)
    drift = stress.world_for(b, conds["biased_sensor"])
    drift.reset(deploy.Deployer(b).start_joints(np.asarray(b.env_config.start_pose)))
    first, second = drift.read_wrench(), drift.read_wrench()
    np.testing.assert_allclose(second - first, [0, 0, 3.0, 0, 0.1, 0])  # the zeroing reading is clean
    link = stress.world_for(b, conds["faulty_link"])
    link.reset(deploy.Deployer(b).start_joints(np.asarray(b.env_config.start_pose)))
    stamps, forces = [], []
    for _ in range(2000):
        link.send_joint_targets(link.data.ctrl.copy())
        stamps.append(link.read_stamp())
        forces.append(np.linalg.norm(link.read_wrench()[:3]))
    repeats = np.sum(np.diff(stamps) == 0)
    assert 20 < repeats < 80 and 3 < np.sum(np.asarray(forces) > 50) < 20  # 2-tick dropouts at 1 %, spikes at 0.5 %
    wide = stress.start_poses(b.env_config, conds["wide_starts"], 200, 0)
    half = np.asarray(b.env_config.start_range)
    dev = np.abs(wide - np.asarray(b.env_config.start_pose))
    assert np.all(dev <= 1.5 * half + 1e-12) and np.any(dev[:, 0] > half[0])
    out = tmp_path / "stress"
    assert cli.main(["deploy", "stress", "--bundles", str(path), "--episodes", "1", "--max-steps", "2",
                     "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert all(name in text for name in conds) and "| policy | condition |" in text
    rows = (out / "stress.csv").read_text().splitlines()
    assert len(rows) == 1 + len(conds)
    assert (out / path.name / "biased_sensor" / "episode_000.txt").exists()
    assert cli.main(["deploy", "stress", "--bundles", str(path), "--conditions", "underwater"]) == 2
    assert "unknown condition" in capsys.readouterr().err


def test_a_bundle_whose_config_names_another_action_space_is_refused(tiny_bundle, tmp_path, capsys):
    """bundle.json naming P-9 over a P-14 policy: one line, exit 2, nothing written."""
    import shutil

    src = tmp_path / "b"
    shutil.copytree(tiny_bundle[0], src)
    meta = json.loads((src / "bundle.json").read_text())
    meta["env"]["action_space"] = meta["action_space"] = "P-9"
    (src / "bundle.json").write_text(json.dumps(meta))
    before = {p.name: p.read_bytes() for p in src.iterdir() if p.is_file()}
    with pytest.raises(bundle.BundleError, match="action space P-9"):
        bundle.load(src)
    assert cli.main(["deploy", "run", "--bundle", str(src), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "P-9" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in src.iterdir() if p.is_file()} == before
    assert not (tmp_path / "out").exists()


def test_deploy_set_changes_the_world_not_the_policy(tiny_bundle):
    """``deploy run --set``: the deployed cell's config changes (and the CPU wrapper's model with
    it); the policy and the bundle's training config do not."""
    b = tiny_bundle[1]
    w = b.with_world({"scene.clearance": 0.0008, "start_range": [0.001, 0, 0.001, 0, 0.01, 0]})
    assert w.world_config.scene.clearance == 0.0008 and w.world_config.start_range == (0.001, 0, 0.001, 0, 0.01, 0)
    assert w.env_config == b.env_config and w.policy is b.policy
    assert deploy.Deployer(w).env.config.scene.clearance == 0.0008
    with pytest.raises(ValueError, match="unknown config field"):
        b.with_world({"scene.clearence": 0.0008})


def test_a_bundles_base_rule_reaches_the_controller_as_in_training(tiny_bundle):
    """``env.force_yield`` on: the wrapper maps the policy's action and the observation it was
    chosen on to gains through the env's own ``applied_action``, as training's step does."""
    from hybrid_assembly.robot import action_spaces

    b = tiny_bundle[1].with_world({"force_yield": [0.2, 0.1]})
    cfg = b.world_config
    prog = deploy._programs(b)
    obs = np.zeros(b.policy.obs_size, np.float32)
    w = insertion.OBS_BLOCKS["wrench"].start
    obs[w:w + 2] = np.array([2.0, -3.0]) / np.asarray(cfg.reward.f_max[:2])  # 2 N along x, -3 N along y
    action = np.zeros(14, np.float32)
    gains = prog.gains_of(action, obs)
    np.testing.assert_allclose(np.asarray(gains.a_p[:2]), [-0.4 * 0.01, 0.3 * 0.01], rtol=1e-5)  # a_p x pose_scale
    plain = action_spaces.action_to_gains(prog.env.action_space, cfg.gains, action)
    np.testing.assert_allclose(np.asarray(gains.a_p[2:]), np.asarray(plain.a_p[2:]))
    np.testing.assert_allclose(np.asarray(gains.kp_force), np.asarray(plain.kp_force))
