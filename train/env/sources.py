"""Episode sources of the training env: CF-Gen plans from a library, motion clips, walks to a goal.

Each is an `train.env.episodes.EpisodeSource` bound to one backend structure (the ``template``
scene's `train.env.backend.structure_key`): every episode it gives carries a scene of that
structure (`Episode.scene`), so the env can install it in any of its worlds.

- `LibrarySource`: a plan of a `train.references.ReferenceLibrary` (the scenes and goals of the
  evaluation protocol, `oc_drake.planning.scenarios` and `oc_drake.tasks.chains`, at training
  seeds), in its own scene. With a `train.references.BackgroundPlanner` it takes in the plans
  waiting (``collect``, never blocking) before each episode. Plans of another structure are
  left to the env of their group (`library_structures` lists the groups); a library without
  one plan of the template's structure is refused (`StructureError`).
- `ClipSource`: motion clips (`train.motion`) as references, in a scene whose movable objects
  rest where it puts them.
- `WalkToSource`: CF-Gen's walk (`train.references.walk_reference`) from a random standing pose
  to a goal 1 to 3 m away, from a pool planned ahead (a walk takes about 60 ms to plan).

AMP expert data: every source lists its references (`expert_motions`, `train.env.amp.ExpertMotion`)
with the objects its episodes observe and the probability it draws each; `clip_motions` lists
motion clips (a folder of ``.npz`` files, `python -m train fetch-clips`) that are expert data only.

Reference-state initialization: with ``random_start`` (the default) an episode starts at a
frame drawn uniformly from all but the last (`train.motion.sample_start`), the robot in the
reference's pose with finite-difference velocities, each movable object at the reference's
predicted pose there (at rest). The active object (the one the observation carries) is the
object of the task's stage at that frame.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from oc_drake.models.mujoco_builder import MujocoScene, build_mujoco_model
from oc_drake.models.scene import SceneSpec, scene_from_dict
from oc_drake.planning.goals import robot_state_from_scene
from oc_drake.reference import Reference
from oc_drake.state import RobotState
from oc_drake.tasks.task import Task
from train.env.amp import ExpertMotion
from train.env.backend import StructureError, add_env_sensors, structure_key
from train.env.episodes import Episode, ReferenceTrack, _controller
from train.motion import MotionClip, clip_to_reference, load_reference, sample_start, state_at
from train.randomization import object_task_kind
from train.references import (
    WALK_DISTANCE_M,
    BackgroundPlanner,
    LibraryEntry,
    ReferenceLibrary,
    make_scenario,
    walk_reference,
)

FloatArray = NDArray[np.float64]


def prepared_scene(scene: SceneSpec) -> MujocoScene:
    """``scene`` built for MuJoCo with the env's sensors (`train.env.backend.add_env_sensors`)."""
    return add_env_sensors(build_mujoco_model(scene))


def _template(template: MujocoScene | SceneSpec) -> MujocoScene:
    return prepared_scene(template) if isinstance(template, SceneSpec) else add_env_sensors(template)


def _object_poses(scene: SceneSpec) -> FloatArray:
    """(M, 7) the movable objects' initial poses, scene order."""
    return np.array([[*o.pose.position, *o.pose.quaternion] for o in scene.movable_objects], dtype=np.float64).reshape(-1, 7)


def _names(scene: SceneSpec) -> str:
    return ", ".join(f"{o.name} ({o.kind})" for o in scene.movable_objects) or "none"


def _half_extents(scene: SceneSpec) -> FloatArray:
    return np.array([o.half_extents for o in scene.movable_objects], dtype=np.float64).reshape(-1, 3)


def object_kinds(scene: SceneSpec, task: Task | None) -> tuple[str, ...]:
    """The friction class of each movable object: that of the first stage's skill that moves it (else ``default``)."""
    kinds = []
    for o in scene.movable_objects:
        skill = next((s.skill for s in task.stages if s.object == o.name), None) if task is not None else None
        kinds.append(object_task_kind(skill) if skill is not None else "default")
    return tuple(kinds)


def _start(reference: Reference, rng: np.random.Generator, random_start: bool) -> tuple[int, RobotState]:
    return sample_start(reference, rng) if random_start else (0, state_at(reference, 0))


def _episode(
    scene: SceneSpec,
    prepared: MujocoScene,
    reference: Reference,
    frame: int,
    robot: RobotState,
    track: ReferenceTrack,
    task: Task | None,
    kinds: tuple[str, ...],
    domain_id: float,
) -> Episode:
    """An episode at ``frame``: the objects the reference carries at its prediction there, the others where the scene puts them."""
    movable = scene.movable_objects
    poses = _object_poses(scene)
    for i, o in enumerate(movable):
        if o.name in reference.object_names:
            poses[i] = reference.object_poses[frame, reference.object_names.index(o.name)]
    active: int | None = None
    if movable:
        active = 0
        if task is not None and task.stages:
            stage = task.stages[min(max(int(reference.stage[frame]), 0), len(task.stages) - 1)]
            names = [o.name for o in movable]
            active = names.index(stage.object) if stage.object in names else 0
    object_reference = None
    if active is not None:
        name = movable[active].name
        if name in reference.object_names:
            object_reference = reference.object_poses[:, reference.object_names.index(name)].copy()
        else:
            object_reference = np.tile(_object_poses(scene)[active], (reference.num_frames, 1))
    return Episode(
        robot=robot,
        object_poses=poses,
        reference=reference,
        start_frame=frame,
        track=track,
        active_object=active,
        object_reference=object_reference,
        half_extents=_half_extents(scene),
        domain_id=domain_id,
        scene=prepared,
        object_kinds=kinds,
    )


def active_objects(scene: SceneSpec, task: Task | None, reference: Reference) -> NDArray[np.int64]:
    """(T,) the movable object (scene order) an episode starting at each frame of ``reference`` observes; -1: none.

    The rule of a `LibrarySource` episode: the object of the task's stage at the start frame
    (the first movable object when the stage's object is not in the scene or there is no task).
    """
    movable = scene.movable_objects
    T = reference.num_frames
    if not movable:
        return np.full(T, -1, dtype=np.int64)
    if task is None or not task.stages:
        return np.zeros(T, dtype=np.int64)
    names = [o.name for o in movable]
    per_stage = np.array([names.index(st.object) if st.object in names else 0 for st in task.stages], dtype=np.int64)
    return per_stage[np.clip(reference.stage, 0, len(task.stages) - 1)]


def object_positions(scene: SceneSpec, reference: Reference) -> FloatArray:
    """(T, M, 3) the scene's movable objects' positions along ``reference``: its prediction for those it moves, else at rest, m."""
    T = reference.num_frames
    positions = np.repeat(_object_poses(scene)[None, :, :3], T, axis=0)
    for i, o in enumerate(scene.movable_objects):
        if o.name in reference.object_names:
            positions[:, i] = reference.object_poses[:, reference.object_names.index(o.name), :3]
    return positions


def _load(clip: str | Path | MotionClip | Reference) -> Reference:
    if isinstance(clip, Reference):
        return clip
    if isinstance(clip, MotionClip):
        return clip_to_reference(clip)
    return load_reference(clip)


def clip_motions(
    clips: str | Path | Sequence[str | Path | MotionClip | Reference], *, domain_id: float = 0.0
) -> list[ExpertMotion]:
    """Motion clips as AMP expert motions (no object observed), each clip equally likely.

    Args:
        clips: a folder (its ``*.npz`` files, sorted, as `python -m train fetch-clips` writes
            them), a clip file, or clip files, loaded clips or references.
        domain_id: the AMP domain identifier of their frames.

    Raises:
        ValueError: naming the argument, for no clip (an empty folder).
        train.motion.InvalidClipError: a clip file that does not fit.
    """
    if isinstance(clips, str | Path) and Path(clips).is_dir():
        folder = Path(clips)
        items: list[str | Path | MotionClip | Reference] = list(sorted(folder.glob("*.npz")))
        if not items:
            raise ValueError(f"clips: no .npz motion clip in {folder}")
    elif isinstance(clips, str | Path):
        items = [clips]
    else:
        items = list(clips)
        if not items:
            raise ValueError("clips: no motion clip given")
    return [ExpertMotion.without_objects(_load(c), domain_id=domain_id, weight=1.0 / len(items)) for c in items]


def _resting_objects_episode(
    scene: SceneSpec,
    prepared: MujocoScene,
    reference: Reference,
    frame: int,
    robot: RobotState,
    track: ReferenceTrack,
    kinds: tuple[str, ...],
    domain_id: float,
) -> Episode:
    """An episode without an active object: the scene's movable objects rest at their poses (none is observed)."""
    return Episode(
        robot=robot,
        object_poses=_object_poses(scene),
        reference=reference,
        start_frame=frame,
        track=track,
        active_object=None,
        object_reference=None,
        half_extents=_half_extents(scene),
        domain_id=domain_id,
        scene=prepared,
        object_kinds=kinds,
    )


def _track(reference: Reference, scene: SceneSpec, feedforward: bool) -> ReferenceTrack:
    return ReferenceTrack.of(reference, _controller(scene)) if feedforward else ReferenceTrack.kinematic(reference)


class _Cache:
    """A small LRU cache keyed by an object's identity (a built scene is about 0.6 MB: a library of thousands is not kept whole).

    Each item keeps its key object, so a key's ``id`` cannot be reused while its item is cached.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._items: OrderedDict[int, tuple[object, object]] = OrderedDict()

    def get(self, key: object) -> object | None:
        hit = self._items.get(id(key))
        if hit is None or hit[0] is not key:
            return None
        self._items.move_to_end(id(key))
        return hit[1]

    def put(self, key: object, item: object) -> None:
        self._items[id(key)] = (key, item)
        self._items.move_to_end(id(key))
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)


def library_structures(library: ReferenceLibrary) -> list[tuple[MujocoScene, list[LibraryEntry]]]:
    """The library's plans grouped by their scenes' structure: (the first scene of the group, its plans), first-seen order.

    One env (one backend) per group: build its backend from the group's scenes, and a
    `LibrarySource` over the library with that template.
    """
    groups: dict[tuple, tuple[MujocoScene, list[LibraryEntry]]] = {}
    for skill in library.skills:
        for entry in library.entries(skill):
            scene = prepared_scene(entry.scene)
            groups.setdefault(structure_key(scene.model), (scene, []))[1].append(entry)
    return list(groups.values())


class LibrarySource:
    """Episodes from the CF-Gen plans of a reference library, in each plan's own scene.

    A source among the skills with plans of the template's structure is drawn uniformly, then one
    of its plans uniformly (`ReferenceLibrary.sample`'s rule, restricted to the structure).

    Args:
        library: the plans.
        template: the backend's structure (its first world's scene, or a scene of the group).
        skills: the sources to draw from (default: every source with plans of the structure).
        planner: a background planner adding to ``library``; its waiting plans are taken in
            (``collect``, not blocking) before each episode.
        feedforward: compute each plan's residual feedforward (`ReferenceTrack.of`, about 0.3 ms a
            frame, once per plan: needed for residual actions); else only the pelvis targets
            (`ReferenceTrack.kinematic`).
        random_start: start at a random frame (reference-state initialization); else at frame 0.
        domain_id: the AMP domain identifier of its episodes.
        cache_size: built scenes and tracks kept (least recently used ones go).

    Raises:
        StructureError: no plan of the library (of ``skills``) has the template's structure.
    """

    def __init__(
        self,
        library: ReferenceLibrary,
        template: MujocoScene | SceneSpec,
        *,
        skills: Sequence[str] | None = None,
        planner: BackgroundPlanner | None = None,
        feedforward: bool = False,
        random_start: bool = True,
        domain_id: float = 0.0,
        cache_size: int = 512,
    ) -> None:
        self.library = library
        self.template = _template(template)
        self._key = structure_key(self.template.model)
        self.skills = tuple(skills) if skills is not None else None
        self.planner = planner
        self.feedforward = feedforward
        self.random_start = random_start
        self.domain_id = float(domain_id)
        self._keys: dict[int, tuple[LibraryEntry, tuple]] = {}
        self._tasks: dict[int, tuple[LibraryEntry, Task | None]] = {}
        self._scenes = _Cache(cache_size)
        self._tracks = _Cache(cache_size)
        self._eligible: dict[str, list[LibraryEntry]] = {}
        self._refresh()
        if not self._eligible:
            wanted = ", ".join(self.skills) if self.skills is not None else "any source"
            groups = sorted({_names(e.scene) for s in library.skills for e in library.entries(s)})
            raise StructureError(
                f"library {library.directory}: no plan of {wanted} has the template's structure "
                f"({self.template.scene.name!r}, movable objects: {_names(self.template.scene)}); "
                f"the library's scenes have movable objects: {'; '.join(groups) or 'no plans'} "
                "(train.env.sources.library_structures gives one group per structure)"
            )

    @property
    def num_plans(self) -> int:
        """Plans of the template's structure the source draws from."""
        return sum(len(e) for e in self._eligible.values())

    def _scene(self, entry: LibraryEntry) -> MujocoScene:
        scene = self._scenes.get(entry)
        if scene is None:
            scene = prepared_scene(entry.scene)
            self._scenes.put(entry, scene)
        return scene  # type: ignore[return-value]

    def _structure(self, entry: LibraryEntry) -> tuple:
        hit = self._keys.get(id(entry))
        if hit is None or hit[0] is not entry:
            hit = (entry, structure_key(self._scene(entry).model))
            self._keys[id(entry)] = hit
        return hit[1]

    def _refresh(self) -> None:
        eligible: dict[str, list[LibraryEntry]] = {}
        live = set()
        for skill in self.library.skills:
            if self.skills is not None and skill not in self.skills:
                continue
            for entry in self.library.entries(skill):
                live.add(id(entry))
                if self._structure(entry) == self._key:
                    eligible.setdefault(skill, []).append(entry)
        for k in [k for k in self._keys if k not in live]:  # plans the library let go
            del self._keys[k]
            self._tasks.pop(k, None)
        self._eligible = eligible

    def _task(self, entry: LibraryEntry) -> Task | None:
        hit = self._tasks.get(id(entry))
        if hit is None or hit[0] is not entry:
            hit = (entry, entry.scenario().task)
            self._tasks[id(entry)] = hit
        return hit[1]

    def sample(self, rng: np.random.Generator) -> LibraryEntry:
        """A plan of the structure: a source uniformly, then one of its plans uniformly."""
        skills = sorted(self._eligible)
        skill = skills[int(rng.integers(len(skills)))]
        plans = self._eligible[skill]
        return plans[int(rng.integers(len(plans)))]

    def expert_motions(self) -> list[ExpertMotion]:
        """See `train.env.episodes.ListsMotions`: every plan of the structure, weighted as `sample` draws it.

        The plans waiting in the planner are taken in first. Each plan's objects are at the
        reference's prediction (the others at rest), observed by its stage (`active_objects`).
        """
        if self.planner is not None and self.planner.collect():
            self._refresh()
        motions = []
        for skill in sorted(self._eligible):
            plans = self._eligible[skill]
            weight = 1.0 / (len(self._eligible) * len(plans))
            for entry in plans:
                reference = entry.reference
                active = active_objects(entry.scene, self._task(entry), reference)
                motions.append(ExpertMotion(reference, object_positions(entry.scene, reference), active, self.domain_id, weight))
        return motions

    def episode(self, world: int, rng: np.random.Generator) -> Episode:
        """See `EpisodeSource.episode` (``world`` unused: every world draws from the whole library)."""
        if self.planner is not None and self.planner.collect():
            self._refresh()
        entry = self.sample(rng)
        prepared = self._scene(entry)
        track = self._tracks.get(entry)
        if track is None:
            track = _track(entry.reference, entry.scene, self.feedforward)
            self._tracks.put(entry, track)
        task = self._task(entry)
        frame, robot = _start(entry.reference, rng, self.random_start)
        return _episode(
            entry.scene,
            prepared,
            entry.reference,
            frame,
            robot,
            track,  # type: ignore[arg-type]
            task,
            object_kinds(entry.scene, task),
            self.domain_id,
        )


class ClipSource:
    """Episodes that track motion clips, in a scene whose movable objects rest where it puts them.

    Args:
        clips: clip files (``.npz``, `train.motion.load_reference`), loaded clips or references.
        scene: the scene the clips play in (default: an empty floor); its movable objects stay at
            their poses (no active object).
        random_start: start at a random frame (reference-state initialization); else at frame 0.
        domain_id: the AMP domain identifier of its episodes.
        feedforward: compute the residual feedforward of each clip (`ReferenceTrack.of`).
    """

    def __init__(
        self,
        clips: Sequence[str | Path | MotionClip | Reference],
        scene: SceneSpec | None = None,
        *,
        random_start: bool = True,
        domain_id: float = 0.0,
        feedforward: bool = False,
    ) -> None:
        if not clips:
            raise ValueError("clips: ClipSource needs at least one clip")
        self.scene = scene if scene is not None else scene_from_dict({"name": "clips"})
        self.prepared = prepared_scene(self.scene)
        self.references: list[Reference] = [_load(c) for c in clips]
        self.tracks = [_track(r, self.scene, feedforward) for r in self.references]
        self.random_start = random_start
        self.domain_id = float(domain_id)
        self._kinds = object_kinds(self.scene, None)

    def expert_motions(self) -> list[ExpertMotion]:
        """See `train.env.episodes.ListsMotions`: every clip, equally likely, no object observed."""
        n = len(self.references)
        return [ExpertMotion.without_objects(r, domain_id=self.domain_id, weight=1.0 / n) for r in self.references]

    def episode(self, world: int, rng: np.random.Generator) -> Episode:
        """See `EpisodeSource.episode`: a clip uniformly, then its start frame."""
        i = int(rng.integers(len(self.references)))
        reference = self.references[i]
        frame, robot = _start(reference, rng, self.random_start)
        return _resting_objects_episode(
            self.scene, self.prepared, reference, frame, robot, self.tracks[i], self._kinds, self.domain_id
        )


class WalkToSource:
    """CF-Gen's walk from a random standing pose to a goal 1 to 3 m away, as the library's ``walk-to`` draws it.

    The start is the standing pose at x, y in [-1, 1] m facing any heading; the goal lies
    `train.references.WALK_DISTANCE_M` away in any direction, with any heading
    (`train.references.make_scenario`). ``pool_size`` walks are planned at construction (seeded);
    episodes draw from the pool.

    Args:
        pool_size: walks planned ahead.
        seed: the pool's seed (walk ``i`` is `make_scenario` ``("walk-to", seed + i)``).
        scene: the scene the walks happen in (default an empty floor; its movable objects rest
            at their poses, none observed). Its robot pose is replaced by each walk's start.
        random_start: start at a random frame (reference-state initialization); else at frame 0.
        domain_id: the AMP domain identifier of its episodes.
        feedforward: compute the residual feedforward of each walk (`ReferenceTrack.of`).
    """

    def __init__(
        self,
        pool_size: int = 16,
        *,
        seed: int = 0,
        scene: SceneSpec | None = None,
        random_start: bool = True,
        domain_id: float = 0.0,
        feedforward: bool = False,
    ) -> None:
        if pool_size < 1:
            raise ValueError(f"pool_size: expected at least 1, got {pool_size}")
        self.scene = scene if scene is not None else scene_from_dict({"name": "walk-to"})
        self.prepared = prepared_scene(self.scene)
        self.walks: list[tuple[Reference, FloatArray]] = []
        for i in range(pool_size):
            scenario = make_scenario("walk-to", seed + i)
            if scenario.walk_goal is None:  # pragma: no cover - make_scenario always gives walk-to a goal
                raise ValueError("walk-to: no goal")
            robot = robot_state_from_scene(scenario.scene)
            reference = walk_reference(robot, scenario.walk_goal[:2], float(scenario.walk_goal[2]))
            self.walks.append((reference, scenario.walk_goal))
        self.tracks = [_track(r, self.scene, feedforward) for r, _ in self.walks]
        self.random_start = random_start
        self.domain_id = float(domain_id)
        self._kinds = object_kinds(self.scene, None)

    @staticmethod
    def goal_distance(reference: Reference, goal: FloatArray) -> float:
        """How far the walk's start pelvis is from its goal in x, y, m (1 to 3 by construction)."""
        return float(math.hypot(*(goal[:2] - reference.pelvis_position[0, :2])))

    def expert_motions(self) -> list[ExpertMotion]:
        """See `train.env.episodes.ListsMotions`: every walk of the pool, equally likely, no object observed."""
        n = len(self.walks)
        return [ExpertMotion.without_objects(r, domain_id=self.domain_id, weight=1.0 / n) for r, _ in self.walks]

    def episode(self, world: int, rng: np.random.Generator) -> Episode:
        """See `EpisodeSource.episode`: a walk of the pool uniformly, then its start frame."""
        i = int(rng.integers(len(self.walks)))
        reference = self.walks[i][0]
        frame, robot = _start(reference, rng, self.random_start)
        return _resting_objects_episode(
            self.scene, self.prepared, reference, frame, robot, self.tracks[i], self._kinds, self.domain_id
        )


__all__ = (
    "WALK_DISTANCE_M",
    "ClipSource",
    "LibrarySource",
    "WalkToSource",
    "active_objects",
    "clip_motions",
    "library_structures",
    "object_kinds",
    "object_positions",
    "prepared_scene",
)
