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


def test_compare_refuses_bad_input(tmp_path):
    _fake_run(tmp_path / "a", [0], [0.5])
    with pytest.raises(SystemExit, match="2 labels for 1 runs"):
        cli.main(["experiment", "compare", "--runs", str(tmp_path / "a"), "--labels", "x", "y"])
    with pytest.raises(SystemExit, match="holds no run"):
        cli.main(["experiment", "compare", "--runs", str(tmp_path / "nothing")])
