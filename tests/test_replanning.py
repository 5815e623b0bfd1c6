"""The replanning core without Drake: every trigger of `Replanner.step`, in order, with exact counters."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import dataclass, replace

import numpy as np
import pytest

from oc_drake.errors import PlanningError
from oc_drake.observation import body_poses_from_state
from oc_drake.plan import Plan
from oc_drake.reference import Reference, reference_from_arrays
from oc_drake.replanning import MAX_REFINEMENTS, PHASE_CHECK_DEVIATION, REPLAN_RETRY_TICKS, CfGenStatus, Replanner
from oc_drake.state import ObjectStates, RobotSnapshot, RobotState

BOX = np.array([0.6, 0.0, 0.4, 1.0, 0.0, 0.0, 0.0])
"""The box's pose in every fake plan (position m, quaternion w x y z)."""
APPROACH_FRAMES = 5
"""Frames 0 to 4 of a fake stage plan are the approach, frames 5 to 9 the lift."""
FRAMES = 10


@dataclass(frozen=True)
class FakeStage:
    skill: str
    object: str


@dataclass(frozen=True)
class FakeTask:
    stages: tuple[FakeStage, ...]


class FakePlanner:
    """A `StagePlanner` whose stage machine and failures the test sets, and which logs its calls.

    Attributes:
        current: what `current_stage` returns (``None``: the task is done).
        fail_plans: when set, `plan_stage` raises `PlanningError` with this message.
        fail_stand_up: when set, `stand_up` raises `PlanningError` with this message.
        landings: what `lands_off_target` says per stage (True: off target; absent: not judged).
        calls: every call, in order.
    """

    def __init__(self) -> None:
        self.task = FakeTask((FakeStage("carry-box", "box"), FakeStage("push-box", "box"), FakeStage("carry-box", "crate")))
        self.object_names = ("box", "crate")
        self.current: int | None = 0
        self.fail_plans: str | None = None
        self.fail_stand_up: str | None = None
        self.landings: dict[int, bool] = {}
        self.calls: list[tuple] = []

    def current_stage(self, objects: ObjectStates, reached: int, /) -> int | None:
        self.calls.append(("current_stage", reached))
        return self.current

    def lands_off_target(self, index: int, objects: ObjectStates, /) -> bool | None:
        self.calls.append(("lands_off_target", index))
        return self.landings.get(index)

    def plan_stage(self, index: int, robot: RobotState, objects: ObjectStates, /, *, replan: bool = False) -> Reference:
        self.calls.append(("plan_stage", index, replan, robot))
        if self.fail_plans is not None:
            raise PlanningError(self.fail_plans)
        return _stage_reference(robot, index)

    def stand_up(self, robot: RobotState, objects: ObjectStates, /) -> Reference:
        self.calls.append(("stand_up", robot))
        if self.fail_stand_up is not None:
            raise PlanningError(self.fail_stand_up)
        return _stage_reference(robot, -1, phases=(("stand", 3),))

    def planned(self) -> list[tuple]:
        """(index, replan) of every `plan_stage` call."""
        return [c[1:3] for c in self.calls if c[0] == "plan_stage"]


def _stage_reference(
    robot: RobotState, stage: int, phases=(("approach", APPROACH_FRAMES), ("lift", FRAMES - APPROACH_FRAMES)), hands_on=()
):
    """A still reference of ``phases`` (name, frames); the hands flagged on during the phases named in ``hands_on``."""
    T = sum(n for _, n in phases)
    contacts = np.tile([False, False, True, True], (T, 1))
    contacts[:, :2] = np.repeat([name in hands_on for name, _ in phases], [n for _, n in phases])[:, None]
    return reference_from_arrays(
        pelvis_position=np.tile(robot.base_position, (T, 1)),
        pelvis_quaternion=np.tile(robot.base_quaternion, (T, 1)),
        joint_positions=np.tile(robot.joint_positions, (T, 1)),
        contacts=contacts,
        object_poses=np.tile(BOX, (T, 1, 1)),
        object_names=("box",),
        phase=np.repeat(np.arange(len(phases)), [n for _, n in phases]),
        phase_names=tuple(name for name, _ in phases),
        stage=np.full(T, stage),
    )


def _objects(dx: float = 0.0, yaw: float = 0.0) -> ObjectStates:
    """The box moved ``dx`` (m) along x and turned ``yaw`` (rad) about z from `BOX`; the crate elsewhere."""
    box = BOX.copy()
    box[0] += dx
    box[3:] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    crate = np.array([2.0, 1.0, 0.2, 1.0, 0.0, 0.0, 0.0])
    return ObjectStates(("crate", "box"), np.stack([crate, box]), np.zeros((2, 6)))


ROBOT = RobotState.standing(base_position=np.array([0.1, -0.2, 0.74]))
SNAPSHOT = RobotSnapshot(ROBOT, body_poses_from_state(ROBOT))


@pytest.fixture
def fake() -> FakePlanner:
    return FakePlanner()


@pytest.fixture
def started(fake):
    """A replanner, its first plan (stage 0, ticks 0 to 9) and status; the planner's log cleared."""
    core = Replanner(planner=fake)
    plan, status = core.initial(0, SNAPSHOT, _objects())
    fake.calls.clear()
    return core, plan, status


def test_the_core_imports_no_simulator():
    code = "import sys, oc_drake.replanning; print([m for m in ('pydrake', 'mujoco', 'torch') if m in sys.modules])"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]"


def test_first_plan(fake):
    plan, status = Replanner(planner=fake).initial(7, SNAPSHOT, _objects())
    assert plan.start_tick == 7 and plan.reference.stage[0] == 0
    assert status == CfGenStatus(
        stage=0, reached=0, replans=0, last_phase="approach", events=((7, "plan: stage 0 (carry-box box)"),)
    )
    assert fake.calls[0] == ("current_stage", 0)
    assert fake.calls[1][:3] == ("plan_stage", 0, False) and fake.calls[1][3] is ROBOT  # the snapshot's state


def test_first_plan_from_a_robot_state_and_from_no_plan_at_all(fake):
    core = Replanner(planner=fake)
    a_plan, a_status = core.initial(2, ROBOT, _objects())
    b_plan, b_status = core.step(2, None, CfGenStatus(), SNAPSHOT, _objects(), True)
    expected = CfGenStatus(stage=0, reached=0, replans=0, last_phase="approach", events=((2, "plan: stage 0 (carry-box box)"),))
    assert a_status == b_status == expected
    assert b_plan is not None and b_plan.start_tick == a_plan.start_tick == 2
    assert [c[3] is ROBOT for c in fake.calls if c[0] == "plan_stage"] == [True, True]


def test_the_very_first_plan_is_not_caught(fake):
    fake.fail_plans = "carry-box: phase approach: no standing pose"
    with pytest.raises(PlanningError, match="no standing pose"):
        Replanner(planner=fake).initial(0, SNAPSHOT, _objects())
    with pytest.raises(PlanningError, match="no standing pose"):
        Replanner(planner=fake).step(0, None, CfGenStatus(), SNAPSHOT, _objects(), False)


def test_a_task_done_from_the_start_stands_up(fake):
    fake.current = None
    plan, status = Replanner(planner=fake).initial(0, SNAPSHOT, _objects())
    assert status == CfGenStatus(stage=-1, events=((0, "task complete"),)) and status.done
    assert plan.reference.phase_names == ("stand",) and plan.start_tick == 0
    assert fake.planned() == []


def test_nothing_happens_mid_phase(started, fake):
    core, plan, status = started
    new, after = core.step(3, plan, status, SNAPSHOT, _objects(dx=0.5), False)  # off-plan, but not at a boundary
    assert new is None and after == status
    assert fake.planned() == []


def test_the_plan_end_plans_the_next_stage(started, fake):
    core, plan, status = started
    fake.current = 1
    new, after = core.step(FRAMES - 1, plan, status, SNAPSHOT, _objects(), True)  # the end outranks a request
    assert new is not None and new.start_tick == FRAMES - 1 and new.reference.stage[0] == 1
    assert after == CfGenStatus(
        stage=1,
        reached=1,
        replans=0,
        last_phase="approach",
        events=((0, "plan: stage 0 (carry-box box)"), (FRAMES - 1, "next: stage 1 (push-box box)")),
    )
    assert fake.planned() == [(1, False)] and fake.calls[0] == ("current_stage", 0)


@pytest.fixture
def placing(fake):
    """A replanner and a plan of stage 0 whose hands hold the object through crouch_place (ticks 0 to 4) and let go in recover."""
    core = Replanner(planner=fake)
    reference = _stage_reference(ROBOT, 0, (("crouch_place", 5), ("recover", 5)), hands_on=("crouch_place",))
    plan = Plan(reference, 0)
    status = CfGenStatus(stage=0, last_phase="crouch_place", events=((0, "plan: stage 0 (carry-box box)"),))
    return core, plan, status


def test_an_object_that_would_land_off_target_is_placed_again_before_the_hands_let_go(placing, fake):
    core, plan, status = placing
    fake.landings = {0: True}
    new, after = core.step(5, plan, status, SNAPSHOT, _objects(), False)  # recover's first frame: the hands let go
    assert new is not None and new.start_tick == 5 and fake.planned() == [(0, True)]  # from the held state
    assert after == replace(
        status,
        refinements=1,
        last_phase="approach",  # the new plan's first phase
        events=status.events + ((5, "refine: would land off target after crouch_place: stage 0 (carry-box box)"),),
    )
    assert after.replans == 0


def test_the_landing_is_judged_only_where_the_hands_let_go_and_within_the_refinements(placing, fake):
    core, plan, status = placing
    fake.landings = {0: True}
    # A phase boundary where the hands stay on: only noted.
    held = _stage_reference(ROBOT, 0, (("transport", 5), ("crouch_place", 5)), hands_on=("transport", "crouch_place"))
    transport = replace(status, last_phase="transport")
    assert core.step(5, Plan(held, 0), transport, SNAPSHOT, _objects(), False) == (
        None,
        replace(status, last_phase="crouch_place"),
    )
    # Refined enough already: the hands let go.
    spent = replace(status, refinements=MAX_REFINEMENTS)
    assert core.step(5, plan, spent, SNAPSHOT, _objects(), False) == (None, replace(spent, last_phase="recover"))
    # Landing on target: let go.
    fake.landings = {0: False}
    assert core.step(5, plan, status, SNAPSHOT, _objects(), False) == (None, replace(status, last_phase="recover"))
    assert fake.planned() == [] and [c for c in fake.calls if c[0] == "lands_off_target"] == [("lands_off_target", 0)] * 2


def test_refinements_count_per_stage(placing, fake):
    core, plan, status = placing
    fake.landings = {0: True}
    _, refined = core.step(5, plan, status, SNAPSHOT, _objects(), False)
    assert refined.refinements == 1 and refined.stage == 0
    end = _stage_reference(ROBOT, 0, (("recover", 3),))
    _, again = core.step(2, Plan(end, 0), refined, SNAPSHOT, _objects(), False)  # the same stage planned again: kept
    assert again.refinements == 1 and again.events[-1] == (2, "next: stage 0 (carry-box box)")
    fake.current = 1
    _, other = core.step(2, Plan(end, 0), refined, SNAPSHOT, _objects(), False)
    assert other.stage == 1 and other.refinements == 0


def test_a_refinement_that_cannot_be_planned_lets_go(placing, fake):
    core, plan, status = placing
    fake.landings = {0: True}
    fake.fail_plans = "carry-box: phase transport: IK missed its hands targets by 1.0 cm"
    new, after = core.step(5, plan, status, SNAPSHOT, _objects(), False)
    assert new is None  # the plan goes on: the hands let go
    assert after == replace(
        status,
        failed_plans=1,
        retry_tick=5 + REPLAN_RETRY_TICKS,
        last_phase="recover",
        events=status.events + ((5, "plan failed: carry-box: phase transport: IK missed its hands targets by 1.0 cm"),),
    )


def test_a_judged_landing_outranks_the_phase_check(placing, fake):
    """Hung 30 cm from its predicted pose but landing on the target: let go; not judged: the phase check replans."""
    core, plan, status = placing
    fake.landings = {0: False}
    assert core.step(5, plan, status, SNAPSHOT, _objects(dx=0.3), False) == (None, replace(status, last_phase="recover"))
    fake.landings = {}
    new, after = core.step(5, plan, status, SNAPSHOT, _objects(dx=0.3), False)
    assert after.replans == 1 and after.refinements == 0
    assert after.events[-1] == (5, "replan: object off-plan after crouch_place: stage 0 (carry-box box)")
    assert fake.planned() == [(0, True)]


def test_a_stage_planned_again_keeps_the_furthest_stage_reached(started, fake):
    core, plan, status = started
    fake.current = 1
    status = replace(status, stage=2, reached=2)
    new, after = core.step(FRAMES - 1, plan, status, SNAPSHOT, _objects(), False)
    assert after.stage == 1 and after.reached == 2
    assert fake.calls[0] == ("current_stage", 2)


def test_the_last_stage_done_stands_up(started, fake):
    core, plan, status = started
    fake.current = None
    new, after = core.step(12, plan, status, SNAPSHOT, _objects(), False)  # past the plan's end
    assert new is not None and new.start_tick == 12 and new.reference.phase_names == ("stand",)
    assert after == replace(status, stage=-1, events=status.events + ((12, "task complete"),))
    assert fake.calls[-1] == ("stand_up", ROBOT)


def test_a_stand_up_that_cannot_be_planned_holds_where_the_robot_is(started, fake):
    core, plan, status = started
    fake.current = None
    fake.fail_stand_up = "stand-up: the left leg cannot reach its foot target"
    objects = _objects(dx=0.3)
    new, after = core.step(FRAMES - 1, plan, status, SNAPSHOT, objects, False)
    assert after == replace(
        status,
        stage=-1,
        events=status.events + ((FRAMES - 1, "task complete (holding: stand-up: the left leg cannot reach its foot target)"),),
    )
    assert after.failed_plans == 0
    ref = new.reference
    assert ref.num_frames == 1 and ref.phase_names == ("hold",) and ref.object_names == ("box", "crate")
    np.testing.assert_array_equal(ref.pelvis_position[0], [0.1, -0.2, 0.74])
    np.testing.assert_array_equal(ref.joint_positions[0], ROBOT.joint_positions)
    np.testing.assert_array_equal(ref.object_poses[0], [objects.pose("box"), objects.pose("crate")])
    np.testing.assert_array_equal(ref.contacts[0], [False, False, True, True])


def test_a_monitor_request_replans_the_current_stage(started, fake):
    core, plan, status = started
    new, after = core.step(2, plan, status, SNAPSHOT, _objects(), True)
    assert new is not None and new.start_tick == 2
    assert after == replace(status, replans=1, events=status.events + ((2, "replan: monitor request: stage 0 (carry-box box)"),))
    assert fake.planned() == [(0, True)]


def test_a_monitor_request_at_the_plans_first_tick_is_ignored(started, fake):
    core, plan, status = started
    new, after = core.step(0, plan, status, SNAPSHOT, _objects(), True)
    assert new is None and after == status and fake.planned() == []


@pytest.mark.parametrize(
    ("dx", "yaw", "replans"),
    [
        (0.08, 0.0, 1),  # 8 cm > 5 cm
        (0.03, 0.0, 0),  # 3 cm
        (0.0, 0.22, 1),  # 0.25 m/rad * 0.22 rad = 5.5 cm
        (0.0, 0.18, 0),  # 4.5 cm
        (0.03, 0.1, 1),  # 3 cm + 2.5 cm
    ],
)
def test_the_phase_boundary_check(started, fake, dx, yaw, replans):
    core, plan, status = started
    new, after = core.step(APPROACH_FRAMES, plan, status, SNAPSHOT, _objects(dx, yaw), False)
    if replans:
        assert new is not None and new.start_tick == APPROACH_FRAMES and fake.planned() == [(0, True)]
        text = "replan: object off-plan after approach: stage 0 (carry-box box)"
        assert after == replace(status, replans=1, events=status.events + ((APPROACH_FRAMES, text),))
        assert after.last_phase == "approach"  # the new plan's first phase
    else:
        assert new is None and fake.planned() == []
        assert after == replace(status, last_phase="lift")


def test_the_phase_boundary_check_uses_its_threshold(fake):
    core = Replanner(planner=fake, phase_check_deviation=0.1)
    plan, status = core.initial(0, SNAPSHOT, _objects())
    assert core.phase_check_deviation == 0.1 and PHASE_CHECK_DEVIATION == 0.05
    assert core.step(APPROACH_FRAMES, plan, status, SNAPSHOT, _objects(0.08), False) == (None, replace(status, last_phase="lift"))
    assert core.step(APPROACH_FRAMES, plan, status, SNAPSHOT, _objects(0.12), False)[1].replans == 1


def test_no_phase_check_at_a_plans_first_frame(started, fake):
    core, plan, status = started
    status = replace(status, last_phase="lift")  # a phase "change" at frame 0
    assert core.step(0, plan, status, SNAPSHOT, _objects(0.5), False) == (None, status)


def test_a_replan_that_fails_keeps_the_plan_and_retries_later(started, fake):
    core, plan, status = started
    fake.fail_plans = "carry-box: phase lift: IK missed its hands targets by 9.9 cm"
    new, after = core.step(6, plan, status, SNAPSHOT, _objects(), True)
    assert new is None  # the caller keeps tracking ``plan``
    assert after == replace(
        status,
        failed_plans=1,
        retry_tick=6 + REPLAN_RETRY_TICKS,
        last_phase="lift",
        events=status.events + ((6, "plan failed: carry-box: phase lift: IK missed its hands targets by 9.9 cm"),),
    )
    assert after.replans == 0 and REPLAN_RETRY_TICKS == 25
    for tick in (7, 9, 30):  # the plan's end (tick 9) and an off-plan boundary wait too
        assert core.step(tick, plan, after, SNAPSHOT, _objects(0.5), True) == (None, after)
    assert fake.planned() == [(0, True)]
    fake.fail_plans = None
    new, retried = core.step(31, plan, after, SNAPSHOT, _objects(), False)  # past the end: the next stage
    assert new is not None and new.start_tick == 31
    assert retried.failed_plans == 1 and retried.events[-1] == (31, "next: stage 0 (carry-box box)")


def test_consecutive_failures_count_the_failed_plans_since_the_last_plan_that_succeeded(started, fake):
    core, plan, status = started
    assert status.consecutive_failures == 0
    fake.fail_plans = "carry-box: phase lift: IK missed its hands targets by 9.9 cm"
    tick, after = 6, status
    for n in (1, 2, 3):  # each retry that fails again adds one
        new, after = core.step(tick, plan, after, SNAPSHOT, _objects(), True)
        assert new is None and after.consecutive_failures == n == after.failed_plans
        tick = after.retry_tick
    fake.fail_plans = None
    new, after = core.step(tick, plan, after, SNAPSHOT, _objects(), True)
    assert new is not None and after.consecutive_failures == 0 and after.failed_plans == 3
    fake.fail_plans = "carry-box: no contact"
    _, after = core.step(tick + 1, new, after, SNAPSHOT, _objects(), True)
    assert after.consecutive_failures == 1 and after.failed_plans == 4


def test_a_next_stage_that_fails_is_counted_too(started, fake):
    core, plan, status = started
    fake.current, fake.fail_plans = 1, "push-box: no contact"
    new, after = core.step(FRAMES - 1, plan, status, SNAPSHOT, _objects(), False)
    assert new is None and after.stage == 0 and after.reached == 0
    assert (after.failed_plans, after.retry_tick, after.events[-1]) == (
        1,
        FRAMES - 1 + 25,
        (FRAMES - 1, "plan failed: push-box: no contact"),
    )


@pytest.fixture
def done(started, fake):
    core, plan, status = started
    fake.current = None
    stand, status = core.step(FRAMES - 1, plan, status, SNAPSHOT, _objects(), False)
    fake.calls.clear()
    return core, stand, status


def test_after_completion_nothing_happens_while_the_task_stays_done(done, fake):
    core, stand, status = done
    for tick in (FRAMES, FRAMES + 2, 500):  # the stand-up's end, a request: nothing
        assert core.step(tick, stand, status, SNAPSHOT, _objects(0.5), True) == (None, status)
    assert fake.planned() == [] and fake.calls == [("current_stage", 0)] * 3


def test_a_task_undone_after_completion_is_replanned(done, fake):
    core, stand, status = done
    fake.current = 0
    new, after = core.step(40, stand, status, SNAPSHOT, _objects(), False)
    assert new is not None and new.start_tick == 40
    assert after == replace(
        status,
        stage=0,
        replans=1,
        last_phase="approach",
        events=status.events + ((40, "replan: task undone: stage 0 (carry-box box)"),),
    )
    assert fake.planned() == [(0, True)]


def test_a_task_undone_that_cannot_be_replanned_waits_for_the_retry_tick(done, fake):
    core, stand, status = done
    fake.current, fake.fail_plans = 0, "carry-box: box out of reach"
    new, after = core.step(40, stand, status, SNAPSHOT, _objects(), False)
    assert new is None
    assert after == replace(
        status, failed_plans=1, retry_tick=65, events=status.events + ((40, "plan failed: carry-box: box out of reach"),)
    )
    assert after.done and after.last_phase == status.last_phase
    assert core.step(64, stand, after, SNAPSHOT, _objects(), False) == (None, after)
    assert fake.planned() == [(0, True)]
    fake.fail_plans = None
    assert core.step(65, stand, after, SNAPSHOT, _objects(), False)[1].replans == 1


@pytest.mark.parametrize("value", [0.0, -0.05, math.nan, math.inf])
def test_a_bad_phase_check_threshold_is_refused(fake, value):
    with pytest.raises(ValueError, match=f"phase_check_deviation: must be positive and finite, got {value!r}"):
        Replanner(planner=fake, phase_check_deviation=value)


def test_with_replanning_off_only_the_stage_machine_plans(fake):
    core = Replanner(planner=fake, replanning=False)
    plan, status = core.initial(0, SNAPSHOT, _objects())
    fake.calls.clear()
    # A monitor request and an object far off-plan at a phase boundary: ignored, the phase noted.
    new, after = core.step(2, plan, status, SNAPSHOT, _objects(), True)
    assert new is None and after == status
    new, after = core.step(APPROACH_FRAMES, plan, status, SNAPSHOT, _objects(dx=0.5), True)
    assert new is None and after == replace(status, last_phase="lift") and fake.planned() == []
    # The plan's end still plans the next stage, and the task's end stands up.
    fake.current = 1
    new, after = core.step(FRAMES - 1, plan, after, SNAPSHOT, _objects(), False)
    assert new is not None and new.reference.stage[0] == 1 and after.replans == 0
    fake.current = None
    new, done = core.step(FRAMES - 1 + FRAMES, new, after, SNAPSHOT, _objects(), False)
    assert new is not None and done.done
    # A task undone after the end is left undone.
    fake.current = 0
    assert core.step(5 * FRAMES, new, done, SNAPSHOT, _objects(), False) == (None, done)


def test_a_stage_complete_mid_plan_ends_when_its_objects_rest_and_the_hands_are_off(started, fake, placing):
    core, plan, status = started
    fake.current = 1  # the stage machine says stage 0 is done (a kicked ball stopped in its region)
    new, after = core.step(3, plan, status, SNAPSHOT, _objects(), False)
    assert new is not None and new.reference.stage[0] == 1 and after.events[-1] == (3, "next: stage 1 (push-box box)")
    # ... not while an object still moves (it may roll out of the region again) ...
    rolling = _objects()
    moving = ObjectStates(rolling.names, rolling.poses, np.tile([0.2, 0.0, 0.0, 0.0, 0.0, 0.0], (2, 1)))
    new, after = core.step(3, plan, status, SNAPSHOT, moving, False)
    assert new is None and after == status
    # ... nor while the plan's hands are on it (a box being put down on its target is let go first).
    holding_core, holding_plan, holding_status = placing
    new, _ = holding_core.step(2, holding_plan, holding_status, SNAPSHOT, _objects(), False)
    assert new is None


def test_an_earlier_stage_undone_mid_plan_does_not_switch_the_plan(fake):
    # stack-boxes (eval seed 0): the base box, nudged by the box put on it, sat at the edge of its
    # tolerance, and the replanner switched between the two stages every few ticks.
    core = Replanner(planner=fake)
    fake.current = 1
    plan, status = core.initial(0, SNAPSHOT, _objects())
    assert status.stage == 1
    fake.calls.clear()
    fake.current = 0  # stage 0's object is off its target again, everything at rest, the hands off
    new, after = core.step(3, plan, status, SNAPSHOT, _objects(), False)
    assert new is None and after.stage == 1 and fake.planned() == []
    # At the plan's end the stage machine goes back to stage 0 (a stage undone by a later one).
    new, after = core.step(FRAMES - 1, plan, after, SNAPSHOT, _objects(), False)
    assert new is not None and after.stage == 0
