"""experiment compare: learning curves of runs side by side, from their metrics.csv."""

import csv
import json

import numpy as np
import pytest
from hybrid_assembly.experiments import learning_curves

from hybrid_assembly import cli


def _fake_run(path, seeds, success):
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps({"config": {"seed": seeds[0], "num_seeds": len(seeds)}}))
    with open(path / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["epoch", "seed", "env_steps", "wall_s", "train_return", "eval_return", "eval_success"])
        for i, s in enumerate(success):
            for seed in seeds:
                w.writerow([i * 10, seed, i * 4000, 60.0 * i, 1.0, 100 * s, s])
                w.writerow([i * 10 + 5, seed, i * 4000 + 2000, 60.0 * i + 30, 1.0, "nan", "nan"])  # not evaluated


def test_compare_writes_curves_and_the_final_table(tmp_path):
    _fake_run(tmp_path / "a", [0], [0.0, 0.5, 1.0, 0.25])
    _fake_run(tmp_path / "b", [3, 4], [1.0, 0.0, 0.75, 0.75])
    out = learning_curves.compare_runs(tmp_path / "cmp", [("scratch", tmp_path / "a"), ("from L", tmp_path / "b")], a=0.5)
    assert (out / "curves.png").stat().st_size > 1000
    rows = list(csv.DictReader(open(out / "curves.csv")))
    assert len(rows) == 4 + 2 * 4  # evaluated rows only, every seed
    a = [float(r["eval_success_ema"]) for r in rows if r["variant"] == "scratch"]
    np.testing.assert_allclose(a, [0.0, 0.25, 0.625, 0.4375])  # y_t = 0.5 y_{t-1} + 0.5 x_t
    final = list(csv.DictReader(open(out / "final.csv")))
    assert [(r["run"], r["seed"], r["best_success"], r["best_at_env_steps"], r["last_success"]) for r in final] == [
        ("scratch", "0", "1.0", "8000", "0.25"), ("from L", "3", "1.0", "0", "0.75"), ("from L", "4", "1.0", "0", "0.75")]


def test_compare_pools_runs_with_one_label(tmp_path):
    """Runs given one label pool their seeds into one curve; a seed given twice is refused."""
    _fake_run(tmp_path / "a", [0], [0.0, 1.0])
    _fake_run(tmp_path / "b", [1, 2], [1.0, 0.5])
    out = learning_curves.compare_runs(tmp_path / "cmp", [("scratch", tmp_path / "a"), ("scratch", tmp_path / "b")])
    final = list(csv.DictReader(open(out / "final.csv")))
    assert [(r["run"], r["seed"]) for r in final] == [("scratch", "0"), ("scratch", "1"), ("scratch", "2")]
    with pytest.raises(ValueError, match=r"seed\(s\) \[0\] already in the runs labelled 'scratch'"):
        learning_curves.compare_runs(tmp_path / "cmp2", [("scratch", tmp_path / "a"), ("scratch", tmp_path / "a")])


def test_compare_refuses_bad_input(tmp_path, capsys):
    _fake_run(tmp_path / "a", [0], [0.5])
    assert cli.main(["experiment", "compare", "--runs", str(tmp_path / "a"), "--labels", "x", "y"]) == 2
    assert capsys.readouterr().err.strip() == "error: 2 labels for 1 runs"
    assert cli.main(["experiment", "compare", "--runs", str(tmp_path / "nothing")]) == 2
    assert "holds no run" in capsys.readouterr().err
    assert cli.main(["experiment", "compare", "--runs", str(tmp_path / "a"), "--ema", "1"]) == 2
    assert "--ema must be in [0, 1)" in capsys.readouterr().err


def test_compare_without_smoothing_plots_the_evaluations(tmp_path, capsys):
    """``--ema 0``: the curves are the evaluations as they are (runs evaluated a few times)."""
    _fake_run(tmp_path / "a", [0], [0.0, 0.5, 1.0, 0.25])
    assert cli.main(["experiment", "compare", "--runs", str(tmp_path / "a"), "--ema", "0",
                     "--out", str(tmp_path / "cmp")]) == 0
    rows = list(csv.DictReader(open(tmp_path / "cmp" / "curves.csv")))
    assert [float(r["eval_success_ema"]) for r in rows] == [0.0, 0.5, 1.0, 0.25]


def test_bench_plot_draws_series_from_a_results_file(tmp_path):
    """bench plot groups mjx_env rows by device, build and setting (one-batch series dropped)
    and refuses a file with nothing to draw."""
    import json

    from hybrid_assembly import cli
    from hybrid_assembly.sim import bench

    rows = [{"benchmark": "mjx_env", "batch": b, "value": v, "memory_bytes_per_env": 3e4, "device": "gpu:NVIDIA H200",
             "git_sha": "abcdef0123", "overrides": {"action_space": "P-14", **ov}}
            for b, v, ov in ((256, 8e3, {}), (4096, 5e4, {}), (16384, 2e5, {"scene.max_contact_points": 8}),
                             (65536, 2.7e5, {"scene.max_contact_points": 8}), (1024, 9e3, {"ik_solver": "cholesky"}))]
    rows.append({"benchmark": "cpu_mujoco", "batch": 256, "value": 1e6})
    f = tmp_path / "results.jsonl"
    f.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    series = bench.scaling_series(rows)
    assert list(series) == ["H200, defaults (git abcdef0)", "H200, max_contact_points=8 (git abcdef0)"]
    assert [r["batch"] for r in series["H200, defaults (git abcdef0)"]] == [256, 4096]
    out = tmp_path / "fig" / "scaling.png"
    assert cli.main(["bench", "plot", "--results", str(f), "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    f.write_text(json.dumps(rows[-1]) + "\n")
    assert cli.main(["bench", "plot", "--results", str(f), "--out", str(out)]) == 2
    assert cli.main(["bench", "plot", "--results", str(tmp_path / "none.jsonl"), "--out", str(out)]) == 2
