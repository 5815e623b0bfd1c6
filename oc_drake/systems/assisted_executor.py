"""`AssistedExecutor`: joint PD on the plan with static feedforward, plus a bounded pelvis wrench (the assist)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, EventStatus

from oc_drake.assist import AssistCommand, AssistedController, AssistGains, AssistOutput, ServoCommand, servo_step
from oc_drake.models import g1
from oc_drake.plan import Plan
from oc_drake.state import ObjectStates
from oc_drake.systems.assist_servo import AssistServo
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S, PHYSICS_TIME_STEP_S

ASSIST_SIZE = AssistOutput.SIZE
"""Length of the ``assist`` output, an `oc_drake.assist.AssistOutput` in its flat form."""


class AssistedExecutor(AssistServo):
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
        - assist
        - pelvis_wrench

    Two periodic updates:

    - every 20 ms (the control tick): the command for the plan's frame of the tick: joint
      targets with the static feedforward, the plan's joint velocities, the pelvis target;
    - every 5 ms (the physics step), from the plant state: `oc_drake.assist.servo_step`, the PD
      desired state (58: `oc_drake.assist.joint_servo_targets`, then the plan's joint
      velocities) and the clipped pelvis wrench. The pelvis alone is light and the wrists are lighter, so an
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
        half_extents: object name -> its bounding box's half extents, m (which palms hold it, `AssistedController`).
        support_friction: the floor's friction (the force a push needs, `AssistedController`).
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
        half_extents: dict[str, tuple[float, float, float]],
        support_friction: float,
        initial_positions: np.ndarray,
        gains: AssistGains | None = None,
    ) -> None:
        super().__init__()
        self.controller = AssistedController(
            masses, frictions, gains, half_extents=half_extents, support_friction=support_friction
        )
        self.gains = self.controller.gains
        self._DeclareServo(plant, robot)
        self.plan_input = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self.objects_input = self.DeclareAbstractInputPort("objects", AbstractValue.Make(None))
        self.plant_state_input = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self.body_poses_input = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        initial = np.concatenate([np.asarray(initial_positions, dtype=float), np.zeros(g1.NUM_JOINTS)])
        self._desired = self.DeclareDiscreteState(BasicVector(initial))
        self._targets = self.DeclareDiscreteState(BasicVector(initial[: g1.NUM_JOINTS]))
        self._palm_offsets = self.DeclareDiscreteState(g1.NUM_JOINTS)
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.DeclarePeriodicDiscreteUpdateEvent(PHYSICS_TIME_STEP_S, 0.0, self._UpdateServo)
        self.desired_state_output = self.DeclareStateOutputPort("desired_state", self._desired)
        self.joint_targets_output = self.DeclareStateOutputPort("joint_targets", self._targets)
        """The 50 Hz joint targets (plan + feedforward), without the physics-rate stiffness term."""
        self.assist_output = self.DeclareStateOutputPort("assist", self._assist)
        self._DeclareWrenchOutput()

    def command(self, context: Context) -> AssistCommand:
        """The command for the plan in ``context`` at its time (the next 50 Hz update stores it with the palm offsets added)."""
        plan, objects, k = self._inputs(context)
        return self.controller(plan.reference, k, objects)

    def _inputs(self, context: Context) -> tuple[Plan, ObjectStates, int]:
        """The plan, the objects' states and the plan's frame at the context's tick."""
        plan = expect(self.plan_input.Eval(context), Plan, "plan")
        objects = expect(self.objects_input.Eval(context), ObjectStates, "objects")
        return plan, objects, plan.frame(control_tick(context.get_time()))

    def palm_offsets(self, context: Context) -> np.ndarray:
        """(29,) the arm targets' offsets that servo the palms in a grasp (`AssistedController.palm_offsets`), rad."""
        return np.array(context.get_discrete_state(self._palm_offsets).get_value())

    @timed_callback
    def _Update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        plan, objects, k = self._inputs(context)
        cmd = self.controller(plan.reference, k, objects)
        state, _ = self._ServoInputs(context, self.plant_state_input, self.body_poses_input)
        offsets = self.controller.palm_offsets(plan.reference, k, state, self.palm_offsets(context))
        discrete_state.get_mutable_vector(self._palm_offsets).SetFromVector(offsets)
        cmd = replace(cmd, joint_targets=cmd.joint_targets + offsets)
        servo = ServoCommand.from_command(cmd, context.get_time())
        discrete_state.get_mutable_vector(self._command).SetFromVector(servo.to_vector())
        discrete_state.get_mutable_vector(self._targets).SetFromVector(cmd.joint_targets)
        discrete_state.get_mutable_vector(self._started).SetFromVector([1.0])
        return EventStatus.Succeeded()

    @timed_callback
    def _UpdateServo(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        state, torso = self._ServoInputs(context, self.plant_state_input, self.body_poses_input)
        desired, assist = servo_step(
            self.servo_command(context), context.get_time(), state, torso, self.assist(context), self.gains
        )
        if desired is not None:  # None before the first tick: the desired state holds its initial value
            discrete_state.get_mutable_vector(self._desired).SetFromVector(desired)
        discrete_state.get_mutable_vector(self._assist).SetFromVector(assist.to_vector())
        return EventStatus.Succeeded()
