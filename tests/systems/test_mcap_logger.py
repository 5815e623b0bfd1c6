"""McapLogger: port contract, 50 Hz publishes, unconnected ports skipped, events once each, reset safety, a failed run's log."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, DiagramBuilder, EventStatus, LeafSystem, State
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from oc_drake.contact_flow import FLOW_SIZE
from oc_drake.logs import TruncatedLogWarning, read_run_log, read_topic
from oc_drake.models import g1
from oc_drake.observation import body_poses_from_state
from oc_drake.state import ObjectStates, RobotSnapshot, RobotState
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.mcap_logger import McapLogger

TIMES = np.arange(6) * 0.02


@dataclass(frozen=True)
class _Status:
    events: tuple[tuple[int, str], ...] = ()


class _StatusSource(LeafSystem):
    """Like CfGenSystem: an event at initialization, then 1 event per tick and 2 every third tick (50 Hz updates)."""

    def __init__(self) -> None:
        super().__init__()
        self._status = self.DeclareAbstractState(AbstractValue.Make(_Status()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Init)
        self.DeclarePeriodicUnrestrictedUpdateEvent(0.02, 0.0, self._Update)
        self.status_output = self.DeclareStateOutputPort("status", self._status)

    def status(self, context: Context) -> _Status:
        return context.get_abstract_state(int(self._status)).get_value()

    def _Init(self, context: Context, state: State) -> EventStatus:
        state.get_mutable_abstract_state(int(self._status)).set_value(_Status(((0, "plan: stage 0"),)))
        return EventStatus.Succeeded()

    def _Update(self, context: Context, state: State) -> EventStatus:
        tick = control_tick(context.get_time())
        new = ((tick, f"tick {tick}"),) + (((tick, f"tick {tick} again"),) if tick % 3 == 0 else ())
        state.get_mutable_abstract_state(int(self._status)).set_value(_Status(self.status(context).events + new))
        return EventStatus.Succeeded()


def _snapshot() -> RobotSnapshot:
    state = RobotState.standing(base_position=np.array([0.1, -0.2, 0.75]))
    return RobotSnapshot(state, body_poses_from_state(state))


OBJECTS = ObjectStates(("box",), np.array([[1.0, 0.5, 0.25, 1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 6)))
FLOW = np.linspace(-1.0, 1.0, FLOW_SIZE)
ACTION = np.linspace(0.0, 0.3, g1.NUM_JOINTS)


def _diagram(path, *, connect: set[str]):
    b = DiagramBuilder()
    logger = b.AddSystem(McapLogger(path=path))
    sources = {
        "robot": lambda: b.AddSystem(ConstantValueSource(AbstractValue.Make(_snapshot()))).get_output_port(),
        "objects": lambda: b.AddSystem(ConstantValueSource(AbstractValue.Make(OBJECTS))).get_output_port(),
        "contact_flow": lambda: b.AddSystem(ConstantVectorSource(FLOW)).get_output_port(),
        "action": lambda: b.AddSystem(ConstantVectorSource(ACTION)).get_output_port(),
        "deviation": lambda: b.AddSystem(ConstantVectorSource([0.125, 1.0])).get_output_port(),
    }
    status = None
    for name, make in sources.items():
        if name in connect:
            b.Connect(make(), logger.GetInputPort(name))
    if "status" in connect:
        status = b.AddSystem(_StatusSource())
        b.Connect(status.status_output, logger.status_input)
    diagram = b.Build()
    return diagram, logger, status


def test_port_contract(tmp_path):
    logger = McapLogger(path=tmp_path / "x.mcap")
    names = [logger.get_input_port(i).get_name() for i in range(logger.num_input_ports())]
    assert names == ["robot", "objects", "status", "contact_flow", "action", "deviation"]
    assert logger.contact_flow_input.size() == 539
    assert logger.action_input.size() == 29
    assert logger.deviation_input.size() == 2
    assert logger.num_output_ports() == 0
    assert not logger.HasAnyDirectFeedthrough()
    with pytest.raises(ValueError, match="period_s"):
        McapLogger(path=tmp_path / "y.mcap", period_s=0.0)
    with pytest.raises(TypeError):
        McapLogger(tmp_path / "z.mcap")  # type: ignore[misc]


def test_a_run_writes_every_topic_at_50hz(tmp_path):
    path = tmp_path / "run.mcap"
    diagram, logger, status = _diagram(path, connect={"robot", "objects", "status", "contact_flow", "action", "deviation"})
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.1)
    logger.close()
    log = read_run_log(path)
    for series in (log.robot, log.objects, log.contact_flow, log.action, log.deviation):
        np.testing.assert_allclose(series.time, TIMES, rtol=0, atol=1e-12)
    snap = _snapshot()
    np.testing.assert_array_equal(log.robot.joint_positions, np.tile(snap.state.joint_positions, (6, 1)))
    np.testing.assert_array_equal(log.robot.base_position, np.tile(snap.state.base_position, (6, 1)))
    assert log.objects.names == ("box",)
    np.testing.assert_array_equal(log.objects.poses, np.tile(OBJECTS.poses, (6, 1, 1)))
    np.testing.assert_array_equal(log.contact_flow.values, np.tile(FLOW.astype(np.float32), (6, 1)))  # written in float32
    np.testing.assert_array_equal(log.action.values, np.tile(ACTION, (6, 1)))
    np.testing.assert_array_equal(log.deviation.deviation, np.full(6, 0.125))
    assert log.deviation.replan_request.all()
    assert (
        len(read_topic(path, "/tf")) == len(read_topic(path, "/objects")) == 6
    )  # the robot's and the objects' transforms, per publish

    # Every event of the status the last publish saw is written exactly once, in order,
    # at the first publish after it appeared.
    events = status.status(status.GetMyContextFromRoot(simulator.get_context())).events
    assert len(events) == 1 + 5 + 2  # init, ticks 0..4 (the t = 0.1 update runs in the next step), ticks 0 and 3 doubled
    assert [(tick, text) for _, tick, text in log.events] == list(events)
    assert len({text for _, _, text in log.events}) == len(log.events)
    times = {text: t for t, _, text in log.events}
    assert times["plan: stage 0"] == 0.0
    for tick in range(5):
        assert times[f"tick {tick}"] == pytest.approx(0.02 * (tick + 1), abs=1e-12)
    assert times["tick 0 again"] == pytest.approx(0.02, abs=1e-12)
    assert times["tick 3 again"] == pytest.approx(0.08, abs=1e-12)
    context = logger.GetMyContextFromRoot(simulator.get_context())
    assert logger.events_logged(context) == 1 + 4 + 2  # the count stored by the update at t = 0.08 (ticks 0..3)


def test_unconnected_ports_are_skipped(tmp_path):
    path = tmp_path / "flow_only.mcap"
    diagram, logger, _ = _diagram(path, connect={"contact_flow"})
    Simulator(diagram).AdvanceTo(0.1)
    logger.close()
    log = read_run_log(path)
    np.testing.assert_allclose(log.contact_flow.time, TIMES, rtol=0, atol=1e-12)
    assert log.robot.time.shape == (0,) and log.robot.joint_positions.shape == (0, 29)
    assert log.objects.poses.shape == (0, 0, 7)
    assert log.action.values.shape == (0, 29)
    assert log.deviation.time.shape == (0,)
    assert log.events == ()
    assert read_topic(path, "/tf") == []


def test_reset_from_a_clone_raises_and_keeps_the_first_run(tmp_path):
    path = tmp_path / "reset.mcap"
    diagram, logger, _ = _diagram(path, connect={"action", "status"})
    simulator = Simulator(diagram)
    initial = simulator.get_context().Clone()
    simulator.AdvanceTo(0.1)
    simulator.get_mutable_context().SetTimeStateAndParametersFrom(initial)
    with pytest.raises(RuntimeError, match="new McapLogger"):
        simulator.Initialize()
    logger.close()
    logger.close()  # idempotent
    log = read_run_log(path)
    np.testing.assert_allclose(log.action.time, TIMES, rtol=0, atol=1e-12)
    assert len(log.events) == 8
    with pytest.raises(RuntimeError, match="after close"):
        simulator.AdvanceTo(0.2)


def test_wrong_payload_names_the_port(tmp_path):
    logger = McapLogger(path=tmp_path / "bad.mcap")
    context = logger.CreateDefaultContext()
    logger.robot_input.FixValue(context, AbstractValue.Make(OBJECTS))
    with pytest.raises(TypeError, match="input port 'robot': expected a RobotSnapshot, got ObjectStates"):
        Simulator(logger, context).Initialize()
    context = logger.CreateDefaultContext()
    context.SetTime(1.0)
    logger.status_input.FixValue(context, AbstractValue.Make(3))
    with pytest.raises(TypeError, match="input port 'status'"):
        Simulator(logger, context).Initialize()
    logger.close()


def test_close_without_a_publish_writes_an_empty_log(tmp_path):
    path = tmp_path / "never.mcap"
    logger = McapLogger(path=path)
    assert not path.exists()  # opened lazily
    logger.close()
    assert read_run_log(path).events == ()


class _FailsAt(LeafSystem):
    """A 50 Hz update that raises once the time reaches ``t_fail``, like a system failing inside a run."""

    def __init__(self, t_fail: float) -> None:
        super().__init__()
        self.t_fail = t_fail
        self.DeclarePeriodicUnrestrictedUpdateEvent(0.02, 0.0, self._Update)

    def _Update(self, context: Context, state: State) -> EventStatus:
        if context.get_time() >= self.t_fail - 1e-9:
            raise RuntimeError(f"failed at t = {context.get_time()}")
        return EventStatus.Succeeded()


def test_a_simulation_stopped_by_an_exception_still_closes_to_a_complete_log(tmp_path):
    path = tmp_path / "failed.mcap"
    b = DiagramBuilder()
    logger = b.AddSystem(McapLogger(path=path))
    b.Connect(b.AddSystem(ConstantVectorSource(ACTION)).get_output_port(), logger.action_input)
    b.AddSystem(_FailsAt(0.06))
    simulator = Simulator(b.Build())
    with pytest.raises(RuntimeError, match="failed at t = 0.06"):
        simulator.AdvanceTo(0.1)
    logger.close()
    with warnings.catch_warnings():
        warnings.simplefilter("error", TruncatedLogWarning)
        log = read_run_log(path)
    assert not log.truncated
    # The publish at a time runs before the updates of that time: t = 0.06 is written, the failing update follows it.
    np.testing.assert_allclose(log.action.time, TIMES[:4], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(log.action.values, np.tile(ACTION, (4, 1)))
