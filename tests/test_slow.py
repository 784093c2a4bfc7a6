"""Learning at full size, outside CI (``python -m pytest -m slow tests/test_slow.py``).

* The README's main job: ``hybrid-assembly train`` (CPU preset, 12K env steps on the robust
  distribution), run as a user runs it (its own process, so the CLI's one CPU device per core
  applies, and an empty compilation cache), within 10 minutes on two cores with the skill
  training and the compilations; its final policy beats its initial one by at least 25 points
  on the 64 held-out episodes, its last progress line says so, and ``deploy run`` of its bundle
  seats in at least half of 8 episodes of the nominal cell.
* The shipped bundle: ``deploy eval`` over 32 starts seats at least 90 % in MJX and in the CPU
  wrapper, peak force below the fail-safe limit.
* The bundle trained on the robust distribution: the same, and ``deploy stress`` (16 episodes
  per condition) at least 90 % nominal and 80 % under every condition.
"""

import json
import os
import re
import subprocess
import sys
import time

import pytest

from conftest import USER_ENV

from hybrid_assembly import cli, paths


@pytest.mark.slow
def test_main_job_learns_within_ten_minutes_and_its_bundle_inserts(tmp_path, capsys):
    run = tmp_path / "train"
    # The user's environment, without the suite's compile-fast XLA flags (conftest.USER_ENV).
    env = {**USER_ENV, "JAX_PLATFORMS": "cpu", "HYBRID_ASSEMBLY_CACHE_DIR": str(tmp_path / "xla")}
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "hybrid_assembly.cli", "train", "--out", str(run)], env=env,
                       capture_output=True, text=True, timeout=1200)
    wall = time.perf_counter() - t
    assert p.returncode == 0, p.stderr[-3000:]
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("seed 0:")]
    print(p.stdout[-1500:], f"\nwhole command: {wall:.0f} s")
    assert wall < 600
    # The last progress line: initial against final policy, each with its interval, and the change.
    m = re.match(r"seed 0: initial policy ([\d.]+) \[[\d.]+-[\d.]+\].*final policy ([\d.]+) \[[\d.]+-[\d.]+\]"
                 r".*\(([+-]\d+) points, 64 held-out episodes\)", lines[-1])
    assert m, lines
    initial, final, change = float(m[1]), float(m[2]), int(m[3])
    summary = json.loads((run / "final.json").read_text())["final_eval"]
    assert summary["success"][0] == pytest.approx(final, abs=0.006)
    assert final >= initial + 0.25 and change >= 25, lines[-1]
    out = tmp_path / "deploy"
    assert cli.main(["deploy", "run", "--bundle", str(run / "bundle"), "--episodes", "8", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    seated = sum(e["success"] for e in summary["episodes"])
    print(capsys.readouterr().out[-2000:])
    assert seated >= 4, [e["outcome"] for e in summary["episodes"]]


@pytest.mark.slow
def test_shipped_bundle_inserts_in_mjx_and_on_the_cpu_wrapper(tmp_path):
    b = paths.ASSETS_DIR / "bundles" / "hgcil_sac_p14"
    assert cli.main(["deploy", "eval", "--bundle", str(b), "--episodes", "32", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    for sim in ("mjx", "cpu_mujoco"):
        assert s[sim]["success_rate"] >= 0.9, s
        assert s[sim]["max_peak_force_n"] < 30.0, s


@pytest.mark.slow
def test_the_bundle_records_the_distribution_it_was_trained_on(tmp_path):
    """A tiny run on a narrowed robust distribution trains end to end; its bundle says which
    cells it was trained on, and deploys on the nominal cell."""
    import numpy as np

    from hybrid_assembly.deployment import bundle
    from hybrid_assembly.learning import runs, train

    cfg = train.make_config("tiny", {"env.uncertainty.friction_range": (0.25, 0.45)})
    res = runs.start(cfg, tmp_path / "dr", log=lambda s: None)
    assert np.all(np.isfinite([r["train_return"] for r in res.history if not np.isnan(r["train_return"])]))
    out = bundle.export_run(tmp_path / "dr", tmp_path / "b", log=lambda s: None)
    meta = json.loads((out / "bundle.json").read_text())
    assert meta["provenance"]["uncertainty"]["friction_range"] == [0.25, 0.45]
    assert meta["env"]["uncertainty"]["friction_range"] == [0.25, 0.45]
    assert bundle.load(out).world_config.uncertainty.nominal


@pytest.mark.slow
def test_robust_bundle_holds_every_stress_condition(tmp_path):
    """The bundle trained on the robust distribution (``assets/bundles/hgcil_sac_p14_robust``,
    the final policy of ``train --preset paper``): ``deploy eval`` over 32 starts seats at
    least 90 % in MJX and in the CPU wrapper, and ``deploy stress`` with 16 episodes per
    condition seats at least 90 % on the nominal cell and 80 % under every condition, peak
    force below the 30 N fail-safe (606 s on 2 cores)."""
    import csv

    b = paths.ASSETS_DIR / "bundles" / "hgcil_sac_p14_robust"
    assert cli.main(["deploy", "eval", "--bundle", str(b), "--episodes", "32", "--out", str(tmp_path / "eval")]) == 0
    s = json.loads((tmp_path / "eval" / "summary.json").read_text())
    for sim in ("mjx", "cpu_mujoco"):
        assert s[sim]["success_rate"] >= 0.9, s
        assert s[sim]["max_peak_force_n"] < 30.0, s
    assert cli.main(["deploy", "stress", "--bundles", str(b), "--episodes", "16", "--out", str(tmp_path / "stress")]) == 0
    rows = list(csv.DictReader((tmp_path / "stress" / "stress.csv").open()))
    by_condition: dict[str, list[dict]] = {}
    for r in rows:
        by_condition.setdefault(r["condition"], []).append(r)
    assert len(by_condition) == 6 and all(len(v) == 16 for v in by_condition.values()), {k: len(v) for k, v in by_condition.items()}
    for name, eps in by_condition.items():
        rate = sum(e["success"] == "True" for e in eps) / len(eps)
        assert rate >= (0.9 if name == "nominal" else 0.8), (name, rate, [e["outcome"] for e in eps])
        assert max(float(e["peak_force_n"]) for e in eps) < 30.0, name
