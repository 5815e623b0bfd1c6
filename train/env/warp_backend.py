"""`WarpBackend`: N MuJoCo worlds on a Warp device with ``mujoco_warp``, every physics step on the device.

Optional: it needs ``mujoco-warp`` (and ``warp-lang``), ``pip install oc-drake[gpu]``; nothing
else in the project imports this module. Warp runs on CUDA when a driver is there, else on
the CPU device (slow, compiled with LLVM on first use: fine for small parity tests).

The state lives in ``mujoco_warp`` 's ``Data`` (float32), shared with torch without a copy
(``wp.to_torch``): `tensors` gives those views. A step writes the controls into the shared
``ctrl`` tensor (one host-to-device copy when the caller's controls are numpy; none when they
are a torch tensor on the device), then runs the physics steps and ``mujoco_warp.kinematics``
(the body poses of the state reached) on the device; on CUDA as one captured graph per
substep count. The readings (`qpos`, `body_poses`, ...) are numpy copies for the numpy cores;
`tensors` is the copy-free path for device-side consumers.

Per-world parameters: ``mujoco_warp`` shares model fields across worlds unless a field is
batched when the model is put on the device. The backend batches every field that differs
between the worlds' compiled models (scenes of one structure with other sizes, masses,
poses) and the fields named in ``batched_fields`` (the ones domain randomization will set,
e.g. ``geom_friction``, ``body_mass``, ``body_ipos``, ``actuator_gainprm``); `set_model_field`
writes those, per world, on the device. Derived fields are not recomputed (as on the CPU).

Differences from `CpuBackend` a parity test bounds: float32 arithmetic, and the constraint
solver's warm start carried from step to step (``rollout`` starts each call cold).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from train.env.backend import (
    FloatArray,
    IntArray,
    PhysicsBackend,
    WorldLayout,
    WrenchFn,
    _check_rows,
    _worlds,
    check_structure,
    initial_vectors,
    prepare_scenes,
)

try:
    import mujoco_warp as mjw
    import warp as wp
except ImportError as error:  # pragma: no cover - depends on the optional extra
    raise ImportError("train.env.warp_backend needs mujoco-warp and warp-lang: pip install 'oc-drake[gpu]'") from error

RANDOMIZED_FIELDS: tuple[str, ...] = (
    "geom_friction",
    "geom_solref",
    "body_mass",
    "body_ipos",
    "body_inertia",
    "actuator_gainprm",
    "actuator_biasprm",
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "actuator_acc0",
)
"""What the paper's domain randomization writes (`train.env.domain.WRITTEN_FIELDS`; ``geom_priority``,
one value for every world, goes to the shared field)."""
SCENE_FIELDS: tuple[str, ...] = (
    "geom_size",
    "geom_rbound",
    "geom_aabb",
    "geom_pos",
    "geom_quat",
    "body_pos",
    "body_quat",
    "body_iquat",
)
"""What else scenes of one structure differ in (object sizes, prop poses): `PhysicsBackend.set_world_scenes` writes them."""
DEFAULT_BATCHED_FIELDS: tuple[str, ...] = RANDOMIZED_FIELDS + SCENE_FIELDS
"""Fields batched per world by default: the randomization's and the scene swaps'."""

_NOT_STEPPED: frozenset[str] = frozenset({"qpos0", "qpos_spring"})
"""Fields a scene swap may leave shared: the reference pose (the free joints carry no spring)."""
_VISUAL_PREFIXES: tuple[str, ...] = ("geom_rgba", "geom_matid", "mat_", "light_", "cam_")
"""Fields only rendering reads."""


def _batchable_fields() -> dict[str, Any]:
    """``mujoco_warp.Model`` array fields that may carry a per-world leading axis, by name."""
    out = {}
    for f in dataclasses.fields(mjw.Model):
        shape = getattr(f.type, "shape", ())
        if shape and shape[0] == "*":
            out[f.name] = f.type
    return out


def cuda_available() -> bool:
    """Whether Warp sees a CUDA device."""
    return bool(wp.get_cuda_device_count() > 0)


class WarpBackend(PhysicsBackend):
    """N worlds in ``mujoco_warp`` (see the module docstring).

    Args:
        scenes: one `MujocoScene` per world, of one structure.
        device: a Warp device (``"cuda:0"``, ``"cpu"``); default Warp's preferred one.
        batched_fields: model fields to hold per world (besides those that differ between scenes).
        nconmax: contacts allocated per world.
        njmax: constraint rows allocated per world.
        graph: capture each substep count's steps as a CUDA graph (ignored on the CPU).
    """

    def __init__(
        self,
        scenes: Sequence[Any],
        *,
        device: str | None = None,
        batched_fields: Sequence[str] = DEFAULT_BATCHED_FIELDS,
        nconmax: int = 64,
        njmax: int = 256,
        graph: bool = True,
    ) -> None:
        prepared = prepare_scenes(scenes)
        self.template = prepared[0]
        self.layout = L = WorldLayout.of(self.template)
        self.num_worlds = n = len(prepared)
        self._scenes = list(prepared)
        self._shared_values: dict[str, np.ndarray] = {}
        self.wp_device = wp.get_device(device) if device is not None else wp.get_preferred_device()
        self.device = wp.device_to_torch(self.wp_device)
        mjm = self.template.model
        batchable = _batchable_fields()
        distinct = list({id(s.model): s.model for s in prepared}.values())
        fields = {f for f in batched_fields}
        for name in batchable:
            value = getattr(mjm, name, None)
            if isinstance(value, np.ndarray) and any(not np.array_equal(getattr(m, name), value) for m in distinct[1:]):
                fields.add(name)
        unknown = sorted(f for f in fields if f not in batchable)
        if unknown:
            raise KeyError(f"batched_fields: {', '.join(unknown)} cannot be held per world by mujoco_warp")
        self._batched = sorted(fields)
        with wp.ScopedDevice(self.wp_device):
            self.model = mjw.put_model(mjm, batch_sizes={f: n for f in self._batched})
            self.data = mjw.put_data(mjm, self.template.make_data(), nworld=n, nconmax=nconmax, njmax=njmax)
        for name in self._batched:
            values = np.stack([getattr(s.model, name) for s in prepared])
            self._field_tensor(name)[:] = torch.as_tensor(values.reshape(self._field_tensor(name).shape), dtype=torch.float32)
        self._t = {
            name: wp.to_torch(getattr(self.data, name))
            for name in ("qpos", "qvel", "ctrl", "xfrc_applied", "sensordata", "xpos", "xmat", "qacc_warmstart", "time", "act")
        }
        vectors = {id(s): initial_vectors(s) for s in prepared}
        qpos = np.stack([vectors[id(s)][0] for s in prepared])
        qvel = np.stack([vectors[id(s)][1] for s in prepared])
        self._graphs: dict[int, Any] = {}
        self._use_graph = bool(graph) and self.wp_device.is_cuda
        self._tracked = torch.as_tensor(L.tracked_body_ids, device=self.device)
        self.reset(np.arange(n), qpos, qvel)

    # -- device helpers -------------------------------------------------------------------------

    def _field_tensor(self, name: str) -> torch.Tensor:
        return wp.to_torch(getattr(self.model, name))

    def _launch(self, substeps: int) -> None:
        def run() -> None:
            for _ in range(substeps):
                mjw.step(self.model, self.data)
            mjw.kinematics(self.model, self.data)

        if not self._use_graph:
            with wp.ScopedDevice(self.wp_device):
                run()
            return
        if substeps not in self._graphs:
            # One uncaptured run compiles the kernels (a capture cannot); the state it moved is put back.
            kept = {
                k: self._t[k].clone() for k in ("qpos", "qvel", "qacc_warmstart", "time", "act", "sensordata", "xpos", "xmat")
            }
            with wp.ScopedDevice(self.wp_device):
                run()
                wp.synchronize_device(self.wp_device)
                for k, v in kept.items():
                    self._t[k].copy_(v)
                with wp.ScopedCapture() as capture:
                    run()
            self._graphs[substeps] = capture.graph
        wp.capture_launch(self._graphs[substeps])

    def tensors(self) -> dict[str, torch.Tensor]:
        """The device tensors shared with ``mujoco_warp`` 's Data (float32, no copy): qpos, qvel, ctrl, sensordata, xpos, xmat, ..."""
        return dict(self._t)

    def synchronize(self) -> None:
        """Wait for the device's queued work (for timing)."""
        wp.synchronize_device(self.wp_device)

    # -- stepping ------------------------------------------------------------------------------

    def _set_ctrl(self, name: str, ctrl: FloatArray | torch.Tensor) -> None:
        n, L = self.num_worlds, self.layout
        if isinstance(ctrl, torch.Tensor):
            if tuple(ctrl.shape) != (n, L.nu):
                raise ValueError(f"{name}: expected shape ({n}, {L.nu}), got {tuple(ctrl.shape)}")
            self._t["ctrl"].copy_(ctrl)
        else:
            self._t["ctrl"].copy_(torch.as_tensor(_check_rows(name, ctrl, n, L.nu), dtype=torch.float32))

    def step(
        self,
        ctrl: FloatArray | torch.Tensor,
        substeps: int,
        wrench: WrenchFn | None = None,
        *,
        first_ctrl: FloatArray | torch.Tensor | None = None,
    ) -> None:
        """See `PhysicsBackend.step`. ``ctrl`` may be a torch tensor on the device (no copy from the host).

        With a ``wrench``, each physics step is one launch and the wrench function gets host copies
        of qpos and qvel (the assist's wrench is numpy): a device-to-host copy per physics step.
        With ``first_ctrl``, the first physics step is a launch of its own (then the other ``substeps - 1``).
        """
        L = self.layout
        if substeps < 1:
            raise ValueError(f"substeps: expected at least 1, got {substeps}")
        if wrench is None:
            self._t["xfrc_applied"].zero_()
            if first_ctrl is not None:
                self._set_ctrl("first_ctrl", first_ctrl)
                self._launch(1)
                if substeps == 1:
                    return
                substeps -= 1
            self._set_ctrl("ctrl", ctrl)
            self._launch(substeps)
            return
        ids = torch.as_tensor(L.wrench_body_ids, device=self.device)
        for s in range(substeps):
            self._set_ctrl(
                "first_ctrl" if s == 0 and first_ctrl is not None else "ctrl",
                first_ctrl if s == 0 and first_ctrl is not None else ctrl,
            )
            w = np.asarray(wrench(s, self.qpos(), self.qvel()), dtype=np.float64)
            self._t["xfrc_applied"][:, ids] = torch.as_tensor(w, dtype=torch.float32, device=self.device)
            with wp.ScopedDevice(self.wp_device):
                mjw.step(self.model, self.data)
        with wp.ScopedDevice(self.wp_device):
            mjw.kinematics(self.model, self.data)

    # -- readings ------------------------------------------------------------------------------

    def _host(self, t: torch.Tensor) -> FloatArray:
        return t.detach().to("cpu", torch.float64).numpy()

    def qpos(self) -> FloatArray:
        """See `PhysicsBackend.qpos` (a float64 host copy)."""
        return self._host(self._t["qpos"])

    def qvel(self) -> FloatArray:
        """See `PhysicsBackend.qvel` (a float64 host copy)."""
        return self._host(self._t["qvel"])

    def contacts(self) -> FloatArray:
        """See `PhysicsBackend.contacts`."""
        adr = torch.as_tensor(self.layout.contact_sensor, device=self.device)
        return self._host((self._t["sensordata"][:, adr] > 0.5).to(torch.float32))

    def actuator_force(self) -> FloatArray:
        """See `PhysicsBackend.actuator_force`."""
        adr = torch.as_tensor(self.layout.force_sensor, device=self.device)
        return self._host(self._t["sensordata"][:, adr])

    def body_poses(self, worlds: IntArray | None = None) -> tuple[FloatArray, FloatArray]:
        """See `PhysicsBackend.body_poses` (``mujoco_warp.kinematics`` of the state now)."""
        w = torch.as_tensor(_worlds(worlds, self.num_worlds), device=self.device)
        p = self._t["xpos"][w][:, self._tracked]
        R = self._t["xmat"][w][:, self._tracked]
        return self._host(p), self._host(R)

    # -- resets and parameters -----------------------------------------------------------------

    def reset(self, worlds: IntArray, qpos: FloatArray, qvel: FloatArray) -> None:
        """See `PhysicsBackend.reset`."""
        w_np = _worlds(worlds, self.num_worlds)
        L = self.layout
        qpos = _check_rows("qpos", qpos, len(w_np), L.nq)
        qvel = _check_rows("qvel", qvel, len(w_np), L.nv)
        w = torch.as_tensor(w_np, device=self.device)
        self._t["qpos"][w] = torch.as_tensor(qpos, dtype=torch.float32, device=self.device)
        self._t["qvel"][w] = torch.as_tensor(qvel, dtype=torch.float32, device=self.device)
        for name in ("qacc_warmstart", "sensordata", "xfrc_applied", "time", "act"):
            self._t[name][w] = 0.0
        with wp.ScopedDevice(self.wp_device):
            mjw.kinematics(self.model, self.data)

    def set_qvel(self, worlds: IntArray, qvel: FloatArray) -> None:
        """See `PhysicsBackend.set_qvel`."""
        w_np = _worlds(worlds, self.num_worlds)
        w = torch.as_tensor(w_np, device=self.device)
        self._t["qvel"][w] = torch.as_tensor(
            _check_rows("qvel", qvel, len(w_np), self.layout.nv), dtype=torch.float32, device=self.device
        )

    def world_scene(self, world: int) -> Any:
        """See `PhysicsBackend.world_scene`."""
        return self._scenes[int(_worlds(np.array([world]), self.num_worlds)[0])]

    def set_world_scenes(self, worlds: IntArray, scenes: Sequence[Any]) -> None:
        """See `PhysicsBackend.set_world_scenes`: every batched field is written; a field that differs and is not batched raises `KeyError`."""
        w = _worlds(worlds, self.num_worlds)
        if len(scenes) != len(w):
            raise ValueError(f"scenes: expected {len(w)} (one per world), got {len(scenes)}")
        prepared = check_structure(self.template, scenes)
        mjm = self.template.model
        writes = []
        for name in _batchable_fields():
            value = getattr(mjm, name, None)
            if not isinstance(value, np.ndarray) or name in _NOT_STEPPED or name.startswith(_VISUAL_PREFIXES):
                continue
            new = np.stack([getattr(s.model, name) for s in prepared])
            if name in self._batched:
                writes.append((name, new))
            elif any(not np.array_equal(row, value) for row in new):
                raise KeyError(
                    f"set_world_scenes: {name!r} differs from the first world's and is not held per world; "
                    "name it in WarpBackend(batched_fields=...)"
                )
        for name, new in writes:
            self.set_model_field(name, new, w)
        for i, scene in zip(w.tolist(), prepared, strict=True):
            self._scenes[i] = scene

    def set_model_field(self, name: str, values: FloatArray, worlds: IntArray | None = None) -> None:
        """See `PhysicsBackend.set_model_field`.

        ``name`` must be batched (``batched_fields`` at construction), except for a field set to one
        value in every world at once (e.g. ``geom_priority``), which is written to the shared field.
        """
        w_np = _worlds(worlds, self.num_worlds)
        template = getattr(self.template.model, name, None)
        if not isinstance(template, np.ndarray):
            raise KeyError(f"set_model_field: {name!r} is not an array field of MjModel")
        v = np.asarray(values)
        if v.shape != (len(w_np),) + template.shape:
            raise ValueError(f"set_model_field({name!r}): expected shape {(len(w_np),) + template.shape}, got {v.shape}")
        if name not in self._batched:
            shared = len(np.unique(w_np)) == self.num_worlds and all(np.array_equal(row, v[0]) for row in v)
            current = self.model_field(name)
            if not shared and not all(np.array_equal(v[k], current[i]) for k, i in enumerate(w_np.tolist())):
                raise KeyError(f"set_model_field: {name!r} is not held per world; name it in WarpBackend(batched_fields=...)")
            if shared:
                field = getattr(self.model, name)
                field.assign(wp.array(v[0].reshape(field.shape), dtype=field.dtype, device=self.wp_device))
                self._shared_values[name] = v[0].copy()
            return
        t = self._field_tensor(name)
        t[torch.as_tensor(w_np, device=self.device)] = torch.as_tensor(
            v.reshape((len(w_np),) + tuple(t.shape[1:])), dtype=t.dtype, device=self.device
        )

    def model_field(self, name: str) -> FloatArray:
        """See `PhysicsBackend.model_field`."""
        template = getattr(self.template.model, name, None)
        if not isinstance(template, np.ndarray):
            raise KeyError(f"model_field: {name!r} is not an array field of MjModel")
        if name not in self._batched:
            return np.repeat(self._shared_values.get(name, template)[None], self.num_worlds, axis=0)
        return self._host(self._field_tensor(name)).reshape((self.num_worlds,) + template.shape)
