"""`PaperRandomization`: the paper's domain randomization (`train.randomization`) as the env's hooks.

At each reset of a world (`on_reset`), after its episode's scene is installed: one draw of
`train.randomization.sample` for that world (its objects' friction classes from the episode,
`Episode.object_kinds`), written into that world's model from its scene's defaults
(`train.randomization.apply_to_mujoco`: the torso's centre of mass, the PD gains, the robot's
and the objects' frictions and restitutions with the contact priorities, the objects' masses
and inertias, then ``mj_setConst``), and a new push schedule (the first push 1 to 3 s into the
episode). After each policy step (`on_step`): the worlds whose push is due get the drawn
velocity added to the pelvis (`train.randomization.push_step`, on each episode's clock). The
encoder bias and the default joint offset of every world (`joint_offsets`) the env applies
itself: to the observed joint positions, and to the pose the observation and the absolute
actions are relative to.

On `train.env.backend.CpuBackend` each world's own ``MjModel`` is written in place. On another
backend the fields are written with `PhysicsBackend.set_model_field` (those that changed): the
backend must hold them per world (`train.env.warp_backend.WarpBackend` 's ``batched_fields``).
"""

from __future__ import annotations

import copy
import weakref
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from oc_drake.models import g1
from oc_drake.models.mujoco_builder import MujocoScene
from oc_drake.timing import CONTROL_PERIOD_S
from train.env.backend import CpuBackend, PhysicsBackend
from train.env.episodes import Episode
from train.randomization import (
    PushSchedule,
    RandomizationConfig,
    RandomizationSample,
    RandomizationTargets,
    apply_to_mujoco,
    push_step,
    restart_pushes,
    sample,
    start_push_schedule,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

WRITTEN_FIELDS: tuple[str, ...] = (
    "body_ipos",
    "actuator_gainprm",
    "actuator_biasprm",
    "geom_friction",
    "geom_solref",
    "geom_priority",
    "body_mass",
    "body_inertia",
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "actuator_acc0",
)
"""The ``MjModel`` fields a draw changes (`apply_to_mujoco` 's, then the ones ``mj_setConst`` derives from masses)."""


class PaperRandomization:
    """The paper's domain randomization table as `train.env.env.DomainRandomization` hooks (see the module docstring).

    Args:
        num_worlds: N, the env's worlds.
        config: the ranges (default: the paper's).
        through_fields: write through `PhysicsBackend.set_model_field` even on a `CpuBackend`
            (the path of the other backends; a test compares the two).

    Attributes:
        samples: each world's last draw (``None`` before its first reset), a one-world `RandomizationSample`.
        pushes: pushes applied so far, over every world.
        push_scale: every push's drawn velocity is multiplied by this, in [0, 1] (1: the paper's pushes;
            the push curriculum, `train.env.env.EnvConfig.push_curriculum`, sets it). The schedule and
            the draws do not depend on it.
    """

    def __init__(self, num_worlds: int, config: RandomizationConfig | None = None, *, through_fields: bool = False) -> None:
        if num_worlds < 1:
            raise ValueError(f"num_worlds: expected at least 1, got {num_worlds}")
        self.num_worlds = num_worlds
        self.config = config or RandomizationConfig()
        self.through_fields = through_fields
        self.samples: list[RandomizationSample | None] = [None] * num_worlds
        self.pushes = 0
        self.push_scale = 1.0
        self._encoder = np.zeros((num_worlds, g1.NUM_JOINTS))
        self._offset = np.zeros((num_worlds, g1.NUM_JOINTS))
        self._schedule: PushSchedule | None = None
        self._targets: dict[int, tuple[weakref.ref[MujocoScene], RandomizationTargets]] = {}
        self._scratch: dict[int, tuple[mujoco.MjModel, mujoco.MjData]] = {}

    def targets(self, scene: MujocoScene) -> RandomizationTargets:
        """Where a draw writes in ``scene`` 's model, and its defaults (read once per scene, from the scene as built).

        Kept while the scene lives (a weak reference: a source's scene cache decides how many live).
        """
        hit = self._targets.get(id(scene))
        if hit is None or hit[0]() is not scene:
            for key in [k for k, (ref, _) in self._targets.items() if ref() is None]:
                del self._targets[key]
            hit = (
                weakref.ref(scene),
                RandomizationTargets.from_model(scene.model, [o.name for o in scene.scene.movable_objects]),
            )
            self._targets[id(scene)] = hit
        return hit[1]

    def _data(self, model: mujoco.MjModel) -> mujoco.MjData:
        """A scratch ``MjData`` for ``mj_setConst`` (one per structure is enough; kept per template model)."""
        hit = self._scratch.get(id(model))
        if hit is None or hit[0] is not model:
            hit = (model, mujoco.MjData(model))
            self._scratch[id(model)] = hit
        return hit[1]

    def joint_offsets(self) -> tuple[FloatArray, FloatArray]:
        """See `DomainRandomization.joint_offsets`: (N, 29) encoder bias and (N, 29) default joint offset, rad."""
        return self._encoder, self._offset

    def on_reset(self, backend: PhysicsBackend, worlds: IntArray, rng: np.random.Generator, episodes: Sequence[Episode]) -> None:
        """Draw and write the reset worlds' parameters; restart their pushes (see the module docstring)."""
        worlds = np.asarray(worlds, dtype=np.intp)
        if len(episodes) != len(worlds):
            raise ValueError(f"episodes: expected {len(worlds)} (one per world), got {len(episodes)}")
        direct = isinstance(backend, CpuBackend) and not self.through_fields
        written: dict[str, list[Any]] = {name: [] for name in WRITTEN_FIELDS}
        for w, episode in zip(worlds.tolist(), episodes, strict=True):
            scene = backend.world_scene(w)
            targets = self.targets(scene)
            kinds = episode.object_kinds or ("default",) * len(targets.object_names)
            if len(kinds) != len(targets.object_names):
                raise ValueError(
                    f"episode for world {w}: object_kinds has {len(kinds)} entries, the scene has "
                    f"{len(targets.object_names)} movable objects ({', '.join(targets.object_names) or 'none'})"
                )
            draw = sample(self.config, rng, 1, n_robot_geoms=targets.n_robot_geoms, object_kinds=kinds)
            model = backend.world_model(w) if direct and isinstance(backend, CpuBackend) else copy.copy(scene.model)
            apply_to_mujoco(model, draw, 0, targets, recompute_constants=False)
            mujoco.mj_setConst(model, self._data(backend.template.model))
            if not direct:
                for name in WRITTEN_FIELDS:
                    written[name].append(np.array(getattr(model, name)))
            self.samples[w] = draw
            self._encoder[w] = draw.encoder_bias[0]
            self._offset[w] = draw.default_joint_offset[0]
        if not direct:
            for name, rows in written.items():
                values = np.stack(rows)
                current = backend.model_field(name)[worlds]
                if not np.array_equal(values, current):
                    backend.set_model_field(name, values, worlds)
        mask = np.zeros(self.num_worlds, dtype=bool)
        mask[worlds] = True
        if self._schedule is None:
            self._schedule = start_push_schedule(self.config, rng, self.num_worlds)
        else:
            self._schedule = restart_pushes(self.config, self._schedule, mask, rng, 0.0)

    def on_step(self, backend: PhysicsBackend, episode_ticks: NDArray[np.int64], rng: np.random.Generator) -> None:
        """Push the worlds whose push is due at their episode time ``episode_ticks * 0.02 s``."""
        if self._schedule is None:
            raise RuntimeError("PaperRandomization.on_step: no reset yet (on_reset starts the push schedule)")
        step = push_step(self.config, self._schedule, np.asarray(episode_ticks, dtype=np.float64) * CONTROL_PERIOD_S, rng)
        self._schedule = step.schedule
        pushed = np.flatnonzero(step.pushed).astype(np.intp)
        if len(pushed) == 0:
            return
        address = self.targets(backend.template).base_qvel_address
        qvel = np.array(backend.qvel()[pushed])
        qvel[:, address : address + 3] += self.push_scale * step.velocity[pushed]
        backend.set_qvel(pushed, qvel)
        self.pushes += len(pushed)
