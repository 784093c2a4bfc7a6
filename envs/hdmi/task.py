"""The HDMI task's env: the insertion env of :mod:`hybrid_assembly.envs.insertion` (same UR3e,
controller, fail-safe, reward and observation) on the HDMI cell, with its own start
distribution, tolerance and reference wrench."""

from __future__ import annotations

import numpy as np
from hybrid_assembly.envs import Task
from hybrid_assembly.envs.hdmi.scene import HDMIScene
from hybrid_assembly.envs.insertion import InsertionConfig
from hybrid_assembly.envs.uncertainty import Uncertainty

F_PUSH = 10.0
"""The paper's reference force along the insertion axis [N]."""


ROBUST = Uncertainty(
    fixture_xy=(0.0005, 0.0005), fixture_yaw=0.003, ft_bias=(2.0, 0.1), clearance_range=None,
    friction_range=None, grasp_pos=(0.00004, 0.00004, 0.0003), grasp_tilt=float(np.deg2rad(0.25)),
    servo_gain=(0.8, 1.2))
"""The task's real-cell uncertainty (training's default): ranges and reasons in ``docs/uncertainty.md``."""


def default_config() -> InsertionConfig:
    """The HDMI setting: the plug starts behind the obstacle (x -22 +- 10 mm, z 45 +- 10 mm,
    theta +- 6 deg about upright), must be home within 0.5 mm / 0.02 rad, and pushes with
    f_g = 10 N down the insertion axis (the part's force on the port reads f_z < 0)."""
    return InsertionConfig(
        scene=HDMIScene(),
        start_pose=(-0.022, 0.0, 0.045, 0.0, 0.0, 0.0),
        start_range=(0.010, 0.0, 0.010, 0.0, float(np.deg2rad(6.0)), 0.0),
        goal_tol_pos=0.0005,
        f_goal=(0.0, 0.0, -F_PUSH, 0.0, 0.0, 0.0),
    )


TASK = Task(name="hdmi", scene=HDMIScene, default_config=default_config, robust=ROBUST)
"""The task as :mod:`hybrid_assembly.envs` registers it (``envs.load("hdmi")``)."""
