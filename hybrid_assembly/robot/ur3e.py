"""Universal Robots UR3e: published DH table, limits, and an MJCF body chain built from it.

The joint angles of the model follow the UR controller's zero and sign (the standard DH
convention of Universal Robots' published table), so a joint vector read off a real UR3e
(``get_actual_q``) means the same pose here.

Each MJCF body ``link{i}`` carries joint ``i`` at its origin, which is DH frame ``i-1``; its
child sits at ``Trans_z(d_i) Trans_x(a_i) Rot_x(alpha_i)``. The flange (tool0) is DH frame 6.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
LINK_NAMES = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")

# (a [m], d [m], alpha [rad]) per joint, standard DH, Universal Robots' published values.
DH_A = np.array([0.0, -0.24355, -0.2132, 0.0, 0.0, 0.0])
DH_D = np.array([0.15185, 0.0, 0.0, 0.13105, 0.08535, 0.0921])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])
LINK_MASS = np.array([1.98, 3.4445, 1.437, 0.871, 0.805, 0.261])  # kg

SPEED_LIMIT = np.deg2rad(np.array([180.0, 180.0, 180.0, 360.0, 360.0, 360.0]))  # rad/s
TORQUE_LIMIT = np.array([56.0, 56.0, 28.0, 12.0, 12.0, 12.0])  # N m (UR3e datasheet)
JOINT_RANGE = np.array([[-2 * np.pi, 2 * np.pi]] * 2 + [[-np.pi, np.pi]] + [[-2 * np.pi, 2 * np.pi]] * 3)
PAYLOAD = 3.0  # kg
REACH = 0.5  # m

# Joint position servos emulating servoj: stiffness [N m/rad] and damping [N m s/rad].
SERVO_KP = np.array([2000.0, 2000.0, 1500.0, 500.0, 500.0, 300.0])
SERVO_KV = np.array([80.0, 80.0, 50.0, 10.0, 10.0, 6.0])
ARMATURE = np.array([0.2, 0.2, 0.1, 0.02, 0.02, 0.02])  # reflected rotor inertia [kg m^2]
JOINT_DAMPING = np.array([1.0, 1.0, 0.5, 0.1, 0.1, 0.1])

# A configuration with the flange pointing straight down above the workspace.
HOME_Q = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])


def dh_transform(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Standard DH link transform ``Rot_z(theta) Trans_z(d) Trans_x(a) Rot_x(alpha)``."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def forward_kinematics(q) -> np.ndarray:
    """Base-to-flange homogeneous transform from the DH table (numpy, for tests and tools)."""
    t = np.eye(4)
    for i in range(6):
        t = t @ dh_transform(DH_A[i], DH_D[i], DH_ALPHA[i], float(q[i]))
    return t


def _quat_rot_x(alpha: float) -> str:
    return f"{np.cos(alpha / 2):.12g} {np.sin(alpha / 2):.12g} 0 0"


def arm_body_xml(tool_xml: str, base_pos=(0.0, 0.0, 0.0)) -> str:
    """MJCF ``<body>`` chain of the arm with ``tool_xml`` inserted in the flange frame.

    The arm's geoms are visual only (``contype=conaffinity=0``): the arm never collides. The
    links are gravity-compensated (``gravcomp``), as the UR controller does; whatever the
    tool holds is not, so its weight reaches the flange F/T sensor.
    """
    radius = (0.045, 0.045, 0.038, 0.032, 0.032, 0.032)
    open_tags = []
    for i in range(6):
        a, d = DH_A[i], DH_D[i]
        # Joint i sits at the origin of this body (DH frame i-1), axis +z.
        if i == 0:
            pos, quat = " ".join(f"{v:.12g}" for v in base_pos), "1 0 0 0"
        else:
            pos = f"{DH_A[i - 1]:.12g} 0 {DH_D[i - 1]:.12g}"
            quat = _quat_rot_x(DH_ALPHA[i - 1])
        length = float(np.hypot(a, d))
        com = f"{a / 2:.6g} 0 {d / 2:.6g}"
        m = LINK_MASS[i]
        r = radius[i]
        inertia = m * (r**2 / 2 + length**2 / 12)
        lo, hi = JOINT_RANGE[i]
        open_tags.append(
            f'<body name="{LINK_NAMES[i]}" pos="{pos}" quat="{quat}" gravcomp="1">\n'
            f'  <inertial pos="{com}" mass="{m}" diaginertia="{inertia:.6g} {inertia:.6g} {inertia:.6g}"/>\n'
            f'  <joint name="{JOINT_NAMES[i]}" axis="0 0 1" range="{lo:.9g} {hi:.9g}" '
            f'armature="{ARMATURE[i]}" damping="{JOINT_DAMPING[i]}"/>\n'
            f'  <geom class="arm_visual" type="capsule" fromto="0 0 -0.03 0 0 0.03" size="{r:.4g}"/>\n'
            f'  <geom class="arm_visual" type="capsule" fromto="0 0 0 {a:.6g} 0 {d:.6g}" size="{r * 0.8:.4g}"/>\n'
        )
    flange = (
        f'<body name="tool" pos="{DH_A[5]:.12g} 0 {DH_D[5]:.12g}" quat="{_quat_rot_x(DH_ALPHA[5])}" gravcomp="1">\n'
        f"{tool_xml}\n</body>\n"
    )
    return "".join(open_tags) + flange + "</body>\n" * 6


def actuator_xml() -> str:
    """Joint position servos (servoj emulation) with the UR3e's joint torque limits."""
    rows = []
    for i, name in enumerate(JOINT_NAMES):
        lo, hi = JOINT_RANGE[i]
        rows.append(
            f'<position name="servo_{name}" joint="{name}" kp="{SERVO_KP[i]}" kv="{SERVO_KV[i]}" '
            f'ctrlrange="{lo:.9g} {hi:.9g}" forcerange="{-TORQUE_LIMIT[i]} {TORQUE_LIMIT[i]}"/>'
        )
    return "\n".join(rows)
