import subprocess
import sys

import pytest

from hybrid_assembly import cli


def test_env_info_prints_the_model(capsys):
    assert cli.main(["env", "info"]) == 0
    out = capsys.readouterr().out
    assert "Contact pairs (9)" in out and "shoulder_pan" in out and "P-14: size 14" in out
    assert "policy 20 Hz (25 ticks/step)" in out


def test_bad_commands(capsys):
    assert cli.main(["env", "fly"]) == 2
    assert "unknown command" in capsys.readouterr().err
    assert cli.main(["envs", "info"]) == 2
    assert cli.main([]) == 0
    assert cli.main(["env", "info", "--set", "scene.clearence=0.001"]) == 2
    assert "unknown config field" in capsys.readouterr().err


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    """Each case: one 'error:' line naming the problem, status 2, no traceback, files intact."""
    blocker = tmp_path / "a_file"
    blocker.write_text("keep me")
    missing = tmp_path / "missing"
    cases = [
        (["train", "--set", "num_envs=abc"], "num_envs: expected int, got 'abc'"),
        (["train", "--set", "num_envs=0"], "num_envs must be >= 1"),
        (["train", "--set", "scene.clearance=0.0006", "nonsense=1"], "unknown config field"),
        (["train", "--out", str(blocker / "run")], str(blocker)),
        (["train", "--out", str(tmp_path / "r"), "--skill", str(missing)], "a skill policy folder"),
        (["train", "--resume", str(missing)], "is not a training run"),
        (["export", str(missing)], "is not a training run"),
        (["deploy", "run", "--bundle", str(missing)], "is not a policy bundle"),
        (["deploy", "eval", "--bundle", str(blocker)], "is not a policy bundle"),
        (["sweep", str(missing)], "not found"),
        (["experiment", "baselines", "--starts", "0"], "--starts must be >= 1"),
        (["experiment", "baselines", "--per-axis", "--out", str(tmp_path / "r"), "--set", "env.action_space=P-9"],
         "--per-axis needs an action space with a selection per axis"),
        (["experiment", "baselines", "--actions", "bogus", "--out", str(tmp_path / "r")], "--actions: unknown ['bogus']"),
        (["experiment", "baselines", "--actions", "position but z 0.5 (s 1 1 0.5 1 1 1)", "--out", str(tmp_path / "r"),
          "--set", "env.action_space=P-9"], "the per-axis actions need an action space with a selection per axis"),
        (["experiment", "baselines", "--force-twist", "0.02", "--twist-below", "0"], "--twist-below must be > 0 mm"),
        (["experiment", "baselines", "--twist-on", "neutral a = 0 (s 0.5, K_p^p 10)"], "give the gains with --force-twist"),
        (["experiment", "baselines", "--force-twist", "-1"], "gain must be >= 0"),
        (["experiment", "baselines", "--force-twist", "0.02", "--twist-on", "position but z 0.5 (s 1 1 0.5 1 1 1)",
          "--out", str(tmp_path / "r"), "--set", "env.action_space=P-9"], "needs an action space with a selection per axis"),
        (["experiment", "baselines", "--force-twist", "0.02", "--twist-on", "bogus", "--out", str(tmp_path / "r")],
         "--twist-on must name one of the table's actions"),
        (["deploy", "run", "--episodes", "0"], "--episodes and --max-steps must be >= 1"),
        (["deploy", "run", "--episodes", "-2"], "--episodes and --max-steps must be >= 1"),
        (["deploy", "eval", "--episodes", "0"], "--episodes must be >= 1"),
        (["deploy", "run", "--set", "scene.clearence=0.0008"], "unknown config field"),
        (["deploy", "eval", "--set", "start_range=[0.01]"], "start_range must have 6 entries"),
        (["env", "rollout", "--out", str(tmp_path / "r"), "--set", "start_pose=[NaN, 0, 0.04, 0, 0, 0]"],
         "start_pose must be finite"),
        (["bench", "tick", "--parts", "measure", "gravity", "--out", str(tmp_path / "t.jsonl")], "unknown --parts ['gravity']"),
    ]
    for argv, needle in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("error: ") and needle in err and "Traceback" not in err, (argv, err)
    assert blocker.read_text() == "keep me"
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())


@pytest.mark.slow  # CI time (about a minute of MJX compilation on 2 cores)
def test_rollout_writes_plot_and_csv(tmp_path):
    # Noise off: the same env and path as the session's scripted_runs fixture, so the two share
    # one compilation through the session's XLA cache (the subprocess inherits it).
    out = subprocess.run([sys.executable, "-m", "hybrid_assembly.cli", "env", "rollout", "--out", str(tmp_path),
                          "--set", "ft_noise_std=[0.0,0.0]"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "success:          True" in out.stdout
    assert "peak force:" in out.stdout
    png = (tmp_path / "rollout.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    rows = (tmp_path / "rollout.csv").read_text().splitlines()
    assert rows[0].startswith("time,target_x") and len(rows) > 100
    import json

    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["config"]["action_space"] == "P-14" and cfg["command"]["path"] == "insertion"


def test_demos_validate_names_file_and_row(tmp_path, capsys):
    good = tmp_path / "good.csv"
    good.write_text("time,x,y,z,phi,theta,psi\n0.0,0.01,0,0.02,0,0.1,0\n0.004,0,0,0,0,0,0\n")
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x,y,z,phi,theta,psi\n0.0,0.01,0,0.02,0,0.1,0\n0.004,nan,0,0,0,0,0\n0.008,0,0,0,0,0,0\n")
    assert cli.main(["demos", "validate", "--paths", str(good)]) == 0
    assert cli.main(["demos", "validate", "--paths", str(tmp_path)]) == 1
    out = capsys.readouterr()
    text = out.out + out.err
    assert "bad.csv" in text and "row 2" in text and "column x" in text
