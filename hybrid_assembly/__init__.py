"""hybrid-assembly: hybrid trajectory and force learning for robotic assembly on MJX.

A JAX reimplementation of Wang, Beltran-Hernandez, Wan and Harada, "Robotic Imitation of
Human Assembly Skills Using Hybrid Trajectory and Force Learning" (ICRA 2021).
"""

from hybrid_assembly import _xla

_xla.apply()

__version__ = "0.1.0"
