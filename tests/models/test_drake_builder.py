"""The Drake scene builder: the corner spheres that keep a resting box from creeping."""

from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import Simulator

from oc_drake.models import drake_builder
from oc_drake.models.drake_builder import CORNER_SPHERE_RADIUS_M, build_drake_scene, corner_sphere_centres
from oc_drake.models.scene import scene_from_dict
from oc_drake.spatial import twist_angle

SUITCASE = {"name": "suitcase", "kind": "suitcase", "size": [0.3, 0.45, 0.65], "mass": 6.0, "friction": 0.2,
            "pose": {"position": [0.0, 0.0, 0.325]}}  # fmt: skip


def test_corner_spheres_touch_the_three_faces_of_each_corner() -> None:
    size = (0.3, 0.45, 0.65)
    centres = corner_sphere_centres(size)
    assert centres.shape == (8, 3)
    # Every sphere's outer side is on the box's faces: |centre| + r = half the size on every axis.
    assert np.allclose(np.abs(centres) + CORNER_SPHERE_RADIUS_M, np.array(size) / 2)
    assert len({tuple(np.sign(c)) for c in centres}) == 8


def _yaw_drift(duration: float) -> float:
    """How far (rad, about z) a suitcase alone on the floor turns in ``duration`` s of Drake physics."""
    scene = build_drake_scene(scene_from_dict({"robot": {"position": [-5.0, 0.0]}, "objects": [SUITCASE]}), visual=False)
    diagram = scene.builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = scene.plant.GetMyMutableContextFromRoot(context)
    scene.set_initial_state(plant_context)
    body = scene.objects["suitcase"]
    start = scene.plant.EvalBodyPoseInWorld(plant_context, body).rotation().ToQuaternion().wxyz()
    simulator.AdvanceTo(duration)
    end = scene.plant.EvalBodyPoseInWorld(plant_context, body).rotation().ToQuaternion().wxyz()
    turn = float(twist_angle(end)) - float(twist_angle(start))
    return abs((turn + np.pi) % (2 * np.pi) - np.pi)


def test_a_suitcase_resting_alone_keeps_its_yaw_and_creeps_without_its_corner_spheres(monkeypatch) -> None:
    # With the corners: below 1e-3 rad in 10 s. Without them (one contact point per box-box pair
    # under point contact) the same suitcase turned about 0.03 rad/s (docs/closed_loop.md).
    assert _yaw_drift(10.0) < 1e-3
    monkeypatch.setattr(drake_builder, "corner_sphere_centres", lambda size: np.zeros((0, 3)))
    assert _yaw_drift(10.0) > 1e-2
