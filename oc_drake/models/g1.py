"""The 29-DoF Unitree G1: model files, joint order, actuators, poses and collision primitives.

Where its model lives, its canonical joint order, actuators, nominal poses and the collision
primitives both simulators use.

The URDF and meshes come from the PyPI package ``example-robot-data`` (installed, never
downloaded at run time). Figures for actuators and poses are those published with the
BeyondMimic / mjlab G1 configuration, collected in ``shared/reference/g1_facts.md``.
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from oc_drake.models.urdf import RobotDescription, parse_urdf

FloatArray = NDArray[np.float64]

JOINT_NAMES: tuple[str, ...] = tuple(
    f"{name}_joint"
    for name in (
        "left_hip_pitch", "left_hip_roll", "left_hip_yaw", "left_knee", "left_ankle_pitch", "left_ankle_roll",
        "right_hip_pitch", "right_hip_roll", "right_hip_yaw", "right_knee", "right_ankle_pitch", "right_ankle_roll",
        "waist_yaw", "waist_roll", "waist_pitch",
        "left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_elbow",
        "left_wrist_roll", "left_wrist_pitch", "left_wrist_yaw",
        "right_shoulder_pitch", "right_shoulder_roll", "right_shoulder_yaw", "right_elbow",
        "right_wrist_roll", "right_wrist_pitch", "right_wrist_yaw",
    )
)  # fmt: skip
"""The canonical joint order (the Unitree SDK order). Every array of 29 joints uses it."""

NUM_JOINTS: int = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

BASE_BODY = "pelvis"
TORSO_BODY = "torso_link"
LEFT_HAND_BODY = "left_rubber_hand"
RIGHT_HAND_BODY = "right_rubber_hand"
LEFT_FOOT_BODY = "left_ankle_roll_link"
RIGHT_FOOT_BODY = "right_ankle_roll_link"
TRACKED_BODIES: tuple[str, ...] = (
    TORSO_BODY, LEFT_HAND_BODY, RIGHT_HAND_BODY, LEFT_FOOT_BODY, RIGHT_FOOT_BODY
)  # fmt: skip
"""The bodies contact flow tracks: torso, rubber hands, ankle-roll links (in that order)."""
END_EFFECTOR_BODIES: tuple[str, ...] = (LEFT_HAND_BODY, RIGHT_HAND_BODY, LEFT_FOOT_BODY, RIGHT_FOOT_BODY)
"""Bodies of the 4 contact flags, in flag order: left hand, right hand, left foot, right foot."""


@dataclass(frozen=True)
class ActuatorGroup:
    """One motor type of the G1 (figures from g1_facts.md).

    Attributes:
        effort_limit: N m.
        velocity_limit: rad/s.
        armature: reflected rotor inertia, kg m^2.
        kp: position gain, N m/rad (``armature * (2 pi 10)^2``).
        kd: velocity gain, N m s/rad (``4 * armature * 2 pi 10``).
    """

    name: str
    effort_limit: float
    velocity_limit: float
    armature: float
    kp: float
    kd: float


def _group(name: str, effort: float, velocity: float, armature: float) -> ActuatorGroup:
    omega = 2 * math.pi * 10.0  # 10 Hz natural frequency
    return ActuatorGroup(name, effort, velocity, armature, armature * omega**2, 2 * 2.0 * armature * omega)


ACTUATOR_GROUPS: dict[str, ActuatorGroup] = {
    g.name: g
    for g in (
        _group("7520-14", 88.0, 32.0, 0.010177520),
        _group("7520-22", 139.0, 20.0, 0.025101925),
        _group("5020", 25.0, 37.0, 0.003609725),
        _group("4010", 5.0, 22.0, 0.004250000),
        _group("2x5020", 50.0, 37.0, 0.007219450),
    )
}


def _joint_group(joint: str) -> str:
    base = joint.removesuffix("_joint").removeprefix("left_").removeprefix("right_")
    if base in ("hip_pitch", "hip_yaw", "waist_yaw"):
        return "7520-14"
    if base in ("hip_roll", "knee"):
        return "7520-22"
    if base in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll"):
        return "5020"
    if base in ("wrist_pitch", "wrist_yaw"):
        return "4010"
    if base in ("waist_roll", "waist_pitch", "ankle_pitch", "ankle_roll"):
        return "2x5020"
    raise KeyError(joint)


ACTUATOR_OF_JOINT: dict[str, ActuatorGroup] = {j: ACTUATOR_GROUPS[_joint_group(j)] for j in JOINT_NAMES}
EFFORT_LIMITS: FloatArray = np.array([ACTUATOR_OF_JOINT[j].effort_limit for j in JOINT_NAMES])
"""(29,) N m, canonical order."""
ARMATURE: FloatArray = np.array([ACTUATOR_OF_JOINT[j].armature for j in JOINT_NAMES])
"""(29,) kg m^2, canonical order."""
KP: FloatArray = np.array([ACTUATOR_OF_JOINT[j].kp for j in JOINT_NAMES])
"""(29,) N m/rad, canonical order."""
KD: FloatArray = np.array([ACTUATOR_OF_JOINT[j].kd for j in JOINT_NAMES])
"""(29,) N m s/rad, canonical order."""
ACTION_SCALE: FloatArray = 0.25 * EFFORT_LIMITS / KP
"""(29,) rad per unit action, the scale commonly used with these gains."""


def _pose(values: dict[str, float]) -> FloatArray:
    q = np.zeros(NUM_JOINTS)
    for key, value in values.items():
        matched = [j for j in JOINT_NAMES if j == key or j.removesuffix("_joint").endswith(key)]
        if not matched:
            raise KeyError(key)
        for j in matched:
            q[JOINT_INDEX[j]] = value
    return q


NOMINAL_POSES: dict[str, FloatArray] = {
    "home": _pose(
        {
            "hip_pitch": -0.1, "knee": 0.3, "ankle_pitch": -0.2, "shoulder_pitch": 0.2, "elbow": 1.28,
            "left_shoulder_roll": 0.2, "right_shoulder_roll": -0.2,
        }
    ),
    "knees_bent": _pose(
        {
            "hip_pitch": -0.312, "knee": 0.669, "ankle_pitch": -0.363, "elbow": 0.6, "shoulder_pitch": 0.2,
            "left_shoulder_roll": 0.2, "right_shoulder_roll": -0.2,
        }
    ),
}  # fmt: skip
"""Named nominal joint positions (29, canonical order, rad)."""
NOMINAL_PELVIS_HEIGHT: dict[str, float] = {"home": 0.7837, "knees_bent": 0.76}
"""The pelvis heights published with those poses, m (the scene builders compute their own, feet on the floor)."""
DEFAULT_POSE = "knees_bent"


@dataclass(frozen=True)
class CollisionPrimitive:
    """One collision primitive fixed to a robot body.

    Attributes:
        body: link name.
        kind: ``sphere``, ``capsule`` or ``box``.
        size: sphere (radius,); capsule (radius, length of the segment between the cap centres); box (3 full extents); m.
        position: (3,) centre in the body frame, m.
        axis: capsule axis in the body frame (ignored for spheres and boxes, which are axis-aligned).
        name: unique geometry name.
    """

    body: str
    kind: str
    size: tuple[float, ...]
    position: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    name: str = ""


SOLE_Z: float = -0.035
"""Sole plane in the ankle-roll link frame, m (the URDF's contact spheres touch it)."""
_SOLE_RADIUS = 0.01


def _capsule(body: str, name: str, a: tuple[float, float, float], b: tuple[float, float, float], radius: float):
    pa, pb = np.array(a), np.array(b)
    d = pb - pa
    length = float(np.linalg.norm(d))
    mid = tuple(float(v) for v in (pa + pb) / 2)
    axis = tuple(float(v) for v in d / length)
    return CollisionPrimitive(body, "capsule", (radius, length), mid, axis, name)  # type: ignore[arg-type]


def _side_primitives(side: str) -> list[CollisionPrimitive]:
    s = 1.0 if side == "left" else -1.0
    zc = SOLE_Z + _SOLE_RADIUS
    foot = f"{side}_ankle_roll_link"
    prims = [
        # Four sole capsules along x: heel and toe on each edge of the sole.
        _capsule(foot, f"{side}_sole_heel_outer", (-0.05, s * 0.026, zc), (0.03, s * 0.026, zc), _SOLE_RADIUS),
        _capsule(foot, f"{side}_sole_toe_outer", (0.04, s * 0.028, zc), (0.12, s * 0.028, zc), _SOLE_RADIUS),
        _capsule(foot, f"{side}_sole_heel_inner", (-0.05, -s * 0.026, zc), (0.03, -s * 0.026, zc), _SOLE_RADIUS),
        _capsule(foot, f"{side}_sole_toe_inner", (0.04, -s * 0.028, zc), (0.12, -s * 0.028, zc), _SOLE_RADIUS),
        _capsule(f"{side}_hip_yaw_link", f"{side}_thigh", (0.0, 0.0, -0.03), (-0.07, s * 0.002, -0.16), 0.055),
        _capsule(f"{side}_knee_link", f"{side}_shin", (0.0, 0.0, -0.05), (0.0, 0.0, -0.25), 0.045),
        _capsule(f"{side}_shoulder_yaw_link", f"{side}_upper_arm", (0.0, 0.0, -0.01), (0.012, 0.0, -0.07), 0.038),
        _capsule(f"{side}_elbow_link", f"{side}_forearm", (0.01, 0.0, 0.0), (0.09, 0.0, -0.008), 0.032),
        # Rubber hand: two spheres along the hand, so a squeeze makes two contacts per hand
        # and a held box cannot pivot about the line between the hands.
        CollisionPrimitive(f"{side}_rubber_hand", "sphere", (0.035,), (0.045, -s * 0.0145, 0.01), name=f"{side}_hand_rear"),
        CollisionPrimitive(f"{side}_rubber_hand", "sphere", (0.035,), (0.095, -s * 0.0145, 0.01), name=f"{side}_hand_front"),
    ]
    return prims


COLLISION_PRIMITIVES: tuple[CollisionPrimitive, ...] = tuple(
    _side_primitives("left")
    + _side_primitives("right")
    + [
        CollisionPrimitive("pelvis", "sphere", (0.075,), (0.0, 0.0, -0.07), name="pelvis"),
        CollisionPrimitive("torso_link", "box", (0.15, 0.2, 0.3), (0.005, 0.0, 0.16), name="torso"),
        CollisionPrimitive("head_link", "sphere", (0.085,), (0.004, 0.0, 0.428), name="head"),
    ]
)
"""Every collision primitive of the G1 (robot-robot pairs never collide)."""

HAND_PALM_POINT: dict[str, FloatArray] = {
    LEFT_HAND_BODY: np.array([0.07, -0.0145, 0.01]),
    RIGHT_HAND_BODY: np.array([0.07, 0.0145, 0.01]),
}
"""The palm centre of each rubber hand in its body frame, m (between the two hand spheres)."""
HAND_SPHERE_RADIUS: float = 0.035


def palm_points(hand_positions: FloatArray, hand_rotations: FloatArray) -> FloatArray:
    """(2, 3) the left and right palm points (`HAND_PALM_POINT`) from the two rubber hands' frames, world, m.

    Args:
        hand_positions: (2, 3) the left and right rubber hands' origins (forward kinematics rows), m.
        hand_rotations: (2, 3, 3) their rotations.
    """
    return np.stack([hand_positions[h] + hand_rotations[h] @ HAND_PALM_POINT[b] for h, b in
                     enumerate((LEFT_HAND_BODY, RIGHT_HAND_BODY))])  # fmt: skip


@functools.cache
def example_robot_data_share() -> Path:
    """The installed ``share/example-robot-data`` folder (the ``package://example-robot-data`` root)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as e:
        raise FileNotFoundError("example-robot-data is not installed; run `make test` to set up .venv") from e
    share = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    if not share.is_dir():
        raise FileNotFoundError(f"example-robot-data is installed but {share} is missing")
    return share


def g1_description_dir() -> Path:
    """The installed ``g1_description`` folder (``urdf/`` and ``meshes/``)."""
    return example_robot_data_share() / "robots" / "g1_description"


def g1_urdf_path() -> Path:
    """The 29-DoF G1 URDF (rev 1.0) from example-robot-data."""
    return g1_description_dir() / "urdf" / "g1_29dof_rev_1_0.urdf"


@functools.cache
def g1_description() -> RobotDescription:
    """The parsed G1 URDF (cached)."""
    description = parse_urdf(g1_urdf_path())
    names = {j.name for j in description.joints if j.type == "revolute"}
    if names != set(JOINT_NAMES):
        raise RuntimeError(f"G1 URDF joints differ from the canonical list: {sorted(names ^ set(JOINT_NAMES))}")
    return description


def joint_limits() -> tuple[FloatArray, FloatArray]:
    """(29,) lower and (29,) upper position limits in rad, canonical order, from the URDF."""
    d = g1_description()
    lower = np.array([d.joint(j).lower for j in JOINT_NAMES])
    upper = np.array([d.joint(j).upper for j in JOINT_NAMES])
    return lower, upper
