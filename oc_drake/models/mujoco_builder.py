"""Build a MuJoCo model from a `SceneSpec`, from the same URDF and primitives as Drake.

The G1's tree is read by `oc_drake.models.urdf` (every URDF link becomes a MuJoCo body,
fixed links included, so bodies match Drake's one for one) and written into an `MjSpec`:
a free joint on the pelvis, hinges with the URDF limits and the actuator table's
armature, position actuators with the same gains and effort limits, and the collision
primitives of `g1.COLLISION_PRIMITIVES`. Robot geometry never collides with itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from oc_drake.models import g1
from oc_drake.models.objects import object_primitives
from oc_drake.models.scene import SceneSpec
from oc_drake.models.urdf import RobotDescription
from oc_drake.rolling import TORSIONAL_FRICTION_M, mujoco_rolling_friction
from oc_drake.spatial import rotation_to_quat, rpy_to_rotation
from oc_drake.timing import PHYSICS_TIME_STEP_S

BASE_JOINT = "floating_base"
_ROBOT_CONTYPE, _ROBOT_CONAFFINITY = 2, 1  # robot-robot pairs: (2 & 1) | (2 & 1) == 0, no contact
_WORLD_CONTYPE, _WORLD_CONAFFINITY = 1, 3  # collides with the robot and with each other


@dataclass
class MujocoScene:
    """What `build_mujoco_model` made.

    Attributes:
        spec: the `MjSpec` (edit and recompile for randomization).
        model: the compiled `MjModel`.
        scene: the scene it was built from.
        actuator_order: actuator index of each canonical joint (the identity: actuators are added in canonical order).
    """

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    scene: SceneSpec
    actuator_order: np.ndarray

    def make_data(self) -> mujoco.MjData:
        """A new `MjData` at the scene's initial state (after ``mj_forward``), ctrl at the initial joints."""
        data = mujoco.MjData(self.model)
        set_mujoco_initial_state(self, data)
        return data


def _add_geom(body: mujoco.MjsBody, kind: str, size, position, axis, name: str, friction: float, robot: bool, rgba=None):
    geom = body.add_geom()
    geom.name = name
    pos = np.asarray(position, dtype=float)
    if kind == "sphere":
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.size = [size[0], 0, 0]
        geom.pos = pos
    elif kind == "capsule":
        geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        half = np.asarray(axis, dtype=float) * size[1] / 2
        geom.fromto = np.concatenate([pos - half, pos + half])
        geom.size = [size[0], 0, 0]
    elif kind == "box":
        geom.type = mujoco.mjtGeom.mjGEOM_BOX
        geom.size = np.asarray(size, dtype=float) / 2
        geom.pos = pos
    else:
        raise KeyError(kind)
    geom.friction = [friction, 0.005, 0.0001]
    geom.condim = 3
    geom.contype, geom.conaffinity = (_ROBOT_CONTYPE, _ROBOT_CONAFFINITY) if robot else (_WORLD_CONTYPE, _WORLD_CONAFFINITY)
    if rgba is not None:
        geom.rgba = rgba
    return geom


def _set_inertial(body: mujoco.MjsBody, mass: float, com: np.ndarray, inertia: np.ndarray) -> None:
    body.mass = mass
    body.ipos = com
    body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    body.explicitinertial = True


def _add_robot(spec: mujoco.MjSpec, description: RobotDescription, foot_friction: float) -> None:
    prims_by_body: dict[str, list[g1.CollisionPrimitive]] = {}
    for prim in g1.COLLISION_PRIMITIVES:
        prims_by_body.setdefault(prim.body, []).append(prim)

    def fill(body: mujoco.MjsBody, link_name: str) -> None:
        link = description.links[link_name]
        if link.inertial is not None and link.inertial.mass > 0:
            _set_inertial(body, link.inertial.mass, link.inertial.com, link.inertial.inertia)
        for prim in prims_by_body.get(link_name, []):
            mu = foot_friction if "sole" in prim.name else 0.8
            _add_geom(body, prim.kind, prim.size, prim.position, prim.axis, prim.name, mu, robot=True)
        for joint in description.children(link_name):
            child = body.add_body()
            child.name = joint.child
            child.pos = joint.origin_xyz
            child.quat = rotation_to_quat(rpy_to_rotation(joint.origin_rpy))
            if joint.type == "revolute":
                hinge = child.add_joint()
                hinge.name = joint.name
                hinge.type = mujoco.mjtJoint.mjJNT_HINGE
                hinge.axis = joint.axis
                hinge.range = [joint.lower, joint.upper]
                hinge.limited = mujoco.mjtLimited.mjLIMITED_TRUE
                hinge.armature = g1.ACTUATOR_OF_JOINT[joint.name].armature
            elif joint.type != "fixed":
                raise ValueError(f"unsupported joint type {joint.type!r} ({joint.name})")
            fill(child, joint.child)

    pelvis = spec.worldbody.add_body()
    pelvis.name = description.root
    free = pelvis.add_freejoint()
    free.name = BASE_JOINT
    fill(pelvis, description.root)
    for name in g1.JOINT_NAMES:
        group = g1.ACTUATOR_OF_JOINT[name]
        act = spec.add_actuator()
        act.name = name.removesuffix("_joint")
        act.target = name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=group.kp, kv=group.kd)
        act.forcerange = [-group.effort_limit, group.effort_limit]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def build_mujoco_model(spec_scene: SceneSpec, *, time_step: float = PHYSICS_TIME_STEP_S) -> MujocoScene:
    """Compile the scene into an `MjModel` (and keep its `MjSpec`)."""
    spec = mujoco.MjSpec()
    spec.modelname = spec_scene.name
    spec.compiler.degree = False  # joint ranges in rad, as in the URDF
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = time_step
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    floor = spec.worldbody.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [10.0, 10.0, 0.05]
    floor.friction = [spec_scene.floor.friction, 0.005, 0.0001]
    floor.contype, floor.conaffinity = _WORLD_CONTYPE, _WORLD_CONAFFINITY
    _add_robot(spec, g1.g1_description(), spec_scene.floor.friction)
    for obj in spec_scene.objects:
        rgba = list(obj.color) if obj.color else None
        if obj.movable:
            body = spec.worldbody.add_body()
            body.name = obj.name
            body.pos = obj.pose.position
            body.quat = obj.pose.quaternion
            free = body.add_freejoint()
            free.name = obj.name
            _set_inertial(body, obj.mass, np.zeros(3), _uniform_inertia(obj.kind, obj.size, obj.mass))
            parent, offset, R = body, np.zeros(3), np.eye(3)
        else:
            parent, offset, R = spec.worldbody, np.array(obj.pose.position), obj.pose.rotation
        for i, prim in enumerate(object_primitives(obj.kind, obj.size)):
            geom = _add_geom(
                parent,
                prim.kind,
                prim.size,
                offset + R @ np.array(prim.position),
                None,
                f"{obj.name}_{i}",
                obj.mu,
                robot=False,
                rgba=rgba,
            )
            geom.quat = rotation_to_quat(R)
            if obj.movable and obj.kind == "ball":
                # Rolling resistance, as Drake's loop models it (`oc_drake.rolling`).
                geom.condim = 6
                geom.friction = [obj.mu, TORSIONAL_FRICTION_M, mujoco_rolling_friction(obj.size[0])]
    model = spec.compile()
    return MujocoScene(spec, model, spec_scene, np.arange(g1.NUM_JOINTS))


def _uniform_inertia(kind: str, size: tuple[float, ...], mass: float) -> np.ndarray:
    if kind == "ball":
        return np.eye(3) * 0.4 * mass * size[0] ** 2
    x, y, z = size
    return np.diag([mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12])


def set_mujoco_initial_state(scene: MujocoScene, data: mujoco.MjData) -> None:
    """Reset ``data`` to the scene's initial state, at rest, ctrl at the initial joints; runs ``mj_forward``."""
    from oc_drake.adapters import MujocoRobotAdapter
    from oc_drake.state import RobotState

    mujoco.mj_resetData(scene.model, data)
    pose = scene.scene.robot.base_pose()
    q0 = scene.scene.robot.joint_vector()
    MujocoRobotAdapter(scene.model).set_state(data, RobotState.standing(q0, np.array(pose.position), np.array(pose.quaternion)))
    for obj in scene.scene.movable_objects:
        jid = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_JOINT, obj.name)
        adr = scene.model.jnt_qposadr[jid]
        data.qpos[adr : adr + 3] = obj.pose.position
        data.qpos[adr + 3 : adr + 7] = obj.pose.quaternion
    data.ctrl[scene.actuator_order] = q0
    mujoco.mj_forward(scene.model, data)
