"""Episode sources of the training env: a library of CF-Gen plans built ahead, refreshed in the background.

Sources (``--skills`` of ``python -m train references``):

- the meta-skills (`oc_drake.planning.goals.SKILLS`): a random scene and goal from
  `oc_drake.planning.scenarios.random_scenario`, planned as a one-stage task;
- the chaining tasks (`oc_drake.tasks.chains.CHAIN_TASKS`): `chain_scenario`, every stage planned in turn;
- ``stand``: a hold of the scene's standing pose for `STAND_DURATION_S` (locomotion training);
- ``walk-to``: CF-Gen's footstep walk (`walk_reference`) to a goal pose 1 to 3 m away.

Seeds. Evaluation uses scenario seeds below `TRAINING_SEED_BASE` (the evaluations and plan
baselines use 0 to 11 today). Library plan ``i`` (0-based, per source) of a library built with
``--seed S`` plans scenario seed ``TRAINING_SEED_BASE + S * SEEDS_PER_RUN + i``, so training never
sees an evaluation scene and libraries with different ``S`` never share one. A `BackgroundPlanner`
continues the library's stream at ``i = count, count + 1, ...``.

On disk, a library folder holds ``index.json`` (format, seed, count, sources, one entry per plan:
skill, seed, index, frames, file, scene; and the plans that raised `PlanningError`), and per plan
``<skill>/<skill>-<seed>.npz`` (the reference's arrays, read with ``allow_pickle=False``) and
``<skill>/<skill>-<seed>.yaml`` (its scene, `oc_drake.runs.write_scene`). `ReferenceLibrary`
loads and validates every file; a bad or foreign one is refused with an `InvalidLibraryError`
naming it.

Importing this module loads neither Drake nor MuJoCo; planning (`plan_scenario`) imports Drake's IK.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import queue as queue_module
import time
import traceback
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from oc_drake.errors import InvalidSceneError, OcDrakeError, PlanningError, UsageError
from oc_drake.models import g1
from oc_drake.models.scene import SceneSpec, load_scene, scene_from_dict
from oc_drake.planning.goals import SKILLS, object_states_from_scene, robot_state_from_scene
from oc_drake.planning.walk import walk_reference
from oc_drake.reference import Keyframe, Reference, hold_reference, reference_from_arrays
from oc_drake.state import RobotState
from oc_drake.tasks.chains import CHAIN_TASKS
from oc_drake.tasks.task import Task
from oc_drake.timing import CONTROL_PERIOD_S

FloatArray = NDArray[np.float64]

TRAINING_SEED_BASE: int = 1_000_000
"""Scenario seeds at or above this are training seeds; evaluation uses the ones below."""
SEEDS_PER_RUN: int = 1_000_000
"""Scenario seeds per library seed ``S`` (and the most plans per source one stream can give)."""
LOCOMOTION_SOURCES: tuple[str, ...] = ("stand", "walk-to")
"""The sources without objects."""
SOURCES: tuple[str, ...] = (*SKILLS, *CHAIN_TASKS, *LOCOMOTION_SOURCES)
"""Every source a library can hold."""
STAND_DURATION_S: float = 5.0
"""Length of a ``stand`` reference, s."""
WALK_DISTANCE_M: tuple[float, float] = (1.0, 3.0)
"""Range of a ``walk-to`` goal's distance from the start, m."""

LIBRARY_FORMAT = "oc_drake.reference_library"
"""``index.json``'s ``format``."""
LIBRARY_VERSION = 1
"""``index.json``'s ``version``."""
SEGMENT_FORMAT = "oc_drake.reference/1"
"""The ``format`` array of a plan file."""
INDEX = "index.json"
"""The library's index file."""
QUATERNION_TOLERANCE = 1e-6
"""A plan file's quaternion whose norm is farther than this from 1 is refused."""


class InvalidLibraryError(OcDrakeError, ValueError):
    """A library file is missing, malformed or not one of ours.

    Attributes:
        path: the offending file.
        reason: what is wrong with it (the key and the value or shape).
    """

    def __init__(self, path: Path | str, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class BackgroundPlannerError(OcDrakeError):
    """The background planning process failed (the message carries its traceback)."""


def scenario_seed(run_seed: int, index: int) -> int:
    """The scenario seed of plan ``index`` of a library built with ``run_seed`` (see the module docstring).

    Raises:
        ValueError: ``run_seed`` is negative, or ``index`` is outside [0, `SEEDS_PER_RUN`).
    """
    if run_seed < 0:
        raise ValueError(f"seed: must be at least 0, got {run_seed}")
    if not 0 <= index < SEEDS_PER_RUN:
        raise ValueError(f"index: must be in [0, {SEEDS_PER_RUN}), got {index}")
    return TRAINING_SEED_BASE + run_seed * SEEDS_PER_RUN + index


# ----------------------------------------------------------------------------------------------
# Scenarios and their plans


@dataclass(frozen=True)
class Scenario:
    """One source's random draw.

    Attributes:
        skill: the source (one of `SOURCES`).
        seed: the scenario seed.
        scene: the scene (no objects for the locomotion sources).
        task: the task for a meta-skill or chaining task, ``None`` for ``stand`` and ``walk-to``.
        walk_goal: (3,) ``walk-to``'s goal x, y (m) and yaw (rad); ``None`` otherwise.
    """

    skill: str
    seed: int
    scene: SceneSpec
    task: Task | None = None
    walk_goal: FloatArray | None = None


def make_scenario(skill: str, seed: int) -> Scenario:
    """The scenario of ``skill`` for ``seed`` (reproducible).

    Raises:
        ValueError: ``skill`` is not one of `SOURCES`.
    """
    if skill in SKILLS:
        from oc_drake.planning.scenarios import random_scenario
        from oc_drake.tasks.stages import single_skill_task

        scene, goal = random_scenario(skill, seed)
        return Scenario(skill, seed, scene, single_skill_task(goal))
    if skill in CHAIN_TASKS:
        from oc_drake.tasks.chains import chain_scenario

        scene, task = chain_scenario(skill, seed)
        return Scenario(skill, seed, scene, task)
    if skill in LOCOMOTION_SOURCES:
        rng = np.random.default_rng(seed)
        xy = rng.uniform(-1.0, 1.0, 2)
        yaw = float(rng.uniform(-math.pi, math.pi))
        scene = scene_from_dict({"name": f"{skill}-{seed}", "robot": {"position": [float(v) for v in xy], "yaw": yaw}})
        if skill == "stand":
            return Scenario(skill, seed, scene)
        distance = float(rng.uniform(*WALK_DISTANCE_M))
        bearing = float(rng.uniform(-math.pi, math.pi))
        goal_xy = xy + distance * np.array([math.cos(bearing), math.sin(bearing)])
        walk_goal = np.array([goal_xy[0], goal_xy[1], float(rng.uniform(-math.pi, math.pi))])
        return Scenario(skill, seed, scene, walk_goal=walk_goal)
    raise ValueError(f"skill: unknown source {skill!r} (known: {', '.join(SOURCES)})")


def stand_reference(robot: RobotState, duration_s: float = STAND_DURATION_S) -> Reference:
    """A hold of the robot's pose (both feet down, hands off) for ``duration_s``."""
    start = Keyframe(robot.base_position.copy(), robot.base_quaternion.copy(), robot.joint_positions.copy())
    return hold_reference(start, round(duration_s / CONTROL_PERIOD_S) + 1)


def plan_scenario(scenario: Scenario) -> Reference:
    """The reference for ``scenario``: CF-Gen's plan of its task, the stand, or the walk.

    Raises:
        PlanningError: CF-Gen could not plan it.
    """
    robot = robot_state_from_scene(scenario.scene)
    if scenario.skill == "stand":
        return stand_reference(robot)
    if scenario.skill == "walk-to":
        if scenario.walk_goal is None:
            raise ValueError("scenario: walk-to needs a walk_goal")
        return walk_reference(robot, scenario.walk_goal[:2], float(scenario.walk_goal[2]))
    if scenario.task is None:
        raise ValueError(f"scenario: {scenario.skill} needs a task")
    from oc_drake.planning.task_planner import TaskPlanner

    planner = TaskPlanner(scenario.scene, scenario.task)
    return planner.plan_all(robot, object_states_from_scene(scenario.scene)).reference


# ----------------------------------------------------------------------------------------------
# Plan files


def reference_arrays(skill: str, seed: int, reference: Reference) -> dict[str, NDArray[Any]]:
    """A plan file's arrays (no Python objects: strings are fixed-width unicode arrays)."""
    return {
        "format": np.array(SEGMENT_FORMAT),
        "skill": np.array(skill),
        "seed": np.array(seed, dtype=np.int64),
        "joint_names": np.array(g1.JOINT_NAMES),
        "dt": np.array(reference.dt, dtype=np.float64),
        "pelvis_position": reference.pelvis_position,
        "pelvis_quaternion": reference.pelvis_quaternion,
        "joint_positions": reference.joint_positions,
        "contacts": reference.contacts,
        "object_poses": reference.object_poses,
        "object_names": np.array(reference.object_names, dtype=np.str_).reshape(-1),
        "phase": reference.phase,
        "phase_names": np.array(reference.phase_names, dtype=np.str_).reshape(-1),
        "stage": reference.stage,
    }


def save_plan(path: Path, skill: str, seed: int, reference: Reference) -> None:
    """Write one plan file (compressed ``.npz``, atomically)."""
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    np.savez_compressed(tmp, **reference_arrays(skill, seed, reference))  # type: ignore[arg-type]
    tmp.replace(path)


def _read_npz(path: Path) -> dict[str, NDArray[Any]]:
    try:
        archive = np.load(path, allow_pickle=False)
    except OSError as e:
        raise InvalidLibraryError(path, f"cannot read it ({e})") from e
    except Exception as e:  # noqa: BLE001 - numpy raises many kinds for a file that is not an archive
        raise InvalidLibraryError(path, f"not an .npz archive of arrays ({type(e).__name__}: {e})") from e
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise InvalidLibraryError(path, "a single .npy array, not an .npz archive")
    out: dict[str, NDArray[Any]] = {}
    with archive:
        for key in archive.files:
            try:
                out[key] = archive[key]
            except ValueError as e:
                raise InvalidLibraryError(path, f"{key}: holds a pickled object array (refused: {e})") from e
            except Exception as e:  # noqa: BLE001 - a truncated or corrupted member
                raise InvalidLibraryError(path, f"{key}: cannot be read ({type(e).__name__}: {e})") from e
    return out


def _array(path: Path, arrays: dict[str, NDArray[Any]], key: str, kind: str, shape: tuple[int | None, ...]) -> NDArray[Any]:
    """``arrays[key]`` checked: present, of ``kind`` (``f`` float, ``i`` integer, ``b`` bool, ``U`` text), of ``shape``."""
    if key not in arrays:
        raise InvalidLibraryError(path, f"{key}: missing (not a reference plan file)")
    value = arrays[key]
    ok = {
        "f": np.issubdtype(value.dtype, np.floating),
        "i": np.issubdtype(value.dtype, np.integer),
        "b": value.dtype == np.bool_,
        "U": value.dtype.kind == "U",
    }[kind]
    if not ok:
        raise InvalidLibraryError(path, f"{key}: wrong dtype {value.dtype}")
    if len(value.shape) != len(shape) or any(s is not None and s != v for s, v in zip(shape, value.shape, strict=False)):
        wanted = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise InvalidLibraryError(path, f"{key}: expected shape {wanted}, got {value.shape}")
    if kind == "f" and not np.isfinite(value).all():
        raise InvalidLibraryError(path, f"{key}: holds a NaN or an infinity")
    return value


def load_plan(path: Path) -> tuple[str, int, Reference]:
    """Read and validate one plan file: ``(skill, seed, reference)``.

    Raises:
        InvalidLibraryError: the file is unreadable, not a plan file, or inconsistent (the message names the key).
    """
    arrays = _read_npz(path)
    fmt = arrays.get("format")
    if fmt is None or fmt.dtype.kind != "U" or fmt.shape != () or str(fmt) != SEGMENT_FORMAT:
        raise InvalidLibraryError(path, f"format: not a reference plan file (expected {SEGMENT_FORMAT!r}, got {fmt!r})")
    skill = str(_array(path, arrays, "skill", "U", ()))
    if skill not in SOURCES:
        raise InvalidLibraryError(path, f"skill: unknown source {skill!r}")
    seed = int(_array(path, arrays, "seed", "i", ()))
    names = tuple(str(n) for n in _array(path, arrays, "joint_names", "U", (g1.NUM_JOINTS,)))
    if names != g1.JOINT_NAMES:
        raise InvalidLibraryError(path, "joint_names: not the G1's canonical joint order")
    dt = float(_array(path, arrays, "dt", "f", ()))
    if abs(dt - CONTROL_PERIOD_S) > 1e-12:
        raise InvalidLibraryError(path, f"dt: expected {CONTROL_PERIOD_S}, got {dt}")
    position = _array(path, arrays, "pelvis_position", "f", (None, 3))
    T = position.shape[0]
    if T < 1:
        raise InvalidLibraryError(path, "pelvis_position: no frames")
    quaternion = _array(path, arrays, "pelvis_quaternion", "f", (T, 4))
    norm = np.linalg.norm(quaternion, axis=1)
    if np.abs(norm - 1.0).max() > QUATERNION_TOLERANCE:
        k = int(np.argmax(np.abs(norm - 1.0)))
        raise InvalidLibraryError(path, f"pelvis_quaternion: norm {norm[k]:.9g} at frame {k} (expected 1)")
    joints = _array(path, arrays, "joint_positions", "f", (T, g1.NUM_JOINTS))
    contacts = _array(path, arrays, "contacts", "b", (T, 4))
    object_names = tuple(str(n) for n in _array(path, arrays, "object_names", "U", (None,)))
    object_poses = _array(path, arrays, "object_poses", "f", (T, len(object_names), 7))
    phase_names = tuple(str(n) for n in _array(path, arrays, "phase_names", "U", (None,)))
    phase = _array(path, arrays, "phase", "i", (T,))
    if len(phase) and (phase.min() < 0 or phase.max() >= len(phase_names)):
        raise InvalidLibraryError(path, f"phase: labels must index phase_names (0..{len(phase_names) - 1})")
    stage = _array(path, arrays, "stage", "i", (T,))
    reference = reference_from_arrays(
        pelvis_position=position,
        pelvis_quaternion=quaternion,
        joint_positions=joints,
        contacts=contacts,
        object_poses=object_poses,
        object_names=object_names,
        phase=phase,
        phase_names=phase_names,
        stage=stage,
    )
    return skill, seed, reference


# ----------------------------------------------------------------------------------------------
# Building a library


@dataclass(frozen=True)
class LibraryEntry:
    """One planned segment.

    Attributes:
        skill: its source.
        seed: its scenario seed.
        reference: the plan.
        scene: its scene.
        file: the plan file it was read from (``None`` for a plan added in memory).
    """

    skill: str
    seed: int
    reference: Reference
    scene: SceneSpec
    file: Path | None = None

    def scenario(self) -> Scenario:
        """The scenario again (its task, or the walk's goal), drawn from the seed."""
        return make_scenario(self.skill, self.seed)


@dataclass(frozen=True)
class PlanFailure:
    """A plan that raised `PlanningError`.

    Attributes:
        skill: its source.
        seed: its scenario seed.
        error: the error's message.
    """

    skill: str
    seed: int
    error: str


@dataclass(frozen=True)
class BuildReport:
    """What `build_library` did.

    Attributes:
        directory: the library folder.
        planned: the plans written, per source.
        failures: the plans that raised `PlanningError`.
    """

    directory: Path
    planned: dict[str, int]
    failures: tuple[PlanFailure, ...]


def _plan_job(job: tuple[str, int, int]) -> tuple[str, int, int, Reference | None, dict[str, Any] | None, str | None]:
    """One build job (module level so that a worker process can run it)."""
    skill, seed, index = job
    scenario = make_scenario(skill, seed)
    try:
        reference = plan_scenario(scenario)
    except PlanningError as e:
        return skill, seed, index, None, None, str(e)
    return skill, seed, index, reference, scenario.scene.to_dict(), None


def build_library(
    out: Path,
    skills: Sequence[str],
    count: int,
    *,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
) -> BuildReport:
    """Plan ``count`` scenarios of each source into a new library folder ``out``.

    Args:
        out: the folder (created; it must not hold a library already).
        skills: the sources, each one of `SOURCES`.
        count: plans per source (scenario seeds `scenario_seed` ``(seed, 0..count-1)``).
        seed: the library seed ``S``.
        workers: planning processes (1 plans in this process).
        progress: show a tqdm progress bar.

    Raises:
        UsageError: an unknown source, a non-positive count or worker number, a negative seed, or
            ``out`` holds a library already (the flag of ``python -m train references`` it came from).
    """
    from tqdm import tqdm

    from oc_drake.runs import write_json, write_scene

    skills = list(dict.fromkeys(skills))
    for skill in skills:
        if skill not in SOURCES:
            raise UsageError("--skills", f"unknown source {skill!r} (known: {', '.join(SOURCES)})")
    if not skills:
        raise UsageError("--skills", "at least one source")
    if not 0 < count <= SEEDS_PER_RUN:
        raise UsageError("--count", f"must be in [1, {SEEDS_PER_RUN}], got {count}")
    if workers < 1:
        raise UsageError("--workers", f"must be at least 1, got {workers}")
    if seed < 0:
        raise UsageError("--seed", f"must be at least 0, got {seed}")
    out = Path(out)
    if (out / INDEX).exists():
        raise UsageError("--out", f"{out} holds a library already ({INDEX}); choose another folder")
    for skill in skills:
        (out / skill).mkdir(parents=True, exist_ok=True)
    jobs = [(skill, scenario_seed(seed, i), i) for i in range(count) for skill in skills]
    results: list[tuple[str, int, int, int, str | None]] = []  # skill, seed, index, frames, error
    bar = tqdm(total=len(jobs), desc="planning", unit="plan", disable=not progress)
    failed = 0

    def record(result: tuple[str, int, int, Reference | None, dict[str, Any] | None, str | None]) -> None:
        nonlocal failed
        skill, scen_seed, index, reference, scene, error = result
        if reference is not None and scene is not None:
            save_plan(out / skill / f"{skill}-{scen_seed}.npz", skill, scen_seed, reference)
            write_scene(out / skill / f"{skill}-{scen_seed}.yaml", scene_from_dict(scene))
            results.append((skill, scen_seed, index, reference.num_frames, None))
        else:
            failed += 1
            bar.set_postfix(failed=failed)
            results.append((skill, scen_seed, index, 0, error or "PlanningError"))
        bar.update(1)

    try:
        if workers == 1:
            for job in jobs:
                record(_plan_job(job))
        else:
            with mp.get_context("spawn").Pool(workers) as pool:
                for result in pool.imap_unordered(_plan_job, jobs, chunksize=1):
                    record(result)
    finally:
        bar.close()
    order = {skill: k for k, skill in enumerate(skills)}
    results.sort(key=lambda r: (order[r[0]], r[2]))
    entries, failures = [], []
    planned = dict.fromkeys(skills, 0)
    for skill, scen_seed, index, frames, error in results:
        if error is not None:
            failures.append(PlanFailure(skill, scen_seed, error))
            continue
        planned[skill] += 1
        entries.append(
            {
                "skill": skill,
                "seed": scen_seed,
                "index": index,
                "frames": frames,
                "file": f"{skill}/{skill}-{scen_seed}.npz",
                "scene": f"{skill}/{skill}-{scen_seed}.yaml",
            }
        )
    write_json(
        out / INDEX,
        {
            "format": LIBRARY_FORMAT,
            "version": LIBRARY_VERSION,
            "seed": seed,
            "count": count,
            "skills": skills,
            "seed_scheme": f"scenario seed = {TRAINING_SEED_BASE} + {SEEDS_PER_RUN} * seed + index",
            "entries": entries,
            "failed": [{"skill": f.skill, "seed": f.seed, "error": f.error} for f in failures],
        },
    )
    return BuildReport(out, planned, tuple(failures))


# ----------------------------------------------------------------------------------------------
# The library in memory


def _field(path: Path, data: dict[str, Any], key: str, kind: type | tuple[type, ...], where: str = "") -> Any:
    if key not in data:
        raise InvalidLibraryError(path, f"{where}{key}: missing")
    value = data[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise InvalidLibraryError(path, f"{where}{key}: wrong type {type(value).__name__} ({value!r:.60})")
    return value


def _inside(path: Path, directory: Path, relative: str, where: str) -> Path:
    candidate = (directory / relative).resolve()
    if Path(relative).is_absolute() or directory.resolve() not in candidate.parents:
        raise InvalidLibraryError(path, f"{where}: {relative!r} is not a path inside the library folder")
    return candidate


class ReferenceLibrary:
    """The planned segments of a library folder, validated, for sampling episodes.

    Args:
        directory: a folder written by `build_library` (``python -m train references``).

    Attributes:
        directory: that folder.
        seed: the library seed ``S`` it was built with.
        count: plans per source it was built with.
        failures: the plans that raised `PlanningError` during the build.

    Raises:
        InvalidLibraryError: ``index.json`` or any file it names is missing, malformed, not ours,
            or disagrees with the index (the message names the file).
    """

    def __init__(self, directory: Path | str) -> None:
        self.directory = Path(directory)
        index_path = self.directory / INDEX
        try:
            data = json.loads(index_path.read_text())
        except OSError as e:
            raise InvalidLibraryError(index_path, f"cannot read it ({e.strerror or e})") from e
        except ValueError as e:
            raise InvalidLibraryError(index_path, f"not JSON ({e})") from e
        if not isinstance(data, dict) or data.get("format") != LIBRARY_FORMAT:
            raise InvalidLibraryError(index_path, f"format: not a reference library index (expected {LIBRARY_FORMAT!r})")
        if data.get("version") != LIBRARY_VERSION:
            raise InvalidLibraryError(index_path, f"version: expected {LIBRARY_VERSION}, got {data.get('version')!r}")
        self.seed = int(_field(index_path, data, "seed", int))
        self.count = int(_field(index_path, data, "count", int))
        entries = _field(index_path, data, "entries", list)
        self.failures = tuple(
            PlanFailure(str(f.get("skill")), int(f.get("seed", -1)), str(f.get("error")))
            for f in _field(index_path, data, "failed", list)
            if isinstance(f, dict)
        )
        self._entries: dict[str, list[LibraryEntry]] = {}
        for k, item in enumerate(entries):
            where = f"entries[{k}]."
            if not isinstance(item, dict):
                raise InvalidLibraryError(index_path, f"entries[{k}]: expected an object")
            skill = _field(index_path, item, "skill", str, where)
            seed = _field(index_path, item, "seed", int, where)
            frames = _field(index_path, item, "frames", int, where)
            file = _inside(index_path, self.directory, _field(index_path, item, "file", str, where), f"{where}file")
            scene_file = _inside(index_path, self.directory, _field(index_path, item, "scene", str, where), f"{where}scene")
            file_skill, file_seed, reference = load_plan(file)
            if (file_skill, file_seed) != (skill, seed):
                raise InvalidLibraryError(
                    file, f"skill, seed: ({file_skill}, {file_seed}) differ from the index's ({skill}, {seed})"
                )
            if reference.num_frames != frames:
                raise InvalidLibraryError(file, f"frames: {reference.num_frames} differ from the index's {frames}")
            try:
                scene = load_scene(scene_file)
            except InvalidSceneError as e:
                raise InvalidLibraryError(scene_file, str(e)) from e
            self.add(LibraryEntry(skill, seed, reference, scene, file))

    @property
    def skills(self) -> tuple[str, ...]:
        """The sources with at least one plan."""
        return tuple(s for s, e in self._entries.items() if e)

    def entries(self, skill: str) -> tuple[LibraryEntry, ...]:
        """The plans of ``skill`` (empty when it has none)."""
        return tuple(self._entries.get(skill, ()))

    def __len__(self) -> int:
        return sum(len(e) for e in self._entries.values())

    def add(self, entry: LibraryEntry, *, max_per_skill: int | None = None) -> None:
        """Add a plan; with ``max_per_skill``, the oldest plans of its source make room."""
        plans = self._entries.setdefault(entry.skill, [])
        plans.append(entry)
        if max_per_skill is not None:
            del plans[: max(0, len(plans) - max_per_skill)]

    def sample(self, rng: np.random.Generator, skill: str | None = None) -> LibraryEntry:
        """A plan: a source uniformly among those with plans (or ``skill``), then a plan of it uniformly.

        Raises:
            KeyError: ``skill`` has no plans, or the library is empty.
        """
        skills = self.skills
        if skill is None:
            if not skills:
                raise KeyError("the library has no plans")
            skill = skills[int(rng.integers(len(skills)))]
        plans = self._entries.get(skill)
        if not plans:
            raise KeyError(f"no plans of {skill!r} (the library has {', '.join(skills) or 'none'})")
        return plans[int(rng.integers(len(plans)))]


# ----------------------------------------------------------------------------------------------
# Planning in the background


def _background_worker(skills: list[str], run_seed: int, start: int, stop: Any, out: Any) -> None:
    """The planning process: plan each source in turn at indices ``start, start + 1, ...`` until stopped."""

    def put(item: tuple[Any, ...]) -> bool:
        while not stop.is_set():
            try:
                out.put(item, timeout=0.1)
                return True
            except queue_module.Full:
                continue
        return False

    try:
        index = start
        while not stop.is_set() and index < SEEDS_PER_RUN:
            for skill in skills:
                if stop.is_set():
                    return
                seed = scenario_seed(run_seed, index)
                scenario = make_scenario(skill, seed)
                try:
                    reference = plan_scenario(scenario)
                except PlanningError as e:
                    if not put(("failed", skill, seed, str(e))):
                        return
                    continue
                if not put(("plan", skill, seed, reference_arrays(skill, seed, reference), scenario.scene.to_dict())):
                    return
            index += 1
        put(("done",))
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises it
        put(("error", traceback.format_exc()))


class BackgroundPlanner:
    """Keeps planning fresh scenarios in a separate process, for `ReferenceLibrary` to take in.

    Planning runs in another process (multiprocessing, the ``spawn`` start method) that puts each
    plan on a bounded queue; `collect` takes what is waiting without blocking and adds it to the
    library, so stepping never waits for a plan. The stream continues the library's scenario
    seeds (indices from the library's ``count`` on) unless ``seed`` and ``start`` say otherwise.

    Args:
        library: the library to add to.
        skills: the sources to plan (default: the library's).
        seed: the library seed ``S`` of the stream (default: the library's).
        start: the first plan index (default: the library's ``count``).
        queue_size: plans waiting at most (the planner pauses when the queue is full).
        max_per_skill: keep at most this many plans per source (the oldest make room).

    Attributes:
        added: plans added to the library so far.
        failures: plans that raised `PlanningError`.
    """

    def __init__(
        self,
        library: ReferenceLibrary,
        skills: Iterable[str] | None = None,
        *,
        seed: int | None = None,
        start: int | None = None,
        queue_size: int = 4,
        max_per_skill: int | None = None,
    ) -> None:
        self.library = library
        self.skills = list(skills) if skills is not None else list(library.skills)
        for skill in self.skills:
            if skill not in SOURCES:
                raise ValueError(f"skills: unknown source {skill!r} (known: {', '.join(SOURCES)})")
        if not self.skills:
            raise ValueError("skills: at least one source")
        self.seed = library.seed if seed is None else seed
        self.first_index = library.count if start is None else start
        scenario_seed(self.seed, self.first_index)  # checks both
        self.max_per_skill = max_per_skill
        self.added = 0
        self.failures: list[PlanFailure] = []
        context = mp.get_context("spawn")
        self._stop = context.Event()
        self._queue: Any = context.Queue(maxsize=queue_size)
        self._process = context.Process(
            target=_background_worker,
            args=(self.skills, self.seed, self.first_index, self._stop, self._queue),
            name="oc_drake-background-planner",
            daemon=True,
        )
        self._started = False
        self._done = False

    def start(self) -> BackgroundPlanner:
        """Start the planning process (once); returns ``self``."""
        if not self._started:
            self._process.start()
            self._started = True
        return self

    @property
    def alive(self) -> bool:
        """Whether the planning process runs."""
        return self._started and self._process.is_alive()

    def collect(self, *, block_s: float = 0.0) -> int:
        """Add the plans waiting on the queue to the library; returns how many were added.

        Args:
            block_s: wait up to this long for the first plan (0: never wait).

        Raises:
            BackgroundPlannerError: the planning process failed (with its traceback).
        """
        added = 0
        timeout: float | None = block_s if block_s > 0 else None
        while True:
            try:
                item = self._queue.get(timeout=timeout) if timeout else self._queue.get_nowait()
            except queue_module.Empty:
                break
            timeout = None
            kind = item[0]
            if kind == "plan":
                _, skill, seed, arrays, scene = item
                reference = _reference_from_arrays(arrays)
                self.library.add(LibraryEntry(skill, seed, reference, scene_from_dict(scene)), max_per_skill=self.max_per_skill)
                added += 1
            elif kind == "failed":
                self.failures.append(PlanFailure(item[1], item[2], item[3]))
            elif kind == "done":
                self._done = True
            else:
                raise BackgroundPlannerError(f"the background planner failed:\n{item[1]}")
        self.added += added
        return added

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop the planning process and wait for it (terminating it after ``timeout_s``)."""
        if not self._started:
            return
        self._stop.set()
        # Drain while waiting: a process exits only once its queue's buffered items are in the pipe.
        deadline = time.monotonic() + timeout_s
        while self._process.is_alive() and time.monotonic() < deadline:
            self._drop_waiting()
            self._process.join(0.05)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout_s)
        self._drop_waiting()
        self._queue.close()
        self._queue.join_thread()

    def _drop_waiting(self) -> None:
        while True:
            try:
                self._queue.get_nowait()
            except (queue_module.Empty, OSError, ValueError):
                return

    @property
    def exitcode(self) -> int | None:
        """The planning process's exit code (``None`` while it runs or before it starts)."""
        return self._process.exitcode if self._started else None

    def __enter__(self) -> BackgroundPlanner:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _reference_from_arrays(arrays: dict[str, NDArray[Any]]) -> Reference:
    return reference_from_arrays(
        pelvis_position=arrays["pelvis_position"],
        pelvis_quaternion=arrays["pelvis_quaternion"],
        joint_positions=arrays["joint_positions"],
        contacts=arrays["contacts"],
        object_poses=arrays["object_poses"],
        object_names=tuple(str(n) for n in arrays["object_names"]),
        phase=arrays["phase"],
        phase_names=tuple(str(n) for n in arrays["phase_names"]),
        stage=arrays["stage"],
    )


__all__ = (
    "SOURCES",
    "TRAINING_SEED_BASE",
    "BackgroundPlanner",
    "BackgroundPlannerError",
    "BuildReport",
    "InvalidLibraryError",
    "LibraryEntry",
    "PlanFailure",
    "ReferenceLibrary",
    "Scenario",
    "build_library",
    "load_plan",
    "make_scenario",
    "plan_scenario",
    "save_plan",
    "scenario_seed",
    "stand_reference",
    "walk_reference",
)
