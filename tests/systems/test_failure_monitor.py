"""FailureMonitorSystem: port contract, update = core, 50 Hz hold, reset on a new plan, reset repeatability."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantValueSource

from oc_drake.models import g1
from oc_drake.monitor import MonitorConfig, MonitorState, monitor_step
from oc_drake.plan import Plan
from oc_drake.reference import Keyframe, Phase, build_reference, hold_reference
from oc_drake.spatial import yaw_quaternion
from oc_drake.state import ObjectStates
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.failure_monitor import FailureMonitorSystem

Q0 = g1.NOMINAL_POSES["knees_bent"]
STAND = (False, False, True, True)
HOLD = (True, True, True, True)
BOX = np.array([0.6, 0.0, 0.4])


def _pose(p, yaw: float = 0.0) -> np.ndarray:
    return np.concatenate([np.asarray(p, dtype=np.float64), yaw_quaternion(yaw)])


def _kf(box=BOX, x: float = 0.0) -> Keyframe:
    return Keyframe(np.array([x, 0.0, 0.757]), yaw_quaternion(0.0), Q0, _pose(box)[None])


def _lift_plan(start_tick: int = 0) -> Plan:
    """Approach (box still, hands off), then lift the box 0.3 m with both hands."""
    ref = build_reference(
        _kf(),
        [Phase("approach", _kf(x=0.05), STAND, duration_s=0.2), Phase("lift", _kf(BOX + [0.0, 0.0, 0.3], x=0.05), HOLD)],
        object_names=("box",),
    )
    return Plan(ref, start_tick)


def _held_plan(start_tick: int = 0) -> Plan:
    return Plan(hold_reference(_kf(), 50, contacts=HOLD, object_names=("box",)), start_tick)


def _objects(box_pose: np.ndarray) -> ObjectStates:
    """The box at ``box_pose`` plus a chair the plan does not mention (so lookup by name matters)."""
    return ObjectStates(("chair", "box"), np.array([_pose([2.0, 2.0, 0.0], 1.0), box_pose]), np.zeros((2, 6)))


def _fixed(system: FailureMonitorSystem, plan, objects):
    context = system.CreateDefaultContext()
    system.plan_input.FixValue(context, AbstractValue.Make(plan))
    system.objects_input.FixValue(context, AbstractValue.Make(objects))
    return context


def _outputs(system, context) -> tuple[float, float]:
    return float(system.deviation_output.Eval(context)[0]), float(system.replan_request_output.Eval(context)[0])


def _tick(system, context, tick: int) -> None:
    """Apply the periodic update at ``tick`` to ``context`` by hand."""
    context.SetTime(tick * 0.02)
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))


def test_ports_config_and_period():
    # Names, order, feedthrough, hold and reset: tests/systems/test_conformance.py.
    system = FailureMonitorSystem()
    assert system.deviation_output.size() == 1 and system.replan_request_output.size() == 1
    assert system.plan_input is system.GetInputPort("plan") and system.objects_input is system.GetInputPort("objects")
    assert system.config == MonitorConfig()
    attribute = system.GetUniquePeriodicDiscreteUpdateAttribute()
    assert (attribute.period_sec(), attribute.offset_sec()) == (0.02, 0.0)
    context = system.CreateDefaultContext()
    assert _outputs(system, context) == (0.0, 0.0)


def test_constructor_is_keyword_only_and_validates():
    with pytest.raises(TypeError):
        FailureMonitorSystem(MonitorConfig())  # type: ignore[misc]
    with pytest.raises(ValueError, match="MonitorConfig.debounce_ticks"):
        FailureMonitorSystem(config=MonitorConfig(debounce_ticks=0))


def test_update_equals_the_core():
    config = MonitorConfig(threshold=0.1, yaw_weight=0.5, debounce_ticks=2)
    system = FailureMonitorSystem(config=config)
    plan = _lift_plan(start_tick=3)
    observed = _pose(BOX + [0.02, -0.05, 0.1], 0.3)
    context = _fixed(system, plan, _objects(observed))
    seen = set()
    for t in (0.0, 0.1, 0.34, 0.6, 0.8, 1.2, 10.0):
        for count in (0, 1, 5):
            context.SetDiscreteState(2, [count, 3.0])  # the same plan as last tick: the count carries over
            context.SetTime(t)
            values = system.EvalUniquePeriodicDiscreteUpdate(context)
            expected = monitor_step(config, MonitorState(count), plan.reference, control_tick(t) - 3, observed[None])
            assert values.get_vector(0).CopyToVector()[0] == expected.deviation
            assert values.get_vector(1).CopyToVector()[0] == (1.0 if expected.request else 0.0)
            np.testing.assert_array_equal(values.get_vector(2).CopyToVector(), [expected.consecutive_ticks, 3.0])
            seen.add((expected.request, expected.consecutive_ticks > 0))
    # the sweep went through every side of the rule: unwatched, counting, requesting
    assert seen == {(False, False), (False, True), (True, True)}


def test_missing_object_names_it():
    system = FailureMonitorSystem()
    context = _fixed(system, _held_plan(), ObjectStates(("chair",), np.array([_pose([2.0, 2.0, 0.0])]), np.zeros((1, 6))))
    with pytest.raises(KeyError, match="'box'"):
        system.EvalUniquePeriodicDiscreteUpdate(context)


def test_wrong_payload_names_the_port():
    system = FailureMonitorSystem()
    context = _fixed(system, _objects(_pose(BOX)), _objects(_pose(BOX)))
    with pytest.raises(TypeError, match="input port 'plan': expected a Plan, got ObjectStates"):
        system.EvalUniquePeriodicDiscreteUpdate(context)
    context = _fixed(system, _held_plan(), _held_plan())
    with pytest.raises(TypeError, match="input port 'objects': expected a ObjectStates, got Plan"):
        system.EvalUniquePeriodicDiscreteUpdate(context)
    context = _fixed(system, _held_plan(), None)
    with pytest.raises(TypeError, match="input port 'objects'.*got NoneType"):
        system.EvalUniquePeriodicDiscreteUpdate(context)


def test_a_new_plan_restarts_the_count():
    system = FailureMonitorSystem()
    displaced = _objects(_pose(BOX + [0.0, 0.0, -0.3]))  # dropped: 0.3 m under the hands
    context = _fixed(system, _held_plan(start_tick=0), displaced)
    requests = []
    for tick in range(3):
        _tick(system, context, tick)
        requests.append(_outputs(system, context)[1])
    assert requests == [0.0, 0.0, 1.0] and system.consecutive_ticks(context) == 3
    _tick(system, context, 3)  # the same plan: the request holds
    assert _outputs(system, context)[1] == 1.0 and system.consecutive_ticks(context) == 4
    # the replanner installs a new plan at tick 4; the box is still off it
    system.plan_input.FixValue(context, AbstractValue.Make(_held_plan(start_tick=4)))
    counts, requests = [], []
    for tick in range(4, 8):
        _tick(system, context, tick)
        counts.append(system.consecutive_ticks(context))
        requests.append(_outputs(system, context)[1])
    assert counts == [1, 2, 3, 4] and requests == [0.0, 0.0, 1.0, 1.0]
    # a new plan under which the box is where it should be: no request, count 0
    system.objects_input.FixValue(context, AbstractValue.Make(_objects(_pose(BOX))))
    system.plan_input.FixValue(context, AbstractValue.Make(_held_plan(start_tick=8)))
    _tick(system, context, 8)
    assert _outputs(system, context) == (0.0, 0.0) and system.consecutive_ticks(context) == 0


class _DroppedBox(LeafSystem):
    """The box where the lift plan starts it, then, from ``drop_s``, lying 0.2 m lower."""

    def __init__(self, drop_s: float) -> None:
        super().__init__()
        self.drop_s = drop_s
        self.DeclareAbstractOutputPort("objects", lambda: AbstractValue.Make(_objects(_pose(BOX))), self._calc)

    def _calc(self, context, value) -> None:
        box = BOX if context.get_time() < self.drop_s - 1e-9 else BOX + [0.0, 0.0, -0.2]
        value.set_value(_objects(_pose(box)))


def _diagram(drop_s: float = 0.3):
    b = DiagramBuilder()
    plan = b.AddSystem(ConstantValueSource(AbstractValue.Make(_lift_plan())))
    objects = b.AddSystem(_DroppedBox(drop_s))
    monitor = b.AddSystem(FailureMonitorSystem())
    b.Connect(plan.get_output_port(), monitor.plan_input)
    b.Connect(objects.get_output_port(), monitor.objects_input)
    diagram = b.Build()
    return diagram, Simulator(diagram), monitor


def _sample(simulator, monitor, until: float, step: float):
    context = simulator.get_mutable_context()
    monitor_context = monitor.GetMyContextFromRoot(context)
    times, values = [], []
    t = context.get_time()
    while t < until - 1e-12:
        t = round(t + step, 10)
        simulator.AdvanceTo(t)
        times.append(t)
        values.append(_outputs(monitor, monitor_context))
    return np.array(times), np.array(values)


def _core_run(plan: Plan, drop_s: float, ticks: int) -> list[MonitorState]:
    state, states = MonitorState(), []
    for k in range(ticks):
        box = BOX if k * 0.02 < drop_s - 1e-9 else BOX + [0.0, 0.0, -0.2]
        state = monitor_step(MonitorConfig(), state, plan.reference, plan.frame(k), _pose(box)[None])
        states.append(state)
    return states


def test_outputs_change_at_ticks_and_hold_the_cores_state_between_them():
    diagram, simulator, monitor = _diagram(drop_s=0.3)
    simulator.Initialize()
    times, values = _sample(simulator, monitor, 1.0, 0.005)
    changed = np.flatnonzero(np.any(np.diff(values, axis=0) != 0, axis=1)) + 1
    assert len(changed) >= 20  # the lift moves the plan away from the dropped box every tick
    for i in changed:
        tick_time = np.floor(times[i] / 0.02 + 1e-9) * 0.02
        assert times[i - 1] < tick_time + 1e-9 <= times[i] + 1e-9, times[i]
    # between ticks k and k + 1 the outputs are the core's state after tick k
    states = _core_run(_lift_plan(), 0.3, 50)
    for t, (deviation, request) in zip(times, values, strict=True):
        if abs(t / 0.02 - round(t / 0.02)) > 1e-6:  # strictly between two ticks
            s = states[int(np.floor(t / 0.02))]
            assert deviation == s.deviation and request == (1.0 if s.request else 0.0), t
    assert values[:, 1].max() == 1.0
    # until the lift starts (and the box drops), the box sits at its planned pose: no deviation, no request
    lift = int(np.flatnonzero(_lift_plan().reference.contacts[:, 0])[0])
    before = times < min(0.3, lift * 0.02) - 1e-9
    assert before.sum() >= 40 and np.all(values[before] == 0.0)
