"""CF-Gen's keyframes: whole-body postures solved by Drake IK (two-handed, standing, release) and by the leg IK (feet).

`KeyframeBuilder` owns what every keyframe needs: the Drake `KeyframeSolver`, the hands' forward
kinematics and the canned crouch postures that a keyframe IK restarts from when its warm start
does not converge. `oc_drake.planning.skills.SkillPhases` builds the templates' phases from these
keyframes; `oc_drake.planning.cfgen.CfGen` owns one builder per scene and shares it with them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from oc_drake.errors import PlanningError
from oc_drake.kinematics import ForwardKinematics, standing_base_height
from oc_drake.models import g1
from oc_drake.planning.anchors import PRE_GRASP_CLEARANCE, HandAnchor
from oc_drake.planning.goals import HANDS_OFF, CfGenConfig
from oc_drake.planning.ik import PALM_NORMAL, PALM_TANGENT, HandTarget, KeyframeSolver, KeyframeTargets
from oc_drake.planning.legs import solve_leg
from oc_drake.planning.locomotion import feet_positions
from oc_drake.reference import Keyframe, Phase
from oc_drake.spatial import quat_multiply, yaw_of_quat, yaw_quaternion, yaw_rotation

FloatArray = NDArray[np.float64]

PELVIS_BACK = 0.15
"""How far behind the feet's midpoint a two-handed keyframe may put the pelvis, m (to keep the centre of mass over the feet)."""
NOMINAL_HEIGHT = standing_base_height(g1.NOMINAL_POSES[g1.DEFAULT_POSE])
"""Pelvis height of the nominal standing pose with the soles on the floor, m."""
STAND_TOLERANCE = 0.12
"""Largest joint deviation from the nominal pose (rad) that still counts as standing."""
STAND_MAX_SINK_M = 0.12
"""A stand-up over feet the nominal height cannot reach may sink the pelvis this far below it, m."""
STAND_LEG_TOLERANCE = (0.0005, 0.005)
"""Largest (position m, rotation rad) foot miss of a standing keyframe's leg IK before the Drake IK solves it (its own feet box is 0.5 mm, its sole tilt 0.01 rad)."""
PALMS_CACHE_SIZE = 32
"""How many postures' palms (in their heading frame) a builder remembers for ordering the IK restarts."""
RELEASE_FALLBACKS: tuple[tuple[float, bool], ...] = (
    (PRE_GRASP_CLEARANCE, True),
    (PRE_GRASP_CLEARANCE / 2, True),
    (PRE_GRASP_CLEARANCE / 2, False),
)
"""(clearance m, balanced) of the release keyframes tried in turn after a place (see `KeyframeBuilder.release_keyframe`)."""


class KeyframeBuilder:
    """The keyframes of one planner: hands, crouch restarts, standing, release and feet.

    Args:
        config: the planner switches (torso and wrist adaptation shape every two-handed keyframe).
        warm: solve the canned crouch postures (the IK restarts) now, about 40 ms, rather than
            during the first keyframe that needs them.

    Attributes:
        ik: the Drake keyframe IK (its ``stats`` count the solves).
        hands_fk: forward kinematics of the two hand bodies.
    """

    def __init__(self, config: CfGenConfig, *, warm: bool = True) -> None:
        self.config = config
        self.ik = KeyframeSolver()
        self.hands_fk = ForwardKinematics((g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY))
        self._crouch_cache: list[Keyframe] | None = None
        self._palms_cache: dict[tuple[float, bytes, bytes], FloatArray] = {}
        if warm:
            self.crouch_guesses(Keyframe(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(g1.NUM_JOINTS), np.zeros((1, 7))))

    # ------------------------------------------------------------------------------------------
    # Where the hands and feet are

    @staticmethod
    def feet(kf: Keyframe) -> tuple[FloatArray, FloatArray]:
        """The (3,) left and right ankle positions of ``kf``, m."""
        return feet_positions(kf)

    def palms(self, kf: Keyframe) -> tuple[FloatArray, FloatArray]:
        """The (3,) left and right palm points of ``kf``, m."""
        p, R = self.hands_fk(kf.pelvis_position, kf.pelvis_quaternion, kf.joint_positions)
        left, right = g1.palm_points(p, R)
        return left, right

    def tangents(self, kf: Keyframe) -> FloatArray:
        """(2, 3) world directions of the hands' palm tangents in ``kf``, made perpendicular to the palms' normals."""
        _, R = self.hands_fk(kf.pelvis_position, kf.pelvis_quaternion, kf.joint_positions)
        out = []
        for h, body in enumerate((g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY)):
            t = R[h] @ PALM_TANGENT
            n = R[h] @ PALM_NORMAL[body]
            t = t - (t @ n) * n
            out.append(t / np.linalg.norm(t))
        return np.array(out)

    def anchor_at_palms(self, kf: Keyframe, yaw: float, tangents: FloatArray | None = None) -> HandAnchor:
        """The hands' anchor where the palms of ``kf`` are, their normals level and across, each toward the other."""
        left, right = self.palms(kf)
        lateral = left - right
        lateral[2] = 0.0
        n = lateral / max(float(np.linalg.norm(lateral)), 1e-9)
        return HandAnchor(np.array([np.cos(yaw), np.sin(yaw)]), kf.pelvis_position[:2], left, right, -n, n, -1, tangents)

    # ------------------------------------------------------------------------------------------
    # Two-handed keyframes (Drake IK)

    def pelvis_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The pelvis (height m, pitch rad) ranges of a two-handed keyframe (fixed at standing without torso adaptation)."""
        if self.config.torso_adaptation:
            return (0.40, 0.80), (-0.1, 0.7)
        h = float(NOMINAL_HEIGHT)
        return (h - 0.005, h + 0.005), (0.0, 0.0)

    def hands_keyframe(
        self,
        guess: Keyframe,
        yaw: float,
        anchor: HandAnchor,
        *,
        skill: str,
        phase: str,
        object_pose: FloatArray,
        feet: Keyframe | None = None,
        alternatives: Sequence[Keyframe] = (),
        upright: bool = False,
        roll_optional: bool = False,
        balanced: bool = False,
    ) -> Keyframe:
        """A two-handed keyframe; feet stay where they are in ``feet`` (default ``guess``).

        ``alternatives`` are further initial guesses, tried with the canned crouches when SNOPT does
        not converge from the first in its 20 iterations (the one whose palms lie nearest the targets
        goes first, `palm_misses`; the nominal posture last); ``upright`` holds the pelvis near
        standing (a carry posture: no crouch restarts unless alternatives are given).
        With ``roll_optional``, a keyframe whose hands cannot keep the anchor's roll (its
        ``tangents``) is solved without it rather than refused (used for putting an object down).
        ``balanced`` keeps the centre of mass over the feet, letting the pelvis sit up to
        `PELVIS_BACK` behind them (the carry's crouches; a push leans on the object instead).
        """
        left_foot, right_foot = self.feet(feet if feet is not None else guess)
        # The pelvis stands between the feet, wherever the walk actually put them.
        stance_xy = (left_foot[:2] + right_foot[:2]) / 2
        height, pitch = self.pelvis_bounds()
        if upright:
            height, pitch = (
                (max(height[0], NOMINAL_HEIGHT - 0.06), min(height[1], NOMINAL_HEIGHT + 0.01)),
                (max(pitch[0], -0.05), min(pitch[1], 0.2)),
            )
        wrist = self.config.wrist_adaptation
        foot_yaw = np.array([yaw, yaw])
        targets = KeyframeTargets(
            stance_xy=stance_xy,
            yaw=yaw,
            left_foot=left_foot,
            right_foot=right_foot,
            foot_yaw=foot_yaw,
            hands=(
                HandTarget(
                    anchor.left_palm,
                    anchor.left_normal if wrist else None,
                    anchor.tangents[0] if wrist and anchor.tangents is not None else None,
                ),
                HandTarget(
                    anchor.right_palm,
                    anchor.right_normal if wrist else None,
                    anchor.tangents[1] if wrist and anchor.tangents is not None else None,
                ),
            ),
            pelvis_height=height,
            pelvis_pitch=pitch,
            balanced=balanced,
            pelvis_back=PELVIS_BACK if balanced else 0.0,
        )
        error: PlanningError | None = None
        # The start nearest the targets first; the nominal posture (no hold, no crouch) stays the last resort.
        starts = [guess, *alternatives, *self.crouch_guesses(guess)] if not upright or alternatives else [guess]
        for candidate in (*nearest_first(starts, self.palm_misses(starts, targets)), self.nominal_at(guess)):
            start = Keyframe(
                np.array([*stance_xy, candidate.pelvis_position[2]]),
                candidate.pelvis_quaternion,
                candidate.joint_positions,
                candidate.object_poses,
            )
            try:
                return self.ik.solve(targets, start, skill=skill, phase=phase, object_poses=object_pose[None])
            except PlanningError as e:
                error = e
        if anchor.tangents is not None and roll_optional:
            # The hands' roll could not be held here (4 of 50 carry-box places, measured): solve without it.
            return self.hands_keyframe(
                guess, yaw, replace(anchor, tangents=None), skill=skill, phase=phase, object_pose=object_pose,
                feet=feet, alternatives=alternatives, upright=upright, balanced=balanced,
            )  # fmt: skip
        assert error is not None
        raise error

    def palm_misses(self, candidates: Sequence[Keyframe], targets: KeyframeTargets) -> FloatArray:
        """(N,) how far each candidate posture's palms are from ``targets``' palms, m (the farther palm).

        Both are taken in the heading frame at the pelvis (a candidate at its own pelvis x, y and
        yaw, the targets at the stance and the keyframe's yaw): the IK starts a candidate from
        its joints and height at the stance, turned to the keyframe's heading.
        """
        if targets.hands is None:
            return np.zeros(len(candidates))
        wanted = _in_heading_frame(
            np.array([h.palm_position for h in targets.hands]), np.asarray(targets.stance_xy, dtype=float), targets.yaw
        )
        return np.array([float(np.linalg.norm(self._heading_palms(kf) - wanted, axis=1).max()) for kf in candidates])

    def _heading_palms(self, kf: Keyframe) -> FloatArray:
        """(2, 3) palms of ``kf`` in its heading frame at the pelvis, m (remembered: the crouch restarts recur)."""
        tilt = pitch_only(kf.pelvis_quaternion)
        z = float(kf.pelvis_position[2])
        key = (z, tilt.tobytes(), np.ascontiguousarray(kf.joint_positions, dtype=np.float64).tobytes())
        palms = self._palms_cache.get(key)
        if palms is None:
            palms = np.array(self.palms(Keyframe(np.array([0.0, 0.0, z]), tilt, kf.joint_positions)))
            if len(self._palms_cache) >= PALMS_CACHE_SIZE:
                self._palms_cache.pop(next(iter(self._palms_cache)))
            self._palms_cache[key] = palms
        return palms

    @staticmethod
    def nominal_at(kf: Keyframe) -> Keyframe:
        """``kf`` with the joints in the nominal standing posture (the last IK restart)."""
        return Keyframe(kf.pelvis_position, kf.pelvis_quaternion, g1.NOMINAL_POSES[g1.DEFAULT_POSE].copy(), kf.object_poses)

    def crouch_guesses(self, feet: Keyframe) -> list[Keyframe]:
        """Crouched postures (palms low in front) to restart IK from when a warm start does not converge."""
        if self._crouch_cache is None:
            cache: list[Keyframe] = []
            yaw = 0.0
            kf = Keyframe(
                np.array([0.0, 0.0, NOMINAL_HEIGHT]),
                yaw_quaternion(yaw),
                g1.NOMINAL_POSES[g1.DEFAULT_POSE].copy(),
                np.zeros((1, 7)),
            )
            for z, x in ((0.6, 0.35), (0.4, 0.38), (0.22, 0.40), (0.14, 0.42)):
                anchor = HandAnchor(
                    np.array([1.0, 0.0]),
                    np.zeros(2),
                    np.array([x, 0.17, z]),
                    np.array([x, -0.17, z]),
                    np.array([0.0, -1.0, 0.0]),
                    np.array([0.0, 1.0, 0.0]),
                    1,
                )
                self._crouch_cache = []  # no fallbacks while building the fallbacks
                try:
                    kf = self.hands_keyframe(
                        kf, yaw, anchor, skill="crouch", phase="guess", object_pose=np.zeros(7), balanced=True
                    )
                    cache.append(kf)
                except PlanningError:
                    break
            self._crouch_cache = cache
        return [
            Keyframe(k.pelvis_position, k.pelvis_quaternion, k.joint_positions, feet.object_poses) for k in self._crouch_cache
        ]

    def release_keyframe(
        self, place: Keyframe, yaw: float, anchor: HandAnchor, *, skill: str, object_pose: FloatArray
    ) -> Keyframe:
        """The hands let go after a place: the palms `PRE_GRASP_CLEARANCE` back out along their normals.

        From a posture physics left the robot in (a replan while holding: the hands at different
        heights, the box turned in them), that release can be out of reach; then the palms back out
        by half as much, and last without the centre of mass held over the feet (the box still
        stands on its support, and the hands are about to leave it).
        """
        error: PlanningError | None = None
        for clearance, balanced in RELEASE_FALLBACKS:
            try:
                return self.hands_keyframe(
                    place, yaw, replace(anchor.offset(clearance), tangents=None), skill=skill, phase="recover",
                    object_pose=object_pose, balanced=balanced,
                )  # fmt: skip
            except PlanningError as e:
                error = error or e
        assert error is not None
        raise error

    # ------------------------------------------------------------------------------------------
    # Standing (Drake IK, feet only)

    def stand_keyframe(self, guess: Keyframe, *, skill: str, phase: str, object_pose: FloatArray | None = None) -> Keyframe:
        """Standing in the nominal posture with the feet where they are.

        The pelvis stands level at the nominal height over the feet's midpoint, facing the
        pelvis heading of ``guess``, the upper body nominal, and the legs come from the numpy leg
        IK (the feet flat at that heading, as the Drake IK would ask). Only when a leg cannot reach
        its foot from there (feet far apart or out of line) does the Drake feet-only IK solve it,
        with the pelvis free to sink 2 cm and pitch 0.05 rad.
        """
        left_foot, right_foot = self.feet(guess)
        yaw = float(yaw_of_quat(guess.pelvis_quaternion))
        mid = (left_foot[:2] + right_foot[:2]) / 2
        h = float(NOMINAL_HEIGHT)
        poses = guess.object_poses if object_pose is None else object_pose[None]
        level = Keyframe(np.array([*mid, h]), yaw_quaternion(yaw), g1.NOMINAL_POSES[g1.DEFAULT_POSE].copy(), poses)
        try:
            return self.foot_keyframe(
                level,
                mid,
                yaw,
                right_foot,
                left_foot,
                skill=skill,
                phase=phase,
                object_pose=poses[0],
                tolerance=STAND_LEG_TOLERANCE,
            )
        except PlanningError:
            pass
        targets = KeyframeTargets(
            stance_xy=mid, yaw=yaw, left_foot=left_foot, right_foot=right_foot, foot_yaw=np.array([yaw, yaw]),
            pelvis_height=(h - 0.02, h + 0.005), pelvis_pitch=(-0.05, 0.05),
        )  # fmt: skip
        try:
            return self.ik.solve(targets, level, skill=skill, phase=phase, object_poses=poses)
        except PlanningError as error:
            # Feet that physics left wide apart or far out of line (after a stumble): stand lower
            # over them, the legs from the leg IK at heights down to `STAND_MAX_SINK_M` below the
            # nominal one (seen in the carry-box eval: 20 stand-ups in a row missed by 1.3 cm, then
            # the give-up). The next walk brings the feet back under the hips.
            for sink in np.arange(0.03, STAND_MAX_SINK_M + 1e-9, 0.01):
                lower = replace(level, pelvis_position=np.array([*mid, h - sink]))
                try:
                    return self.foot_keyframe(
                        lower, mid, yaw, right_foot, left_foot, skill=skill, phase=phase, object_pose=poses[0],
                        tolerance=STAND_LEG_TOLERANCE,
                    )  # fmt: skip
                except PlanningError:
                    continue
            raise error

    def standing_phases(self, start: Keyframe) -> list[Phase]:
        """A ``stand`` phase when the robot is not in its nominal standing posture."""
        deviation = float(np.max(np.abs(start.joint_positions - g1.NOMINAL_POSES[g1.DEFAULT_POSE])))
        if deviation <= STAND_TOLERANCE and abs(start.pelvis_position[2] - NOMINAL_HEIGHT) < 0.03:
            return []
        return [Phase("stand", self.stand_keyframe(start, skill="stand", phase="stand"), HANDS_OFF)]

    # ------------------------------------------------------------------------------------------
    # Feet (the numpy leg IK)

    def foot_keyframe(
        self,
        guess: Keyframe,
        pelvis_xy: FloatArray,
        yaw: float,
        right_foot: FloatArray,
        left_foot: FloatArray,
        *,
        skill: str,
        phase: str,
        object_pose: FloatArray,
        tolerance: tuple[float, float] = (0.005, 0.02),
    ) -> Keyframe:
        """A keyframe with both feet at given ankle positions (flat, heading ``yaw``), upper body kept.

        ``tolerance`` is the largest (position m, rotation rad) miss of a foot; a larger one raises
        `PlanningError`.
        """
        quat = quat_multiply(yaw_quaternion(yaw), pitch_only(guess.pelvis_quaternion))
        pelvis = np.array([*pelvis_xy, guess.pelvis_position[2]])
        R = yaw_rotation(yaw)
        q = guess.joint_positions.copy()
        for side, target in (("left", left_foot), ("right", right_foot)):
            sol = solve_leg(side, pelvis, quat, target, R, q)
            if sol.position_error_m > tolerance[0] or sol.rotation_error_rad > tolerance[1]:
                raise PlanningError(
                    f"{skill}: phase {phase}: the {side} foot misses its target by {sol.position_error_m * 100:.1f} cm"
                )
            q = sol.q
        return Keyframe(pelvis, quat, q, object_pose[None])


def _in_heading_frame(points: FloatArray, xy: FloatArray, yaw: float) -> FloatArray:
    """(N, 3) world points relative to (x, y, 0) in the frame turned by ``yaw`` about z."""
    return (points - np.array([xy[0], xy[1], 0.0])) @ yaw_rotation(yaw)


def nearest_first(candidates: Sequence[Keyframe], misses: FloatArray) -> list[Keyframe]:
    """``candidates`` with the one of smallest ``misses`` moved to the front (the first on ties), the others in order.

    A keyframe IK that starts from a posture whose palms are already near their targets
    converges in fewer of its 20 iterations (a crouch a third to a half of the time of the standing
    posture the walk ends in, measured on carry-box plans), and often at a lower cost.
    """
    if not len(candidates):
        return []
    best = int(np.argmin(misses))
    return [candidates[best], *candidates[:best], *candidates[best + 1 :]]


def pitch_only(q: FloatArray) -> FloatArray:
    """The (4,) pelvis quaternion ``q`` with its yaw removed."""
    yaw = float(yaw_of_quat(q))
    return quat_multiply(yaw_quaternion(-yaw), q)


__all__: Sequence[str] = (
    "NOMINAL_HEIGHT",
    "STAND_LEG_TOLERANCE",
    "PELVIS_BACK",
    "RELEASE_FALLBACKS",
    "STAND_TOLERANCE",
    "KeyframeBuilder",
    "pitch_only",
)
