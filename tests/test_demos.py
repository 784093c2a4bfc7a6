"""Human-like demonstrations: deterministic, physically executed, shipped set valid."""

import numpy as np
import pytest

from hybrid_assembly.imitation import demos, demos_io
from hybrid_assembly.paths import ASSETS_DIR


def test_shipped_demo_set():
    files = sorted((ASSETS_DIR / "demos").glob("*.npz"))
    assert len(files) == 10
    assert demos_io.validate(ASSETS_DIR / "demos") == []  # includes "ends near the goal"
    ds = demos_io.load_dir(ASSETS_DIR / "demos")
    splits = [d.meta.get("split") for d in ds]
    assert splits.count("train") == 8 and splits.count("validation") == 2
    for d in ds:
        assert d.rate_hz == pytest.approx(250.0)  # bilateral teleoperation: every 4 ms
        assert np.linalg.norm(d.pose[-1, :3]) < 0.001
    starts = np.stack([d.pose[0] for d in ds])
    assert starts[:, 0].std() > 0.002 and starts[:, 2].std() > 0.002  # start poses differ


def test_human_targets_deterministic_and_human_like():
    p0 = np.array([-0.01, 0, 0.04, 0, 0.12, 0])
    a = demos.human_targets(p0, np.random.default_rng(7), 0.004, 1.2)
    b = demos.human_targets(p0, np.random.default_rng(7), 0.004, 1.2)
    c = demos.human_targets(p0, np.random.default_rng(8), 0.004, 1.2)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.allclose(a, c)
    np.testing.assert_allclose(a[0], p0)
    np.testing.assert_allclose(a[-1], 0.0, atol=1e-12)
    speed = np.linalg.norm(np.diff(a[:, :3], axis=0), axis=1) / 0.004
    assert (speed < 1e-9).mean() > 0.2  # pauses: hesitations and dwells
    assert speed.max() > 2 * np.median(speed[speed > 1e-9])  # speed varies


@pytest.mark.slow
def test_generate_is_physical_and_seeded(tmp_path):
    cfg = demos.DemoGenConfig(n_demos=2, n_validation=1, source="ar_marker")
    ds = demos.generate(3, cfg, log=lambda s: None)
    assert [d.meta["split"] for d in ds] == ["train", "validation"]
    for d in ds:
        assert d.rate_hz == pytest.approx(100.0)  # AR markers: every 10 ms
        assert np.linalg.norm(d.pose[-1, :3]) < 0.002  # seated (plus marker noise)
    paths = demos.save(ds, tmp_path, "csv")
    assert all(p.suffix == ".csv" for p in paths)
    assert demos_io.validate(tmp_path) == []
    back = demos_io.load(paths[0])
    np.testing.assert_allclose(back.pose, ds[0].pose)
