"""Concept-driven layouts without a VLM: target poses for a heart or a word, and the plan a VLM would emit.

The paper's appendix has a VLM turn "arrange the objects into a heart" or "spell Noitom, each box
on the target of its color" into object-level pose targets. This module produces the same plans
geometrically, so the layout tasks run (and are tested) with no VLM in the loop:

- `heart_targets` / `heart_yaws`: points evenly spaced by arc length along the classic parametric
  heart (`heart_contour`), and the contour's heading at each (boxes line up along it).
- `word_targets`: points along the strokes (`letter_segments`) of block letters from a small
  built-in stroke font, `FONT` (A-Z).
- `assign_objects`: which object goes to which target, minimising the total travel
  (`scipy.optimize.linear_sum_assignment`), optionally only between matching colors (`colors_match`).
- `layout_scene`: a reproducible scene of scattered boxes to arrange.
- `layout_plan`: the plan JSON dict in the paper's schema (what `oc_drake.tasks.plan_json.parse_plan` reads).

Positions are world x, y in m; the layouts are drawn in the world frame as a top-down image shows
it (x to the right, y up), whatever the robot's heading. Pure numpy and scipy: no simulator is imported.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from oc_drake.models.scene import ObjectSpec, SceneSpec, scene_from_dict
from oc_drake.tasks.task import FLOOR_HALF_EXTENT, FloatArray

LAYOUT_KINDS: tuple[str, ...] = ("heart", "word")
"""The concepts `layout_plan` knows."""
COLOR_TOLERANCE = 0.1
"""Two colors match when their r, g and b each differ by less than this."""
MIN_ROBOT_DISTANCE = 0.8
"""Every target of `layout_plan` lies at least this far from the robot's start position, m."""
ROBOT_CLEARANCE = 1.0
"""The default layout position keeps every target at least this far ahead of the robot, m."""
FLOOR_MARGIN = 0.25
"""Targets keep this far inside the floor's edge (+-`FLOOR_HALF_EXTENT`), so a 0.3 m box at any yaw stays on it, m."""
BOX_SIZE = 0.3
"""Edge of the cubes of `layout_scene`, m."""
BOX_MASS = 2.0
"""Mass of the cubes of `layout_scene`, kg."""
SCENE_MIN_RADIUS = 1.5
"""`layout_scene` puts boxes at least this far from the robot, m."""
SCENE_MAX_RADIUS = 4.0
"""... and at most this far, m."""
SCENE_MIN_SEPARATION = 0.6
"""... and no two box centres closer than this, m."""

FONT_WIDTH = 4
"""Width of a glyph cell of `FONT`, grid units."""
FONT_HEIGHT = 6
"""Height of a glyph cell of `FONT`, grid units (a letter is ``letter_height`` m tall)."""

_Glyph = tuple[tuple[tuple[int, int], ...], ...]
FONT: dict[str, _Glyph] = {
    "A": (((0, 0), (2, 6), (4, 0)), ((1, 3), (3, 3))),
    "B": (((0, 0), (0, 6), (3, 6), (4, 5), (4, 4), (3, 3), (0, 3)), ((3, 3), (4, 2), (4, 1), (3, 0), (0, 0))),
    "C": (((4, 6), (0, 6), (0, 0), (4, 0)),),
    "D": (((0, 0), (0, 6), (2, 6), (4, 4), (4, 2), (2, 0), (0, 0)),),
    "E": (((4, 6), (0, 6), (0, 0), (4, 0)), ((0, 3), (3, 3))),
    "F": (((4, 6), (0, 6), (0, 0)), ((0, 3), (3, 3))),
    "G": (((4, 6), (0, 6), (0, 0), (4, 0), (4, 3), (2, 3)),),
    "H": (((0, 0), (0, 6)), ((4, 0), (4, 6)), ((0, 3), (4, 3))),
    "I": (((0, 6), (4, 6)), ((2, 6), (2, 0)), ((0, 0), (4, 0))),
    "J": (((4, 6), (4, 0), (0, 0), (0, 2)),),
    "K": (((0, 0), (0, 6)), ((4, 6), (0, 3), (4, 0))),
    "L": (((0, 6), (0, 0), (4, 0)),),
    "M": (((0, 0), (0, 6), (2, 3), (4, 6), (4, 0)),),
    "N": (((0, 0), (0, 6), (4, 0), (4, 6)),),
    "O": (((0, 0), (0, 6), (4, 6), (4, 0), (0, 0)),),
    "P": (((0, 0), (0, 6), (4, 6), (4, 3), (0, 3)),),
    "Q": (((0, 0), (0, 6), (4, 6), (4, 0), (0, 0)), ((2, 2), (4, 0))),
    "R": (((0, 0), (0, 6), (4, 6), (4, 3), (0, 3)), ((2, 3), (4, 0))),
    "S": (((4, 6), (0, 6), (0, 3), (4, 3), (4, 0), (0, 0)),),
    "T": (((0, 6), (4, 6)), ((2, 6), (2, 0))),
    "U": (((0, 6), (0, 0), (4, 0), (4, 6)),),
    "V": (((0, 6), (2, 0), (4, 6)),),
    "W": (((0, 6), (1, 0), (2, 3), (3, 0), (4, 6)),),
    "X": (((0, 0), (4, 6)), ((0, 6), (4, 0))),
    "Y": (((0, 6), (2, 3), (4, 6)), ((2, 3), (2, 0))),
    "Z": (((0, 6), (4, 6), (0, 0), (4, 0)),),
}  # fmt: skip
"""The stroke font: each capital as polylines of points on a `FONT_WIDTH` x `FONT_HEIGHT` grid (x right, y up)."""

COLOR_NAMES: dict[str, tuple[float, float, float]] = {
    "red": (1.0, 0.0, 0.0), "green": (0.0, 1.0, 0.0), "blue": (0.0, 0.0, 1.0), "yellow": (1.0, 1.0, 0.0),
    "cyan": (0.0, 1.0, 1.0), "magenta": (1.0, 0.0, 1.0), "orange": (1.0, 0.5, 0.0), "purple": (0.5, 0.0, 0.5),
    "white": (1.0, 1.0, 1.0), "black": (0.0, 0.0, 0.0), "gray": (0.5, 0.5, 0.5), "brown": (0.6, 0.3, 0.1),
}  # fmt: skip
"""Names `layout_plan` writes for colors that match one of these (within `COLOR_TOLERANCE`); others read ``rgb(r, g, b)``."""

_SCENE_PACKING_BOUND = int(
    math.pi
    * ((SCENE_MAX_RADIUS + SCENE_MIN_SEPARATION / 2) ** 2 - (SCENE_MIN_RADIUS - SCENE_MIN_SEPARATION / 2) ** 2)
    / (math.sqrt(3) / 2 * SCENE_MIN_SEPARATION**2)
)  # hexagonal packing of the 0.3 m-radius discs about the box centres in the slightly widened annulus: no more fit
_SCENE_MAX_FAILURES = 20_000  # consecutive rejections before `layout_scene` gives up
_HEART_SAMPLES = 1 << 16
_HEART_RAW_WIDTH = 32.0  # x = 16 sin^3 t spans [-16, 16]
_SEARCH_STEPS = 32


# ----------------------------------------------------------------------------------------------
# Argument checks


def _count(value: Any, name: str, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def _real(value: Any, name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if nonnegative and v < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return v


def _xy(value: Any, name: str) -> FloatArray:
    try:
        xy = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (x, y), got {value!r}") from None
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise ValueError(f"{name} must be two finite numbers (x, y), got {value!r}")
    return xy


def _points(value: Any, name: str) -> FloatArray:
    try:
        p = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (m, 2) array, got {value!r}") from None
    if p.ndim != 2 or p.shape[1] != 2 or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite (m, 2) array, got shape {p.shape}")
    return p


def _rgb(value: Any, name: str) -> tuple[float, float, float]:
    try:
        c = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (r, g, b) or (r, g, b, a), got {value!r}") from None
    if c.shape not in ((3,), (4,)) or not np.all(np.isfinite(c)) or np.any(c < 0) or np.any(c > 1):
        raise ValueError(f"{name} must be (r, g, b) or (r, g, b, a) in [0, 1], got {value!r}")
    return float(c[0]), float(c[1]), float(c[2])


def _min_pair_distance(points: FloatArray) -> float:
    """The smallest distance between two of ``points`` (inf for fewer than two)."""
    if len(points) < 2:
        return math.inf
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    d[np.diag_indices(len(points))] = np.inf
    return float(d.min())


def colors_match(a: Sequence[float], b: Sequence[float]) -> bool:
    """Whether two colors (rgb or rgba) match: r, g and b each differ by less than `COLOR_TOLERANCE` (alpha is ignored)."""
    return all(abs(float(a[i]) - float(b[i])) < COLOR_TOLERANCE for i in range(3))


def color_name(color: Sequence[float]) -> str:
    """A name for a color: the first of `COLOR_NAMES` it matches, else ``rgb(r, g, b)`` with two decimals."""
    for name, rgb in COLOR_NAMES.items():
        if colors_match(color, rgb):
            return name
    return f"rgb({float(color[0]):.2f}, {float(color[1]):.2f}, {float(color[2]):.2f})"


# ----------------------------------------------------------------------------------------------
# Heart


def _heart_xy(t: FloatArray) -> FloatArray:
    """(k, 2) points of the raw heart (32 wide) at parameters ``t``."""
    x = 16.0 * np.sin(t) ** 3
    y = 13.0 * np.cos(t) - 5.0 * np.cos(2 * t) - 2.0 * np.cos(3 * t) - np.cos(4 * t)
    return np.stack([x, y], axis=-1)


@functools.lru_cache(maxsize=1)
def _heart_table() -> tuple[FloatArray, FloatArray, float]:
    """Dense parameters, their cumulative arc length along the raw heart, and the raw bounding box's centre y."""
    t = np.linspace(0.0, 2.0 * math.pi, _HEART_SAMPLES + 1)
    p = _heart_xy(t)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    return t, s, 0.5 * (float(p[:, 1].max()) + float(p[:, 1].min()))


def heart_contour(samples: int = 2000, *, center: Sequence[float] = (0.0, 0.0), size: float = 2.0) -> FloatArray:
    """(samples, 2) points of the heart contour at uniform parameter, as `heart_targets` scales and places it.

    Args:
        samples: how many points.
        center: the centre of the heart's bounding box, m.
        size: the heart's width, m.

    Returns:
        Points along the contour, starting at the dip between the lobes and running clockwise.
    """
    samples = _count(samples, "samples", minimum=2)
    c = _xy(center, "center")
    size = _real(size, "size", positive=True)
    _, _, mid_y = _heart_table()
    raw = _heart_xy(np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False))
    return (raw - [0.0, mid_y]) * (size / _HEART_RAW_WIDTH) + c


def heart_targets(n: int, *, center: Sequence[float] = (0.0, 0.0), size: float = 2.0, min_spacing: float = 0.45) -> FloatArray:
    """Points evenly spaced by arc length along a heart contour.

    The contour is the classic parametric heart ``x = 16 sin^3 t``, ``y = 13 cos t - 5 cos 2t -
    2 cos 3t - cos 4t``, scaled to ``size`` m wide (it is then ``0.90 size`` tall) with its bounding
    box centred at ``center``. The first point is the dip between the two lobes (``t = 0``); the
    others follow clockwise at equal arc length, so the set is mirror-symmetric about the heart's
    vertical axis for every ``n``.

    When two points would be closer than ``min_spacing`` (0.3 m boxes must not overlap), the heart
    grows, about the same centre, until none are: every pair is checked, not only consecutive ones,
    because near the dip the two lobes come in tangent to each other and points on opposite sides of
    it are closer than neighbours along the contour. Distances scale with the heart, so one rescale
    suffices: the returned heart is then wider than ``size``.

    Args:
        n: how many points, at least 1.
        center: the centre of the heart's bounding box, m.
        size: the heart's width, m (the minimum width: see above).
        min_spacing: the smallest allowed distance between two points, m (0: never grow).

    Returns:
        (n, 2) points in contour order.

    Raises:
        ValueError: on a non-positive ``n`` or ``size``, a negative ``min_spacing`` or a malformed ``center``.
    """
    n = _count(n, "n", minimum=1)
    c = _xy(center, "center")
    size = _real(size, "size", positive=True)
    min_spacing = _real(min_spacing, "min_spacing", nonnegative=True)
    t_dense, s_dense, mid_y = _heart_table()
    t = np.interp(np.arange(n) * (s_dense[-1] / n), s_dense, t_dense)
    raw = _heart_xy(t) - [0.0, mid_y]
    scale = size / _HEART_RAW_WIDTH
    closest = _min_pair_distance(raw)
    if closest * scale <= min_spacing:
        scale = min_spacing / closest * (1.0 + 1e-6)
    return raw * scale + c


def heart_yaws(points: Any) -> FloatArray:
    """The heading of the contour at each point of a closed, ordered contour (as `heart_targets` returns).

    The heading at point ``k`` is the direction from point ``k - 1`` to point ``k + 1`` (indices
    wrapping around), the central-difference tangent; at the heart's two cusps it is horizontal.

    Args:
        points: (m, 2) points in contour order.

    Returns:
        (m,) headings in rad, in (-pi, pi]; zero for fewer than three points.

    Raises:
        ValueError: when ``points`` is not a finite (m, 2) array.
    """
    p = _points(points, "points")
    if len(p) < 3:
        return np.zeros(len(p))
    d = np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


# ----------------------------------------------------------------------------------------------
# Words


def _glyph(char: str, word: str) -> _Glyph | None:
    if char == " ":
        return None
    glyph = FONT.get(char.upper())
    if glyph is None:
        raise ValueError(f"unknown character {char!r} in word {word!r} (the font has the letters A-Z and space)")
    return glyph


def letter_segments(
    word: str, *, center: Sequence[float] = (0.0, 0.0), letter_height: float = 1.6, letter_gap: float = 0.5
) -> list[tuple[int, FloatArray]]:
    """The strokes of ``word`` laid out as `word_targets` lays them out.

    Letters sit left to right (world +x) in cells ``letter_height * 4 / 6`` wide and
    ``letter_height`` tall, ``letter_gap`` apart; a space is an empty cell. The bounding box of
    the cells is centred at ``center``. Lower-case letters are drawn as capitals.

    Args:
        word: letters A-Z (either case) and spaces.
        center: the centre of the word, m.
        letter_height: the height of a letter, m.
        letter_gap: the gap between neighbouring cells, m.

    Returns:
        One ``(index into word, (k, 2, 2) segments)`` per letter, spaces skipped.

    Raises:
        ValueError: on an unknown character (named), a word without letters, or a malformed size.
    """
    if not isinstance(word, str):
        raise ValueError(f"word must be a string, got {word!r}")
    c = _xy(center, "center")
    letter_height = _real(letter_height, "letter_height", positive=True)
    letter_gap = _real(letter_gap, "letter_gap", nonnegative=True)
    glyphs = [_glyph(ch, word) for ch in word]
    if all(g is None for g in glyphs):
        raise ValueError(f"word must hold at least one letter, got {word!r}")
    unit = letter_height / FONT_HEIGHT
    cell = FONT_WIDTH * unit
    width = len(word) * cell + (len(word) - 1) * letter_gap
    origin = c - [width / 2, letter_height / 2]
    out: list[tuple[int, FloatArray]] = []
    for i, glyph in enumerate(glyphs):
        if glyph is None:
            continue
        segments = [(a, b) for line in glyph for a, b in itertools.pairwise(line)]
        grid = np.array(segments, dtype=np.float64)  # (k, 2 ends, 2)
        out.append((i, grid * unit + origin + [i * (cell + letter_gap), 0.0]))
    return out


def _stroke_samples(segments: FloatArray, step: float) -> tuple[FloatArray, FloatArray]:
    """Points every ``step`` or less along each segment, in stroke order, endpoints included; and each one's heading."""
    points: list[FloatArray] = []
    headings: list[FloatArray] = []
    for a, b in segments:
        length = float(np.linalg.norm(b - a))
        u = np.linspace(0.0, 1.0, max(2, math.ceil(length / step) + 1))
        points.append(a + u[:, None] * (b - a))
        headings.append(np.full(len(u), math.atan2(b[1] - a[1], b[0] - a[0])))
    return np.concatenate(points), np.concatenate(headings)


def _greedy(samples: FloatArray, spacing: float) -> list[int]:
    """Walk ``samples`` in order and keep each one farther than ``spacing`` from every one kept so far."""
    kept = [0]
    nearest = np.linalg.norm(samples - samples[0], axis=1)
    while True:
        ahead = nearest[kept[-1] + 1 :] > spacing
        if not ahead.any():
            return kept
        j = kept[-1] + 1 + int(np.argmax(ahead))
        kept.append(j)
        nearest = np.minimum(nearest, np.linalg.norm(samples - samples[j], axis=1))


def _spread(samples: FloatArray, k: int, min_spacing: float) -> list[int]:
    """``k`` of ``samples`` spread along the strokes: the greedy walk at the widest spacing that still keeps ``k``."""
    if k == 1:
        return [int(np.argmin(np.linalg.norm(samples - samples.mean(axis=0), axis=1)))]
    lo = min_spacing  # the caller made sure the walk keeps >= k here
    hi = float(np.linalg.norm(samples.max(axis=0) - samples.min(axis=0))) + 1.0  # keeps exactly 1 < k
    for _ in range(_SEARCH_STEPS):
        mid = 0.5 * (lo + hi)
        if len(_greedy(samples, mid)) >= k:
            lo = mid
        else:
            hi = mid
    return _greedy(samples, lo)[:k]


def _allocate(
    lengths: Sequence[float],
    capacities: Sequence[int],
    total: int,
    groups: Sequence[int] | None = None,
    group_caps: Sequence[int] | None = None,
) -> list[int]:
    """Targets per letter: one each, then one at a time to the letter whose strokes are sparsest (largest length per target).

    A letter takes no more than its capacity, a group (color) no more than its cap; returns ``[]``
    when ``total`` cannot be reached.
    """
    counts = [1] * len(lengths)
    used = [0] * (len(group_caps) if group_caps is not None else 0)
    if groups is not None:
        for g in groups:
            used[g] += 1
    for _ in range(total - len(lengths)):
        best = -1
        for i, length in enumerate(lengths):
            if counts[i] >= capacities[i]:
                continue
            if groups is not None and group_caps is not None and used[groups[i]] >= group_caps[groups[i]]:
                continue
            if best < 0 or length / counts[i] > lengths[best] / counts[best]:
                best = i
        if best < 0:
            return []
        counts[best] += 1
        if groups is not None:
            used[groups[best]] += 1
    return counts


def _word_layout(
    word: str,
    n: int | None,
    *,
    center: Sequence[float],
    letter_height: float,
    letter_gap: float,
    min_spacing: float,
    groups: Sequence[int] | None = None,
    group_caps: Sequence[int] | None = None,
    group_names: Sequence[str] | None = None,
) -> tuple[FloatArray, list[int], FloatArray]:
    """`word_targets`, also returning each target's stroke heading, with optional per-group (color) caps on the counts."""
    min_spacing = _real(min_spacing, "min_spacing", positive=True)
    letters = letter_segments(word, center=center, letter_height=letter_height, letter_gap=letter_gap)
    step = min(min_spacing, letter_height / FONT_HEIGHT) / 100.0
    samples = [_stroke_samples(segments, step) for _, segments in letters]
    capacities = [len(_greedy(points, min_spacing)) for points, _ in samples]
    if n is None:
        if groups is not None:
            raise ValueError("a color-constrained word layout needs its number of targets")  # internal misuse
        chosen = [_greedy(points, min_spacing) for points, _ in samples]
    else:
        n = _count(n, "n", minimum=1)
        if n < len(letters):
            raise ValueError(f"n = {n} is too small: {word!r} has {len(letters)} letters and each needs a target")
        if n > sum(capacities):
            raise ValueError(
                f"n = {n} is too large: at most {sum(capacities)} targets fit on the strokes of {word!r} "
                f"{min_spacing:g} m apart (letter_height {letter_height:g} m)"
            )
        if groups is not None and group_caps is not None:
            for g, cap in enumerate(group_caps):
                need = sum(1 for x in groups if x == g)
                if need > cap:
                    name = group_names[g] if group_names is not None else str(g)
                    raise ValueError(f"{word!r} has {need} letters of color {name} but there are only {cap} such boxes")
        lengths = [float(np.sum(np.linalg.norm(s[:, 1] - s[:, 0], axis=1))) for _, s in letters]
        counts = _allocate(lengths, capacities, n, groups, group_caps)
        if not counts:
            raise ValueError(
                f"n = {n} targets cannot be split over the letters of {word!r} within their capacities "
                f"{capacities} ({min_spacing:g} m apart) and the boxes of each color {list(group_caps or [])}"
            )
        chosen = [_spread(points, k, min_spacing) for (points, _), k in zip(samples, counts, strict=True)]
    xy = np.concatenate([points[idx] for (points, _), idx in zip(samples, chosen, strict=True)])
    yaws = np.concatenate([headings[idx] for (_, headings), idx in zip(samples, chosen, strict=True)])
    index = [i for (i, _), idx in zip(letters, chosen, strict=True) for _ in idx]
    closest = _min_pair_distance(xy)
    if closest <= min_spacing:  # only across letters, when letter_gap < min_spacing
        raise ValueError(
            f"letter_gap = {letter_gap:g} m puts targets of neighbouring letters {closest:.3f} m apart, "
            f"within min_spacing = {min_spacing:g} m"
        )
    return xy, index, yaws


def word_targets(
    word: str,
    n: int | None = None,
    *,
    center: Sequence[float] = (0.0, 0.0),
    letter_height: float = 1.6,
    letter_gap: float = 0.5,
    min_spacing: float = 0.45,
) -> tuple[FloatArray, list[int]]:
    """Points along the strokes of ``word`` in block letters (the built-in stroke font `FONT`, laid out by `letter_segments`).

    Without ``n``, each letter's strokes are walked in order and a point is kept wherever it lies
    farther than ``min_spacing`` from every point kept so far in that letter, so points come every
    ``min_spacing`` along a stroke and junctions are not crowded.

    With ``n``, exactly ``n`` points: every letter first gets one, then each further point goes to
    the letter with the most stroke length per point (so points spread over the word by arc
    length), a letter taking no more than the walk above fits in it. Within a letter the same walk
    runs at the widest spacing that still yields its share; a letter with a single point gets the
    stroke point nearest its strokes' centroid.

    Args:
        word: letters A-Z (either case) and spaces.
        n: the number of points, or ``None`` for as many as ``min_spacing`` allows.
        center: the centre of the word's bounding box, m.
        letter_height: the height of a letter, m (its width is two thirds of it).
        letter_gap: the gap between neighbouring letters, m.
        min_spacing: every two points lie farther apart than this, m.

    Returns:
        (m, 2) points, letter by letter, and for each the index in ``word`` of its letter.

    Raises:
        ValueError: on an unknown character (named); when ``n`` is smaller than the number of
            letters or larger than fits ``min_spacing`` apart (naming ``n``); when ``letter_gap`` is so
            small that targets of neighbouring letters come within ``min_spacing``; on malformed sizes.
    """
    xy, index, _ = _word_layout(
        word, n, center=center, letter_height=letter_height, letter_gap=letter_gap, min_spacing=min_spacing
    )
    return xy, index


# ----------------------------------------------------------------------------------------------
# Assignment


def _min_cost_columns(cost: FloatArray) -> list[int] | None:
    """For an (r, c) cost matrix with r <= c, the column of each row in a minimum-cost assignment.

    Infinite entries are forbidden pairs; ``None`` when no assignment avoids them all.
    """
    try:
        rows, columns = linear_sum_assignment(cost)
    except ValueError:  # scipy: "cost matrix is infeasible"
        return None
    result = [0] * cost.shape[0]
    for i, j in zip(rows.tolist(), columns.tolist(), strict=True):
        result[i] = j
    return result


def assign_objects(
    targets: Any, objects: Sequence[ObjectSpec], *, target_colors: Sequence[Sequence[float]] | None = None
) -> list[tuple[str, int]]:
    """Pair movable objects with targets so that the total travel (sum of straight-line x, y distances) is least.

    The assignment is exact (`scipy.optimize.linear_sum_assignment`) for any number of targets;
    with more objects than targets the cheapest subset of objects is used. Static props in
    ``objects`` are ignored.

    Colors constrain the pairing when ``target_colors`` is given and at least one object carries
    a color: an object may then only go to a target whose color matches its own (`colors_match`:
    r, g, b each within `COLOR_TOLERANCE`), and an object without a color to none.

    Args:
        targets: (m, 2) target positions, m.
        objects: the candidate objects (their pose gives the start position).
        target_colors: m colors (rgb or rgba in [0, 1]), one per target, or ``None``.

    Returns:
        ``(object name, target index)`` for every target, ordered by target index.

    Raises:
        ValueError: when there are fewer movable objects than targets, fewer objects of some color
            than targets of it (naming the color), no color-respecting assignment, or malformed input.
    """
    xy = _points(targets, "targets")
    movable = [o for o in objects if o.movable]
    if len(movable) < len(xy):
        raise ValueError(f"{len(xy)} targets but only {len(movable)} movable objects")
    if len(xy) == 0:
        return []
    start = np.array([o.pose.position[:2] for o in movable], dtype=np.float64)
    cost = np.linalg.norm(xy[:, None, :] - start[None, :, :], axis=-1)
    if target_colors is not None and any(o.color is not None for o in movable):
        if len(target_colors) != len(xy):
            raise ValueError(f"target_colors has {len(target_colors)} colors for {len(xy)} targets")
        colors = [_rgb(c, f"target_colors[{i}]") for i, c in enumerate(target_colors)]
        allowed = np.array([[o.color is not None and colors_match(o.color, c) for o in movable] for c in colors])
        seen: list[tuple[float, float, float]] = []
        for c in colors:
            if any(colors_match(c, s) for s in seen):
                continue
            seen.append(c)
            wanted = sum(1 for other in colors if colors_match(other, c))
            have = sum(1 for o in movable if o.color is not None and colors_match(o.color, c))
            if have < wanted:
                raise ValueError(f"{wanted} targets of color {color_name(c)} but only {have} objects of that color")
        cost = np.where(allowed, cost, np.inf)
    columns = _min_cost_columns(cost)
    if columns is None:  # only a color makes a pair forbidden
        raise ValueError("no assignment gives every target an object of its own color")
    return [(movable[j].name, i) for i, j in enumerate(columns)]


# ----------------------------------------------------------------------------------------------
# Scenes and plans


def layout_scene(n: int, *, seed: int, colors: Sequence[Sequence[float]] | None = None) -> SceneSpec:
    """A scene to arrange: the G1 at the origin facing +x and ``n`` boxes scattered around it.

    The boxes are 0.3 m, 2 kg cubes named ``box0`` ... ``box{n-1}``, resting on the floor at a
    random yaw, their centres uniformly distributed (by area) 1.5 to 4 m from the robot, no two
    closer than 0.6 m (rejection sampling). The same ``seed`` gives the same scene.

    Args:
        n: the number of boxes (0 allowed).
        seed: the random seed.
        colors: rgb or rgba colors given to the boxes round-robin (box ``i`` gets ``colors[i % len(colors)]``),
            or ``None`` for the default box color.

    Returns:
        The validated scene, named ``layout-{n}-seed{seed}``.

    Raises:
        ValueError: on a negative ``n``, a malformed color, an empty ``colors`` or when ``n`` boxes do not fit
            (more than hexagonal packing allows, or 20000 consecutive draws rejected).
    """
    n = _count(n, "n", minimum=0)
    seed = _count(seed, "seed", minimum=0)
    rgba: list[list[float]] | None = None
    if colors is not None:
        if len(colors) == 0:
            raise ValueError("colors must hold at least one color, got []")
        rgba = [[*_rgb(c, f"colors[{i}]"), float(c[3]) if len(c) == 4 else 1.0] for i, c in enumerate(colors)]
    too_many = ValueError(
        f"n = {n} boxes do not fit {SCENE_MIN_SEPARATION:g} m apart between {SCENE_MIN_RADIUS:g} and {SCENE_MAX_RADIUS:g} m"
    )
    if n > _SCENE_PACKING_BOUND:
        raise too_many
    rng = np.random.default_rng(seed)
    placed = np.zeros((n, 2))
    failures = 0
    k = 0
    while k < n:
        r = math.sqrt(rng.uniform(SCENE_MIN_RADIUS**2, SCENE_MAX_RADIUS**2))
        angle = rng.uniform(-math.pi, math.pi)
        p = np.array([r * math.cos(angle), r * math.sin(angle)])
        if k and float(np.min(np.linalg.norm(placed[:k] - p, axis=1))) < SCENE_MIN_SEPARATION:
            failures += 1
            if failures > _SCENE_MAX_FAILURES:
                raise too_many
            continue
        placed[k] = p
        k += 1
        failures = 0
    yaws = rng.uniform(-math.pi / 4, math.pi / 4, size=n)
    objects: list[dict[str, Any]] = []
    for i, (p, yaw) in enumerate(zip(placed, yaws, strict=True)):
        obj: dict[str, Any] = {
            "name": f"box{i}",
            "kind": "box",
            "size": [BOX_SIZE] * 3,
            "mass": BOX_MASS,
            "pose": {
                "position": [float(p[0]), float(p[1]), BOX_SIZE / 2],
                "quaternion": [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)],
            },
        }
        if rgba is not None:
            obj["color"] = rgba[i % len(rgba)]
        objects.append(obj)
    name = f"layout-{n}-seed{seed}"
    return scene_from_dict({"name": name, "robot": {"position": [0.0, 0.0], "yaw": 0.0}, "objects": objects}, name=name)


def _fits_floor(points: FloatArray) -> bool:
    return bool(np.all(np.abs(points) <= FLOOR_HALF_EXTENT - FLOOR_MARGIN))


def _default_offset(points: FloatArray, robot_xy: FloatArray, robot_yaw: float) -> FloatArray:
    """Where to move a layout drawn about the origin: ahead of the robot, else to its left, right or behind.

    The layout is moved along the first of those directions that keeps it on the floor, just so
    far that every point lies at least `ROBOT_CLEARANCE` beyond the robot along that direction.
    """
    ahead = np.array([math.cos(robot_yaw), math.sin(robot_yaw)])
    left = np.array([-ahead[1], ahead[0]])
    for u in (ahead, left, -left, -ahead):
        offset = robot_xy + u * (ROBOT_CLEARANCE - float(np.min(points @ u)))
        if _fits_floor(points + offset):
            return offset
    raise ValueError(
        f"the layout ({np.ptp(points[:, 0]):.2f} x {np.ptp(points[:, 1]):.2f} m) does not fit on the floor "
        f"next to the robot at {robot_xy.tolist()}"
    )


def _box_yaw(yaw: float, obj: ObjectSpec) -> float:
    """``yaw`` reduced by the symmetry of the box's footprint (90 degrees for a square one, else 180), into [-period/2, period/2)."""
    period = math.pi / 2 if math.isclose(obj.size[0], obj.size[1]) else math.pi
    return float((yaw + period / 2) % period - period / 2)


def _palette(boxes: Sequence[ObjectSpec]) -> list[tuple[float, float, float]]:
    """The distinct colors of ``boxes`` (under `colors_match`), in the order they first appear."""
    out: list[tuple[float, float, float]] = []
    for b in boxes:
        if b.color is not None and not any(colors_match(b.color, c) for c in out):
            out.append((float(b.color[0]), float(b.color[1]), float(b.color[2])))
    return out


def layout_plan(
    kind: str,
    scene: SceneSpec,
    *,
    n: int | None = None,
    word: str | None = None,
    center: Sequence[float] | None = None,
    size: float = 2.0,
    letter_height: float = 1.6,
    letter_gap: float = 0.5,
    min_spacing: float = 0.45,
) -> dict[str, Any]:
    """The plan a VLM would return for "arrange the boxes into a heart" or "... into the letters of ``word``".

    The plan is the paper's JSON schema: ``{"task_type": "spatial_rearrangement", "subgoals": [...]}``
    with one ``pick_place`` subgoal per target, each ``{"object_id", "visual_attributes": {"shape":
    "box", "color"}, "skill", "target": {"type": "pose", "position_xy", "yaw", "semantic_label"}}``
    (``color`` is left out for a box without one). Targets come from `heart_targets` (labels
    ``heart point k``, yaw along the contour) or `word_targets` (labels ``letter N``, yaw along the
    stroke); yaws are reduced by the box's footprint symmetry. Boxes go to targets by
    `assign_objects` (least total travel); subgoals are in target order.

    For a word in a scene whose boxes carry colors, each letter gets one color, round-robin over
    the boxes' distinct colors in scene order; a color gets no more targets than there are boxes
    of it, boxes go only to targets of their color and every target carries ``"matching_constraint":
    "same color"``.

    Args:
        kind: ``heart`` or ``word``.
        scene: the scene; its movable boxes are the objects to arrange.
        n: the number of targets; by default one per box (per colored box, for a colored word).
        word: the word, for ``kind="word"``.
        center: where the layout's bounding box is centred, m. By default it is placed ahead of
            the robot (else to its left, right or behind, whichever first fits on the floor) with
            every target at least `ROBOT_CLEARANCE` beyond the robot.
        size: the heart's width, m (it grows to keep ``min_spacing``).
        letter_height: the word's letter height, m.
        letter_gap: the gap between letters, m.
        min_spacing: the smallest distance between two targets, m.

    Returns:
        The plan as plain data for `json.dumps` (and `oc_drake.tasks.plan_json.parse_plan`).

    Raises:
        ValueError: on an unknown ``kind``; a word layout without ``word``; more targets than boxes
            (or than boxes of a color); a given ``center`` that brings a target within
            `MIN_ROBOT_DISTANCE` of the robot or outside the floor (+-`FLOOR_HALF_EXTENT` less
            `FLOOR_MARGIN`); or as the layout functions.
    """
    if kind not in LAYOUT_KINDS:
        raise ValueError(f"unknown layout kind {kind!r} (known: {', '.join(LAYOUT_KINDS)})")
    boxes = [o for o in scene.movable_objects if o.kind == "box"]
    if not boxes:
        raise ValueError(f"scene {scene.name!r} has no movable boxes to arrange")
    target_colors: list[tuple[float, float, float]] | None = None
    if kind == "heart":
        count = len(boxes) if n is None else _count(n, "n", minimum=1)
        if count > len(boxes):
            raise ValueError(f"n = {count} targets but scene {scene.name!r} has only {len(boxes)} boxes")
        points = heart_targets(count, size=size, min_spacing=min_spacing)
        yaws = heart_yaws(points)
        labels = [f"heart point {k}" for k in range(count)]
    else:
        if word is None:
            raise ValueError("a word layout needs word")
        palette = _palette(boxes)
        if palette:
            caps = [sum(1 for b in boxes if b.color is not None and colors_match(b.color, c)) for c in palette]
            count = sum(caps) if n is None else _count(n, "n", minimum=1)
            if count > sum(caps):
                raise ValueError(f"n = {count} targets but scene {scene.name!r} has only {sum(caps)} boxes with a color")
            letters = [i for i, ch in enumerate(word) if ch != " "]
            group = [k % len(palette) for k in range(len(letters))]
            points, index, yaws = _word_layout(
                word,
                count,
                center=(0.0, 0.0),
                letter_height=letter_height,
                letter_gap=letter_gap,
                min_spacing=min_spacing,
                groups=group,
                group_caps=caps,
                group_names=[color_name(c) for c in palette],
            )
            letter_color = dict(zip(letters, (palette[g] for g in group), strict=True))
            target_colors = [letter_color[i] for i in index]
        else:
            count = len(boxes) if n is None else _count(n, "n", minimum=1)
            if count > len(boxes):
                raise ValueError(f"n = {count} targets but scene {scene.name!r} has only {len(boxes)} boxes")
            points, index, yaws = _word_layout(
                word, count, center=(0.0, 0.0), letter_height=letter_height, letter_gap=letter_gap, min_spacing=min_spacing
            )
        labels = [f"letter {word[i].upper()}" for i in index]
    robot_xy = np.asarray(scene.robot.position, dtype=np.float64)
    if center is None:
        points = points + _default_offset(points, robot_xy, scene.robot.yaw)
    else:
        points = points + _xy(center, "center")
        nearest = float(np.min(np.linalg.norm(points - robot_xy, axis=1)))
        if nearest < MIN_ROBOT_DISTANCE:
            raise ValueError(
                f"center = {list(center)} puts a target {nearest:.2f} m from the robot (at least {MIN_ROBOT_DISTANCE:g} m)"
            )
        if not _fits_floor(points):
            raise ValueError(
                f"center = {list(center)} puts targets outside the floor (|x|, |y| <= {FLOOR_HALF_EXTENT - FLOOR_MARGIN:g} m)"
            )
    pairs = assign_objects(points, boxes, target_colors=target_colors)
    by_name = {b.name: b for b in boxes}
    subgoals: list[dict[str, Any]] = []
    for name, k in pairs:
        box = by_name[name]
        visual: dict[str, str] = {"shape": "box"}
        if box.color is not None:
            visual["color"] = color_name(box.color)
        target: dict[str, Any] = {
            "type": "pose",
            "position_xy": [float(points[k, 0]), float(points[k, 1])],
            "yaw": _box_yaw(float(yaws[k]), box),
            "semantic_label": labels[k],
        }
        if target_colors is not None:
            target["matching_constraint"] = "same color"
        subgoals.append({"object_id": name, "visual_attributes": visual, "skill": "pick_place", "target": target})
    return {"task_type": "spatial_rearrangement", "subgoals": subgoals}
