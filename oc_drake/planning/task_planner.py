"""`TaskPlanner`: CF-Gen for a whole `Task`, the pure stage machine with a planner behind it.

`TaskPlanner` is a `oc_drake.tasks.stages.StageMachine` (the current stage, stage completion,
task success: pure, shared with the training env) that owns a `CfGen` (which needs Drake for
its keyframe IK) and plans stages: one stage from the current state (`plan_stage`), the
stand-up when the task is done (`stand_up`), every stage in turn (`plan_all`).
"""

from __future__ import annotations

import numpy as np

from oc_drake.models.scene import SceneSpec
from oc_drake.planning.cfgen import CfGen
from oc_drake.planning.goals import CfGenConfig
from oc_drake.reference import Reference, reference_from_arrays
from oc_drake.state import ObjectStates, RobotState
from oc_drake.tasks.stages import StageMachine, TaskPlan, stage_goal
from oc_drake.tasks.task import Task


class TaskPlanner(StageMachine):
    """CF-Gen for a whole `Task`: the current stage, its plan, and the whole task in one reference.

    Args:
        scene: the scene.
        task: the task.
        config: CF-Gen's switches.

    Attributes:
        cfgen: the planner for ``scene``.
    """

    def __init__(self, scene: SceneSpec, task: Task, config: CfGenConfig | None = None) -> None:
        super().__init__(scene, task)
        self.cfgen = CfGen(scene, config)

    def plan_stage(self, index: int, robot: RobotState, objects: ObjectStates, *, replan: bool = False) -> Reference:
        """The reference of stage ``index`` from the current state, its object poses for every task object."""
        goal = stage_goal(self.task.stages[index])
        planner = self.cfgen.replan if replan else self.cfgen.plan
        ref = planner(robot, objects, goal, stage=index)
        return self._expand(ref, objects)

    def stand_up(self, robot: RobotState, objects: ObjectStates) -> Reference:
        """The robot's stand-up from where it is (`CfGen.stand_up`), with every task object where it is."""
        return self._expand(self.cfgen.stand_up(robot, objects, self.object_names[0], stage=-1), objects)

    def _expand(self, ref: Reference, objects: ObjectStates) -> Reference:
        """``ref`` with poses for every task object: the active one as planned, the others where they are."""
        poses = np.repeat(np.stack([objects.pose(n) for n in self.object_names])[None], ref.num_frames, axis=0)
        for i, name in enumerate(ref.object_names):
            poses[:, self.object_names.index(name)] = ref.object_poses[:, i]
        return reference_from_arrays(
            pelvis_position=ref.pelvis_position,
            pelvis_quaternion=ref.pelvis_quaternion,
            joint_positions=ref.joint_positions,
            contacts=ref.contacts,
            object_poses=poses,
            object_names=self.object_names,
            phase=ref.phase,
            phase_names=ref.phase_names,
            stage=ref.stage,
        )

    def plan_all(self, robot: RobotState, objects: ObjectStates) -> TaskPlan:
        """Every stage planned in turn, each from where the previous one leaves robot and objects."""
        pieces: list[Reference] = []
        starts: list[int] = []
        frames = 0
        for index in range(len(self.task.stages)):
            ref = self.plan_stage(index, robot, objects)
            starts.append(max(0, frames - 1) if pieces else 0)
            pieces.append(ref)
            frames += ref.num_frames - (1 if len(pieces) > 1 else 0)
            last = ref.keyframe(ref.num_frames - 1)
            robot = RobotState.standing(last.joint_positions, last.pelvis_position, last.pelvis_quaternion)
            poses = objects.poses.copy()
            for i, name in enumerate(self.object_names):
                poses[objects.names.index(name)] = last.object_poses[i]
            objects = ObjectStates(objects.names, poses, objects.velocities)
        whole = pieces[0]
        for piece in pieces[1:]:
            whole = whole.concatenate(piece)
        return TaskPlan(whole, tuple(starts))


__all__ = ("TaskPlanner",)
