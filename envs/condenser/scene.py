"""MJCF of the condenser-assembly cell (paper Sec. V-D, Task 2), built from parameters.

The circuit breaker's condenser is the part the L insertion simplifies (paper Fig. 3a). Its
body carries the same hook (the L's foot) that has to go under the housing's lip, and one
feature more: a locating pin under the back of the body that must drop into a slot across
the housing floor. The hook only passes under the lip tilted (theta > 0, hook tip down), the
tilt lifts the pin's back over the floor behind the slot, and the pin drops into the slot only
as the body rotates upright at the seated x. So the path couples x, z and theta as the L's
does, with one more constraint on it: the corridor is bounded by the lip above the hook, the
floor under the hook's tip and the floor under the pin.

Task frame (= the fixture frame): axes parallel to the world, origin at the seated pose of
the part frame, which sits at the bottom centre of the body (the pin hangs below it).

Side view (x right, z up; defaults in mm)::

             body (12 thick)      mouth 14       lip
             |    |<------------------------->+--------+
             |    |                           | lip 8  | end
     floor   |    |___________________________|________| wall
     (rear)  |    |     hook (18 long, 6 thick)          | |
    _________|_  _|__________________________________    | |
   |         | || |  floor (front)                   |___|_|
   |_________|_||_|__________________________________|______ slot floor (z = -3)
            pin  slot
          (3 x 1.5)
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import mujoco
import numpy as np
from hybrid_assembly.envs import cell

MM = 1e-3

PART_GEOMS = ("cond_body", "cond_hook", "cond_pin")
FIXTURE_GEOMS = ("fix_floor", "fix_floor_rear", "fix_floor_front", "fix_lip", "fix_end", "fix_side_pos",
                 "fix_side_neg")
CONTACT_PAIRS = (
    tuple(("cond_hook", g) for g in FIXTURE_GEOMS[1:])
    + tuple(("cond_body", g) for g in ("fix_floor_rear", "fix_floor_front", "fix_lip"))
    + tuple(("cond_pin", g) for g in ("fix_floor", "fix_floor_rear", "fix_floor_front"))
)

# (x, z, theta) waypoints of the scripted assembly after the start pose; y, phi, psi stay 0.
INSERTION_WAYPOINTS = (
    (-15.0 * MM, 5.0 * MM, 0.06),  # over the rear floor, left of the mouth, hook tip down
    (-15.0 * MM, 1.75 * MM, 0.06),  # down to sliding height: pin and hook tip just over the floor
    (-0.8 * MM, 1.75 * MM, 0.06),  # slide the hook through the mouth and under the lip
    (-0.1 * MM, 1.7 * MM, 0.055),  # pin over the slot
    (0.0, 0.3 * MM, 0.0),  # rotate upright: the pin drops into the slot
    (0.0, 0.0, 0.0),  # seat
)
SEGMENT_SPEEDS = (0.02, 0.01, 0.004, 0.003, 0.003, 0.003)


@dataclasses.dataclass(frozen=True)
class CondenserScene(cell.CellConfig):
    """Geometry and solver parameters of the condenser cell (SI units)."""

    clearance: float = 0.0008
    """Total clearance of the fit per axis [m] (split evenly where two walls face each other)."""
    body_thickness: float = 0.012
    """Body along x [m]."""
    body_height: float = 0.045
    """Body height [m]."""
    hook_length: float = 0.018
    """Hook beyond the body, along +x [m]."""
    hook_thickness: float = 0.006
    """Hook along z [m]."""
    width: float = 0.020
    """Body and hook along y [m]."""
    pin_length: float = 0.003
    """Locating pin along x, from the body's back face [m]."""
    pin_height: float = 0.0015
    """How far the pin hangs below the body [m]."""
    pin_width: float = 0.010
    """Pin along y [m]."""
    slot_depth: float = 0.003
    """Depth of the slot (the floor's thickness) [m]; deeper than the pin is long."""
    mouth: float = 0.014
    """Opening between the body's front face and the lip's left face when seated [m]."""
    lip_thickness: float = 0.008
    """Thickness of the lip over the hook [m]."""
    wall: float = 0.008
    """Thickness of the end and side walls [m]."""
    grasp_offset: float = 0.005
    """Distance from the flange to the top of the body along the flange axis [m]."""
    part_mass: float = 0.06
    """Mass of the condenser [kg]."""
    friction: float = 0.3
    """Sliding friction coefficient of the part-fixture pairs."""

    task: ClassVar[str] = "condenser"

    def __post_init__(self):
        cell.check_common(self)
        for f in ("body_thickness", "body_height", "hook_length", "hook_thickness", "width", "pin_length",
                  "pin_height", "pin_width", "slot_depth", "mouth", "lip_thickness", "wall"):
            if getattr(self, f) <= 0:
                raise ValueError(f"{f} must be positive, got {getattr(self, f)}")
        if self.mouth >= self.hook_length:
            raise ValueError("mouth must be shorter than the hook, or the lip covers nothing")
        if self.pin_height >= self.slot_depth:
            raise ValueError("pin_height must be below slot_depth, or the pin lands on the slot's floor")
        if self.pin_length >= self.body_thickness or self.pin_width > self.width:
            raise ValueError("the pin must fit under the body")

    # ---------------------------------------------------------------- geometry
    def part_boxes(self) -> cell.Boxes:
        """The condenser's boxes in the part frame (origin at the body's bottom centre)."""
        t, h, lf, tf, w = self.body_thickness, self.body_height, self.hook_length, self.hook_thickness, self.width
        return {
            "cond_body": (np.array([-t / 2, -w / 2, 0.0]), np.array([t / 2, w / 2, h])),
            "cond_hook": (np.array([t / 2, -w / 2, 0.0]), np.array([t / 2 + lf, w / 2, tf])),
            "cond_pin": (np.array([-t / 2, -self.pin_width / 2, -self.pin_height]),
                         np.array([-t / 2 + self.pin_length, self.pin_width / 2, 0.0])),
        }

    def fixture_boxes(self) -> cell.Boxes:
        """The housing's boxes in the task frame."""
        t, lf, tf, w, c = self.body_thickness, self.hook_length, self.hook_thickness, self.width, self.clearance
        x_lip = t / 2 + c / 2 + self.mouth
        x_end = t / 2 + lf + c / 2
        z_lip = tf + c
        top = z_lip + self.lip_thickness
        yw = w / 2 + c / 2
        sd = self.slot_depth
        slot_lo, slot_hi = -t / 2 - c / 2, -t / 2 + self.pin_length + c / 2
        return {
            "fix_floor_rear": (np.array([slot_lo - 0.020, -yw - self.wall, -sd]), np.array([slot_lo, yw + self.wall, 0.0])),
            "fix_floor_front": (np.array([slot_hi, -yw - self.wall, -sd]), np.array([x_end, yw + self.wall, 0.0])),
            "fix_lip": (np.array([x_lip, -yw, z_lip]), np.array([x_end, yw, top])),
            "fix_end": (np.array([x_end, -yw - self.wall, -sd]), np.array([x_end + self.wall, yw + self.wall, top])),
            "fix_side_pos": (np.array([x_lip - 0.004, yw, 0.0]), np.array([x_end, yw + self.wall, top])),
            "fix_side_neg": (np.array([x_lip - 0.004, -yw - self.wall, 0.0]), np.array([x_end, -yw, top])),
        }

    def contact_pairs(self) -> tuple[cell.Pair, ...]:
        return tuple(cell.Pair(a, b) for a, b in CONTACT_PAIRS)

    def seated_clearances(self) -> dict[str, float]:
        """Gaps between the seated condenser and the faces that locate it [m]."""
        fb, pb = self.fixture_boxes(), self.part_boxes()
        pin_lo, pin_hi = pb["cond_pin"]
        hook_lo, hook_hi = pb["cond_hook"]
        return {
            "x_slot_to_pin_rear": float(pin_lo[0] - fb["fix_floor_rear"][1][0]),
            "x_pin_to_slot_front": float(fb["fix_floor_front"][0][0] - pin_hi[0]),
            "x_hook_to_end_wall": float(fb["fix_end"][0][0] - hook_hi[0]),
            "z_hook_to_lip": float(fb["fix_lip"][0][2] - hook_hi[2]),
            "y_hook_to_side_pos": float(fb["fix_side_pos"][0][1] - hook_hi[1]),
            "y_hook_to_side_neg": float(hook_lo[1] - fb["fix_side_neg"][1][1]),
        }

    def xml(self) -> str:
        return cell.cell_xml(
            model="ur3e_condenser_assembly", part=self.part_boxes(), fixture=self.fixture_boxes(),
            pairs=self.contact_pairs(), part_offset=self.grasp_offset + self.body_height,
            inertial_pos=(self.body_thickness / 2, 0.0, self.body_height / 2), part_mass=self.part_mass,
            friction=self.friction, **self.cell_options(), floor_z=-self.slot_depth, part_rgba="0.2 0.35 0.8 1",
            fixture_rgba="0.25 0.25 0.28 1")

    # ---------------------------------------------------------------- the scripted path
    def insertion_waypoints(self) -> tuple[tuple[float, float, float], ...]:
        """(x, z, theta) waypoints after the start pose (:data:`INSERTION_WAYPOINTS`): low over
        the rear floor, tilted; the hook slides under the lip with the pin and the hook's tip
        just over the floor; then the body rotates upright and the pin drops into the slot."""
        return INSERTION_WAYPOINTS

    def segment_speeds(self) -> tuple[float, ...]:
        return SEGMENT_SPEEDS


def build_model(cfg: CondenserScene = CondenserScene()) -> mujoco.MjModel:
    """Compile the cell."""
    return cell.build_model(cfg)
