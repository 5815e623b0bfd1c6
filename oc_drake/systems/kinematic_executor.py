"""`KinematicExecutor`: the plan played back without dynamics, for inspecting plans in the closed loop."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, EventStatus, LeafSystem, State

from oc_drake.plan import Plan
from oc_drake.spatial import quat_conjugate, quat_multiply, quat_to_rotation
from oc_drake.state import BodyPoses, ObjectStates, RobotSnapshot, RobotState
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S


def displaced(pose: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """``pose`` moved by the rigid displacement that takes ``before`` to ``after`` (all 7: position, quaternion).

    ``pose`` equal to ``before`` gives ``after`` exactly; no displacement keeps ``pose`` bit for bit.
    """
    if np.array_equal(before, after):
        return pose.copy()
    if np.array_equal(pose, before):
        return after.copy()
    R_before, R_after = quat_to_rotation(before[3:]), quat_to_rotation(after[3:])
    R_delta = R_after @ R_before.T
    position = after[:3] + R_delta @ (pose[:3] - before[:3])
    quaternion = quat_multiply(quat_multiply(after[3:], quat_conjugate(before[3:])), pose[3:])
    return np.concatenate([position, quaternion / np.linalg.norm(quaternion)])


@dataclass(frozen=True)
class KinematicState:
    """The executor's abstract state: where the robot and the objects are."""

    robot: RobotSnapshot
    objects: ObjectStates


class KinematicExecutor(LeafSystem):
    """Puts the robot exactly where the plan says at every tick; the plan's objects where it predicts them.

    .. pydrake_system::

        name: KinematicExecutor
        input_ports:
        - plan
        output_ports:
        - robot
        - objects

    Every 20 ms the robot jumps to the plan's frame for the tick (zero velocities) and each
    object moves by the displacement the plan predicts for it between the previous frame and
    this one (an object moves with the hands while the plan has them in contact, and stays put
    otherwise). Displacements, not poses: an object moved from outside (`set_object_pose`, a
    disturbance) stays where it was put and is carried from there, so the monitor sees it
    leave the plan. No physics: a closed loop with this executor tests CF-Gen, the sampler,
    the monitor and the logs, never the contact. Both outputs are state outputs (no direct
    feedthrough).

    Args:
        robot: the initial robot state.
        objects: the initial object states.
    """

    def __init__(self, *, robot: RobotState, objects: ObjectStates) -> None:
        super().__init__()
        from oc_drake.observation import body_poses_from_state

        initial = KinematicState(RobotSnapshot(robot, body_poses_from_state(robot)), objects)
        self.plan_input = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.robot_output = self.DeclareAbstractOutputPort(
            "robot",
            lambda: AbstractValue.Make(None),
            self._CalcRobot,
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )
        self.objects_output = self.DeclareAbstractOutputPort(
            "objects",
            lambda: AbstractValue.Make(None),
            self._CalcObjects,
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )

    def set_object_pose(self, context: Context, name: str, pose: np.ndarray) -> None:
        """Put object ``name`` at ``pose`` (7: position, quaternion) in ``context``, at rest (a disturbance)."""
        current = self._current(context)
        poses = current.objects.poses.copy()
        poses[current.objects.names.index(name)] = pose
        objects = ObjectStates(current.objects.names, poses, np.zeros_like(current.objects.velocities))
        context.get_mutable_abstract_state(int(self._state)).set_value(KinematicState(current.robot, objects))

    def _current(self, context: Context) -> KinematicState:
        return context.get_abstract_state(int(self._state)).get_value()

    def _CalcRobot(self, context: Context, output: AbstractValue) -> None:
        output.set_value(self._current(context).robot)

    def _CalcObjects(self, context: Context, output: AbstractValue) -> None:
        output.set_value(self._current(context).objects)

    @timed_callback
    def _Update(self, context: Context, state: State) -> EventStatus:
        plan = expect(self.plan_input.Eval(context), Plan, "plan")
        ref = plan.reference
        k = min(max(plan.frame(control_tick(context.get_time())), 0), ref.num_frames - 1)
        robot = RobotState.standing(ref.joint_positions[k], ref.pelvis_position[k], ref.pelvis_quaternion[k])
        bodies = BodyPoses(ref.body_positions[k].copy(), ref.body_rotations[k].copy())
        objects = self._current(context).objects
        poses = objects.poses.copy()
        if k > 0:
            for i, name in enumerate(ref.object_names):
                j = objects.names.index(name)
                poses[j] = displaced(poses[j], ref.object_poses[k - 1, i], ref.object_poses[k, i])
        new = KinematicState(RobotSnapshot(robot, bodies), ObjectStates(objects.names, poses, np.zeros_like(objects.velocities)))
        state.get_mutable_abstract_state(int(self._state)).set_value(new)
        return EventStatus.Succeeded()
