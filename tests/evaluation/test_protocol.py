"""The evaluation protocol: episodes fixed by task, seed and index, drawn from the documented distributions."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from oc_drake.errors import UsageError
from oc_drake.evaluation import protocol
from oc_drake.evaluation.protocol import EVAL_TASKS, build, episode, episodes
from oc_drake.tasks.locomotion import LocomotionTask


def _digests(task: str, seed: int, count: int) -> list[str]:
    return [ep.digest for ep in episodes(task, [seed], count)]


@pytest.mark.parametrize("task", EVAL_TASKS)
def test_every_task_draws_and_rebuilds_its_episodes(task):
    for i in range(3):
        ep = episode(task, 5, i)
        scene, built = build(ep)
        assert scene.to_dict() == ep.scene
        assert built.name == task if not isinstance(built, LocomotionTask) or task == built.name else False
        assert protocol._task_spec(built) == ep.task_spec
    # Different episodes differ; the same one is the same.
    assert len(set(_digests(task, 5, 3))) == 3
    assert _digests(task, 5, 3) == _digests(task, 5, 3)


def test_episodes_do_not_depend_on_the_order_or_the_other_episodes():
    a = episodes("carry-box", [3, 4], 5)
    b = [episode("carry-box", 4, i) for i in reversed(range(5))][::-1]
    assert [e.digest for e in a[5:]] == [e.digest for e in b]
    assert episode("carry-box", 3, 2).digest != episode("push-suitcase", 3, 2).digest


def test_the_episode_list_is_the_same_in_another_process():
    here = _digests("stack-boxes", 917, 6) + _digests("carry-box", 917, 6)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        there = pool.submit(_digests, "stack-boxes", 917, 6).result() + pool.submit(_digests, "carry-box", 917, 6).result()
    assert here == there


def test_carry_box_follows_the_papers_protocol():
    n = 400
    sides, heights, bases, xy, goals, on_table = [], [], [], [], [], 0
    for i in range(n):
        ep = episode("carry-box", 11, i)
        scene, task = build(ep)
        box = scene.object("box")
        size = 2 * np.asarray(box.half_extents)
        sides.append(size)
        z = float(box.pose.position[2])
        heights.append((z, size[2]))
        xy.append(box.pose.position[:2])
        goals.append((task.stages[0].target.position_xy, box.pose.position[:2]))
        assert np.allclose(scene.robot.position[:2], 0.0)
        tables = [o for o in scene.objects if o.kind == "table"]
        if tables:
            on_table += 1
            top = float(tables[0].pose.position[2] + tables[0].half_extents[2])
            assert top == pytest.approx(z - size[2] / 2, abs=1e-9)  # the box stands on it
            bases.append(top)
            assert top >= protocol.MIN_SUPPORT_HEIGHT_M
        else:
            assert z == pytest.approx(size[2] / 2, abs=1e-9)
    sides = np.array(sides)
    assert sides.min() >= 0.20 and sides.max() <= 0.50
    assert sides.min() < 0.21 and sides.max() > 0.49  # the whole range is drawn
    centre = np.array([h[0] for h in heights])
    assert centre.max() <= 0.8 + 1e-9 and centre.max() > 0.78
    xy = np.array(xy)
    assert np.abs(xy).max() <= 5.0 and np.abs(xy).max() > 4.9
    assert np.linalg.norm(xy, axis=1).min() >= protocol.CARRY_MIN_START_DISTANCE_M
    assert all(np.linalg.norm(np.asarray(g) - np.asarray(b)) >= protocol.CARRY_MIN_GOAL_DISTANCE_M for g, b in goals)
    # Most boxes stand on a table: the centre height is uniform up to 0.8 m, a floor box only below 5 cm of base.
    assert 0.8 * n < on_table < 0.97 * n


def test_push_suitcase_targets_every_direction():
    angles = []
    for i in range(200):
        ep = episode("push-suitcase", 2, i)
        scene, task = build(ep)
        start = np.asarray(scene.object("suitcase").pose.position[:2])
        d = np.asarray(task.stages[0].target.position_xy) - start
        assert 0.8 - 1e-9 <= np.linalg.norm(d) <= 1.8 + 1e-9
        angles.append(np.arctan2(d[1], d[0]))
    hist, _ = np.histogram(angles, bins=4, range=(-np.pi, np.pi))
    assert hist.min() > 25  # each quadrant, not only ahead of the robot


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (("no-such-task", 0, 0), "--task"),
        (("carry-box", -1, 0), "--seeds"),
        (("carry-box", 0, -3), "--episodes"),
        (("carry-box", 0, 1.5), "--episodes"),
    ],
)
def test_bad_episode_arguments_are_usage_errors(args, flag):
    with pytest.raises(UsageError, match=flag):
        episode(*args)
