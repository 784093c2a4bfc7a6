"""Algorithm 1 relabeling: enumeration, index arithmetic and uniform jitted samplers."""

import math

import jax
import numpy as np
import pytest
from scipy import stats

from hybrid_assembly.imitation import relabel as R

# Small datasets for the distribution tests. T = 1 (no triplets) sits between non-empty
# trajectories so the trajectory search must skip it; T = 2 has exactly one triplet.
LENGTHS = np.array([5, 1, 9, 2, 23, 14, 20])  # |D_s| = 568
# Chi-square tolerance: reject when the statistic exceeds its 0.999 quantile (a correct
# sampler fails with probability 1e-3 per test; the keys are fixed, so runs are repeatable).
CHI2_Q = 0.999


def _random_trajectories(lengths, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(int(T) + 1, 6)) for T in lengths]


def _algorithm_1(trajectories, ws_frac=0.85, wm_frac=0.30):
    """Plain-loop transcription of the paper's Algorithm 1 (t from 1, as written)."""
    out = []
    for i, tau in enumerate(trajectories):
        T = len(tau) - 1
        W_s = max(1, math.floor(ws_frac * T))
        W_m = max(1, math.floor(wm_frac * T))
        for t in range(1, T + 1):
            for w in range(1, W_s + 1):
                if t + w <= T:
                    out.append((i, t, w, tau[t], tau[t + min(w, W_m)], tau[t + w]))
    return out


def _cell_index(lengths, traj, t, w, ws_frac=0.85):
    """Position of each (traj, t, w) in the enumerated D_s (asserts every one is a member)."""
    lengths = np.asarray(lengths)
    e = R.enumerate_triplets(np.zeros((lengths.size, lengths.max() + 1, 6)), lengths, ws_frac)
    lut = -np.ones((lengths.size, lengths.max() + 1, lengths.max() + 1), np.int64)
    lut[e.traj, e.t, e.w] = np.arange(e.t.size)
    idx = lut[np.asarray(traj), np.asarray(t), np.asarray(w)]
    assert (idx >= 0).all(), "sampled an index tuple that is not in the dataset"
    return idx, e.t.size


def _chi2(idx, n_cells):
    counts = np.bincount(idx, minlength=n_cells)
    expected = idx.size / n_cells
    return float(((counts - expected) ** 2 / expected).sum()), stats.chi2.ppf(CHI2_Q, n_cells - 1)


@pytest.mark.parametrize("ws_frac,wm_frac", [(0.85, 0.30), (0.5, 0.2), (1.0, 1.0)])
def test_enumerate_matches_algorithm_1(ws_frac, wm_frac):
    trajs = _random_trajectories([1, 2, 3, 5, 9, 17, 23, 40], seed=1)
    poses, lengths = R.pad_trajectories(trajs, dtype=np.float64)
    ref = _algorithm_1(trajs, ws_frac, wm_frac)
    e = R.enumerate_triplets(poses, lengths, ws_frac, wm_frac)
    assert e.t.size == len(ref) == R.dataset_size(lengths, ws_frac)
    np.testing.assert_array_equal(np.stack([e.traj, e.t, e.w], 1), np.array([r[:3] for r in ref]))
    for k, field in enumerate(("p", "p_l", "p_h")):
        np.testing.assert_array_equal(getattr(e, field), np.stack([r[3 + k] for r in ref]))
    per_traj = np.bincount([r[0] for r in ref], minlength=len(trajs))
    np.testing.assert_array_equal(R.triplet_counts(lengths, ws_frac), per_traj)


def test_window_sizes():
    ws, wm = R.window_sizes([1, 2, 3, 10, 20, 100])
    np.testing.assert_array_equal(ws, [1, 1, 2, 8, 17, 85])
    np.testing.assert_array_equal(wm, [1, 1, 1, 3, 6, 30])
    # Fractions are exact decimals: 0.29 * 100 is 28.999999999999996 in binary floating point.
    np.testing.assert_array_equal(R.window_sizes([100], 0.29, 0.29)[0], [29])


@pytest.mark.parametrize("T", [2, 3, 4, 7, 50, 3000])
def test_rank_to_indices_is_algorithm_1_order(T):
    ws, _ = R.window_sizes([T])
    e = R.enumerate_triplets(np.zeros((1, T + 1, 6)), [T])
    r = np.arange(e.t.size)
    t, w = jax.jit(R.rank_to_indices)(r, np.full(r.size, T), np.full(r.size, ws[0]))
    np.testing.assert_array_equal(np.asarray(t), e.t)
    np.testing.assert_array_equal(np.asarray(w), e.w)


def test_rank_to_indices_near_int32_limit():
    T = 66280  # |D_s| = 2_147_069_349, just below 2**31
    ws = int(R.window_sizes([T])[0][0])
    count = int(R.triplet_counts([T])[0])
    assert 2**31 - 10**6 < count < 2**31
    n = np.minimum(ws, T - np.arange(1, T + 1))  # row widths, int64 reference table
    inc = np.cumsum(n)
    start = inc - n
    nz = n > 0
    r = np.concatenate([start[nz], inc[nz] - 1, np.random.default_rng(0).integers(0, count, 100_000)])
    row = np.searchsorted(inc, r, side="right")
    t, w = jax.jit(R.rank_to_indices)(r.astype(np.int32), np.full(r.size, T), np.full(r.size, ws))
    np.testing.assert_array_equal(np.asarray(t), row + 1)
    np.testing.assert_array_equal(np.asarray(w), r - start[row] + 1)


def test_sampler_is_uniform_over_ds():
    poses, lengths = R.pad_trajectories(_random_trajectories(LENGTHS))
    b = R.make_sampler(lengths)(jax.random.PRNGKey(0), poses, 200_000)
    idx, n_cells = _cell_index(lengths, b.traj, b.t, b.w)
    assert n_cells == R.dataset_size(lengths) == 568
    stat, limit = _chi2(idx, n_cells)
    assert stat < limit, f"chi2 {stat:.1f} >= {limit:.1f} over {n_cells} cells"
    assert np.bincount(idx, minlength=n_cells).min() > 0
    # Per-trajectory marginal proportional to |D_s^i| (the T = 1 trajectory never drawn).
    counts = R.triplet_counts(lengths)
    freq = np.bincount(np.asarray(b.traj), minlength=lengths.size)
    assert freq[counts == 0].sum() == 0
    nz = counts > 0
    expected = idx.size * counts[nz] / counts.sum()
    stat_m = float(((freq[nz] - expected) ** 2 / expected).sum())
    assert stat_m < stats.chi2.ppf(CHI2_Q, nz.sum() - 1)
    np.testing.assert_allclose(freq / idx.size, counts / counts.sum(), atol=0.005)
    # The test has power: trajectory-uniform sampling (a common mistake) is rejected.
    rng = np.random.default_rng(0)
    e = R.enumerate_triplets(poses, lengths)
    bad_traj = rng.choice(np.flatnonzero(nz), idx.size)
    first = np.searchsorted(e.traj, bad_traj)
    bad_idx = first + (rng.random(idx.size) * counts[bad_traj]).astype(np.int64)
    assert _chi2(bad_idx, n_cells)[0] > 10 * limit


def _long_dataset():
    lengths = np.random.default_rng(3).integers(500, 4001, size=100)
    lengths[:2] = (1, 4000)
    return R.pad_trajectories(_random_trajectories(lengths, seed=3))


def test_samples_never_read_padding():
    for poses, lengths in [R.pad_trajectories(_random_trajectories(LENGTHS)), _long_dataset()]:
        assert np.isnan(poses).any()  # padding is NaN
        ws, wm = R.window_sizes(lengths)
        b = R.make_sampler(lengths)(jax.random.PRNGKey(1), poses, 50_000)
        traj, t, w = np.asarray(b.traj), np.asarray(b.t), np.asarray(b.w)
        assert (t >= 1).all() and (w >= 1).all() and (w <= ws[traj]).all()
        assert (t + w <= lengths[traj]).all()
        for x in (b.p, b.p_l, b.p_h):
            assert np.isfinite(np.asarray(x)).all()
        g = R.make_gcbc_sampler(lengths)(jax.random.PRNGKey(2), poses, 50_000)
        assert (np.asarray(g.t) + np.asarray(g.w) <= lengths[np.asarray(g.traj)]).all()
        assert all(np.isfinite(np.asarray(x)).all() for x in (g.p, g.p_next, g.p_goal))
        c = R.make_bc_sampler(lengths)(jax.random.PRNGKey(3), poses, 50_000)
        assert (np.asarray(c.t) < lengths[np.asarray(c.traj)]).all() and (np.asarray(c.t) >= 0).all()
        assert all(np.isfinite(np.asarray(x)).all() for x in (c.p, c.p_next))


def test_long_dataset_size_and_coverage():
    poses, lengths = _long_dataset()
    total = R.dataset_size(lengths)
    assert 10**8 < total < 2**31
    b = R.make_sampler(lengths)(jax.random.PRNGKey(4), poses, 100_000)
    # The longest trajectory holds the largest share; its frequency matches its count.
    freq = np.bincount(np.asarray(b.traj), minlength=lengths.size) / 100_000
    share = R.triplet_counts(lengths) / total
    np.testing.assert_allclose(freq, share, atol=0.005)


def test_sampled_triplets_are_gathered_at_their_indices():
    poses, lengths = R.pad_trajectories(_random_trajectories(LENGTHS))
    _, wm = R.window_sizes(lengths)
    b = R.make_sampler(lengths)(jax.random.PRNGKey(5), poses, 4096)
    traj, t, w = np.asarray(b.traj), np.asarray(b.t), np.asarray(b.w)
    assert b.p.shape == b.p_l.shape == b.p_h.shape == (4096, 6) and b.t.dtype == np.int32
    np.testing.assert_array_equal(b.p, poses[traj, t])
    np.testing.assert_array_equal(b.p_l, poses[traj, t + np.minimum(w, wm[traj])])
    np.testing.assert_array_equal(b.p_h, poses[traj, t + w])
    # Both branches of the sub-goal: capped at W_m, and equal to the goal.
    assert (w > wm[traj]).any() and (w <= wm[traj]).any()


def test_no_recompile_on_new_key():
    poses, lengths = R.pad_trajectories(_random_trajectories(LENGTHS))
    for sample in (R.make_sampler(lengths), R.make_method_sampler("gcbc", lengths)):
        a = sample(jax.random.PRNGKey(0), poses, 256)
        b = sample(jax.random.PRNGKey(1), poses, 256)
        assert sample._cache_size() == 1
        assert not np.array_equal(np.asarray(jax.tree.leaves(a)[0]), np.asarray(jax.tree.leaves(b)[0]))


def test_gcbc_sampler_uniform_and_targets():
    lengths_in = [3, 1, 6, 10]  # 3 + 0 + 15 + 44 = 62 elements
    poses, lengths = R.pad_trajectories(_random_trajectories(lengths_in, seed=4))
    g = R.make_gcbc_sampler(lengths)(jax.random.PRNGKey(6), poses, 50_000)
    idx, n_cells = _cell_index(lengths, g.traj, g.t, g.w)
    assert n_cells == R.gcbc_dataset_size(lengths) == 62
    stat, limit = _chi2(idx, n_cells)
    assert stat < limit, f"chi2 {stat:.1f} >= {limit:.1f}"
    traj, t, w = np.asarray(g.traj), np.asarray(g.t), np.asarray(g.w)
    np.testing.assert_array_equal(g.p, poses[traj, t])
    np.testing.assert_array_equal(g.p_next, poses[traj, t + 1])
    np.testing.assert_array_equal(g.p_goal, poses[traj, t + w])


def test_bc_sampler_uniform_and_targets():
    lengths_in = [1, 3, 6, 10]  # 20 pairs
    poses, lengths = R.pad_trajectories(_random_trajectories(lengths_in, seed=5))
    c = R.make_bc_sampler(lengths)(jax.random.PRNGKey(7), poses, 20_000)
    traj, t = np.asarray(c.traj), np.asarray(c.t)
    assert R.bc_dataset_size(lengths) == 20
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    assert (t >= 0).all() and (t < lengths[traj]).all()
    stat, limit = _chi2(starts[traj] + t, 20)
    assert stat < limit, f"chi2 {stat:.1f} >= {limit:.1f}"
    assert (t == 0).any()  # BC starts at p^0, unlike Algorithm 1
    np.testing.assert_array_equal(c.p, poses[traj, t])
    np.testing.assert_array_equal(c.p_next, poses[traj, t + 1])


def test_method_sampler_inputs_and_targets():
    poses, lengths = R.pad_trajectories(_random_trajectories(LENGTHS))
    key = jax.random.PRNGKey(8)
    b = R.make_sampler(lengths)(key, poses, 512)
    x, y = R.make_method_sampler("hgcil", lengths)(key, poses, 512)
    np.testing.assert_array_equal(x, np.concatenate([b.p, b.p_h], -1))
    np.testing.assert_array_equal(y, b.p_l)
    g = R.make_gcbc_sampler(lengths)(key, poses, 512)
    x, y = R.make_method_sampler("gcbc", lengths)(key, poses, 512)
    np.testing.assert_array_equal(x, np.concatenate([g.p, g.p_goal], -1))
    np.testing.assert_array_equal(y, g.p_next)
    c = R.make_bc_sampler(lengths)(key, poses, 512)
    x, y = R.make_method_sampler("bc", lengths)(key, poses, 512)
    assert x.shape == y.shape == (512, 6)
    np.testing.assert_array_equal(x, c.p)
    np.testing.assert_array_equal(y, c.p_next)
    assert R.method_dataset_size("hgcil", lengths) == R.method_dataset_size("gcbc", lengths) == 568
    assert R.method_dataset_size("bc", lengths) == int(lengths.sum())


def test_bad_inputs():
    good = np.zeros((4, 6))
    with pytest.raises(ValueError, match="at least 2 samples"):
        R.pad_trajectories([good, np.zeros((1, 6))])
    nan = good.copy()
    nan[2, 3] = np.nan
    with pytest.raises(ValueError, match="trajectory 1: non-finite value at sample 2, axis 3"):
        R.pad_trajectories([good, nan])
    with pytest.raises(ValueError, match=r"expected shape \(T \+ 1, 6\)"):
        R.pad_trajectories([np.zeros((4, 7))])
    with pytest.raises(ValueError, match=r"expected shape"):
        R.pad_trajectories([np.zeros(4)])
    with pytest.raises(ValueError, match="at least one"):
        R.pad_trajectories([])
    with pytest.raises(ValueError, match=">= 1"):
        R.make_sampler([3, 0])
    with pytest.raises(ValueError, match="empty"):
        R.make_sampler([1, 1])
    with pytest.raises(ValueError, match=r"2\*\*31"):
        R.make_sampler([80_000])  # |D_s| = 3.1e9
    with pytest.raises(ValueError, match="ws_frac"):
        R.window_sizes([10], ws_frac=0.0)
    with pytest.raises(ValueError, match="unknown method"):
        R.make_method_sampler("dagger", [3])
    with pytest.raises(ValueError, match="lengths need"):
        R.make_sampler([3, 5])(jax.random.PRNGKey(0), np.zeros((2, 5, 6)), 8)
