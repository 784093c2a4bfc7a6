"""Learning at full size, outside CI (``python -m pytest -m slow tests/test_slow.py``).

* The README's main job: ``hybrid-assembly train`` (CPU preset, 12K env steps) within 10
  minutes on two cores, and ``deploy run`` of its bundle seats in at least half of 8 episodes.
* The shipped bundle: ``deploy eval`` over 32 starts seats at least 90 % in MJX and in the CPU
  wrapper, peak force below the fail-safe limit.
"""

import json

import pytest

from hybrid_assembly import cli, paths


@pytest.mark.slow
def test_main_job_trains_a_bundle_that_inserts(tmp_path, capsys):
    run = tmp_path / "train"
    assert cli.main(["train", "--out", str(run)]) == 0
    final = json.loads((run / "final.json").read_text())
    assert final["wall_s"] < 600, final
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
