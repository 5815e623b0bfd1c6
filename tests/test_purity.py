"""The pure cores import neither Drake, MuJoCo nor torch, so the training env can use them anywhere.

Each check imports in a fresh interpreter: in this one, some other test has long since loaded Drake.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

SIMULATORS = ("pydrake", "mujoco", "torch")
"""The packages a pure core must not load."""

PURE = (
    "oc_drake.actions",
    "oc_drake.assist",
    "oc_drake.contact_flow",
    "oc_drake.errors",
    "oc_drake.kinematics",
    "oc_drake.models.g1",
    "oc_drake.models.objects",
    "oc_drake.models.plausibility",
    "oc_drake.models.scene",
    "oc_drake.monitor",
    "oc_drake.observation",
    "oc_drake.plan",
    "oc_drake.notebook",
    "oc_drake.policy.metadata",
    "oc_drake.proto.run_log",
    "oc_drake.proto.wire",
    "oc_drake.planning.anchors",
    "oc_drake.planning.goals",
    "oc_drake.planning.landing",
    "oc_drake.planning.legs",
    "oc_drake.planning.locomotion",
    "oc_drake.planning.scenarios",
    "oc_drake.planning.supports",
    "oc_drake.planning.walk",
    "oc_drake.reference",
    "oc_drake.rolling",
    "oc_drake.replanning",
    "oc_drake.spatial",
    "oc_drake.standing",
    "oc_drake.state",
    "oc_drake.statics",
    "oc_drake.tasks.chains",
    "oc_drake.tasks.layouts",
    "oc_drake.tasks.locomotion",
    "oc_drake.tasks.plan_json",
    "oc_drake.tasks.stages",
    "oc_drake.tasks.task",
    "oc_drake.timing",
    "train.data",
    "train.motion",
    "train.references",
)
"""Every pure core module (an explicit list: a new pure module is added here by hand)."""


def _loaded_simulators(*modules: str) -> list[str]:
    """Which of `SIMULATORS` a fresh interpreter has loaded after importing ``modules``."""
    code = (
        "import json, sys\n"
        + "".join(f"import {m}\n" for m in modules)
        + f"print(json.dumps([m for m in {SIMULATORS!r} if m in sys.modules]))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(f"importing {', '.join(modules)} failed:\n{r.stderr}")
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("module", PURE)
def test_a_pure_core_imports_no_simulator(module):
    assert _loaded_simulators(module) == [], f"{module} loads a simulator or torch"


def test_the_cores_the_training_env_shares_with_the_diagram_load_neither_drake_nor_mujoco():
    loaded = _loaded_simulators(
        "oc_drake.tasks.stages",
        "oc_drake.tasks.chains",
        "oc_drake.planning.scenarios",
        "oc_drake.planning.supports",
        "oc_drake.planning.walk",
        "oc_drake.assist",
        "oc_drake.observation",
        "oc_drake.contact_flow",
        "oc_drake.monitor",
        "oc_drake.reference",
        "oc_drake.replanning",
        "oc_drake.actions",
    )
    assert "pydrake" not in loaded and "mujoco" not in loaded, loaded


def test_the_check_sees_a_module_that_loads_drake():
    # The keyframe IK needs Drake, and the task planner owns one: the check must report it.
    assert "pydrake" in _loaded_simulators("oc_drake.planning.ik")
    assert "pydrake" in _loaded_simulators("oc_drake.planning.task_planner")
