"""The closed-loop diagram: CF-Gen, the contact-flow sampler, an executor, the failure monitor, the log.

Today one executor is built: `KinematicExecutor` (the plan played back, no physics). The
physical plant with the ``assisted`` and ``policy`` executors is the next step (issue 6).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Multiplexer

from oc_drake.models.scene import SceneSpec
from oc_drake.monitor import MonitorConfig
from oc_drake.planning.cfgen import CfGenConfig, object_states_from_scene, robot_state_from_scene
from oc_drake.systems.cf_gen import CfGenSystem
from oc_drake.systems.contact_flow_sampler import ContactFlowSampler
from oc_drake.systems.failure_monitor import FailureMonitorSystem
from oc_drake.systems.kinematic_executor import KinematicExecutor
from oc_drake.systems.mcap_logger import McapLogger
from oc_drake.tasks.stages import TaskPlanner
from oc_drake.tasks.task import Task


@dataclass
class ClosedLoop:
    """The built diagram and handles to its systems."""

    diagram: Diagram
    planner: TaskPlanner
    cf_gen: CfGenSystem
    sampler: ContactFlowSampler
    monitor: FailureMonitorSystem
    executor: KinematicExecutor
    logger: McapLogger | None


def build_kinematic_loop(
    scene: SceneSpec,
    task: Task,
    *,
    log_path: Path | None = None,
    config: CfGenConfig | None = None,
    monitor: MonitorConfig | None = None,
) -> ClosedLoop:
    """The closed loop with the kinematic executor; every wire logged to ``log_path`` when given."""
    builder = DiagramBuilder()
    planner = TaskPlanner(scene, task, config)
    cf = builder.AddSystem(CfGenSystem(planner=planner))
    cf.set_name("cf_gen")
    sampler = builder.AddSystem(ContactFlowSampler())
    sampler.set_name("contact_flow_sampler")
    mon = builder.AddSystem(FailureMonitorSystem(config=monitor))
    mon.set_name("failure_monitor")
    ex = builder.AddSystem(KinematicExecutor(robot=robot_state_from_scene(scene), objects=object_states_from_scene(scene)))
    ex.set_name("kinematic_executor")
    builder.Connect(ex.robot_output, cf.robot_input)
    builder.Connect(ex.objects_output, cf.objects_input)
    builder.Connect(ex.robot_output, sampler.robot_input)
    builder.Connect(ex.objects_output, mon.objects_input)
    builder.Connect(cf.plan_output, sampler.plan_input)
    builder.Connect(cf.plan_output, mon.plan_input)
    builder.Connect(cf.plan_output, ex.plan_input)
    builder.Connect(mon.replan_request_output, cf.replan_request_input)
    logger = None
    if log_path is not None:
        logger = builder.AddSystem(McapLogger(path=log_path))
        logger.set_name("mcap_logger")
        mux = builder.AddSystem(Multiplexer([1, 1]))
        builder.Connect(mon.deviation_output, mux.get_input_port(0))
        builder.Connect(mon.replan_request_output, mux.get_input_port(1))
        builder.Connect(mux.get_output_port(), logger.GetInputPort("deviation"))
        builder.Connect(ex.robot_output, logger.GetInputPort("robot"))
        builder.Connect(ex.objects_output, logger.GetInputPort("objects"))
        builder.Connect(cf.status_output, logger.GetInputPort("status"))
        builder.Connect(sampler.contact_flow_output, logger.GetInputPort("contact_flow"))
    diagram = builder.Build()
    diagram.set_name("oc_drake_kinematic_loop")
    return ClosedLoop(diagram, planner, cf, sampler, mon, ex, logger)
