"""Combined learning: guided env, trainer, checkpoints with exact resume, export bundles, CLI.

One tiny run (4 envs, collisions off so MJX compiles fast on the CPU) is trained once for the
module and reused.
"""

import json
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybrid_assembly import bundle, configs, guidance, runs, sac, skill, train

TINY = {"num_envs": 4, "total_steps": 48, "steps_per_epoch": 4, "updates_per_step": 2, "learning_starts": 16,
        "eval_envs": 2, "sac.hidden": [32, 32], "sac.batch_size": 32, "replay_capacity": 1000, "eval_every": 1,
        "checkpoint_every": 1, "skill.steps": 200, "skill.eval_every": 100, "env.episode_length": 12,
        "env.scene.collisions": False}


def tiny_config(**extra):
    return train.make_config("cpu", {**TINY, **extra})


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    res = runs.start(tiny_config(), d / "full", log=lambda s: None)
    return d, res


def _leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True) for x, y in zip(la, lb))


def test_running_stats_match_numpy():
    x = np.random.default_rng(0).normal(3.0, 2.0, (50, 5)).astype(np.float32)
    st = train.RunningStats.create(5)
    for chunk in np.split(x, [7, 20, 33]):
        st = st.update(jnp.asarray(chunk))
    np.testing.assert_allclose(st.mean, x.mean(0), rtol=1e-5)
    np.testing.assert_allclose(st.std, x.std(0, ddof=1), rtol=1e-4)
    z = train.normalize(st, jnp.asarray(x))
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


def test_guided_env_targets(full_run):
    """hgcil holds the sub-goal between multiples of n; vanilla tracks p_h; recorded follows the demo."""
    run_dir, _ = full_run
    pol = skill.load(run_dir / "full" / "skill")
    cfg = tiny_config()
    base = train.build_env(cfg, pol, None).unwrapped
    key = jax.random.PRNGKey(3)
    a = jnp.zeros(base.action_size)
    g = guidance.GuidedEnv(base, "hgcil", pol, subgoal_every=2)
    reset, step = jax.jit(g.reset), jax.jit(g.step)
    s0 = reset(key)
    p0 = base.measure(s0.pipeline_state.data, s0.pipeline_state.ft_zero, s0.pipeline_state.ft_bias, jnp.zeros(6)).p
    np.testing.assert_allclose(s0.pipeline_state.target, pol(p0, jnp.zeros(6)), atol=1e-6)
    np.testing.assert_allclose(s0.obs[:6], (s0.pipeline_state.target - p0) / jnp.asarray(base.config.reward.p_max), atol=1e-5)
    s1 = step(s0, a)
    np.testing.assert_array_equal(s1.pipeline_state.target, s0.pipeline_state.target)  # step 1: held
    s2 = step(s1, a)
    p2 = base.measure(s2.pipeline_state.data, s2.pipeline_state.ft_zero, s2.pipeline_state.ft_bias, jnp.zeros(6)).p
    np.testing.assert_allclose(s2.pipeline_state.target, pol(p2, jnp.zeros(6)), atol=1e-6)  # step 2: new sub-goal
    assert not np.allclose(s2.pipeline_state.target, s0.pipeline_state.target)
    v = guidance.GuidedEnv(base, "vanilla")
    np.testing.assert_array_equal(jax.jit(v.reset)(key).pipeline_state.target, np.zeros(6))
    ref = np.linspace(np.ones(6) * 0.01, np.zeros(6), 5).astype(np.float32)
    r = guidance.GuidedEnv(base, "recorded", reference=ref)
    rs = jax.jit(r.reset)(key)
    np.testing.assert_allclose(rs.pipeline_state.target, ref[1])
    for _ in range(6):
        rs = jax.jit(r.step)(rs, a)
    np.testing.assert_allclose(rs.pipeline_state.target, ref[-1])
    with pytest.raises(ValueError, match="needs a trained hgcil"):
        guidance.GuidedEnv(base, "hgcil")
    with pytest.raises(ValueError, match="needs a gcbc"):
        guidance.GuidedEnv(base, "gcbc", pol)


def test_run_outputs(full_run):
    run_dir, res = full_run
    d = run_dir / "full"
    assert res.finished and res.epochs_done == 3
    rows = (d / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("epoch,seed,env_steps") and len(rows) == 4
    assert [r["env_steps"] for r in res.history] == [16, 32, 48]
    # Learning starts at 16 env steps (the 4th training step): 2 updates, then 8 per epoch.
    assert [r["grad_steps"] for r in res.history] == [2, 10, 18]
    final = json.loads((d / "final.json").read_text())
    assert set(final["final_eval"]) == set(train.EVAL_KEYS)
    assert 0.0 <= final["final_success_mean"] <= 1.0
    assert any(p.name.startswith("events.out.tfevents") for p in (d / "tb").iterdir())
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


def test_resume_refuses_a_mismatched_config(full_run, tmp_path):
    run_dir, _ = full_run
    d = tmp_path / "mismatch"
    runs.start(tiny_config(), d, log=lambda s: None, max_epochs=1)
    meta = json.loads((d / "config.json").read_text())
    meta["config"]["sac"]["actor_lr"] = 0.1
    (d / "config.json").write_text(json.dumps(meta))
    with pytest.raises(runs.RunError, match="sac.actor_lr"):
        runs.resume(d, log=lambda s: None)


def test_export_bundle_acts_like_the_trained_actor(full_run, tmp_path):
    run_dir, res = full_run
    out = bundle.export_run(run_dir / "full", tmp_path / "bundle", log=lambda s: None)
    b = bundle.load(out)
    assert b.framework == "hgcil" and b.subgoal_every == 50 and b.env_config == tiny_config().env
    assert b.meta["action_space"] == "P-14" and b.meta["policy_dt"] == pytest.approx(0.05)
    ts = res.state
    obs = jax.random.normal(jax.random.PRNGKey(0), (7, b.meta["obs_size"]))
    stats = jax.tree.map(lambda x: x[0], ts.obs_stats)
    want = sac.select_action(jax.tree.map(lambda x: x[0], ts.sac.actor_params), train.normalize(stats, obs),
                             jax.random.PRNGKey(1), deterministic=True)
    np.testing.assert_allclose(b.act(obs), want, atol=1e-6)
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


def test_cli_train_resume_and_export(full_run, tmp_path, capsys):
    from hybrid_assembly import cli

    run_dir, _ = full_run
    sets = [f"{k}={json.dumps(v)}" for k, v in TINY.items()]
    d = tmp_path / "cli"
    assert cli.main(["train", "--out", str(d), "--skill", str(run_dir / "full" / "skill"), "--set", *sets]) == 0
    out = capsys.readouterr().out
    assert "epoch    3/3" in out and "eval success" in out and "exported seed 0" in out
    assert (d / "bundle" / "bundle.json").exists()
    assert cli.main(["train", "--resume", str(d)]) == 2
    assert "nothing to resume" in capsys.readouterr().err
    assert cli.main(["export", str(tmp_path / "missing")]) == 2
    assert "not a training run" in capsys.readouterr().err


def test_sweep_groups_seeds_and_resumes(tmp_path, full_run):
    from hybrid_assembly import sweep

    run_dir, _ = full_run
    spec = {"base": {**TINY, "skill_path": str(run_dir / "full" / "skill")}, "grid": {"seed": [0, 1, 5]}}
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
    # vmapped seed 1 of the (0, 2) program is the seed-1 run alone.
    import csv

    vm = [r for r in csv.DictReader(open(out / "base_seed=0-1" / "metrics.csv")) if r["seed"] == "1"]
    solo = runs.start(tiny_config(seed=1, skill_path=str(run_dir / "full" / "skill")), tmp_path / "solo", log=lambda s: None)
    np.testing.assert_allclose([float(r["critic_loss"]) for r in vm], [r["critic_loss"] for r in solo.history], rtol=1e-5)
    np.testing.assert_allclose([float(r["eval_return"]) for r in vm], [r["eval_return"] for r in solo.history], rtol=1e-5)


@pytest.mark.skipif(os.environ.get("HA_SKIP_SUBPROCESS") == "1", reason="subprocess tests disabled")
def test_sharded_over_four_fake_devices(full_run, tmp_path):
    """The env batch shards over 4 (fake CPU) devices and trains as on one device."""
    run_dir, _ = full_run
    script = tmp_path / "shard.py"
    script.write_text(f"""
import json, jax, numpy as np
from hybrid_assembly import train, skill
assert len(jax.devices()) == 4, jax.devices()
cfg = train.make_config("cpu", {{**json.loads({json.dumps(json.dumps(TINY))}), "total_steps": 32}})
pol = skill.load({str(run_dir / 'full' / 'skill')!r})
genv = train.build_env(cfg, pol, None)
out = {{}}
for nd in (1, 4):
    tr = train.make_trainer(cfg, genv, num_devices=nd)
    ts = tr.init()
    ts, m = tr.epoch(ts)
    ts, m = tr.epoch(ts)
    leaf = ts.env_state.pipeline_state.data.qpos
    out[nd] = {{"devices": len(leaf.sharding.device_set), "qpos": np.asarray(leaf).tolist(),
               "critic": float(m["critic_loss"][0]), "eval": float(tr.evaluate(ts)["return"][0])}}
print("RESULT" + json.dumps(out))
""")
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "JAX_PLATFORMS": "cpu"}
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=900, env=env,
                       cwd=pathlib.Path(__file__).parents[1])
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.split("RESULT")[1])
    assert res["1"]["devices"] == 1 and res["4"]["devices"] == 4
    np.testing.assert_allclose(res["4"]["qpos"], res["1"]["qpos"], atol=1e-5)
    np.testing.assert_allclose(res["4"]["critic"], res["1"]["critic"], rtol=1e-4)
    np.testing.assert_allclose(res["4"]["eval"], res["1"]["eval"], rtol=1e-4)
