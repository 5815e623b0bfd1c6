"""`TrackingEnv`: the CF-Track training env over a `PhysicsBackend`, rsl-rl style.

Each policy step (50 Hz, `oc_drake.timing.CONTROL_PERIOD_S`) the env maps the actions to PD
targets (`oc_drake.actions.joint_targets`, absolute or residual), steps the physics
`oc_drake.timing.SUBSTEPS` times (with the assist's pelvis wrench per physics step when it is
on, scaled per world: the curriculum), reads the state back, checks terminations, computes
the reward (a pluggable function), resets the worlds that are done (a new `Episode` from
the `EpisodeSource`) and builds the observations through the shared cores
(`oc_drake.observation`, `oc_drake.contact_flow`): the same vectors the Drake diagram builds.

The reward is the paper's (`train.env.reward.PaperReward` by default), the terminations
`train.rewards.compute_terminations` (a fall, the object far from its reference) and the end
of the reference (a time-out). Domain randomization plugs in through `DomainRandomization`
(`train.env.domain.PaperRandomization` is the paper's): per-world model fields at a reset,
pushes after a step, and two joint offsets the env applies itself (the encoder bias on the
observed joint positions, the default joint offset on the absolute actions' nominal pose and
on the observation's reference pose).

The timing copies the Drake diagram: the action computed from the state at tick ``k`` drives
the physics from one physics step after tick ``k`` to tick ``k + 1``; the first physics step
after the tick still holds the previous tick's targets, as Drake's discrete plant applies a new
action one plant step after the tick (`EnvConfig.action_latency_steps`; the parity tests pin
it). The observation at ``k + 1`` is built from the state then and the reference frame ``k + 1``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from oc_drake.actions import ACTION_MODES, joint_targets, uses_reference
from oc_drake.adapters import MujocoRobotAdapter
from oc_drake.assist import AssistGains
from oc_drake.contact_flow import OFFSETS, FlowTargets, sample_flow_vector, torso_pose
from oc_drake.models import g1
from oc_drake.models.mujoco_builder import BASE_JOINT
from oc_drake.observation import (
    FRAME_OBS_SIZE,
    HISTORY,
    ObjectPose,
    ObservationSpec,
    critic_extras,
    frame_observation,
    policy_observation,
    push_history,
    residual_extras,
)
from oc_drake.spatial import quat_to_rotation, rotation_to_quat
from oc_drake.standing import state_balance_torques
from oc_drake.state import BodyPoses, RobotState
from oc_drake.timing import CONTROL_PERIOD_S, PHYSICS_TIME_STEP_S, SUBSTEPS
from train.env.amp import AMP_FRAME_SIZE, AMP_HISTORY, ExpertMotion, amp_frame, sample_expert_windows
from train.env.assist import assist_xfrc, pelvis_wrench_batch
from train.env.backend import PhysicsBackend
from train.env.episodes import Episode, EpisodeSource, source_motions
from train.rewards import TerminationConfig, compute_terminations

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

EXPERT_SEED_OFFSET = 0x414D50
"""The expert windows' generator is seeded with (`EnvConfig.seed`, this): its draws leave the env's own stream alone."""

_CONTACT_COLUMNS = slice(45, 49)
_FOOT_CONTACT_COLUMNS = slice(47, 49)
_FOOT_POSITION_COLUMNS = np.r_[27:30, 36:39]
"""The frames' ankle-roll positions (left, right): `FlowTargets` packs position 3 and 6D rotation per tracked body."""
"""The contact flags in a `FlowTargets` frame (after the 5 bodies' 9 values)."""


@dataclass(frozen=True)
class StepData:
    """What a reward function sees after a policy step, before any reset (N worlds).

    Attributes:
        state: the robot now (fields (N, ...), `oc_drake.state.RobotState` conventions).
        bodies: world poses of `g1.TRACKED_BODIES` now: positions (N, 5, 3), rotations (N, 5, 3, 3).
        previous_body_positions: (N, 5, 3) the same bodies' positions one policy step earlier, m
            (finite differences give their velocities, e.g. for a foot-slip penalty).
        reference_frame: (N, 49) the reference at the new tick in the `oc_drake.contact_flow`
            frame layout, world frame: per tracked body its position (m) and 6D rotation, then the
            4 contact flags.
        reference_body_quaternions: (N, 5, 4) the same bodies' reference orientations (w, x, y, z).
        reference_joint_positions: (N, 29) the reference's joints at the new tick, rad.
        reference_pelvis: (N, 13) the reference's pelvis position, quaternion, linear and angular velocity.
        object_pose: (N, 7) the active object's position and quaternion (identity where there is none).
        object_reference: (N, 7) its reference pose at the new tick.
        object_present: (N,) 1.0 where there is an active object.
        contacts: (N, 4) measured contact flags during the last physics step.
        actuator_force: (N, 29) actuator forces during the last physics step, N m.
        action: (N, 29) the action just applied.
        last_action: (N, 29) the action before it (zeros after a reset).
        joint_targets: (N, 29) the PD targets the action gave, rad.
        joint_limits: ((29,), (29,)) lower and upper joint limits, rad.
        dt: the policy step, s.
    """

    state: RobotState
    bodies: BodyPoses
    previous_body_positions: FloatArray
    reference_frame: FloatArray
    reference_body_quaternions: FloatArray
    reference_joint_positions: FloatArray
    reference_pelvis: FloatArray
    object_pose: FloatArray
    object_reference: FloatArray
    object_present: FloatArray
    contacts: FloatArray
    actuator_force: FloatArray
    action: FloatArray
    last_action: FloatArray
    joint_targets: FloatArray
    joint_limits: tuple[FloatArray, FloatArray]
    dt: float


class RewardTerms(Protocol):
    """What a reward function may return instead of a bare array: the total and its weighted parts.

    `train.rewards.RewardBreakdown` is one. The env logs the mean of each weighted term over the
    worlds in ``extras["log"]`` as ``reward/<name>``.
    """

    @property
    def total(self) -> Any:
        """(N,) the reward."""
        ...

    @property
    def weighted(self) -> dict[str, Any]:
        """Each term's (N,) contribution to ``total``."""
        ...


RewardFn = Callable[[StepData], "FloatArray | RewardTerms"]
"""``reward(step) -> (N,)`` the reward of each world for the step just taken (or a `RewardTerms`)."""


class DomainRandomization(Protocol):
    """Hooks for domain randomization (`train.env.domain.PaperRandomization` is the paper's)."""

    def on_reset(self, backend: PhysicsBackend, worlds: IntArray, rng: np.random.Generator, episodes: Sequence[Episode]) -> None:
        """Before worlds ``worlds`` start ``episodes`` (their scenes installed): set their model parameters."""
        ...

    def on_step(self, backend: PhysicsBackend, episode_ticks: NDArray[np.int64], rng: np.random.Generator) -> None:
        """After each policy step's physics, before the state is read: e.g. pushes (`PhysicsBackend.set_qvel`)."""
        ...

    def joint_offsets(self) -> tuple[FloatArray, FloatArray]:
        """(N, 29) encoder bias and (N, 29) default joint offset of every world now, rad.

        The env adds the encoder bias to the joint positions the policy observes, and the default
        joint offset to the pose both the observation and the absolute actions are relative to.
        """
        ...


@dataclass(frozen=True)
class EnvConfig:
    """The env's settings.

    Attributes:
        action_mode: ``absolute`` or ``residual`` (`oc_drake.actions`).
        assist: whether the pelvis assist acts (then per world, times `TrackingEnv.assist_scale`).
        assist_gains: the assist's gains and bounds.
        initial_assist_scale: every world's assist factor at the start (the curriculum changes it).
        max_episode_s: episodes are cut (a time-out) after this long, s.
        termination: the early terminations (`train.rewards.TerminationConfig`, the one the
            rewards module defines).
        seed: the env's random generator seed (episode sampling and the randomization hooks).
        action_clip: actions are clipped to [-action_clip, action_clip] first (``None``: not clipped).
        action_latency_steps: physics steps after the tick during which the previous targets
            still hold: 1 copies the Drake diagram (its discrete plant applies a new action one
            plant step after the tick), 0 a plain MuJoCo decimation loop.
        push_curriculum: the curriculum's scale (`TrackingEnv.set_assist_scale`) also weakens the
            randomization's pushes: their velocities are multiplied by ``1 - scale`` (the mean over
            the worlds, clipped to [0, 1]). With ``assist`` off the curriculum then only grows the
            pushes, from none at scale 1 to the paper's at 0.
    """

    action_mode: str = "absolute"
    assist: bool = False
    assist_gains: AssistGains = field(default_factory=AssistGains)
    initial_assist_scale: float = 1.0
    max_episode_s: float = 20.0
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    seed: int = 0
    action_clip: float | None = None
    action_latency_steps: int = 1
    push_curriculum: bool = False

    def __post_init__(self) -> None:
        if self.action_latency_steps not in (0, 1):
            raise ValueError(f"EnvConfig.action_latency_steps: expected 0 or 1, got {self.action_latency_steps!r}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"EnvConfig.action_mode: expected one of {', '.join(ACTION_MODES)}, got {self.action_mode!r}")
        if not (np.isfinite(self.max_episode_s) and self.max_episode_s > 0):
            raise ValueError(f"EnvConfig.max_episode_s: expected a positive number of seconds, got {self.max_episode_s!r}")
        if not (np.isfinite(self.initial_assist_scale) and self.initial_assist_scale >= 0):
            raise ValueError(f"EnvConfig.initial_assist_scale: expected a finite value >= 0, got {self.initial_assist_scale!r}")


class _References:
    """Every world's current reference, packed for batched reads (capacity grows with the longest)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.capacity = 0
        self.frames = np.zeros((n, 0, 49))
        self.quaternions = np.zeros((n, 0, len(g1.TRACKED_BODIES), 4))
        self.joints = np.zeros((n, 0, g1.NUM_JOINTS))
        self.feedforward = np.zeros((n, 0, g1.NUM_JOINTS))
        self.pelvis = np.zeros((n, 0, 13))
        self.objects = np.zeros((n, 0, 7))
        self.length = np.ones(n, dtype=np.int64)
        self._packed: dict[int, tuple[Any, FloatArray, FloatArray]] = {}

    def _pack(self, reference: Any) -> tuple[FloatArray, FloatArray]:
        """The reference's `FlowTargets` frames and tracked-body quaternions, packed once per reference object."""
        hit = self._packed.get(id(reference))
        if hit is None or hit[0] is not reference:
            if len(self._packed) > 512:  # about 1.3 MB a 2,300-frame plan
                self._packed.clear()
            hit = (reference, FlowTargets.from_reference(reference).frames, rotation_to_quat(reference.body_rotations))
            self._packed[id(reference)] = hit
        return hit[1], hit[2]

    def _grow(self, capacity: int) -> None:
        def pad(a: FloatArray) -> FloatArray:
            if a.shape[1] == 0:
                return np.zeros((self.n, capacity) + a.shape[2:])
            return np.concatenate([a, np.repeat(a[:, -1:], capacity - a.shape[1], axis=1)], axis=1)

        self.frames, self.joints, self.feedforward = pad(self.frames), pad(self.joints), pad(self.feedforward)
        self.pelvis, self.objects, self.quaternions = pad(self.pelvis), pad(self.objects), pad(self.quaternions)
        self.capacity = capacity

    def set(self, world: int, episode: Episode, window: int) -> int:
        """Put ``episode`` 's frames from its start frame on (at most ``window`` of them) in row ``world``; returns the start frame.

        The env's tick of that world counts from the start frame: an episode is cut after
        `TrackingEnv.max_episode_length` steps, so a window of that plus the flow's look-ahead
        holds every frame it can read (a reference of 8,000 frames is not copied whole per reset).
        """
        ref = episode.reference
        start = min(max(int(episode.start_frame), 0), ref.num_frames - 1)
        stop = min(ref.num_frames, start + window)
        T = stop - start
        if T > self.capacity:
            self._grow(T)
        packed, quaternions = self._pack(ref)

        def put(target: FloatArray, values: FloatArray) -> None:
            target[world, :T] = values[start:stop]
            target[world, T:] = values[stop - 1]

        put(self.frames, packed)
        put(self.quaternions, quaternions)
        put(self.joints, ref.joint_positions)
        put(self.feedforward, episode.track.feedforward)
        put(self.pelvis, episode.track.pelvis_targets)
        if episode.object_reference is not None:
            put(self.objects, episode.object_reference)
        else:
            self.objects[world] = 0.0
            self.objects[world, :, 3] = 1.0
        self.length[world] = T
        return start

    def targets(self) -> FlowTargets:
        return FlowTargets(self.frames, self.length)


class TrackingEnv:
    """The CF-Track training env: N worlds of one backend, torch tensors in and out (rsl-rl ``VecEnv`` style).

    Shapes (N = `num_envs`, float32 tensors on `device`):

    - ``step(actions)``: ``actions`` (N, 29), one value per canonical joint (the policy's raw
      output; `oc_drake.actions` maps it). Returns ``(observations, rewards, dones, extras)``:
      ``observations`` a dict with ``"policy"`` (N, 1229: `oc_drake.observation` 's contact flow
      539 then 5 history frames of 138) and ``"critic"`` (N, 1241: the policy's then
      `oc_drake.observation.critic_extras` 12); ``rewards`` (N,); ``dones`` (N,) bool, the worlds
      whose episode ended at this step (they were reset, and their observation is the new
      episode's first); ``extras`` a dict with ``"time_outs"`` (N,) bool (the episode was cut:
      reference end or `EnvConfig.max_episode_s`, not a failure), ``"terminations"`` (N,) bool
      (failures: a fall, the object lost), ``"amp_obs"`` (N, 410: 10 AMP frames of 41 newest
      first, `train.env.amp`, at the state the step reached, before any reset) and ``"log"`` (a
      dict of floats: this step's termination rates, ``reward/<term>`` the mean weighted value
      of each reward term when the reward function returns them, ``reward/total``, and
      ``assist_scale`` the mean assist factor). After a reset the AMP history restarts
      from the new state's frame, with the reference's contact flags (no physics step has
      measured contacts yet). The observations are a plain dict; rsl-rl
      3 and later take a ``tensordict.TensorDict(observations, batch_size=[N])``.
    - ``reset()``: every world starts a new episode; returns the observations (as above).
    - ``get_observations()``: the last observations.
    - ``set_assist_scale(scale)``: every world's assist factor (a float, or (N,)): the curriculum.
    - ``expert_amp_observations(count)``: (count, 410) expert AMP windows for the discriminator,
      from the episode source's references and the expert clips (`expert_motions`).

    Attributes:
        num_envs: N.
        num_actions: 29.
        max_episode_length: policy steps after which an episode is cut.
        episode_length_buf: (N,) int64 tensor, policy steps since each world's reset (a view of
            the env's counter; assigning a tensor to it sets the counter, as rsl-rl's runner does
            to spread the episodes' ends).
        assist_scale: (N,) float64 numpy array, each world's assist factor (the curriculum's knob;
            `set_assist_scale` sets it).
        reference_index: (N,) each world's frame in its episode's reference now.
        device: the torch device of every tensor.
        spec: the observation layout.
        profile: seconds spent per phase of `step`, summed over steps (see `reset_profile`).

    Args:
        backend: the N worlds.
        episodes: where each world's episodes come from.
        config: the settings.
        reward: the reward function (default `train.env.reward.PaperReward`, the paper's table).
        randomization: domain-randomization hooks (none by default).
        device: the tensors' device (default: the backend's, CPU for `CpuBackend`).
        expert_clips: motions that are AMP expert data only, besides the source's references
            (`train.env.sources.clip_motions` of a clip folder).
        expert_clip_share: the share of expert windows drawn from ``expert_clips`` (when there are any).
    """

    num_actions: int = g1.NUM_JOINTS

    def __init__(
        self,
        backend: PhysicsBackend,
        episodes: EpisodeSource,
        config: EnvConfig | None = None,
        *,
        reward: RewardFn | None = None,
        randomization: DomainRandomization | None = None,
        device: torch.device | str | None = None,
        expert_clips: Sequence[ExpertMotion] = (),
        expert_clip_share: float = 0.5,
    ) -> None:
        if not (np.isfinite(expert_clip_share) and 0.0 <= expert_clip_share <= 1.0):
            raise ValueError(f"expert_clip_share: expected a share in [0, 1], got {expert_clip_share!r}")
        self.expert_clips = list(expert_clips)
        self.expert_clip_share = float(expert_clip_share)
        self.backend = backend
        self.episodes = episodes
        self.cfg = config or EnvConfig()
        if reward is None:
            from train.env.reward import PaperReward

            reward = PaperReward()
        self.reward_fn = reward
        self.randomization = randomization
        self.device = torch.device(device if device is not None else getattr(backend, "device", "cpu"))
        self.spec = ObservationSpec()
        self.num_envs = n = backend.num_worlds
        self.max_episode_length = int(round(self.cfg.max_episode_s / CONTROL_PERIOD_S))
        self._window = self.max_episode_length + max(OFFSETS) + 2
        self.rng = np.random.default_rng(self.cfg.seed)
        self._expert_rng = np.random.default_rng((self.cfg.seed, EXPERT_SEED_OFFSET))
        L = backend.layout
        self._adapter = MujocoRobotAdapter(backend.template.model, BASE_JOINT)
        self._refs = _References(n)
        self._tick = np.zeros(n, dtype=np.int64)
        self._start_frame = np.zeros(n, dtype=np.int64)
        self._episode_length = np.zeros(n, dtype=np.int64)
        self._episode_length_t = torch.from_numpy(self._episode_length)
        self._active = np.full(n, -1, dtype=np.int64)
        self._half_extents = np.zeros((n, 3))
        self._domain = np.zeros(n)
        self.assist_scale = np.full(n, self.cfg.initial_assist_scale, dtype=np.float64)
        self._apply_push_curriculum()
        self._last_action = np.zeros((n, g1.NUM_JOINTS))
        self._history = np.zeros((n, HISTORY, FRAME_OBS_SIZE))
        self._amp_history = np.zeros((n, AMP_HISTORY, AMP_FRAME_SIZE))
        self._ctrl = np.zeros((n, L.nu))
        self._previous_ctrl = np.zeros((n, L.nu))
        self._encoder_bias = np.zeros((n, g1.NUM_JOINTS))
        self._default_offset = np.zeros((n, g1.NUM_JOINTS))
        self._body_positions = np.zeros((n, len(g1.TRACKED_BODIES), 3))
        self._com_offsets = backend.model_field("body_ipos")[:, L.wrench_body_ids]
        self._lower, self._upper = g1.joint_limits()
        self._observations: dict[str, torch.Tensor] = {}
        self._arrays: dict[str, FloatArray] = {}
        self.profile: dict[str, float] = {}

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """(N,) int64: policy steps since each world's reset (a view of the env's counter)."""
        return self._episode_length_t

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl-rl's runner assigns random lengths at the start (init_at_random_ep_len): copy them in.
        self._episode_length[:] = torch.as_tensor(value).detach().to("cpu", torch.int64).numpy()

    def set_assist_scale(self, scale: float | FloatArray | torch.Tensor) -> None:
        """Set every world's assist factor: one float for all, or (N,) one per world (finite, >= 0)."""
        if isinstance(scale, torch.Tensor):
            scale = scale.detach().to("cpu", torch.float64).numpy()
        a = np.asarray(scale, dtype=np.float64)
        if a.shape not in ((), (self.num_envs,)):
            raise ValueError(f"scale: expected a float or shape ({self.num_envs},), got shape {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"scale: expected finite values >= 0, got values in [{a.min()}, {a.max()}]")
        self.assist_scale[:] = a
        self._apply_push_curriculum()

    def _apply_push_curriculum(self) -> None:
        """With `EnvConfig.push_curriculum`, hand ``1 - mean(assist_scale)`` to the randomization's ``push_scale``."""
        if self.cfg.push_curriculum and self.randomization is not None and hasattr(self.randomization, "push_scale"):
            self.randomization.push_scale = float(np.clip(1.0 - self.assist_scale.mean(), 0.0, 1.0))

    @property
    def push_scale(self) -> float:
        """The randomization's push scale (1 without a randomization that has one)."""
        return float(getattr(self.randomization, "push_scale", 1.0))

    @property
    def reference_index(self) -> NDArray[np.int64]:
        """(N,) each world's reference frame now (its episode's start frame plus the ticks since)."""
        return self._start_frame + self._tick

    def observation_arrays(self) -> dict[str, FloatArray]:
        """The last observations as float64 numpy arrays (``policy`` (N, 1229), ``critic`` (N, 1241)), before the float32 cast."""
        return {k: v.copy() for k, v in self._arrays.items()}

    def expert_motions(self) -> list[ExpertMotion]:
        """The motions expert windows are drawn from: the episode source's references and the expert clips.

        With clips, the source's weigh ``1 - expert_clip_share`` in all and the clips'
        ``expert_clip_share`` (each group keeps its own proportions); without, the source's alone.
        A source that lists no references (`train.env.episodes.source_motions`) needs clips and a share of 1.

        Raises:
            TypeError: the source lists no references and the clips do not stand in for it.
        """
        share = self.expert_clip_share if self.expert_clips else 0.0
        groups: list[tuple[list[ExpertMotion], float]] = []
        if share < 1.0:
            groups.append((source_motions(self.episodes), 1.0 - share))
        if share > 0.0:
            groups.append((self.expert_clips, share))
        motions = []
        for listed, part in groups:
            total = sum(m.weight for m in listed)
            motions += [m.reweighted(part / total) for m in listed]
        return motions

    def expert_amp_observations(self, count: int) -> torch.Tensor:
        """(count, 410) float32 expert AMP observations on the env's device, drawn from `expert_motions`.

        Each window is a motion by its weight, then its newest frame uniformly
        (`train.env.amp.sample_expert_windows`): the window a robot exactly on that motion shows
        there. The draws come from the env's expert generator (seeded by `EnvConfig.seed`), so a
        seeded env gives the same windows.
        """
        windows = torch.from_numpy(sample_expert_windows(self.expert_motions(), int(count), self._expert_rng))
        return windows if self.device.type == "cpu" else windows.to(self.device)

    # -- profiling -----------------------------------------------------------------------------

    @contextmanager
    def _timed(self, name: str):  # type: ignore[no-untyped-def]
        start = time.perf_counter()
        try:
            yield
        finally:
            self.profile[name] = self.profile.get(name, 0.0) + time.perf_counter() - start

    def reset_profile(self) -> None:
        """Forget the time sums of `profile`."""
        self.profile = {}

    # -- episodes ------------------------------------------------------------------------------

    def _start_episodes(self, worlds: IntArray) -> None:
        """New episodes for ``worlds``: their scenes, the randomization hook, reference buffers, backend state."""
        if len(worlds) == 0:
            return
        L = self.backend.layout
        episodes = [self.episodes.episode(w, self.rng) for w in worlds.tolist()]
        swap = [(w, ep.scene) for w, ep in zip(worlds.tolist(), episodes, strict=True) if ep.scene is not None]
        swap = [(w, sc) for w, sc in swap if sc is not self.backend.world_scene(w)]
        if swap:
            self.backend.set_world_scenes(np.array([w for w, _ in swap], dtype=np.intp), [sc for _, sc in swap])
        if self.randomization is not None:
            self.randomization.on_reset(self.backend, worlds, self.rng, episodes)
            bias, offset = self.randomization.joint_offsets()
            self._encoder_bias[worlds] = np.asarray(bias)[worlds]
            self._default_offset[worlds] = np.asarray(offset)[worlds]
        if swap or self.randomization is not None:
            self._com_offsets = self.backend.model_field("body_ipos")[:, L.wrench_body_ids]
        qpos = np.zeros((len(worlds), L.nq))
        qvel = np.zeros((len(worlds), L.nv))
        for k, (w, ep) in enumerate(zip(worlds.tolist(), episodes, strict=True)):
            if ep.object_poses.shape != (L.num_objects, 7):
                raise ValueError(
                    f"episode for world {w}: object_poses has shape {ep.object_poses.shape}, the backend's scene has "
                    f"{L.num_objects} movable objects ({', '.join(L.object_names) or 'none'})"
                )
            if uses_reference(self.cfg.action_mode) and not ep.track.has_feedforward:
                raise ValueError(
                    f"episode for world {w}: its track has no feedforward (ReferenceTrack.kinematic), which residual "
                    "actions need: build the source with feedforward=True"
                )
            self._start_frame[w] = self._refs.set(w, ep, self._window)
            self._tick[w] = 0
            self._active[w] = -1 if ep.active_object is None else int(ep.active_object)
            self._half_extents[w] = ep.half_extents[ep.active_object] if ep.active_object is not None else 0.0
            self._domain[w] = ep.domain_id
            self._adapter.to_vectors(ep.robot, qpos[k], qvel[k])
            for i in range(L.num_objects):
                qpos[k, L.object_qpos[i] : L.object_qpos[i] + 7] = ep.object_poses[i]
        self.backend.reset(worlds, qpos, qvel)
        self._episode_length[worlds] = 0
        self._last_action[worlds] = 0.0
        # What the PD targets were "before" the first tick: the zero action's (Drake's executor starts at the nominal pose).
        held = np.zeros((len(worlds), L.nu))
        held[:, L.actuator_of_joint] = self._targets(np.zeros((len(worlds), g1.NUM_JOINTS)), worlds)
        self._previous_ctrl[worlds] = held

    def _targets(self, actions: FloatArray, worlds: IntArray | None = None) -> FloatArray:
        """(W, 29) PD targets, canonical order, of ``actions`` (W, 29) in worlds ``worlds`` (all by default) at their ticks."""
        rows = np.arange(self.num_envs) if worlds is None else worlds
        if uses_reference(self.cfg.action_mode):
            k = self._tick[rows]
            feedforward = self._refs.feedforward[rows, k]
            if self.cfg.action_mode == "balanced" and worlds is None:
                # The balance prior, from the state the policy observed at this tick (as the Drake executor's update
                # reads it). The targets held before an episode's first tick carry none (Drake's start at the nominal pose).
                feedforward = feedforward + state_balance_torques(
                    self._state,
                    self._refs.pelvis[rows, k],
                    self._refs.joints[rows, k],
                    self._refs.frames[rows, k, _FOOT_CONTACT_COLUMNS],
                    self._feet,
                    self._refs.frames[rows, k][:, _FOOT_POSITION_COLUMNS].reshape(-1, 2, 3),
                )
            return joint_targets(
                actions, self.cfg.action_mode, reference_positions=self._refs.joints[rows, k], feedforward=feedforward
            )
        return joint_targets(actions, "absolute") + self._default_offset[rows]

    # -- measurements --------------------------------------------------------------------------

    def _measure(self, worlds: IntArray | None = None) -> dict[str, Any]:
        """The state of ``worlds`` (all by default) as the cores read it."""
        qpos, qvel = self.backend.qpos(), self.backend.qvel()
        if worlds is not None:
            qpos, qvel = qpos[worlds], qvel[worlds]
        state = self._adapter.from_vectors(np.asarray(qpos), np.asarray(qvel))
        p, R = self.backend.body_poses(worlds)
        bodies = BodyPoses(p[:, 1:], R[:, 1:])
        n = len(qpos)
        active = self._active if worlds is None else self._active[worlds]
        present = (active >= 0).astype(np.float64)
        L = self.backend.layout
        object_pose = np.zeros((n, 7))
        object_pose[:, 3] = 1.0
        if L.num_objects:
            cols = L.object_pose_columns()[np.maximum(active, 0)]  # (n, 7)
            picked = np.take_along_axis(np.asarray(qpos), cols, axis=1)
            object_pose = np.where(present[:, None] > 0, picked, object_pose)
        return {"state": state, "bodies": bodies, "object_pose": object_pose, "present": present}

    def _observe(self, m: dict[str, Any], worlds_reset: IntArray) -> dict[str, torch.Tensor]:
        """Observations of every world from the measurement ``m``; the history restarts in ``worlds_reset``."""
        state, bodies = m["state"], m["bodies"]
        self._state = state  # what the next step's balance prior reads
        self._feet = bodies.positions[:, 3:5].copy()
        obj = ObjectPose(m["object_pose"][:, :3], m["object_pose"][:, 3:], self._half_extents, m["present"])
        with self._timed("observation"):
            observed = state
            if self.randomization is not None:
                # The encoder's reading, relative to the (offset) default pose the observation subtracts.
                observed = replace(state, joint_positions=state.joint_positions + self._encoder_bias - self._default_offset)
            frame = frame_observation(observed, bodies, obj, self._last_action)
            self._history = push_history(self._history, frame)
            if len(worlds_reset):
                self._history[worlds_reset] = frame[worlds_reset, None, :]
        with self._timed("flow"):
            p_WT, R_WT = bodies.torso
            flow = sample_flow_vector(self._refs.targets(), self._tick, p_WT, R_WT)
        with self._timed("observation"):
            policy = policy_observation(flow, self._history)
            if uses_reference(self.cfg.action_mode):  # the reference's joints at the flow offsets follow
                policy = np.concatenate([policy, residual_extras(self._refs.joints, self._tick, self._refs.length)], axis=-1)
            critic = np.concatenate([policy, critic_extras(state, bodies, flow)], axis=-1)
            self._arrays = {"policy": policy, "critic": critic}
        with self._timed("to_torch"):
            self._observations = {"policy": self._to_torch(policy), "critic": self._to_torch(critic)}
        return self._observations

    def _to_torch(self, a: FloatArray) -> torch.Tensor:
        t = torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))
        return t if self.device.type == "cpu" else t.to(self.device)

    def _amp_frames(self, m: dict[str, Any], contacts: FloatArray) -> FloatArray:
        return amp_frame(m["state"], m["bodies"], m["object_pose"][:, :3], m["present"], contacts, self._domain)

    # -- the VecEnv interface ------------------------------------------------------------------

    def reset(self) -> dict[str, torch.Tensor]:
        """Start a new episode in every world; the observations (see the class docstring)."""
        worlds = np.arange(self.num_envs, dtype=np.intp)
        self._start_episodes(worlds)
        m = self._measure()
        self._body_positions = m["bodies"].positions.copy()
        contacts = self._refs.frames[worlds, self._tick, _CONTACT_COLUMNS]
        self._amp_history[:] = self._amp_frames(m, contacts)[:, None, :]
        return self._observe(m, worlds)

    def get_observations(self) -> dict[str, torch.Tensor]:
        """The observations of the last `reset` or `step`."""
        if not self._observations:
            return self.reset()
        return self._observations

    def _actions(self, actions: torch.Tensor) -> FloatArray:
        if tuple(actions.shape) != (self.num_envs, self.num_actions):
            raise ValueError(f"actions: expected shape ({self.num_envs}, {self.num_actions}), got {tuple(actions.shape)}")
        a = actions.detach().to("cpu", torch.float64).numpy()
        if self.cfg.action_clip is not None:
            a = np.clip(a, -self.cfg.action_clip, self.cfg.action_clip)
        return a

    def _wrench(self, ticks: NDArray[np.int64]) -> Callable[[int, FloatArray, FloatArray], FloatArray]:
        """The per-physics-step assist wrench (the targets of frame ``ticks``, moved on by the elapsed time)."""
        rows = np.arange(self.num_envs)
        targets = self._refs.pelvis[rows, ticks]
        gains = self.cfg.assist_gains

        def wrench(substep: int, qpos: FloatArray, qvel: FloatArray) -> FloatArray:
            state = self._adapter.from_vectors(qpos, qvel)
            p_T, R_T = torso_pose(state)
            w = pelvis_wrench_batch(
                targets,
                substep * PHYSICS_TIME_STEP_S,
                state.base_position,
                state.base_quaternion,
                state.base_linear_velocity,
                state.base_angular_velocity,
                p_T,
                gains,
            )
            return assist_xfrc(w, self.assist_scale, quat_to_rotation(state.base_quaternion), R_T, self._com_offsets)

        return wrench

    def _reward(self, step: StepData) -> tuple[FloatArray, dict[str, float]]:
        """The reward function's (N,) total and, when it gives them, the means of its weighted terms."""
        out = self.reward_fn(step)
        log: dict[str, float] = {}
        total: Any
        if isinstance(out, np.ndarray | torch.Tensor | list | tuple | float | int):
            total = out
        else:
            total = out.total
            for name, value in out.weighted.items():
                log[f"reward/{name}"] = float(np.mean(_numpy(value)))
        reward = np.asarray(_numpy(total), dtype=np.float64)
        n = self.num_envs
        if reward.shape != (n,):
            raise ValueError(f"reward function: expected shape ({n},), got {reward.shape}")
        if log:
            log["reward/total"] = float(reward.mean())
        return reward, log

    def step(self, actions: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, dict[str, Any]]:
        """One policy step of every world (see the class docstring for the shapes)."""
        if not self._observations:
            self.reset()
        n = self.num_envs
        rows = np.arange(n)
        L = self.backend.layout
        with self._timed("actions"):
            a = self._actions(actions)
            k = self._tick
            targets = self._targets(a)
            self._ctrl[:, L.actuator_of_joint] = targets
        with self._timed("physics"):
            assist_on = self.cfg.assist and bool(np.any(self.assist_scale > 0))
            first = self._previous_ctrl if self.cfg.action_latency_steps == 1 else None
            self.backend.step(self._ctrl, SUBSTEPS, self._wrench(k.copy()) if assist_on else None, first_ctrl=first)
            self._previous_ctrl[:] = self._ctrl
        self._tick = np.minimum(self._tick + 1, self._refs.length - 1)
        self._episode_length += 1
        if self.randomization is not None:
            with self._timed("randomization"):
                self.randomization.on_step(self.backend, self._episode_length, self.rng)
        with self._timed("measure"):
            m = self._measure()
            contacts = self.backend.contacts()
            forces = self.backend.actuator_force()
        with self._timed("terminations"):
            k = self._tick
            state = m["state"]
            object_reference = self._refs.objects[rows, k]
            ends = compute_terminations(
                self.cfg.termination, state.base_position, state.base_quaternion, m["object_pose"][:, :3], object_reference[:, :3]
            )
            fall = np.asarray(ends.fall, dtype=bool)
            lost = (m["present"] > 0) & np.asarray(ends.object_far, dtype=bool)
            terminated = fall | lost
            time_out = ((self._tick >= self._refs.length - 1) | (self._episode_length >= self.max_episode_length)) & ~terminated
            done = terminated | time_out
        with self._timed("reward"):
            step = StepData(
                state=state,
                bodies=m["bodies"],
                previous_body_positions=self._body_positions,
                reference_frame=self._refs.frames[rows, k],
                reference_body_quaternions=self._refs.quaternions[rows, k],
                reference_joint_positions=self._refs.joints[rows, k],
                reference_pelvis=self._refs.pelvis[rows, k],
                object_pose=m["object_pose"],
                object_reference=object_reference,
                object_present=m["present"],
                contacts=contacts,
                actuator_force=forces,
                action=a,
                last_action=self._last_action.copy(),
                joint_targets=targets,
                joint_limits=(self._lower, self._upper),
                dt=CONTROL_PERIOD_S,
            )
            reward, reward_log = self._reward(step)
        with self._timed("amp"):
            self._amp_history = push_history(self._amp_history, self._amp_frames(m, contacts))
            amp_obs = self._amp_history.reshape(n, -1).copy()
        self._last_action = a
        reset = np.flatnonzero(done).astype(np.intp)
        with self._timed("reset"):
            if len(reset):
                self._start_episodes(reset)
                sub = self._measure(reset)
                for key in ("object_pose", "present"):
                    m[key][reset] = sub[key]
                m["state"] = _merge_state(state, sub["state"], reset)
                positions, rotations = m["bodies"].positions.copy(), m["bodies"].rotations.copy()
                positions[reset], rotations[reset] = sub["bodies"].positions, sub["bodies"].rotations
                m["bodies"] = BodyPoses(positions, rotations)
                start_contacts = self._refs.frames[reset, self._tick[reset], _CONTACT_COLUMNS]
                frames = amp_frame(
                    sub["state"], sub["bodies"], sub["object_pose"][:, :3], sub["present"], start_contacts, self._domain[reset]
                )
                self._amp_history[reset] = frames[:, None, :]
        self._body_positions = m["bodies"].positions.copy()
        observations = self._observe(m, reset)
        with self._timed("to_torch"):
            extras: dict[str, Any] = {
                "time_outs": torch.from_numpy(time_out.copy()).to(self.device),
                "terminations": torch.from_numpy(terminated.copy()).to(self.device),
                "amp_obs": self._to_torch(amp_obs),
                "log": {
                    "fall_rate": float(fall.mean()),
                    "object_lost_rate": float(lost.mean()),
                    "time_out_rate": float(time_out.mean()),
                    "assist_scale": float(self.assist_scale.mean()),
                    "push_scale": self.push_scale,
                    **reward_log,
                },
            }
            rewards = self._to_torch(reward)
            dones = torch.from_numpy(done.copy()).to(self.device)
        return observations, rewards, dones, extras


def _numpy(value: Any) -> FloatArray:
    """A numpy view of a numpy array, a torch tensor (moved to the host) or a number."""
    if isinstance(value, torch.Tensor):
        return value.detach().to("cpu", torch.float64).numpy()
    return np.asarray(value, dtype=np.float64)


def _merge_state(state: RobotState, sub: RobotState, rows: IntArray) -> RobotState:
    """``state`` with rows ``rows`` replaced by ``sub``'s."""
    fields = {}
    for name in (
        "base_position",
        "base_quaternion",
        "base_linear_velocity",
        "base_angular_velocity",
        "joint_positions",
        "joint_velocities",
    ):
        a = getattr(state, name).copy()
        a[rows] = getattr(sub, name)
        fields[name] = a
    return RobotState(**fields)
