"""What `oc-drake plan` writes: ``plan.npz`` and a kinematic replay.

``plan.npz`` holds the dense reference and its contact flow; ``replay.html`` is a Meshcat
recording of the robot following the plan, objects where the plan predicts them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pydrake.common.eigen_geometry import Quaternion
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform

from oc_drake.adapters import DrakeRobotAdapter
from oc_drake.contact_flow import FlowTargets, sample_flow_vector
from oc_drake.models.drake_builder import build_drake_scene
from oc_drake.models.scene import SceneSpec
from oc_drake.reference import Reference
from oc_drake.state import RobotState


def flow_along(reference: Reference) -> NDArray[np.float64]:
    """(T, 539): the contact flow at every tick while the robot follows ``reference`` exactly."""
    ticks = np.arange(reference.num_frames)  # one reference, many ticks: the batched sampler's shared-targets case
    return sample_flow_vector(
        FlowTargets.from_reference(reference), ticks, reference.body_positions[:, 0], reference.body_rotations[:, 0]
    )


def write_plan_npz(path: Path, reference: Reference) -> None:
    """Write the reference's dense arrays, labels and contact flow (see docs/planning.md for the keys)."""
    np.savez_compressed(
        path,
        time=reference.time,
        pelvis_position=reference.pelvis_position,
        pelvis_quaternion=reference.pelvis_quaternion,
        joint_positions=reference.joint_positions,
        contacts=reference.contacts,
        object_poses=reference.object_poses,
        object_names=np.array(reference.object_names),
        phase=reference.phase,
        phase_names=np.array(reference.phase_names),
        stage=reference.stage,
        body_positions=reference.body_positions,
        body_rotations=reference.body_rotations,
        contact_flow=flow_along(reference),
    )


MAX_REPLAY_FRAMES = 1200
"""Frames of a replay at most (a long task is recorded at a lower rate to keep the file small)."""


def kinematic_replay(scene: SceneSpec, reference: Reference, path: Path, *, fps: float = 25.0) -> None:
    """Write a self-contained Meshcat recording of the robot following ``reference`` (no dynamics).

    Recorded at ``fps``, or slower so that the recording holds at most `MAX_REPLAY_FRAMES` frames.
    """
    fps = min(fps, MAX_REPLAY_FRAMES / max(reference.duration_s, 1e-9))
    built = build_drake_scene(scene, visual=True)
    meshcat = Meshcat()
    visualizer = MeshcatVisualizer.AddToBuilder(
        built.builder, built.scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration)
    )
    diagram = built.builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = built.plant.GetMyContextFromRoot(context)
    built.set_initial_state(plant_context)
    adapter = DrakeRobotAdapter(built.plant, built.robot)
    centre = reference.pelvis_position.mean(axis=0)
    meshcat.SetCameraPose(centre + np.array([2.5, -3.0, 1.8]), centre + np.array([0.0, 0.0, -0.3]))
    visualizer.StartRecording(set_transforms_while_recording=False)
    step = max(1, int(round(1.0 / (fps * reference.dt))))
    for k in list(range(0, reference.num_frames, step)) + [reference.num_frames - 1]:
        state = RobotState.standing(reference.joint_positions[k], reference.pelvis_position[k], reference.pelvis_quaternion[k])
        adapter.set_state(plant_context, state)
        for i, name in enumerate(reference.object_names):
            if name in built.objects:
                pose = reference.object_poses[k, i]
                X = RigidTransform(Quaternion(pose[3:] / np.linalg.norm(pose[3:])), pose[:3])
                built.plant.SetFloatingBaseBodyPoseInWorldFrame(plant_context, built.objects[name], X)
        context.SetTime(k * reference.dt)
        diagram.ForcedPublish(context)
    visualizer.StopRecording()
    visualizer.PublishRecording()
    path.write_text(meshcat.StaticHtml())
