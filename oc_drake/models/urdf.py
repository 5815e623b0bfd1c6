"""A small URDF reader: the kinematic tree and inertias of a robot, as plain data.

Drake parses the URDF itself (see `drake_builder`); this reader feeds the MuJoCo
builder and the numpy forward kinematics in `oc_drake.kinematics`, so that both
simulators and the simulator-free cores start from the same file. The parity
tests compare what Drake's parser made against what this reader made.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from oc_drake.spatial import rpy_to_rotation

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Inertial:
    """Mass properties of a link.

    Attributes:
        mass: kg.
        com: (3,) centre of mass in the link frame, m.
        inertia: (3, 3) rotational inertia about the centre of mass, in the link frame, kg m^2.
    """

    mass: float
    com: FloatArray
    inertia: FloatArray


@dataclass(frozen=True)
class Link:
    """A URDF link: its name and mass properties (``None`` for massless frames)."""

    name: str
    inertial: Inertial | None


@dataclass(frozen=True)
class Joint:
    """A URDF joint.

    Attributes:
        name: joint name.
        type: ``revolute`` or ``fixed`` (the only kinds the G1 uses).
        parent: parent link name.
        child: child link name.
        origin_xyz: (3,) child joint frame position in the parent link frame, m.
        origin_rpy: (3,) roll, pitch, yaw of the joint frame in the parent link frame, rad.
        axis: (3,) unit rotation axis in the joint (= child link) frame.
        lower: lower position limit, rad.
        upper: upper position limit, rad.
        effort: effort limit from the URDF, N m (the actuator table may override it).
        velocity: velocity limit from the URDF, rad/s.
    """

    name: str
    type: str
    parent: str
    child: str
    origin_xyz: FloatArray
    origin_rpy: FloatArray
    axis: FloatArray
    lower: float
    upper: float
    effort: float
    velocity: float

    @property
    def R_PJ(self) -> FloatArray:  # noqa: N802 - monogram notation
        """(3, 3) rotation of the joint frame in the parent link frame."""
        return rpy_to_rotation(self.origin_rpy)


@dataclass(frozen=True)
class RobotDescription:
    """The kinematic tree of a URDF: links by name, joints in file order, the root link."""

    name: str
    root: str
    links: dict[str, Link]
    joints: tuple[Joint, ...]

    def joint(self, name: str) -> Joint:
        """The joint called ``name``; `KeyError` if there is none."""
        for joint in self.joints:
            if joint.name == name:
                return joint
        raise KeyError(name)

    def children(self, link: str) -> list[Joint]:
        """Joints whose parent is ``link``, in file order."""
        return [j for j in self.joints if j.parent == link]


def _floats(text: str | None, default: str) -> FloatArray:
    return np.array([float(v) for v in (text if text is not None else default).split()], dtype=np.float64)


def parse_urdf(path: Path) -> RobotDescription:
    """Read the links, joints and inertias of the URDF at ``path``."""
    root = ET.parse(path).getroot()
    links: dict[str, Link] = {}
    for element in root.findall("link"):
        inertial = None
        node = element.find("inertial")
        if node is not None:
            origin = node.find("origin")
            rpy = _floats(origin.get("rpy") if origin is not None else None, "0 0 0")
            com = _floats(origin.get("xyz") if origin is not None else None, "0 0 0")
            i = node.find("inertia")
            mass_node = node.find("mass")
            if i is None or mass_node is None:
                raise ValueError(f"link {element.get('name')}: <inertial> without <mass> or <inertia>")
            ixx, iyy, izz = (float(i.get(k, "0")) for k in ("ixx", "iyy", "izz"))
            ixy, ixz, iyz = (float(i.get(k, "0")) for k in ("ixy", "ixz", "iyz"))
            inertia_origin = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
            R = rpy_to_rotation(rpy)
            inertial = Inertial(float(mass_node.get("value", "0")), com, R @ inertia_origin @ R.T)
        name = element.get("name")
        assert name is not None
        links[name] = Link(name, inertial)
    joints = []
    for element in root.findall("joint"):
        origin = element.find("origin")
        limit = element.find("limit")
        axis = element.find("axis")
        parent = element.find("parent")
        child = element.find("child")
        if parent is None or child is None:
            raise ValueError(f"joint {element.get('name')}: missing <parent> or <child>")
        joints.append(
            Joint(
                name=str(element.get("name")),
                type=str(element.get("type")),
                parent=str(parent.get("link")),
                child=str(child.get("link")),
                origin_xyz=_floats(origin.get("xyz") if origin is not None else None, "0 0 0"),
                origin_rpy=_floats(origin.get("rpy") if origin is not None else None, "0 0 0"),
                axis=_floats(axis.get("xyz") if axis is not None else None, "1 0 0"),
                lower=float(limit.get("lower", "0")) if limit is not None else 0.0,
                upper=float(limit.get("upper", "0")) if limit is not None else 0.0,
                effort=float(limit.get("effort", "0")) if limit is not None else 0.0,
                velocity=float(limit.get("velocity", "0")) if limit is not None else 0.0,
            )
        )
    children = {j.child for j in joints}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise ValueError(f"{path}: expected one root link, found {roots}")
    return RobotDescription(str(root.get("name")), roots[0], links, tuple(joints))
