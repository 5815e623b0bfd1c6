"""Eval figures on hand-made episode records."""

from __future__ import annotations

import numpy as np
import pytest

from oc_drake.evaluation.metrics import aggregate
from oc_drake.evaluation.runner import count_drops, failure_cause


def rec(seed, index, success, error, replans=0, stages=(True,), cause=None, torso=0.1, **kw):
    r = {
        "seed": seed,
        "index": index,
        "success": success,
        "success_without_replans": success and replans == 0,
        "final_object_error_m": error,
        "goal_distance_m": None,
        "torso_tracking_error_m": torso,
        "object_tracking_error_m": 0.02,
        "replans": replans,
        "drops": 0,
        "assist_impulse_Ns": 100.0,
        "sim_time_s": 60.0,
        "stage_success": list(stages),
        "cause": cause if not success else None,
    }
    r.update(kw)
    return r


def test_rates_and_means_per_seed_then_over_seeds():
    records = [
        rec(0, 0, True, 0.02),
        rec(0, 1, True, 0.04, replans=1),
        rec(0, 2, False, 1.0, cause="gave up: fell"),
        rec(0, 3, True, 0.06),
        rec(1, 0, True, 0.01),
        rec(1, 1, False, 0.5, replans=2, cause="not at the goal"),
        rec(1, 2, False, None, replans=None, cause="error: RuntimeError", torso=None),
        rec(1, 3, False, 0.3, cause="gave up: fell"),
    ]
    out = aggregate(records, [0, 1])
    # Seed 0: 3 of 4; seed 1: 1 of 4 -> mean 0.5, std (ddof=0) 0.25.
    assert out["success_rate_mean"] == pytest.approx(0.5)
    assert out["success_rate_std"] == pytest.approx(0.25)
    # Without replans: seed 0: 2 of 4, seed 1: 1 of 4.
    assert out["success_without_replans_rate_mean"] == pytest.approx(0.375)
    # Errors: seed 0 mean of 0.02, 0.04, 1.0, 0.06 = 0.28; seed 1 mean of 0.01, 0.5, 0.3 (the crash has none) = 0.27.
    assert out["final_object_error_mean"] == pytest.approx((0.28 + 0.27) / 2)
    assert out["final_object_error_std"] == pytest.approx(0.005)
    assert out["replans_mean"] == pytest.approx((0.25 + 2 / 3) / 2)
    assert out["failure_causes"] == {"gave up: fell": 2, "not at the goal": 1, "error: RuntimeError": 1}
    assert [row["episodes"] for row in out["per_seed"]] == [4, 4]
    assert out["episodes_total"] == 8


def test_one_seed_has_no_spread_and_the_order_of_records_does_not_matter():
    records = [rec(7, i, i % 2 == 0, 0.1 * i) for i in range(6)]
    a = aggregate(records, [7])
    b = aggregate(records[::-1], [7])
    assert a == b
    assert a["success_rate_mean"] == pytest.approx(0.5) and a["success_rate_std"] == 0.0


def test_stage_success_rates_for_a_chain():
    records = [
        rec(0, 0, True, 0.0, stages=(True, True, True)),
        rec(0, 1, False, 0.5, stages=(True, True, False), cause="x"),
        rec(0, 2, False, 0.5, stages=(True, False, False), cause="x"),
        rec(0, 3, False, None, stages=(), cause="error: E"),  # a crash has no stages: each counts as failed
    ]
    out = aggregate(records, [0])
    assert out["stage_success_rate_mean"] == pytest.approx([0.75, 0.5, 0.25])


def test_records_that_do_not_fit_the_seeds_are_refused():
    with pytest.raises(ValueError, match="seed 3"):
        aggregate([rec(3, 0, True, 0.0)], [0])
    with pytest.raises(ValueError, match="more than once"):
        aggregate([rec(0, 0, True, 0.0), rec(0, 0, False, 0.0, cause="x")], [0])


def test_drops_are_fast_falls_not_placements():
    t = np.arange(0, 10, 0.02)
    z = np.full_like(t, 0.8)
    # A placement: lowered 0.6 m over 2 s (0.3 m/s), not a drop.
    z[(t >= 1) & (t < 3)] = 0.8 - 0.3 * (t[(t >= 1) & (t < 3)] - 1)
    z[t >= 3] = 0.2
    assert count_drops(t, z[:, None]) == 0
    # Picked up again, then dropped from 0.8 m: free fall.
    fall = (t >= 6) & (t < 6.4)
    z[(t >= 4) & (t < 6)] = 0.8
    z[fall] = np.maximum(0.8 - 4.9 * (t[fall] - 6) ** 2, 0.2)
    z[t >= 6.4] = 0.2
    assert count_drops(t, z[:, None]) == 1
    # Two objects, each dropped once.
    assert count_drops(t, np.stack([z, z], axis=1)) == 2


@pytest.mark.parametrize(
    ("summary", "expected"),
    [
        ({"gave_up": "the robot fell: on the floor from 3.0 s on"}, "gave up: fell"),
        ({"gave_up": "planning failed 20 times in a row (last: x)"}, "gave up: planning"),
        ({"gave_up": "no progress: stage 0 (carry-box box) brought its object no 5 cm nearer"}, "gave up: no progress"),
        ({"robot_upright": False, "stages_complete": True}, "robot not upright"),
        ({"robot_upright": True, "stages_complete": False, "sim_time_s": 900.0}, "stages not complete at the time limit"),
        ({"robot_upright": True, "stages_complete": False, "sim_time_s": 366.0}, "stages undone after CF-Gen's task complete"),
        ({"robot_upright": True, "stages_complete": True, "objects_at_rest": False}, "objects not at rest"),
        ({"robot_upright": True, "stages_complete": True, "objects_at_rest": True}, "not at the goal"),
    ],
)
def test_failure_causes(summary, expected):
    assert failure_cause({"success": False}, summary, 900.0) == expected
    assert failure_cause({"success": True}, summary) is None


def test_memory_growth_ignores_the_warm_up_and_sees_a_leak():
    from oc_drake.evaluation.runner import memory_growth

    flat = [(5.0 * k, 300.0 if k < 4 else 800.0) for k in range(50)]  # the build, then flat
    assert memory_growth(flat) == pytest.approx(0.0)
    leak = [(5.0 * k, 800.0 + 4.0 * k) for k in range(50)]
    assert memory_growth(leak) == pytest.approx((800 + 4 * 44.5) / (800 + 4 * 14.5) - 1, rel=0.02)
    assert memory_growth(flat[:9]) is None


def test_long_horizon_rounds_and_errors_from_the_events(tmp_path):
    from oc_drake.evaluation.protocol import build, episode
    from oc_drake.evaluation.runner import long_horizon_fields
    from oc_drake.logs import RunLogWriter, read_run_log
    from oc_drake.state import ObjectStates

    _, task = build(episode("protocol-i", 0, 0))
    log = tmp_path / "log.mcap"
    targets = [np.asarray(s.target.position_xy) for s in task.stages]
    with RunLogWriter(log) as w:
        for k in range(300):  # 6 s: round 0 done at 2 s (2 cm off), round 1 at 4 s (5 cm off)
            t = 0.02 * k
            xy = np.array([1.5, 0.0]) if t < 2 else targets[0] + [0.02, 0] if t < 4 else targets[1] + [0, 0.05]
            w.write_objects(t, ObjectStates(("box",), np.array([[*xy, 0.125, 1, 0, 0, 0]]), np.zeros((1, 6))))
    events = [
        [0, "plan: stage 0 (carry-box box)"],
        [100, "next: stage 1 (carry-box box)"],
        [200, "next: stage 2 (carry-box box)"],
    ]
    summary = {"events": events, "sim_time_s": 6.0, "gave_up": None, "replans": 0}
    log = read_run_log(log)
    out = long_horizon_fields(summary, task, log, 6.0)
    assert out["success"] and out["rounds"] == 2
    assert out["final_object_error_m"] == pytest.approx(0.035, abs=1e-9)
    fell = long_horizon_fields({**summary, "gave_up": "the robot fell: on the floor from 5.0 s on"}, task, log, 6.0)
    assert not fell["success"] and fell["cause"] == "gave up: fell"
    short = long_horizon_fields({**summary, "sim_time_s": 3.0}, task, log, 6.0)
    assert not short["success"]
