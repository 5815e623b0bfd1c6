"""`PolicyExecutor`: the CF-Track policy in the diagram, from a policy file (ONNX, run by ONNX Runtime)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, EventStatus, LeafSystem, State

from oc_drake.actions import ACTION_MODES, active_object_pose, joint_targets, uses_reference
from oc_drake.assist import DEFAULT_SUPPORT_FRICTION, AssistedController
from oc_drake.errors import InvalidPolicyError
from oc_drake.models import g1
from oc_drake.observation import (
    FRAME_OBS_SIZE,
    HISTORY,
    frame_observation,
    initial_history,
    policy_observation,
    push_history,
    residual_extras,
)
from oc_drake.plan import Plan
from oc_drake.policy.metadata import check_matches, executor_metadata
from oc_drake.policy.onnx_policy import OnnxPolicy, load_policy
from oc_drake.standing import state_balance_torques
from oc_drake.state import ObjectStates, RobotSnapshot
from oc_drake.systems.contact_flow_sampler import control_tick, plan_flow
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S


def load_executor_policy(path: Path | str) -> OnnxPolicy:
    """Load a policy file the executor runs, in either action mode (`executor_metadata` of the file's mode).

    Raises:
        InvalidPolicyError: as `oc_drake.policy.onnx_policy.load_policy`; a file in neither mode's
            layout is refused against the layout of the mode it names.
    """
    for mode in ACTION_MODES:
        try:
            return load_policy(path, expected=executor_metadata(mode))
        except InvalidPolicyError as e:
            if e.field != "metadata.action_mode" or mode == ACTION_MODES[-1]:  # check_matches compares the mode first
                raise
    raise AssertionError("unreachable")


class PolicyExecutor(LeafSystem):
    """Runs the policy at 50 Hz on the contact flow and the observation history; outputs PD targets.

    .. pydrake_system::

        name: PolicyExecutor
        input_ports:
        - robot
        - objects
        - plan
        output_ports:
        - desired_state
        - action

    At each tick k the observation is the training env's at tick k: the contact flow of the
    plan's frame for tick k in the torso-yaw frame of ``robot`` at the tick
    (`oc_drake.systems.contact_flow_sampler.plan_flow`, the sampler's core, called here), then the
    history with the frame of ``robot``, ``objects`` and the last action pushed in; `observation`
    returns it. The tick's update is a periodic unrestricted update (t = 0, 0.02, ...): Drake runs
    the unrestricted updates of a time (this one, CF-Gen's and the plant's step) together from
    the state at that time, then the discrete ones from what they wrote. So the executor reads the
    robot and the objects at the tick, before the plant's step, and the plan CF-Gen held before
    the tick (the env's observation: the state at tick k, the reference of the episode); a
    discrete update there would read the plant one step (5 ms) later, and the sampler's state
    would still hold tick k - 1's flow. The plant's step at the tick applies the previous desired
    state, as the env's first physics step after a tick does.

    Discrete state (written by that update): the history (5 x 138, newest first), the last action
    (29), the PD desired state (58: the action's joint targets, then zero velocities) and a flag
    set at the first update, which fills the history with its first frame. ``desired_state`` and
    ``action`` are state outputs (held between ticks, no direct feedthrough).

    The action mode is the policy file's (`oc_drake.actions.joint_targets`):

    - ``absolute``: the targets are the nominal pose plus the scaled action.
    - ``residual``: at each tick, with ``k`` the frame of the tick in the plan (``plan``, CF-Gen's
      `Plan`), the observation gains `oc_drake.observation.residual_extras` of the reference at
      ``k`` and the targets are the reference's joints at ``k`` plus the static feedforward
      (`oc_drake.assist.AssistedController` of frame ``k``, its ``feedforward``: what the training
      env's `train.env.episodes.ReferenceTrack` computes, without object states) over ``kp`` plus
      the scaled action.

    The policy runs in ONNX Runtime on the CPU, one thread. Its file's metadata must match
    `oc_drake.policy.metadata.executor_metadata` of its mode (joint order, observation layout, the
    G1's gains, 50 Hz), or loading it raises `InvalidPolicyError`.

    Args:
        checkpoint: a policy file (``.onnx``, `oc_drake.policy.model.export_onnx`), or one already loaded.
        half_extents: object name -> (3,) bounding-box half extents, m.
        active_object: the object whose state the observation carries (``None``: no object).
        masses: object name -> kg, the objects the hands may hold (the residual feedforward's grip).
        frictions: object name -> Coulomb friction coefficient (the same).
        support_friction: the floor's friction (the same: the force a push needs).
    """

    def __init__(
        self,
        *,
        checkpoint: Path | OnnxPolicy,
        half_extents: dict[str, np.ndarray],
        active_object: str | None,
        masses: dict[str, float] | None = None,
        frictions: dict[str, float] | None = None,
        support_friction: float = DEFAULT_SUPPORT_FRICTION,
    ) -> None:
        super().__init__()
        if isinstance(checkpoint, OnnxPolicy):
            check_matches(checkpoint.metadata, executor_metadata(checkpoint.metadata.action_mode))
            self._policy = checkpoint
        else:
            self._policy = load_executor_policy(checkpoint)
        self.action_mode = self._policy.metadata.action_mode
        masses = dict(masses or {})
        self._controller = AssistedController(
            masses,
            dict(frictions or {}),
            half_extents={k: tuple(v) for k, v in half_extents.items() if k in masses},
            support_friction=support_friction,
        )
        self._half = {k: np.asarray(v, dtype=float) for k, v in half_extents.items()}
        self._active = active_object
        self.robot_input = self.DeclareAbstractInputPort("robot", AbstractValue.Make(None))
        self.objects_input = self.DeclareAbstractInputPort("objects", AbstractValue.Make(None))
        self.plan_input = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self._history = self.DeclareDiscreteState(HISTORY * FRAME_OBS_SIZE)
        self._action = self.DeclareDiscreteState(g1.NUM_JOINTS)
        nominal = np.concatenate([g1.NOMINAL_POSES[g1.DEFAULT_POSE], np.zeros(g1.NUM_JOINTS)])
        self._desired = self.DeclareDiscreteState(BasicVector(nominal))
        self._started = self.DeclareDiscreteState(1)
        self.DeclarePeriodicUnrestrictedUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.desired_state_output = self.DeclareStateOutputPort("desired_state", self._desired)
        self.action_output = self.DeclareStateOutputPort("action", self._action)

    def history(self, context: Context) -> np.ndarray:
        """(5, 138) the observation history in ``context`` (newest first)."""
        return context.get_discrete_state(self._history).value().reshape(HISTORY, FRAME_OBS_SIZE).copy()

    def observation(self, context: Context) -> np.ndarray:
        """(1229,) or, residual, (1548,) the observation the update at ``context``'s time gives the policy, float64."""
        return self._observe(context)[0]

    def _observe(self, context: Context) -> tuple[np.ndarray, np.ndarray, Plan, int]:
        """The observation, the new history (5, 138), the plan and the plan's frame of the tick."""
        robot = expect(self.robot_input.Eval(context), RobotSnapshot, "robot")
        objects = expect(self.objects_input.Eval(context), ObjectStates, "objects")
        plan = expect(self.plan_input.Eval(context), Plan, "plan")
        tick = control_tick(context.get_time())
        last = context.get_discrete_state(self._action).value()
        frame = frame_observation(robot.state, robot.bodies, active_object_pose(objects, self._active, self._half), last)
        if context.get_discrete_state(self._started).value()[0] < 0.5:
            history = initial_history(frame)
        else:
            history = push_history(self.history(context), frame)
        obs = policy_observation(plan_flow(plan, robot, tick), history)
        k = plan.frame(tick)
        if uses_reference(self.action_mode):
            obs = np.concatenate([obs, residual_extras(plan.reference.joint_positions, k)])
        return obs, history, plan, k

    @timed_callback
    def _Update(self, context: Context, state: State) -> EventStatus:
        obs, history, plan, k = self._observe(context)
        action = self._policy(obs)
        if uses_reference(self.action_mode):
            reference = plan.reference
            frame = min(max(k, 0), reference.num_frames - 1)
            command = self._controller(reference, k)
            feedforward = command.feedforward
            if self.action_mode == "balanced":
                robot = expect(self.robot_input.Eval(context), RobotSnapshot, "robot")
                balance = state_balance_torques(
                    robot.state,
                    command.pelvis,
                    reference.joint_positions[frame],
                    reference.contacts[frame, 2:4],
                    robot.bodies.positions[3:5],
                    reference.body_positions[frame, 3:5],
                )
                feedforward = feedforward + balance[0]
            targets = joint_targets(
                action, self.action_mode, reference_positions=reference.joint_positions[frame], feedforward=feedforward
            )
        else:
            targets = joint_targets(action, "absolute")
        discrete = state.get_mutable_discrete_state()
        discrete.get_mutable_vector(self._history).SetFromVector(history.ravel())
        discrete.get_mutable_vector(self._action).SetFromVector(action)
        discrete.get_mutable_vector(self._desired).SetFromVector(np.concatenate([targets, np.zeros(g1.NUM_JOINTS)]))
        discrete.get_mutable_vector(self._started).SetFromVector([1.0])
        return EventStatus.Succeeded()
