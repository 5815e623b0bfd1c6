"""Shared fixtures: scenes and simulator builds, made once per test session."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("OC_DRAKE_CACHE", os.path.join(os.path.dirname(__file__), "..", ".venv", "oc_drake_cache"))


@pytest.fixture(scope="session")
def default_spec():
    from oc_drake.models.scene import default_scene

    return default_scene()


@pytest.fixture(scope="session")
def drake_scene(default_spec):
    from oc_drake.models.drake_builder import build_drake_scene

    scene = build_drake_scene(default_spec, visual=False)
    diagram = scene.builder.Build()
    context = diagram.CreateDefaultContext()
    return scene, diagram, context


@pytest.fixture(scope="session")
def mujoco_scene(default_spec):
    from oc_drake.models.mujoco_builder import build_mujoco_model

    return build_mujoco_model(default_spec)
