"""The closed-loop diagram: every meta-skill with the kinematic executor, disturbances, the assisted and policy executors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from oc_drake.logs import read_run_log
from oc_drake.planning.goals import SKILLS
from oc_drake.planning.scenarios import random_scenario
from oc_drake.run import run_task
from oc_drake.tasks.chains import chain_scenario
from oc_drake.tasks.stages import single_skill_task


def _task(skill: str, seed: int):
    scene, goal = random_scenario(skill, seed)
    return scene, single_skill_task(goal)


@pytest.mark.parametrize("skill", list(SKILLS))
def test_every_meta_skill_runs_with_the_kinematic_executor(skill, tmp_path):
    scene, task = _task(skill, 1)
    summary = run_task(scene, task, executor="kinematic", out_dir=tmp_path, seed=1, progress=False)
    assert summary["success"], summary
    assert summary["replans"] == 0 and summary["assist_impulse_Ns"] == 0.0
    log = read_run_log(tmp_path / "log.mcap")
    n = len(log.robot.time)
    assert n > 50 and log.contact_flow.values.shape == (n, 539) and log.objects.poses.shape[0] == n
    np.testing.assert_allclose(np.diff(log.robot.time), 0.02, atol=1e-9)  # one message per 50 Hz tick
    assert [e[2] for e in log.events][-1] == "task complete"
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["success"] is True
    timing = written["systems_ms"]
    assert set(timing) >= {"cf_gen", "contact_flow_sampler", "failure_monitor", "kinematic_executor", "mcap_logger"}
    assert abs(timing["contact_flow_sampler"]["calls"] - n) <= 2 and timing["cf_gen"]["p95_ms"] > 0
    assert (tmp_path / "replay.html").stat().st_size > 100_000


def test_a_chaining_task_runs_stage_after_stage(tmp_path):
    scene, task = chain_scenario("push-stack", 0)
    summary = run_task(scene, task, executor="kinematic", out_dir=tmp_path, seed=0, progress=False)
    assert summary["success"], summary
    texts = [e[1] for e in summary["events"]]
    assert (
        texts[0].startswith("plan: stage 0")
        and any(t.startswith("next: stage 1") for t in texts)
        and texts[-1] == "task complete"
    )


def test_bad_run_options_are_refused(tmp_path):
    from oc_drake.errors import UsageError

    scene, task = _task("carry-box", 0)
    with pytest.raises(UsageError, match="--executor"):
        run_task(scene, task, executor="teleport", out_dir=tmp_path, progress=False)
    with pytest.raises(UsageError, match="--disturb"):
        run_task(scene, task, executor="kinematic", disturb="earthquake", out_dir=tmp_path, progress=False)
    with pytest.raises(UsageError, match="--meshcat"):
        run_task(scene, task, executor="kinematic", meshcat=object(), out_dir=tmp_path, progress=False)


@pytest.mark.parametrize("kind", ["drop", "offset"])
def test_a_disturbed_carry_is_replanned_and_still_succeeds_kinematically(kind, tmp_path):
    scene, task = _task("carry-box", 0)
    summary = run_task(scene, task, executor="kinematic", out_dir=tmp_path, seed=0, disturb=kind, progress=False)
    (hit,) = summary["disturbances"]
    assert hit["kind"] == kind and hit["object"] == "box"
    before, after = np.array(hit["pose_before"]), np.array(hit["pose_after"])
    if kind == "drop":
        assert before[2] > 0.4 and after[2] == pytest.approx(scene.object("box").half_extents[2])
    else:
        assert hit["time_s"] == pytest.approx(0.04)
        assert 0 < np.linalg.norm(after[:2] - before[:2]) <= np.sqrt(2) * 0.1
    replans = [e for e in summary["events"] if e[1].startswith("replan") and e[0] * 0.02 >= hit["time_s"]]
    assert summary["replans"] >= 1 and replans, summary["events"]
    assert summary["success"], summary


def test_the_stall_watch_counts_only_progress_within_a_stage():
    from oc_drake.run import StallWatch

    w = StallWatch(stalled_s=10.0, progress_m=0.05)
    assert not w.update(0.0, 0, 2.0)
    assert not w.update(9.9, 0, 1.97)  # 3 cm is no progress
    assert w.update(10.0, 0, 1.96)
    assert not w.update(10.1, 0, 1.9)  # 10 cm nearer: the watch starts again
    assert not w.update(19.0, 0, 1.95)  # farther again: the best stays
    assert w.update(20.1, 0, 1.88)
    assert not w.update(20.2, 1, 3.0)  # a new stage starts afresh
    assert not w.update(30.1, 0, 1.0)  # and back to stage 0: afresh too
    assert w.update(40.1, 0, 1.0)


def test_a_run_whose_stage_makes_no_progress_gives_up(tmp_path, monkeypatch):
    # The kinematic carry walks to the box for its first 20 s: the box does not move, which the
    # watch (shortened to 3 s here) reads as a stalled stage.
    import oc_drake.run as run_module

    monkeypatch.setattr(run_module, "GIVE_UP_STALLED_S", 3.0)
    scene, task = _task("carry-box", 0)
    summary = run_task(scene, task, executor="kinematic", out_dir=tmp_path, seed=0, max_time_s=20.0, progress=False)
    assert summary["gave_up"].startswith("no progress: stage 0 (carry-box box)")
    assert summary["success"] is False
    assert summary["sim_time_s"] == pytest.approx(3.0, abs=0.11)


def test_a_run_whose_replans_keep_failing_gives_up(tmp_path, monkeypatch):
    from oc_drake.errors import PlanningError
    from oc_drake.planning.task_planner import TaskPlanner
    from oc_drake.replanning import REPLAN_RETRY_TICKS
    from oc_drake.run import GIVE_UP_FAILED_PLANS

    first = TaskPlanner.plan_stage

    def fail_replans(self, stage, robot, objects, *, replan=False):
        if replan:
            raise PlanningError("carry-box: phase approach: no standing pose (forced by the test)")
        return first(self, stage, robot, objects, replan=replan)

    monkeypatch.setattr(TaskPlanner, "plan_stage", fail_replans)
    scene, task = _task("carry-box", 0)
    # The offset at 0.04 s makes the monitor ask for a replan, which can never succeed.
    summary = run_task(scene, task, executor="kinematic", out_dir=tmp_path, seed=0, disturb="offset", progress=False)
    assert summary["gave_up"] == (
        f"planning failed {GIVE_UP_FAILED_PLANS} times in a row"
        " (last: carry-box: phase approach: no standing pose (forced by the test))"
    )
    failed = [e for e in summary["events"] if e[1].startswith("plan failed: ")]
    assert len(failed) == GIVE_UP_FAILED_PLANS and summary["success"] is False
    # Retried every REPLAN_RETRY_TICKS, and the run stopped at the last failure.
    assert np.all(np.diff([e[0] for e in failed]) >= REPLAN_RETRY_TICKS)
    assert summary["sim_time_s"] == pytest.approx(failed[-1][0] * 0.02, abs=0.11)


def test_the_assisted_executor_walks_in_physics_with_a_bounded_assist(tmp_path):
    from oc_drake.assist import AssistGains

    scene, task = _task("carry-box", 0)
    gains = AssistGains()
    summary = run_task(scene, task, executor="assisted", out_dir=tmp_path, seed=0, max_time_s=3.0, progress=False, gains=gains)
    assert summary["sim_time_s"] == pytest.approx(3.0)
    assert summary["robot_upright"] is True and summary["success"] is False  # 3 s: still walking to the box
    # The assist is used, and never more than its bounds allow.
    assert 0.0 < summary["assist_impulse_Ns"] <= gains.max_force * 3.0
    assert 0.0 < summary["assist_angular_impulse_Nms"] <= gains.max_torque * 3.0
    assert summary["mean_assist_force_N"] == pytest.approx(summary["assist_impulse_Ns"] / 3.0)
    log = read_run_log(tmp_path / "log.mcap")
    # The robot stays on its feet at standing height while the plan shifts its weight and steps.
    assert np.all(log.robot.base_position[:, 2] > 0.6)
    assert (tmp_path / "diagram.svg").read_text().count("assisted_executor") >= 1
    assert set(summary["systems_ms"]) >= {"assisted_executor", "cf_gen", "contact_flow_sampler"}


def test_meshcat_draws_the_physical_loop_live_and_keeps_the_recording(tmp_path):
    from pydrake.geometry import StartMeshcat

    meshcat = StartMeshcat()
    scene, task = _task("carry-box", 0)
    summary = run_task(
        scene, task, executor="assisted", out_dir=tmp_path, seed=0, max_time_s=0.3, progress=False, meshcat=meshcat
    )
    assert summary["sim_time_s"] == pytest.approx(0.3)
    assert summary["wall_time_s"] >= 0.3 * 0.9  # paced at real time while someone may be watching
    html = meshcat.StaticHtml()
    assert len(html) > 100_000 and "g1" in html  # the robot's geometry and the recording


def test_the_policy_executor_with_random_weights_runs_2s_in_physics(tmp_path):
    from oc_drake.policy.model import random_checkpoint

    checkpoint = random_checkpoint(tmp_path / "random.onnx")
    scene, task = _task("carry-box", 0)
    summary = run_task(
        scene, task, executor="policy", checkpoint=checkpoint, out_dir=tmp_path / "run", max_time_s=2.0, progress=False
    )
    assert summary["sim_time_s"] == pytest.approx(2.0) and summary["success"] is False  # random weights: nothing is carried
    log = read_run_log(tmp_path / "run" / "log.mcap")
    assert log.action.values.shape == (101, 29) and np.any(log.action.values != 0)
    from oc_drake.errors import InvalidPolicyError, UsageError

    with pytest.raises(UsageError, match="--checkpoint"):
        run_task(scene, task, executor="policy", checkpoint=tmp_path / "absent.onnx", out_dir=tmp_path / "r2", progress=False)
    log_file = tmp_path / "run" / "log.mcap"
    with pytest.raises(UsageError, match=r"^--checkpoint: '.*log\.mcap': not an ONNX model \(") as info:
        run_task(scene, task, executor="policy", checkpoint=log_file, out_dir=tmp_path / "r2", progress=False)
    assert isinstance(info.value.__cause__, InvalidPolicyError) and not (tmp_path / "r2").exists()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 2, 4, 5, 7, 8, 9, 10, 11])
def test_carry_box_succeeds_in_physics_with_the_assisted_executor(seed, tmp_path):
    """The issue's acceptance test over every floor seed of 0 to 11 (1, 3, 6 start on a table)."""
    scene, task = _task("carry-box", seed)
    assert not any(o.kind == "table" for o in scene.objects)
    summary = run_task(scene, task, executor="assisted", out_dir=tmp_path, seed=seed, max_time_s=150.0, progress=False)
    parts = ("final_object_error_m", "objects_at_rest", "robot_upright", "replans")
    assert summary["success"], {k: summary[k] for k in parts}
    assert summary["final_object_error_m"] < 0.1 and summary["robot_upright"] and summary["objects_at_rest"]
    # The assist is there, bounded, and reported: a mean force well under the robot's weight (about 340 N).
    assert 0.0 < summary["mean_assist_force_N"] < 150.0


def _travelled(scene, name: str, out_dir) -> float:  # type: ignore[no-untyped-def]
    """How far object ``name`` ended, in x and y, from where the scene put it: the last pose of the run log in ``out_dir``, m."""
    log = read_run_log(out_dir / "log.mcap")
    end = log.objects.poses[-1, log.objects.names.index(name), :2]
    return float(np.linalg.norm(end - np.array(scene.object(name).pose.position[:2])))


def _assisted_success(scene, task, out_dir, seed: int, max_time_s: float) -> dict:  # type: ignore[no-untyped-def]
    """``run_task`` with the assisted executor; asserts success, showing the figures and events that explain a failure."""
    summary = run_task(scene, task, executor="assisted", out_dir=out_dir, seed=seed, max_time_s=max_time_s, progress=False)
    parts = ("final_object_error_m", "objects_at_rest", "robot_upright", "replans", "events")
    assert summary["success"], {k: summary[k] for k in parts}
    return summary


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 4])
def test_push_suitcase_succeeds_in_physics_with_the_assisted_executor(seed, tmp_path):
    """Seed 0 plans two legs (sideways, then along the best face's normal), seed 4 one straight push."""
    from oc_drake.planning.anchors import ObjectGeometry, push_legs

    scene, task = _task("push-suitcase", seed)
    stage = task.stages[0]
    obj = scene.object(stage.object)
    geometry = ObjectGeometry.from_pose(
        obj.kind, np.array([*obj.pose.position, *obj.pose.quaternion]), np.array(obj.half_extents)
    )
    assert len(push_legs(geometry, np.array(stage.target.position_xy))) == {0: 2, 4: 1}[seed]
    summary = _assisted_success(scene, task, tmp_path, seed, 200.0)
    assert summary["final_object_error_m"] < 0.1 and summary["robot_upright"]
    # The suitcase stayed upright and kept its heading within 0.1 rad (a push never turns it).
    log = read_run_log(tmp_path / "log.mcap")
    i = log.objects.names.index(stage.object)
    from oc_drake.spatial import relative_yaw

    q = log.objects.poses[:, i, 3:]
    assert np.all(np.abs(relative_yaw(q, q[:1])) < 0.1)
    assert np.all(np.abs(log.objects.poses[:, i, 2] - obj.pose.position[2]) < 0.02)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_push_stack_succeeds_in_physics_with_the_assisted_executor(seed, tmp_path):
    """The chaining task: push the suitcase to its region, then carry the small box onto it."""
    scene, task = chain_scenario("push-stack", seed)
    summary = _assisted_success(scene, task, tmp_path, seed, 400.0)
    assert summary["stages_complete"]
    texts = [text for _, text in summary["events"]]
    assert any("stage 0 (push-suitcase" in t for t in texts) and any("stage 1 (carry-box" in t for t in texts)
    assert texts[-1] == "task complete"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_push_relocate_succeeds_in_physics_with_the_assisted_executor(seed, tmp_path):
    """Push the box into its area, then put the ball onto it; the ball stays on the box's top (seed 1 rolled off before)."""
    scene, task = chain_scenario("push-relocate", seed)
    summary = _assisted_success(scene, task, tmp_path, seed, 400.0)
    assert summary["stages_complete"] and summary["objects_at_rest"]
    log = read_run_log(tmp_path / "log.mcap")
    ball = log.objects.poses[-1, log.objects.names.index("ball")]
    box = log.objects.poses[-1, log.objects.names.index("box")]
    assert ball[2] > 0.45 and np.linalg.norm(ball[:2] - box[:2]) < 0.25  # on the 0.45 m box, not on the floor


@pytest.mark.slow
@pytest.mark.parametrize("index", [0, 2])
def test_stack_boxes_succeeds_in_physics_with_the_assisted_executor(index, tmp_path):
    """Three boxes stacked one on another (eval seed 0); in #2 the walk to the second box used to cross the first, just put down."""
    from oc_drake.evaluation.protocol import build, episode

    scene, task = build(episode("stack-boxes", 0, index))
    summary = _assisted_success(scene, task, tmp_path, 0, 600.0)
    assert summary["stages_complete"] and summary["robot_upright"]
    log = read_run_log(tmp_path / "log.mcap")
    heights = sorted(log.objects.poses[-1, log.objects.names.index(f"box{i}"), 2] for i in range(3))
    assert heights[0] < heights[1] < heights[2]  # one on another


@pytest.mark.slow
def test_a_box_grasped_in_a_deep_crouch_is_held_above_its_centre_and_lifted_without_turning_over(tmp_path):
    """Stack-boxes eval seed 0 #1, the second box (0.25 m high, on the floor): in the crouch the palms closed 3 to 9 cm
    short and low, at its centre of mass, and it turned over (89 degrees) in the first 0.3 s of the lift. The palms are
    now servoed onto the plan while they close (`AssistedController.palm_offsets`)."""
    from oc_drake.contact_flow import ContactFlow
    from oc_drake.evaluation.protocol import build, episode
    from oc_drake.kinematics import ForwardKinematics
    from oc_drake.models import g1
    from oc_drake.spatial import quat_to_rotation

    scene, task = build(episode("stack-boxes", 0, 1))
    run_task(scene, task, executor="assisted", out_dir=tmp_path, seed=0, max_time_s=115.0, progress=False)
    log = read_run_log(tmp_path / "log.mcap")
    o, j = log.objects, log.objects.names.index("box1")
    flags = np.array([ContactFlow.from_vector(v).contacts[0, :2].all() for v in log.contact_flow.values])
    rest = o.poses[0, j, 2]
    lifted = np.flatnonzero(flags & (o.poses[:, j, 2] > rest + 0.03))
    assert lifted.size, "box1 was never lifted"
    start = lifted[0]
    # Where the palms hold it as it leaves the floor, in its own frame (planned: 5.5 cm above the centre, centred).
    fk = ForwardKinematics((g1.LEFT_HAND_BODY, g1.RIGHT_HAND_BODY))
    r = log.robot
    p, R = fk(r.base_position[start], r.base_quaternion[start], r.joint_positions[start])
    palms = g1.palm_points(p, R)
    R_box = quat_to_rotation(o.poses[start, j, 3:])
    local = (palms - o.poses[start, j, :3]) @ R_box
    assert np.all(local[:, 2] > 0.03), local  # before: -3.2 and -0.5 cm
    # Its largest turn over the next second (the lift swings a box held above its centre by 40 to 50 degrees).
    turns = [
        np.degrees(np.arccos(np.clip((np.trace(R_box.T @ quat_to_rotation(o.poses[i, j, 3:])) - 1) / 2, -1, 1)))
        for i in range(start, min(start + 50, len(o.time)))
    ]
    assert max(turns) < 70.0, max(turns)  # before: 123


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_relocate_kick_succeeds_in_physics_with_the_assisted_executor(seed, tmp_path):
    """Carry the ball to its spot, then kick it into the region."""
    scene, task = chain_scenario("relocate-kick", seed)
    summary = _assisted_success(scene, task, tmp_path, seed, 600.0)
    assert summary["stages_complete"] and summary["objects_at_rest"]
    texts = [text for _, text in summary["events"]]
    assert texts[-1] == "task complete"


@pytest.mark.slow
def test_a_box_on_a_high_table_is_grasped_with_the_hands_raised_over_the_top_and_carried(tmp_path):
    """Carry-box eval seed 9393 episode 4 (a 0.67 m table): the hands used to rise into the table's edge and flip the box."""
    from oc_drake.evaluation.protocol import build, episode

    scene, task = build(episode("carry-box", 9393, 4))
    assert scene.object("table").size[2] > 0.65
    summary = _assisted_success(scene, task, tmp_path, 0, 400.0)
    assert summary["final_object_error_m"] < 0.1 and summary["robot_upright"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_kick_ball_succeeds_in_physics_with_the_assisted_executor(seed, tmp_path):
    """The ball kicked (once or more) into its 0.6 m region, at rest there, the robot upright."""
    scene, task = _task("kick-ball", seed)
    stage = task.stages[0]
    summary = _assisted_success(scene, task, tmp_path, seed, 240.0)
    assert summary["final_object_error_m"] < stage.target.radius and summary["objects_at_rest"]
    assert _travelled(scene, stage.object, tmp_path) > 1.5  # kicked there, 2 to 4 m from where it lay


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_slide_box_succeeds_in_physics_with_the_assisted_executor(seed, tmp_path):
    """The box pushed along the floor by the lifted right foot, stroke by stroke, into its target radius."""
    scene, task = _task("slide-box", seed)
    stage = task.stages[0]
    summary = _assisted_success(scene, task, tmp_path, seed, 240.0)
    assert summary["final_object_error_m"] < stage.target.radius and summary["robot_upright"]
    assert _travelled(scene, stage.object, tmp_path) > 0.4  # slid there, 0.5 to 1.2 m from where it lay


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_relocate_ball_succeeds_in_physics_with_the_assisted_executor(seed, tmp_path):
    """The ball carried between the palms and put down on its target, at rest, the robot upright."""
    scene, task = _task("relocate-ball", seed)
    summary = _assisted_success(scene, task, tmp_path, seed, 240.0)
    assert summary["final_object_error_m"] < 0.1 and summary["objects_at_rest"] and summary["robot_upright"]


@pytest.mark.slow
def test_a_box_dropped_in_physics_is_picked_up_again_and_the_carry_succeeds(tmp_path):
    """``--disturb drop`` with the assisted executor: the monitor requests a replan, the robot re-approaches, success."""
    scene, task = _task("carry-box", 0)
    summary = run_task(
        scene, task, executor="assisted", out_dir=tmp_path, seed=0, max_time_s=150.0, progress=False, disturb="drop"
    )
    (drop,) = summary["disturbances"]
    assert drop["kind"] == "drop" and drop["pose_after"][2] < drop["pose_before"][2] - 0.2  # put on the floor from the hands
    events = [(tick * 0.02, text) for tick, text in summary["events"]]
    requests = [t for t, text in events if text.startswith("replan: monitor request") and t >= drop["time_s"]]
    assert requests and requests[0] - drop["time_s"] < 0.5, events  # the monitor notices within half a second
    assert summary["success"], {k: summary[k] for k in ("final_object_error_m", "objects_at_rest", "robot_upright")}
    log = read_run_log(tmp_path / "log.mcap")
    box = log.objects.names.index(task.stages[0].object)
    after = log.objects.time > requests[0] + 1.0
    assert log.objects.poses[after, box, 2].max() > drop["pose_after"][2] + 0.2  # lifted again: it was re-grasped


def test_the_physical_loops_tolerate_more_deviation_than_the_kinematic_one():
    from oc_drake.monitor import MonitorConfig
    from oc_drake.replanning import PHASE_CHECK_DEVIATION
    from oc_drake.systems.closed_loop import (
        PHYSICAL_MONITOR,
        PHYSICAL_PHASE_CHECK_DEVIATION,
        build_assisted_loop,
        build_kinematic_loop,
    )

    scene, task = _task("carry-box", 0)
    kinematic, assisted = build_kinematic_loop(scene, task), build_assisted_loop(scene, task)
    assert kinematic.monitor.config == MonitorConfig() and kinematic.cf_gen.phase_check_deviation == PHASE_CHECK_DEVIATION
    assert assisted.monitor.config == PHYSICAL_MONITOR and assisted.cf_gen.phase_check_deviation == PHYSICAL_PHASE_CHECK_DEVIATION
    assert PHYSICAL_MONITOR.threshold > MonitorConfig().threshold and PHYSICAL_PHASE_CHECK_DEVIATION > PHASE_CHECK_DEVIATION
    strict = MonitorConfig(threshold=0.1)
    assert build_assisted_loop(scene, task, monitor=strict).monitor.config == strict
