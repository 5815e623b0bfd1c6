"""The pure cores import neither Drake, MuJoCo nor torch, so the training env can use them anywhere."""

from __future__ import annotations

import subprocess
import sys

PURE = [
    "oc_drake.spatial",
    "oc_drake.kinematics",
    "oc_drake.state",
    "oc_drake.standing",
    "oc_drake.models.scene",
    "oc_drake.models.g1",
    "oc_drake.timing",
    "oc_drake.errors",
]


def test_pure_cores_import_no_simulator():
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in PURE)
        + "bad = [m for m in ('pydrake', 'mujoco', 'torch') if m in sys.modules]\n"
        + "print(','.join(bad))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "", f"pure cores imported {r.stdout.strip()}"


def test_train_package_imports():
    import train  # noqa: F401
