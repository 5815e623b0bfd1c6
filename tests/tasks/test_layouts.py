"""Concept layouts: heart and word targets, assignment, scenes and the plan JSON they make."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from oc_drake.models.scene import ObjectSpec, Pose
from oc_drake.tasks import layouts
from oc_drake.tasks.layouts import (
    FONT,
    FONT_HEIGHT,
    FONT_WIDTH,
    assign_objects,
    heart_contour,
    heart_targets,
    heart_yaws,
    layout_plan,
    layout_scene,
    letter_segments,
    word_targets,
)
from oc_drake.tasks.task import FLOOR_HALF_EXTENT

RED, GREEN, BLUE = (0.95, 0.05, 0.05, 1.0), (0.05, 0.95, 0.05, 1.0), (0.05, 0.05, 0.95, 1.0)


def _pair_distances(points: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return d[np.triu_indices(len(points), k=1)]


def _arc_positions(points: np.ndarray, contour: np.ndarray) -> np.ndarray:
    """Arc length along the closed dense ``contour`` of each point's nearest contour sample."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(contour, axis=0), axis=1))])
    nearest = np.argmin(np.linalg.norm(points[:, None] - contour[None], axis=-1), axis=1)
    return s[nearest]


def _segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest of the (k, 2, 2) segments."""
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    t = np.clip(np.einsum("pkd,kd->pk", points[:, None] - a[None], ab) / np.einsum("kd,kd->k", ab, ab), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None] - closest, axis=-1), axis=1)


def _box(name: str, xy: tuple[float, float], color: tuple[float, ...] | None = None) -> ObjectSpec:
    return ObjectSpec(name, "box", (0.3, 0.3, 0.3), Pose((xy[0], xy[1], 0.15)), mass=2.0, color=color)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------------
# Heart


@pytest.mark.parametrize("n", [1, 5, 8, 12, 30])
def test_heart_points_lie_on_the_contour(n):
    center, size = (1.5, -2.0), 3.0
    points = heart_targets(n, center=center, size=size, min_spacing=0.0)
    dense = heart_contour(100_000, center=center, size=size)
    distance = np.min(np.linalg.norm(points[:, None] - dense[None], axis=-1), axis=1)
    assert points.shape == (n, 2)
    assert np.all(distance < 1e-3)
    assert np.ptp(dense[:, 0]) == pytest.approx(size, rel=1e-6)
    box_centre = (dense.max(axis=0) + dense.min(axis=0)) / 2
    np.testing.assert_allclose(box_centre, center, atol=1e-4)


@pytest.mark.parametrize("n", [7, 10, 24])
def test_heart_points_are_evenly_spaced_by_arc_length(n):
    points = heart_targets(n, size=4.0, min_spacing=0.0)
    dense = heart_contour(100_000, size=4.0)
    closed = np.vstack([dense, dense[:1]])
    s = _arc_positions(points, closed)
    perimeter = float(np.sum(np.linalg.norm(np.diff(closed, axis=0), axis=1)))
    gaps = np.diff(np.concatenate([s, [perimeter]]))
    assert np.all(np.diff(s) > 0), "points run once around the contour, in order"
    assert np.ptp(gaps) / np.mean(gaps) < 0.05


def test_dense_heart_chords_are_even_too():
    points = heart_targets(24, size=4.0, min_spacing=0.0)
    chords = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    assert np.ptp(chords) / np.mean(chords) < 0.05


@pytest.mark.parametrize("n", [3, 10, 30, 60])
def test_heart_grows_to_keep_min_spacing(n):
    points = heart_targets(n, size=2.0, min_spacing=0.45)
    assert np.min(_pair_distances(points)) > 0.45
    width = np.ptp(heart_contour(50_000, size=1.0)[:, 0])
    grown = np.ptp(points[:, 0]) / width
    if n >= 30:  # 30 points 0.45 m apart need more than a 2 m heart
        assert grown > 2.0
        # ... and it grows no more than needed: the closest pair sits at min_spacing
        assert np.min(_pair_distances(points)) == pytest.approx(0.45, rel=1e-4)


def test_heart_is_not_grown_when_spacing_allows():
    points = heart_targets(6, size=3.0, min_spacing=0.45)
    same = heart_targets(6, size=3.0, min_spacing=0.0)
    np.testing.assert_allclose(points, same)


@pytest.mark.parametrize("n", [4, 9, 16, 25])
def test_heart_is_symmetric_about_its_vertical_axis(n):
    center = (2.0, 1.0)
    points = heart_targets(n, center=center, size=2.5)
    mirrored = points * [-1.0, 1.0] + [2 * center[0], 0.0]
    distance = np.min(np.linalg.norm(mirrored[:, None] - points[None], axis=-1), axis=1)
    assert np.all(distance < 1e-9)
    dense = heart_contour(10_000, center=center, size=2.5)
    assert dense[np.argmax(dense[:, 1]), 1] > center[1] > dense[np.argmin(dense[:, 1]), 1]  # upright: the point at the bottom


def test_heart_yaws_follow_the_contour():
    points = heart_targets(40, size=4.0, min_spacing=0.0)
    yaws = heart_yaws(points)
    assert yaws.shape == (40,)
    # the tangent of the dense contour at each point, away from the two cusps (points 0 and 20)
    dense = heart_contour(100_000, size=4.0)
    nearest = np.argmin(np.linalg.norm(points[:, None] - dense[None], axis=-1), axis=1)
    tangent = np.roll(dense, -1, axis=0)[nearest] - np.roll(dense, 1, axis=0)[nearest]
    exact = np.arctan2(tangent[:, 1], tangent[:, 0])
    error = np.abs((yaws - exact + math.pi) % (2 * math.pi) - math.pi)
    smooth = [k for k in range(40) if k not in (0, 1, 19, 20, 21, 39)]
    assert np.all(error[smooth] < 0.1)
    assert abs(yaws[0]) < 1e-9  # horizontal across the dip
    np.testing.assert_allclose(np.abs(yaws[20]), math.pi, atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "word"), [({"n": 0}, "n"), ({"n": 3, "size": -1.0}, "size"), ({"n": 3, "min_spacing": -0.1}, "min_spacing")]
)
def test_heart_rejects_bad_arguments(kwargs, word):
    n = kwargs.pop("n")
    with pytest.raises(ValueError, match=word):
        heart_targets(n, **kwargs)


# ----------------------------------------------------------------------------------------------
# Words


def test_font_has_every_capital_on_its_grid():
    assert sorted(FONT) == [chr(c) for c in range(ord("A"), ord("Z") + 1)]
    for letter, glyph in FONT.items():
        assert glyph, letter
        for line in glyph:
            assert len(line) >= 2, letter
            for x, y in line:
                assert 0 <= x <= FONT_WIDTH and 0 <= y <= FONT_HEIGHT, letter


@pytest.mark.parametrize("n", [None, 6, 13, 40])
def test_word_targets_lie_on_the_strokes_of_their_letter(n):
    word, center = "Noitom", (0.5, -1.0)
    points, index = word_targets(word, n, center=center)
    strokes = dict(letter_segments(word, center=center))
    assert len(points) == len(index)
    for k, i in enumerate(index):
        assert _segment_distance(points[k : k + 1], strokes[i])[0] < 1e-9
    assert set(index) == set(range(len(word))), "every letter has targets"
    assert index == sorted(index), "targets come letter by letter"
    assert np.min(_pair_distances(points)) > 0.45
    if n is not None:
        assert len(points) == n


def test_word_without_n_spaces_targets_at_min_spacing_along_strokes():
    points, index = word_targets("I", letter_height=1.8, min_spacing=0.45)
    # I: top bar (1.2 m), stem (1.8 m), bottom bar: every stroke carries points, none crowded at junctions
    assert np.min(_pair_distances(points)) > 0.45
    top = points[np.isclose(points[:, 1], points[:, 1].max())]
    assert len(top) == 3  # 0, 0.45+, 0.90+ along the 1.2 m bar
    neighbours = np.sort(np.diff(np.sort(top[:, 0])))
    np.testing.assert_allclose(neighbours, 0.45, atol=0.01)
    more, _ = word_targets("I", letter_height=1.8, min_spacing=0.3)
    assert len(more) > len(points)


def test_word_n_spreads_by_stroke_length():
    points, index = word_targets("TNT", 12)
    counts = np.bincount(index)
    assert counts.sum() == 12
    assert counts[1] > counts[0] and counts[1] > counts[2]  # N has the most stroke
    assert counts[0] == counts[2]


def test_word_with_spaces_and_lower_case():
    points, index = word_targets("a b", 4)
    assert set(index) == {0, 2}
    upper, _ = word_targets("A B", 4)
    np.testing.assert_allclose(points, upper)
    # the space is an empty cell: B lies two cells (plus gaps) right of A
    assert np.min(points[np.array(index) == 2, 0]) > np.max(points[np.array(index) == 0, 0]) + 1.0


def test_word_n_limits():
    with pytest.raises(ValueError, match=r"n = 5 is too small"):
        word_targets("Noitom", 5)
    _, index = word_targets("Noitom", 6)
    assert sorted(index) == list(range(6))
    most, _ = word_targets("Noitom")
    with pytest.raises(ValueError, match=rf"n = {len(most) + 1} is too large"):
        word_targets("Noitom", len(most) + 1)
    exact, _ = word_targets("Noitom", len(most))
    assert len(exact) == len(most)


@pytest.mark.parametrize("bad", ["No1tom", "A-B", "ÉCOLE", "A\tB"])
def test_word_rejects_unknown_characters(bad):
    char = next(c for c in bad if not (c == " " or c.upper() in FONT))
    with pytest.raises(ValueError, match=rf"unknown character {char!r}".replace("\\", "\\\\")):
        word_targets(bad)


def test_word_rejects_empty_and_crowded_words():
    with pytest.raises(ValueError, match="at least one letter"):
        word_targets("   ")
    with pytest.raises(ValueError, match="letter_gap"):
        word_targets("HH", letter_gap=0.1, min_spacing=0.45)


# ----------------------------------------------------------------------------------------------
# Assignment


def _brute_force(cost: np.ndarray) -> float:
    rows, cols = cost.shape
    return min(sum(cost[i, p[i]] for i in range(rows)) for p in itertools.permutations(range(cols), rows))


@pytest.mark.parametrize("seed", range(12))
def test_assignment_is_optimal(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 7))
    k = m + int(rng.integers(0, 3))  # sometimes more objects than targets
    targets = rng.uniform(-3, 3, size=(m, 2))
    starts = rng.uniform(-3, 3, size=(k, 2))
    objects = [_box(f"b{j}", tuple(starts[j])) for j in range(k)]
    pairs = assign_objects(targets, objects)
    assert [t for _, t in pairs] == list(range(m))
    names = [name for name, _ in pairs]
    assert len(set(names)) == m
    index = {f"b{j}": j for j in range(k)}
    total = sum(np.linalg.norm(targets[t] - starts[index[name]]) for name, t in pairs)
    cost = np.linalg.norm(targets[:, None] - starts[None], axis=-1)
    assert total == pytest.approx(_brute_force(cost), abs=1e-9)


def test_assignment_beats_greedy_on_a_crafted_case():
    # greedy (nearest target first) sends b0 to t0 and b1 the long way round; the optimum swaps them
    targets = np.array([[0.0, 0.0], [2.0, 0.0]])
    objects = [_box("b0", (1.0, 0.0)), _box("b1", (-1.1, 0.0))]
    assert assign_objects(targets, objects) == [("b1", 0), ("b0", 1)]


@pytest.mark.parametrize("seed", range(6))
def test_assignment_respects_colors(seed):
    rng = np.random.default_rng(100 + seed)
    palette = [RED, GREEN, BLUE]
    m = 6
    target_colors = [palette[int(c)] for c in rng.integers(0, 3, size=m)]
    object_colors = list(target_colors) + [palette[int(c)] for c in rng.integers(0, 3, size=2)]
    rng.shuffle(object_colors)  # type: ignore[arg-type]
    targets = rng.uniform(-3, 3, size=(m, 2))
    starts = rng.uniform(-3, 3, size=(len(object_colors), 2))
    objects = [_box(f"b{j}", tuple(starts[j]), object_colors[j]) for j in range(len(object_colors))]
    # slightly different shades still match (< 0.1 per channel)
    shaded = [tuple(min(1.0, v + 0.05) for v in c[:3]) for c in target_colors]
    pairs = assign_objects(targets, objects, target_colors=shaded)
    by_name = {o.name: o for o in objects}
    for name, t in pairs:
        assert by_name[name].color == target_colors[t]
    # optimal among color-respecting assignments
    cost = np.linalg.norm(targets[:, None] - starts[None], axis=-1)
    for i in range(m):
        for j, o in enumerate(objects):
            if o.color != target_colors[i]:
                cost[i, j] = 1e6
    total = sum(cost[t, int(name[1:])] for name, t in pairs)
    assert total == pytest.approx(_brute_force(cost), abs=1e-9)


def test_assignment_errors():
    targets = np.array([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="only 1 movable"):
        assign_objects(targets, [_box("b0", (0.0, 1.0))])
    objects = [_box("b0", (0.0, 1.0), RED), _box("b1", (1.0, 1.0), GREEN)]
    with pytest.raises(ValueError, match="2 targets of color red but only 1"):
        assign_objects(targets, objects, target_colors=[(1.0, 0.0, 0.0), (0.96, 0.02, 0.0)])
    with pytest.raises(ValueError, match="blue"):
        assign_objects(targets, objects, target_colors=[(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)])
    # colors are ignored when no object carries one
    plain = [_box("b0", (0.0, 1.0)), _box("b1", (1.0, 1.0))]
    assert assign_objects(targets, plain, target_colors=[RED, RED]) == [("b0", 0), ("b1", 1)]


def test_assignment_ignores_static_props():
    from oc_drake.models.scene import ObjectSpec as Spec

    table = Spec("table", "table", (1.0, 1.0, 0.7), Pose((0.0, 0.0, 0.35)))
    pairs = assign_objects(np.array([[0.1, 0.0]]), [table, _box("b0", (3.0, 0.0))])
    assert pairs == [("b0", 0)]


# ----------------------------------------------------------------------------------------------
# Scenes


def test_layout_scene_is_reproducible_and_spread_out():
    a = layout_scene(12, seed=3, colors=[RED, GREEN, BLUE])
    b = layout_scene(12, seed=3, colors=[RED, GREEN, BLUE])
    c = layout_scene(12, seed=4, colors=[RED, GREEN, BLUE])
    assert a == b
    assert a != c
    boxes = a.movable_objects
    assert [o.name for o in boxes] == [f"box{i}" for i in range(12)]
    xy = np.array([o.pose.position[:2] for o in boxes])
    r = np.linalg.norm(xy - a.robot.position, axis=1)
    assert np.all((r >= 1.5) & (r <= 4.0))
    assert np.min(_pair_distances(xy)) >= 0.6
    for i, o in enumerate(boxes):
        assert o.kind == "box" and o.size == (0.3, 0.3, 0.3) and o.mass == 2.0
        assert o.pose.position[2] == pytest.approx(0.15)
        assert o.color == [RED, GREEN, BLUE][i % 3]
    assert a.robot.position == (0.0, 0.0)
    assert all(o.color is None for o in layout_scene(3, seed=0).objects)


def test_layout_scene_rejects_too_many_boxes():
    with pytest.raises(ValueError, match="n = 400"):
        layout_scene(400, seed=0)


# ----------------------------------------------------------------------------------------------
# Plans

_SUBGOAL_KEYS = {"object_id", "visual_attributes", "skill", "target"}
_TARGET_KEYS = {"type", "position_xy", "yaw", "semantic_label"}


def _check_plan(plan: dict, scene, *, colored: bool) -> list[dict]:
    assert set(plan) == {"task_type", "subgoals"}
    assert plan["task_type"] == "spatial_rearrangement"
    subgoals = plan["subgoals"]
    json.dumps(plan)  # plain data
    ids = [g["object_id"] for g in subgoals]
    assert len(set(ids)) == len(ids)
    assert set(ids) <= {o.name for o in scene.movable_objects}
    xy = np.array([g["target"]["position_xy"] for g in subgoals])
    if len(xy) > 1:
        assert np.min(_pair_distances(xy)) > 0.45
    robot = np.asarray(scene.robot.position)
    assert np.all(np.linalg.norm(xy - robot, axis=1) >= 0.8)
    assert np.all(np.abs(xy) <= FLOOR_HALF_EXTENT)
    for g in subgoals:
        assert set(g) == _SUBGOAL_KEYS
        assert g["skill"] == "pick_place"
        obj = scene.object(g["object_id"])
        assert g["visual_attributes"] == (
            {"shape": "box", "color": layouts.color_name(obj.color)} if obj.color is not None else {"shape": "box"}
        )
        target = g["target"]
        assert set(target) == (_TARGET_KEYS | {"matching_constraint"} if colored else _TARGET_KEYS)
        assert target["type"] == "pose"
        assert isinstance(target["yaw"], float) and abs(target["yaw"]) <= math.pi / 4
        assert len(target["position_xy"]) == 2 and all(isinstance(v, float) for v in target["position_xy"])
        if colored:
            assert target["matching_constraint"] == "same color"
    return subgoals


def test_heart_plan_has_one_subgoal_per_box():
    scene = layout_scene(10, seed=1)
    plan = layout_plan("heart", scene)
    subgoals = _check_plan(plan, scene, colored=False)
    assert len(subgoals) == 10
    assert {g["object_id"] for g in subgoals} == {f"box{i}" for i in range(10)}
    assert [g["target"]["semantic_label"] for g in subgoals] == [f"heart point {k}" for k in range(10)]
    # the default centre puts the heart ahead of the robot (+x), clear of it
    xy = np.array([g["target"]["position_xy"] for g in subgoals])
    assert np.all(xy[:, 0] >= 1.0 - 1e-9)


def test_heart_plan_parses_as_a_task():
    from oc_drake.tasks.plan_json import parse_plan

    scene = layout_scene(8, seed=2)
    task = parse_plan(layout_plan("heart", scene, center=(-3.0, 2.0)), scene)
    assert len(task.stages) == 8 and all(s.skill == "carry-box" for s in task.stages)


def test_heart_plan_with_n_uses_the_nearest_boxes():
    scene = layout_scene(9, seed=5)
    plan = layout_plan("heart", scene, n=4)
    assert len(_check_plan(plan, scene, colored=False)) == 4
    with pytest.raises(ValueError, match="n = 10"):
        layout_plan("heart", scene, n=10)


def test_word_plan_matches_colors():
    scene = layout_scene(12, seed=7, colors=[RED, GREEN, BLUE])
    plan = layout_plan("word", scene, word="Noitom")
    subgoals = _check_plan(plan, scene, colored=True)
    assert len(subgoals) == 12
    labels = [g["target"]["semantic_label"] for g in subgoals]
    assert set(labels) == {"letter N", "letter O", "letter I", "letter T", "letter M"}
    # each letter is one color, round-robin over red, green, blue in letter order (both O's green)
    letter_colors: dict[str, set] = {}
    for g in subgoals:
        color = scene.object(g["object_id"]).color
        assert g["visual_attributes"]["color"] == layouts.color_name(color)
        letter_colors.setdefault(g["target"]["semantic_label"], set()).add(g["visual_attributes"]["color"])
    assert letter_colors == {
        "letter N": {"red"},
        "letter O": {"green"},
        "letter I": {"blue"},
        "letter T": {"red"},
        "letter M": {"blue"},
    }
    # twelve boxes, four of each color: every box is used
    assert {g["object_id"] for g in subgoals} == {f"box{i}" for i in range(12)}


def test_word_plan_without_colors_and_errors():
    scene = layout_scene(8, seed=9)
    plan = layout_plan("word", scene, word="OK", center=(0.0, 4.0))
    subgoals = _check_plan(plan, scene, colored=False)
    assert len(subgoals) == 8
    assert {g["target"]["semantic_label"] for g in subgoals} == {"letter O", "letter K"}
    with pytest.raises(ValueError, match="word"):
        layout_plan("word", scene)
    with pytest.raises(ValueError, match="'spiral'"):
        layout_plan("spiral", scene)
    with pytest.raises(ValueError, match="center"):
        layout_plan("heart", scene, center=(0.0, 0.0))  # the robot stands inside the heart
    with pytest.raises(ValueError, match="center"):
        layout_plan("word", scene, word="OK", center=(9.5, 0.0))  # off the floor
    colored = layout_scene(6, seed=9, colors=[RED, GREEN, GREEN])
    with pytest.raises(ValueError, match="3 letters of color red but there are only 2"):
        layout_plan("word", colored, word="ABCDE")  # A, C, E red: three red letters, two red boxes
    # two targets go to two boxes of one color (non-transitive shades aside)
    with pytest.raises(ValueError, match="n = 7 targets but .* only 6 boxes with a color"):
        layout_plan("word", colored, word="AB", n=7)
