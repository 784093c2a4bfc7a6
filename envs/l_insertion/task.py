"""The L-insertion task (paper Fig. 3): the insertion env of :mod:`hybrid_assembly.envs.insertion`
on the L cell, with the paper's start distribution, tolerance and no push."""

from __future__ import annotations

import numpy as np
from hybrid_assembly.envs import Task
from hybrid_assembly.envs.insertion import InsertionConfig
from hybrid_assembly.envs.l_insertion.scene import SceneConfig
from hybrid_assembly.envs.uncertainty import Uncertainty

ROBUST = Uncertainty(
    fixture_xy=(0.002, 0.00015), fixture_yaw=0.004, ft_bias=(2.0, 0.1), clearance_range=(0.0008, 0.001),
    friction_range=(0.2, 0.6), grasp_pos=(0.0003, 0.00015, 0.0003), grasp_tilt=float(np.deg2rad(0.5)),
    servo_gain=(0.8, 1.2))
"""The L insertion's real-cell uncertainty (training's default): ranges and reasons in
``docs/uncertainty.md``."""


def default_config() -> InsertionConfig:
    """The paper's L-insertion setting: the L cell with the env config's defaults (start at
    x -10 +- 10 mm, z 40 +- 10 mm, theta 0.12 +- 6 deg; home within 1 mm / 0.02 rad; f_g = 0)."""
    return InsertionConfig(scene=SceneConfig())


TASK = Task(name="l_insertion", scene=SceneConfig, default_config=default_config, robust=ROBUST)
"""The task as :mod:`hybrid_assembly.envs` registers it."""
