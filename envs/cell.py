"""The assembly cell shared by every task: the UR3e with its wrist F/T sensor holding a part
over a fixture, all of it built as MJCF from boxes.

A task (``envs/<task>/scene.py``) supplies its geometry as a scene config that this module
turns into a model: the part's boxes in the part frame, the fixture's boxes in the task frame,
the part-fixture contact pairs, and where the part frame sits below the flange. Everything
else is the same for every task and built here: the arm and its servos
(:mod:`hybrid_assembly.robot.ur3e`), the flange sensor, the sites the env measures (``flange``,
``part_nominal`` where the robot believes the part frame is, ``part`` on the part itself,
``task`` on the fixture), the solver options and the floor plane (at the task frame's z = 0 unless the task lowers it).

Only the listed pairs collide (MJX collides boxes reliably; cylinders against boxes it does
not): every other geom has ``contype = conaffinity = 0``.

A scene config implements :class:`Scene`: the insertion env builds its model from
:meth:`Scene.xml` and nothing else task-specific; :func:`model_digest` identifies the model
(bundles record it, deployment checks it).
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import ClassVar, Protocol

import mujoco
import numpy as np

from hybrid_assembly.robot import ur3e

Boxes = dict[str, tuple[np.ndarray, np.ndarray]]
"""Geom name -> (lower corner, upper corner) of an axis-aligned box [m]."""

Rotated = dict[str, tuple[np.ndarray, np.ndarray, tuple[float, float, float]]]
"""Geom name -> (centre, half-sizes, Euler angles xyz [rad]) of a turned box [m] (a chamfer's
sloped face, ``envs/hdmi/scene.py``)."""


def rotated_boxes(scene) -> Rotated:
    """A scene's turned fixture boxes (``scene.rotated_boxes()``; none where it has no such method)."""
    f = getattr(scene, "rotated_boxes", None)
    return f() if f is not None else {}


@dataclasses.dataclass(frozen=True)
class Pair:
    """One part-fixture contact pair; ``solref`` (MuJoCo's default when ``None``) sets how
    stiff the contact is (the HDMI port's shield-spring pads are soft)."""

    part: str
    fixture: str
    solref: tuple[float, float] | None = None

    def xml(self, friction: float) -> str:
        extra = "" if self.solref is None else ' solref="' + " ".join(f"{v:.7g}" for v in self.solref) + '"'
        return (f'<pair geom1="{self.part}" geom2="{self.fixture}" condim="3" '
                f'friction="{friction} {friction} 0.005 0.0001 0.0001"{extra}/>')


@dataclasses.dataclass(frozen=True)
class CellConfig:
    """What every task's cell shares: where the fixture stands and how MuJoCo solves the cell.
    Each task's scene config extends it with its geometry."""

    fixture_pos: tuple[float, float, float] = (-0.30, -0.13105, 0.20)
    """Fixture (task frame) origin in the robot base frame [m]."""
    timestep: float = 0.002
    """Physics step [s] (the controller runs once per step at 500 Hz)."""
    solver: str = "Newton"
    """MuJoCo constraint solver."""
    iterations: int = 4
    """Solver iterations (see benchmarks/solver_sweep.py for how this was chosen)."""
    ls_iterations: int = 6
    """Line-search iterations."""
    cone: str = "pyramidal"
    """Friction cone."""
    collisions: bool = True
    """Part-fixture contacts on; off reproduces the paper's trajectory-score test (Result 3)."""
    max_contact_points: int = -1
    """MJX only: keep at most this many contacts (the deepest) per step; -1 keeps all."""

    def cell_options(self) -> dict:
        """These fields as :func:`cell_xml`'s keyword arguments."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(CellConfig)}


class Scene(Protocol):
    """What a task's scene config provides (e.g. ``envs/hdmi/scene.py``): a frozen dataclass,
    in practice a :class:`CellConfig` extended with the task's geometry (configs write it to
    JSON and read it back; the cell uncertainty rebuilds it with another ``clearance``)."""

    task: ClassVar[str]
    """The task's registered name, its tag in JSON (:data:`hybrid_assembly.envs.TASKS`)."""
    clearance: float
    """Total clearance of the fit [m] (the fixture's boxes are linear in it:
    :class:`hybrid_assembly.envs.uncertainty.CellModel`)."""
    friction: float
    """Sliding friction of the part-fixture pairs."""
    timestep: float
    """Physics step [s] (the controller ticks once per step)."""

    def xml(self) -> str:
        """The whole cell as MJCF (:func:`cell_xml`): what the env builds its model from."""
        ...

    def part_boxes(self) -> Boxes:
        """The part's boxes in the part frame."""
        ...

    def fixture_boxes(self) -> Boxes:
        """The fixture's boxes in the task frame."""
        ...

    def seated_clearances(self) -> dict[str, float]:
        """Gaps between the seated part and the faces that locate it [m]."""
        ...

    def insertion_waypoints(self) -> tuple[tuple[float, float, float], ...]:
        """(x, z, theta) waypoints of the scripted insertion after the start pose
        (:mod:`hybrid_assembly.sim.scripted`, the demonstrations)."""
        ...

    def segment_speeds(self) -> tuple[float, ...]:
        """Cartesian speed along each segment of :meth:`insertion_waypoints` [m/s]."""
        ...


def box_xml(name: str, lo, hi, rgba: str, cls: str = "fixture") -> str:
    """A box geom spanning corners ``lo`` .. ``hi``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    return (f'<geom name="{name}" class="{cls}" type="box" pos="{c[0]:.7g} {c[1]:.7g} {c[2]:.7g}" '
            f'size="{h[0]:.7g} {h[1]:.7g} {h[2]:.7g}" rgba="{rgba}"/>')


def rotated_box_xml(name: str, centre, half, euler, rgba: str, cls: str = "fixture") -> str:
    """A box geom of half-sizes ``half`` at ``centre``, turned by Euler angles ``euler`` (xyz)."""
    c, h = np.asarray(centre, float), np.asarray(half, float)
    return (f'<geom name="{name}" class="{cls}" type="box" pos="{c[0]:.7g} {c[1]:.7g} {c[2]:.7g}" '
            f'size="{h[0]:.7g} {h[1]:.7g} {h[2]:.7g}" euler="{euler[0]:.7g} {euler[1]:.7g} {euler[2]:.7g}" '
            f'rgba="{rgba}"/>')


def cell_xml(*, model: str, part: Boxes, fixture: Boxes, pairs: tuple[Pair, ...], part_offset: float,
             inertial_pos: tuple[float, float, float], part_mass: float, fixture_pos, friction: float,
             timestep: float, solver: str, iterations: int, ls_iterations: int, cone: str, collisions: bool,
             max_contact_points: int, floor_z: float = 0.0, part_rgba: str = "0.85 0.55 0.15 1",
             fixture_rgba: str = "0.3 0.45 0.7 1", rotated: Rotated | None = None) -> str:
    """The MJCF of a cell.

    ``part_offset`` is the distance from the flange to the part frame along the flange axis
    (grasp offset plus the part's height: the part frame is at the part's bottom). The part
    frame's axes: part x = flange y, part y = flange x, part z = -flange z, so with the tool
    pointing down the part frame is parallel to the task frame. ``floor_z`` is the height of
    the fixture's floor plane in the task frame (below 0 where a slot goes into the floor);
    ``rotated``: more fixture boxes, turned (:data:`Rotated`; the compiler's angles are radians).
    """
    tool = ['<site name="flange" size="0.004" rgba="1 0 0 1"/>',
            f'<site name="part_nominal" pos="0 0 {part_offset:.7g}" quat="0 0.70710678118 0.70710678118 0" size="0.002"/>',
            f'<body name="part" pos="0 0 {part_offset:.7g}" quat="0 0.70710678118 0.70710678118 0">',
            f'  <inertial pos="{inertial_pos[0]:.4g} {inertial_pos[1]:.4g} {inertial_pos[2]:.4g}" mass="{part_mass}" '
            f'diaginertia="1e-5 1e-5 1e-5"/>',
            '  <site name="part" size="0.003" rgba="0 1 0 1"/>']
    for name, (lo, hi) in part.items():
        tool.append("  " + box_xml(name, lo, hi, part_rgba, cls="part"))
    tool.append("</body>")
    fix = [f'<body name="fixture" pos="{" ".join(f"{v:.7g}" for v in fixture_pos)}">',
           '  <site name="task" size="0.003" rgba="0 0 1 1"/>',
           '  <geom name="fix_floor" class="fixture" type="plane"'
           + (f' pos="0 0 {floor_z:.7g}"' if floor_z else "")
           + ' size="0.06 0.06 0.01" rgba="0.5 0.5 0.55 1"/>']
    for name, (lo, hi) in fixture.items():
        fix.append("  " + box_xml(name, lo, hi, fixture_rgba))
    for name, (c, h, e) in (rotated or {}).items():
        fix.append("  " + rotated_box_xml(name, c, h, e, fixture_rgba))
    fix.append("</body>")
    pair_xml = "\n".join(p.xml(friction) for p in pairs)
    custom = (f'  <custom><numeric name="max_contact_points" data="{max_contact_points}"/></custom>\n'
              if max_contact_points > 0 else "")
    return f"""<mujoco model="{model}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" integrator="implicitfast" cone="{cone}" solver="{solver}"
          iterations="{iterations}" ls_iterations="{ls_iterations}" gravity="0 0 -9.81">
    <flag eulerdamp="disable"{' contact="disable"' if not collisions else ''}/>
  </option>
  <size memory="2M"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="arm_visual"><geom rgba="0.6 0.65 0.7 1" group="1"/></default>
    <default class="part"><geom group="2"/></default>
    <default class="fixture"><geom group="2"/></default>
  </default>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="table" type="plane" pos="0 0 0" size="1 1 0.01" rgba="0.9 0.9 0.9 1"/>
    <camera name="side" pos="{fixture_pos[0]:.4g} {fixture_pos[1] - 0.35:.4g} {fixture_pos[2] + 0.03:.4g}" xyaxes="1 0 0 0 0 1"/>
    {ur3e.arm_body_xml(chr(10).join(tool))}
    {chr(10).join(fix)}
  </worldbody>
{custom}  <contact>
{pair_xml}
  </contact>
  <actuator>
{ur3e.actuator_xml()}
  </actuator>
  <sensor>
    <force name="ft_force" site="flange"/>
    <torque name="ft_torque" site="flange"/>
  </sensor>
</mujoco>
"""


def build_model(scene: Scene) -> mujoco.MjModel:
    """Compile a task's cell."""
    return mujoco.MjModel.from_xml_string(scene.xml())


def model_digest(scene: Scene) -> str:
    """SHA-256 of the MJCF a scene config builds (identifies the robot + cell model; bundles
    record it and deployment checks it)."""
    return hashlib.sha256(scene.xml().encode()).hexdigest()


def check_common(scene) -> None:
    """Validate the fields every scene config shares."""
    if not 0.0 < scene.clearance <= 0.005:
        raise ValueError(f"clearance must be in (0, 5 mm], got {scene.clearance}")
    if scene.timestep <= 0 or scene.part_mass <= 0:
        raise ValueError("timestep and part_mass must be positive")
    if scene.cone not in ("pyramidal", "elliptic"):
        raise ValueError(f"cone must be 'pyramidal' or 'elliptic', got {scene.cone!r}")
