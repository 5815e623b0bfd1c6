"""One evaluation episode in the closed loop: `run_episode` runs it with `oc_drake.run.run_task` and returns its record.

A record is one JSON object (one line of ``episodes.jsonl``): the episode (task, seed, index,
digest), how it ran (executor, assist scale, disturbance) and what came of it:

- ``success``: the task's success as `oc-drake run` judges it, with CF-Gen's online replanning on
  (the paper's R_succ*); ``success_without_replans``: succeeded with no replan at all (a lower bound
  on the paper's R_succ, which runs with replanning switched off: an episode that needed a replan
  might still have succeeded without it).
- ``final_object_error_m``: `oc_drake.run.final_object_error` (``None`` for locomotion tasks);
  ``goal_distance_m`` for ``walk-to``.
- ``torso_tracking_error_m``: the mean over control ticks of the distance between the torso and
  its contact-flow target of the same tick (frame 0 of the logged flow, which is expressed about the
  torso); ``object_tracking_error_m``: the mean over ticks of the failure monitor's deviation of the
  objects from the plan's prediction (m-equivalent, yaw weighted; `oc_drake.monitor.object_deviation`).
- ``replans``, ``failed_plans``; ``drops``: the times an object fell (its centre moving down faster
  than `DROP_SPEED_M_S`, events at least `DROP_SEPARATION_S` apart: a placed object is lowered far
  slower); ``tipped_objects``: the boxes and suitcases that end on another face (`count_tipped`; a box
  resting on its side at its target completes its stage); ``disturbances``: how many the eval injected.
- ``stage_success``: for each stage, whether its object is at its target at the end
  (`oc_drake.tasks.stages.stage_complete`); one entry for a locomotion task (its success).
- ``assist_impulse_Ns``: the pelvis wrench's force impulse (assisted executor, or the policy's scaled assist).
- ``cause``: for a failed episode, why (`failure_cause`); ``None`` for a success.
- ``finite``: every logged robot, object and contact-flow value is finite (no NaN, no infinity).
- ``sim_time_s``, ``wall_time_s``, ``gave_up``, ``error``.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import threading
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from oc_drake.evaluation.protocol import LONG_TASKS, Episode, build
from oc_drake.logs import RunLog, read_run_log
from oc_drake.tasks.locomotion import LocomotionTask
from oc_drake.timing import CONTROL_PERIOD_S

DROP_SPEED_M_S = 1.0
"""An object whose centre moves down faster than this is falling, m/s (free fall reaches it in 0.1 s)."""
DROP_SEPARATION_S = 1.0
"""Falls closer together than this are one drop, s."""
RSS_PERIOD_S = 5.0
"""How often `run_episode` samples the process's resident memory, wall-clock s."""
RUN_FILES = ("log.mcap", "replay.html", "diagram.svg", "diagram.dot", "scene.yaml")
"""What `run_episode` deletes from an episode's run folder unless ``keep_runs`` (or ``keep_failed`` for a failed
episode); ``summary.json`` stays."""


@dataclass(frozen=True)
class EvalConfig:
    """How every episode of an eval runs (the same for each, so it is stored once, in ``eval.json``).

    Attributes:
        task: the task's name.
        executor: ``kinematic``, ``assisted`` or ``policy``.
        checkpoint: the policy file (``policy``), as given.
        assist_scale: the policy's scaled assist, in [0, 1].
        disturb: ``drop``, ``offset``, ``push`` or ``None``.
        max_time_s: simulated time per episode at most, s.
        keep_runs: keep every episode's log and replay (else only its ``summary.json``).
        keep_failed: keep them for the episodes that failed.
        replanning: CF-Gen's online replanning on (the paper's R_succ*) or off (its R_succ).
    """

    task: str
    executor: str
    checkpoint: str | None = None
    assist_scale: float = 0.0
    disturb: str | None = None
    max_time_s: float = 900.0
    keep_runs: bool = False
    replanning: bool = True
    keep_failed: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The fields, as JSON values."""
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> EvalConfig:
        """The inverse of `to_dict`."""
        return EvalConfig(**d)


def run_dir(root: Path, ep: Episode) -> Path:
    """Where episode ``ep``'s run files go under an eval's folder ``root``."""
    return root / "runs" / f"seed{ep.seed}" / f"{ep.index:05d}"


def run_episode(ep: Episode, config: EvalConfig, root: Path) -> dict[str, Any]:
    """Run ``ep`` in the closed loop and return its record (the module docstring).

    A run that raises is a failed episode (``cause`` ``"error: ..."``, the traceback's last line in
    ``error``), not a failed eval. ``root`` is the eval's folder (`run_dir`).
    """
    from oc_drake.run import run_task

    scene, task = build(ep)
    out = run_dir(root, ep)
    if out.exists():
        shutil.rmtree(out)  # a run the eval was interrupted in: it runs again from the start
    start = time.perf_counter()
    record: dict[str, Any] = {
        "task": ep.task,
        "seed": ep.seed,
        "index": ep.index,
        "digest": ep.digest,
        "executor": config.executor,
        "assist_scale": config.assist_scale,
        "disturb": config.disturb,
    }
    rss = _RssSampler()
    try:
        # One BLAS and one OpenMP thread (numpy's OpenBLAS, Drake's libgomp): a sum split over threads rounds
        # differently, so without this an episode's last bits depend on the process it runs in (a Ray worker
        # starts with OMP_NUM_THREADS=1, this process with one thread per core). A single robot gains nothing from more.
        with rss, threadpool_limits(limits=1):
            summary = run_task(
                scene,
                task,
                executor=config.executor,
                out_dir=out,
                seed=_run_seed(ep),
                checkpoint=None if config.checkpoint is None else Path(config.checkpoint),
                max_time_s=config.max_time_s,
                progress=False,
                disturb=config.disturb,
                assist_scale=config.assist_scale,
                replanning=config.replanning,
            )
    except Exception as e:  # noqa: BLE001 - an episode that crashes is a result, not the end of the eval
        record.update(_crashed(e, time.perf_counter() - start))
        record.update(rss.fields())
        return record
    log = read_run_log(out / "log.mcap")  # once: a 40-minute run's log is 300 MB
    record.update(outcome_record(summary, scene, task, log, config.max_time_s))
    if ep.task in LONG_TASKS:
        record.update(long_horizon_fields(summary, task, log, config.max_time_s))
    del log
    record.update(rss.fields())
    if not (config.keep_runs or (config.keep_failed and not record["success"])):
        for name in RUN_FILES:
            (out / name).unlink(missing_ok=True)
    return record


class _RssSampler:
    """The process's resident memory every `RSS_PERIOD_S` while the ``with`` block runs (Linux's /proc; else nothing)."""

    def __init__(self) -> None:
        self.samples: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._start = 0.0

    @staticmethod
    def rss_mb() -> float | None:
        try:
            with open("/proc/self/statm") as f:
                pages = int(f.read().split()[1])
        except (OSError, ValueError, IndexError):
            return None
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20

    def _sample(self) -> None:
        value = self.rss_mb()
        if value is not None:
            self.samples.append((time.perf_counter() - self._start, value))

    def _run(self) -> None:
        while not self._stop.wait(RSS_PERIOD_S):
            self._sample()

    def __enter__(self) -> _RssSampler:
        self._start = time.perf_counter()
        self._sample()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self._sample()

    def fields(self) -> dict[str, Any]:
        """``rss_mb``: [[wall s, MB], ...]; ``rss_growth``: `memory_growth` of it."""
        return {"rss_mb": [[round(t, 1), round(m, 1)] for t, m in self.samples], "rss_growth": memory_growth(self.samples)}


def memory_growth(samples: list[tuple[float, float]]) -> float | None:
    """How much the resident memory grew once warm, as a fraction; ``None`` under 10 samples.

    The median of the last fifth of ``samples`` over that of the second fifth, minus 1 (the first
    fifth is the build and the first plans).
    """
    if len(samples) < 10:
        return None
    values = [m for _, m in samples]
    n = len(values)
    warm = float(np.median(values[n // 5 : 2 * n // 5]))
    end = float(np.median(values[4 * n // 5 :]))
    return end / warm - 1.0


_NEXT = re.compile(r"^next: stage (\d+) ")


def long_horizon_fields(summary: dict[str, Any], task: Any, log: RunLog, duration_s: float) -> dict[str, Any]:
    """A long-horizon episode's record: survival and its rounds (the paper's long-horizon table).

    ``success`` becomes survival: the run lasted ``duration_s`` (or finished every round) without
    giving up and without an error. ``rounds``: the carries completed (each ``next`` event of the
    stage machine ends one); ``final_object_error_m``: the mean over those rounds of the placed
    object's distance from its target when the next round began.
    """
    times = np.asarray(log.objects.time)
    poses = np.asarray(log.objects.poses)
    errors = []
    for tick, text in summary.get("events", []):
        m = _NEXT.match(text)
        if m is None or int(m.group(1)) == 0:
            continue
        done = task.stages[int(m.group(1)) - 1]
        k = min(int(np.searchsorted(times, tick * CONTROL_PERIOD_S)), len(times) - 1)
        xy = poses[k, log.objects.names.index(done.object), :2]
        errors.append(float(np.linalg.norm(xy - np.asarray(done.target.position_xy))))
    complete = any(text.startswith("task complete") for _, text in summary.get("events", []))
    lasted = (summary.get("sim_time_s") or 0.0) >= duration_s - 1e-6 or complete
    survived = lasted and not summary.get("gave_up") and not summary.get("summary_error") and not summary.get("interrupted")
    return {
        "success": bool(survived),
        "success_without_replans": bool(survived) and summary.get("replans") == 0,
        "rounds": len(errors) + (1 if complete else 0),
        "final_object_error_m": float(np.mean(errors)) if errors else None,
        "stage_success": [],
        "cause": None if survived else failure_cause({"success": False}, summary, duration_s),
    }


def _run_seed(ep: Episode) -> int:
    """The seed `run_task` gets (it draws the offsets and pushes): fixed by the episode, like its scene."""
    return int(np.random.SeedSequence([ep.seed, ep.index, 7]).generate_state(1)[0])


def _crashed(e: Exception, wall: float) -> dict[str, Any]:
    last = traceback.format_exception_only(type(e), e)[-1].strip()
    return {
        "success": False,
        "success_without_replans": False,
        "final_object_error_m": None,
        "goal_distance_m": None,
        "torso_tracking_error_m": None,
        "object_tracking_error_m": None,
        "replans": None,
        "failed_plans": None,
        "drops": None,
        "tipped_objects": None,
        "disturbances": 0,
        "stage_success": [],
        "assist_impulse_Ns": None,
        "gave_up": None,
        "sim_time_s": None,
        "wall_time_s": wall,
        "error": last,
        "cause": f"error: {type(e).__name__}",
    }


def outcome_record(
    summary: dict[str, Any], scene: Any, task: Any, log: RunLog, max_time_s: float | None = None
) -> dict[str, Any]:
    """The record's outcome fields from a run's ``summary`` and its log (see the module docstring)."""
    from oc_drake.state import ObjectStates
    from oc_drake.tasks.stages import stage_complete

    flow = np.asarray(log.contact_flow.values)
    torso = float(np.mean(np.linalg.norm(flow[:, 0:3], axis=1))) if len(flow) else None
    deviation = np.asarray(log.deviation.deviation)
    obj_err = float(np.mean(deviation)) if len(deviation) and not isinstance(task, LocomotionTask) else None
    if isinstance(task, LocomotionTask):
        stages = [bool(summary.get("success"))]
        drops = tipped = 0
    else:
        poses = np.asarray(log.objects.poses)
        final = ObjectStates(tuple(log.objects.names), poses[-1].copy(), np.zeros((len(log.objects.names), 6)))
        stages = [bool(stage_complete(scene, s, final)) for s in task.stages]
        movable = [i for i, n in enumerate(log.objects.names) if scene.object(n).movable]
        drops = count_drops(np.asarray(log.objects.time), poses[:, movable, 2]) if movable else 0
        tipped = count_tipped(poses[-1], [scene.object(n).kind for n in log.objects.names], movable)
    arrays = (log.robot.base_position, log.robot.base_quaternion, log.robot.joint_positions, log.objects.poses, flow)
    record = {
        "finite": bool(all(np.all(np.isfinite(np.asarray(a))) for a in arrays)),
        "success": bool(summary.get("success")),
        "success_without_replans": bool(summary.get("success")) and summary.get("replans") == 0,
        "final_object_error_m": summary.get("final_object_error_m"),
        "goal_distance_m": summary.get("goal_distance_m"),
        "torso_tracking_error_m": torso,
        "object_tracking_error_m": obj_err,
        "replans": summary.get("replans"),
        "failed_plans": summary.get("failed_plans"),
        "drops": drops,
        "tipped_objects": tipped,
        "disturbances": len(summary.get("disturbances", [])) + len(summary.get("pushes", [])),
        "stage_success": stages,
        "assist_impulse_Ns": summary.get("assist_impulse_Ns"),
        "gave_up": summary.get("gave_up"),
        "sim_time_s": summary.get("sim_time_s"),
        "wall_time_s": summary.get("wall_time_s"),
        "error": summary.get("summary_error"),
    }
    record["cause"] = failure_cause(record, summary, max_time_s)
    return record


def count_tipped(poses: np.ndarray, kinds: list[str], movable: list[int]) -> int:
    """How many of the ``movable`` boxes and suitcases of ``poses`` (M, 7) lie on another face.

    Their frame's z more than 45 degrees from up (`oc_drake.tasks.stages.stage_complete` counts a box resting on any face).
    """
    from oc_drake.spatial import quat_to_rotation

    return sum(
        1
        for i in movable
        if kinds[i] in ("box", "suitcase") and float(quat_to_rotation(poses[i, 3:7])[2, 2]) < math.cos(math.pi / 4)
    )


def count_drops(time_s: np.ndarray, heights: np.ndarray) -> int:
    """How many times an object fell: ``heights`` (T, N) of N objects at ``time_s`` (T,) (see `DROP_SPEED_M_S`)."""
    t = np.asarray(time_s, dtype=float)
    z = np.asarray(heights, dtype=float).reshape(len(t), -1)
    if len(t) < 2:
        return 0
    dt = np.maximum(np.diff(t), CONTROL_PERIOD_S / 10)
    falling = np.diff(z, axis=0) / dt[:, None] < -DROP_SPEED_M_S
    drops = 0
    for j in range(z.shape[1]):
        last = -math.inf
        for k in np.flatnonzero(falling[:, j]):
            if t[k] - last >= DROP_SEPARATION_S:
                drops += 1
            last = float(t[k])
    return drops


def failure_cause(record: dict[str, Any], summary: dict[str, Any], max_time_s: float | None = None) -> str | None:
    """Why an episode failed, in a few words (``None`` for a success), first cause first.

    ``gave up: fell`` / ``gave up: planning`` / ``gave up: no progress`` (`oc_drake.run.GIVE_UP_FALLEN_S`,
    `GIVE_UP_FAILED_PLANS`, `GIVE_UP_STALLED_S`),
    ``robot not upright``, ``stages not complete at the time limit`` (``max_time_s``), ``stages undone
    after CF-Gen's task complete`` (the run ended when CF-Gen saw every stage done, and at the end one
    was not), ``objects not at rest``, else ``not at the goal``.
    """
    if record["success"]:
        return None
    if record.get("error"):
        return "error: summary"
    gave_up = summary.get("gave_up")
    if gave_up:
        if "fell" in gave_up:
            return "gave up: fell"
        return "gave up: no progress" if gave_up.startswith("no progress") else "gave up: planning"
    if summary.get("robot_upright") is False or summary.get("upright_throughout") is False:
        return "robot not upright" if summary.get("robot_upright") is False else "robot fell and rose"
    if not summary.get("stages_complete"):
        at_limit = max_time_s is not None and (summary.get("sim_time_s") or 0.0) >= max_time_s - 1e-6
        return "stages not complete at the time limit" if at_limit else "stages undone after CF-Gen's task complete"
    if summary.get("objects_at_rest") is False:
        return "objects not at rest"
    return "not at the goal"
