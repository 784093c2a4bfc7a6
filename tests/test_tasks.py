"""The paper's other two tasks (condenser assembly, HDMI insertion with an obstacle): registered,
configured like the L insertion, tight where the parts locate, and a scripted path that seats
where a straight line jams."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hybrid_assembly.envs import cell
from hybrid_assembly.envs.condenser.scene import CondenserScene
from hybrid_assembly.envs.hdmi.scene import HDMIScene
from hybrid_assembly.envs.insertion import InsertionConfig, measure_state
from hybrid_assembly.envs.l_insertion import scene as l_scene

from hybrid_assembly import configs, envs
from hybrid_assembly.robot import action_spaces
from hybrid_assembly.sim import scripted

NEW_TASKS = ("condenser", "hdmi")


def test_the_registry_builds_every_task_on_the_same_robot():
    assert envs.names() == ["condenser", "hdmi", "l_insertion"]
    digests = set()
    for name in envs.names():
        env = envs.load(name, config_overrides={"action_space": "P-9"})
        m = env.mj_model
        assert m.nq == 6 and m.nu == 6 and env.action_size == 9
        assert {m.site(i).name for i in range(m.nsite)} >= {"flange", "part", "part_nominal", "task"}
        assert env.observation_size == 25 + 9  # one observation layout: a policy of one task fits another
        assert type(env.config.scene).task == name
        digests.add(cell.model_digest(env.config.scene))
    assert len(digests) == 3
    # The L cell is the one the shipped bundle was made with: its MJCF is unchanged.
    assert envs.default_config("l_insertion").scene.xml() == l_scene.scene_xml(l_scene.SceneConfig())


@pytest.mark.parametrize("name", ["l_insertion", *NEW_TASKS])
def test_a_task_config_round_trips_through_json_to_its_own_scene(name):
    cfg = envs.default_config(name)
    d = configs.to_dict(cfg)
    assert d["scene"]["task"] == name == cfg.task  # the scene's tag picks its class when read back
    back = configs.from_dict(InsertionConfig, d)
    assert back == cfg and type(back.scene) is type(cfg.scene)
    # JSON of older versions has no tag: the scene class is inferred from its fields.
    del d["scene"]["task"]
    old = configs.from_dict(InsertionConfig, d)
    assert old == cfg and type(old.scene) is type(cfg.scene)
    # Dotted-path overrides reach the task's own fields.
    field = {"l_insertion": "scene.ridge_height", "condenser": "scene.pin_height", "hdmi": "scene.obstacle_gap"}[name]
    env = envs.load(name, config_overrides={field: 0.001, "scene.clearance": 0.0003})
    assert configs.field_paths(env.config)[field] == 0.001 and env.config.scene.clearance == 0.0003
    with pytest.raises(ValueError, match="unknown config field"):
        envs.load(name, config_overrides={"scene.no_such_field": 1})


def test_a_new_task_is_a_scene_and_a_registry_entry(monkeypatch):
    """A fourth task needs no shared file changed: its scene class and default config, registered,
    load, and its JSON reads back as its own scene by the tag, even where its fields are the L's."""
    import dataclasses
    from typing import ClassVar

    @dataclasses.dataclass(frozen=True)
    class DeepL(l_scene.SceneConfig):
        task: ClassVar[str] = "deep_l"
        ridge_height: float = 0.003

    task = envs.Task(name="deep_l", scene=DeepL, default_config=lambda: InsertionConfig(scene=DeepL()))
    monkeypatch.setattr(envs, "_REGISTRY", dict(envs._REGISTRY))
    envs.register(task)
    env = envs.load("deep_l", config_overrides={"action_space": "P-9"})
    assert env.config.task == "deep_l" and env.config.scene.ridge_height == 0.003
    assert env.mj_model.nq == 6 and envs.get_uncertainty("deep_l") == envs.get_uncertainty("deep_l", "nominal")
    back = configs.from_dict(InsertionConfig, configs.to_dict(env.config))
    assert type(back.scene) is DeepL and back == env.config
    with pytest.raises(ValueError, match="already registered"):
        envs.register(task)
    with pytest.raises(ValueError, match="tagged 'deep_l'"):
        envs.register(dataclasses.replace(task, name="other"))


def test_task_specific_settings():
    hdmi, cond = envs.default_config("hdmi"), envs.default_config("condenser")
    assert hdmi.f_goal == (0.0, 0.0, -10.0, 0.0, 0.0, 0.0)  # 10 N down the insertion axis (the part pushes: f_z < 0)
    assert hdmi.goal_tol_pos == 0.0005
    assert cond.f_goal == (0.0,) * 6 and cond.goal_tol_pos == 0.001
    with pytest.raises(ValueError, match="port_depth"):
        HDMIScene(port_depth=0.01)
    with pytest.raises(ValueError, match="pin_height"):
        CondenserScene(pin_height=0.004)
    with pytest.raises(ValueError, match="clearance"):
        CondenserScene(clearance=0.0)


def _gap(m, a, axis, side_a, b, side_b):
    """Face of box b minus face of box a along axis (model geoms, task frame = part frame when seated)."""
    ga, gb = m.geom(a), m.geom(b)
    return (gb.pos[axis] + side_b * gb.size[axis]) - (ga.pos[axis] + side_a * ga.size[axis])


def test_the_new_cells_are_tight_where_the_parts_locate():
    # Measured off the compiled models, not the configs.
    m = envs.load("hdmi").mj_model
    c = HDMIScene().clearance
    x = _gap(m, "port_xneg", 0, +1, "plug_tip", -1) + _gap(m, "plug_tip", 0, +1, "port_xpos", -1)
    y = _gap(m, "port_yneg", 1, +1, "plug_tip", -1) + _gap(m, "plug_tip", 1, +1, "port_ypos", -1)
    assert x == pytest.approx(c) and y == pytest.approx(c) and c < 0.001
    # The shield springs reach into the tip's path; the obstacle stands 2 mm from the seated body.
    assert _gap(m, "plug_tip", 0, +1, "spring_xpos", -1) == pytest.approx(-HDMIScene().spring_interference)
    assert _gap(m, "obstacle", 0, +1, "plug_body", -1) == pytest.approx(0.002)
    assert m.geom("obstacle").pos[2] + m.geom("obstacle").size[2] > 0.025

    m = envs.load("condenser").mj_model
    c = CondenserScene().clearance
    pin_x = _gap(m, "fix_floor_rear", 0, +1, "cond_pin", -1) + _gap(m, "cond_pin", 0, +1, "fix_floor_front", -1)
    lip_z = _gap(m, "cond_hook", 2, +1, "fix_lip", -1)
    assert pin_x == pytest.approx(c) and lip_z == pytest.approx(c) and c < 0.001
    assert sum(CondenserScene().seated_clearances().values()) == pytest.approx(
        pin_x + lip_z + _gap(m, "cond_hook", 0, +1, "fix_end", -1)
        + _gap(m, "cond_hook", 1, +1, "fix_side_pos", -1) + _gap(m, "fix_side_neg", 1, +1, "cond_hook", -1))


def test_the_hdmi_port_can_have_a_lead_in_chamfer():
    """``lead_in``: per wall a box turned 45° whose upper inner face runs from the channel's edge
    (lead_in below the port's top) up and out to a ridge at the top; the walls are lowered under
    it, the tip collides with it, the cell uncertainty moves it with the clearance, and 0 builds
    the square-edged port (no chamfer boxes, walls to the top)."""
    import dataclasses

    import mujoco
    from hybrid_assembly.envs import uncertainty as unc

    square = HDMIScene(lead_in=0.0)
    assert cell.rotated_boxes(square) == {} and cell.rotated_boxes(CondenserScene()) == {}
    assert cell.model_digest(square) != cell.model_digest(HDMIScene())
    assert square.fixture_boxes()["port_xneg"][1][2] == pytest.approx(square.port_depth)  # walls to the top
    sc = HDMIScene()
    assert sc.lead_in == pytest.approx(0.0008)  # the task's port has one by default
    m = mujoco.MjModel.from_xml_string(sc.xml())
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    fx = d.xpos[m.body("fixture").id]
    hx, hy, top = (sc.tip_thickness + sc.clearance) / 2, (sc.tip_width + sc.clearance) / 2, sc.port_depth

    def on_surface(geom, pt):  # max |local| / half-size: 1 on the surface, < 1 inside
        g = m.geom(geom).id
        loc = d.geom_xmat[g].reshape(3, 3).T @ (fx + np.asarray(pt) - d.geom_xpos[g])
        return float(np.max(np.abs(loc) / m.geom_size[g]))

    a = sc.lead_in
    for t in (0.0, 0.5, 1.0):  # along the slope, from the channel's edge to the ridge
        assert on_surface("lead_xneg", [-hx - t * a, 0.0, top - a + t * a]) == pytest.approx(1.0, abs=1e-6)
        assert on_surface("lead_ypos", [0.0, hy + t * a, top - a + t * a]) == pytest.approx(1.0, abs=1e-6)
    assert on_surface("lead_xpos", [hx - 1e-5, 0.0, top - a]) > 1.0  # nothing of it in the channel
    assert m.geom("port_xneg").pos[2] + m.geom("port_xneg").size[2] == pytest.approx(top - a)
    pairs = {(m.geom(int(m.pair_geom1[i])).name, m.geom(int(m.pair_geom2[i])).name) for i in range(m.npair)}
    assert {("plug_tip", f"lead_{w}") for w in ("xneg", "xpos", "yneg", "ypos")} <= pairs
    assert m.npair == mujoco.MjModel.from_xml_string(square.xml()).npair + 4
    # The clearance draw moves the chamfers exactly as a scene of that clearance builds them.
    cm = unc.CellModel(m, sc, unc.Uncertainty(clearance_range=(0.0003, 0.0006)))
    built = cell.rotated_boxes(dataclasses.replace(sc, clearance=0.0006))
    i = list(sc.fixture_boxes()).__len__() + list(built).index("lead_xpos")
    np.testing.assert_allclose(cm._pos0[i] + (0.0006 - sc.clearance) * cm._dpos[i], built["lead_xpos"][0], atol=1e-9)
    with pytest.raises(ValueError, match="lead_in must be in"):
        HDMIScene(lead_in=0.002)


@pytest.mark.parametrize("name", NEW_TASKS)
def test_the_straight_line_goes_through_the_fixture_but_the_path_does_not(name):
    env = envs.load(name)
    start = np.asarray(env.config.start_pose)
    assert scripted.kinematic_min_distance(env, scripted.waypoints(start, "straight")) < -0.0015
    path = scripted.waypoints(start, "insertion", env.config.scene)
    # With perfect tracking the path touches nothing but the HDMI port's springs (by design,
    # their interference) and the floor it seats on.
    allowed = HDMIScene().spring_interference if name == "hdmi" else 0.0
    assert scripted.kinematic_min_distance(env, path) >= -allowed - 1e-6


def _both_paths(env, seed=0):
    """The scripted insertion and the straight line from the same start, batched into one
    compiled rollout: (seated, force fail-safe, peak force) per path."""
    state = jax.jit(env.reset)(jax.random.PRNGKey(seed))
    p0 = np.asarray(measure_state(env, state).p)
    speeds = env.config.scene.segment_speeds()
    ins = scripted.time_parameterize(scripted.waypoints(p0, "insertion", env.config.scene), speeds, env.dt)
    straight = scripted.time_parameterize(scripted.waypoints(p0, "straight"), speeds, env.dt)
    n = max(len(ins), len(straight))
    targets = np.stack([np.concatenate([t, np.repeat(t[-1:], n - len(t), 0)]) for t in (ins, straight)])
    states = jax.tree.map(lambda x: jnp.stack([x, x]), state)
    action = action_spaces.nominal_action(env.action_space, s=1.0, pd=1.0)
    run = jax.jit(jax.vmap(scripted.make_rollout(env), in_axes=(0, 0, None)))
    _, log = run(states, jnp.asarray(targets, jnp.float32), action)
    log = jax.tree.map(np.asarray, log)
    return log["success"].any(axis=1), log["force_violation"].any(axis=1), log["peak_force"].max(axis=1), log


@pytest.mark.parametrize("name", [pytest.param("condenser", marks=pytest.mark.slow),
                                  pytest.param("hdmi", marks=pytest.mark.slow)])  # CI time
def test_the_scripted_path_seats_and_the_straight_line_jams_in_mjx(name):
    env = envs.load(name, config_overrides={"ft_noise_std": (0.0, 0.0)})
    seated, tripped, peak, log = _both_paths(env)
    assert seated[0] and not tripped[0] and peak[0] < 20.0
    assert not seated[1] and not tripped[1]
    # The straight line ends pressed against the fixture, away from the seat.
    assert peak[1] > 5.0
    assert np.linalg.norm(log["pos_error"][1, -1]) > env.config.goal_tol_pos


@pytest.mark.slow
def test_the_hdmi_plug_needs_the_push():
    """The port's springs hold the tip by friction (about 5 N): tracking the path with the
    neutral gains and no reference force stalls about 1 mm short of the seat; with the task's
    f_g = 10 N the same gains seat it."""
    runs = {}
    for f in (0.0, -10.0):
        env = envs.load("hdmi", config_overrides={"ft_noise_std": (0.0, 0.0), "f_goal": (0.0, 0.0, f, 0.0, 0.0, 0.0)})
        runs[f] = scripted.run(env, jax.random.PRNGKey(0), kind="insertion", s=0.5, pd=0.0)
    stalled, pushed = runs[0.0], runs[-10.0]
    assert pushed.succeeded and not pushed.force_violation.any()
    assert not stalled.succeeded and not stalled.force_violation.any()
    end = stalled.episode_end
    assert 0.0005 < stalled.pose[end, 2] < 0.002  # in the port, short of the seat
    # It stalls against the springs' friction: the part pushed down with over 4 N on the way in.
    assert -stalled.wrench[: end + 1, 2].min() > 4.0


@pytest.mark.parametrize("name", NEW_TASKS)
def test_the_shipped_demonstrations_of_each_task_are_valid_and_seat(name):
    from hybrid_assembly.imitation import demos_io
    from hybrid_assembly.learning import train

    folder = train.demos_folder(name)
    assert folder.name == name and demos_io.validate(folder) == []
    ds = demos_io.load_dir(folder)
    assert len(ds) == 10 and [d.meta["split"] for d in ds].count("validation") == 2
    for d in ds:
        assert d.meta["task"] == name and d.rate_hz == pytest.approx(250.0)
        assert np.linalg.norm(d.pose[-1, :3]) < envs.default_config(name).goal_tol_pos
    starts = np.stack([d.pose[0] for d in ds])
    assert starts[:, 0].std() > 0.002 and starts[:, 2].std() > 0.002  # start poses differ
    # A run of the task trains its skill on them, not on the L insertion's.
    cfg = train.make_config("tiny", task=name)
    assert type(cfg.env.scene).task == name and len(train.load_demos(cfg)[0]) == 8


def test_a_task_without_demonstrations_is_refused(tmp_path, monkeypatch):
    import typing

    from hybrid_assembly import cli
    from hybrid_assembly.learning import train

    assert set(typing.get_args(cli.Task)) == set(envs.names())
    monkeypatch.setattr(train.paths, "ASSETS_DIR", tmp_path)
    with pytest.raises(ValueError, match="no demonstrations are shipped for the 'hdmi' task"):
        train.load_demos(train.make_config("tiny", task="hdmi"))


def test_sac_starts_from_another_task_policy(tmp_path):
    """The paper starts tasks 2 and 3 from the L insertion's policy: the initial state's actor
    and normaliser are the shipped L bundle's (same actions on the same observations), and a
    policy that does not fit is refused, naming what differs, before anything is written."""
    import dataclasses

    from hybrid_assembly.deployment import bundle
    from hybrid_assembly.learning import policy as policy_lib
    from hybrid_assembly.learning import runs, sac, train

    shipped = train.paths.ASSETS_DIR / "bundles" / "hgcil_sac_p14"
    b = bundle.load(shipped)
    cfg = train.make_config("cpu", {"init_policy": str(shipped)}, task="hdmi")
    n_seeds, obs, act = 2, b.policy.obs_size, b.policy.action_size
    fresh = jax.vmap(lambda k: sac.init(k, obs, act, cfg.sac))(jax.random.split(jax.random.PRNGKey(0), n_seeds))
    stats = jax.vmap(lambda _: policy_lib.RunningStats.create(obs))(jnp.arange(n_seeds))
    ts = train.TrainState(sac=fresh, buffer=None, obs_stats=stats, env_state=None, ep_return=None, key=None,
                          env_steps=None, epoch=None, eval_keys=None, noise=None)
    ts = train.start_from(cfg, ts, b.policy)
    x = jnp.asarray(np.random.default_rng(0).normal(size=(5, obs)), jnp.float32)
    for seed in range(n_seeds):
        one = jax.tree.map(lambda v, seed=seed: None if v is None else v[seed], ts)
        np.testing.assert_allclose(train.policy_of(cfg, one).act(x), b.policy.act(x), atol=1e-5)
        assert float(one.obs_stats.count) == cfg.init_obs_weight
    assert ts.sac.anchor_params is None  # the mean regulariser pulls toward 0 by default
    # anchor_to_start: it pulls toward the start policy's actor instead (a held copy).
    anchored = dataclasses.replace(cfg, anchor_to_start=True)
    ts2 = ts.replace(sac=fresh.replace(anchor_params=fresh.actor_params))
    ts2 = train.start_from(anchored, ts2, b.policy)
    for a, x in zip(jax.tree.leaves(ts2.sac.anchor_params), jax.tree.leaves(ts2.sac.actor_params)):
        np.testing.assert_array_equal(a, x)
    with pytest.raises(ValueError, match="anchor_to_start needs the mean regulariser"):
        dataclasses.replace(cfg, anchor_to_start=True, sac=dataclasses.replace(cfg.sac, actor_mean_reg=0.0))
    # A constant start action (sac.actor_init_action) is a second place the actor starts from.
    with pytest.raises(ValueError, match="actor_init_action and init_policy both set"):
        dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac, actor_init_action=(0.0,) * act))
    small = dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac, hidden=(32, 32)))
    with pytest.raises(runs.RunError, match=r"actor hidden layers \(256, 256\) \(this run: \(32, 32\)\)"):
        runs.start(small, tmp_path / "bad", log=lambda s: None, init_policy=b.policy)
    with pytest.raises(runs.RunError, match="pass the loaded policy"):
        runs.start(cfg, tmp_path / "bad2", log=lambda s: None)
    assert not (tmp_path / "bad").exists() and not (tmp_path / "bad2").exists()


@pytest.mark.slow
def test_a_run_of_the_hdmi_task_starts_from_the_l_policy(tmp_path):
    """End to end through the CLI: a tiny HDMI run from the shipped L bundle, its mean
    regulariser anchored at the L actor (``anchor_to_start``), trains and exports; the anchor
    is the start actor, unchanged by training."""
    from hybrid_assembly import cli
    from hybrid_assembly.learning import train

    shipped = train.paths.ASSETS_DIR / "bundles" / "hgcil_sac_p14"
    rc = cli.main(["train", "--task", "hdmi", "--preset", "tiny", "--out", str(tmp_path / "run"), "--set",
                   f"init_policy={shipped}", "sac.hidden=[256,256]", "total_steps=16", "anchor_to_start=true"])
    assert rc == 0 and (tmp_path / "run" / "bundle" / "bundle.json").exists()
    from hybrid_assembly.deployment import bundle
    from hybrid_assembly.learning import checkpoints

    _, arrays = checkpoints.load_checkpoint_arrays(tmp_path / "run", prefix="sac.anchor_params")
    start = bundle.load(shipped).policy.actor_params
    names = checkpoints.leaf_names(start)
    assert len(arrays) == len(names) > 0
    for n, x in zip(names, jax.tree.leaves(start)):
        np.testing.assert_allclose(arrays[f"sac.anchor_params.{n}"][0], x, rtol=0, atol=0)
