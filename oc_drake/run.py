"""`oc-drake run`: a task in the closed-loop diagram, with its log, replay and summary.

Executors: ``kinematic`` (the plan played back, no physics), ``assisted`` (the physical plant:
joint PD on the plan with static feedforward plus a bounded pelvis wrench, whose impulse every
summary reports) and ``policy`` (the plant driven by an exported CF-Track actor, absolute or
residual actions; ``assist_scale`` > 0 adds the assisted executor's pelvis wrench times it, and
the summary reports its impulse).

Tasks: a `Task` (objects and stages) or a `LocomotionTask` (``stand``, ``walk-to``: the robot
alone, judged by `oc_drake.tasks.locomotion`). ``disturb`` ``push`` kicks the pelvis at the
paper's intervals (`oc_drake.tasks.locomotion.push_schedule`, physical executors only).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator
from tqdm import tqdm

from oc_drake.assist import AssistGains
from oc_drake.diagram_svg import write_diagram
from oc_drake.disturb import (
    DISTURBANCES,
    DROP_AFTER_TRANSPORT_S,
    OFFSET_AT_S,
    Disturbance,
    dropped_pose,
    half_height,
    offset_pose,
    set_object_pose,
)
from oc_drake.errors import UsageError
from oc_drake.logs import RunLog, read_run_log
from oc_drake.models import g1
from oc_drake.models.scene import SceneSpec
from oc_drake.planning.output import replay_from_arrays
from oc_drake.planning.task_planner import TaskPlanner
from oc_drake.planning.walk import LocomotionPlanner
from oc_drake.replanning import FAILED_PREFIX
from oc_drake.runs import RunInterrupted, interruption, stop_on_signals, write_json, write_scene
from oc_drake.state import ObjectStates
from oc_drake.systems.assisted_executor import AssistedExecutor
from oc_drake.systems.closed_loop import AnyTask, ClosedLoop, build_assisted_loop, build_kinematic_loop, build_policy_loop
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.profiling import timing
from oc_drake.tasks.locomotion import LocomotionTask, push_schedule, stand_success, upright_throughout
from oc_drake.tasks.stages import REST_WINDOW_S, objects_at_rest, robot_fallen, robot_upright
from oc_drake.tasks.task import Task
from oc_drake.timing import CONTROL_PERIOD_S

if TYPE_CHECKING:
    from oc_drake.policy.onnx_policy import OnnxPolicy

EXECUTORS = ("kinematic", "assisted", "policy")
PHYSICAL_EXECUTORS = ("assisted", "policy")
RUN_DISTURBANCES = (*DISTURBANCES, "push")
"""What ``disturb`` may name: the object disturbances of `oc_drake.disturb` and the pelvis pushes."""
SETTLE_S = 0.5
"""Simulated time after the task completes and the robot has stood up, s."""
GIVE_UP_FALLEN_S = 3.0
"""A physics run ends, failed, once the robot has lain fallen (`robot_fallen`) for this long: it cannot progress
(nothing stands it up again), and the summary's ``gave_up`` says so instead of the run going on to its time limit."""
GIVE_UP_FAILED_PLANS = 20
"""A run ends, failed, once this many plans in a row have raised `PlanningError` (`CfGenStatus.consecutive_failures`;
a failed plan is retried `oc_drake.replanning.REPLAN_RETRY_TICKS` later, so at least 10 s of simulated time of
retries): CF-Gen cannot plan from where the robot and the objects are, and trying on to the time limit only costs
wall time."""
GIVE_UP_STALLED_S = 300.0
"""A run ends, failed, once the current stage's object has come no nearer its target (by `GIVE_UP_PROGRESS_M`) for
this long, s (`StallWatch`): its plans succeed, but the robot cannot carry them out (a box fallen under a shelf's
board, a robot walking into a table). Successful carry-box episodes take at most about 270 s in all (evals of
2026-12-25), so a stage that has not moved its object 5 cm nearer in 300 s is stuck."""
GIVE_UP_PROGRESS_M = 0.05
"""See `GIVE_UP_STALLED_S`, m."""
CHUNK_S = 0.1
"""Simulated time per `Simulator.AdvanceTo` call of the run loop (progress bar, disturbances, the end check), s."""


@dataclass
class StallWatch:
    """Whether the current stage's object has come no nearer its target for a while (`GIVE_UP_STALLED_S`).

    `update` takes the time, the stage being worked on and its object's distance from the target. A new stage (or
    the same one again after another) starts the watch afresh; within a stage, only a distance `progress_m` under
    the best so far counts as progress.
    """

    stalled_s: float = GIVE_UP_STALLED_S
    progress_m: float = GIVE_UP_PROGRESS_M
    stage: int | None = None
    best: float = float("inf")
    since: float = 0.0

    def update(self, t: float, stage: int, distance: float) -> bool:
        """Record ``distance`` (m) for ``stage`` at ``t`` (s); whether the stage has stalled."""
        if stage != self.stage:
            self.stage, self.best, self.since = stage, distance, t
            return False
        if distance < self.best - self.progress_m:
            self.best, self.since = distance, t
        return t - self.since >= self.stalled_s - 1e-9


def stage_distance(task: Task, stage: int, objects: ObjectStates) -> float:
    """How far (x, y) stage ``stage``'s object is from its target, m."""
    st = task.stages[stage]
    xy = objects.poses[objects.names.index(st.object), :2]
    return float(np.linalg.norm(xy - np.asarray(st.target.position_xy)))


def final_object_error(task: Task, objects_names: tuple[str, ...], poses: np.ndarray) -> float:
    """Largest x, y distance of an object from the target of the last stage that moves it, m."""
    last: dict[str, Any] = {}
    for stage in task.stages:
        last[stage.object] = stage.target.position_xy
    return max(float(np.linalg.norm(poses[objects_names.index(name), :2] - np.asarray(xy))) for name, xy in last.items())


def load_checkpoint(checkpoint: Path | None) -> OnnxPolicy:
    """The policy file ``checkpoint`` loaded for the policy executor (nothing in it runs: `load_policy`).

    Raises:
        UsageError: for ``--checkpoint``: no file given, or one that is not a policy the executor runs
            (the loader's `InvalidPolicyError` as its cause).
    """
    from oc_drake.errors import InvalidPolicyError
    from oc_drake.systems.policy_executor import load_executor_policy

    if checkpoint is None:
        raise UsageError("--checkpoint", "the policy executor needs a policy file (.onnx, oc_drake.policy.model.export_onnx)")
    try:
        return load_executor_policy(checkpoint)
    except InvalidPolicyError as e:
        raise UsageError("--checkpoint", str(e)) from e


def check_run_options(executor: str, task: AnyTask, disturb: str | None, assist_scale: float) -> None:
    """Refuse an executor, disturbance or assist scale that `run_task` cannot run with ``task``.

    Raises:
        UsageError: naming ``--executor``, ``--disturb`` or ``--assist-scale``.
    """
    if executor not in EXECUTORS:
        raise UsageError("--executor", f"unknown executor {executor!r} (known: {', '.join(EXECUTORS)})")
    if not (np.isfinite(assist_scale) and 0.0 <= assist_scale <= 1.0):
        raise UsageError("--assist-scale", f"must lie in [0, 1], got {assist_scale!r}")
    if assist_scale != 0.0 and executor != "policy":
        raise UsageError("--assist-scale", f"goes with --executor policy; the {executor} executor takes no scaled assist")
    if disturb is not None and disturb not in RUN_DISTURBANCES:
        raise UsageError("--disturb", f"unknown disturbance {disturb!r} (known: {', '.join(RUN_DISTURBANCES)})")
    if disturb in DISTURBANCES and isinstance(task, LocomotionTask):
        raise UsageError("--disturb", f"{disturb} moves the task's object; {task.name} has none (push kicks the robot)")
    if disturb == "push" and executor not in PHYSICAL_EXECUTORS:
        raise UsageError("--disturb", f"push kicks the plant's pelvis; the {executor} executor has no physics")


def run_task(
    scene: SceneSpec,
    task: AnyTask,
    *,
    executor: str,
    out_dir: Path,
    seed: int | None = None,
    checkpoint: Path | OnnxPolicy | None = None,
    max_time_s: float = 900.0,
    progress: bool = True,
    meshcat: Any = None,
    disturb: str | None = None,
    gains: AssistGains | None = None,
    assist_scale: float = 0.0,
    replanning: bool = True,
) -> dict[str, Any]:
    """Run ``task`` until it completes (or ``max_time_s``); write ``log.mcap``, ``replay.html``, ``summary.json``, ``diagram.svg``.

    A run stopped early still closes its log and writes every file, ``summary.json`` saying
    ``"interrupted": true``, by what (``"interrupted_by"``) and the ``sim_time_s`` reached: SIGINT or
    SIGTERM (handled only while it simulates, `oc_drake.runs.stop_on_signals`) end it after the
    current step with `oc_drake.runs.RunInterrupted` (exit status 130 or 143); an exception inside
    the simulation is raised again once the files are written (exit status 1).

    Args:
        scene: the scene.
        task: the task.
        executor: ``kinematic``, ``assisted`` or ``policy``.
        out_dir: where the files go (made if missing).
        seed: the scene's seed (recorded; it also seeds ``disturb offset``).
        checkpoint: the policy file (``policy``: ONNX, `oc_drake.policy.model.export_onnx`), or the policy
            already loaded (`load_checkpoint`); a file that is not a policy the executor runs raises
            `UsageError` for ``--checkpoint`` (from the loader's `InvalidPolicyError`).
        max_time_s: simulated time at most, s.
        progress: show a progress bar over simulated time.
        meshcat: a `pydrake.geometry.Meshcat` to draw the physical loop in, live (run at real time), or ``None``.
        disturb: ``drop`` or ``offset`` (`oc_drake.disturb`, tasks with objects), ``push`` (the pelvis,
            physical executors), or ``None``.
        gains: the assisted executor's gains (`oc_drake.assist.AssistGains`), also those of the
            policy loop's scaled assist.
        assist_scale: ``policy`` only: the assisted executor's pelvis wrench times this, in [0, 1],
            added to the policy's loop (0: none).
        replanning: ``False`` switches CF-Gen's online replanning off (`oc_drake.replanning.Replanner`;
            the summary's ``replanning`` says which).
    """
    check_run_options(executor, task, disturb, assist_scale)
    policy = None
    if executor == "policy":
        from oc_drake.policy.onnx_policy import OnnxPolicy

        policy = checkpoint if isinstance(checkpoint, OnnxPolicy) else load_checkpoint(checkpoint)
    if meshcat is not None and executor not in PHYSICAL_EXECUTORS:
        raise UsageError(
            "--meshcat", f"draws the plant's scene graph, which the {executor} executor has none of; open replay.html instead"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    log_path = out_dir / "log.mcap"
    loop: ClosedLoop
    if executor == "kinematic":
        loop = build_kinematic_loop(scene, task, log_path=log_path, replanning=replanning)
    elif executor == "assisted":
        loop = build_assisted_loop(scene, task, log_path=log_path, gains=gains, meshcat=meshcat, replanning=replanning)
    else:
        assert policy is not None
        loop = build_policy_loop(
            scene,
            task,
            checkpoint=policy,
            log_path=log_path,
            meshcat=meshcat,
            assist_scale=assist_scale,
            gains=gains,
            replanning=replanning,
        )
    simulator = Simulator(loop.diagram)
    if loop.scene is not None:
        loop.scene.set_initial_state(loop.scene.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
    disturbances: list[Disturbance] = []
    rng = np.random.default_rng(seed)
    push_times, push_velocities = push_schedule(rng, max_time_s) if disturb == "push" else (np.zeros(0), np.zeros((0, 3)))
    pushes: list[dict[str, Any]] = []
    context = simulator.get_mutable_context()
    cf_context = loop.cf_gen.GetMyContextFromRoot(context)
    error: Exception | None = None
    keyboard_interrupt = False
    gave_up: str | None = None
    # The timer is deactivated and the signal handlers restored however the run ends.
    with timing() as timer, stop_on_signals() as stop:
        start = time.perf_counter()
        if loop.visualizer is not None:
            loop.visualizer.StartRecording()
        bar = tqdm(total=round(max_time_s, 3), desc="simulating", unit="s sim", disable=not progress, leave=False)
        try:
            simulator.Initialize()
            done_at = None
            transport_since: float | None = None
            fallen_since: float | None = None
            stall = StallWatch(GIVE_UP_STALLED_S, GIVE_UP_PROGRESS_M)
            t = 0.0
            while t < max_time_s - 1e-9 and stop.signal is None:
                step = min(CHUNK_S, max_time_s - t)
                if disturb == "offset" and not disturbances and t < OFFSET_AT_S <= t + step:
                    step = OFFSET_AT_S - t
                due_push = len(pushes) < len(push_times) and push_times[len(pushes)] <= t + step + 1e-9
                if due_push:
                    step = float(push_times[len(pushes)]) - t
                t = round(t + step, 10)
                simulator.AdvanceTo(t)
                bar.update(round(step, 3))
                status = loop.cf_gen.status(cf_context)
                if due_push:
                    pushes.append(_push(loop, context, t, push_velocities[len(pushes)]))
                if status.consecutive_failures >= GIVE_UP_FAILED_PLANS:
                    last = status.events[-1][1].removeprefix(FAILED_PREFIX)
                    gave_up = f"planning failed {status.consecutive_failures} times in a row (last: {last})"
                    break
                if isinstance(task, Task) and not status.done:
                    objects = loop.cf_gen.objects_input.Eval(cf_context)
                    if stall.update(t, status.stage, stage_distance(task, status.stage, objects)):
                        st = task.stages[status.stage]
                        gave_up = (
                            f"no progress: stage {status.stage} ({st.skill} {st.object}) brought its object no "
                            f"{GIVE_UP_PROGRESS_M * 100:.0f} cm nearer its target in {GIVE_UP_STALLED_S:.0f} s"
                        )
                        break
                if executor != "kinematic":
                    if not robot_fallen(loop.cf_gen.robot_input.Eval(cf_context).state):
                        fallen_since = None
                    else:
                        fallen_since = t if fallen_since is None else fallen_since
                        if t - fallen_since >= GIVE_UP_FALLEN_S - 1e-9:
                            gave_up = f"the robot fell: on the floor from {fallen_since:.1f} s on"
                            break
                if isinstance(task, LocomotionTask):
                    # A stand lasts the run; a walk ends SETTLE_S into the hold that follows it.
                    if task.name == "walk-to" and isinstance(loop.planner, LocomotionPlanner):
                        plan = loop.cf_gen.plan_output.Eval(cf_context)
                        if loop.planner.walk_played_out(plan.reference, plan.frame(control_tick(t))):
                            done_at = done_at if done_at is not None else t
                            if t - done_at >= SETTLE_S:
                                break
                        else:
                            done_at = None
                    continue
                if disturb in DISTURBANCES and not disturbances:
                    transport_since = transport_since if transport_since is not None or status.last_phase != "transport" else t
                    due = (
                        t >= OFFSET_AT_S
                        if disturb == "offset"
                        else transport_since is not None and t - transport_since >= DROP_AFTER_TRANSPORT_S
                    )
                    if due:
                        disturbances.append(_disturb(disturb, loop, context, task, scene, t, rng))
                if status.done:
                    # Done: let the stand-up CF-Gen planned play out, then settle.
                    plan = loop.cf_gen.plan_output.Eval(cf_context)
                    if plan.frame(control_tick(t)) >= plan.reference.num_frames - 1:
                        done_at = done_at if done_at is not None else t
                        if t - done_at >= SETTLE_S:
                            break
        except KeyboardInterrupt:  # a second Ctrl-C, or one the handler could not catch
            keyboard_interrupt = True
        except Exception as e:  # inside the simulation: the run ends here, with its files, and raises it again
            error = e
        bar.close()
        wall = time.perf_counter() - start
        if loop.visualizer is not None:
            loop.visualizer.StopRecording()
            loop.visualizer.PublishRecording()
    interrupted_by = interruption(error) if error is not None else "KeyboardInterrupt" if keyboard_interrupt else stop.signal
    assert loop.logger is not None
    loop.logger.close()
    log = read_run_log(log_path)
    sim_time = float(context.get_time())
    summary: dict[str, Any] = {
        "task": task.name,
        "executor": executor,
        "seed": seed,
        "interrupted": interrupted_by is not None,
        "interrupted_by": interrupted_by,
        "gave_up": gave_up,
        "replanning": replanning,
    }
    events: list[list[Any]] = []
    try:
        if isinstance(task, LocomotionTask):
            summary.update(_locomotion_outcome(loop, context, task, log, sim_time))
        else:
            summary.update(_outcome(loop, context, task, log, sim_time))
        events = [list(e) for e in loop.cf_gen.status(cf_context).events]
    except Exception as e:
        if error is None:
            raise
        summary["summary_error"] = interruption(e)  # the state the exception left cannot be evaluated
    if executor == "policy":
        summary["assist_scale"] = assist_scale
    summary.update(
        {
            "disturbances": [vars(d) for d in disturbances],
            "pushes": pushes,
            "sim_time_s": sim_time,
            "wall_time_s": wall,
            "realtime_factor": sim_time / wall if wall > 0 else None,
            "systems_ms": timer.summary(),
            "timing_table": timer.table(wall),
            "events": events,
        }
    )
    write_json(out_dir / "summary.json", summary)
    write_scene(out_dir / "scene.yaml", scene)
    if error is None or len(log.robot.time) > 0:
        replay_from_arrays(
            scene,
            log.robot.time,
            log.robot.base_position,
            log.robot.base_quaternion,
            log.robot.joint_positions,
            log.objects.names,
            log.objects.poses,
            out_dir / "replay.html",
        )
    write_diagram(loop.diagram, out_dir / "diagram.svg")
    if error is not None:
        error.add_note(f"oc_drake: the run stopped at t = {sim_time:.3f} s; its log.mcap and summary.json are in {out_dir}")
        raise error
    if interrupted_by is not None:
        print(
            f"interrupted by {interrupted_by} at t = {sim_time:.1f} s simulated; wrote {out_dir}/: summary.json, log.mcap, "
            "replay.html, diagram.svg, scene.yaml",
            file=sys.stderr,
        )
        raise RunInterrupted(interrupted_by, summary, out_dir)
    return summary


def _outcome(loop: ClosedLoop, context: Any, task: Task, log: RunLog, sim_time: float) -> dict[str, Any]:
    """The summary's account of the task at the end of a run: success, stages, rest, replans, the assist's impulse."""
    planner = loop.planner
    if not isinstance(planner, TaskPlanner):
        raise TypeError(f"a task with objects is judged by a TaskPlanner, not a {type(planner).__name__}")
    cf_context = loop.cf_gen.GetMyContextFromRoot(context)
    status = loop.cf_gen.status(cf_context)
    objects = loop.cf_gen.objects_input.Eval(cf_context)
    robot = loop.cf_gen.robot_input.Eval(cf_context)
    # The objects REST_WINDOW_S before the end, from the log (rest is judged on the mean speed over that window).
    back = min(len(log.objects.time) - 1, round(REST_WINDOW_S / CONTROL_PERIOD_S))
    window = float(log.objects.time[-1] - log.objects.time[-1 - back]) if back > 0 else 0.0
    before = ObjectStates(tuple(log.objects.names), log.objects.poses[-1 - back].copy(), np.zeros((len(log.objects.names), 6)))
    before = _in_order(before, objects.names)
    at_rest = window > 0 and objects_at_rest(before, objects, planner.object_names, window)
    impulse_f, impulse_t = _impulses(loop, context)
    return {
        "success": window > 0 and bool(planner.task_success(objects, before, window, robot.state)),
        "stages_complete": bool(planner.success(objects)),
        "objects_at_rest": at_rest,
        "robot_upright": robot_upright(robot.state),
        "final_object_error_m": final_object_error(task, objects.names, objects.poses),
        "replans": status.replans,
        "failed_plans": status.failed_plans,
        "assist_impulse_Ns": impulse_f,
        "assist_angular_impulse_Nms": impulse_t,
        "mean_assist_force_N": impulse_f / sim_time if sim_time > 0 else 0.0,
    }


def _impulses(loop: ClosedLoop, context: Any) -> tuple[float, float]:
    """The assist's force (N s) and torque (N m s) impulses so far: the assisted executor's or the scaled assist's."""
    if isinstance(loop.executor, AssistedExecutor):
        return loop.executor.impulses(loop.executor.GetMyContextFromRoot(context))
    if loop.assist is not None:
        return loop.assist.impulses(loop.assist.GetMyContextFromRoot(context))
    return 0.0, 0.0


def _locomotion_outcome(loop: ClosedLoop, context: Any, task: LocomotionTask, log: RunLog, sim_time: float) -> dict[str, Any]:
    """The summary's account of a locomotion task (`oc_drake.tasks.locomotion`): success, the goal, uprightness, the assist."""
    cf_context = loop.cf_gen.GetMyContextFromRoot(context)
    status = loop.cf_gen.status(cf_context)
    robot = loop.cf_gen.robot_input.Eval(cf_context).state
    upright_all = upright_throughout(log.robot.base_position, log.robot.base_quaternion)
    upright = robot_upright(robot)
    distance: float | None = None
    heading: float | None = None
    if task.name == "stand":
        complete = stand_success(True, sim_time)  # held for as long as a stand must
        success = stand_success(upright_all, sim_time)
    else:
        distance, heading_rad = task.goal_errors(robot)
        heading = float(np.degrees(heading_rad))
        complete = task.at_goal(robot)
        success = complete and upright
    impulse_f, impulse_t = _impulses(loop, context)
    return {
        "success": bool(success),
        "stages_complete": bool(complete),
        "objects_at_rest": None,
        "robot_upright": upright,
        "upright_throughout": upright_all,
        "goal": None if task.goal is None else list(task.goal),
        "goal_distance_m": distance,
        "goal_heading_error_deg": heading,
        "final_object_error_m": None,
        "replans": status.replans,
        "failed_plans": status.failed_plans,
        "assist_impulse_Ns": impulse_f,
        "assist_angular_impulse_Nms": impulse_t,
        "mean_assist_force_N": impulse_f / sim_time if sim_time > 0 else 0.0,
    }


def _push(loop: ClosedLoop, context: Any, t: float, velocity: np.ndarray) -> dict[str, Any]:
    """Add ``velocity`` (3,) m/s, world frame, to the pelvis's linear velocity in the running plant now."""
    assert loop.scene is not None  # pushes are refused for the kinematic loop
    plant = loop.scene.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    pelvis = plant.GetBodyByName(g1.BASE_BODY, loop.scene.robot)
    V = plant.EvalBodySpatialVelocityInWorld(plant_context, pelvis)
    before = np.array(V.translational())
    plant.SetFreeBodySpatialVelocity(plant_context, pelvis, SpatialVelocity(np.array(V.rotational()), before + velocity))
    return {
        "time_s": t,
        "velocity_m_s": [float(v) for v in velocity],
        "pelvis_velocity_before_m_s": [float(v) for v in before],
    }


def _in_order(states: ObjectStates, names: tuple[str, ...]) -> ObjectStates:
    """``states`` with its objects in the order of ``names``."""
    idx = [states.names.index(n) for n in names]
    return ObjectStates(tuple(names), states.poses[idx], states.velocities[idx])


def _disturb(
    kind: str, loop: ClosedLoop, context, task: Task, scene: SceneSpec, t: float, rng: np.random.Generator
) -> Disturbance:  # type: ignore[no-untyped-def]
    """Apply disturbance ``kind`` to the task's first object now."""
    name = task.stages[0].object
    objects = loop.cf_gen.objects_input.Eval(loop.cf_gen.GetMyContextFromRoot(context))
    before = objects.pose(name).copy()
    after = offset_pose(before, rng) if kind == "offset" else dropped_pose(before, half_height(scene, name))
    set_object_pose(loop, context, name, after)
    return Disturbance(kind, name, t, tuple(float(x) for x in before), tuple(float(x) for x in after))
