"""`AssistedExecutor`: joint PD on the plan with static feedforward, plus a bounded pelvis wrench (the assist)."""

from __future__ import annotations

from math import sqrt
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, EventStatus, LeafSystem

from oc_drake.adapters import DrakeRobotAdapter
from oc_drake.assist import AssistCommand, AssistedController, AssistGains, joint_servo_targets, pack_joint_command, pelvis_wrench
from oc_drake.models import g1
from oc_drake.plan import Plan
from oc_drake.state import ObjectStates
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S, PHYSICS_TIME_STEP_S

ASSIST_SIZE = 14
"""The ``assist`` output: force on the pelvis (3, N), the whole torque (3, N m), the force and torque
impulses so far (N s, N m s), the couple's force on the torso (3, N), the yaw torque on the pelvis (3, N m)."""


class AssistedExecutor(LeafSystem):
    """The ``assisted`` executor: the plan tracked in physics with help on the pelvis (see `oc_drake.assist`).

    .. pydrake_system::

        name: AssistedExecutor
        input_ports:
        - plan
        - objects
        - plant_state
        - body_poses
        output_ports:
        - desired_state
        - joint_targets
        - pelvis_wrench
        - assist

    Two periodic updates:

    - every 20 ms (the control tick): the command for the plan's frame of the tick: joint
      targets with the static feedforward, the plan's joint velocities, the pelvis target;
    - every 5 ms (the physics step), from the plant state: the PD desired state (58:
      `oc_drake.assist.joint_servo_targets`, then the plan's joint velocities) and the
      clipped pelvis wrench. The pelvis alone is light and the wrists are lighter, so an
      explicit servo held over 20 ms would chatter (see `oc_drake.assist.AssistGains`).

    ``pelvis_wrench`` is a list of two `ExternallyAppliedSpatialForce` (on the pelvis: the
    force, the yaw torque and the couple's half; on the torso: the couple's other half), for
    the plant's applied-spatial-force input; ``body_poses`` is the plant's body-pose output. It and ``assist`` are held between updates, so the
    impulses in ``assist`` are exact: the sum of norm x 5 ms. All outputs come from state
    (no direct feedthrough): no algebraic loop with the plant.

    Args:
        plant: the finalized plant (for the pelvis's indices in its state).
        robot: the G1's model instance.
        masses: object name -> kg, the objects the hands may hold.
        frictions: object name -> Coulomb friction coefficient.
        initial_positions: (29,) the joint targets before the first tick, rad.
        gains: gains and bounds of the assist.
    """

    def __init__(
        self,
        *,
        plant: Any,
        robot: Any,
        masses: dict[str, float],
        frictions: dict[str, float],
        initial_positions: np.ndarray,
        gains: AssistGains | None = None,
    ) -> None:
        super().__init__()
        self.controller = AssistedController(masses, frictions, gains)
        self.gains = self.controller.gains
        pelvis = plant.GetBodyByName(g1.BASE_BODY, robot)
        self._pelvis = pelvis.index()
        self._torso = plant.GetBodyByName(g1.TORSO_BODY, robot).index()
        self._torso_row = int(self._torso)
        self._zero3 = np.zeros(3)
        self._wrench = [ExternallyAppliedSpatialForce(), ExternallyAppliedSpatialForce()]
        """_CalcWrench's two forces (pelvis, torso): their bodies and points are fixed, their wrenches set at each call."""
        for force, body in zip(self._wrench, (self._pelvis, self._torso), strict=True):
            force.body_index = body
            force.p_BoBq_B = np.zeros(3)
        self._adapter = DrakeRobotAdapter(plant, robot)
        self._nq = plant.num_positions()
        self.plan_input = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self.objects_input = self.DeclareAbstractInputPort("objects", AbstractValue.Make(None))
        self.plant_state_input = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self.body_poses_input = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        initial = np.concatenate([np.asarray(initial_positions, dtype=float), np.zeros(g1.NUM_JOINTS)])
        self._desired = self.DeclareDiscreteState(BasicVector(initial))
        self._targets = self.DeclareDiscreteState(BasicVector(initial[: g1.NUM_JOINTS]))
        # pack_joint_command (116), AssistCommand.pelvis (13), then the time the command was made
        self._command = self.DeclareDiscreteState(4 * g1.NUM_JOINTS + 14)
        self._started = self.DeclareDiscreteState(1)
        self._assist = self.DeclareDiscreteState(ASSIST_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.DeclarePeriodicDiscreteUpdateEvent(PHYSICS_TIME_STEP_S, 0.0, self._UpdateServo)
        self.desired_state_output = self.DeclareStateOutputPort("desired_state", self._desired)
        self.joint_targets_output = self.DeclareStateOutputPort("joint_targets", self._targets)
        """The 50 Hz joint targets (plan + feedforward), without the physics-rate stiffness term."""
        self.assist_output = self.DeclareStateOutputPort("assist", self._assist)
        self.pelvis_wrench_output = self.DeclareAbstractOutputPort(
            "pelvis_wrench",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce(), ExternallyAppliedSpatialForce()]),
            self._CalcWrench,
            prerequisites_of_calc={self.discrete_state_ticket(self._assist)},
        )

    def impulses(self, context: Context) -> tuple[float, float]:
        """The assist's force impulse (N s) and torque impulse (N m s) so far."""
        a = context.get_discrete_state(self._assist).value()
        return float(a[6]), float(a[7])

    def _CalcWrench(self, context: Context, output: AbstractValue) -> None:
        a = context.get_discrete_state(self._assist).value()
        pelvis, torso = self._wrench  # set_value copies them into the output
        # (torque, force) of each: on the pelvis the yaw torque and the force less the couple's half, on the torso that half
        v = np.concatenate((a[11:14], a[0:3] - a[8:11], self._zero3, a[8:11]))
        pelvis.F_Bq_W = SpatialForce(v[:6])
        torso.F_Bq_W = SpatialForce(v[6:])
        output.set_value(self._wrench)

    def command(self, context: Context) -> AssistCommand:
        """The command for the plan in ``context`` at its time (what the next 50 Hz update stores)."""
        plan = expect(self.plan_input.Eval(context), Plan, "plan")
        objects = expect(self.objects_input.Eval(context), ObjectStates, "objects")
        return self.controller(plan.reference, plan.frame(control_tick(context.get_time())), objects)

    @timed_callback
    def _Update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        cmd = self.command(context)
        packed = np.concatenate([pack_joint_command(cmd), cmd.pelvis, [context.get_time()]])
        discrete_state.get_mutable_vector(self._command).SetFromVector(packed)
        discrete_state.get_mutable_vector(self._targets).SetFromVector(cmd.joint_targets)
        discrete_state.get_mutable_vector(self._started).SetFromVector([1.0])
        return EventStatus.Succeeded()

    @timed_callback
    def _UpdateServo(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        f0, f1, f2, t0, t1, t2, impulse_f, impulse_t = context.get_discrete_state(self._assist).value()[:8].tolist()
        # The wrench just ending was held for one physics step: add its norm x 5 ms to the impulses.
        impulse_f += sqrt(f0 * f0 + f1 * f1 + f2 * f2) * PHYSICS_TIME_STEP_S
        impulse_t += sqrt(t0 * t0 + t1 * t1 + t2 * t2) * PHYSICS_TIME_STEP_S
        if context.get_discrete_state(self._started).value()[0] > 0.5:  # nothing to track before the first tick
            command = context.get_discrete_state(self._command).value()
            n = 4 * g1.NUM_JOINTS
            elapsed = context.get_time() - command[-1]
            x = self.plant_state_input.Eval(context)
            state = self._adapter.from_vectors(x[: self._nq], x[self._nq :])
            desired = np.empty(2 * g1.NUM_JOINTS)
            desired[: g1.NUM_JOINTS] = joint_servo_targets(command[:n], elapsed, state.joint_positions, self.gains)
            desired[g1.NUM_JOINTS :] = command[2 * g1.NUM_JOINTS : 3 * g1.NUM_JOINTS]
            discrete_state.get_mutable_vector(self._desired).SetFromVector(desired)
            torso = self.body_poses_input.Eval(context)[self._torso_row].translation()
            w = pelvis_wrench(
                command[n : n + 13],
                elapsed,
                state.base_position,
                state.base_quaternion,
                state.base_linear_velocity,
                state.base_angular_velocity,
                torso,
                self.gains,
            )
            # force, torque, the two impulses, couple force, yaw torque
            a = np.concatenate((w.force, w.torque, (impulse_f, impulse_t), w.couple_force, w.yaw_torque))
        else:
            a = np.zeros(ASSIST_SIZE)
            a[6], a[7] = impulse_f, impulse_t
        discrete_state.get_mutable_vector(self._assist).SetFromVector(a)
        return EventStatus.Succeeded()
