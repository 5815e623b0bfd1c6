"""The paper's CF-Track reward terms and terminations, as pure functions over a leading batch axis.

Every term of the paper's reward table (``tab:reward_terms``) is one function here; `RewardConfig`
holds each term's weight and kernel width (defaults: the paper's values), and `compute_rewards`
sums the weighted terms and returns every term for logging. `compute_terminations` gives the
episode ends (a fall, the object far from its reference) with thresholds in `TerminationConfig`.

Arrays: numpy arrays or torch tensors (on any device). The arithmetic is torch's: numpy inputs
are wrapped (zero copy, float64) and the results come back as numpy arrays; torch inputs give
torch results on their device (``docs/training.md`` says why torch rather than the array API).
Leading axis ``N``: the worlds (environments). Quaternions are (w, x, y, z), unit length;
positions m, angles rad, velocities m/s, torques N m; world z is up.

The rotation distance ``d_q(q0, q1)`` is `rotation_angle`: the angle of the rotation
``conj(q0) q1``, ``2 atan2(|v|, |w|)``, in [0, pi], the same for ``q`` and ``-q``; the same
value as `oc_drake.spatial.rotation_angle` (a test checks them against each other).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import TypeAlias

import numpy as np
import torch

from oc_drake.models import g1
from oc_drake.timing import CONTROL_PERIOD_S

Array: TypeAlias = np.ndarray | torch.Tensor
"""A numpy array or a torch tensor."""

ELBOW_WRIST_JOINTS: tuple[str, ...] = tuple(name for name in g1.JOINT_NAMES if "elbow" in name or "wrist" in name)
"""The joints of the elbow/wrist torque penalty: both elbows and the three wrist joints of each arm (8)."""


# ---------------------------------------------------------------- numpy / torch boundary


def _enter(*arrays: Array | Sequence[float] | float) -> tuple[list[torch.Tensor], bool]:
    """The inputs as tensors, and whether the caller gave numpy only (then results go back to numpy).

    Numpy inputs become float64 tensors (zero copy where the array already is float64). When some
    input is a tensor, the others move to its device, and to its dtype if it is a float tensor.
    """
    reference = next((a for a in arrays if isinstance(a, torch.Tensor)), None)
    if reference is None:
        return [torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64)) for a in arrays], True
    out = []
    for a in arrays:
        if isinstance(a, torch.Tensor):
            out.append(a)
        else:
            t = torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64)).to(reference.device)
            out.append(t.to(reference.dtype) if reference.is_floating_point() else t)
    return out, False


def _leave(t: torch.Tensor, to_numpy: bool) -> Array:
    """``t`` as a numpy array when the caller gave numpy, else as it is."""
    return t.detach().cpu().numpy() if to_numpy else t


def _floating(t: torch.Tensor) -> torch.Tensor:
    """``t`` as a float tensor (bool and integer inputs become float64)."""
    return t if t.is_floating_point() else t.to(torch.float64)


def _check_trailing(name: str, t: torch.Tensor, trailing: int) -> None:
    if t.ndim < 1 or t.shape[-1] != trailing:
        raise ValueError(f"{name}: expected shape (..., {trailing}), got {tuple(t.shape)}")


# ---------------------------------------------------------------- quaternions (torch)


def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product of (..., 4) quaternions (w, x, y, z); `oc_drake.spatial.quat_multiply` for tensors."""
    (ta, tb), to_numpy = _enter(a, b)
    return _leave(_quat_multiply(ta, tb), to_numpy)


def _quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


def _quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    return torch.cat((q[..., :1], -q[..., 1:]), dim=-1)


def quat_apply(q: Array, v: Array) -> Array:
    """(..., 3) vectors ``v`` rotated by (..., 4) unit quaternions ``q``: ``R(q) v``."""
    (tq, tv), to_numpy = _enter(q, v)
    return _leave(_quat_apply(tq, tv), to_numpy)


def _quat_apply(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * torch.linalg.cross(u.expand_as(v), v, dim=-1)
    return v + w * t + torch.linalg.cross(u.expand_as(t), t, dim=-1)


def yaw_quaternion_of(q: Array) -> Array:
    """(..., 4) the rotation about world z by the yaw of ``q`` (`oc_drake.spatial.yaw_of_quat`), (w, x, y, z)."""
    (tq,), to_numpy = _enter(q)
    return _leave(_yaw_quaternion_of(tq), to_numpy)


def _yaw_quaternion_of(q: torch.Tensor) -> torch.Tensor:
    w, x, y, z = q.unbind(-1)
    # atan2(R10, R00): the heading of the body x axis projected on the floor.
    yaw = torch.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)
    zero = torch.zeros_like(yaw)
    return torch.stack((torch.cos(yaw / 2), zero, zero, torch.sin(yaw / 2)), dim=-1)


def rotation_angle(q0: Array, q1: Array) -> Array:
    """(...,) the angle (rad, in [0, pi]) of the rotation between (..., 4) unit quaternions ``q0`` and ``q1``.

    ``2 atan2(|v|, |w|)`` of ``conj(q0) q1``: the semantics of `oc_drake.spatial.rotation_angle`,
    for tensors (accurate near 0, the same for ``q`` and ``-q``).
    """
    (t0, t1), to_numpy = _enter(q0, q1)
    return _leave(_rotation_angle(t0, t1), to_numpy)


def _rotation_angle(q0: torch.Tensor, q1: torch.Tensor) -> torch.Tensor:
    d = _quat_multiply(_quat_conjugate(q0), q1)
    return 2.0 * torch.atan2(torch.linalg.vector_norm(d[..., 1:], dim=-1), d[..., 0].abs())


# ---------------------------------------------------------------- the anchor frame


def relative_to_anchor(
    ref_anchor_position: Array,
    ref_anchor_quaternion: Array,
    ref_body_positions: Array,
    ref_body_quaternions: Array,
    anchor_position: Array,
    anchor_quaternion: Array,
) -> tuple[Array, Array]:
    """The reference's bodies carried onto the robot's anchor (the BeyondMimic / mjlab convention).

    The reference is moved as one rigid body so that its anchor (the torso) sits over the robot's
    anchor in x, y and heading, keeping the reference's own anchor height:

    - ``q_delta = yaw(q_a conj(q_a^ref))``, the heading part of the rotation from the reference
      anchor's orientation to the robot's (`yaw_quaternion_of`);
    - ``p_delta = (p_a.x, p_a.y, p_a^ref.z)``;
    - ``p_b,rel^ref = p_delta + R(q_delta) (p_b^ref - p_a^ref)``;
    - ``q_b,rel^ref = q_delta q_b^ref``.

    The heading is that of the relative rotation ``q_a conj(q_a^ref)`` (BeyondMimic's choice), not
    the difference of the two anchors' headings; the two agree when the anchors differ by a turn
    about z, and then moving the whole reference in x, y and yaw leaves the result unchanged.

    The robot's bodies stay in the world frame (``p_b,rel = p_b``, ``q_b,rel = q_b``): compared
    with these, a body's error is its error relative to the anchor, blind to the anchor's own
    drift in x, y and yaw (which the torso terms penalise) but not to its height.

    Args:
        ref_anchor_position: (N, 3) the reference anchor's world position, m.
        ref_anchor_quaternion: (N, 4) its world orientation.
        ref_body_positions: (N, B, 3) the reference bodies' world positions, m.
        ref_body_quaternions: (N, B, 4) their world orientations.
        anchor_position: (N, 3) the robot anchor's world position, m.
        anchor_quaternion: (N, 4) its world orientation.

    Returns:
        (N, B, 3) positions (m) and (N, B, 4) orientations of the carried reference bodies.
    """
    tensors, to_numpy = _enter(
        ref_anchor_position, ref_anchor_quaternion, ref_body_positions, ref_body_quaternions, anchor_position, anchor_quaternion
    )
    p_pos, q_rel = _relative_to_anchor(*tensors)
    return _leave(p_pos, to_numpy), _leave(q_rel, to_numpy)


def _relative_to_anchor(
    ref_anchor_position: torch.Tensor,
    ref_anchor_quaternion: torch.Tensor,
    ref_body_positions: torch.Tensor,
    ref_body_quaternions: torch.Tensor,
    anchor_position: torch.Tensor,
    anchor_quaternion: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    for name, t, n in (
        ("ref_anchor_position", ref_anchor_position, 3),
        ("ref_anchor_quaternion", ref_anchor_quaternion, 4),
        ("ref_body_positions", ref_body_positions, 3),
        ("ref_body_quaternions", ref_body_quaternions, 4),
        ("anchor_position", anchor_position, 3),
        ("anchor_quaternion", anchor_quaternion, 4),
    ):
        _check_trailing(name, t, n)
    q_delta = _yaw_quaternion_of(_quat_multiply(anchor_quaternion, _quat_conjugate(ref_anchor_quaternion)))
    p_delta = torch.cat((anchor_position[..., :2], ref_anchor_position[..., 2:]), dim=-1)
    offsets = ref_body_positions - ref_anchor_position[..., None, :]
    positions = p_delta[..., None, :] + _quat_apply(q_delta[..., None, :], offsets)
    quaternions = _quat_multiply(q_delta[..., None, :].expand_as(ref_body_quaternions), ref_body_quaternions)
    return positions, quaternions


# ---------------------------------------------------------------- tracking terms


def _position_kernel(p_ref: torch.Tensor, p: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-||p_ref - p||^2 / sigma^2) over the last axis."""
    return torch.exp(-torch.sum((p_ref - p) ** 2, dim=-1) / sigma**2)


def torso_position(ref_anchor_position: Array, anchor_position: Array, sigma: float = 0.3) -> Array:
    """``exp(-||p_a^ref - p_a||^2 / sigma^2)``: the torso anchor's world position.

    Args:
        ref_anchor_position: (N, 3) m.
        anchor_position: (N, 3) m.
        sigma: m.

    Returns:
        (N,) in (0, 1].
    """
    (ref, p), to_numpy = _enter(ref_anchor_position, anchor_position)
    _check_trailing("ref_anchor_position", ref, 3)
    _check_trailing("anchor_position", p, 3)
    return _leave(_position_kernel(ref, p, sigma), to_numpy)


def torso_orientation(ref_anchor_quaternion: Array, anchor_quaternion: Array, sigma: float = 0.4) -> Array:
    """``exp(-d_q(q_a^ref, q_a)^2 / sigma^2)``: the torso anchor's world orientation.

    Args:
        ref_anchor_quaternion: (N, 4).
        anchor_quaternion: (N, 4).
        sigma: rad.

    Returns:
        (N,) in (0, 1].
    """
    (ref, q), to_numpy = _enter(ref_anchor_quaternion, anchor_quaternion)
    _check_trailing("ref_anchor_quaternion", ref, 4)
    _check_trailing("anchor_quaternion", q, 4)
    return _leave(torch.exp(-(_rotation_angle(ref, q) ** 2) / sigma**2), to_numpy)


def mean_position_tracking(ref_positions: Array, positions: Array, sigma: float) -> Array:
    """``exp(-mean_b ||p_b^ref - p_b||^2 / sigma^2)`` over the bodies axis.

    Args:
        ref_positions: (N, B, 3) m.
        positions: (N, B, 3) m.
        sigma: m.

    Returns:
        (N,) in (0, 1].
    """
    (ref, p), to_numpy = _enter(ref_positions, positions)
    _check_trailing("ref_positions", ref, 3)
    _check_trailing("positions", p, 3)
    return _leave(torch.exp(-torch.mean(torch.sum((ref - p) ** 2, dim=-1), dim=-1) / sigma**2), to_numpy)


def mean_orientation_tracking(ref_quaternions: Array, quaternions: Array, sigma: float) -> Array:
    """``exp(-mean_b d_q(q_b^ref, q_b)^2 / sigma^2)`` over the bodies axis.

    Args:
        ref_quaternions: (N, B, 4).
        quaternions: (N, B, 4).
        sigma: rad.

    Returns:
        (N,) in (0, 1].
    """
    (ref, q), to_numpy = _enter(ref_quaternions, quaternions)
    _check_trailing("ref_quaternions", ref, 4)
    _check_trailing("quaternions", q, 4)
    return _leave(torch.exp(-torch.mean(_rotation_angle(ref, q) ** 2, dim=-1) / sigma**2), to_numpy)


def local_body_position(
    ref_anchor_position: Array,
    ref_anchor_quaternion: Array,
    ref_body_positions: Array,
    anchor_position: Array,
    anchor_quaternion: Array,
    body_positions: Array,
    sigma: float = 0.3,
) -> Array:
    """``exp(-mean_b ||p_b,rel^ref - p_b,rel||^2 / sigma^2)``, the bodies relative to the anchor.

    ``p_b,rel^ref`` is the reference body carried onto the robot's anchor (`relative_to_anchor`);
    ``p_b,rel = p_b``, the robot body's world position.

    Args:
        ref_anchor_position: (N, 3) m.
        ref_anchor_quaternion: (N, 4).
        ref_body_positions: (N, B, 3) m.
        anchor_position: (N, 3) m.
        anchor_quaternion: (N, 4).
        body_positions: (N, B, 3) m, world.
        sigma: m.

    Returns:
        (N,) in (0, 1].
    """
    (ref_ap, ref_aq, ref_bp, ap, aq, bp), to_numpy = _enter(
        ref_anchor_position, ref_anchor_quaternion, ref_body_positions, anchor_position, anchor_quaternion, body_positions
    )
    _check_trailing("body_positions", bp, 3)
    identity = torch.zeros(ref_bp.shape[:-1] + (4,), dtype=ref_bp.dtype, device=ref_bp.device)
    identity[..., 0] = 1.0
    rel, _ = _relative_to_anchor(ref_ap, ref_aq, ref_bp, identity, ap, aq)
    return _leave(torch.exp(-torch.mean(torch.sum((rel - bp) ** 2, dim=-1), dim=-1) / sigma**2), to_numpy)


def local_body_orientation(
    ref_anchor_quaternion: Array,
    ref_body_quaternions: Array,
    anchor_quaternion: Array,
    body_quaternions: Array,
    sigma: float = 0.4,
) -> Array:
    """``exp(-mean_b d_q(q_b,rel^ref, q_b,rel)^2 / sigma^2)``, the bodies relative to the anchor.

    ``q_b,rel^ref = yaw(q_a conj(q_a^ref)) q_b^ref`` (`relative_to_anchor`); ``q_b,rel = q_b``.

    Args:
        ref_anchor_quaternion: (N, 4).
        ref_body_quaternions: (N, B, 4).
        anchor_quaternion: (N, 4).
        body_quaternions: (N, B, 4), world.
        sigma: rad.

    Returns:
        (N,) in (0, 1].
    """
    (ref_aq, ref_bq, aq, bq), to_numpy = _enter(ref_anchor_quaternion, ref_body_quaternions, anchor_quaternion, body_quaternions)
    _check_trailing("ref_anchor_quaternion", ref_aq, 4)
    _check_trailing("ref_body_quaternions", ref_bq, 4)
    _check_trailing("anchor_quaternion", aq, 4)
    _check_trailing("body_quaternions", bq, 4)
    q_delta = _yaw_quaternion_of(_quat_multiply(aq, _quat_conjugate(ref_aq)))
    rel = _quat_multiply(q_delta[..., None, :].expand_as(ref_bq), ref_bq)
    return _leave(torch.exp(-torch.mean(_rotation_angle(rel, bq) ** 2, dim=-1) / sigma**2), to_numpy)


def wrist_position(ref_hand_positions: Array, hand_positions: Array, sigma: float = 0.3) -> Array:
    """``exp(-mean_w ||p_w^ref - p_w||^2 / sigma^2)`` over the rubber hands, world frame.

    Args:
        ref_hand_positions: (N, W, 3) m (W = 2: left, right rubber hand).
        hand_positions: (N, W, 3) m.
        sigma: m.

    Returns:
        (N,) in (0, 1].
    """
    return mean_position_tracking(ref_hand_positions, hand_positions, sigma)


def wrist_orientation(ref_hand_quaternions: Array, hand_quaternions: Array, sigma: float = 0.4) -> Array:
    """``exp(-mean_w d_q(q_w^ref, q_w)^2 / sigma^2)`` over the rubber hands, world frame.

    Args:
        ref_hand_quaternions: (N, W, 4).
        hand_quaternions: (N, W, 4).
        sigma: rad.

    Returns:
        (N,) in (0, 1].
    """
    return mean_orientation_tracking(ref_hand_quaternions, hand_quaternions, sigma)


def object_position(ref_object_position: Array, object_position: Array, sigma: float = 0.3) -> Array:
    """``exp(-||p_o^ref - p_o||^2 / sigma^2)``: the carried object's world position.

    Args:
        ref_object_position: (N, 3) m.
        object_position: (N, 3) m.
        sigma: m.

    Returns:
        (N,) in (0, 1].
    """
    (ref, p), to_numpy = _enter(ref_object_position, object_position)
    _check_trailing("ref_object_position", ref, 3)
    _check_trailing("object_position", p, 3)
    return _leave(_position_kernel(ref, p, sigma), to_numpy)


def object_orientation(ref_object_quaternion: Array, object_quaternion: Array, sigma: float = 0.3) -> Array:
    """``exp(-d_q(q_o^ref, q_o)^2 / sigma^2)``: the carried object's world orientation.

    Args:
        ref_object_quaternion: (N, 4).
        object_quaternion: (N, 4).
        sigma: rad.

    Returns:
        (N,) in (0, 1].
    """
    (ref, q), to_numpy = _enter(ref_object_quaternion, object_quaternion)
    _check_trailing("ref_object_quaternion", ref, 4)
    _check_trailing("object_quaternion", q, 4)
    return _leave(torch.exp(-(_rotation_angle(ref, q) ** 2) / sigma**2), to_numpy)


def interaction_position(
    ref_hand_positions: Array,
    ref_object_position: Array,
    hand_positions: Array,
    object_position: Array,
    sigma: float = 0.1,
) -> Array:
    """``mean_h exp(-||dp_h,o - dp_h,o^ref||^2 / sigma^2)`` with ``dp_h,o = p_o - p_h`` (world frame).

    The hand-to-object offset of each hand, compared with the reference's: it rewards holding
    the object where the plan holds it, wherever both have drifted to.

    Args:
        ref_hand_positions: (N, H, 3) m.
        ref_object_position: (N, 3) m.
        hand_positions: (N, H, 3) m.
        object_position: (N, 3) m.
        sigma: m.

    Returns:
        (N,) in (0, 1].
    """
    (ref_h, ref_o, h, o), to_numpy = _enter(ref_hand_positions, ref_object_position, hand_positions, object_position)
    for name, t in (("ref_hand_positions", ref_h), ("ref_object_position", ref_o), ("hand_positions", h)):
        _check_trailing(name, t, 3)
    _check_trailing("object_position", o, 3)
    d = o[..., None, :] - h
    d_ref = ref_o[..., None, :] - ref_h
    return _leave(torch.mean(_position_kernel(d, d_ref, sigma), dim=-1), to_numpy)


def interaction_orientation(
    ref_hand_quaternions: Array,
    ref_object_quaternion: Array,
    hand_quaternions: Array,
    object_quaternion: Array,
    sigma: float = 0.3,
) -> Array:
    """``mean_h exp(-(dd_h,o - dd_h,o^ref)^2 / sigma^2)`` with ``dd_h,o = d_q(q_h, q_o)``.

    The paper's form, literally: each hand's rotation angle to the object (a scalar), compared
    with the reference's. It sees how far the hand is turned from the object, not about which axis.

    Args:
        ref_hand_quaternions: (N, H, 4).
        ref_object_quaternion: (N, 4).
        hand_quaternions: (N, H, 4).
        object_quaternion: (N, 4).
        sigma: rad.

    Returns:
        (N,) in (0, 1].
    """
    (ref_h, ref_o, h, o), to_numpy = _enter(ref_hand_quaternions, ref_object_quaternion, hand_quaternions, object_quaternion)
    for name, t in (("ref_hand_quaternions", ref_h), ("ref_object_quaternion", ref_o), ("hand_quaternions", h)):
        _check_trailing(name, t, 4)
    _check_trailing("object_quaternion", o, 4)
    d = _rotation_angle(h, o[..., None, :].expand_as(h))
    d_ref = _rotation_angle(ref_h, ref_o[..., None, :].expand_as(ref_h))
    return _leave(torch.mean(torch.exp(-((d - d_ref) ** 2) / sigma**2), dim=-1), to_numpy)


def contact_matching(contacts: Array, ref_contacts: Array, sigma: float = 1.0) -> Array:
    """``exp(-MSE(c, c^ref) / sigma^2)``, the mean over the contact labels of ``(c - c^ref)^2``.

    Args:
        contacts: (N, C) the robot's contact labels (bool or 0/1; C = 4: left hand, right hand,
            left foot, right foot, as `oc_drake.models.g1.END_EFFECTOR_BODIES`).
        ref_contacts: (N, C) the reference's.
        sigma: unitless.

    Returns:
        (N,) in [exp(-1 / sigma^2), 1].
    """
    (c, c_ref), to_numpy = _enter(contacts, ref_contacts)
    mse = torch.mean((_floating(c) - _floating(c_ref)) ** 2, dim=-1)
    return _leave(torch.exp(-mse / sigma**2), to_numpy)


# ---------------------------------------------------------------- penalties (positive values; the weights are negative)


def action_rate(actions: Array, previous_actions: Array) -> Array:
    """``||a_t - a_{t-1}||^2``.

    Args:
        actions: (N, A) this tick's actions (policy units).
        previous_actions: (N, A) the last tick's.

    Returns:
        (N,) >= 0.
    """
    (a, a_prev), to_numpy = _enter(actions, previous_actions)
    return _leave(torch.sum((a - a_prev) ** 2, dim=-1), to_numpy)


def joint_torque_squared(joint_torques: Array, joint_indices: Sequence[int]) -> Array:
    """``sum_{j in J} tau_j^2`` over the given joints (the elbow/wrist torque penalty).

    Args:
        joint_torques: (N, 29) applied joint torques, N m, canonical order (`g1.JOINT_NAMES`).
        joint_indices: the joints J, canonical indices.

    Returns:
        (N,) N^2 m^2, >= 0.
    """
    (tau,), to_numpy = _enter(joint_torques)
    index = torch.as_tensor(list(joint_indices), dtype=torch.long, device=tau.device)
    return _leave(torch.sum(tau.index_select(-1, index) ** 2, dim=-1), to_numpy)


def soft_joint_limits(lower: Array, upper: Array, soft_factor: float) -> tuple[Array, Array]:
    """The soft limits: each range shrunk about its middle to ``soft_factor`` of its width.

    ``mid -+ soft_factor (upper - lower) / 2`` (mjlab's ``soft_joint_pos_limit_factor``).

    Args:
        lower: (J,) hard lower limits, rad.
        upper: (J,) hard upper limits, rad.
        soft_factor: in (0, 1].

    Returns:
        (J,) soft lower and (J,) soft upper limits, rad.
    """
    (lo, hi), to_numpy = _enter(lower, upper)
    mid, half = (lo + hi) / 2, soft_factor * (hi - lo) / 2
    return _leave(mid - half, to_numpy), _leave(mid + half, to_numpy)


def joint_limit(joint_positions: Array, soft_lower: Array, soft_upper: Array) -> Array:
    """``sum_j max(q_j^min - q_j, 0) + max(q_j - q_j^max, 0)`` against the soft limits.

    Args:
        joint_positions: (N, J) rad.
        soft_lower: (J,) or (N, J) soft lower limits, rad (`soft_joint_limits`).
        soft_upper: (J,) or (N, J) soft upper limits, rad.

    Returns:
        (N,) rad, >= 0.
    """
    (q, lo, hi), to_numpy = _enter(joint_positions, soft_lower, soft_upper)
    below = torch.clamp(lo - q, min=0.0)
    above = torch.clamp(q - hi, min=0.0)
    return _leave(torch.sum(below + above, dim=-1), to_numpy)


def foot_slip(foot_velocities: Array, foot_contacts: Array) -> Array:
    """``sum_f 1_contact ||v_f,xy||``: the horizontal speed of the feet in contact.

    Args:
        foot_velocities: (N, F, 3) world linear velocities of the ankle-roll links, m/s.
        foot_contacts: (N, F) bool (or 0/1), the foot touches the ground.

    Returns:
        (N,) m/s, >= 0.
    """
    (v, c), to_numpy = _enter(foot_velocities, foot_contacts)
    _check_trailing("foot_velocities", v, 3)
    speed = torch.linalg.vector_norm(v[..., :2], dim=-1)
    return _leave(torch.sum(_floating(c).to(speed.dtype) * speed, dim=-1), to_numpy)


# ---------------------------------------------------------------- the configuration and the sum


@dataclass(frozen=True)
class ExpTerm:
    """A tracking term ``weight * exp(-error^2 / sigma^2)``.

    Attributes:
        weight: the term's weight in the sum.
        sigma: the kernel width, in the error's unit (m for positions, rad for angles).
    """

    weight: float
    sigma: float


@dataclass(frozen=True)
class PenaltyTerm:
    """A penalty ``weight * value`` (the weight negative).

    Attributes:
        weight: the term's weight in the sum.
    """

    weight: float


TRACKING_TERMS: tuple[str, ...] = (
    "torso_position", "torso_orientation", "local_body_position", "local_body_orientation",
    "wrist_position", "wrist_orientation", "object_position", "object_orientation",
    "interaction_position", "interaction_orientation", "contact_matching",
)  # fmt: skip
"""The paper's tracking rewards (table part a), in table order."""
PENALTY_TERMS: tuple[str, ...] = ("action_rate", "elbow_wrist_torque", "joint_limit", "foot_slip")
"""The paper's regularization and safety penalties (table part b), in table order."""
TERMS: tuple[str, ...] = TRACKING_TERMS + PENALTY_TERMS
"""Every term, the keys of `RewardBreakdown.terms`."""


def _positive(where: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (value > 0 and math.isfinite(value)):
        raise ValueError(f"{where}: must be a positive finite number, got {value!r}")


def _finite(where: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where}: must be a finite number, got {value!r}")


@dataclass(frozen=True)
class RewardConfig:
    """Weights and kernel widths of the paper's reward table; the defaults are the paper's values.

    The interaction terms' width (the paper's sigma_h, left open there) is split in two because
    the two terms compare quantities in different units. Position: 0.1 m. A hand 0.1 m off
    its planned place on the object has lost the object (the boxes are 0.3 to 0.4 m wide, the
    balls 0.1 to 0.15 m in radius); the tracking terms' 0.3 m would still pay 0.9 for a
    hand 10 cm off the face it should hold, too little pull toward a real grip. Orientation:
    0.3 rad, the object orientation term's width (a hand turned 0.3 rad from its planned
    angle to the object is as wrong as an object turned 0.3 rad).

    Attributes:
        torso_position: the torso anchor's position (weight 0.2, sigma 0.3 m).
        torso_orientation: its orientation (0.2, 0.4 rad).
        local_body_position: the tracked bodies relative to the anchor (0.2, 0.3 m).
        local_body_orientation: their orientations relative to the anchor (0.2, 0.4 rad).
        wrist_position: the rubber hands' world positions (0.4, 0.3 m).
        wrist_orientation: their world orientations (0.4, 0.4 rad).
        object_position: the carried object's position (1.0, 0.3 m).
        object_orientation: its orientation (1.0, 0.3 rad).
        interaction_position: the hand-to-object offsets (0.4, sigma_h = 0.1 m, see above).
        interaction_orientation: the hand-to-object angles (0.4, sigma_h = 0.3 rad, see above).
        contact_matching: the contact labels (1.0, 1.0).
        action_rate: ``||a_t - a_{t-1}||^2`` (-0.1).
        elbow_wrist_torque: ``sum tau^2`` over `torque_joints` (-5e-3).
        joint_limit: the soft joint limit violation, rad (-10.0).
        foot_slip: the horizontal speed of the feet in contact, m/s (-0.1).
        torque_joints: the joints of the torque penalty (names of `g1.JOINT_NAMES`; default the
            elbows and wrists, `ELBOW_WRIST_JOINTS`).
        soft_limit_factor: the soft joint range as a fraction of the URDF range, about its middle
            (0.9, mjlab's and BeyondMimic's ``soft_joint_pos_limit_factor``).
        step_dt_s: the total is ``step_dt_s * sum_i weight_i * term_i``; the paper's weights are
            Isaac Lab reward-manager weights, which that manager multiplies by the control period
            (0.02 s). 1.0 gives the plain weighted sum.
    """

    torso_position: ExpTerm = ExpTerm(0.2, 0.3)
    torso_orientation: ExpTerm = ExpTerm(0.2, 0.4)
    local_body_position: ExpTerm = ExpTerm(0.2, 0.3)
    local_body_orientation: ExpTerm = ExpTerm(0.2, 0.4)
    wrist_position: ExpTerm = ExpTerm(0.4, 0.3)
    wrist_orientation: ExpTerm = ExpTerm(0.4, 0.4)
    object_position: ExpTerm = ExpTerm(1.0, 0.3)
    object_orientation: ExpTerm = ExpTerm(1.0, 0.3)
    interaction_position: ExpTerm = ExpTerm(0.4, 0.1)
    interaction_orientation: ExpTerm = ExpTerm(0.4, 0.3)
    contact_matching: ExpTerm = ExpTerm(1.0, 1.0)
    action_rate: PenaltyTerm = PenaltyTerm(-0.1)
    elbow_wrist_torque: PenaltyTerm = PenaltyTerm(-5.0e-3)
    joint_limit: PenaltyTerm = PenaltyTerm(-10.0)
    foot_slip: PenaltyTerm = PenaltyTerm(-0.1)
    torque_joints: tuple[str, ...] = ELBOW_WRIST_JOINTS
    soft_limit_factor: float = 0.9
    step_dt_s: float = CONTROL_PERIOD_S

    def __post_init__(self) -> None:
        for name in TRACKING_TERMS:
            term = getattr(self, name)
            _finite(f"RewardConfig.{name}.weight", term.weight)
            _positive(f"RewardConfig.{name}.sigma", term.sigma)
        for name in PENALTY_TERMS:
            _finite(f"RewardConfig.{name}.weight", getattr(self, name).weight)
        unknown = [j for j in self.torque_joints if j not in g1.JOINT_INDEX]
        if unknown:
            raise ValueError(f"RewardConfig.torque_joints: not joints of the G1: {unknown}")
        _positive("RewardConfig.soft_limit_factor", self.soft_limit_factor)
        if self.soft_limit_factor > 1.0:
            raise ValueError(f"RewardConfig.soft_limit_factor: must be in (0, 1], got {self.soft_limit_factor!r}")
        _positive("RewardConfig.step_dt_s", self.step_dt_s)

    @property
    def torque_joint_indices(self) -> tuple[int, ...]:
        """The canonical indices of `torque_joints`."""
        return tuple(g1.JOINT_INDEX[j] for j in self.torque_joints)

    def weight(self, term: str) -> float:
        """The weight of one of `TERMS`."""
        if term not in TERMS:
            raise KeyError(f"term: unknown reward term {term!r} (known: {', '.join(TERMS)})")
        return float(getattr(self, term).weight)


@dataclass(frozen=True)
class RewardInputs:
    """What the reward terms read at one control tick, for N worlds (numpy arrays or torch tensors).

    The anchor is the torso (`g1.TORSO_BODY`); the tracked bodies B are `g1.TRACKED_BODIES`
    (torso, rubber hands, ankle-roll links) or any set the reference carries; the hands H are
    the two rubber hands (left, right). All poses are world poses; ``ref_`` fields are the
    reference's at this tick.

    Attributes:
        anchor_position: (N, 3) robot torso position, m.
        anchor_quaternion: (N, 4) robot torso orientation.
        body_positions: (N, B, 3) robot tracked bodies' positions, m.
        body_quaternions: (N, B, 4) their orientations.
        hand_positions: (N, H, 3) robot rubber hands' positions, m.
        hand_quaternions: (N, H, 4) their orientations.
        object_position: (N, 3) the task object's position, m.
        object_quaternion: (N, 4) its orientation.
        contacts: (N, C) robot contact labels, bool or 0/1 (C = 4, `g1.END_EFFECTOR_BODIES` order).
        actions: (N, A) this tick's action.
        previous_actions: (N, A) the last tick's action.
        joint_torques: (N, 29) applied joint torques, N m, canonical order.
        joint_positions: (N, 29) joint positions, rad, canonical order.
        joint_lower: (29,) hard lower joint limits, rad (`g1.joint_limits`).
        joint_upper: (29,) hard upper joint limits, rad.
        foot_velocities: (N, F, 3) ankle-roll links' world linear velocities, m/s (F = 2).
        foot_contacts: (N, F) bool or 0/1, each foot touches the ground.
        ref_anchor_position: (N, 3) m.
        ref_anchor_quaternion: (N, 4).
        ref_body_positions: (N, B, 3) m.
        ref_body_quaternions: (N, B, 4).
        ref_hand_positions: (N, H, 3) m.
        ref_hand_quaternions: (N, H, 4).
        ref_object_position: (N, 3) m.
        ref_object_quaternion: (N, 4).
        ref_contacts: (N, C) bool or 0/1.
    """

    anchor_position: Array
    anchor_quaternion: Array
    body_positions: Array
    body_quaternions: Array
    hand_positions: Array
    hand_quaternions: Array
    object_position: Array
    object_quaternion: Array
    contacts: Array
    actions: Array
    previous_actions: Array
    joint_torques: Array
    joint_positions: Array
    joint_lower: Array
    joint_upper: Array
    foot_velocities: Array
    foot_contacts: Array
    ref_anchor_position: Array
    ref_anchor_quaternion: Array
    ref_body_positions: Array
    ref_body_quaternions: Array
    ref_hand_positions: Array
    ref_hand_quaternions: Array
    ref_object_position: Array
    ref_object_quaternion: Array
    ref_contacts: Array


@dataclass(frozen=True)
class RewardBreakdown:
    """The reward of one tick and its parts.

    Attributes:
        total: (N,) ``step_dt_s * sum_i weight_i * terms[i]``.
        terms: each of `TERMS` unweighted, (N,): tracking terms in (0, 1], penalties >= 0.
        weighted: each of `TERMS` as it enters ``total``, (N,): ``step_dt_s * weight * term``.
    """

    total: Array
    terms: dict[str, Array] = field(default_factory=dict)
    weighted: dict[str, Array] = field(default_factory=dict)


def compute_rewards(config: RewardConfig, inputs: RewardInputs) -> RewardBreakdown:
    """Every term of the paper's reward table, and their weighted sum.

    Args:
        config: weights, widths and the penalty settings.
        inputs: the state of this tick (numpy arrays or torch tensors, not mixed with devices).

    Returns:
        The total, each term, each weighted term (numpy if every input was numpy, else torch).
    """
    c, i = config, inputs
    lower, upper = soft_joint_limits(i.joint_lower, i.joint_upper, c.soft_limit_factor)
    terms: dict[str, Array] = {
        "torso_position": torso_position(i.ref_anchor_position, i.anchor_position, c.torso_position.sigma),
        "torso_orientation": torso_orientation(i.ref_anchor_quaternion, i.anchor_quaternion, c.torso_orientation.sigma),
        "local_body_position": local_body_position(
            i.ref_anchor_position,
            i.ref_anchor_quaternion,
            i.ref_body_positions,
            i.anchor_position,
            i.anchor_quaternion,
            i.body_positions,
            c.local_body_position.sigma,
        ),
        "local_body_orientation": local_body_orientation(
            i.ref_anchor_quaternion,
            i.ref_body_quaternions,
            i.anchor_quaternion,
            i.body_quaternions,
            c.local_body_orientation.sigma,
        ),
        "wrist_position": wrist_position(i.ref_hand_positions, i.hand_positions, c.wrist_position.sigma),
        "wrist_orientation": wrist_orientation(i.ref_hand_quaternions, i.hand_quaternions, c.wrist_orientation.sigma),
        "object_position": object_position(i.ref_object_position, i.object_position, c.object_position.sigma),
        "object_orientation": object_orientation(i.ref_object_quaternion, i.object_quaternion, c.object_orientation.sigma),
        "interaction_position": interaction_position(
            i.ref_hand_positions, i.ref_object_position, i.hand_positions, i.object_position, c.interaction_position.sigma
        ),
        "interaction_orientation": interaction_orientation(
            i.ref_hand_quaternions,
            i.ref_object_quaternion,
            i.hand_quaternions,
            i.object_quaternion,
            c.interaction_orientation.sigma,
        ),
        "contact_matching": contact_matching(i.contacts, i.ref_contacts, c.contact_matching.sigma),
        "action_rate": action_rate(i.actions, i.previous_actions),
        "elbow_wrist_torque": joint_torque_squared(i.joint_torques, c.torque_joint_indices),
        "joint_limit": joint_limit(i.joint_positions, lower, upper),
        "foot_slip": foot_slip(i.foot_velocities, i.foot_contacts),
    }
    weighted = {name: value * (c.step_dt_s * c.weight(name)) for name, value in terms.items()}
    total = sum(weighted.values())
    if not isinstance(total, np.ndarray | torch.Tensor):  # pragma: no cover - TERMS is never empty
        raise TypeError("no reward terms")
    return RewardBreakdown(total=total, terms=terms, weighted=weighted)


# ---------------------------------------------------------------- terminations


@dataclass(frozen=True)
class TerminationConfig:
    """When an episode ends early.

    Attributes:
        min_pelvis_height: a pelvis below this height has fallen, m (the keyframe IK never plans
            the pelvis below 0.40 m; a G1 sitting or lying on the floor has it below 0.3 m).
        max_pelvis_tilt: a pelvis whose z axis leans more than this from world z has fallen, rad.
        max_object_distance: an object this far from its reference position is lost, m.
    """

    min_pelvis_height: float = 0.3
    max_pelvis_tilt: float = 1.0
    max_object_distance: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            _positive(f"TerminationConfig.{f.name}", getattr(self, f.name))
        if self.max_pelvis_tilt > math.pi:
            raise ValueError(f"TerminationConfig.max_pelvis_tilt: must be at most pi, got {self.max_pelvis_tilt!r}")


def pelvis_tilt(pelvis_quaternion: Array) -> Array:
    """(N,) the angle between the pelvis z axis and world z, rad, in [0, pi].

    ``atan2(sqrt(R02^2 + R12^2), R22)`` of the pelvis rotation.

    Args:
        pelvis_quaternion: (N, 4) unit quaternions.
    """
    (q,), to_numpy = _enter(pelvis_quaternion)
    _check_trailing("pelvis_quaternion", q, 4)
    w, x, y, z = q.unbind(-1)
    r02, r12, r22 = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
    return _leave(torch.atan2(torch.sqrt(r02**2 + r12**2), r22), to_numpy)


def fall(config: TerminationConfig, pelvis_position: Array, pelvis_quaternion: Array) -> Array:
    """(N,) bool: the pelvis is below `min_pelvis_height` or tilted past `max_pelvis_tilt`.

    Args:
        config: the thresholds.
        pelvis_position: (N, 3) world position, m.
        pelvis_quaternion: (N, 4) world orientation.
    """
    (p, q), to_numpy = _enter(pelvis_position, pelvis_quaternion)
    _check_trailing("pelvis_position", p, 3)
    tilt = pelvis_tilt(q)
    if not isinstance(tilt, torch.Tensor):  # pragma: no cover - tensors in, tensors out
        raise TypeError("pelvis_tilt returned no tensor")
    return _leave((p[..., 2] < config.min_pelvis_height) | (tilt > config.max_pelvis_tilt), to_numpy)


def object_far(config: TerminationConfig, object_position: Array, ref_object_position: Array) -> Array:
    """(N,) bool: the object is more than `max_object_distance` from its reference position.

    Args:
        config: the threshold.
        object_position: (N, 3) m.
        ref_object_position: (N, 3) m.
    """
    (p, ref), to_numpy = _enter(object_position, ref_object_position)
    _check_trailing("object_position", p, 3)
    _check_trailing("ref_object_position", ref, 3)
    return _leave(torch.linalg.vector_norm(p - ref, dim=-1) > config.max_object_distance, to_numpy)


@dataclass(frozen=True)
class TerminationBreakdown:
    """Which worlds end and why.

    Attributes:
        done: (N,) bool, any reason.
        fall: (N,) bool, `fall`.
        object_far: (N,) bool, `object_far`.
    """

    done: Array
    fall: Array
    object_far: Array


def compute_terminations(
    config: TerminationConfig,
    pelvis_position: Array,
    pelvis_quaternion: Array,
    object_position: Array,
    ref_object_position: Array,
) -> TerminationBreakdown:
    """Every termination and their union.

    Args:
        config: the thresholds.
        pelvis_position: (N, 3) m.
        pelvis_quaternion: (N, 4).
        object_position: (N, 3) m.
        ref_object_position: (N, 3) m.
    """
    fell = fall(config, pelvis_position, pelvis_quaternion)
    far = object_far(config, object_position, ref_object_position)
    return TerminationBreakdown(done=fell | far, fall=fell, object_far=far)
