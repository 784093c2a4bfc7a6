"""MJCF of the L-insertion cell, built from parameters.

Task frame (= the fixture frame G): axes parallel to the world, origin at the seated pose of
the part frame. The part frame of L sits at the bottom centre of L's leg; at the seated goal
``p_h = (0, 0, 0, 0, 0, 0)`` the leg stands upright with its bottom face on the pocket floor
(z = 0) and L's foot points along +x under the fixture's lip. ``theta`` (rotation about +y)
tilts the foot tip down and the leg top towards +x.

Side view (x right, z up; numbers are the defaults, in mm)::

              leg
             |   |        mouth g = 14   lip (roof)
             |   |<-------------------->+-----------+
             |   |                      |  lip_h=10 |  end
       ridge |   |______________________|___________|  wall
      ___2___|   |        foot (tf = 8)             | |
     |_______|___|__________________________________|_|__ floor (z = 0)
             x=-5  x=5                 x=19.5    x=25.5

The pocket is tight only where the seated part locates: ridge to leg (c/2), foot tip to end
wall (c/2), foot top to lip (c), foot sides to the side walls (c/2 each). The foot can only
get under the lip by entering tilted (theta > 0) through the mouth, sliding in +x and then
rotating upright, so the path couples x, z and theta; an upright move from above hits the lip.

Everything that collides is a box (or the floor plane). Collisions are limited to explicit
part-vs-fixture ``<pair>`` elements; all other geoms have ``contype = conaffinity = 0``.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import mujoco
import numpy as np
from hybrid_assembly.envs import cell

MM = 1e-3

# (x, z, theta) waypoints of the scripted insertion after the start pose; y, phi, psi stay 0.
INSERTION_WAYPOINTS = (
    (-15.0 * MM, 4.0 * MM, 0.07),  # low over the ridge, left of the mouth, foot tip down
    (-15.0 * MM, 2.75 * MM, 0.07),  # down to sliding height: leg just over the ridge
    (-0.8 * MM, 2.0 * MM, 0.07),  # slide through the mouth and under the lip
    (-0.2 * MM, 1.9 * MM, 0.065),  # leg past the ridge
    (0.0, 0.3 * MM, 0.0),  # rotate upright
    (0.0, 0.0, 0.0),  # seat
)
# Cartesian speed along each segment of the path [m/s] (angles count as 0.1 m per rad).
SEGMENT_SPEEDS = (0.02, 0.01, 0.004, 0.003, 0.003, 0.003)

PART_GEOMS = ("part_leg", "part_foot")
FIXTURE_GEOMS = ("fix_floor", "fix_ridge", "fix_lip", "fix_end", "fix_side_pos", "fix_side_neg")
# (part geom, fixture geom) pairs that can touch; leg never reaches the end or side walls.
CONTACT_PAIRS = tuple(
    [("part_foot", g) for g in FIXTURE_GEOMS] + [("part_leg", g) for g in ("fix_floor", "fix_ridge", "fix_lip")]
)


@dataclasses.dataclass(frozen=True)
class SceneConfig(cell.CellConfig):
    """Geometry and solver parameters of the L-insertion cell (SI units)."""

    clearance: float = 0.001
    """Total clearance of the fit per axis [m] (split evenly where two walls face each other)."""
    leg_thickness: float = 0.010
    """Thickness t of L's leg along x [m]."""
    leg_height: float = 0.060
    """Height H of L's leg [m]."""
    foot_length: float = 0.020
    """Length of L's foot beyond the leg, along +x [m]."""
    foot_thickness: float = 0.008
    """Thickness of L's foot along z [m]."""
    width: float = 0.020
    """Width of L along y [m]."""
    part_mass: float = 0.05
    """Mass of L [kg]."""
    mouth: float = 0.014
    """Opening g between the leg's right face and the lip's left face when seated [m]."""
    ridge_height: float = 0.002
    """Height of the ridge that stops the leg from moving -x when seated [m]."""
    lip_thickness: float = 0.010
    """Thickness of the lip (roof) over the foot [m]."""
    wall: float = 0.008
    """Thickness of the end and side walls [m]."""
    grasp_offset: float = 0.005
    """Distance from the flange to the top of L's leg along the flange axis [m]."""
    friction: float = 0.3
    """Sliding friction coefficient of the part-fixture pairs."""

    def __post_init__(self):
        if not 0.0 < self.clearance <= 0.005:
            raise ValueError(f"clearance must be in (0, 5 mm], got {self.clearance}")
        for f in ("leg_thickness", "leg_height", "foot_length", "foot_thickness", "width", "mouth",
                  "ridge_height", "lip_thickness", "wall", "part_mass", "timestep"):
            if getattr(self, f) <= 0:
                raise ValueError(f"{f} must be positive, got {getattr(self, f)}")
        if self.mouth >= self.foot_length:
            raise ValueError("mouth must be shorter than the foot, or the lip covers nothing")
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"cone must be 'pyramidal' or 'elliptic', got {self.cone!r}")

    task: ClassVar[str] = "l_insertion"

    def xml(self) -> str:
        """The cell as MJCF (:func:`scene_xml`)."""
        return scene_xml(self)

    def part_boxes(self) -> cell.Boxes:
        return part_boxes(self)

    def fixture_boxes(self) -> cell.Boxes:
        return fixture_boxes(self)

    def seated_clearances(self) -> dict[str, float]:
        return seated_clearances(self)

    def insertion_waypoints(self) -> tuple[tuple[float, float, float], ...]:
        """(x, z, theta) waypoints of the scripted insertion after the start pose
        (:data:`INSERTION_WAYPOINTS`; :mod:`hybrid_assembly.sim.scripted` says why this path)."""
        return INSERTION_WAYPOINTS

    def segment_speeds(self) -> tuple[float, ...]:
        """Cartesian speed along each segment of the scripted path [m/s] (angles count 0.1 m/rad)."""
        return SEGMENT_SPEEDS


def fixture_boxes(cfg: SceneConfig) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Lower and upper corners of every fixture box in the task frame."""
    t, lf, tf, w, c = cfg.leg_thickness, cfg.foot_length, cfg.foot_thickness, cfg.width, cfg.clearance
    x_lip = t / 2 + c / 2 + cfg.mouth
    x_end = t / 2 + lf + c / 2
    z_lip = tf + c
    top = z_lip + cfg.lip_thickness
    yw = w / 2 + c / 2
    return {
        "fix_ridge": (np.array([-t / 2 - c / 2 - 0.015, -yw - cfg.wall, 0.0]), np.array([-t / 2 - c / 2, yw + cfg.wall, cfg.ridge_height])),
        "fix_lip": (np.array([x_lip, -yw, z_lip]), np.array([x_end, yw, top])),
        "fix_end": (np.array([x_end, -yw - cfg.wall, 0.0]), np.array([x_end + cfg.wall, yw + cfg.wall, top])),
        "fix_side_pos": (np.array([x_lip - 0.004, yw, 0.0]), np.array([x_end, yw + cfg.wall, top])),
        "fix_side_neg": (np.array([x_lip - 0.004, -yw - cfg.wall, 0.0]), np.array([x_end, -yw, top])),
    }


def part_boxes(cfg: SceneConfig) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Lower and upper corners of L's boxes in the part frame."""
    t, h, lf, tf, w = cfg.leg_thickness, cfg.leg_height, cfg.foot_length, cfg.foot_thickness, cfg.width
    return {
        "part_leg": (np.array([-t / 2, -w / 2, 0.0]), np.array([t / 2, w / 2, h])),
        "part_foot": (np.array([t / 2, -w / 2, 0.0]), np.array([t / 2 + lf, w / 2, tf])),
    }


def scene_xml(cfg: SceneConfig = SceneConfig()) -> str:
    """The whole cell as an MJCF string."""
    return cell.cell_xml(
        model="ur3e_l_insertion", part=part_boxes(cfg), fixture=fixture_boxes(cfg),
        pairs=tuple(cell.Pair(a, b) for a, b in CONTACT_PAIRS), part_offset=cfg.grasp_offset + cfg.leg_height,
        inertial_pos=(cfg.leg_thickness, 0.0, cfg.leg_height / 2), part_mass=cfg.part_mass,
        friction=cfg.friction, **cfg.cell_options())


def build_model(cfg: SceneConfig = SceneConfig()) -> mujoco.MjModel:
    """Compile the cell (:func:`hybrid_assembly.envs.cell.build_model` compiles any task's)."""
    return cell.build_model(cfg)


def seated_clearances(cfg: SceneConfig) -> dict[str, float]:
    """Gaps between the seated part and the fixture faces that locate it [m] (from the geometry)."""
    fb, pb = fixture_boxes(cfg), part_boxes(cfg)
    leg_lo, leg_hi = pb["part_leg"]
    foot_lo, foot_hi = pb["part_foot"]
    return {
        "x_ridge_to_leg": float(leg_lo[0] - fb["fix_ridge"][1][0]),
        "x_foot_to_end_wall": float(fb["fix_end"][0][0] - foot_hi[0]),
        "z_foot_to_lip": float(fb["fix_lip"][0][2] - foot_hi[2]),
        "y_foot_to_side_pos": float(fb["fix_side_pos"][0][1] - foot_hi[1]),
        "y_foot_to_side_neg": float(foot_lo[1] - fb["fix_side_neg"][1][1]),
    }
