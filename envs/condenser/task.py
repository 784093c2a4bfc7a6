"""The condenser task's env: the insertion env of :mod:`hybrid_assembly.envs.insertion` (same
UR3e, controller, fail-safe, reward and observation) on the condenser cell, with its own start
distribution."""

from __future__ import annotations

import numpy as np
from hybrid_assembly.envs import Task
from hybrid_assembly.envs.condenser.scene import CondenserScene
from hybrid_assembly.envs.insertion import InsertionConfig
from hybrid_assembly.envs.uncertainty import Uncertainty

ROBUST = Uncertainty(
    fixture_xy=(0.002, 0.00015), fixture_yaw=0.003, ft_bias=(2.0, 0.1), clearance_range=None,
    friction_range=(0.2, 0.6), grasp_pos=(0.0003, 0.00015, 0.00015), grasp_tilt=float(np.deg2rad(0.25)),
    servo_gain=(0.8, 1.2))
"""The task's real-cell uncertainty (training's default): ranges and reasons in ``docs/uncertainty.md``."""


def default_config() -> InsertionConfig:
    """The condenser setting: starts tilted above the rear floor as the L's (x -12 +- 10 mm,
    z 40 +- 10 mm, theta 0.12 +- 6 deg), home within the L's tolerance (1 mm / 0.02 rad),
    f_g = 0."""
    return InsertionConfig(
        scene=CondenserScene(),
        start_pose=(-0.012, 0.0, 0.040, 0.0, 0.12, 0.0),
        start_range=(0.010, 0.0, 0.010, 0.0, float(np.deg2rad(6.0)), 0.0),
    )


TASK = Task(name="condenser", scene=CondenserScene, default_config=default_config, robust=ROBUST)
"""The task as :mod:`hybrid_assembly.envs` registers it (``envs.load("condenser")``)."""
