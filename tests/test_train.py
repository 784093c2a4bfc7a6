"""Combined learning: guided env, trainer, checkpoints with exact resume, export bundles, CLI.

One tiny run (4 envs, collisions off so MJX compiles fast on the CPU) is trained once for the
module and reused.
"""

import dataclasses
import json
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybrid_assembly import configs, envs
from hybrid_assembly.deployment import bundle
from hybrid_assembly.imitation import guidance, skill
from hybrid_assembly.learning import policy as policy_lib
from hybrid_assembly.learning import checkpoints, runs, sac, train

TINY = train.PRESETS["tiny"]


def tiny_config(**extra):
    return train.make_config("tiny", extra)


def _leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True) for x, y in zip(la, lb))


def test_running_stats_match_numpy():
    x = np.random.default_rng(0).normal(3.0, 2.0, (50, 5)).astype(np.float32)
    st = policy_lib.RunningStats.create(5)
    for chunk in np.split(x, [7, 20, 33]):
        st = st.update(jnp.asarray(chunk))
    np.testing.assert_allclose(st.mean, x.mean(0), rtol=1e-5)
    np.testing.assert_allclose(st.std, x.std(0, ddof=1), rtol=1e-4)
    z = st.normalizer()(jnp.asarray(x))
    np.testing.assert_allclose(np.asarray(z).mean(0), 0.0, atol=1e-4)


def test_config_round_trip_and_overrides():
    cfg = tiny_config(framework="gcbc")
    assert configs.from_dict(train.TrainConfig, configs.to_dict(cfg)) == cfg
    assert cfg.env.scene.collisions is False and cfg.sac.hidden == (32, 32) and cfg.num_epochs == 3
    assert configs.override(cfg, {"clearance": 0.0005}).env.scene.clearance == 0.0005
    with pytest.raises(ValueError, match="unknown config field"):
        configs.override(cfg, {"sac.actr_lr": 1.0})
    with pytest.raises(ValueError, match="unknown framework"):
        tiny_config(framework="dagger")
    with pytest.raises(ValueError, match="preset"):
        train.make_config("tpu")
    with pytest.raises(ValueError, match="replay_capacity"):
        tiny_config(replay_capacity=2)
    # Assignments land together: a check that relates two fields sees both, in either order.
    for over in ({"num_envs": 256, "replay_capacity": 512}, {"replay_capacity": 512, "num_envs": 256}):
        c = train.make_config("gpu", {**over, "sac.batch_size": 64, "env.scene.clearance": 0.0008})
        assert (c.num_envs, c.replay_capacity, c.sac.batch_size, c.env.scene.clearance) == (256, 512, 64, 0.0008)
    # n-step chains walk the ring one env step at a time: the ring holds whole env steps.
    assert train.make_config("gpu", {"replay_capacity": 1_000_000}).replay_slots == 999_424
    assert train.make_config("gpu", {"replay_capacity": 1_000_000, "n_step": 1}).replay_slots == 1_000_000
    assert train.make_config("cpu", {"num_envs": 64}).replay_slots == 99_968
    with pytest.raises(ValueError, match="group of fields"):
        configs.override(cfg, {"sac": 1})
    # One policy rate: the skill's demonstration step is checked against the env's policy step.
    with pytest.raises(ValueError, match="skill.policy_dt"):
        configs.override(cfg, {"env.n_substeps": 20})
    c = configs.override(cfg, {"env.n_substeps": 20, "skill.policy_dt": 0.04})
    assert c.env.policy_dt == pytest.approx(c.skill.policy_dt)


def test_a_constant_start_action_is_checked_against_the_task():
    """``--set sac.actor_init_action=[...]`` (a JSON list) becomes the tuple the actor starts
    at; one of the wrong size for the action space, or one the mean regulariser would pull back
    to action 0 (no ``anchor_to_start``), is refused with the fix named."""
    per_axis = [0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 1, 1, 1]  # P-14: position across, a mix along z, K_p^f x5
    cfg = train.make_config("cpu", {"sac.actor_init_action": per_axis, "anchor_to_start": True}, task="hdmi")
    assert cfg.sac.actor_init_action == tuple(float(a) for a in per_axis)
    assert configs.from_dict(train.TrainConfig, configs.to_dict(cfg)) == cfg
    with pytest.raises(ValueError, match="sac.actor_init_action has 9 entries; P-14 actions have 14"):
        train.make_config("cpu", {"sac.actor_init_action": [0.0] * 9, "anchor_to_start": True})
    with pytest.raises(ValueError, match="set anchor_to_start=true"):
        train.make_config("cpu", {"sac.actor_init_action": per_axis})
    # Without the regulariser there is nothing to pull it back.
    assert train.make_config("cpu", {"sac.actor_init_action": per_axis, "sac.actor_mean_reg": 0.0}).anchor_to_start is False


def test_task_defaults_come_before_the_preset_and_the_overrides():
    """HDMI clips its trajectory level's target at the goal (train.TASK_DEFAULTS); L does not;
    ``--set`` still decides."""
    assert train.make_config("cpu", task="hdmi").subgoal_clip is True
    assert train.make_config("cpu", task="l_insertion").subgoal_clip is False
    assert train.make_config("cpu", task="condenser").subgoal_clip is False
    assert train.make_config("tiny", {"subgoal_clip": False}, task="hdmi").subgoal_clip is False


def test_the_paper_preset_is_the_measured_gpu_recipe():
    """``--preset paper`` trains what the GPU sweep of the defaults runs (the recipe whose
    seeds docs/learning.md reports): the same envs, updates and replay, the paper's 100K env
    steps in whole epochs, and evaluations at 33.6K / 67.2K / 100.8K (``eval_every`` epochs)."""
    spec = json.loads((pathlib.Path(__file__).parents[1] / "experiments" / "l_robust_defaults_gpu.json").read_text())
    cfg, gpu = train.make_config("paper"), train.make_config(spec["preset"], spec["base"])
    # The fields the sweep sets itself (the others it takes from this preset, so comparing them
    # would check nothing); evaluation size and checkpointing differ by design (256 on a GPU).
    ours, theirs = configs.field_paths(cfg), configs.field_paths(gpu)
    for field in sorted(set(spec["base"]) - {"eval_envs", "checkpoint_every", "keep_checkpoints", "skill_path"}):
        assert ours[field] == theirs[field], field
    assert cfg.num_seeds == 3 and cfg.num_epochs * cfg.steps_per_epoch_env == 100_800
    assert [e for e in range(cfg.num_epochs + 1) if e % cfg.eval_every == 0] == [0, 21, 42, 63]


def test_a_checkpoint_config_without_the_scene_tag_resumes():
    """Run folders written before scenes carried their task tag: the checkpoint's stored config
    reads back as the config that config.json holds (so a resume accepts it), for every task."""
    for task in envs.names():
        cfg = train.make_config("tiny", task=task)
        old = configs.to_dict(cfg)
        assert old["env"]["scene"].pop("task") == task  # the form older versions wrote
        assert runs.as_written(old) == configs.to_dict(cfg)
        assert configs.from_dict(train.TrainConfig, old) == cfg


def test_guided_env_targets(full_run):
    """hgcil holds the sub-goal between multiples of n; gcbc/bc lead; vanilla tracks p_h; recorded follows the demo."""
    run_dir, _ = full_run
    pol = skill.load(run_dir / "full" / "skill")
    cfg = tiny_config()
    base = train.build_env(cfg, pol, None).unwrapped
    key = jax.random.PRNGKey(3)
    a = jnp.zeros(base.action_size)
    g = guidance.GuidedEnv(base, "hgcil", pol, subgoal_every=2)
    reset, step = jax.jit(g.reset), jax.jit(g.step)
    meas_p = jax.jit(lambda s: base.measure(s.pipeline_state.data, base.read_sensor(s.pipeline_state.data),
                                            s.pipeline_state.calib).p)
    s0 = reset(key)
    p0 = meas_p(s0)
    np.testing.assert_allclose(s0.pipeline_state.target, pol(p0, jnp.zeros(6)), atol=1e-6)
    np.testing.assert_allclose(s0.obs[:6], (s0.pipeline_state.target - p0) / jnp.asarray(base.config.reward.p_max), atol=1e-5)
    s1 = step(s0, a)
    np.testing.assert_array_equal(s1.pipeline_state.target, s0.pipeline_state.target)  # step 1: held
    s2 = step(s1, a)
    np.testing.assert_allclose(s2.pipeline_state.target, pol(meas_p(s2), jnp.zeros(6)), atol=1e-6)  # step 2: new
    assert not np.allclose(s2.pipeline_state.target, s0.pipeline_state.target)
    # The other frameworks' rule (the same function GuidedEnv.target calls), at s1's pose.
    p1, cur = meas_p(s1), s1.pipeline_state.target
    nt = lambda fw, pol_=None, ref=None, lead=1.0: guidance.next_target(fw, pol_, ref, 50, lead, jnp.int32(1), p1, cur)
    np.testing.assert_array_equal(nt("vanilla"), np.zeros(6))
    ref = np.linspace(np.ones(6) * 0.01, np.zeros(6), 5).astype(np.float32)
    np.testing.assert_allclose(nt("recorded", ref=jnp.asarray(ref)), ref[2])
    np.testing.assert_allclose(guidance.next_target("recorded", None, jnp.asarray(ref), 50, 1.0, jnp.int32(9), p1, cur), ref[-1])
    np.testing.assert_allclose(nt("gcbc", pol, lead=7.0), p1 + 7.0 * (pol(p1, jnp.zeros(6)) - p1), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(nt("hgcil", pol), cur)  # step 1 of n = 50: held
    # subgoal_clip: per axis inside the box between the pose and the goal, never past it, never behind the pose.
    np.testing.assert_allclose(
        guidance.clip_to_goal(jnp.asarray([3.0, -2.0, -1.0, 0.2, 0.1, 0.1]), jnp.asarray([2.0, -1.0, 3.0, 0.5, -0.5, 0.0]),
                              jnp.zeros(6)), [2.0, -1.0, 0.0, 0.2, 0.0, 0.0])
    np.testing.assert_allclose(guidance.clip_to_goal(jnp.full(6, 5.0), jnp.full(6, 1.0), jnp.full(6, 2.0)), np.full(6, 2.0))
    clipped = lambda fw, cur_: guidance.next_target(fw, pol, None, 50, 1.0, jnp.int32(1), p1, cur_, clip=True)
    np.testing.assert_allclose(clipped("hgcil", cur), guidance.clip_to_goal(cur, p1, jnp.zeros(6)))
    np.testing.assert_allclose(clipped("hgcil", -p1), np.zeros(6), atol=1e-9)  # past the goal on every axis: the goal
    np.testing.assert_allclose(clipped("hgcil", 2.0 * p1), p1, rtol=1e-6)  # behind the pose on every axis: the pose
    np.testing.assert_array_equal(clipped("vanilla", cur), np.zeros(6))
    gc = guidance.GuidedEnv(base, "hgcil", pol, subgoal_every=2, subgoal_clip=True)
    assert gc.subgoal_clip and gc.around(base).subgoal_clip and not g.subgoal_clip
    np.testing.assert_allclose(gc.target(s1), guidance.clip_to_goal(cur, p1, jnp.zeros(6)), atol=1e-7)
    assert guidance.GuidedEnv(base, "gcbc", dataclasses.replace(pol, config=dataclasses.replace(pol.config, method="gcbc"))).lead > 5
    with pytest.raises(ValueError, match="needs a trained hgcil"):
        guidance.GuidedEnv(base, "hgcil")
    with pytest.raises(ValueError, match="needs a gcbc"):
        guidance.GuidedEnv(base, "gcbc", pol)
    with pytest.raises(ValueError, match="reference trajectory"):
        guidance.GuidedEnv(base, "recorded")


def test_run_outputs(full_run):
    run_dir, res = full_run
    d = run_dir / "full"
    assert res.finished and res.epochs_done == 3
    rows = (d / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("epoch,seed,env_steps") and len(rows) == 5
    # Epoch 0: the initial policy, evaluated before any learning.
    assert [r["env_steps"] for r in res.history] == [0, 16, 32, 48]
    assert res.history[0]["epoch"] == 0 and res.history[0]["eval_success"] == res.history[0]["eval_success"]
    # Learning starts at 16 env steps (the 4th training step): 2 updates, then 8 per epoch.
    assert [r["grad_steps"] for r in res.history] == [0, 2, 10, 18]
    # Every evaluated epoch left a policy snapshot for export to choose from.
    assert checkpoints.snapshot_epochs(d) == [0, 1, 2, 3]
    final = json.loads((d / "final.json").read_text())
    assert set(final["final_eval"]) == set(train.EVAL_KEYS)
    assert 0.0 <= final["final_success_mean"] <= 1.0
    events = [p for p in (d / "tb").iterdir() if p.name.startswith("events.out.tfevents")]
    assert events and any(b"config" in p.read_bytes() and b"total_steps" in p.read_bytes() for p in events)
    assert (d / "curves.png").read_bytes()[:4] == b"\x89PNG"
    cfg = json.loads((d / "config.json").read_text())
    assert cfg["format"] == "hybrid-assembly-run" and cfg["config"]["env"]["scene"]["collisions"] is False


def test_resume_is_bit_exact(full_run):
    run_dir, full = full_run
    d = run_dir / "killed"
    part = runs.start(tiny_config(), d, log=lambda s: None, max_epochs=1)
    assert not part.finished and part.epochs_done == 1
    rest = runs.resume(d, log=lambda s: None)
    assert rest.finished
    assert _leaves_equal(full.state, rest.state)
    strip = lambda h: [{k: v for k, v in r.items() if k not in ("wall_s", "env_steps_per_s")} for r in h]
    assert json.dumps(strip(rest.history)) == json.dumps(strip(full.history))
    with pytest.raises(runs.RunError, match="finished"):
        runs.resume(d, log=lambda s: None)
    with pytest.raises(runs.RunError, match="already holds a run"):
        runs.start(tiny_config(), d, log=lambda s: None)
    with pytest.raises(runs.RunError, match="not a training run"):
        runs.resume(run_dir / "nothing-here", log=lambda s: None)


def test_a_checkpoint_from_before_the_truncation_leaf_resumes_bit_exact(full_run):
    """The env state's ``info['truncation']`` is newer than some checkpoints (a run under way when
    it was added): a checkpoint without it resumes, the flag zero-filled, to the same end state
    and history as a run never stopped."""
    import orbax.checkpoint as ocp

    run_dir, full = full_run
    d = run_dir / "before_truncation"
    runs.start(tiny_config(), d, log=lambda s: None, max_epochs=1)
    trainer = runs.get_trainer(tiny_config(), skill.load(d / "skill"), None)
    mngr = checkpoints.manager(d, 3)
    ts, meta = checkpoints.restore_checkpoint(mngr, 1, trainer)
    names = checkpoints.leaf_names(ts)
    assert "env_state.info.truncation" in names
    held = [n not in checkpoints.ADDED_LEAVES for n in names]
    policy = mngr.restore(1, args=ocp.args.Composite(policy=ocp.args.StandardRestore()))["policy"]
    old = [(n, x) for n, x, h in zip(names, jax.tree.leaves(ts), held) if h and x.size]
    mngr.delete(1)
    old_meta = {**meta, "signature": [x for x, h in zip(checkpoints.signature(ts), held) if h]}
    mngr.save(1, args=ocp.args.Composite(meta=ocp.args.JsonSave(old_meta), policy=ocp.args.StandardSave(policy),
                                         state=ocp.args.StandardSave(checkpoints._nest(*zip(*old)))))
    mngr.wait_until_finished()
    rest = runs.resume(d, log=lambda s: None)
    assert _leaves_equal(full.state, rest.state)
    strip = lambda h: [{k: v for k, v in r.items() if k not in ("wall_s", "env_steps_per_s")} for r in h]
    assert json.dumps(strip(rest.history)) == json.dumps(strip(full.history))


def test_checkpoint_arrays_are_named_by_tree_path(full_run, tmp_path):
    """Checkpoint leaves are stored under their tree paths, so they can be listed and read without
    the trainer; checkpoints of the older index layout still restore exactly."""
    import orbax.checkpoint as ocp

    run_dir, full = full_run
    d = run_dir / "full"
    epoch, shapes = checkpoints.checkpoint_metadata(d)
    assert epoch == 3 and checkpoints.checkpoint_epochs(d) == [1, 2, 3]
    named = dict(zip(checkpoints.leaf_names(full.state), jax.tree.leaves(full.state)))
    stored = {n: x for n, x in named.items() if x.size}
    assert set(shapes) == set(stored)  # every non-empty leaf, under its path, nothing else
    assert {"sac.actor_params.params.Dense_0.kernel", "obs_stats.mean", "buffer.data.obs", "env_steps"} <= set(shapes)
    assert all(shapes[n] == (tuple(x.shape), str(x.dtype)) for n, x in stored.items())
    _, actor = checkpoints.load_checkpoint_arrays(d, prefix="sac.actor_params")
    assert set(actor) == {n for n in shapes if n.startswith("sac.actor_params.")}
    for n, x in actor.items():
        np.testing.assert_array_equal(x, np.asarray(named[n]))
    with pytest.raises(checkpoints.RunError, match="no checkpoint of epoch 9"):
        checkpoints.checkpoint_metadata(d, 9)
    with pytest.raises(checkpoints.RunError, match="no stored leaf"):
        checkpoints.load_checkpoint_arrays(d, prefix="nope")
    out = subprocess.run([sys.executable, "-m", "hybrid_assembly.cli", "checkpoint", "show", str(d), "--prefix",
                          "obs_stats", "--values"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "obs_stats.mean" in out.stdout and "mean " in out.stdout and "buffer" not in out.stdout
    # A checkpoint in the older layout (leaves keyed 00000, 00001, ...; no "layout" in its meta).
    mngr = checkpoints.manager(tmp_path / "legacy", 3)
    leaves = {f"{i:05d}": x for i, x in enumerate(jax.tree.leaves(full.state)) if x.size}
    mngr.save(3, args=ocp.args.Composite(state=ocp.args.StandardSave(leaves),
                                         meta=ocp.args.JsonSave({"epoch": 3, "signature": checkpoints.signature(full.state)})))
    mngr.wait_until_finished()
    trainer = runs.get_trainer(tiny_config(), skill.load(d / "skill"), None)
    restored, _ = checkpoints.restore_checkpoint(mngr, 3, trainer)
    assert _leaves_equal(restored, full.state)
    with pytest.raises(checkpoints.RunError, match="before checkpoints named"):
        checkpoints.checkpoint_metadata(tmp_path / "legacy")


def test_wandb_logger_offline(full_run, tmp_path, monkeypatch):
    """The optional W&B logger writes an offline run (no network, no account) with the config and
    the epoch scalars; a resumed run continues the same W&B run id."""
    from hybrid_assembly.learning import loggers

    monkeypatch.setenv("WANDB_SILENT", "true")
    d = tmp_path / "wb"
    wb = loggers.WandbSettings(project="hybrid-assembly-test")
    runs.start(tiny_config(), d, log=lambda s: None, max_epochs=2, wandb=wb)
    run_id = (d / "wandb_run_id").read_text().strip()
    runs.resume(d, log=lambda s: None, wandb=wb)
    assert (d / "wandb_run_id").read_text().strip() == run_id
    logs = sorted((d / "wandb").glob(f"offline-run-*-{run_id}/run-{run_id}.wandb"))
    assert len(logs) >= 1, list((d / "wandb").iterdir())
    data = b"".join(p.read_bytes() for p in logs)
    for key in (b"mean/eval_success", b"mean/train_return", b"total_steps", b"action_space"):
        assert key in data, key
    assert (d / "tb").is_dir()  # TensorBoard is written as well
    with pytest.raises(ValueError, match="W&B mode"):
        loggers.WandbSettings(mode="cloud")
    monkeypatch.setitem(sys.modules, "wandb", None)  # not installed
    with pytest.raises(ValueError, match=r"pip install 'hybrid-assembly\[wandb\]'"):
        runs.start(tiny_config(), tmp_path / "nowb", log=lambda s: None, wandb=wb)
    assert not (tmp_path / "nowb").exists()  # refused before anything was written


def test_resume_refuses_a_mismatched_config(full_run, tmp_path):
    run_dir, _ = full_run
    d = tmp_path / "mismatch"
    runs.start(tiny_config(), d, log=lambda s: None, max_epochs=1)
    meta = json.loads((d / "config.json").read_text())
    meta["config"]["sac"]["actor_lr"] = 0.1
    (d / "config.json").write_text(json.dumps(meta))
    with pytest.raises(runs.RunError, match="sac.actor_lr"):
        runs.resume(d, log=lambda s: None)


def test_export_bundle_acts_like_the_trained_actor(full_run, tmp_path, monkeypatch):
    run_dir, res = full_run
    # Export copies the checkpoint's policy item: no trainer is built.
    monkeypatch.setattr(runs, "get_trainer", lambda *a, **k: pytest.fail("export built a trainer"))
    assert all((run_dir / "full" / "checkpoints" / str(e) / "policy").is_dir() for e in (1, 2, 3))
    # The default is the final policy; "best" picks the best evaluated snapshot on disk (success,
    # then return), the initial policy a candidate too.
    history = res.history
    evals = [r for r in history if r["eval_success"] == r["eval_success"]]
    assert [r["epoch"] for r in evals] == [0, 1, 2, 3]
    b_last = bundle.load(bundle.export_run(run_dir / "full", tmp_path / "last", log=lambda s: None))
    assert b_last.meta["provenance"]["epoch"] == 3
    best = max(evals, key=lambda r: (r["eval_success"], r["eval_return"], r["epoch"]))
    b_best = bundle.load(bundle.export_run(run_dir / "full", tmp_path / "best", log=lambda s: None, epoch="best"))
    assert b_best.meta["provenance"]["epoch"] == best["epoch"]
    # The initial policy's snapshot exports and acts as the untrained actor of the state.
    b0 = bundle.load(bundle.export_run(run_dir / "full", tmp_path / "e0", log=lambda s: None, epoch=0))
    assert b0.meta["provenance"]["epoch"] == 0 and b0.meta["provenance"]["env_steps"] == 0
    # A checkpoint's own policy item holds the same policy as that epoch's snapshot.
    import shutil

    shutil.copytree(run_dir / "full", tmp_path / "no_snapshots", ignore=shutil.ignore_patterns("policies"))
    _, from_ckpt, m_ckpt = checkpoints.load_policies(tmp_path / "no_snapshots", 3)
    _, from_snap, m_snap = checkpoints.load_policies(run_dir / "full", 3)
    assert m_ckpt["env_steps"] == m_snap["env_steps"] == [48] and m_ckpt["lead"] == m_snap["lead"]
    assert _leaves_equal(from_ckpt, from_snap)
    with pytest.raises(bundle.BundleError, match="no checkpoint or policy snapshot of epoch 99"):
        bundle.export_run(run_dir / "full", tmp_path / "x", log=lambda s: None, epoch=99)
    # The last checkpoint is the trained state: the bundle's actor is the trainer's.
    out = bundle.export_run(run_dir / "full", tmp_path / "bundle", log=lambda s: None, epoch="last")
    b = bundle.load(out)
    assert b.framework == "hgcil" and b.subgoal_every == 50 and b.env_config == tiny_config().env
    assert b.subgoal_clip is False and b.meta["subgoal_clip"] is False
    # Bundles written before the clip existed read as unclipped; a clipped one says so.
    for value, want in ((None, False), (True, True)):
        d = shutil.copytree(out, tmp_path / f"clip_{value}")
        meta = json.loads((d / "bundle.json").read_text())
        meta.pop("subgoal_clip") if value is None else meta.update(subgoal_clip=value)
        (d / "bundle.json").write_text(json.dumps(meta))
        assert bundle.load(d).subgoal_clip is want
    assert b.meta["action_space"] == "P-14" and b.meta["policy_dt"] == pytest.approx(0.05)
    ts = res.state
    obs = jax.random.normal(jax.random.PRNGKey(0), (7, b.meta["obs_size"]))
    stats = jax.tree.map(lambda x: x[0], ts.obs_stats)
    z = jnp.clip((obs - stats.mean) / stats.std, -10.0, 10.0)
    mean, _ = sac.Actor(hidden=(32, 32), action_size=b.meta["action_size"]).apply(
        jax.tree.map(lambda x: x[0], ts.sac.actor_params), z)
    np.testing.assert_allclose(b.act(obs), jnp.tanh(mean), atol=1e-6)
    # The training side acts with the same object (train.policy_of), deterministically alike.
    np.testing.assert_allclose(train.policy_of(tiny_config(), jax.tree.map(lambda x: x[0], ts)).act(obs), b.act(obs),
                               atol=1e-6)
    assert b.meta["provenance"]["env_steps"] == 48 and b.meta["lead"] == 1.0
    assert not np.allclose(b0.act(obs), b.act(obs))  # epoch 0 is the untrained actor
    p = jnp.array([-0.01, 0, 0.03, 0, 0.1, 0])
    np.testing.assert_allclose(b.skill(p, jnp.zeros(6)), skill.load(run_dir / "full" / "skill")(p, jnp.zeros(6)), atol=1e-6)
    # Corrupt, partial and foreign bundles fail clearly.
    blob = (out / "policy.msgpack").read_bytes()
    (out / "policy.msgpack").write_bytes(blob[:-10] + b"0123456789")
    with pytest.raises(bundle.BundleError, match="SHA-256"):
        bundle.load(out)
    (out / "policy.msgpack").unlink()
    with pytest.raises(bundle.BundleError, match="partial"):
        bundle.load(out)
    meta = json.loads((out / "bundle.json").read_text())
    (out / "bundle.json").write_text(json.dumps({**meta, "version": 99}))
    with pytest.raises(bundle.BundleError, match="version 99"):
        bundle.load(out)
    with pytest.raises(bundle.BundleError, match="no bundle.json"):
        bundle.load(tmp_path)

def test_an_older_run_folder_is_migrated_then_exported_as_a_copy(full_run, tmp_path, monkeypatch):
    """A run of a version before the policy store (checkpoints without a policy item, no
    snapshots) is refused by export with the migration command; after `checkpoint migrate`
    export copies the same policy as the current run's, with no trainer built."""
    import shutil

    from hybrid_assembly.cli import main
    from hybrid_assembly.learning import migrate

    run_dir, _ = full_run
    old = tmp_path / "old"
    shutil.copytree(run_dir / "full", old, ignore=shutil.ignore_patterns("policies", "bundle"))
    for e in checkpoints.checkpoint_epochs(old):
        shutil.rmtree(old / "checkpoints" / str(e) / "policy")
        f = old / "checkpoints" / str(e) / "meta" / "metadata"
        meta = json.loads(f.read_text())
        del meta["policy"]
        f.write_text(json.dumps(meta))
    assert migrate.needs_migration(old) == [f"the policies of checkpoint {e}" for e in checkpoints.checkpoint_epochs(old)]
    with pytest.raises(bundle.BundleError, match="hybrid-assembly checkpoint migrate"):
        bundle.export_run(old, tmp_path / "b_old", log=lambda s: None)
    assert main(["checkpoint", "migrate", str(old), "--check"]) == 1
    m = migrate.migrate(old, log=lambda s: None)
    assert m.snapshots == tuple(checkpoints.checkpoint_epochs(old)) and not m.reference
    assert migrate.needs_migration(old) == [] and main(["checkpoint", "migrate", str(old), "--check"]) == 0
    assert not migrate.migrate(old, log=lambda s: None).changed  # idempotent
    monkeypatch.setattr(runs, "get_trainer", lambda *a, **k: pytest.fail("export built a trainer"))
    monkeypatch.setattr(train, "load_demos", lambda *a, **k: pytest.fail("export loaded the demonstrations"))
    b_old = bundle.load(bundle.export_run(old, tmp_path / "b_old", log=lambda s: None))
    b_new = bundle.load(bundle.export_run(run_dir / "full", tmp_path / "b_new", log=lambda s: None))
    assert b_old.meta["provenance"]["epoch"] == b_new.meta["provenance"]["epoch"] == 3
    assert b_old.meta["policy_sha256"] == b_new.meta["policy_sha256"]


def test_the_reference_trajectory_is_saved_in_the_run_folder(tmp_path, monkeypatch):
    """A framework that tracks the recorded reference saves it at the run's start; reading it
    back needs no demonstrations."""
    cfg = tiny_config(framework="recorded")
    _, ref = train.trajectory_level(cfg, tmp_path)
    saved = np.load(tmp_path / train.REFERENCE_FILE)
    np.testing.assert_array_equal(saved, ref)
    assert saved.shape[1] == 6 and saved.dtype == np.float32
    monkeypatch.setattr(train, "load_demos", lambda *a, **k: pytest.fail("loaded the demonstrations again"))
    _, again = train.trajectory_level(cfg, tmp_path)
    np.testing.assert_array_equal(again, ref)



def test_cli_train_resume_and_export(full_run, tmp_path, capsys):
    from hybrid_assembly import cli

    run_dir, _ = full_run
    d = tmp_path / "cli"
    assert cli.main(["train", "--preset", "tiny", "--out", str(d), "--skill", str(run_dir / "full" / "skill")]) == 0
    out = capsys.readouterr().out
    assert "epoch    3/3" in out and "eval success" in out and "exported seed 0" in out
    assert "ETA 0:00]" in out  # the progress line's estimate of the time left
    assert (d / "bundle" / "bundle.json").exists()
    assert cli.main(["train", "--resume", str(d)]) == 2
    assert "nothing to resume" in capsys.readouterr().err
    assert cli.main(["export", str(tmp_path / "missing")]) == 2
    assert "not a training run" in capsys.readouterr().err


def test_sweep_file_preset_and_example(tmp_path_factory):
    from hybrid_assembly.learning import sweep

    example = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "sweep_action_spaces.json"
    vs = sweep.expand(sweep.load_spec(example))
    assert [v.config.env.action_space for v in vs] == ["P-9", "P-14", "P-19", "P-24"]
    assert all(v.config.total_steps == 100_000 and v.config.num_seeds == 3 and v.config.eval_every == 50 for v in vs)
    # Another task's sweep: its env config, on the distribution named; bad names refused.
    other = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "hdmi_robust_gpu.json"
    spec = sweep.load_spec(other)
    vs = sweep.expand(spec)
    assert {v.config.env.task for v in vs} == {spec["task"]} and vs[0].config.env.uncertainty is not None
    assert type(vs[0].config.env.scene) is type(train.make_config("paper", task="hdmi").env.scene)
    assert type(vs[0].config.env.scene) is not type(train.make_config("paper").env.scene)
    for bad, match in (({"task": "peg"}, "unknown task 'peg'"), ({"uncertainty": "wild"}, "robust' or 'nominal")):
        f = pathlib.Path(tmp_path_factory.mktemp("spec")) / "s.json"
        f.write_text(json.dumps({**spec, **bad}))
        with pytest.raises(ValueError, match=match):
            sweep.load_spec(f)


def test_sweep_only_and_result_sweep_files(tmp_path):
    """--only picks programs by name (a name that matches none is refused, listing them); the
    committed Result 1/2 sweep files are the paper's grids at its budget; a sweep file that does
    not vary what a result compares is refused."""
    from hybrid_assembly.experiments import learning_curves

    from hybrid_assembly.learning import sweep

    root = pathlib.Path(__file__).resolve().parents[1] / "experiments"
    cfg = learning_curves.CurvesConfig()
    r1 = sweep.expand(learning_curves.spec_for("result1", cfg, root / "result1_paper_gpu.json"))
    assert len(r1) == 8 and {(v.config.env.action_space, v.config.framework) for v in r1} == {
        (a, f) for a in ("P-9", "P-14", "P-19", "P-24") for f in ("hgcil", "vanilla")}
    r2 = sweep.expand(learning_curves.spec_for("result2", cfg, root / "result2_paper_gpu.json"))
    assert [v.config.framework for v in r2] == ["hgcil", "gcbc", "bc", "recorded"]
    for v in r1 + r2:  # the paper's budget and seeds, one SAC update per env step
        c = v.config
        assert c.num_seeds == 3 and c.num_epochs * c.steps_per_epoch_env >= 100_000
        assert c.updates_per_step == c.num_envs and c.env.action_space in ("P-9", "P-14", "P-19", "P-24")
    assert all(v.config.env.action_space == "P-14" for v in r2)
    picked = sweep.select(r2, ["framework=gcbc", "framework=bc_"])
    assert [v.config.framework for v in picked] == ["gcbc", "bc"]
    assert sweep.select(r2, []) == r2
    # A whole program name picks that program alone, though it is part of another's name.
    split = sweep.expand({"preset": "tiny", "grid": {"seed": [1, 10, 11]}})
    assert [v.name for v in split] == ["base_seed=1", "base_seed=10-11"]
    assert [v.name for v in sweep.select(split, ["base_seed=1"])] == ["base_seed=1"]
    assert len(sweep.select(split, ["base_seed"])) == 2
    with pytest.raises(ValueError, match="matches no program.*framework=hgcil_seed=0-2"):
        sweep.select(r2, ["framework=dagger"])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"preset": "paper", "grid": {"framework": ["hgcil", "gcbc"], "seed": [0]}}))
    with pytest.raises(ValueError, match="result2 compares framework"):
        learning_curves.spec_for("result2", cfg, bad)
    with pytest.raises(ValueError, match="jobs must be at least 1"):
        sweep.run(root / "result2_paper_gpu.json", tmp_path / "sw", log=lambda s: None, jobs=0)


@pytest.mark.slow
def test_sweep_parallel_jobs_and_partial_collection(tmp_path, full_run):
    """Two programs at once (each its own process), then the table; a program with
    evaluations but no final.json is drawn as partial and left out of the table."""
    from hybrid_assembly.experiments import learning_curves

    from hybrid_assembly import cli

    run_dir, _ = full_run
    spec = {"base": {**{k: list(v) if isinstance(v, tuple) else v for k, v in TINY.items()},
                     "skill_path": str(run_dir / "full" / "skill")},
            "grid": {"framework": ["hgcil", "gcbc", "bc", "recorded"], "seed": [0]}}
    f = tmp_path / "r2.json"
    f.write_text(json.dumps(spec))
    out = tmp_path / "r2"
    lines = []
    learning_curves.run("result2", learning_curves.CurvesConfig(out=out), log=lines.append, spec_path=f,
                        only=("framework=hgcil", "framework=recorded"), jobs=2)
    started = [s for s in lines if s.startswith("sweep: started")]
    assert len(started) == 2 and sum(s.startswith("sweep: ") and s.endswith(" finished") for s in lines) == 2, lines
    assert any("epoch    3/3" in s and "framework=recorded" in s for s in lines)  # the children's lines come through
    assert (out / "framework=hgcil_seed=0.log").exists()
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 3 and any("not finished" in s and "framework=gcbc_seed=0" in s for s in lines)
    # A program cut before its end: its evaluations so far are drawn and marked partial.
    (out / "framework=recorded_seed=0" / "final.json").unlink()
    lines = []
    assert cli.main(["experiment", "result2", "--spec", str(f), "--out", str(out), "--no-train"]) == 0
    final = (out / "final.csv").read_text()
    assert "recorded (partial" in final and "hgcil," in final and "gcbc" not in final


def test_sweep_shares_are_disjoint_and_collect_tabulates_them(tmp_path, full_run):
    """`--shard I/N` splits a sweep into N disjoint shares that cover it (the same on every
    machine); `--collect` writes the table of whatever finished, from any share."""
    import shutil

    from hybrid_assembly import cli
    from hybrid_assembly.learning import sweep

    root = pathlib.Path(__file__).resolve().parents[1] / "experiments"
    vs = sweep.expand(sweep.load_spec(root / "result1_paper_gpu.json"))
    for n in (1, 2, 3, len(vs), len(vs) + 2):
        shares = [[v.name for v in sweep.shard(vs, i, n)] for i in range(n)]
        flat = [x for sh in shares for x in sh]
        assert sorted(flat) == sorted(v.name for v in vs) and len(set(flat)) == len(vs)  # disjoint, covering
        assert max(map(len, shares)) - min(map(len, shares)) <= 1  # balanced
        assert shares == [[v.name for v in sweep.shard(sweep.expand(sweep.load_spec(root / "result1_paper_gpu.json")), i, n)]
                          for i in range(n)]  # deterministic
    assert sweep.parse_shard("1/4") == (1, 4)
    for bad in ("4/4", "-1/2", "1", "a/b", "0/0"):
        with pytest.raises(ValueError, match="--shard"):
            sweep.parse_shard(bad)
    # Collect: two programs "finished" by two shares (copies of a finished run), one not.
    run_dir, _ = full_run
    spec = {"preset": "tiny", "grid": {"seed": [0, 2, 4]}}
    f = tmp_path / "sw.json"
    f.write_text(json.dumps(spec))
    out = tmp_path / "sw"
    names = [v.name for v in sweep.expand(sweep.load_spec(f))]
    assert names == ["base_seed=0", "base_seed=2", "base_seed=4"]
    for name in names[:2]:
        shutil.copytree(run_dir / "full", out / name, ignore=shutil.ignore_patterns("checkpoints", "policies"))
    lines = []
    sweep.collect_all(f, out, log=lines.append)
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[1].startswith("base_seed=0,") and rows[2].startswith("base_seed=2,")
    assert any("not finished" in s and "base_seed=4" in s for s in lines) and (out / "summary.png").exists()
    assert cli.main(["sweep", str(f), "--out", str(out), "--collect", "--shard", "0/2"]) == 2
    assert cli.main(["sweep", str(f), "--out", str(out), "--shard", "2/2"]) == 2
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "none"), "--collect"]) == 2


@pytest.mark.slow  # two training processes (about 3 minutes on 2 cores)
def test_two_sweep_shares_in_two_processes_match_one_process(tmp_path, full_run):
    """Two shares of one sweep, each its own process at the same time, write the programs
    (and, collected, the table) that one process running the whole sweep writes."""
    import csv
    import subprocess
    import sys

    from hybrid_assembly.learning import sweep

    run_dir, _ = full_run
    spec = {"base": {**{k: list(v) if isinstance(v, tuple) else v for k, v in TINY.items()},
                     "skill_path": str(run_dir / "full" / "skill")}, "grid": {"seed": [0, 2]}}
    f = tmp_path / "sweep.json"
    f.write_text(json.dumps(spec))
    one = sweep.run(f, tmp_path / "one", log=lambda s: None)
    procs = [subprocess.Popen([sys.executable, "-m", "hybrid_assembly.cli", "sweep", str(f), "--out", str(tmp_path / "two"),
                               "--shard", f"{i}/2"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in range(2)]
    outs = [p.communicate(timeout=900)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert "1 of 2 programs" in outs[0] and "share 0 of 2" in outs[0] and "share 1 of 2" in outs[1]
    assert not (tmp_path / "two" / "results.csv").exists()
    sweep.collect_all(f, tmp_path / "two", log=lambda s: None)
    read = lambda d: list(csv.DictReader(open(d / "results.csv")))
    a, b = read(one), read(tmp_path / "two")
    assert [r["program"] for r in a] == [r["program"] for r in b] == ["base_seed=0", "base_seed=2"]
    # This process has one CPU device, the CLI's children one per core (their env batch split
    # over them): the same programs up to float rounding (1.9e-4 relative measured, on a
    # peak-force interval).
    for ra, rb in zip(a, b):
        for k in ra:
            if k.startswith("eval_"):
                np.testing.assert_allclose(float(ra[k]), float(rb[k]), rtol=1e-3, atol=1e-6, err_msg=k)


@pytest.mark.slow
def test_sweep_groups_seeds_and_resumes(tmp_path, full_run):
    from hybrid_assembly.learning import sweep

    run_dir, _ = full_run
    spec = {"base": {**{k: list(v) if isinstance(v, tuple) else v for k, v in TINY.items()},
                     "skill_path": str(run_dir / "full" / "skill")}, "grid": {"seed": [0, 1, 5]}}
    f = tmp_path / "sweep.json"
    f.write_text(json.dumps(spec))
    vs = sweep.expand(sweep.load_spec(f))
    assert [(v.config.seed, v.config.num_seeds) for v in vs] == [(0, 2), (5, 1)]
    out = sweep.run(f, tmp_path / "sw", log=lambda s: None)
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[0].startswith("program,seed")
    assert (out / "summary.png").exists()
    # Re-running skips finished programs.
    lines = []
    sweep.run(f, tmp_path / "sw", log=lines.append)
    assert sum("done already" in s for s in lines) == 2
    # vmapped seed 1 of the (0, 2) program is the seed-1 run alone, up to float rounding (batched matmuls).
    import csv

    vm = [r for r in csv.DictReader(open(out / "base_seed=0-1" / "metrics.csv")) if r["seed"] == "1"]
    solo = runs.start(tiny_config(seed=1, skill_path=str(run_dir / "full" / "skill")), tmp_path / "solo", log=lambda s: None)
    np.testing.assert_allclose([float(r["critic_loss"]) for r in vm], [r["critic_loss"] for r in solo.history], rtol=1e-3)
    np.testing.assert_allclose([float(r["eval_return"]) for r in vm], [r["eval_return"] for r in solo.history], rtol=1e-3)


@pytest.mark.slow  # CI time (about a minute of MJX compilation on 2 cores)
def test_sharded_over_four_fake_devices(full_run, tmp_path):
    """The env batch shards over 4 (fake CPU) devices and trains as on one device (this process)."""
    run_dir, _ = full_run
    skill_dir = run_dir / "full" / "skill"
    cfg = tiny_config(skill_path=str(skill_dir))
    pol, _ = train.trajectory_level(cfg, None)
    tr = runs.get_trainer(cfg, pol, None)
    ts = tr.init(0)
    run_epoch = runs.compiled(tr, ts, cfg)[0]  # full_run's program, already compiled
    for _ in range(2):
        ts, m = run_epoch(ts)
    want = {"qpos": np.asarray(ts.env_state.pipeline_state.data.qpos), "critic": float(m["critic_loss"][0]),
            "reward": np.asarray(ts.ep_return)}
    script = tmp_path / "shard.py"
    script.write_text(f"""
import json, jax, numpy as np
from hybrid_assembly.learning import runs, train
assert len(jax.devices()) == 4, jax.devices()
cfg = train.make_config("tiny", {{"skill_path": {str(skill_dir)!r}}})
try:
    train.make_mesh(6, num_devices=4)
    raise SystemExit("6 envs on 4 devices should be refused")
except ValueError as e:
    assert "does not split" in str(e), e
assert train.make_mesh(6).devices.size == 3  # by default the most devices that 6 envs split over
pol, _ = train.trajectory_level(cfg, None)
tr = train.make_trainer(cfg, train.build_env(cfg, pol, None))
ts = tr.init(0)
for _ in range(2):
    ts, m = tr.epoch(ts)
leaf = ts.env_state.pipeline_state.data.qpos
print("RESULT" + json.dumps({{"devices": len(leaf.sharding.device_set), "mesh": tr.mesh.devices.size,
      "qpos": np.asarray(leaf).tolist(), "critic": float(m["critic_loss"][0]), "reward": np.asarray(ts.ep_return).tolist()}}))
""")
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "JAX_PLATFORMS": "cpu"}
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=900, env=env,
                       cwd=pathlib.Path(__file__).parents[1])
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.split("RESULT")[1])
    assert res["devices"] == 4 and res["mesh"] == 4
    np.testing.assert_allclose(res["qpos"], want["qpos"], atol=1e-5)
    np.testing.assert_allclose(res["reward"], want["reward"], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(res["critic"], want["critic"], rtol=1e-3)
    with pytest.raises(ValueError, match="local devices exist"):
        train.make_mesh(4, num_devices=len(jax.local_devices()) + 1)


def test_consecutive_episodes_of_a_slot_start_differently(full_run):
    """Finished envs restart from fresh resets (new start pose, new sensor-noise key): the
    sensor zero taken at reset, which depends on the start's orientation, differs between
    consecutive episodes of every slot."""
    run_dir, _ = full_run
    cfg = tiny_config(skill_path=str(run_dir / "full" / "skill"))
    pol, _ = train.trajectory_level(cfg, None, log=lambda s: None)
    tr = runs.get_trainer(cfg, pol, None)
    ts = tr.init(0)
    run_epoch = runs.compiled(tr, ts, cfg)[0]
    records = []
    for _ in range(7):  # 28 steps of 12-step episodes: every slot restarts twice
        ts, _ = run_epoch(ts)
        ps = ts.env_state.pipeline_state
        records.append((np.asarray(ps.step)[0], np.asarray(ps.calib.zero)[0]))
    restarts = 0
    for (s0, z0), (s1, z1) in zip(records, records[1:]):
        new = s1 < s0
        restarts += int(new.sum())
        assert (np.abs(z1[new] - z0[new]).max(axis=-1) > 1e-6).all()
    assert restarts >= 2 * cfg.num_envs


def test_training_and_evaluation_draw_a_cell_per_episode(full_run):
    """On a run's uncertainty every training episode and every evaluation episode has its own
    cell (belief errors and model draws): the restarted slots draw new ones, and the
    evaluation's cells (from its fixed keys) are not the training's."""
    run_dir, _ = full_run
    cfg = tiny_config(skill_path=str(run_dir / "full" / "skill"))
    assert not cfg.env.uncertainty.nominal  # training's default: the task's robust distribution
    pol, _ = train.trajectory_level(cfg, None, log=lambda s: None)
    tr = runs.get_trainer(cfg, pol, None)
    ts = tr.init(0)
    run_epoch = runs.compiled(tr, ts, cfg)[0]
    fixtures = [np.asarray(ts.env_state.pipeline_state.calib.fixture)[0]]
    for _ in range(4):
        ts, _ = run_epoch(ts)
        fixtures.append(np.asarray(ts.env_state.pipeline_state.calib.fixture)[0])
    fx = np.concatenate(fixtures)
    lim = np.array([*cfg.env.uncertainty.fixture_xy, cfg.env.uncertainty.fixture_yaw])
    assert np.all(np.abs(fx) <= lim + 1e-7)
    assert len({tuple(np.round(f, 9)) for f in fx}) > cfg.num_envs  # new episodes, new draws
    ev_state = jax.jit(jax.vmap(tr.env.reset))(train.eval_keys(cfg.seed, cfg.eval_envs))
    ev_fx = np.asarray(ev_state.pipeline_state.calib.fixture)
    assert not any(np.allclose(e, f) for e in ev_fx for f in fx)


def test_behaviour_actions_deterministic_envs_and_warmup():
    """Training acts with samples, ``tanh(mean)`` in the first ``deterministic_envs`` envs, and
    uniform noise during a random warm-up."""
    pol = policy_lib.Policy.init(jax.random.PRNGKey(0), 5, 3, (8,), True)
    obs = jax.random.normal(jax.random.PRNGKey(1), (6, 5))
    key = (jax.random.PRNGKey(2), jax.random.PRNGKey(3))
    det = np.asarray(pol.act(obs))
    cfg = tiny_config(num_envs=6, deterministic_envs=2)
    a = np.asarray(train.behaviour_actions(cfg, pol, obs, key, 0)[0])
    np.testing.assert_array_equal(a[:2], det[:2])
    assert (np.abs(a[2:] - det[2:]).max(axis=1) > 1e-3).all()
    plain = np.asarray(train.behaviour_actions(tiny_config(num_envs=6), pol, obs, key, 0)[0])
    np.testing.assert_array_equal(plain[2:], a[2:])  # the same samples elsewhere
    warm = tiny_config(num_envs=6, random_warmup=True, learning_starts=100)
    w = np.asarray(train.behaviour_actions(warm, pol, obs, key, 50)[0])
    assert np.abs(w - plain).max() > 1e-3 and np.all(np.abs(w) <= 1)
    np.testing.assert_array_equal(np.asarray(train.behaviour_actions(warm, pol, obs, key, 100)[0]), plain)
    with pytest.raises(ValueError, match="deterministic_envs"):
        tiny_config(deterministic_envs=5)


def test_correlated_exploration_is_an_ar1_process_with_a_normal_marginal():
    """With ``exploration_corr = rho`` each env's noise continues the last step's: lag-1
    correlation rho, standard-normal marginal, and the action is ``tanh(mean + std * eps)``."""
    cfg = tiny_config(num_envs=64, exploration_corr=0.9)
    pol = policy_lib.Policy.init(jax.random.PRNGKey(0), 5, 3, (8,), True)
    obs = jnp.zeros((64, 5))
    step = jax.jit(lambda n, k: train.behaviour_actions(cfg, pol, obs, (k, k), 0, n))
    noise, trace = jax.random.normal(jax.random.PRNGKey(1), (64, 3)), []
    for i in range(400):
        a, noise = step(noise, jax.random.PRNGKey(100 + i))
        trace.append(np.asarray(noise))
    eps = np.stack(trace)[50:]  # [T, env, action]
    assert abs(eps.std() - 1.0) < 0.05
    lag1 = np.mean(eps[1:] * eps[:-1]) / np.mean(eps**2)
    assert abs(lag1 - 0.9) < 0.03
    np.testing.assert_allclose(np.asarray(a), np.asarray(pol.act_with_noise(obs, noise)), atol=1e-6)
    with pytest.raises(ValueError, match="exploration_corr"):
        tiny_config(exploration_corr=1.0)
