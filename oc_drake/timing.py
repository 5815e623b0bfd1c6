"""The one timing definition read by the Drake diagram and the MuJoCo env alike."""

from __future__ import annotations

CONTROL_PERIOD_S: float = 0.02
"""Control tick (50 Hz): CF-Gen, the contact-flow sampler, the policy and the monitor."""

PHYSICS_TIME_STEP_S: float = 0.005
"""Physics step (200 Hz) of the discrete Drake plant and of MuJoCo."""

SUBSTEPS: int = round(CONTROL_PERIOD_S / PHYSICS_TIME_STEP_S)
"""Physics steps per control tick (4)."""

if abs(SUBSTEPS * PHYSICS_TIME_STEP_S - CONTROL_PERIOD_S) > 1e-12:  # pragma: no cover - a constants check
    raise RuntimeError("CONTROL_PERIOD_S must be a whole multiple of PHYSICS_TIME_STEP_S")
