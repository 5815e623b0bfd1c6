"""Whole-body keyframes with Drake's `InverseKinematics`.

Variables, as in the paper: the pelvis height and pitch and every joint except waist roll and
waist yaw (locked at 0). The IK plant attaches the pelvis to the world through prismatic x, y,
z and revolute yaw, pitch joints, so that x, y and yaw (fixed by the stance) and height and
pitch (free, or fixed when torso adaptation is off) are plain bounded coordinates.

Targets are constraints with a tolerance box: both feet (two sole points each, and the sole
flat), and optionally both hands (the palm point, and with wrist adaptation a second point
along the palm normal so the palm faces the contact face). The cost pulls toward the nominal
posture. Each constraint set is built into a program once; a solve only updates bounds and
the initial guess (warm start) and runs SNOPT for at most 20 major iterations. After a solve,
every target's residual is measured by forward kinematics: a keyframe that misses a target by
more than its tolerance raises `PlanningError` naming skill, phase and residual.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import ComPositionConstraint, InverseKinematics
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, SpatialInertia
from pydrake.solvers import SnoptSolver, SolutionResult, SolverOptions

from oc_drake.errors import PlanningError
from oc_drake.models import g1
from oc_drake.reference import Keyframe
from oc_drake.spatial import quat_multiply, yaw_quaternion, yaw_rotation

FloatArray = NDArray[np.float64]

MAX_ITERATIONS = 20
"""SNOPT major iterations per keyframe solve (the paper's real-time budget)."""
CONTINUATIONS = 1
"""Solves that go on from where the last one stopped, when it stopped at `MAX_ITERATIONS` near its targets."""
CONTINUE_FEET_M = 0.01
"""A solve goes on (`CONTINUATIONS`) only with every foot point within this of its target, m, ..."""
CONTINUE_HANDS_M = 0.02
"""... every palm point within this, m, ..."""
CONTINUE_TILT_RAD = 0.06
"""... and every sole within this of flat, rad. Farther misses seldom converge in 20 more iterations: going on from
every one made push-suitcase plans 20 to 50 % slower (`oc-drake bench plan`, 2026-12-25), where most starts miss."""
SOLE_POINTS = np.array([[-0.05, 0.0, g1.SOLE_Z], [0.12, 0.0, g1.SOLE_Z]])
"""Heel and toe points on each sole's midline, ankle-roll frame, m (two points fix position and yaw)."""
PALM_NORMAL_LENGTH = 0.05
"""Distance of the second hand point along the palm normal, m."""
PALM_NORMAL: dict[str, FloatArray] = {
    g1.LEFT_HAND_BODY: np.array([0.0, -1.0, 0.0]),
    g1.RIGHT_HAND_BODY: np.array([0.0, 1.0, 0.0]),
}
"""The direction each rubber hand's palm faces, in its body frame (the side its contact spheres sit on)."""
PALM_TANGENT = np.array([1.0, 0.0, 0.0])
"""A direction in the palm's plane (along the fingers), in each rubber hand's body frame."""
COM_FRONT_MARGIN = 0.07
"""With ``balanced``, the centre of mass stays this far ahead of the front ankle at most, m (the toes are 0.12 m ahead)."""
COM_BACK_MARGIN = 0.02
"""... and this far behind the rear ankle at most, m (the heels are 0.05 m behind)."""
PALM_TANGENT_LENGTH = 0.05
"""Distance of the hand's third point along the palm tangent, m."""
TANGENT_TOLERANCE_SCALE = 0.1
"""The palm-tangent point's box, as a multiple of the palm-normal point's (0.5 cm at 5 cm: about 8 degrees of roll)."""
LOCKED_JOINTS = ("waist_yaw_joint", "waist_roll_joint")
FEET_SLACK = 0.0025
"""How far past its tolerance box a foot point may end before the keyframe is refused, m."""
MAX_FOOT_TILT = 0.02
"""Largest sole tilt a keyframe may keep, rad (the constraint asks for 0.01)."""
HANDS_SLACK = 0.006
"""Same for a palm point, m (a palm within 1 cm of its target with the default 4 mm box)."""
BASE_JOINTS = ("ik_x", "ik_y", "ik_z", "ik_yaw", "ik_pitch")


@dataclass(frozen=True)
class HandTarget:
    """Where a hand goes.

    Attributes:
        palm_position: (3,) world position of the palm point (`g1.HAND_PALM_POINT`), m.
        palm_normal: (3,) unit world direction the palm should face (into the contact face), or
            ``None`` for no orientation target (wrist adaptation off).
        palm_tangent: (3,) unit world direction of the hand's `PALM_TANGENT` (perpendicular to
            ``palm_normal``), or ``None`` to leave the hand free to turn about the normal. Set
            while the hands hold an object: two palms squeezing a box are a hinge, so a hand
            that turns about its normal turns the box (docs/closed_loop.md).
    """

    palm_position: FloatArray
    palm_normal: FloatArray | None = None
    palm_tangent: FloatArray | None = None


@dataclass(frozen=True)
class KeyframeTargets:
    """One keyframe's targets.

    Attributes:
        stance_xy: (2,) pelvis x, y, m (fixed).
        yaw: pelvis yaw, rad (fixed).
        left_foot: (3,) world position of the left ankle-roll origin, m.
        right_foot: (3,) world position of the right ankle-roll origin, m.
        foot_yaw: (2,) yaw of the left and right foot, rad.
        hands: (left, right) hand targets, or ``None`` for free hands.
        pelvis_height: (lo, hi) bounds, m.
        pelvis_pitch: (lo, hi) bounds, rad.
        balanced: keep the robot's centre of mass over its feet (`COM_FRONT_MARGIN`,
            `COM_BACK_MARGIN`; both feet on the ground). A kinematic plan may otherwise crouch
            with the centre of mass beyond the toes, where it falls forward (docs/closed_loop.md).
        pelvis_back: how far behind ``stance_xy``, along the heading, the pelvis may sit, m
            (0: exactly at ``stance_xy``). A squat reaching forward balances by sitting back.
    """

    stance_xy: FloatArray
    yaw: float
    left_foot: FloatArray
    right_foot: FloatArray
    foot_yaw: FloatArray
    hands: tuple[HandTarget, HandTarget] | None = None
    pelvis_height: tuple[float, float] = (0.40, 0.80)
    pelvis_pitch: tuple[float, float] = (-0.1, 0.7)
    balanced: bool = False
    pelvis_back: float = 0.0


@dataclass
class IkStats:
    """Counters for benchmarks: solves and time spent."""

    solves: int = 0
    seconds: float = 0.0
    continuations: int = 0
    """Solves that went on from a solve stopped at the iteration limit (`CONTINUATIONS`)."""
    last_ms: list[float] = field(default_factory=list)


def _ik_urdf() -> str:
    tree = ET.parse(g1.g1_urdf_path())
    for link in tree.getroot().findall("link"):
        for tag in ("collision", "visual"):
            for e in link.findall(tag):
                link.remove(e)
    return ET.tostring(tree.getroot(), encoding="unicode")


class _Program:
    """One IK program (a constraint set) built once, re-solved with new bounds and guesses."""

    def __init__(self, solver: KeyframeSolver, with_hands: bool, with_wrist: bool) -> None:
        plant = solver.plant
        self.ik = InverseKinematics(plant, with_joint_limits=True)
        self.prog = self.ik.get_mutable_prog()
        q = self.ik.q()
        world = plant.world_frame()
        self.feet = []
        for body in (g1.LEFT_FOOT_BODY, g1.RIGHT_FOOT_BODY):
            frame = plant.GetFrameByName(body)
            pts = [self.ik.AddPositionConstraint(frame, p, world, np.zeros(3), np.zeros(3)) for p in SOLE_POINTS]
            self.ik.AddAngleBetweenVectorsConstraint(
                world, np.array([0.0, 0.0, 1.0]), frame, np.array([0.0, 0.0, 1.0]), 0.0, 0.01
            )
            self.feet.append(pts)
        self.hands = []
        if with_hands:
            for body in (g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY):
                frame = plant.GetFrameByName(body)
                palm = g1.HAND_PALM_POINT[body]
                c0 = self.ik.AddPositionConstraint(frame, palm, world, np.zeros(3), np.zeros(3))
                c1 = c2 = None
                if with_wrist:
                    c1 = self.ik.AddPositionConstraint(
                        frame, palm + PALM_NORMAL_LENGTH * PALM_NORMAL[body], world, np.zeros(3), np.zeros(3)
                    )
                    free = np.full(3, np.inf)
                    c2 = self.ik.AddPositionConstraint(frame, palm + PALM_TANGENT_LENGTH * PALM_TANGENT, world, -free, free)
                self.hands.append((c0, c1, c2))
        # The centre of mass in the heading frame (the IK yaw body: at the pelvis, turned by the yaw).
        self.com = self.prog.NewContinuousVariables(3, "com")
        com = ComPositionConstraint(plant, None, solver.heading_frame, self.ik.context())
        self.prog.AddConstraint(com, np.concatenate([q, self.com]))
        self.com_bounds = self.prog.AddBoundingBoxConstraint(np.full(3, -np.inf), np.full(3, np.inf), self.com)
        bx_, by_ = solver._base_index[:2]
        self.balance = self.prog.AddLinearConstraint(
            np.array([[0.0, 0.0, 1.0]]), np.array([-np.inf]), np.array([np.inf]), [q[bx_], q[by_], self.com[0]]
        )
        self.bounds = self.prog.AddBoundingBoxConstraint(solver.q_lower, solver.q_upper, q)
        # The pelvis on a segment along the heading (`KeyframeTargets.pelvis_back`): rows set per solve.
        bx, by = solver._base_index[:2]
        self.stance = self.prog.AddLinearConstraint(np.eye(2), np.full(2, -np.inf), np.full(2, np.inf), q[[bx, by]])
        self.prog.AddQuadraticErrorCost(np.diag(solver.posture_weights), solver.q_nominal, q)
        self.q = q


class KeyframeSolver:
    """Builds the IK plant and programs once; `solve` turns `KeyframeTargets` into a `Keyframe`.

    Args:
        foot_tolerance: half-width of the feet position boxes, m.
        hand_tolerance: half-width of the palm position box, m.
        wrist_tolerance: half-width of the palm-normal point box, m (at 5 cm: about 0.2 rad).
        posture_weight: weight of the pull toward the nominal posture (the paper's lambda).
    """

    def __init__(
        self,
        *,
        foot_tolerance: float = 0.0005,
        hand_tolerance: float = 0.004,
        wrist_tolerance: float = 0.01,
        posture_weight: float = 0.05,
        nominal: FloatArray | None = None,
    ) -> None:
        plant = MultibodyPlant(0.0)
        parser = Parser(plant)
        (robot,) = parser.AddModelsFromString(_ik_urdf(), "urdf")
        inertia = SpatialInertia.SolidSphereWithMass(1e-6, 0.01)
        parent = plant.world_frame()
        for name in BASE_JOINTS[:-1]:
            body = plant.AddRigidBody(f"{name}_body", robot, inertia)
            if name in ("ik_x", "ik_y", "ik_z"):
                axis = {"ik_x": [1.0, 0, 0], "ik_y": [0, 1.0, 0], "ik_z": [0, 0, 1.0]}[name]
                plant.AddJoint(PrismaticJoint(name, parent, body.body_frame(), np.array(axis), -100.0, 100.0))
            else:
                plant.AddJoint(RevoluteJoint(name, parent, body.body_frame(), np.array([0.0, 0.0, 1.0])))
            parent = body.body_frame()
        pelvis = plant.GetBodyByName(g1.BASE_BODY)
        plant.AddJoint(RevoluteJoint("ik_pitch", parent, pelvis.body_frame(), np.array([0.0, 1.0, 0.0])))
        plant.Finalize()
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.heading_frame = plant.GetBodyByName(f"{BASE_JOINTS[-2]}_body").body_frame()
        self._base_index = np.array([plant.GetJointByName(n).position_start() for n in BASE_JOINTS])
        self._joint_index = np.array([plant.GetJointByName(n).position_start() for n in g1.JOINT_NAMES])
        nq = plant.num_positions()
        lower, upper = g1.joint_limits()
        self.q_lower = np.full(nq, -np.inf)
        self.q_upper = np.full(nq, np.inf)
        self.q_lower[self._joint_index], self.q_upper[self._joint_index] = lower, upper
        for name in LOCKED_JOINTS:
            i = self._joint_index[g1.JOINT_INDEX[name]]
            self.q_lower[i] = self.q_upper[i] = 0.0
        self.nominal_joints = g1.NOMINAL_POSES[g1.DEFAULT_POSE] if nominal is None else nominal
        self.q_nominal = np.zeros(nq)
        self.q_nominal[self._joint_index] = self.nominal_joints
        self.posture_weights = np.zeros(nq)
        self.posture_weights[self._joint_index] = posture_weight
        self.tolerances = (foot_tolerance, hand_tolerance, wrist_tolerance)
        self._programs: dict[tuple[bool, bool], _Program] = {}
        self._solver = SnoptSolver()
        self._options = SolverOptions()
        self._options.SetOption(self._solver.solver_id(), "Major iterations limit", MAX_ITERATIONS)
        self.stats = IkStats()

    # -- conversions ---------------------------------------------------------------------------
    def to_ik(self, keyframe: Keyframe, yaw: float) -> FloatArray:
        """A keyframe as IK positions (pitch read from the pelvis quaternion with yaw removed)."""
        q = self.q_nominal.copy()
        q[self._joint_index] = keyframe.joint_positions
        q[self._base_index[:3]] = keyframe.pelvis_position
        q[self._base_index[3]] = yaw
        w, x, y, z = quat_multiply(yaw_quaternion(-yaw), keyframe.pelvis_quaternion)
        if w < 0:  # q and -q are the same rotation; take the one with w >= 0 so the pitch is in (-pi, pi]
            w, y = -w, -y
        q[self._base_index[4]] = 2.0 * np.arctan2(y, w)
        return q

    def from_ik(self, q: FloatArray, object_poses: FloatArray) -> Keyframe:
        """IK positions as a `Keyframe` (with the given object poses)."""
        x, y, z, yaw, pitch = q[self._base_index]
        quat = quat_multiply(yaw_quaternion(yaw), np.array([np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0]))
        return Keyframe(np.array([x, y, z]), quat, q[self._joint_index].copy(), object_poses)

    # -- solving -------------------------------------------------------------------------------
    def _program(self, hands: bool, wrist: bool) -> _Program:
        key = (hands, wrist)
        if key not in self._programs:
            self._programs[key] = _Program(self, hands, wrist)
        return self._programs[key]

    def solve(
        self,
        targets: KeyframeTargets,
        guess: Keyframe,
        *,
        skill: str,
        phase: str,
        object_poses: FloatArray | None = None,
    ) -> Keyframe:
        """Solve one keyframe; `PlanningError` (naming ``skill``, ``phase`` and the residual) on a missed target."""
        hands = targets.hands is not None
        wrist = hands and targets.hands[0].palm_normal is not None  # type: ignore[index]
        program = self._program(hands, wrist)
        foot_tol, hand_tol, wrist_tol = self.tolerances
        for (heel, toe), p, yaw in zip(program.feet, (targets.left_foot, targets.right_foot), targets.foot_yaw, strict=True):
            R = yaw_rotation(yaw)
            for constraint, point in ((heel, SOLE_POINTS[0]), (toe, SOLE_POINTS[1])):
                world = p + R @ point
                constraint.evaluator().set_bounds(world - foot_tol, world + foot_tol)
        if hands:
            for (palm, normal_point, tangent_point), target in zip(program.hands, targets.hands, strict=True):  # type: ignore[arg-type]
                palm.evaluator().set_bounds(target.palm_position - hand_tol, target.palm_position + hand_tol)
                if normal_point is not None and target.palm_normal is not None:
                    # The palm faces the contact face: the second point lies along the normal, into the object.
                    inside = target.palm_position + PALM_NORMAL_LENGTH * target.palm_normal
                    normal_point.evaluator().set_bounds(inside - wrist_tol, inside + wrist_tol)
                if tangent_point is not None:
                    if target.palm_tangent is None:
                        tangent_point.evaluator().set_bounds(np.full(3, -np.inf), np.full(3, np.inf))
                    else:  # the hand keeps its roll about the normal: a third point along the palm's tangent
                        along = target.palm_position + PALM_TANGENT_LENGTH * target.palm_tangent
                        tol = TANGENT_TOLERANCE_SCALE * wrist_tol
                        tangent_point.evaluator().set_bounds(along - tol, along + tol)
        lo, hi = self.q_lower.copy(), self.q_upper.copy()
        bx, by, bz, byaw, bpitch = self._base_index
        mx, my = float(targets.stance_xy[0]), float(targets.stance_xy[1])
        c, s_ = np.cos(targets.yaw), np.sin(targets.yaw)
        if targets.pelvis_back > 0.0:
            # Sideways exactly at the stance; along the heading between pelvis_back behind it and it.
            along = c * mx + s_ * my
            side = -s_ * mx + c * my
            program.stance.evaluator().UpdateCoefficients(
                np.array([[-s_, c], [c, s_]]), np.array([side, along - targets.pelvis_back]), np.array([side, along])
            )
        else:
            lo[bx], hi[bx] = mx, mx
            lo[by], hi[by] = my, my
            program.stance.evaluator().UpdateCoefficients(np.eye(2), np.full(2, -np.inf), np.full(2, np.inf))
        lo[byaw], hi[byaw] = targets.yaw, targets.yaw
        lo[bz], hi[bz] = targets.pelvis_height
        lo[bpitch], hi[bpitch] = targets.pelvis_pitch
        program.bounds.evaluator().set_bounds(lo, hi)
        q0 = np.clip(self.to_ik(guess, targets.yaw), lo, hi)
        com_lo, com_hi = np.full(3, -np.inf), np.full(3, np.inf)
        if targets.balanced:
            # The heading frame sits at the pelvis, which may move back: bound the CoM relative to the feet
            # through a linear row on (pelvis along the heading, CoM x): com_x + pelvis_along - ankle_along.
            feet = np.array([targets.left_foot[:2], targets.right_foot[:2]])
            ahead = feet @ np.array([c, s_])  # the ankles along the heading (world origin)
            program.balance.evaluator().UpdateCoefficients(
                np.array([[c, s_, 1.0]]),
                np.array([float(ahead.min()) - COM_BACK_MARGIN]),
                np.array([float(ahead.max()) + COM_FRONT_MARGIN]),
            )
        else:
            program.balance.evaluator().UpdateCoefficients(np.array([[0.0, 0.0, 1.0]]), np.array([-np.inf]), np.array([np.inf]))
        program.com_bounds.evaluator().set_bounds(com_lo, com_hi)
        self.plant.SetPositions(self.context, q0)
        com0 = self.plant.CalcCenterOfMassPositionInWorld(self.context)
        X_WH = self.heading_frame.CalcPoseInWorld(self.context)
        guess_all = np.concatenate([q0, X_WH.inverse() @ com0])
        for _ in range(1 + CONTINUATIONS):
            start = time.perf_counter()
            result = self._solver.Solve(program.prog, guess_all, self._options)
            elapsed = time.perf_counter() - start
            self.stats.solves += 1
            self.stats.seconds += elapsed
            self.stats.last_ms.append(elapsed * 1e3)
            q = np.clip(result.GetSolution(program.q), lo, hi)
            feet_residual, tilt, hands_residual = self._residual(q, targets)
            feet_missed, hands_missed = feet_residual > foot_tol + FEET_SLACK, hands_residual > hand_tol + HANDS_SLACK
            missed = feet_missed or hands_missed or tilt > MAX_FOOT_TILT
            near = feet_residual <= CONTINUE_FEET_M and hands_residual <= CONTINUE_HANDS_M and tilt <= CONTINUE_TILT_RAD
            if not missed or not near or result.get_solution_result() != SolutionResult.kIterationLimit:
                break
            # Stopped by the iteration limit just short of its targets: go on from where SNOPT stopped.
            self.stats.continuations += 1
            guess_all = result.GetSolution()
        if feet_missed or hands_missed:
            residual = max(feet_residual, hands_residual)
            which = "feet" if feet_missed else "hands"
            raise PlanningError(
                f"{skill}: phase {phase}: IK missed its {which} targets by {residual * 100:.1f} cm (SNOPT: {result.get_solution_result()})"
            )
        if tilt > MAX_FOOT_TILT:
            raise PlanningError(
                f"{skill}: phase {phase}: a sole is tilted {np.degrees(tilt):.1f} degrees (SNOPT: {result.get_solution_result()})"
            )
        poses = guess.object_poses if object_poses is None else object_poses
        return self.from_ik(q, poses)

    def _residual(self, q: FloatArray, targets: KeyframeTargets) -> tuple[float, float, float]:
        """Largest distance of a foot point from its target (m), largest sole tilt (rad), largest palm miss (m)."""
        plant, ctx = self.plant, self.context
        plant.SetPositions(ctx, q)
        worst = 0.0
        for body, p, yaw in (
            (g1.LEFT_FOOT_BODY, targets.left_foot, targets.foot_yaw[0]),
            (g1.RIGHT_FOOT_BODY, targets.right_foot, targets.foot_yaw[1]),
        ):
            X = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(body))
            R = yaw_rotation(yaw)
            for point in SOLE_POINTS:
                worst = max(worst, float(np.linalg.norm(X.multiply(point) - (p + R @ point))))
        tilt = 0.0
        for body in (g1.LEFT_FOOT_BODY, g1.RIGHT_FOOT_BODY):
            Rz = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(body)).rotation().matrix()[2, 2]
            tilt = max(tilt, float(np.arccos(np.clip(Rz, -1.0, 1.0))))
        feet, worst = worst, 0.0
        if targets.hands is not None:
            for body, target in zip((g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY), targets.hands, strict=True):
                X = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(body))
                worst = max(worst, float(np.linalg.norm(X.multiply(g1.HAND_PALM_POINT[body]) - target.palm_position)))
        return feet, tilt, worst

    def body_pose(self, keyframe: Keyframe, yaw: float, body: str) -> RigidTransform:
        """World pose of ``body`` in ``keyframe`` (IK plant FK)."""
        self.plant.SetPositions(self.context, self.to_ik(keyframe, yaw))
        return self.plant.EvalBodyPoseInWorld(self.context, self.plant.GetBodyByName(body))
