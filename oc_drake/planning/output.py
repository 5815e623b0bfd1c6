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
    replay_from_arrays(
        scene,
        reference.time,
        reference.pelvis_position,
        reference.pelvis_quaternion,
        reference.joint_positions,
        reference.object_names,
        reference.object_poses,
        path,
        fps=fps,
    )


def replay_from_arrays(
    scene: SceneSpec,
    time: NDArray[np.float64],
    pelvis_position: NDArray[np.float64],
    pelvis_quaternion: NDArray[np.float64],
    joint_positions: NDArray[np.float64],
    object_names: tuple[str, ...] | list[str],
    object_poses: NDArray[np.float64],
    path: Path,
    *,
    fps: float = 25.0,
) -> None:
    """A Meshcat recording of robot and object states over ``time`` (T,): a plan, or a logged run.

    Args:
        scene: the scene (geometry of robot, objects and props).
        time: (T,) s.
        pelvis_position: (T, 3) m.
        pelvis_quaternion: (T, 4) (w, x, y, z).
        joint_positions: (T, 29) rad, canonical order.
        object_names: the M objects of ``object_poses``.
        object_poses: (T, M, 7).
        path: the HTML file to write.
        fps: frames per second (capped so the recording holds at most `MAX_REPLAY_FRAMES`).
    """
    duration = float(time[-1] - time[0]) if len(time) > 1 else 0.0
    fps = min(fps, MAX_REPLAY_FRAMES / max(duration, 1e-9))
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
    centre = pelvis_position.mean(axis=0)
    meshcat.SetCameraPose(centre + np.array([2.5, -3.0, 1.8]), centre + np.array([0.0, 0.0, -0.3]))
    visualizer.StartRecording(set_transforms_while_recording=False)
    dt = float(np.median(np.diff(time))) if len(time) > 1 else 1.0
    step = max(1, int(round(1.0 / (fps * dt))))
    for k in [*range(0, len(time), step), len(time) - 1]:
        adapter.set_state(plant_context, RobotState.standing(joint_positions[k], pelvis_position[k], pelvis_quaternion[k]))
        for i, name in enumerate(object_names):
            if name in built.objects:
                pose = object_poses[k, i]
                X = RigidTransform(Quaternion(pose[3:] / np.linalg.norm(pose[3:])), pose[:3])
                built.plant.SetFloatingBaseBodyPoseInWorldFrame(plant_context, built.objects[name], X)
        context.SetTime(float(time[k] - time[0]))
        diagram.ForcedPublish(context)
    visualizer.StopRecording()
    visualizer.PublishRecording()
    path.write_text(meshcat.StaticHtml())
