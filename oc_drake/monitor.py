"""The failure monitor: observed against planned object poses at 50 Hz (the paper's replanning trigger).

The paper (Skill Chaining and Replanning) monitors execution at 50 Hz with

    delta_t = d(x_obs, x_pred)

and aborts the plan and replans when ``delta_t`` exceeds a threshold ``epsilon``. This module
is that rule, pure numpy:

- `object_deviation` is ``d``: position error (m) plus ``yaw_weight`` (m/rad) times the
  wrapped yaw error (rad).
- `watched_frames` says where the rule applies: a box standing where it should, before the
  robot touches it, is no failure even if it is 20 cm from its plan (see `watched_frames`).
- `monitor_step` debounces: ``delta_t`` must exceed the threshold on ``debounce_ticks``
  consecutive watched ticks before a replan is requested, so one noisy tick does not abort
  a plan.

`oc_drake.systems.failure_monitor.FailureMonitorSystem` wraps `monitor_step` as a 50 Hz
`LeafSystem`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.models.scene import SceneSpec
from oc_drake.reference import Reference
from oc_drake.spatial import relative_yaw, rotation_angle

FloatArray = NDArray[np.float64]

Watch = Literal["contact", "always"]
"""Which plan frames the monitor watches: ``"contact"`` (see `watched_frames`) or ``"always"``."""

WATCH_MODES: tuple[str, ...] = ("contact", "always")
"""The valid values of `MonitorConfig.watch`."""

MOTION_POSITION_TOL_M: float = 1e-3
"""A predicted object position this far (m) from its frame-0 position counts as the plan moving it."""

MOTION_ROTATION_TOL_RAD: float = 1e-3
"""A predicted object rotation this far (rad) from its frame-0 rotation counts as the plan moving it."""

HAND_CONTACT_COLUMNS: tuple[int, int] = (0, 1)
"""The columns of `Reference.contacts` that are the hands (left, right); 2 and 3 are the feet."""


@dataclass(frozen=True)
class MonitorConfig:
    """When the monitor requests a replan.

    Construct, then call `validate` (the `FailureMonitorSystem` and `monitor_step` do).

    Attributes:
        threshold: deviation (m, yaw counted through ``yaw_weight``) above which a tick is a failure tick.
        yaw_weight: m of deviation per rad of yaw error.
        debounce_ticks: consecutive watched failure ticks (50 Hz) needed before a replan is requested.
        watch: ``"contact"``: only the frames `watched_frames` marks; ``"always"``: every frame.
        headless: the objects whose orientation is not compared (balls: a sphere has no heading,
            and one kicked in Drake's point contact spins about z in place, which read as a yaw
            error and replanned every kick-ball phase).
    """

    threshold: float = 0.15
    yaw_weight: float = 0.25
    debounce_ticks: int = 3
    watch: Watch = "contact"
    headless: tuple[str, ...] = ()

    def validate(self) -> MonitorConfig:
        """``self`` if every field is valid; else a `ValueError` naming the field and its value."""
        if not (isinstance(self.threshold, numbers.Real) and self.threshold > 0):
            raise ValueError(f"MonitorConfig.threshold: must be positive, got {self.threshold!r}")
        if not (isinstance(self.yaw_weight, numbers.Real) and self.yaw_weight >= 0 and math.isfinite(self.yaw_weight)):
            raise ValueError(f"MonitorConfig.yaw_weight: must be finite and non-negative, got {self.yaw_weight!r}")
        if (
            isinstance(self.debounce_ticks, bool)
            or not isinstance(self.debounce_ticks, numbers.Integral)
            or self.debounce_ticks < 1
        ):
            raise ValueError(f"MonitorConfig.debounce_ticks: must be an integer >= 1, got {self.debounce_ticks!r}")
        if self.watch not in WATCH_MODES:
            raise ValueError(f"MonitorConfig.watch: must be one of {', '.join(WATCH_MODES)}, got {self.watch!r}")
        if not (isinstance(self.headless, tuple) and all(isinstance(n, str) for n in self.headless)):
            raise ValueError(f"MonitorConfig.headless: must be a tuple of object names, got {self.headless!r}")
        return self

    def yaw_weights(self, names: Sequence[str]) -> FloatArray:
        """(M,) the yaw weight of each of ``names``: `yaw_weight`, or 0 for a `headless` object."""
        return yaw_weights(names, float(self.yaw_weight), self.headless)


def yaw_weights(names: Sequence[str], yaw_weight: float, headless: Iterable[str]) -> FloatArray:
    """(M,) ``yaw_weight`` for each of ``names``, 0 for those in ``headless`` (`object_deviation`'s per-object weights)."""
    skip = set(headless)
    return np.array([0.0 if n in skip else yaw_weight for n in names])


def headless_objects(scene: SceneSpec) -> tuple[str, ...]:
    """The scene's objects whose orientation the monitor and the phase check do not compare: its balls."""
    return tuple(o.name for o in scene.objects if o.kind == "ball")


def object_deviation(observed: ArrayLike, predicted: ArrayLike, yaw_weight: float | ArrayLike) -> FloatArray:
    """The paper's ``d(x_obs, x_pred)``: position error plus weighted yaw error.

    ``d = ||p_obs - p_pred|| + yaw_weight * |yaw error|``, the yaw error being how far the observed
    orientation is turned about world z from the predicted one (`oc_drake.spatial.relative_yaw`, the
    twist of ``q_obs * conj(q_pred)``): for two upright objects the difference of their headings. Not
    the difference of the x axes' headings: for a box tipped onto its side, its x axis may point
    straight up and its heading is noise (a box lying still on its side read as turning and every
    phase end replanned: 211 replans in one carry-box eval episode, seed 917 episode 10).

    For a box symmetric under 90 degree turns a box turned by 90 degrees counts as a 90 degree
    error, although it looks the same. Roll and pitch are not compared (a tipped box shows through
    its position). Quaternions need not be normalised.

    Args:
        observed: (..., 7) observed poses: position (m) then quaternion (w, x, y, z).
        predicted: (..., 7) predicted poses, same layout; broadcast against ``observed``.
        yaw_weight: m of deviation per rad of yaw error; an array broadcast against the (...,)
            deviations gives each object its own (0 for a ball, `MonitorConfig.headless`).

    Returns:
        (...,) deviations, m.
    """
    obs = np.asarray(observed, dtype=np.float64)
    pred = np.asarray(predicted, dtype=np.float64)
    if obs.shape[-1:] != (7,) or pred.shape[-1:] != (7,):
        raise ValueError(f"observed, predicted: expected (..., 7) poses, got {obs.shape} and {pred.shape}")
    position_error = np.linalg.norm(obs[..., :3] - pred[..., :3], axis=-1)
    return np.asarray(position_error + yaw_weight * np.abs(relative_yaw(obs[..., 3:], pred[..., 3:])), dtype=np.float64)


def first_watched_frame(reference: Reference) -> int | None:
    """The first frame the ``"contact"`` rule watches (see `watched_frames`), or ``None`` if none is.

    Computed once per reference and kept on it (a reference is immutable; the monitor asks every tick).
    """
    cached = reference.__dict__.get("_first_watched_frame", _UNSET)
    if cached is not _UNSET:
        return cached  # type: ignore[no-any-return]
    first = _first_watched_frame(reference)
    object.__setattr__(reference, "_first_watched_frame", first)
    return first


_UNSET = object()


def _first_watched_frame(reference: Reference) -> int | None:
    T = reference.num_frames
    hands = np.asarray(reference.contacts, dtype=bool)[:, list(HAND_CONTACT_COLUMNS)].any(axis=1)
    moving = np.zeros(T, dtype=bool)
    poses = np.asarray(reference.object_poses, dtype=np.float64)
    if poses.shape[1]:
        shift = np.linalg.norm(poses[:, :, :3] - poses[:1, :, :3], axis=-1)  # (T, M) m
        turn = rotation_angle(poses[:1, :, 3:], poses[:, :, 3:])  # (T, M) rad
        moving = ((shift > MOTION_POSITION_TOL_M) | (turn > MOTION_ROTATION_TOL_RAD)).any(axis=1)
    hits = np.flatnonzero(hands | moving)
    return int(hits[0]) if len(hits) else None


def watched_frames(reference: Reference, watch: Watch = "contact") -> NDArray[np.bool_]:
    """Which frames of ``reference`` the monitor compares observed and predicted poses on.

    ``"always"``: every frame. ``"contact"``: every frame from the first frame where the plan
    has the robot acting on an object, to the end of the plan (placed objects stay watched).
    That first frame is the earlier of

    - the first frame with a hand contact flag on (columns 0 and 1 of ``contacts``: carry,
      push, relocate), and
    - the first frame whose predicted pose of any object is more than
      `MOTION_POSITION_TOL_M` (1 mm) or `MOTION_ROTATION_TOL_RAD` (1e-3 rad) from its frame-0
      predicted pose (the plan moves it: this also catches foot skills such as kick or slide,
      whose foot flags cannot tell object contact from standing on the floor).

    A plan that neither touches nor moves an object watches nothing.

    Args:
        reference: the plan's reference (T frames).
        watch: ``"contact"`` or ``"always"``.

    Returns:
        (T,) bool.
    """
    if watch not in WATCH_MODES:
        raise ValueError(f"watch: must be one of {', '.join(WATCH_MODES)}, got {watch!r}")
    T = reference.num_frames
    if watch == "always":
        return np.ones(T, dtype=bool)
    first = first_watched_frame(reference)
    if first is None:
        return np.zeros(T, dtype=bool)
    return np.arange(T) >= first


@dataclass(frozen=True)
class MonitorState:
    """What the monitor carries from one 50 Hz tick to the next.

    Attributes:
        consecutive_ticks: watched ticks in a row, up to this one, whose deviation exceeded the threshold.
        deviation: this tick's deviation, m (max over the plan's objects; 0 for a plan without objects).
        request: whether a replan is requested (``consecutive_ticks >= debounce_ticks``).
    """

    consecutive_ticks: int = 0
    deviation: float = 0.0
    request: bool = False


def monitor_step(
    config: MonitorConfig,
    state: MonitorState,
    reference: Reference,
    frame_index: int,
    observed_poses: ArrayLike,
) -> MonitorState:
    """One 50 Hz tick of the monitor.

    Compares ``observed_poses`` against ``reference.object_poses[k]``, ``k`` being ``frame_index``
    clamped to the reference (before its start: frame 0; past its end: the last frame). The
    deviation is the largest `object_deviation` over the plan's objects and is reported on every
    tick; it counts towards a request only on watched frames (`watched_frames` with
    ``config.watch``). A watched tick over the threshold extends the run of consecutive failure
    ticks; any other tick ends it (count 0). ``request`` holds while the run is at least
    ``config.debounce_ticks`` long: the caller installs a new plan and resets ``state`` (the
    `FailureMonitorSystem` does so when the plan's start tick changes), so one failure gives one
    request. A plan with no objects never requests.

    Args:
        config: thresholds and watch mode (validated here).
        state: the previous tick's state (``MonitorState()`` for a new plan).
        reference: the plan's reference, with M objects.
        frame_index: this tick's frame of ``reference`` (``plan.frame(tick)``).
        observed_poses: (M, 7) observed poses of the plan's objects, in ``reference.object_names`` order
            (position m, quaternion w x y z).

    Returns:
        This tick's state.
    """
    config.validate()
    predicted_all = np.asarray(reference.object_poses, dtype=np.float64)
    M = predicted_all.shape[1]
    observed = np.asarray(observed_poses, dtype=np.float64)
    if observed.shape != (M, 7):
        raise ValueError(f"observed_poses: expected shape ({M}, 7) for objects {reference.object_names}, got {observed.shape}")
    if M == 0:
        return MonitorState(0, 0.0, False)
    k = min(max(int(frame_index), 0), reference.num_frames - 1)
    deviation = float(np.max(object_deviation(observed, predicted_all[k], config.yaw_weights(reference.object_names))))
    if config.watch == "always":
        watched = True
    else:
        first = first_watched_frame(reference)
        watched = first is not None and k >= first
    count = state.consecutive_ticks + 1 if watched and deviation > config.threshold else 0
    return MonitorState(count, deviation, count >= config.debounce_ticks)
