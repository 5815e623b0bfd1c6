"""Build a Drake `MultibodyPlant` + `SceneGraph` from a `SceneSpec`.

The G1 is parsed from the example-robot-data URDF by Drake's own parser, after its
collision meshes are removed (Drake 1.51 cannot hull STL); collision comes from the
primitives in `g1.COLLISION_PRIMITIVES` instead. Visual meshes are replaced by the
simplified OBJ files of `oc_drake.models.meshes` (Meshcat draws no STL), or dropped.
One PD-controlled `JointActuator` per joint, in canonical order, with effort limit,
reflected inertia and gains from `g1`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydrake.common.eigen_geometry import Quaternion
from pydrake.geometry import (
    AddContactMaterial,
    Box,
    Capsule,
    CollisionFilterDeclaration,
    GeometrySet,
    ProximityProperties,
    SceneGraph,
    Shape,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import (
    Body,
    JointActuator,
    ModelInstanceIndex,
    PdControllerGains,
    SpatialInertia,
)
from pydrake.systems.framework import Context, DiagramBuilder

from oc_drake.models import g1
from oc_drake.models.objects import object_primitives
from oc_drake.models.scene import ObjectSpec, Pose, SceneSpec
from oc_drake.state import RobotState
from oc_drake.timing import PHYSICS_TIME_STEP_S

FloatArray = NDArray[np.float64]

POINT_CONTACT_STIFFNESS = 2e5
"""N/m for every collision geometry (Drake's default was far too soft for the G1, see g1_facts.md)."""
HUNT_CROSSLEY_DISSIPATION = 5.0
"""s/m for every collision geometry."""
FLOOR_SIZE = 40.0
FLOOR_THICKNESS = 1.0

_DEFAULT_COLORS = {
    "box": (0.8, 0.55, 0.3, 1.0), "suitcase": (0.2, 0.3, 0.7, 1.0), "ball": (0.95, 0.95, 0.95, 1.0),
    "table": (0.55, 0.4, 0.25, 1.0), "shelf": (0.5, 0.5, 0.55, 1.0), "basket": (0.6, 0.45, 0.2, 1.0),
    "wall": (0.75, 0.75, 0.72, 1.0),
}  # fmt: skip


@dataclass
class DrakeScene:
    """What `build_drake_scene` made.

    Attributes:
        builder: the `DiagramBuilder` holding plant and scene graph (add systems, then ``Build()``).
        plant: the finalized discrete `MultibodyPlant` (time step 0.005 s).
        scene_graph: its `SceneGraph`.
        robot: the G1's model instance.
        actuators: the 29 joint actuators in canonical order.
        bodies: the G1's bodies by link name.
        objects: movable objects' bodies by object name.
        spec: the scene it was built from.
    """

    builder: DiagramBuilder
    plant: MultibodyPlant
    scene_graph: SceneGraph
    robot: ModelInstanceIndex
    actuators: list[JointActuator]
    bodies: dict[str, Body]
    objects: dict[str, Body]
    spec: SceneSpec

    def set_initial_state(self, plant_context: Context) -> None:
        """Put the robot and every movable object at the spec's initial state (at rest)."""
        set_scene_initial_state(self, plant_context)


def g1_urdf_for_drake(*, visual: bool) -> str:
    """The G1 URDF text with collision elements removed and visuals pointing at OBJ meshes (or removed)."""
    tree = ET.parse(g1.g1_urdf_path())
    mesh_map = None
    if visual:
        from oc_drake.models.meshes import visual_mesh_map

        mesh_map = visual_mesh_map()
    for link in tree.getroot().findall("link"):
        for collision in link.findall("collision"):
            link.remove(collision)
        for vis in link.findall("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh_map is None or mesh is None:
                link.remove(vis)
                continue
            stl_name = str(mesh.get("filename")).rsplit("/", 1)[-1]
            mesh.set("filename", mesh_map[stl_name].as_uri())
    return ET.tostring(tree.getroot(), encoding="unicode")


def _proximity(mu: float) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(HUNT_CROSSLEY_DISSIPATION, POINT_CONTACT_STIFFNESS, CoulombFriction(mu, mu), props)
    return props


def _shape_pose(kind: str, size: tuple[float, ...], position, axis) -> tuple[Shape, RigidTransform]:
    if kind == "sphere":
        return Sphere(size[0]), RigidTransform(np.asarray(position, dtype=float))
    if kind == "capsule":
        R = RotationMatrix.MakeFromOneVector(np.asarray(axis, dtype=float), 2)
        return Capsule(size[0], size[1]), RigidTransform(R, np.asarray(position, dtype=float))
    if kind == "box":
        return Box(*size), RigidTransform(np.asarray(position, dtype=float))
    raise KeyError(kind)


def _pose_transform(pose: Pose) -> RigidTransform:
    return RigidTransform(Quaternion(np.array(pose.quaternion)), np.array(pose.position))


def _add_robot(plant: MultibodyPlant, *, visual: bool, foot_friction: float, show_collision: bool):
    parser = Parser(plant)
    parser.package_map().Add("example-robot-data", str(g1.example_robot_data_share()))
    (robot,) = parser.AddModelsFromString(g1_urdf_for_drake(visual=visual), "urdf")
    plant.RenameModelInstance(robot, "g1")
    for prim in g1.COLLISION_PRIMITIVES:
        body = plant.GetBodyByName(prim.body, robot)
        shape, X_BG = _shape_pose(prim.kind, prim.size, prim.position, prim.axis)
        mu = foot_friction if "sole" in prim.name else 0.8
        plant.RegisterCollisionGeometry(body, X_BG, shape, prim.name, _proximity(mu))
        if show_collision:
            plant.RegisterVisualGeometry(body, X_BG, shape, prim.name + "_visual", np.array([0.3, 0.6, 0.9, 0.4]))
    actuators = []
    for name in g1.JOINT_NAMES:
        group = g1.ACTUATOR_OF_JOINT[name]
        actuator = plant.AddJointActuator(name.removesuffix("_joint"), plant.GetJointByName(name, robot), group.effort_limit)
        actuator.set_default_rotor_inertia(group.armature)
        actuator.set_default_gear_ratio(1.0)
        actuator.set_controller_gains(PdControllerGains(p=group.kp, d=group.kd))
        actuators.append(actuator)
    # Robot parts never collide with each other.
    geometries = [g for b in plant.GetBodyIndices(robot) for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    return robot, actuators, geometries


CORNER_SPHERE_RADIUS_M = 1e-3
"""Radius of the spheres in the corners of a movable box or suitcase, m (`corner_sphere_centres`)."""


def corner_sphere_centres(size: tuple[float, ...]) -> FloatArray:
    """(8, 3) centres, in the object frame, of the spheres that give a movable box its corners in point contact.

    Under Drake's point contact a box-box pair (a box on the floor or on a table) yields one
    contact point, the deepest, so a resting box rocks from corner to corner and creeps: measured
    alone on the floor for 16 s, a 6 kg suitcase at friction 0.2 turned 0.54 rad about z (0.034
    rad/s, enough for the failure monitor to replan every push-suitcase plan before the robot got
    there) and a box at 0.8 turned 0.026 rad. A sphere of `CORNER_SPHERE_RADIUS_M` inside each
    corner, touching its three faces, gives every face resting on a support four contact points
    and the creep vanishes (below 1e-4 rad in the same test). MuJoCo's box collisions give
    several contact points themselves, so this brings the two engines closer.
    """
    r = CORNER_SPHERE_RADIUS_M
    half = np.asarray(size[:3], dtype=float) / 2.0 - r
    signs = np.array([[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)])
    return np.asarray(signs * half, dtype=float)


def _register_object(plant: MultibodyPlant, body: Body, obj: ObjectSpec, X_BO: RigidTransform) -> None:
    color = np.array(obj.color or _DEFAULT_COLORS[obj.kind])
    for i, prim in enumerate(object_primitives(obj.kind, obj.size)):
        shape, X_OG = _shape_pose(prim.kind, prim.size, prim.position, None)
        X_BG = X_BO @ X_OG
        plant.RegisterCollisionGeometry(body, X_BG, shape, f"{obj.name}_{i}", _proximity(obj.mu))
        plant.RegisterVisualGeometry(body, X_BG, shape, f"{obj.name}_{i}_visual", color)
    if obj.movable and obj.kind in ("box", "suitcase"):
        for j, centre in enumerate(corner_sphere_centres(obj.size)):
            X_BG = X_BO @ RigidTransform(centre)
            plant.RegisterCollisionGeometry(
                body, X_BG, Sphere(CORNER_SPHERE_RADIUS_M), f"{obj.name}_corner_{j}", _proximity(obj.mu)
            )


def object_spatial_inertia(obj: ObjectSpec) -> SpatialInertia:
    """Uniform-density inertia of a movable object about its centre."""
    if obj.kind == "ball":
        return SpatialInertia.SolidSphereWithMass(obj.mass, obj.size[0])
    return SpatialInertia.SolidBoxWithMass(obj.mass, *obj.size)


def build_drake_scene(
    spec: SceneSpec,
    *,
    builder: DiagramBuilder | None = None,
    time_step: float = PHYSICS_TIME_STEP_S,
    visual: bool = True,
    show_collision: bool = False,
) -> DrakeScene:
    """Add the scene's plant and scene graph to ``builder`` (a new one when ``None``).

    Args:
        spec: the scene.
        builder: where to add the plant; a new `DiagramBuilder` when ``None``.
        time_step: the discrete plant's step, s.
        visual: draw the G1's meshes (converted to OBJ on first use); ``False`` for no robot visuals.
        show_collision: also draw the robot's collision primitives.
    """
    builder = builder or DiagramBuilder()
    config = MultibodyPlantConfig(time_step=time_step, contact_model="point", discrete_contact_approximation="lagged")
    plant, scene_graph = AddMultibodyPlant(config, builder)
    robot, actuators, robot_geometries = _add_robot(
        plant, visual=visual, foot_friction=spec.floor.friction, show_collision=show_collision
    )
    # The floor is a large, thick box whose top is z = 0 (a HalfSpace would do, but Drake warns
    # at every context creation that half spaces take no part in deformable contact).
    plant.RegisterCollisionGeometry(
        plant.world_body(),
        RigidTransform([0.0, 0.0, -FLOOR_THICKNESS / 2]),
        Box(FLOOR_SIZE, FLOOR_SIZE, FLOOR_THICKNESS),
        "floor",
        _proximity(spec.floor.friction),
    )
    plant.RegisterVisualGeometry(
        plant.world_body(),
        RigidTransform([0, 0, -0.01]),
        Box(FLOOR_SIZE, FLOOR_SIZE, 0.02),
        "floor_visual",
        np.array([0.85, 0.85, 0.8, 1.0]),
    )
    objects: dict[str, Body] = {}
    for obj in spec.objects:
        if obj.movable:
            instance = plant.AddModelInstance(obj.name)
            body = plant.AddRigidBody(obj.name, instance, object_spatial_inertia(obj))
            _register_object(plant, body, obj, RigidTransform())
            objects[obj.name] = body
        else:
            _register_object(plant, plant.world_body(), obj, _pose_transform(obj.pose))
    plant.Finalize()
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(robot_geometries)))
    for obj in spec.objects:
        if obj.movable:
            plant.SetDefaultFloatingBaseBodyPose(objects[obj.name], _pose_transform(obj.pose))
    bodies = {plant.get_body(b).name(): plant.get_body(b) for b in plant.GetBodyIndices(robot)}
    scene = DrakeScene(builder, plant, scene_graph, robot, actuators, bodies, objects, spec)
    _set_default_robot_pose(scene)
    return scene


def _set_default_robot_pose(scene: DrakeScene) -> None:
    plant = scene.plant
    pose = scene.spec.robot.base_pose()
    plant.SetDefaultFloatingBaseBodyPose(scene.bodies[g1.BASE_BODY], _pose_transform(pose))
    q = scene.spec.robot.joint_vector()
    for name, value in zip(g1.JOINT_NAMES, q, strict=True):
        plant.GetJointByName(name, scene.robot).set_default_angle(float(value))


def set_scene_initial_state(scene: DrakeScene, plant_context: Context) -> None:
    """Reset robot and objects in ``plant_context`` to the spec's initial state, at rest."""
    from oc_drake.adapters import DrakeRobotAdapter

    spec = scene.spec
    pose = spec.robot.base_pose()
    adapter = DrakeRobotAdapter(scene.plant, scene.robot)
    adapter.set_state(
        plant_context,
        RobotState.standing(spec.robot.joint_vector(), np.array(pose.position), np.array(pose.quaternion)),
    )
    for obj in spec.movable_objects:
        body = scene.objects[obj.name]
        scene.plant.SetFloatingBaseBodyPoseInWorldFrame(plant_context, body, _pose_transform(obj.pose))
        scene.plant.SetFreeBodySpatialVelocity(plant_context, body, _zero_velocity())


def _zero_velocity() -> SpatialVelocity:
    return SpatialVelocity(np.zeros(3), np.zeros(3))
