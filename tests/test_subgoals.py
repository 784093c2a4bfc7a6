"""HGCIL's sub-goal chain is feasible: with perfect tracking, its straight moves from sub-goal to
sub-goal stay within the fit's clearance of the fixture (signed distance on the compiled model:
no move cuts deeper than the 1 mm the compliant controller gives way by; the old chain cut the
lip by 1.0-2.8 mm), and it ends within the success tolerance. Fixed starts from the paper's
distribution; several skill seeds (slow)."""

import dataclasses

import numpy as np
import pytest

from hybrid_assembly import envs, paths
from hybrid_assembly.deployment import bundle
from hybrid_assembly.imitation import hierarchy, skill
from hybrid_assembly.learning import train


def _starts(n=8, seed=0):
    cfg = envs.default_config("l_insertion")
    rng = np.random.default_rng(seed)
    half = np.asarray(cfg.start_range)
    return np.asarray(cfg.start_pose) + rng.uniform(-half, half, (n, 6))


def _check(policy, tol_depth=1e-3):
    env = envs.load("l_insertion")
    cfg = env.config
    worst, ends = [], []
    for p0 in _starts():
        chain = hierarchy.subgoal_chain(policy, p0, phases=cfg.episode_length // 50)
        clear = hierarchy.chain_clearance(env, chain)
        worst.append(clear.min())
        ends.append(chain[-1])
    worst, ends = np.array(worst), np.array(ends)
    report = f"deepest penetration per start [mm]: {np.round(np.minimum(worst, 0) * 1e3, 2)}"
    # Deeper than the clearance, the part would have to cut through the lip.
    assert (worst > -tol_depth).all(), report
    pos_err = np.linalg.norm(ends[:, :3], axis=1)
    rot_err = np.linalg.norm(ends[:, 3:], axis=1)
    assert (pos_err < cfg.goal_tol_pos).all() and (rot_err < cfg.goal_tol_rot).all(), (pos_err, rot_err)


@pytest.mark.slow  # CI time (about a minute of MJX compilation on 2 cores)
def test_shipped_skill_chain_is_feasible():
    b = bundle.load(paths.ASSETS_DIR / "bundles" / "hgcil_sac_p14")
    _check(b.skill)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_retrained_skill_chains_are_feasible(seed, tmp_path):
    cfg = train.make_config("cpu")
    tr, va = train.load_demos(cfg)
    pol, _ = skill.train(dataclasses.replace(cfg.skill, method="hgcil", seed=seed), tr, va, log=lambda s: None)
    _check(pol)
