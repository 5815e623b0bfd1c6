"""`PaperReward`: the paper's reward table (`train.rewards`) fed from the env's `StepData`.

What each input of `train.rewards.RewardInputs` is, from a step of N worlds:

- the anchor is the torso (`g1.TRACKED_BODIES[0]`), the tracked bodies all five (torso, rubber
  hands, ankle-roll links), the hands the two rubber hands: their world poses now
  (`StepData.bodies`) against the reference's at the new tick (`StepData.reference_frame`,
  `StepData.reference_body_quaternions`);
- the object: the active object's pose against its reference pose at the tick; a world without
  an active object has the object and interaction terms set to 0 (there is nothing to track:
  the identity poses both sides would otherwise pay their full weight for nothing);
- the contacts: the measured flags of the last physics step against the reference's;
- the action rate: this action against the last (zeros after a reset);
- the elbow and wrist torques: the actuator forces of the last physics step;
- the joint limits: the joint positions against the URDF limits (soft limits inside `compute_rewards`);
- the foot slip: each ankle-roll link's velocity by finite differences over the policy step
  (its position now minus one policy step before, over 0.02 s), for the feet in contact.

Everything is numpy in and out (torch inside `train.rewards`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oc_drake.models import g1
from oc_drake.spatial import rotation_to_quat
from train.env.env import StepData
from train.rewards import Array, RewardBreakdown, RewardConfig, RewardInputs, compute_rewards

FloatArray = NDArray[np.float64]

HANDS = slice(1, 3)
"""The rubber hands in `g1.TRACKED_BODIES` (left, right)."""
FEET = slice(3, 5)
"""The ankle-roll links in `g1.TRACKED_BODIES` (left, right)."""
OBJECT_TERMS: tuple[str, ...] = ("object_position", "object_orientation", "interaction_position", "interaction_orientation")
"""The terms that need an active object (0 in a world without one)."""

if g1.TRACKED_BODIES[HANDS] != (g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY) or g1.TRACKED_BODIES[FEET] != (
    g1.LEFT_FOOT_BODY,
    g1.RIGHT_FOOT_BODY,
):  # pragma: no cover - a constants check
    raise RuntimeError("g1.TRACKED_BODIES: expected torso, left hand, right hand, left foot, right foot")


def reward_inputs(step: StepData) -> RewardInputs:
    """The `train.rewards.RewardInputs` of one env step (see the module docstring)."""
    n = len(step.action)
    ref_positions = step.reference_frame[:, :45].reshape(n, 5, 9)[:, :, :3]
    ref_quaternions = step.reference_body_quaternions
    positions = step.bodies.positions
    quaternions = rotation_to_quat(step.bodies.rotations)
    feet_velocity = (positions[:, FEET] - step.previous_body_positions[:, FEET]) / step.dt
    return RewardInputs(
        anchor_position=positions[:, 0],
        anchor_quaternion=quaternions[:, 0],
        body_positions=positions,
        body_quaternions=quaternions,
        hand_positions=positions[:, HANDS],
        hand_quaternions=quaternions[:, HANDS],
        object_position=step.object_pose[:, :3],
        object_quaternion=step.object_pose[:, 3:],
        contacts=step.contacts,
        actions=step.action,
        previous_actions=step.last_action,
        joint_torques=step.actuator_force,
        joint_positions=step.state.joint_positions,
        joint_lower=step.joint_limits[0],
        joint_upper=step.joint_limits[1],
        foot_velocities=feet_velocity,
        foot_contacts=step.contacts[:, 2:4],
        ref_anchor_position=ref_positions[:, 0],
        ref_anchor_quaternion=ref_quaternions[:, 0],
        ref_body_positions=ref_positions,
        ref_body_quaternions=ref_quaternions,
        ref_hand_positions=ref_positions[:, HANDS],
        ref_hand_quaternions=ref_quaternions[:, HANDS],
        ref_object_position=step.object_reference[:, :3],
        ref_object_quaternion=step.object_reference[:, 3:],
        ref_contacts=step.reference_frame[:, 45:49],
    )


class PaperReward:
    """The env's reward function: `train.rewards.compute_rewards` of `reward_inputs`, object terms masked.

    Returns a `train.rewards.RewardBreakdown` (numpy): the env takes its ``total`` and logs each
    weighted term. Its ``total`` is the sum of the (masked) weighted terms.

    Args:
        config: weights and widths (default: the paper's).
    """

    def __init__(self, config: RewardConfig | None = None) -> None:
        self.config = config or RewardConfig()

    def __call__(self, step: StepData) -> RewardBreakdown:
        """The breakdown of one step (N worlds)."""
        out = compute_rewards(self.config, reward_inputs(step))
        present = np.asarray(step.object_present, dtype=np.float64)
        terms: dict[str, Array] = {k: np.asarray(v, dtype=np.float64) for k, v in out.terms.items()}
        weighted: dict[str, Array] = {k: np.asarray(v, dtype=np.float64) for k, v in out.weighted.items()}
        for name in OBJECT_TERMS:
            terms[name] = terms[name] * present
            weighted[name] = weighted[name] * present
        total = np.sum(np.stack(list(weighted.values())), axis=0)
        return RewardBreakdown(total=total, terms=terms, weighted=weighted)
