"""Where a training episode comes from: `Episode`, the `EpisodeSource` protocol and the ``stand`` source.

An episode is an initial state compatible with the backend's structure (the robot, and one
pose per movable object of the scene), a `oc_drake.reference.Reference` to track, the frame
to start at, and what the env precomputes once per reference rather than per tick
(`ReferenceTrack`: the static feedforward of the residual action mode and the assist's
pelvis targets, both from `oc_drake.assist.AssistedController`).

`StandSource` holds the scene's initial standing pose (a `oc_drake.reference.hold_reference`,
feet in contact, the scene's objects held where they start). The sources of CF-Gen plans,
motion clips and walks are in `train.env.sources`.

A source that can list what it draws from has ``expert_motions()``: its references as
`train.env.amp.ExpertMotion` (with the objects its episodes observe and the probability it draws
each), the AMP expert data (`source_motions`). The `EpisodeSource` protocol does not require it.

An episode may bring its own scene (`Episode.scene`: a library plan's scene, with its object
sizes, masses and props): the env installs it in the world (`PhysicsBackend.set_world_scenes`)
before the reset. It must have the backend's structure (`train.env.backend.structure_key`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from oc_drake.assist import AssistedController
from oc_drake.models.scene import SceneSpec
from oc_drake.reference import Keyframe, Reference, hold_reference
from oc_drake.spatial import quat_to_rotation, rotation_log
from oc_drake.state import RobotState
from oc_drake.timing import CONTROL_PERIOD_S
from train.env.amp import ExpertMotion

if TYPE_CHECKING:
    from oc_drake.models.mujoco_builder import MujocoScene

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ReferenceTrack:
    """Per-frame quantities of one reference that the env reads every tick.

    Attributes:
        feedforward: (T, 29) static joint torques holding each frame's pose (feet loaded as its
            contact flags say, a grasped object squeezed), N m: the residual action mode's
            ``feedforward`` (`oc_drake.actions.residual_targets`); zeros when ``has_feedforward``
            is false.
        pelvis_targets: (T, 13) the assist's pelvis target per frame (position 3 m, quaternion 4,
            linear and angular velocity 3 + 3, world): `oc_drake.assist.AssistCommand.pelvis`.
        has_feedforward: whether ``feedforward`` was computed (`of`, `constant`) or left at zero
            (`kinematic`: enough for absolute actions; the env refuses it in residual mode).
    """

    feedforward: FloatArray
    pelvis_targets: FloatArray
    has_feedforward: bool = True

    @staticmethod
    def kinematic(reference: Reference) -> ReferenceTrack:
        """The pelvis targets of every frame without the feedforward (batched: about 10 us a frame).

        The same targets as `oc_drake.assist.AssistedController` 's: the frame's pelvis pose, the
        forward difference to the next frame's position, and ``log(R_{k+1} R_k^T) / dt`` (zero at the last frame).
        """
        T, dt = reference.num_frames, reference.dt
        p, quat = reference.pelvis_position, reference.pelvis_quaternion
        nxt = np.minimum(np.arange(T) + 1, T - 1)
        R = quat_to_rotation(quat)
        v = (p[nxt] - p) / dt
        w = rotation_log(R[nxt] @ np.swapaxes(R, -1, -2)) / dt
        pelvis = np.concatenate([p, quat, v, w], axis=1)
        return ReferenceTrack(np.zeros((T, reference.joint_positions.shape[1])), pelvis, has_feedforward=False)

    @staticmethod
    def of(reference: Reference, controller: AssistedController) -> ReferenceTrack:
        """Every frame of ``reference`` through ``controller`` (about 0.3 ms a frame: once per reference)."""
        commands = [controller(reference, k) for k in range(reference.num_frames)]
        return ReferenceTrack(
            np.stack([c.feedforward for c in commands]), np.stack([np.asarray(c.pelvis, dtype=np.float64) for c in commands])
        )

    @staticmethod
    def constant(reference: Reference, controller: AssistedController) -> ReferenceTrack:
        """Frame 0's command repeated over the reference: for a reference that holds one frame."""
        c = controller(reference, 0)
        T = reference.num_frames
        return ReferenceTrack(np.tile(c.feedforward, (T, 1)), np.tile(np.asarray(c.pelvis, dtype=np.float64), (T, 1)))


@dataclass(frozen=True)
class Episode:
    """One episode for one world.

    Attributes:
        robot: the G1's initial state (no batch axis).
        object_poses: (M, 7) initial pose of each movable object of the backend's scene, scene
            order (position m, quaternion w x y z); they start at rest.
        reference: what to track.
        start_frame: the reference frame at the episode's first tick.
        track: the reference's per-frame feedforward and assist targets.
        active_object: index (into the movable objects) of the object the observation carries
            and the object terminations watch, or ``None``.
        object_reference: (T, 7) the reference pose of the active object per frame (``None``
            when there is no active object).
        half_extents: (M, 3) bounding-box half extents of each movable object, m.
        domain_id: the AMP domain identifier of this episode (the AMP frame's last value).
        scene: the world's scene for this episode (``None``: the world keeps the one it has);
            of the backend's structure, with the env's sensors (`train.env.backend.add_env_sensors`).
        object_kinds: (M,) the friction class (`train.randomization.ObjectTaskKind`) of each
            movable object, for domain randomization (empty: ``default`` for every object).
    """

    robot: RobotState
    object_poses: FloatArray
    reference: Reference
    start_frame: int
    track: ReferenceTrack
    active_object: int | None
    object_reference: FloatArray | None
    half_extents: FloatArray
    domain_id: float = 0.0
    scene: MujocoScene | None = None
    object_kinds: tuple[str, ...] = ()


class EpisodeSource(Protocol):
    """Gives each world its next episode (at the env's reset and at every auto-reset)."""

    def episode(self, world: int, rng: np.random.Generator) -> Episode:
        """The next episode for world ``world`` (``rng``: the env's generator, for any sampling)."""
        ...


class ListsMotions(Protocol):
    """An episode source that lists its references for the AMP expert data."""

    def expert_motions(self) -> list[ExpertMotion]:
        """Every reference it draws episodes from, weighted by the probability it draws each."""
        ...


def source_motions(source: EpisodeSource) -> list[ExpertMotion]:
    """``source.expert_motions()``, the references an episode source draws from (`ListsMotions`).

    Raises:
        TypeError: naming the source's type, for a source that cannot list them.
    """
    listing = getattr(source, "expert_motions", None)
    if listing is None:
        raise TypeError(
            f"episode source {type(source).__name__}: lists no references (it has no expert_motions()), so it "
            "gives no AMP expert windows"
        )
    return list(listing())


def _controller(scene: SceneSpec) -> AssistedController:
    movable = scene.movable_objects
    return AssistedController(
        {o.name: o.mass for o in movable},
        {o.name: o.mu for o in movable},
        half_extents={o.name: o.half_extents for o in movable},
        support_friction=scene.floor.friction,
    )


class StandSource:
    """Hold each world's scene's initial standing pose for ``duration_s``: the ``stand`` episodes.

    The reference is `oc_drake.reference.hold_reference` of the scene's initial robot pose,
    feet in contact, with the scene's movable objects held at their initial poses (the
    first is the active object). One reference per scene, built once and shared.

    Args:
        scenes: the scene of each world (one per world, or one for every world).
        duration_s: the reference's length, s (episodes end there, a time-out).
    """

    def __init__(self, scenes: Sequence[SceneSpec] | SceneSpec, duration_s: float = 20.0) -> None:
        self._scenes = [scenes] if isinstance(scenes, SceneSpec) else list(scenes)
        if not self._scenes:
            raise ValueError("scenes: StandSource needs at least one scene")
        if not (np.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"duration_s: expected a positive number of seconds, got {duration_s!r}")
        self._ticks = int(round(duration_s / CONTROL_PERIOD_S)) + 1
        self._episodes: dict[int, Episode] = {}

    def _scene_of(self, world: int) -> SceneSpec:
        return self._scenes[0] if len(self._scenes) == 1 else self._scenes[world]

    def episode(self, world: int, rng: np.random.Generator) -> Episode:
        """See `EpisodeSource.episode` (``rng`` unused: the stand episode is deterministic)."""
        scene = self._scene_of(world)
        key = id(scene)
        if key not in self._episodes:
            self._episodes[key] = self._build(scene)
        return self._episodes[key]

    def expert_motions(self) -> list[ExpertMotion]:
        """See `ListsMotions`: each distinct scene's hold, weighted by the share of worlds that hold it.

        The hold's objects stay where the scene puts them; the first movable object is observed.
        """
        worlds: dict[int, list[int]] = {}
        for w, scene in enumerate(self._scenes):
            worlds.setdefault(id(scene), []).append(w)
        motions = []
        for holding in worlds.values():
            episode = self.episode(holding[0], np.random.default_rng(0))
            reference = episode.reference
            T = reference.num_frames
            active = np.full(T, -1 if episode.active_object is None else episode.active_object, dtype=np.int64)
            motions.append(
                ExpertMotion(
                    reference, reference.object_poses[:, :, :3], active, episode.domain_id, len(holding) / len(self._scenes)
                )
            )
        return motions

    def _build(self, scene: SceneSpec) -> Episode:
        pose = scene.robot.base_pose()
        q0 = scene.robot.joint_vector()
        movable = scene.movable_objects
        objects = np.array([[*o.pose.position, *o.pose.quaternion] for o in movable], dtype=np.float64).reshape(-1, 7)
        keyframe = Keyframe(np.array(pose.position), np.array(pose.quaternion), q0, objects)
        reference = hold_reference(keyframe, self._ticks, object_names=tuple(o.name for o in movable))
        robot = RobotState.standing(q0, np.array(pose.position), np.array(pose.quaternion))
        active = 0 if movable else None
        return Episode(
            robot=robot,
            object_poses=objects,
            reference=reference,
            start_frame=0,
            track=ReferenceTrack.constant(reference, _controller(scene)),
            active_object=active,
            object_reference=None if active is None else reference.object_poses[:, active].copy(),
            half_extents=np.array([o.half_extents for o in movable], dtype=np.float64).reshape(-1, 3),
        )


class MixtureSource:
    """Each episode from one of several sources, drawn with fixed probabilities: a mix of tasks.

    Every source must give episodes of the same backend structure (the env installs any episode
    in any world). The draw uses the env's generator, so a seeded env stays deterministic.

    Args:
        sources: the sources.
        weights: their relative probabilities (positive; normalized here).

    Raises:
        ValueError: naming the argument, for no source, a weight count that differs from the
            sources', or a weight that is not a positive finite number.
    """

    def __init__(self, sources: Sequence[EpisodeSource], weights: Sequence[float]) -> None:
        if not sources:
            raise ValueError("sources: MixtureSource needs at least one source")
        if len(weights) != len(sources):
            raise ValueError(f"weights: expected {len(sources)} weights (one per source), got {len(weights)}")
        w = np.asarray(weights, dtype=np.float64)
        if not np.all(np.isfinite(w) & (w > 0.0)):
            raise ValueError(f"weights: expected positive finite numbers, got {list(weights)}")
        self.sources = list(sources)
        self.probabilities = w / w.sum()
        self._cumulative = np.cumsum(self.probabilities)

    def episode(self, world: int, rng: np.random.Generator) -> Episode:
        """See `EpisodeSource.episode`: a source by its probability, then its episode."""
        i = int(np.searchsorted(self._cumulative, rng.random(), side="right"))
        return self.sources[min(i, len(self.sources) - 1)].episode(world, rng)

    def expert_motions(self) -> list[ExpertMotion]:
        """See `ListsMotions`: every source's motions, their weights scaled to the source's probability.

        Raises:
            TypeError: a source cannot list its references (`source_motions`).
        """
        motions = []
        for source, p in zip(self.sources, self.probabilities.tolist(), strict=True):
            listed = source_motions(source)
            if not listed:
                raise ValueError(f"sources: {type(source).__name__} lists no references")
            total = sum(m.weight for m in listed)
            motions += [m.reweighted(p / total) for m in listed]
        return motions
