"""The L-insertion task (paper Fig. 3): a UR3e inserts an L-shaped part into its fixture."""

import numpy as np
from hybrid_assembly.envs.l_insertion.env import (
    Kinematics,
    LInsertion,
    LInsertionConfig,
    LInsertionState,
    Measurement,
    SensorCalibration,
    TickOutput,
    TickState,
    apply_overrides,
    default_config,
    measure_state,
    set_target,
)
from hybrid_assembly.envs.uncertainty import Uncertainty

ROBUST = Uncertainty(
    fixture_xy=(0.002, 0.00015), fixture_yaw=0.004, ft_bias=(2.0, 0.1), clearance_range=(0.0008, 0.001),
    friction_range=(0.2, 0.6), grasp_pos=(0.0003, 0.00015, 0.0003), grasp_tilt=float(np.deg2rad(0.5)),
    servo_gain=(0.8, 1.2))
"""The L insertion's real-cell uncertainty (training's default): ranges and reasons in
``docs/uncertainty.md``."""

__all__ = ["ROBUST", "Kinematics", "LInsertion", "LInsertionConfig", "LInsertionState", "Measurement", "SensorCalibration",
           "TickOutput", "TickState", "apply_overrides", "default_config", "measure_state", "set_target"]
