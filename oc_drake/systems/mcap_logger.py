"""`McapLogger`: the diagram's run log, written at 50 Hz to an MCAP file (`oc_drake.logs`)."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, EventStatus, LeafSystem, State

from oc_drake.contact_flow import FLOW_SIZE
from oc_drake.logs import RunLogWriter
from oc_drake.models import g1
from oc_drake.state import ObjectStates, RobotSnapshot
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S


class McapLogger(LeafSystem):
    """Writes the run to an MCAP file every ``period_s`` (t = 0, ``period_s``, ...), for Foxglove.

    .. pydrake_system::

        name: McapLogger
        input_ports:
        - robot
        - objects
        - status
        - contact_flow
        - action
        - deviation

    The inputs, each written to its topic of `oc_drake.logs` (protobuf messages, zstd chunks) by a
    periodic publish event:

    - ``robot``: a `RobotSnapshot` (``/robot/state`` and the ``/tf`` of the pelvis and the tracked bodies).
    - ``objects``: an `ObjectStates` (``/objects``, the objects' poses as ``foxglove.FrameTransforms``).
    - ``status``: any object with an ``events`` attribute, a growing tuple of (tick, text), such as a
      `CfGenStatus`; each event is written to ``/events`` once, at the first publish that sees it
      (``None`` counts as no events).
    - ``contact_flow`` (539), ``action`` (29): ``/contact_flow`` (in float32, as the policy reads it)
      and ``/action``.
    - ``deviation`` (2): the monitor's deviation (m) and replan request (> 0.5 requests),
      ``/monitor/deviation``.

    Any input may be left unconnected: its topic is then not written. The logger has no outputs
    and no direct feedthrough.

    How many events were written is per-run state, so it lives in the Context: a periodic
    unrestricted update at the publish times stores ``len(status.events)``. At a time t the
    publish runs before the updates of t (Drake publishes at the end of a step and updates at the
    start of the next), so the update and the publish see the same ``status``; the publish at t
    writes the events after the count stored at the previous publish time.

    The file is opened at the first publish and must be closed with `close` after the
    simulation, however it ended: a simulation stopped by an exception (in this system or any
    other) or by a signal still closes to a complete log of every message written until it stopped. Until
    then the file lacks its last chunk and its MCAP summary (`oc_drake.logs.read_run_log` reads
    it as truncated, up to its last complete chunk). A file records one run: a publish at or
    before the last time written (the context reset, for example from a cloned context, or the
    simulator initialized again) raises `RuntimeError` and writes nothing, so the file stays a
    valid log of the first run; a new run needs a new `McapLogger` with a new path.

    Args:
        path: the ``.mcap`` file to write (an existing file is replaced at the first publish).
        period_s: seconds between publishes (> 0; default the 20 ms control tick).
    """

    def __init__(self, *, path: str | os.PathLike[str], period_s: float = CONTROL_PERIOD_S) -> None:
        super().__init__()
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a finite number > 0, got {period_s!r}")
        self.path = os.fspath(path)
        self.period_s = float(period_s)
        self.robot_input = self.DeclareAbstractInputPort("robot", AbstractValue.Make(None))
        self.objects_input = self.DeclareAbstractInputPort("objects", AbstractValue.Make(None))
        self.status_input = self.DeclareAbstractInputPort("status", AbstractValue.Make(None))
        self.contact_flow_input = self.DeclareVectorInputPort("contact_flow", FLOW_SIZE)
        self.action_input = self.DeclareVectorInputPort("action", g1.NUM_JOINTS)
        self.deviation_input = self.DeclareVectorInputPort("deviation", 2)
        self._events_logged = self.DeclareAbstractState(AbstractValue.Make(0))
        self.DeclarePeriodicPublishEvent(self.period_s, 0.0, self._Publish)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period_s, 0.0, self._RecordEvents)
        self._writer: RunLogWriter | None = None
        self._closed = False
        self._last_time: float | None = None

    def events_logged(self, context: Context) -> int:
        """How many of ``status.events`` were written by the publish before the last update in ``context``."""
        return int(context.get_abstract_state(int(self._events_logged)).get_value())

    def close(self) -> None:
        """Finish and close the file (an empty log if nothing was published); later calls do nothing.

        Call it once the simulation is over; a publish after it raises `RuntimeError`.
        """
        if self._closed:
            return
        self._closed = True
        writer = self._writer if self._writer is not None else RunLogWriter(self.path)
        self._writer = None
        writer.close()

    def _events(self, context: Context) -> tuple[tuple[int, str], ...]:
        if not self.status_input.HasValue(context):
            return ()
        status: Any = self.status_input.Eval(context)
        if status is None:
            return ()
        if not hasattr(status, "events"):
            raise TypeError(f"input port 'status': expected an object with an 'events' attribute, got {type(status).__name__}")
        return tuple(status.events)

    @timed_callback
    def _RecordEvents(self, context: Context, state: State) -> EventStatus:
        state.get_mutable_abstract_state(int(self._events_logged)).set_value(len(self._events(context)))
        return EventStatus.Succeeded()

    def _open(self, t: float) -> RunLogWriter:
        if self._closed:
            raise RuntimeError(f"McapLogger({self.path}): publish at t = {t} s after close(); a new run needs a new McapLogger")
        if self._last_time is not None and t <= self._last_time:
            raise RuntimeError(
                f"McapLogger({self.path}): time went back from {self._last_time} s to {t} s (the context was reset or the "
                "simulator initialized again); the log keeps the first run; a new run needs a new McapLogger with a new path"
            )
        if self._writer is None:
            self._writer = RunLogWriter(self.path)
        self._last_time = t
        return self._writer

    @timed_callback
    def _Publish(self, context: Context) -> EventStatus:
        t = context.get_time()
        writer = self._open(t)
        if self.robot_input.HasValue(context):
            writer.write_robot(t, expect(self.robot_input.Eval(context), RobotSnapshot, "robot"))
        if self.objects_input.HasValue(context):
            writer.write_objects(t, expect(self.objects_input.Eval(context), ObjectStates, "objects"))
        if self.contact_flow_input.HasValue(context):
            writer.write_flow(t, self.contact_flow_input.Eval(context))
        if self.action_input.HasValue(context):
            writer.write_action(t, self.action_input.Eval(context))
        if self.deviation_input.HasValue(context):
            deviation, request = np.asarray(self.deviation_input.Eval(context), dtype=np.float64)
            writer.write_deviation(t, float(deviation), bool(request > 0.5))
        for tick, text in self._events(context)[self.events_logged(context) :]:
            writer.write_event(t, tick, text)
        return EventStatus.Succeeded()


__all__ = ["McapLogger"]
