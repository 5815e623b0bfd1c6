"""`train.env.sources`: library plans, clips and walks as episodes of one structure, started at a random phase."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import torch

from oc_drake.assist import AssistedController
from oc_drake.models.scene import scene_from_dict
from oc_drake.planning.goals import robot_state_from_scene
from oc_drake.reference import Reference
from tests.train.conftest import WALK_CLIP
from train.env.backend import CpuBackend, StructureError, structure_key
from train.env.env import EnvConfig, TrackingEnv
from train.env.episodes import ReferenceTrack
from train.env.sources import ClipSource, LibrarySource, WalkToSource, library_structures, object_kinds, prepared_scene
from train.motion import state_at
from train.references import WALK_DISTANCE_M, BackgroundPlanner, LibraryEntry, make_scenario, plan_scenario


def _group(library, skill: str, with_table: bool = False):
    """The structure group of ``skill`` 's plans (with or without a table)."""
    for scene, entries in library_structures(library):
        if entries[0].skill == skill and any(o.kind == "table" for o in scene.scene.objects) == with_table:
            return scene, entries
    raise AssertionError(f"no {skill} group")


def test_the_library_is_grouped_by_structure(small_library):
    groups = library_structures(small_library)
    keys = [structure_key(scene.model) for scene, _ in groups]
    assert len(set(keys)) == len(keys) >= 3  # box, box on a table (seed 1000003), ball, empty floor
    for scene, entries in groups:
        for e in entries:
            assert structure_key(prepared_scene(e.scene).model) == structure_key(scene.model)
    assert sum(len(entries) for _, entries in groups) == len(small_library)


def test_library_episodes_are_the_plans_of_the_structure_started_at_a_random_frame(small_library):
    template, entries = _group(small_library, "carry-box")
    source = LibrarySource(small_library, template)
    assert source.num_plans == len(entries)
    rng = np.random.default_rng(0)
    frames, seen = [], set()
    for _ in range(40):
        ep = source.episode(0, rng)
        (entry,) = [e for e in entries if e.reference is ep.reference]
        seen.add(entry.seed)
        assert structure_key(ep.scene.model) == structure_key(template.model)
        assert ep.scene.scene is entry.scene or ep.scene.scene.name == entry.scene.name
        # reference-state initialization: the reference's state at the start frame
        assert 0 <= ep.start_frame < ep.reference.num_frames - 1
        assert ep.robot.allclose(state_at(ep.reference, ep.start_frame), atol=0.0)
        np.testing.assert_array_equal(ep.object_poses[0], ep.reference.object_poses[ep.start_frame, 0])
        assert ep.active_object == 0 and ep.object_kinds == ("default",)
        np.testing.assert_array_equal(ep.object_reference, ep.reference.object_poses[:, 0])
        np.testing.assert_allclose(ep.half_extents[0], entry.scene.object("box").half_extents)
        frames.append(ep.start_frame)
    assert seen == {e.seed for e in entries}  # every plan of the group is drawn
    assert len(set(frames)) > 30  # start frames spread over the references
    fixed = LibrarySource(small_library, template, random_start=False)
    assert fixed.episode(0, rng).start_frame == 0


def test_a_kick_plans_ball_gets_the_kick_friction_class(small_library):
    template, _ = _group(small_library, "kick-ball")
    ep = LibrarySource(small_library, template).episode(0, np.random.default_rng(1))
    assert ep.object_kinds == ("kick",)


def test_a_template_without_plans_of_its_structure_is_refused(small_library):
    two_boxes = scene_from_dict(
        {
            "name": "two-boxes",
            "objects": [
                {"name": n, "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [x, 0.0, 0.15]}}
                for n, x in (("a", 1.0), ("b", 2.0))
            ],
        }
    )
    with pytest.raises(StructureError, match=r"'two-boxes', movable objects: a \(box\), b \(box\)"):
        LibrarySource(small_library, two_boxes)
    template, _ = _group(small_library, "carry-box")
    with pytest.raises(StructureError, match="no plan of kick-ball"):
        LibrarySource(small_library, template, skills=["kick-ball"])
    # a suitcase is one box geom like a box: a push-suitcase scene takes the carry-box plans (the same structure)
    assert LibrarySource(small_library, make_scenario("push-suitcase", 5).scene).num_plans == 3


def test_the_env_installs_each_episodes_scene_in_its_world(small_library):
    template, entries = _group(small_library, "carry-box")
    backend = CpuBackend([template] * 4, threads=0)
    env = TrackingEnv(backend, LibrarySource(small_library, template), EnvConfig(seed=3))
    env.reset()
    masses = backend.model_field("body_mass")
    import mujoco

    box = mujoco.mj_name2id(template.model, mujoco.mjtObj.mjOBJ_BODY, "box")
    names = []
    for w in range(4):
        scene = backend.world_scene(w)
        names.append(scene.scene.name)
        assert masses[w, box] == scene.scene.object("box").mass
        geom = int(np.flatnonzero(template.model.geom_bodyid == box)[0])
        np.testing.assert_allclose(backend.model_field("geom_size")[w, geom], scene.scene.object("box").half_extents)
        # the world starts where its episode's reference is at the start frame
        (entry,) = [e for e in entries if e.scene.name == scene.scene.name]
        start = state_at(entry.reference, int(env.reference_index[w]))
        np.testing.assert_allclose(env.backend.qpos()[w, :3], start.base_position, atol=1e-12)
    assert len(set(names)) > 1  # the worlds hold different plans' scenes
    for _ in range(3):
        env.step(torch.zeros(4, 29))


def test_new_plans_from_the_background_are_taken_in_without_waiting(small_library, tmp_path):
    template, entries = _group(small_library, "walk-to")

    class Planner:
        """A background planner stand-in: one fresh walk waits after the third episode."""

        def __init__(self) -> None:
            self.calls: list[float] = []
            scenario = make_scenario("walk-to", 7)
            self.fresh = LibraryEntry("walk-to", 7, plan_scenario(scenario), scenario.scene)

        def collect(self, *, block_s: float = 0.0) -> int:
            self.calls.append(block_s)
            if len(self.calls) == 3:
                small_library.add(self.fresh)
                return 1
            return 0

    planner = Planner()
    source = LibrarySource(small_library, template, planner=planner)  # type: ignore[arg-type]
    before = source.num_plans
    rng = np.random.default_rng(0)
    drawn = [source.episode(0, rng).reference for _ in range(60)]
    assert planner.calls == [0.0] * 60  # collected before every episode, never blocking
    assert source.num_plans == before + 1
    assert any(r is planner.fresh.reference for r in drawn[3:]) and all(r is not planner.fresh.reference for r in drawn[:2])
    # the real planner: plans arrive while episodes are drawn
    library = type(small_library)(small_library.directory)
    real = BackgroundPlanner(library, ["walk-to"]).start()
    try:
        source = LibrarySource(library, template, planner=real)
        start = time.monotonic()
        while source.num_plans == len(entries) and time.monotonic() - start < 240:
            source.episode(0, rng)
            time.sleep(0.05)
        assert source.num_plans > len(entries)
    finally:
        real.close()


def test_clip_episodes(clip_dir):
    source = ClipSource([clip_dir / WALK_CLIP])
    rng = np.random.default_rng(0)
    frames = set()
    for _ in range(10):
        ep = source.episode(0, rng)
        assert ep.robot.allclose(state_at(ep.reference, ep.start_frame), atol=0.0)
        assert ep.active_object is None and ep.object_poses.shape == (0, 7) and ep.scene is source.prepared
        frames.add(ep.start_frame)
    assert len(frames) == 10
    # in a scene with a box, the box rests where the scene puts it and is not observed
    boxed = ClipSource(
        [source.references[0]],
        scene_from_dict(
            {"objects": [{"name": "b", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [3.0, 0.0, 0.15]}}]}
        ),
    )
    ep = boxed.episode(0, rng)
    np.testing.assert_array_equal(ep.object_poses, [[3.0, 0.0, 0.15, 1.0, 0.0, 0.0, 0.0]])
    assert ep.active_object is None and ep.object_kinds == ("default",)


def test_walks_go_one_to_three_metres_and_start_at_a_random_frame():
    source = WalkToSource(4, seed=11)
    for reference, goal in source.walks:
        distance = WalkToSource.goal_distance(reference, goal)
        assert WALK_DISTANCE_M[0] - 1e-9 <= distance <= WALK_DISTANCE_M[1] + 1e-9
        # the walk ends at its goal stance (the pelvis over the feet's midpoint, facing the goal's heading)
        assert np.linalg.norm(reference.pelvis_position[-1, :2] - goal[:2]) < 0.05
        q = reference.pelvis_quaternion[-1]
        yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
        assert abs(math.remainder(yaw - goal[2], 2 * math.pi)) < 0.05
    # walk i is the library's walk-to plan of scenario seed + i
    scenario = make_scenario("walk-to", 12)
    np.testing.assert_array_equal(source.walks[1][0].joint_positions, plan_scenario(scenario).joint_positions)
    assert robot_state_from_scene(scenario.scene).base_position[0] == source.walks[1][0].pelvis_position[0, 0]
    ep = source.episode(0, np.random.default_rng(2))
    assert isinstance(ep.reference, Reference) and ep.start_frame > 0 and ep.scene is source.prepared


def test_the_kinematic_track_has_the_assisted_controllers_pelvis_targets(small_library):
    _, entries = _group(small_library, "carry-box")
    entry = entries[0]
    box = entry.scene.object("box")
    controller = AssistedController(
        {"box": box.mass}, {"box": box.mu}, half_extents={"box": box.half_extents}, support_friction=entry.scene.floor.friction
    )
    reference = entry.reference.cut(300)
    full = ReferenceTrack.of(reference, controller)
    kinematic = ReferenceTrack.kinematic(reference)
    np.testing.assert_allclose(kinematic.pelvis_targets, full.pelvis_targets, rtol=0, atol=1e-9)
    assert not kinematic.has_feedforward and full.has_feedforward
    assert np.abs(full.pelvis_targets[:, 7:]).max() > 0.05  # the pelvis moves: velocities are compared


def test_object_kinds_follow_the_stages_skills():
    scenario = make_scenario("relocate-kick", 1000000)
    kinds = object_kinds(scenario.scene, scenario.task)
    assert len(kinds) == len(scenario.scene.movable_objects)
    assert kinds[0] == "relocate"  # the ball is relocated first, then kicked: its first stage's class


class _Tagged:
    """A stand-in source whose episodes are its tag (MixtureSource passes them through)."""

    def __init__(self, tag):
        self.tag = tag

    def episode(self, world, rng):
        return self.tag


def test_a_mixture_draws_its_sources_with_their_probabilities():
    from train.env.episodes import MixtureSource

    mix = MixtureSource([_Tagged("stand"), _Tagged("walk")], [0.3, 0.7])
    rng = np.random.default_rng(4)
    draws = [mix.episode(0, rng) for _ in range(20_000)]
    share = draws.count("stand") / len(draws)
    # binomial standard error at n = 20,000 and p = 0.3 is 0.0032: 5 of them
    assert abs(share - 0.3) < 0.016
    again = [mix.episode(0, np.random.default_rng(4)) for _ in range(3)]
    assert again == [MixtureSource([_Tagged("stand"), _Tagged("walk")], [0.3, 0.7]).episode(0, np.random.default_rng(4))] * 3


@pytest.mark.parametrize(
    ("sources", "weights", "message"),
    [([], [], "sources"), ([_Tagged("a")], [1.0, 2.0], "weights"), ([_Tagged("a"), _Tagged("b")], [1.0, 0.0], "weights")],
)
def test_a_bad_mixture_names_its_argument(sources, weights, message):
    from train.env.episodes import MixtureSource

    with pytest.raises(ValueError, match=message):
        MixtureSource(sources, weights)


def test_the_locomotion_task_mixes_stands_and_walks():
    from train.env.episodes import MixtureSource, StandSource
    from train.env.factory import LOCOMOTION_STAND_SHARE, make_tracking_env

    env = make_tracking_env(
        task="locomotion",
        num_envs=2,
        seed=0,
        action_mode="residual",
        episode_length=50,
        assist=True,
        randomization=False,
        threads=0,
        walk_pool_size=2,
    )
    source = env.episodes
    assert isinstance(source, MixtureSource)
    assert isinstance(source.sources[0], StandSource) and isinstance(source.sources[1], WalkToSource)
    assert source.probabilities.tolist() == pytest.approx([LOCOMOTION_STAND_SHARE, 1 - LOCOMOTION_STAND_SHARE])
    # the walks are scenarios at training seeds, never at an evaluation seed (below 1,000,000)
    walk = source.sources[1]
    assert len(walk.walks) == 2
    for i, (_reference, goal) in enumerate(walk.walks):
        scenario = make_scenario("walk-to", 1_000_000 + i)
        assert goal.tolist() == scenario.walk_goal.tolist()
