"""train.references: the library of planned segments, its files, sampling, the background planner, stand and walk-to."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from oc_drake.errors import PlanningError, UsageError
from oc_drake.models import g1
from oc_drake.planning.goals import CfGenConfig, robot_state_from_scene
from oc_drake.planning.locomotion import feet_positions
from oc_drake.reference import Keyframe
from oc_drake.spatial import wrap_angle, yaw_of_quat
from oc_drake.state import RobotState
from train import references
from train.references import (
    SEEDS_PER_RUN,
    TRAINING_SEED_BASE,
    BackgroundPlanner,
    InvalidLibraryError,
    ReferenceLibrary,
    build_library,
    load_plan,
    make_scenario,
    plan_scenario,
    save_plan,
    scenario_seed,
    stand_reference,
    walk_reference,
)

REPO = Path(__file__).resolve().parents[2]
SKILLS = ("carry-box", "push-suitcase")


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "train", *args], capture_output=True, text=True, timeout=600, cwd=REPO)


@pytest.fixture(scope="module")
def library_dir(tmp_path_factory):
    """A tiny library, 2 skills x 2 plans, built by the command line."""
    out = tmp_path_factory.mktemp("library") / "lib"
    r = _cli("references", "--skills", ",".join(SKILLS), "--count", "2", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("planned 4 of 4"), r.stdout
    return out


@pytest.fixture
def library_copy(library_dir, tmp_path):
    copy = tmp_path / "lib"
    shutil.copytree(library_dir, copy)
    return copy


# ----------------------------------------------------------------------------------------------
# Seeds


def test_training_seeds_lie_above_the_evaluation_seeds_and_streams_never_overlap():
    seeds = {(s, i): scenario_seed(s, i) for s in range(4) for i in (0, 1, 2, SEEDS_PER_RUN - 1)}
    assert min(seeds.values()) == TRAINING_SEED_BASE > 11  # the evaluations use seeds 0 to 11
    assert len(set(seeds.values())) == len(seeds)
    assert scenario_seed(0, SEEDS_PER_RUN - 1) < scenario_seed(1, 0)  # stream S ends before stream S + 1 starts
    for bad in ((0, -1), (0, SEEDS_PER_RUN), (-1, 0)):
        with pytest.raises(ValueError):
            scenario_seed(*bad)


# ----------------------------------------------------------------------------------------------
# The library


def test_the_library_loads_what_the_build_planned(library_dir):
    index = json.loads((library_dir / "index.json").read_text())
    assert [(e["skill"], e["seed"]) for e in index["entries"]] == [
        (skill, scenario_seed(0, i)) for skill in SKILLS for i in range(2)
    ]
    lib = ReferenceLibrary(library_dir)
    assert len(lib) == 4 and lib.skills == SKILLS and lib.failures == ()
    entry = lib.entries("push-suitcase")[1]
    assert entry.seed == scenario_seed(0, 1)
    # The file holds the plan of its seed: planning that scenario again gives the same reference.
    scenario = make_scenario("push-suitcase", entry.seed)
    fresh = plan_scenario(scenario)
    assert entry.scene == scenario.scene
    np.testing.assert_array_equal(entry.reference.joint_positions, fresh.joint_positions)
    np.testing.assert_array_equal(entry.reference.pelvis_quaternion, fresh.pelvis_quaternion)
    np.testing.assert_array_equal(entry.reference.contacts, fresh.contacts)
    np.testing.assert_array_equal(entry.reference.object_poses, fresh.object_poses)
    assert entry.reference.phase_names == fresh.phase_names and entry.reference.object_names == ("suitcase",)
    np.testing.assert_allclose(entry.reference.body_positions, fresh.body_positions, atol=1e-12)


def test_sampling_covers_every_skill_and_plan_and_repeats_with_the_seed(library_dir):
    lib = ReferenceLibrary(library_dir)
    draws = [lib.sample(np.random.default_rng(7)) for _ in range(2)]
    assert draws[0].seed == draws[1].seed and draws[0].skill == draws[1].skill
    rng = np.random.default_rng(0)
    seen = [(e.skill, e.seed) for e in (lib.sample(rng) for _ in range(200))]
    assert len(set(seen)) == 4
    counts = {skill: sum(s == skill for s, _ in seen) for skill in SKILLS}
    assert all(60 < n < 140 for n in counts.values()), counts  # the skills drawn evenly (binomial, p = 1/2)
    assert {lib.sample(rng, "carry-box").skill for _ in range(10)} == {"carry-box"}
    with pytest.raises(KeyError, match="kick-ball"):
        lib.sample(rng, "kick-ball")


def _truncate(lib: Path) -> Path:
    path = lib / "carry-box" / f"carry-box-{scenario_seed(0, 1)}.npz"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _foreign(lib: Path) -> Path:
    path = lib / "carry-box" / f"carry-box-{scenario_seed(0, 0)}.npz"
    np.savez(path, fps=np.array([50.0]), joint_pos=np.zeros((3, 29)))  # a motion clip, say
    return path


def _nan(lib: Path) -> Path:
    path = lib / "push-suitcase" / f"push-suitcase-{scenario_seed(0, 0)}.npz"
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["pelvis_position"][5, 2] = np.nan
    np.savez(path, **arrays)
    return path


def _wrong_joints(lib: Path) -> Path:
    path = lib / "push-suitcase" / f"push-suitcase-{scenario_seed(0, 1)}.npz"
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["joint_names"] = arrays["joint_names"][::-1]
    np.savez(path, **arrays)
    return path


def _frames_differ(lib: Path) -> Path:
    index = json.loads((lib / "index.json").read_text())
    index["entries"][2]["frames"] += 1
    (lib / "index.json").write_text(json.dumps(index))
    return lib / index["entries"][2]["file"]


def _bad_scene(lib: Path) -> Path:
    path = lib / "carry-box" / f"carry-box-{scenario_seed(0, 1)}.yaml"
    scene = yaml.safe_load(path.read_text())
    scene["objects"][0]["mass"] = -2.0
    path.write_text(yaml.safe_dump(scene))
    return path


def _escaping_path(lib: Path) -> Path:
    index = json.loads((lib / "index.json").read_text())
    index["entries"][0]["file"] = "../../elsewhere.npz"
    (lib / "index.json").write_text(json.dumps(index))
    return lib / "index.json"


def _not_json(lib: Path) -> Path:
    (lib / "index.json").write_text("{ not json")
    return lib / "index.json"


CORRUPTIONS = {
    "truncated plan file": (_truncate, ""),
    "foreign file": (_foreign, "format"),
    "NaN": (_nan, "pelvis_position"),
    "other joint order": (_wrong_joints, "joint_names"),
    "frames differ from the index": (_frames_differ, "frames"),
    "bad scene": (_bad_scene, "objects[0].mass: must be positive"),
    "path outside the library": (_escaping_path, "inside the library"),
    "index not JSON": (_not_json, "not JSON"),
}


@pytest.mark.parametrize("case", list(CORRUPTIONS))
def test_a_corrupted_or_foreign_file_is_refused_naming_it(case, library_copy):
    corrupt, fragment = CORRUPTIONS[case]
    path = corrupt(library_copy)
    with pytest.raises(InvalidLibraryError) as info:
        ReferenceLibrary(library_copy)
    assert Path(info.value.path).resolve() == path.resolve(), info.value
    assert fragment in info.value.reason, info.value


def test_a_pickle_in_a_plan_file_is_refused_and_never_run(library_copy, tmp_path):
    marker = tmp_path / "the_pickle_ran"

    class Payload:
        def __reduce__(self):
            return (os.mkdir, (str(marker),))

    path = library_copy / "carry-box" / f"carry-box-{scenario_seed(0, 0)}.npz"
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["stage"] = np.array([Payload()], dtype=object)
    np.savez(path, **arrays)
    with pytest.raises(InvalidLibraryError) as info:
        ReferenceLibrary(library_copy)
    assert info.value.path == str(path) and "pickle" in info.value.reason
    assert not marker.exists()


def test_plans_that_raise_planning_error_are_counted_and_listed_not_fatal(tmp_path, monkeypatch):
    failing = scenario_seed(2, 1)
    real = references.plan_scenario

    def plan(scenario):
        if scenario.seed == failing:
            raise PlanningError("stand: no way (a test)")
        return real(scenario)

    monkeypatch.setattr(references, "plan_scenario", plan)
    report = build_library(tmp_path / "lib", ["stand"], 3, seed=2, progress=False)
    assert report.planned == {"stand": 2}
    assert [(f.skill, f.seed, f.error) for f in report.failures] == [("stand", failing, "stand: no way (a test)")]
    index = json.loads((tmp_path / "lib" / "index.json").read_text())
    assert index["failed"] == [{"skill": "stand", "seed": failing, "error": "stand: no way (a test)"}]
    lib = ReferenceLibrary(tmp_path / "lib")
    assert [e.seed for e in lib.entries("stand")] == [scenario_seed(2, 0), scenario_seed(2, 2)]
    assert lib.failures == report.failures


def test_the_command_line_refuses_bad_flags_in_one_line(library_dir):
    r = _cli("references", "--skills", "carry-box,fly", "--count", "1", "--out", str(library_dir / "x"))
    assert r.returncode == 2 and r.stderr.startswith("error: --skills: unknown source 'fly'"), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _cli("references", "--skills", "stand", "--count", "1", "--out", str(library_dir))
    assert r.returncode == 2 and r.stderr.startswith("error: --out:") and "holds a library" in r.stderr, r.stderr
    r = _cli("references", "--skills", "stand", "--count", "0", "--out", str(library_dir / "y"))
    assert r.returncode == 2 and "--count" in r.stderr, r.stderr
    with pytest.raises(UsageError, match="--workers"):
        build_library(library_dir / "z", ["stand"], 1, workers=0)


def test_a_plan_file_round_trips_a_reference(tmp_path):
    ref = stand_reference(RobotState.standing(), 0.2)
    path = tmp_path / "p.npz"
    save_plan(path, "stand", 5, ref)
    skill, seed, back = load_plan(path)
    assert (skill, seed, back.num_frames) == ("stand", 5, 11)
    np.testing.assert_array_equal(back.joint_positions, ref.joint_positions)
    np.testing.assert_array_equal(back.contacts, ref.contacts)
    with np.load(path, allow_pickle=False) as f:
        assert all(f[k].dtype != object for k in f.files)


# ----------------------------------------------------------------------------------------------
# Stand and walk-to


def test_stand_holds_the_standing_pose():
    robot = robot_state_from_scene(make_scenario("stand", 11).scene)
    ref = stand_reference(robot)
    assert ref.num_frames == 251 and ref.phase_names == ("hold",)
    np.testing.assert_array_equal(ref.joint_positions, np.tile(robot.joint_positions, (251, 1)))
    np.testing.assert_array_equal(ref.pelvis_position, np.tile(robot.base_position, (251, 1)))
    assert (ref.contacts == [False, False, True, True]).all()


@pytest.mark.parametrize("seed", [scenario_seed(0, i) for i in range(4)])
def test_walk_to_reaches_its_goal_with_the_stance_foot_planted(seed):
    scenario = make_scenario("walk-to", seed)
    robot = robot_state_from_scene(scenario.scene)
    goal = scenario.walk_goal
    assert 1.0 <= float(np.linalg.norm(goal[:2] - robot.base_position[:2])) <= 3.0
    ref = walk_reference(robot, goal[:2], goal[2])
    # It ends at the goal stance: feet's midpoint on the goal, heading the goal's.
    last = ref.keyframe(ref.num_frames - 1)
    p_left, p_right = feet_positions(last)
    np.testing.assert_allclose((p_left[:2] + p_right[:2]) / 2, goal[:2], atol=1e-3)
    assert abs(float(wrap_angle(yaw_of_quat(last.pelvis_quaternion) - goal[2]))) < 0.02
    # While one foot swings (its flag off), the other stays where it is (within the documented few mm
    # of drift per step). CF-Gen flags the swing foot on again from its apex down (the land phase),
    # so only single-support frames pin the stance foot.
    left = g1.TRACKED_BODIES.index(g1.LEFT_FOOT_BODY)
    c = ref.contacts
    for flag, body in ((2, left), (3, left + 1)):
        single = c[:, flag] & ~c[:, 5 - flag]
        run_starts = np.flatnonzero(np.diff(np.r_[0, single.astype(int)]) == 1)
        run_ends = np.flatnonzero(np.diff(np.r_[single.astype(int), 0]) == -1)
        assert len(run_starts) >= 2
        for a, b in zip(run_starts, run_ends, strict=True):
            drift = np.linalg.norm(ref.body_positions[a : b + 1, body] - ref.body_positions[a, body], axis=-1)
            assert drift.max() < 4e-3, (flag, a, b, drift.max())
    # Feet alternate, hands stay off, and the steps keep CF-Gen's limits.
    assert not c[:, :2].any() and (c[:, 2] | c[:, 3]).all() and not c[:, 2].all() and not c[:, 3].all()
    limits = CfGenConfig().step_limits
    feet = ref.body_positions[:, [left, left + 1]]
    assert np.linalg.norm(feet[:, 0, :2] - feet[:, 1, :2], axis=-1).max() < math.hypot(
        limits.max_step_length + 0.01, limits.stance_width + limits.max_lateral
    )


def test_walk_to_where_the_robot_stands_is_a_one_frame_hold():
    robot = RobotState.standing(base_position=np.array([0.3, -0.2, 0.757]))
    start = Keyframe(robot.base_position, robot.base_quaternion, robot.joint_positions)
    p_left, p_right = feet_positions(start)
    ref = walk_reference(robot, (p_left[:2] + p_right[:2]) / 2, 0.0)
    assert ref.num_frames == 1


def test_the_references_module_loads_no_simulator():
    code = "import sys, train.references; print([m for m in ('pydrake', 'mujoco', 'torch') if m in sys.modules])"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


# ----------------------------------------------------------------------------------------------
# The background planner


def test_the_background_planner_adds_fresh_plans_and_shuts_down_cleanly(library_dir):
    lib = ReferenceLibrary(library_dir)
    built = {(e.skill, e.seed) for s in lib.skills for e in lib.entries(s)}
    planner = BackgroundPlanner(lib, ["walk-to", "carry-box"])
    assert planner.first_index == 2  # it continues the library's stream after the built plans
    with planner:
        deadline = time.monotonic() + 240
        while planner.added < 3 and time.monotonic() < deadline:
            planner.collect(block_s=1.0)
        assert planner.alive
    assert planner.added >= 3, planner.failures
    assert not planner.alive and planner.exitcode == 0  # it stopped by itself, not terminated
    fresh = [(e.skill, e.seed) for s in ("walk-to", "carry-box") for e in lib.entries(s) if e.file is None]
    assert len(fresh) == planner.added and not set(fresh) & built
    assert {seed for _, seed in fresh} <= {scenario_seed(0, i) for i in range(2, 2 + planner.added)}
    assert ("walk-to", scenario_seed(0, 2)) in fresh and ("carry-box", scenario_seed(0, 2)) in fresh
    # A fresh plan is the plan of its seed.
    entry = next(e for e in lib.entries("walk-to") if e.file is None)
    goal = entry.scenario().walk_goal
    again = walk_reference(robot_state_from_scene(entry.scene), goal[:2], goal[2])
    np.testing.assert_array_equal(entry.reference.joint_positions, again.joint_positions)
    assert len(lib) == 4 + planner.added
    planner.close()  # closing twice is harmless


def test_the_background_planner_stops_while_its_queue_is_full(library_dir):
    lib = ReferenceLibrary(library_dir)
    planner = BackgroundPlanner(lib, ["stand"], queue_size=1, max_per_skill=2).start()
    try:
        deadline = time.monotonic() + 120
        while planner._queue.qsize() < 1 and time.monotonic() < deadline:  # the worker then blocks on a full queue
            time.sleep(0.2)
        time.sleep(0.5)
        started = time.monotonic()
    finally:
        planner.close(timeout_s=20)
    assert time.monotonic() - started < 20
    assert planner.exitcode == 0 and not planner.alive
    assert len(lib.entries("stand")) == 0 and planner.added == 0


def test_a_full_skill_makes_room_by_dropping_its_oldest_plans(library_copy):
    lib = ReferenceLibrary(library_copy)
    extra = [
        references.LibraryEntry("carry-box", s, lib.entries("carry-box")[0].reference, lib.entries("carry-box")[0].scene)
        for s in (7, 8)
    ]
    for entry in extra:
        lib.add(entry, max_per_skill=2)
    assert [e.seed for e in lib.entries("carry-box")] == [7, 8]
    assert len(lib.entries("push-suitcase")) == 2
