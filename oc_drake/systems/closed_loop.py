"""The closed-loop diagram: CF-Gen, the contact-flow sampler, an executor, the failure monitor, the log.

Three builders, one per executor in the CF-Track slot: `build_kinematic_loop` (the plan played
back, no physics), `build_assisted_loop` (the physical plant, joint PD on the plan plus a
bounded pelvis wrench) and `build_policy_loop` (the plant driven by the CF-Track policy from a
policy file, ONNX; with ``assist_scale`` > 0 also the assisted executor's pelvis wrench, scaled:
`PelvisAssist`). Every system runs at 50 Hz (the physics-rate servos at 200 Hz) from state
outputs, so no loop is algebraic.

A task is a `Task` (objects, stages, CF-Gen's `TaskPlanner`) or a `LocomotionTask` (the robot
alone: `oc_drake.planning.walk.LocomotionPlanner`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import cast

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.multibody.plant import ExternallyAppliedSpatialForceMultiplexer
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort
from pydrake.systems.primitives import Multiplexer

from oc_drake.assist import AssistGains
from oc_drake.models.drake_builder import DrakeScene, build_drake_scene
from oc_drake.models.scene import SceneSpec
from oc_drake.monitor import MonitorConfig, headless_objects
from oc_drake.planning.goals import CfGenConfig, object_states_from_scene, robot_state_from_scene
from oc_drake.planning.locomotion import StepLimits
from oc_drake.planning.task_planner import TaskPlanner
from oc_drake.planning.walk import LOCOMOTION_STEP_LIMITS, LocomotionPlanner
from oc_drake.policy.onnx_policy import OnnxPolicy
from oc_drake.reference import MotionLimits
from oc_drake.replanning import PHASE_CHECK_DEVIATION
from oc_drake.systems.assisted_executor import AssistedExecutor
from oc_drake.systems.cf_gen import CfGenSystem
from oc_drake.systems.contact_flow_sampler import ContactFlowSampler
from oc_drake.systems.failure_monitor import FailureMonitorSystem
from oc_drake.systems.kinematic_executor import KinematicExecutor
from oc_drake.systems.mcap_logger import McapLogger
from oc_drake.systems.object_states import ObjectStatesSystem
from oc_drake.systems.pelvis_assist import PelvisAssist
from oc_drake.systems.policy_executor import PolicyExecutor
from oc_drake.systems.robot_state import RobotStateSystem
from oc_drake.systems.rolling_resistance import RollingResistance
from oc_drake.tasks.locomotion import LocomotionTask
from oc_drake.tasks.task import Task

AnyTask = Task | LocomotionTask
"""What the loops run: a task with objects, or one for the robot alone."""


@dataclass
class ClosedLoop:
    """The built diagram and handles to its systems."""

    diagram: Diagram
    planner: TaskPlanner | LocomotionPlanner
    cf_gen: CfGenSystem
    sampler: ContactFlowSampler
    monitor: FailureMonitorSystem
    executor: KinematicExecutor | PolicyExecutor | AssistedExecutor
    logger: McapLogger | None
    scene: DrakeScene | None = None
    """The plant and scene graph (physical loops only)."""
    visualizer: MeshcatVisualizer | None = None
    assist: PelvisAssist | None = None
    """The scaled pelvis assist beside the policy executor (``assist_scale`` > 0 only)."""


def build_kinematic_loop(
    scene: SceneSpec,
    task: AnyTask,
    *,
    log_path: Path | None = None,
    config: CfGenConfig | None = None,
    monitor: MonitorConfig | None = None,
    replanning: bool = True,
) -> ClosedLoop:
    """The closed loop with the kinematic executor; every wire logged to ``log_path`` when given.

    ``replanning`` ``False`` switches CF-Gen's online replanning off (`oc_drake.replanning.Replanner`), as in every loop.
    """
    builder = DiagramBuilder()
    ex = builder.AddSystem(KinematicExecutor(robot=robot_state_from_scene(scene), objects=object_states_from_scene(scene)))
    ex.set_name("kinematic_executor")
    planner, cf, sampler, mon = _add_planning(
        builder, scene, task, config, monitor, PHASE_CHECK_DEVIATION, ex.robot_output, ex.objects_output, replanning
    )
    builder.Connect(cf.plan_output, ex.plan_input)
    logger = None
    if log_path is not None:
        logger = _add_logger(builder, log_path, ex.robot_output, ex.objects_output, cf, sampler, mon, None)
    diagram = builder.Build()
    diagram.set_name("oc_drake_kinematic_loop")
    return ClosedLoop(diagram, planner, cf, sampler, mon, ex, logger)


def _add_planning(  # type: ignore[no-untyped-def]
    builder: DiagramBuilder,
    scene: SceneSpec,
    task: AnyTask,
    config,
    monitor,
    phase_check: float,
    robot_port,
    objects_port,
    replanning: bool = True,
) -> tuple[TaskPlanner | LocomotionPlanner, CfGenSystem, ContactFlowSampler, FailureMonitorSystem]:
    """CF-Gen, the sampler and the monitor, wired to each other and to the robot and object ports."""
    planner: TaskPlanner | LocomotionPlanner
    planner = LocomotionPlanner(scene, task, config) if isinstance(task, LocomotionTask) else TaskPlanner(scene, task, config)
    # CfGenSystem calls only what oc_drake.replanning.StagePlanner lists, which both planners offer.
    cf = builder.AddSystem(
        CfGenSystem(planner=cast(TaskPlanner, planner), phase_check_deviation=phase_check, replanning=replanning)
    )
    cf.set_name("cf_gen")
    sampler = builder.AddSystem(ContactFlowSampler())
    sampler.set_name("contact_flow_sampler")
    base = monitor if monitor is not None else MonitorConfig()
    headless = tuple(dict.fromkeys((*base.headless, *headless_objects(scene))))
    mon = builder.AddSystem(FailureMonitorSystem(config=replace(base, headless=headless)))
    mon.set_name("failure_monitor")
    builder.Connect(robot_port, cf.robot_input)
    builder.Connect(objects_port, cf.objects_input)
    builder.Connect(robot_port, sampler.robot_input)
    builder.Connect(objects_port, mon.objects_input)
    builder.Connect(cf.plan_output, sampler.plan_input)
    builder.Connect(cf.plan_output, mon.plan_input)
    builder.Connect(mon.replan_request_output, cf.replan_request_input)
    return planner, cf, sampler, mon


def _add_logger(builder: DiagramBuilder, path: Path, robot_port, objects_port, cf, sampler, mon, action_port) -> McapLogger:  # type: ignore[no-untyped-def]
    """An `McapLogger` on every wire of the loop (``action_port`` may be ``None``)."""
    logger = builder.AddSystem(McapLogger(path=path))
    logger.set_name("mcap_logger")
    mux = builder.AddSystem(Multiplexer([1, 1]))
    builder.Connect(mon.deviation_output, mux.get_input_port(0))
    builder.Connect(mon.replan_request_output, mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), logger.GetInputPort("deviation"))
    builder.Connect(robot_port, logger.GetInputPort("robot"))
    builder.Connect(objects_port, logger.GetInputPort("objects"))
    builder.Connect(cf.status_output, logger.GetInputPort("status"))
    builder.Connect(sampler.contact_flow_output, logger.GetInputPort("contact_flow"))
    if action_port is not None:
        builder.Connect(action_port, logger.GetInputPort("action"))
    return logger


def build_policy_loop(
    scene: SceneSpec,
    task: AnyTask,
    *,
    checkpoint: Path | OnnxPolicy,
    log_path: Path | None = None,
    config: CfGenConfig | None = None,
    meshcat: Meshcat | None = None,
    monitor: MonitorConfig | None = None,
    assist_scale: float = 0.0,
    gains: AssistGains | None = None,
    replanning: bool = True,
) -> ClosedLoop:
    """The plant (robot and objects, PD actuators, 0.005 s) driven by the CF-Track policy in the closed loop.

    ``checkpoint`` is a policy file (``.onnx``, `oc_drake.policy.model.export_onnx`, absolute or
    residual actions) or one loaded by `oc_drake.systems.policy_executor.load_executor_policy`; a
    file that is not a policy the executor runs raises `InvalidPolicyError`. The executor reads
    CF-Gen's plan (a residual policy's reference). ``monitor`` defaults to `PHYSICAL_MONITOR`.

    ``assist_scale`` in [0, 1]: above 0 a `PelvisAssist` adds the assisted executor's pelvis
    wrench (``gains``) times it, on the plant's applied-spatial-force input, and the loop's
    ``assist`` reports its impulse; at 0 nothing is added.

    Raises:
        ValueError: ``assist_scale`` outside [0, 1].
    """
    if not (np.isfinite(assist_scale) and 0.0 <= assist_scale <= 1.0):
        raise ValueError(f"assist_scale: must lie in [0, 1], got {assist_scale!r}")
    return _build_physical_loop(
        scene,
        task,
        "policy",
        checkpoint=checkpoint,
        log_path=log_path,
        config=config,
        meshcat=meshcat,
        monitor=monitor,
        assist_scale=assist_scale,
        gains=gains,
        replanning=replanning,
    )


ASSISTED_LIMITS = MotionLimits(pelvis_acceleration=0.75, pelvis_jerk=4.0, object_velocity=0.25)
"""CF-Gen's motion limits in the assisted loop: a held object moves at 0.25 m/s at most (0.6 kinematically).

Faster lifts outrun the arms' PD (docs/closed_loop.md).
"""


PHYSICAL_MONITOR = MonitorConfig(threshold=0.25)
"""The failure monitor of the physical loops: 25 cm (m-equivalent, yaw at 0.25 m/rad) where the kinematic loop uses 15.

In physics the robot lags its plan and carries a box tilted in its hands, and a replan from the
held state loosens the grip: the threshold must pass that lag, while a box dropped from the hands
(it falls about 50 cm) still trips it at once. docs/closed_loop.md has the runs.
"""
PHYSICAL_PHASE_CHECK_DEVIATION = 0.15
"""The phase-boundary check of the physical loops (`CfGenSystem`), m, where the kinematic loop uses 5 cm:
at 5 cm the held box's lag in physics replanned healthy carries right after the lift."""


def build_assisted_loop(
    scene: SceneSpec,
    task: AnyTask,
    *,
    log_path: Path | None = None,
    config: CfGenConfig | None = None,
    gains: AssistGains | None = None,
    meshcat: Meshcat | None = None,
    monitor: MonitorConfig | None = None,
    replanning: bool = True,
) -> ClosedLoop:
    """The plant driven by the assisted executor: joint PD on the plan plus a bounded pelvis wrench.

    ``config`` defaults to CF-Gen's defaults with `ASSISTED_LIMITS` (and for a locomotion task the
    quasi-static walk's `LOCOMOTION_STEP_LIMITS`, as the policy loop walks), ``monitor`` to `PHYSICAL_MONITOR`.
    """
    if config is None:
        steps = LOCOMOTION_STEP_LIMITS if isinstance(task, LocomotionTask) else StepLimits()
        config = CfGenConfig(limits=ASSISTED_LIMITS, step_limits=steps)
    return _build_physical_loop(
        scene,
        task,
        "assisted",
        gains=gains,
        log_path=log_path,
        config=config,
        meshcat=meshcat,
        monitor=monitor,
        replanning=replanning,
    )


def _connect_forces(builder: DiagramBuilder, drake: DrakeScene, wrench: OutputPort | None) -> None:
    """The plant's applied forces: the executor's pelvis wrench (if any) and the floor's rolling resistance on every ball."""
    plant = drake.plant
    balls = {
        o.name: (drake.objects[o.name], float(o.size[0]), float(o.mass)) for o in drake.spec.movable_objects if o.kind == "ball"
    }
    # The box-shaped bodies a ball may rest on: movable boxes and suitcases, and the tables.
    boxes = {
        o.name: (drake.objects[o.name], np.asarray(o.half_extents))
        for o in drake.spec.movable_objects
        if o.kind in ("box", "suitcase")
    }
    tables = [
        (np.asarray(o.pose.position), np.asarray(o.pose.rotation), np.asarray(o.half_extents))
        for o in drake.spec.objects
        if o.kind == "table"
    ]
    sources = [] if wrench is None else [wrench]
    if balls:
        rolling = builder.AddSystem(RollingResistance(plant=plant, balls=balls, boxes=boxes, fixed_boxes=tables))
        rolling.set_name("rolling_resistance")
        builder.Connect(plant.get_body_poses_output_port(), rolling.body_poses_input)
        builder.Connect(plant.get_body_spatial_velocities_output_port(), rolling.body_velocities_input)
        sources.append(rolling.forces_output)
    if len(sources) == 1:
        builder.Connect(sources[0], plant.get_applied_spatial_force_input_port())
    elif len(sources) == 2:
        mux = builder.AddSystem(ExternallyAppliedSpatialForceMultiplexer(2))
        mux.set_name("applied_forces")
        for i, source in enumerate(sources):
            builder.Connect(source, mux.get_input_port(i))
        builder.Connect(mux.get_output_port(0), plant.get_applied_spatial_force_input_port())


def _build_physical_loop(  # type: ignore[no-untyped-def]
    scene: SceneSpec,
    task: AnyTask,
    kind: str,
    *,
    log_path: Path | None,
    config: CfGenConfig | None,
    meshcat: Meshcat | None,
    checkpoint: Path | OnnxPolicy | None = None,
    gains: AssistGains | None = None,
    monitor: MonitorConfig | None = None,
    assist_scale: float = 0.0,
    replanning: bool = True,
) -> ClosedLoop:
    """The plant, its state readers, the planning half and an executor of ``kind`` (``policy`` or ``assisted``)."""
    drake = build_drake_scene(scene, visual=meshcat is not None)
    builder, plant = drake.builder, drake.plant
    robot = builder.AddSystem(RobotStateSystem(plant=plant, robot=drake.robot))
    robot.set_name("robot_state")
    objects = builder.AddSystem(ObjectStatesSystem(plant=plant, bodies=drake.objects))
    objects.set_name("object_states")
    builder.Connect(plant.get_state_output_port(), robot.plant_state_input)
    builder.Connect(plant.get_body_poses_output_port(), robot.body_poses_input)
    builder.Connect(plant.get_body_poses_output_port(), objects.body_poses_input)
    builder.Connect(plant.get_body_spatial_velocities_output_port(), objects.body_velocities_input)
    planner, cf, sampler, mon = _add_planning(
        builder,
        scene,
        task,
        config,
        monitor if monitor is not None else PHYSICAL_MONITOR,
        PHYSICAL_PHASE_CHECK_DEVIATION,
        robot.robot_output,
        objects.objects_output,
        replanning,
    )
    ex: PolicyExecutor | AssistedExecutor
    assist: PelvisAssist | None = None
    if kind == "policy":
        assert checkpoint is not None
        half = {o.name: np.array(o.half_extents) for o in scene.movable_objects}
        active = None if isinstance(task, LocomotionTask) else task.stages[0].object
        ex = builder.AddSystem(
            PolicyExecutor(
                checkpoint=checkpoint,
                half_extents=half,
                active_object=active,
                masses={o.name: o.mass for o in scene.movable_objects},
                frictions={o.name: o.mu for o in scene.movable_objects},
                support_friction=scene.floor.friction,
            )
        )
        ex.set_name("cf_track_policy")
        builder.Connect(robot.robot_output, ex.robot_input)
        builder.Connect(objects.objects_output, ex.objects_input)
        builder.Connect(cf.plan_output, ex.plan_input)
        action = ex.action_output
        if assist_scale > 0.0:
            assist = builder.AddSystem(PelvisAssist(plant=plant, robot=drake.robot, scale=assist_scale, gains=gains))
            assist.set_name("pelvis_assist")
            builder.Connect(cf.plan_output, assist.plan_input)
            builder.Connect(plant.get_state_output_port(), assist.plant_state_input)
            builder.Connect(plant.get_body_poses_output_port(), assist.body_poses_input)
            _connect_forces(builder, drake, assist.pelvis_wrench_output)
        else:
            _connect_forces(builder, drake, None)
    else:
        ex = builder.AddSystem(
            AssistedExecutor(
                plant=plant,
                robot=drake.robot,
                masses={o.name: o.mass for o in scene.movable_objects},
                frictions={o.name: o.mu for o in scene.movable_objects},
                half_extents={o.name: o.half_extents for o in scene.movable_objects},
                support_friction=scene.floor.friction,
                initial_positions=scene.robot.joint_vector(),
                gains=gains,
            )
        )
        ex.set_name("assisted_executor")
        builder.Connect(cf.plan_output, ex.plan_input)
        builder.Connect(objects.objects_output, ex.objects_input)
        builder.Connect(plant.get_state_output_port(), ex.plant_state_input)
        builder.Connect(plant.get_body_poses_output_port(), ex.body_poses_input)
        _connect_forces(builder, drake, ex.pelvis_wrench_output)
        action = ex.joint_targets_output
    builder.Connect(ex.desired_state_output, plant.get_desired_state_input_port(drake.robot))
    logger = None
    if log_path is not None:
        logger = _add_logger(builder, log_path, robot.robot_output, objects.objects_output, cf, sampler, mon, action)
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(builder, drake.scene_graph, meshcat, MeshcatVisualizerParams())
    diagram = builder.Build()
    diagram.set_name(f"oc_drake_{kind}_loop")
    return ClosedLoop(diagram, planner, cf, sampler, mon, ex, logger, drake, visualizer, assist)
