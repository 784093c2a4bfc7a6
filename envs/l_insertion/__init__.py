"""The L-insertion task (paper Fig. 3): a UR3e inserts an L-shaped part into its fixture."""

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

__all__ = ["Kinematics", "LInsertion", "LInsertionConfig", "LInsertionState", "Measurement", "SensorCalibration",
           "TickOutput", "TickState", "apply_overrides", "default_config", "measure_state", "set_target"]
