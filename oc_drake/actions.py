"""The policy's action mapping and its view of the active object, in numpy (one place for Drake and the training env).

An action is (..., 29) floats, one per canonical joint; it becomes PD position targets, rad:

- ``absolute`` (the paper's): ``q* = q_nominal + ACTION_SCALE * a``, the nominal pose being
  ``g1.NOMINAL_POSES[g1.DEFAULT_POSE]``;
- ``residual``: ``q* = q_ref + tau_ff / kp + scale * a``, around the reference frame's joint
  positions ``q_ref`` with the static feedforward ``tau_ff`` carried as a target offset, as the
  assisted executor carries it (`oc_drake.assist.AssistCommand.feedforward`, from
  `oc_drake.assist.AssistedController`; or `oc_drake.statics.static_torques` of the frame's pose
  for gravity and chosen contact forces). With ``a = 0`` it is the assisted executor's 50 Hz
  target (`oc_drake.assist.AssistCommand.joint_targets`).
- ``balanced``: ``residual`` with a balance prior in the feedforward: ``tau_ff`` plus
  `oc_drake.standing.balance_torques` of the robot's state against the reference (the stance
  ankles push the pelvis toward the reference's, the waist holds the torso's tilt). The G1's
  ankle gains are too soft to stand on PD alone; with the prior a zero action stands (docs/training.md).
  Its observation is the residual one; the caller adds the balance torques to the feedforward.

Both take a leading batch axis: (N, 29) in, (N, 29) out; (29,) works too.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.models import g1
from oc_drake.observation import ObjectPose, no_object
from oc_drake.state import ObjectStates

FloatArray = NDArray[np.float64]
ActionMode = Literal["absolute", "residual", "balanced"]
ACTION_MODES: tuple[str, ...] = get_args(ActionMode)
"""The action mappings `joint_targets` knows."""
REFERENCE_MODES: tuple[str, ...] = ("residual", "balanced")
"""The modes whose targets are offsets from the reference's joints (and whose observation carries them)."""


TARGET_LIMIT_MARGIN = 0.5
"""`joint_targets` clamps every target to its joint's range widened by this much on each side, rad."""
_LOWER, _UPPER = g1.joint_limits()


def uses_reference(mode: str) -> bool:
    """Whether ``mode``'s targets are offsets from the reference (``residual``, ``balanced``)."""
    return mode in REFERENCE_MODES


def _joints(name: str, value: ArrayLike) -> FloatArray:
    """``value`` as a float64 array of shape (..., 29); `ValueError` naming ``name`` otherwise."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != g1.NUM_JOINTS:
        raise ValueError(f"{name}: expected shape (..., {g1.NUM_JOINTS}), got {a.shape}")
    return a


def absolute_targets(action: ArrayLike) -> FloatArray:
    """(..., 29) PD targets, rad, of (..., 29) actions: the nominal pose plus ``g1.ACTION_SCALE`` times the action."""
    a = _joints("action", action)
    return np.asarray(g1.NOMINAL_POSES[g1.DEFAULT_POSE] + g1.ACTION_SCALE * a, dtype=np.float64)


def residual_targets(
    action: ArrayLike, reference_positions: ArrayLike, feedforward: ArrayLike, scale: ArrayLike = g1.ACTION_SCALE
) -> FloatArray:
    """(..., 29) PD targets, rad: the reference's joints, the feedforward as an offset, plus ``scale`` times the action.

    Args:
        action: (..., 29) the policy's action.
        reference_positions: (..., 29) the reference frame's joint positions, rad.
        feedforward: (..., 29) static joint torques the targets carry (``tau / kp``), N m.
        scale: rad per unit action: one float or (29,) (default `g1.ACTION_SCALE`).
    """
    a = _joints("action", action)
    q = _joints("reference_positions", reference_positions)
    tau = _joints("feedforward", feedforward)
    s = np.asarray(scale, dtype=np.float64)
    if s.ndim > 1 or (s.ndim == 1 and s.shape != (g1.NUM_JOINTS,)):
        raise ValueError(f"scale: expected a float or shape ({g1.NUM_JOINTS},), got {s.shape}")
    return np.asarray(q + tau / g1.KP + s * a, dtype=np.float64)


def joint_targets(
    action: ArrayLike,
    mode: str = "absolute",
    *,
    reference_positions: ArrayLike | None = None,
    feedforward: ArrayLike | None = None,
) -> FloatArray:
    """(..., 29) PD targets of (..., 29) actions in ``mode`` (`absolute_targets` or `residual_targets`).

    The targets are clamped to each joint's range widened by `TARGET_LIMIT_MARGIN`: within it a
    target beyond the range still presses the joint against its stop (a feedforward carried as an
    offset does that), beyond it a target only adds stiffness the actuator cannot have. Unclamped,
    the balance prior of a fallen robot (its pelvis a metre from the reference) asked for up to
    70 rad, and the Drake plant diverged until its desired-state input held NaN (walk-to seed 2001,
    cpu-loco-bal-spread iteration 2700, docs/training.md).

    Args:
        action: (..., 29) the policy's action.
        mode: ``absolute``, ``residual`` or ``balanced``.
        reference_positions: (..., 29) rad, for ``residual`` and ``balanced``.
        feedforward: (..., 29) N m, for ``residual``; for ``balanced`` with the balance torques
            added (`oc_drake.standing.balance_torques`).
    """
    if mode == "absolute":
        targets = absolute_targets(action)
    elif mode in REFERENCE_MODES:
        if reference_positions is None or feedforward is None:
            raise ValueError(f"mode {mode!r}: needs reference_positions and feedforward")
        targets = residual_targets(action, reference_positions, feedforward)
    else:
        raise ValueError(f"mode: expected one of {', '.join(ACTION_MODES)}, got {mode!r}")
    return np.clip(targets, _LOWER - TARGET_LIMIT_MARGIN, _UPPER + TARGET_LIMIT_MARGIN)


def active_object_pose(objects: ObjectStates, active: str | None, half_extents: Mapping[str, ArrayLike]) -> ObjectPose:
    """The observation's view of the active object: its pose and half extents, or `observation.no_object` when none.

    Args:
        objects: the scene's objects now.
        active: the object the observation carries; ``None``, or a name not among ``objects``: none.
        half_extents: object name -> (3,) bounding-box half extents, m.
    """
    if active is None or active not in objects.names:
        return no_object()
    if active not in half_extents:
        raise KeyError(f"half_extents: no entry for the active object {active!r} (known: {', '.join(half_extents)})")
    pose = objects.pose(active)
    return ObjectPose(pose[:3], pose[3:], np.asarray(half_extents[active], dtype=np.float64), np.array(1.0))
