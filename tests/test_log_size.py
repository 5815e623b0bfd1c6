"""The protobuf run log against the same messages in the earlier JSON format, on the same short assisted run.

The reference writer below writes what oc_drake's JSON run log wrote for each call (its field
names, compact JSON with floats in Python's shortest round-trip ``repr``, ``null`` for a
non-finite value, the objects' transforms on ``/tf`` too) with mcap's default chunking (1 MiB
zstd chunks); its schema records are one-line JSON schemas, smaller than the earlier ones, so
the reference errs small.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from oc_drake import logs
from oc_drake.logs import RunLogWriter, read_run_log
from oc_drake.models import g1
from oc_drake.spatial import rotation_to_quat

MAX_RATIO = 0.55
"""The protobuf log's bytes per simulated second over the JSON log's, at most (measured: 0.49 to 0.50)."""


def _nulls(message: Any) -> Any:
    if isinstance(message, float):
        return message if math.isfinite(message) else None
    if isinstance(message, dict):
        return {k: _nulls(v) for k, v in message.items()}
    if isinstance(message, list):
        return [_nulls(v) for v in message]
    return message


def _transform(ns: int, child: str, p: list[float], q: list[float]) -> dict[str, Any]:
    w, x, y, z = q
    return {
        "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
        "parent_frame_id": "world",
        "child_frame_id": child,
        "translation": {"x": p[0], "y": p[1], "z": p[2]},
        "rotation": {"x": x, "y": y, "z": z, "w": w},
    }


class JsonRunLogWriter:
    """The earlier JSON run log's messages for `RunLogWriter`'s calls (see the module docstring)."""

    def __init__(self, path) -> None:
        self._file = open(path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="oc_drake")
        self._channels = {}
        for topic in logs.TOPICS:
            schema = self._writer.register_schema(name=topic, encoding="jsonschema", data=b'{"type":"object"}')
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=schema)
        self.messages = 0

    def _write(self, topic: str, t: float, message: dict[str, Any]) -> int:
        ns = round(t * 1e9)
        data = json.dumps(_nulls(message), separators=(",", ":"), allow_nan=False).encode()
        self._writer.add_message(channel_id=self._channels[topic], log_time=ns, data=data, publish_time=ns)
        self.messages += 1
        return ns

    def write_robot(self, t, snapshot) -> None:
        s = snapshot.state
        fields = (
            "base_position",
            "base_quaternion",
            "base_linear_velocity",
            "base_angular_velocity",
            "joint_positions",
            "joint_velocities",
        )
        ns = self._write(
            "/robot/state", t, {"time": float(t), **{name: np.asarray(getattr(s, name)).tolist() for name in fields}}
        )
        transforms = [_transform(ns, g1.BASE_BODY, s.base_position.tolist(), s.base_quaternion.tolist())]
        quaternions = rotation_to_quat(np.asarray(snapshot.bodies.rotations)).tolist()
        for name, p, q in zip(g1.TRACKED_BODIES, np.asarray(snapshot.bodies.positions).tolist(), quaternions, strict=True):
            transforms.append(_transform(ns, name, p, q))
        self._write("/tf", t, {"transforms": transforms})

    def write_objects(self, t, objects) -> None:
        rows = np.asarray(objects.poses, dtype=np.float64).reshape(len(objects.names), 7).tolist()
        ns = self._write("/objects", t, {"names": list(objects.names), "poses": rows})
        if rows:
            self._write(
                "/tf", t, {"transforms": [_transform(ns, n, r[:3], r[3:]) for n, r in zip(objects.names, rows, strict=True)]}
            )

    def write_flow(self, t, vector) -> None:
        self._write("/contact_flow", t, {"values": np.asarray(vector, dtype=np.float64).tolist()})

    def write_action(self, t, vector) -> None:
        self._write("/action", t, {"values": np.asarray(vector, dtype=np.float64).tolist()})

    def write_deviation(self, t, deviation, request) -> None:
        self._write("/monitor/deviation", t, {"deviation": float(deviation), "replan_request": bool(request)})

    def write_event(self, t, tick, text) -> None:
        self._write("/events", t, {"tick": int(tick), "text": str(text)})

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


class _BothWriters:
    """`RunLogWriter` at ``path`` and `JsonRunLogWriter` at ``path.json``, written by the same calls."""

    instances: list[_BothWriters] = []

    def __init__(self, path) -> None:
        self.protobuf = RunLogWriter(path)
        self.json_path = f"{path}.json"
        self.json = JsonRunLogWriter(self.json_path)
        _BothWriters.instances.append(self)

    def __getattr__(self, name: str):
        def both(*args):
            getattr(self.protobuf, name)(*args)
            getattr(self.json, name)(*args)

        return both


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """3 s of the assisted carry-box run (scene 0), logged in both formats."""
    import oc_drake.systems.mcap_logger as mcap_logger
    from oc_drake.planning.scenarios import random_scenario
    from oc_drake.run import run_task
    from oc_drake.tasks.stages import single_skill_task

    out = tmp_path_factory.mktemp("short_run")
    scene, goal = random_scenario("carry-box", 0)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(mcap_logger, "RunLogWriter", _BothWriters)
        summary = run_task(
            scene, single_skill_task(goal), executor="assisted", out_dir=out, seed=0, max_time_s=3.0, progress=False
        )
    (writers,) = [w for w in _BothWriters.instances if str(w.protobuf.path).startswith(str(out))]
    return out / "log.mcap", writers, summary


def test_the_protobuf_log_is_at_most_055_of_the_json_logs_bytes_per_simulated_second(short_run):
    path, writers, summary = short_run
    sim_s = summary["sim_time_s"]
    assert sim_s == pytest.approx(3.0)
    log = read_run_log(path)
    ticks = len(log.robot.time)
    assert ticks == pytest.approx(sim_s / 0.02, abs=2) and len(log.contact_flow.time) == ticks
    with open(writers.json_path, "rb") as f:
        counts = make_reader(f).get_summary().statistics.channel_message_counts
    assert sum(counts.values()) == writers.json.messages >= 6 * ticks  # the same calls went to both writers
    protobuf_rate = path.stat().st_size / sim_s
    json_rate = (path.parent / "log.mcap.json").stat().st_size / sim_s
    assert protobuf_rate <= MAX_RATIO * json_rate, (protobuf_rate, json_rate)
