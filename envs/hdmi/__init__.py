"""HDMI insertion with an obstacle (paper Sec. V-D, Task 3): a UR3e inserts an HDMI plug into
its port next to an obstacle, pushing against the port's spring friction (f_g = 10 N)."""

from hybrid_assembly.envs.hdmi.scene import HDMIScene

__all__ = ["HDMIScene"]
