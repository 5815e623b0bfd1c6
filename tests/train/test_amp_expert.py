"""AMP expert windows from references: a robot replayed on a reference shows them, the sources list them, the env samples them.

The replay puts every world of the env on its reference's next frame instead of stepping the
physics (`ReplayBackend`): the env then reads the state back and builds its AMP observation as it
does in training, and that must equal `train.env.amp.expert_windows` built from the reference's
arrays alone. The reference's frames are also checked against MuJoCo's own kinematics.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch

from oc_drake.adapters import MujocoRobotAdapter
from oc_drake.models.mujoco_builder import BASE_JOINT
from oc_drake.models.scene import default_scene, scene_from_dict
from oc_drake.reference import Reference
from oc_drake.state import RobotState
from tests.train.conftest import REPO
from tests.train.test_motion import analytic_clip
from train import configs
from train.env.amp import (
    AMP_FRAME_SIZE,
    AMP_HISTORY,
    ExpertMotion,
    amp_windows,
    expert_windows,
    reference_amp_frames,
    sample_expert_windows,
)
from train.env.backend import CpuBackend
from train.env.env import EnvConfig, TrackingEnv
from train.env.episodes import MixtureSource, StandSource, source_motions
from train.env.sources import ClipSource, LibrarySource, WalkToSource, active_objects, clip_motions, prepared_scene
from train.motion import clip_to_reference, validate_clip
from train.references import ReferenceLibrary, build_library
from train.runner import Runner

WINDOW = AMP_HISTORY * AMP_FRAME_SIZE


class ReplayBackend:
    """A `CpuBackend` whose step puts each world on its reference's next frame (robot and objects) instead of simulating.

    The contact flags it reports are the reference's at that frame: the robot touches what the
    reference says it touches.
    """

    def __init__(self, inner: CpuBackend, reference: Reference) -> None:
        self.inner = inner
        self.reference = reference
        self.env: TrackingEnv | None = None
        self._adapter = MujocoRobotAdapter(inner.template.model, BASE_JOINT)
        self._contacts = np.zeros((inner.num_worlds, 4))

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def step(self, ctrl, substeps, wrench=None, *, first_ctrl=None):
        L = self.inner.layout
        frames = np.minimum(self.env.reference_index + 1, self.reference.num_frames - 1)
        qpos = self.inner.qpos().copy()
        qvel = np.zeros((self.inner.num_worlds, L.nv))
        r = self.reference
        for w, k in enumerate(frames.tolist()):
            state = RobotState.standing(r.joint_positions[k], r.pelvis_position[k], r.pelvis_quaternion[k])
            self._adapter.to_vectors(state, qpos[w], qvel[w])
            for i, name in enumerate(L.object_names):
                if name in r.object_names:
                    qpos[w, L.object_qpos[i] : L.object_qpos[i] + 7] = r.object_poses[k, r.object_names.index(name)]
        self.inner.reset(np.arange(self.inner.num_worlds), qpos, qvel)
        self._contacts = r.contacts[frames].astype(np.float64)

    def contacts(self):
        return self._contacts.copy()


def _replay_env(source, template, reference, n, seed=0):
    backend = ReplayBackend(CpuBackend([template] * n, threads=0), reference)
    env = TrackingEnv(backend, source, EnvConfig(max_episode_s=1000.0, seed=seed))
    backend.env = env
    return env


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """One CF-Gen plan of carry-box (one object) and one of stack-boxes (three stages, three boxes)."""
    out = tmp_path_factory.mktemp("amp-library") / "lib"
    report = build_library(out, ("carry-box", "stack-boxes"), 1, progress=False)
    assert not report.failures, report.failures
    return ReferenceLibrary(out)


def _source(library, skill, **kwargs):
    entry = library.entries(skill)[0]
    return LibrarySource(library, entry.scene, skills=(skill,), **kwargs), entry


# ----------------------------------------------------------------------------------------------
# Replays: the env's amp_obs on a robot exactly on the reference is the expert window


def test_a_walk_replayed_in_the_env_from_its_start_shows_the_expert_windows():
    source = WalkToSource(1, seed=3, random_start=False, domain_id=0.25)
    (motion,) = source.expert_motions()
    reference = motion.reference
    env = _replay_env(source, source.prepared, reference, n=1)
    env.reset()
    steps = 300  # the quasi-static walk's fourth foot-flag change comes at frame 250
    for k in range(1, steps + 1):
        _, _, dones, extras = env.step(torch.zeros(1, 29))
        assert not dones.any()
        window = extras["amp_obs"][0].numpy().astype(np.float64)
        np.testing.assert_allclose(window, expert_windows(motion, [k])[0], rtol=0.0, atol=1e-6)
        if k < AMP_HISTORY - 1:  # the slots before the episode's start hold its first frame
            first = window.reshape(AMP_HISTORY, AMP_FRAME_SIZE)[k:]
            np.testing.assert_array_equal(first, np.repeat(first[:1], len(first), axis=0))
    # over the replay the feet's flags changed and the joints moved; the domain id is the source's
    feet = reference.contacts[: steps + 1, 2:].astype(int)
    assert np.abs(np.diff(feet, axis=0)).sum() >= 4
    assert np.ptp(reference.joint_positions[: steps + 1], axis=0).max() > 0.2
    assert np.all(window.reshape(AMP_HISTORY, AMP_FRAME_SIZE)[:, -1] == 0.25)


@pytest.mark.parametrize("skill", ["carry-box", "stack-boxes"])
def test_a_plan_replayed_from_random_starts_shows_the_windows_with_the_start_stages_object(library, skill):
    source, entry = _source(library, skill, random_start=True, domain_id=0.5)
    (motion,) = source.expert_motions()
    reference = entry.reference
    assert motion.reference is reference
    # Replays of 6 random starts each, every window checked, until one world's object moved over its replay: a
    # stack-boxes plan walks round the boxes it does not carry, and a third of its frames move the object.
    moved = 0.0
    for seed in (2, 3, 4, 5):
        n = 6
        env = _replay_env(source, source.template, reference, n=n, seed=seed)
        env.reset()
        starts = env.reference_index.copy()
        alive = np.ones(n, dtype=bool)
        for j in range(1, 16):
            _, _, dones, extras = env.step(torch.zeros(n, 29))
            alive &= ~dones.numpy()
            for w in np.flatnonzero(alive):
                a = int(motion.active_object[starts[w]])
                frames = reference_amp_frames(reference, motion.object_positions[:, a], 0.5)
                # frames start + j down to start + j - 9, the slots before the start holding the start's frame
                rows = np.maximum(starts[w] + j - np.arange(AMP_HISTORY), starts[w])
                window = extras["amp_obs"][w].numpy().astype(np.float64)
                np.testing.assert_allclose(window, frames[rows].ravel(), rtol=0.0, atol=1e-6)
                if j >= AMP_HISTORY - 1 and motion.active_object[starts[w] + j - 9] == a:
                    # an episode that started at the window's oldest frame shows the same
                    np.testing.assert_allclose(window, expert_windows(motion, [starts[w] + j])[0], rtol=0.0, atol=1e-6)
        assert alive.sum() >= n - 1
        box = motion.object_positions[starts[:, None] + np.arange(16), motion.active_object[starts][:, None]]
        moved = float(np.linalg.norm(box[:, -1] - box[:, 0], axis=-1).max())
        if moved > 0.01:
            break
    # the object block is filled, and in some world the object moved over the replay
    assert moved > 0.01
    assert np.abs(window[33:36]).max() > 0.1 and window[-1] == 0.5


def test_the_listed_active_object_and_positions_are_those_of_the_sources_episodes(library):
    source, entry = _source(library, "stack-boxes", random_start=True)
    (motion,) = source.expert_motions()
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(60):
        episode = source.episode(0, rng)
        k = episode.start_frame
        seen.add(episode.active_object)
        assert motion.active_object[k] == episode.active_object
        np.testing.assert_array_equal(motion.object_positions[k], episode.object_poses[:, :3])
        np.testing.assert_array_equal(motion.object_positions[:, episode.active_object], episode.object_reference[:, :3])
    assert seen == {0, 1, 2}
    # no task, no object: the stage rule's edge cases
    assert active_objects(entry.scene, None, entry.reference).tolist() == [0] * entry.reference.num_frames
    empty = scene_from_dict({"name": "floor"})
    assert set(active_objects(empty, None, entry.reference).tolist()) == {-1}


def test_reference_frames_agree_with_mujocos_kinematics(library):
    entry = library.entries("carry-box")[0]
    reference = entry.reference
    scene = prepared_scene(entry.scene)
    m = scene.model
    d = mujoco.MjData(m)
    adapter = MujocoRobotAdapter(m, BASE_JOINT)
    box = reference.object_poses[:, 0, :3]
    frames = reference_amp_frames(reference, box, 3.0)
    pelvis = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso_link")
    for k in np.linspace(0, reference.num_frames - 1, 9).astype(int):
        state = RobotState.standing(reference.joint_positions[k], reference.pelvis_position[k], reference.pelvis_quaternion[k])
        qvel = np.zeros(m.nv)
        adapter.to_vectors(state, d.qpos, qvel)
        mujoco.mj_kinematics(m, d)
        R_B = d.xmat[pelvis].reshape(3, 3)
        R_T = d.xmat[torso].reshape(3, 3)
        yaw = math.atan2(R_T[1, 0], R_T[0, 0])
        c, s = math.cos(yaw), math.sin(yaw)
        rel = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ (box[k] - d.xpos[torso])
        expected = np.concatenate(
            [[d.xpos[pelvis][2]], state.joint_positions, R_B.T @ [0.0, 0.0, -1.0], rel, reference.contacts[k], [3.0]]
        )
        np.testing.assert_allclose(frames[k], expected, rtol=0.0, atol=1e-9)


def test_windows_stack_newest_first_and_hold_frame_zero_before_the_start():
    frames = np.arange(20 * AMP_FRAME_SIZE, dtype=np.float64).reshape(20, AMP_FRAME_SIZE)
    w = amp_windows(frames, [0, 4, 19]).reshape(3, AMP_HISTORY, AMP_FRAME_SIZE)
    assert w[:, :, 0].tolist() == [
        [0.0] * 10,
        [4 * 41.0, 3 * 41.0, 2 * 41.0, 41.0] + [0.0] * 6,
        [41.0 * (19 - i) for i in range(10)],
    ]
    with pytest.raises(ValueError, match="newest"):
        amp_windows(frames, [20])


def test_the_expert_core_loads_no_simulator():
    code = "import sys, train.env.amp; print([m for m in ('pydrake', 'mujoco', 'torch') if m in sys.modules])"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


# ----------------------------------------------------------------------------------------------
# Listings and sampling


def test_sources_list_their_references_with_the_weights_they_draw_them_by(library):
    spec = default_scene()
    stand = StandSource([spec, spec, scene_from_dict({"name": "other"})], duration_s=1.0)
    motions = stand.expert_motions()
    assert [m.weight for m in motions] == pytest.approx([2 / 3, 1 / 3])
    # the default scene's box is observed, resting where the scene puts it
    box = spec.object("box").pose.position
    assert motions[0].active_object.tolist() == [0] * motions[0].reference.num_frames
    np.testing.assert_allclose(motions[0].object_positions[:, 0], np.tile(box, (motions[0].reference.num_frames, 1)))
    assert set(motions[1].active_object.tolist()) == {-1}

    walks = WalkToSource(3, seed=1)
    mix = MixtureSource([stand, walks], [1.0, 3.0])
    listed = mix.expert_motions()
    assert [m.weight for m in listed] == pytest.approx([0.25 * 2 / 3, 0.25 / 3, 0.25, 0.25, 0.25])
    assert [m.reference for m in listed[2:]] == [r for r, _ in walks.walks]

    both = LibrarySource(library, library.entries("carry-box")[0].scene)
    assert [m.weight for m in both.expert_motions()] == [1.0]  # stack-boxes has another structure
    clips = ClipSource([r for r, _ in walks.walks[:2]], domain_id=4.0)
    assert [(m.weight, m.domain_id) for m in clips.expert_motions()] == [(0.5, 4.0), (0.5, 4.0)]

    class Bare:
        def episode(self, world, rng):
            return stand.episode(world, rng)

    with pytest.raises(TypeError, match="Bare"):
        source_motions(Bare())
    with pytest.raises(TypeError, match="Bare"):
        MixtureSource([stand, Bare()], [1.0, 1.0]).expert_motions()


def test_an_expert_motion_refuses_what_does_not_fit_naming_the_field():
    reference = WalkToSource(1).walks[0][0]
    T = reference.num_frames
    with pytest.raises(ValueError, match="object_positions"):
        ExpertMotion(reference, np.zeros((T - 1, 1, 3)), np.zeros(T, dtype=np.int64))
    with pytest.raises(ValueError, match="active_object"):
        ExpertMotion(reference, np.zeros((T, 1, 3)), np.full(T, 1, dtype=np.int64))
    with pytest.raises(ValueError, match="weight"):
        ExpertMotion.without_objects(reference, weight=0.0)
    with pytest.raises(ValueError, match="motions"):
        sample_expert_windows([], 3, np.random.default_rng(0))


def _check_rows_are_windows(rows, motions):
    """Every row is, to float32 rounding, one of the windows of the motions of its domain id."""
    windows = {}
    for m in motions:
        windows.setdefault(m.domain_id, []).append(expert_windows(m, np.arange(m.reference.num_frames)))
    candidates = {d: np.concatenate(w) for d, w in windows.items()}
    for row in rows:
        assert np.abs(candidates[float(row[-1])] - row).max(axis=1).min() < 1e-6


def test_the_env_samples_windows_of_its_sources_references_by_their_probabilities():
    stand = StandSource(scene_from_dict({"name": "locomotion"}), duration_s=2.0)
    walks = WalkToSource(2, seed=5, domain_id=1.0)
    template = prepared_scene(scene_from_dict({"name": "locomotion"}))
    env = TrackingEnv(CpuBackend([template], threads=0), MixtureSource([stand, walks], [0.3, 0.7]), EnvConfig(seed=7))
    before = env.rng.bit_generator.state
    expert = env.expert_amp_observations(1500)
    assert expert.shape == (1500, WINDOW) and expert.dtype == torch.float32
    assert env.rng.bit_generator.state == before, "the env's episode stream is left alone"
    rows = expert.numpy().astype(np.float64)
    assert set(np.unique(rows[:, -1]).tolist()) == {0.0, 1.0}
    stand_share = float(np.mean(rows[:, -1] == 0.0))
    assert abs(stand_share - 0.3) < 0.05
    _check_rows_are_windows(rows[:200], env.expert_motions())
    # the same seed gives the same windows, another seed others
    again = TrackingEnv(CpuBackend([template], threads=0), MixtureSource([stand, walks], [0.3, 0.7]), EnvConfig(seed=7))
    torch.testing.assert_close(again.expert_amp_observations(1500), expert, rtol=0.0, atol=0.0)
    other = TrackingEnv(CpuBackend([template], threads=0), MixtureSource([stand, walks], [0.3, 0.7]), EnvConfig(seed=8))
    assert not torch.equal(other.expert_amp_observations(1500), expert)


def test_clips_from_a_folder_join_the_expert_windows_at_their_share(tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    long, short = analytic_clip(50.0, duration=1.0), analytic_clip(50.0, duration=0.6)
    np.savez(folder / "b_long.npz", **long)
    np.savez(folder / "a_short.npz", **short)
    (folder / "manifest.json").write_text(json.dumps({"clips": {}}))
    clips = clip_motions(folder, domain_id=2.0)
    assert len(clips) == 2 and [m.weight for m in clips] == [0.5, 0.5]
    for motion, arrays in zip(clips, (short, long), strict=True):  # sorted by name
        expected = clip_to_reference(validate_clip(arrays))
        np.testing.assert_array_equal(motion.reference.joint_positions, expected.joint_positions)
    walks = WalkToSource(1, seed=2)
    env = TrackingEnv(
        CpuBackend([walks.prepared], threads=0), walks, EnvConfig(seed=1), expert_clips=clips, expert_clip_share=0.25
    )
    rows = env.expert_amp_observations(1200).numpy().astype(np.float64)
    share = float(np.mean(rows[:, -1] == 2.0))
    assert abs(share - 0.25) < 0.05
    _check_rows_are_windows(rows[:100], env.expert_motions())
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no .npz"):
        clip_motions(tmp_path / "empty")
    with pytest.raises(ValueError, match="expert_clip_share"):
        TrackingEnv(CpuBackend([walks.prepared], threads=0), walks, expert_clip_share=1.5)

    class Bare:
        def episode(self, world, rng):
            return walks.episode(world, rng)

    # a source that lists nothing: clips alone, at share 1
    bare = TrackingEnv(CpuBackend([walks.prepared], threads=0), Bare(), expert_clips=clips, expert_clip_share=1.0)
    assert set(np.unique(bare.expert_amp_observations(50).numpy()[:, -1]).tolist()) == {2.0}
    with pytest.raises(TypeError, match="Bare"):
        TrackingEnv(CpuBackend([walks.prepared], threads=0), Bare()).expert_amp_observations(5)


# ----------------------------------------------------------------------------------------------
# The runner on the real tracking env, AMP on


def test_two_iterations_of_the_cpu_recipe_with_amp_on_the_tracking_env(tmp_path):
    # the recipe's env as the runner's default factory builds it, with 2 walks planned instead of 64 (about 0.8 s each
    # with the residual feedforward)
    threads = torch.get_num_threads()
    base = configs.cpu()
    cfg = replace(
        base,
        max_iterations=2,
        rollout=4,
        save_interval=1,
        progress=False,
        env=replace(base.env, num_envs=3, episode_length=40, walk_pool_size=2),
        network=replace(base.network, hidden=(16, 16)),
        amp=replace(base.amp, enabled=True, hidden=(16,), replay_size=200, expert_count=256),
    )
    try:
        runner = Runner(cfg, out_dir=tmp_path)
        assert runner.amp is not None and tuple(runner.amp.expert.shape) == (256, WINDOW)
        runner.train()
    finally:
        torch.set_num_threads(threads)
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2]
    for r in rows:
        for key in ("disc_accuracy", "amp_loss", "grad_penalty", "disc_expert_score", "disc_policy_score", "mean_style_reward"):
            assert r[key] is not None and math.isfinite(r[key]), key
        assert 0.0 <= r["disc_accuracy"] <= 1.0
    # the expert windows are the locomotion references' (domain 0), their contact flags 0 or 1
    expert = runner.amp.expert.cpu().numpy().reshape(256, AMP_HISTORY, AMP_FRAME_SIZE)
    assert np.all(expert[:, :, -1] == 0.0) and np.all((expert[:, :, 36:40] == 0.0) | (expert[:, :, 36:40] == 1.0))
