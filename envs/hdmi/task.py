"""The HDMI task's env: the insertion env of :mod:`hybrid_assembly.envs.l_insertion` (same UR3e,
controller, fail-safe, reward and observation) on the HDMI cell, with its own start
distribution, tolerance and reference wrench."""

from __future__ import annotations

from typing import Any

import numpy as np
from hybrid_assembly.envs.hdmi.scene import HDMIScene
from hybrid_assembly.envs.l_insertion import env as env_lib

F_PUSH = 10.0
"""The paper's reference force along the insertion axis [N]."""


def default_config() -> env_lib.LInsertionConfig:
    """The HDMI setting: the plug starts behind the obstacle (x -22 +- 10 mm, z 45 +- 10 mm,
    theta +- 6 deg about upright), must be home within 0.5 mm / 0.02 rad, and pushes with
    f_g = 10 N down the insertion axis (the part's force on the port reads f_z < 0)."""
    return env_lib.LInsertionConfig(
        scene=HDMIScene(),
        start_pose=(-0.022, 0.0, 0.045, 0.0, 0.0, 0.0),
        start_range=(0.010, 0.0, 0.010, 0.0, float(np.deg2rad(6.0)), 0.0),
        goal_tol_pos=0.0005,
        f_goal=(0.0, 0.0, -F_PUSH, 0.0, 0.0, 0.0),
    )


def make(config: env_lib.LInsertionConfig | None = None, config_overrides: dict[str, Any] | None = None):
    """The HDMI env (``envs.load("hdmi")``)."""
    return env_lib.LInsertion(config or default_config(), config_overrides)
