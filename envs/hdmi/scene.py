"""MJCF of the HDMI-insertion cell (paper Sec. V-D, Task 3), built from parameters.

An HDMI plug goes down into its port, whose opening faces up, next to an obstacle: a block
taller than the plug's start height is above the fixture's floor, just left of the port. The
plug starts behind the obstacle (left of it, above its top), so it has to rise over it, cross
to above the port and descend close along its face: a straight line from the start into the
port runs the plug into the obstacle.

Task frame (= the fixture frame): axes parallel to the world, origin at the seated pose of the
part frame, which sits at the bottom centre of the plug's tip. Seated, the tip stands in the
port's channel with its bottom face on the channel floor (z = 0).

Side view (x right, z up; defaults in mm)::

         obstacle          plug body (11 wide)
        +--------+         +-----------+
        |        |  gap 2  |           |
        |  h=30  |<------->|___     ___|
        |        |             | tip |  (4.5 thick along x, 14 wide along y, 9 long)
        |        |       port  |     |  port
        |        |       wall +|     |+ wall   depth 8
    ____|________|____________||_____||______ floor (z = 0)
      -15.5    -7.5          -2.45   2.45

The tip fits its channel with ``clearance`` (total per axis). The port's shield springs press
on the tip's two wide faces (the ones facing +-x): their contacts act from ``spring_preload``
inside the gap on, so a centred tip is squeezed by both and the friction resists the insertion.
That friction is why the task needs a push: its reference wrench ``f_g`` is 10 N along the
insertion axis (the env config's ``f_goal``), as in the paper; without it the plug stalls
short of the seat (``tests/test_tasks.py``).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import mujoco
from hybrid_assembly.envs import cell

MM = 1e-3

TIP = "plug_tip"
BODY = "plug_body"
WALLS = ("port_xneg", "port_xpos", "port_yneg", "port_ypos")
PART_GEOMS = (TIP, BODY)
SPRINGS = ("spring_xneg", "spring_xpos")
FIXTURE_GEOMS = ("fix_floor",) + WALLS + ("obstacle",) + SPRINGS


@dataclasses.dataclass(frozen=True)
class HDMIScene(cell.CellConfig):
    """Geometry and solver parameters of the HDMI cell (SI units)."""

    clearance: float = 0.0004
    """Total clearance of the tip in its channel per axis [m] (split evenly between facing walls)."""
    tip_thickness: float = 0.0045
    """Tip size along x (the thin side) [m]."""
    tip_width: float = 0.014
    """Tip size along y [m]."""
    tip_length: float = 0.009
    """Tip length along z [m] (longer than the port is deep: the body stays clear of the port)."""
    body_thickness: float = 0.011
    """Plug body along x [m]."""
    body_width: float = 0.021
    """Plug body along y [m]."""
    body_height: float = 0.018
    """Plug body along z [m]."""
    port_depth: float = 0.008
    """Depth of the port's channel [m]."""
    port_wall: float = 0.003
    """Thickness of the port's walls [m]."""
    spring_interference: float = 0.00005
    """How far each shield spring pad reaches into the tip's path [m] (pads on both x walls)."""
    spring_height: float = 0.004
    """Height of the spring pads, from the channel floor up [m]."""
    spring_solref: tuple[float, float] = (0.07, 1.0)
    """MuJoCo ``solref`` (time constant [s], damping ratio) of the pad contacts: how stiff the springs are."""
    obstacle_gap: float = 0.002
    """Gap between the obstacle and the plug body's left face when seated [m]."""
    obstacle_thickness: float = 0.008
    """Obstacle along x [m]."""
    obstacle_height: float = 0.030
    """Obstacle height [m] (the plug starts above it)."""
    obstacle_width: float = 0.040
    """Obstacle along y [m]."""
    grasp_offset: float = 0.005
    """Distance from the flange to the top of the plug body along the flange axis [m]."""
    part_mass: float = 0.02
    """Mass of the plug [kg]."""
    friction: float = 0.5
    """Sliding friction coefficient of the part-fixture pairs."""
    lead_in: float = 0.0008
    """Size of a 45° lead-in chamfer along the top inner edge of each of the port's four walls
    [m] (0: square edges, the default until git f55f40a). Real receptacles have one; it turns a
    lateral error of up to about this much into a force across that a compliant or
    force-following policy can slide along (0.8 mm: the robust distribution's ±0.5 mm fixture
    belief across plus the 0.2 mm a side of the channel; docs/uncertainty.md).
    Modelled as a box turned 45° whose face is the slope, on walls lowered by ``lead_in``
    (:meth:`rotated_boxes`); at most half the wall and clear of the shield springs."""

    task: ClassVar[str] = "hdmi"

    def __post_init__(self):
        cell.check_common(self)
        for f in ("tip_thickness", "tip_width", "tip_length", "body_thickness", "body_width", "body_height",
                  "port_depth", "port_wall", "obstacle_gap", "obstacle_thickness", "obstacle_height",
                  "obstacle_width"):
            if getattr(self, f) <= 0:
                raise ValueError(f"{f} must be positive, got {getattr(self, f)}")
        if self.port_depth >= self.tip_length:
            raise ValueError("port_depth must be shorter than the tip, or the plug body lands on the port")
        if not 0 <= self.spring_interference < 0.0005 or not 0 < self.spring_height <= self.port_depth:
            raise ValueError("spring_interference must be in [0, 0.5 mm) and spring_height in (0, port_depth]")
        top = min(self.port_wall / 2, (self.port_depth - self.spring_height) / 2)
        if not 0 <= self.lead_in <= top:
            raise ValueError(f"lead_in must be in [0, {top * 1e3:.2f} mm] (half the wall, clear of the springs), "
                             f"got {self.lead_in * 1e3:.2f} mm")

    # ---------------------------------------------------------------- geometry
    @property
    def height(self) -> float:
        """Plug height from the tip's bottom to the body's top [m]."""
        return self.tip_length + self.body_height

    def part_boxes(self) -> cell.Boxes:
        """The plug's boxes in the part frame (origin at the tip's bottom centre)."""
        import numpy as np

        t, w, L = self.tip_thickness, self.tip_width, self.tip_length
        bt, bw = self.body_thickness, self.body_width
        return {
            TIP: (np.array([-t / 2, -w / 2, 0.0]), np.array([t / 2, w / 2, L])),
            BODY: (np.array([-bt / 2, -bw / 2, L]), np.array([bt / 2, bw / 2, self.height])),
        }

    def fixture_boxes(self) -> cell.Boxes:
        """The port's walls and the obstacle in the task frame."""
        import numpy as np

        c, pw = self.clearance, self.port_wall
        dp = self.port_depth - self.lead_in  # the walls' top, lowered under a lead-in's ridge
        hx, hy = (self.tip_thickness + c) / 2, (self.tip_width + c) / 2
        ox = -(self.body_thickness / 2 + self.obstacle_gap)
        ow = self.obstacle_width / 2
        return {
            "port_xneg": (np.array([-hx - pw, -hy - pw, 0.0]), np.array([-hx, hy + pw, dp])),
            "port_xpos": (np.array([hx, -hy - pw, 0.0]), np.array([hx + pw, hy + pw, dp])),
            "port_yneg": (np.array([-hx, -hy - pw, 0.0]), np.array([hx, -hy, dp])),
            "port_ypos": (np.array([-hx, hy, 0.0]), np.array([hx, hy + pw, dp])),
            "obstacle": (np.array([ox - self.obstacle_thickness, -ow, 0.0]), np.array([ox, ow, self.obstacle_height])),
            # The shield springs: pads on the x walls reaching spring_interference past the tip's face.
            "spring_xneg": (np.array([-hx - 0.0005, -hy / 2, 0.0]),
                            np.array([-self.tip_thickness / 2 + self.spring_interference, hy / 2, self.spring_height])),
            "spring_xpos": (np.array([self.tip_thickness / 2 - self.spring_interference, -hy / 2, 0.0]),
                            np.array([hx + 0.0005, hy / 2, self.spring_height])),
        }

    def rotated_boxes(self) -> cell.Rotated:
        """The lead-in chamfers (none without ``lead_in``): per wall, a box of square section
        turned 45° about the wall's long axis, centred ``lead_in`` out from the channel's edge at
        the lowered top, so that its inner upper face runs from the channel's edge at
        ``port_depth - lead_in`` up and out to a ridge ``lead_in`` out at ``port_depth``."""
        import numpy as np

        a = self.lead_in
        if a <= 0:
            return {}
        c, pw, z = self.clearance, self.port_wall, self.port_depth - self.lead_in
        hx, hy = (self.tip_thickness + c) / 2, (self.tip_width + c) / 2
        r = a / np.sqrt(2.0)
        q = np.pi / 4
        return {
            "lead_xneg": (np.array([-hx - a, 0.0, z]), np.array([r, hy + pw, r]), (0.0, q, 0.0)),
            "lead_xpos": (np.array([hx + a, 0.0, z]), np.array([r, hy + pw, r]), (0.0, q, 0.0)),
            "lead_yneg": (np.array([0.0, -hy - a, z]), np.array([hx, r, r]), (q, 0.0, 0.0)),
            "lead_ypos": (np.array([0.0, hy + a, z]), np.array([hx, r, r]), (q, 0.0, 0.0)),
        }

    def contact_pairs(self) -> tuple[cell.Pair, ...]:
        pairs = [cell.Pair(TIP, g) for g in ("fix_floor",) + WALLS + tuple(self.rotated_boxes()) + ("obstacle",)]
        pairs += [cell.Pair(TIP, g, solref=self.spring_solref) for g in SPRINGS]
        pairs += [cell.Pair(BODY, g) for g in ("fix_floor",) + WALLS + ("obstacle",)]
        return tuple(pairs)

    def seated_clearances(self) -> dict[str, float]:
        """Gaps between the seated tip and the channel walls [m]."""
        fb, pb = self.fixture_boxes(), self.part_boxes()
        lo, hi = pb[TIP]
        return {
            "x_tip_to_wall_neg": float(lo[0] - fb["port_xneg"][1][0]),
            "x_tip_to_wall_pos": float(fb["port_xpos"][0][0] - hi[0]),
            "y_tip_to_wall_neg": float(lo[1] - fb["port_yneg"][1][1]),
            "y_tip_to_wall_pos": float(fb["port_ypos"][0][1] - hi[1]),
            "x_body_to_obstacle": float(pb[BODY][0][0] - fb["obstacle"][1][0]),
        }

    def xml(self) -> str:
        return cell.cell_xml(
            model="ur3e_hdmi_insertion", part=self.part_boxes(), fixture=self.fixture_boxes(),
            pairs=self.contact_pairs(), part_offset=self.grasp_offset + self.height, rotated=self.rotated_boxes(),
            inertial_pos=(0.0, 0.0, self.tip_length + self.body_height / 2), part_mass=self.part_mass,
            friction=self.friction, **self.cell_options(), part_rgba="0.15 0.15 0.18 1", fixture_rgba="0.35 0.6 0.35 1")

    # ---------------------------------------------------------------- the scripted path
    def insertion_waypoints(self) -> tuple[tuple[float, float, float], ...]:
        """(x, z, theta) waypoints after the start pose: rise and square up over the obstacle,
        cross to above the port, come down along the obstacle's face to just above the mouth,
        then push in."""
        over = self.obstacle_height + 0.008
        return ((0.0, over, 0.0), (0.0, self.port_depth + 0.0015, 0.0), (0.0, 0.0, 0.0))

    def segment_speeds(self) -> tuple[float, ...]:
        """Cartesian speed along each segment of :meth:`insertion_waypoints` [m/s]."""
        return (0.02, 0.01, 0.003)


def build_model(cfg: HDMIScene = HDMIScene()) -> mujoco.MjModel:
    """Compile the cell."""
    return cell.build_model(cfg)
