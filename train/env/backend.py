"""Batched physics for the training env: N MuJoCo worlds of one structure, stepped together.

One interface (`PhysicsBackend`), two implementations:

- `CpuBackend`: MuJoCo on the CPU through ``mujoco.rollout`` (a persistent thread pool, the
  state, control and sensor arrays preallocated, no Python loop over worlds). Measured faster
  than Python threads over one ``MjData`` per world with ``mj_step`` (docs/performance.md).
- `WarpBackend` (``train.env.warp_backend``): ``mujoco_warp`` on a Warp device (CUDA, or the CPU
  where there is none), every substep on the device, its arrays shared with torch.

Both are built from `MujocoScene` s of one structure (`structure_key`: the same bodies, joints,
geoms, actuators and sensors; sizes, masses, frictions, gains and poses may differ). Scenes of
another structure (another object count or kind, a table or none) go to another backend: a
trainer keeps one backend, and one env, per structure group (`group_by_structure`).

What a backend gives after each `step` (``N`` worlds):

- ``qpos`` (N, nq) and ``qvel`` (N, nv): MuJoCo's layout (the pelvis free joint: position,
  quaternion; linear velocity in the world, angular velocity in the pelvis frame; then the
  hinges; then each movable object's free joint). `WorldLayout` has the addresses.
- `body_poses`: world poses of `TRACKED_BODIES` (pelvis, then `g1.TRACKED_BODIES`) at the
  state now; `object_poses`: (N, M, 7) of the movable objects (their free joints' qpos).
- ``contacts`` (N, 4): 1.0 where the left hand, right hand, left foot, right foot touched
  anything (floor, objects, props) during the last physics step, else 0.0 (MuJoCo ``contact``
  sensors on those bodies, ``data="found"``; robot-robot pairs never collide in this model).
- ``actuator_force`` (N, 29): each canonical joint's actuator force during the last physics
  step, N m (``actuatorfrc`` sensors; the elbows and wrists are `ELBOW_WRIST_JOINTS`).

Why the poses are not sensors: MuJoCo computes sensors inside ``mj_forward`` at the start of
a step, so after ``mj_step`` (and in ``rollout``'s output) a ``framepos`` sensor holds the pose
one physics step (5 ms) before the state it comes with. The Drake diagram reads the poses of
the state now. So `CpuBackend` computes them from ``qpos`` by the numpy forward kinematics
(`oc_drake.reference.tracked_fk`, about 2 ms for 256 worlds) and `WarpBackend` by
``mujoco_warp.kinematics`` on the device. Contacts and actuator forces belong to the step
that just ended, where sensors put them.

Per-world parameters (domain randomization) go through `PhysicsBackend.set_model_field`, by
``MjModel`` field name (``geom_friction``, ``body_mass``, ``body_ipos``, ``actuator_gainprm``,
...): the CPU backend keeps one ``MjModel`` per world (``rollout`` takes a list), the Warp
backend a batched field on the device. A world's whole scene (another scene of the same
structure: other object sizes, masses, prop poses) is swapped by `PhysicsBackend.set_world_scenes`,
at a reset (an episode from a reference library brings its own scene).

The timing of a step's controls: ``step(ctrl, substeps, first_ctrl=...)`` holds ``first_ctrl``
for the first physics step and ``ctrl`` for the others. The env passes the previous policy
step's targets as ``first_ctrl``: a discrete Drake plant whose step coincides with the policy
tick applies a new action one physics step after the tick (docs/training.md, the parity tests).
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout
from numpy.typing import NDArray

from oc_drake.adapters import MujocoRobotAdapter
from oc_drake.models import g1
from oc_drake.models.mujoco_builder import BASE_JOINT, MujocoScene
from oc_drake.spatial import quat_to_rotation

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

TRACKED_BODIES: tuple[str, ...] = (g1.BASE_BODY, *g1.TRACKED_BODIES)
"""Bodies whose world poses a backend gives: the pelvis, then `g1.TRACKED_BODIES` (torso, hands, feet)."""
CONTACT_BODIES: tuple[str, ...] = g1.END_EFFECTOR_BODIES
"""Bodies of the 4 contact flags, in flag order: left hand, right hand, left foot, right foot."""
ELBOW_WRIST_JOINTS: tuple[str, ...] = tuple(n for n in g1.JOINT_NAMES if "elbow" in n or "wrist" in n)
"""The 8 canonical joints of the elbow and wrist torque penalty."""
ELBOW_WRIST_INDEX: IntArray = np.array([g1.JOINT_INDEX[n] for n in ELBOW_WRIST_JOINTS], dtype=np.intp)
"""(8,) their columns in a (..., 29) canonical array."""
WRENCH_BODIES: tuple[str, ...] = (g1.BASE_BODY, g1.TORSO_BODY)
"""Bodies a step's external wrench acts on (the assist's pelvis force and torso couple)."""

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CONTROL_PLAIN = int(mujoco.mjtState.mjSTATE_CTRL)
_CONTROL_WRENCH = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED)


class StructureError(ValueError):
    """Worlds given to one backend differ in structure (another object, body or sensor layout)."""


def add_env_sensors(scene: MujocoScene) -> MujocoScene:
    """``scene`` recompiled with the env's sensors: 4 contact flags, then 29 actuator forces.

    The sensors are appended to the scene's ``MjSpec`` (whose other contents stay as built) in
    this order: one ``contact`` sensor per body of `CONTACT_BODIES` (``data="found"``: the number
    of contacts of that body, any partner), then one ``actuatorfrc`` sensor per canonical joint.
    Calling it on a scene that has them already returns the scene unchanged.
    """
    spec = scene.spec
    if any(s.name == "env_contact_" + CONTACT_BODIES[0] for s in spec.sensors):
        return scene
    spec = spec.copy()
    for body in CONTACT_BODIES:
        s = spec.add_sensor()
        s.name = "env_contact_" + body
        s.type = mujoco.mjtSensor.mjSENS_CONTACT
        s.objtype = mujoco.mjtObj.mjOBJ_BODY
        s.objname = body
        s.intprm = [1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND), 0, 1]  # data="found", reduce="none", num=1
    for i, joint in enumerate(g1.JOINT_NAMES):
        s = spec.add_sensor()
        s.name = "env_force_" + joint
        s.type = mujoco.mjtSensor.mjSENS_ACTUATORFRC
        s.objtype = mujoco.mjtObj.mjOBJ_ACTUATOR
        s.objname = scene.model.actuator(int(scene.actuator_order[i])).name
    model = spec.compile()
    return MujocoScene(spec, model, scene.scene, scene.actuator_order)


def structure_key(model: mujoco.MjModel) -> tuple:
    """What worlds of one backend must share: sizes, the kinematic tree and every element's type.

    Two models with the same key differ only in parameters (sizes, masses, frictions, gains,
    poses), which a backend may hold per world.
    """
    return (
        model.nq, model.nv, model.nu, model.na, model.nbody, model.njnt, model.ngeom, model.nsite, model.nsensor,
        model.nsensordata, model.neq, model.ntendon,
        tuple(model.body_parentid.tolist()), tuple(model.jnt_type.tolist()), tuple(model.jnt_bodyid.tolist()),
        tuple(model.geom_type.tolist()), tuple(model.geom_bodyid.tolist()), tuple(model.sensor_type.tolist()),
        tuple(model.actuator_trnid[:, 0].tolist()),
    )  # fmt: skip


def group_by_structure(scenes: Sequence[MujocoScene]) -> list[list[int]]:
    """Indices of ``scenes`` grouped by `structure_key`, in first-seen order (one backend per group)."""
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(scenes):
        groups.setdefault(structure_key(s.model), []).append(i)
    return list(groups.values())


def _state_offset(model: mujoco.MjModel, component: int) -> int:
    """Where ``component`` (one ``mjtState`` bit of the full physics state) starts in the state vector."""
    offset = 0
    bit = 1
    while bit < component:
        if bit & int(_STATE_SPEC):
            offset += mujoco.mj_stateSize(model, bit)
        bit <<= 1
    return offset


@dataclass(frozen=True)
class WorldLayout:
    """Where things are in one world's arrays (shared by every world of a backend).

    Attributes:
        nq: positions per world.
        nv: velocities per world.
        nu: actuators per world (29).
        nbody: bodies per world.
        nstate: length of MuJoCo's full physics state (``mjSTATE_FULLPHYSICS``).
        state_qpos: slice of ``qpos`` in that state vector.
        state_qvel: slice of ``qvel`` in it.
        actuator_of_joint: (29,) the actuator index of each canonical joint.
        object_names: the movable objects (their free joints are named like them), scene order.
        object_qpos: (M,) qpos address of each object's free joint (position 3, quaternion 4).
        object_qvel: (M,) qvel address of each (linear 3, world; angular 3, body frame).
        tracked_body_ids: (6,) MuJoCo body ids of `TRACKED_BODIES`.
        wrench_body_ids: (2,) body ids of `WRENCH_BODIES`.
        contact_sensor: (4,) sensordata addresses of the contact counts (`CONTACT_BODIES` order).
        force_sensor: (29,) sensordata addresses of the actuator forces (canonical order).
        nsensordata: sensor values per world.
    """

    nq: int
    nv: int
    nu: int
    nbody: int
    nstate: int
    state_qpos: slice
    state_qvel: slice
    actuator_of_joint: IntArray
    object_names: tuple[str, ...]
    object_qpos: IntArray
    object_qvel: IntArray
    tracked_body_ids: IntArray
    wrench_body_ids: IntArray
    contact_sensor: IntArray
    force_sensor: IntArray
    nsensordata: int

    @staticmethod
    def of(scene: MujocoScene) -> WorldLayout:
        """The layout of a scene with the env's sensors (`add_env_sensors`)."""
        m = scene.model

        def body(name: str) -> int:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            if i < 0:
                raise KeyError(f"no body {name!r} in the MuJoCo model")
            return i

        def sensor(name: str) -> int:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if i < 0:
                raise KeyError(f"no sensor {name!r}: build the scene with train.env.backend.add_env_sensors")
            return int(m.sensor_adr[i])

        names = tuple(o.name for o in scene.scene.movable_objects)
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
        q0 = _state_offset(m, int(mujoco.mjtState.mjSTATE_QPOS))
        v0 = _state_offset(m, int(mujoco.mjtState.mjSTATE_QVEL))
        return WorldLayout(
            nq=m.nq,
            nv=m.nv,
            nu=m.nu,
            nbody=m.nbody,
            nstate=mujoco.mj_stateSize(m, _STATE_SPEC),
            state_qpos=slice(q0, q0 + m.nq),
            state_qvel=slice(v0, v0 + m.nv),
            actuator_of_joint=np.asarray(scene.actuator_order, dtype=np.intp),
            object_names=names,
            object_qpos=np.array([m.jnt_qposadr[j] for j in joints], dtype=np.intp),
            object_qvel=np.array([m.jnt_dofadr[j] for j in joints], dtype=np.intp),
            tracked_body_ids=np.array([body(b) for b in TRACKED_BODIES], dtype=np.intp),
            wrench_body_ids=np.array([body(b) for b in WRENCH_BODIES], dtype=np.intp),
            contact_sensor=np.array([sensor("env_contact_" + b) for b in CONTACT_BODIES], dtype=np.intp),
            force_sensor=np.array([sensor("env_force_" + j) for j in g1.JOINT_NAMES], dtype=np.intp),
            nsensordata=m.nsensordata,
        )

    @property
    def num_objects(self) -> int:
        """M, the movable objects per world."""
        return len(self.object_names)

    def object_pose_columns(self) -> IntArray:
        """(M, 7) qpos columns of each object's position and quaternion."""
        return (self.object_qpos[:, None] + np.arange(7)).astype(np.intp)


WrenchFn = Callable[[int, FloatArray, FloatArray], FloatArray]
"""``wrench(substep, qpos (N, nq), qvel (N, nv)) -> (N, 2, 6)``: the external wrench on `WRENCH_BODIES`
for the coming physics step, per world: force (3, N) then torque (3, N m) about the body's centre
of mass, world frame (MuJoCo's ``xfrc_applied`` convention)."""


class PhysicsBackend(ABC):
    """N worlds of one structure, stepped together (see the module docstring).

    Attributes:
        num_worlds: N.
        layout: where things are in each world's arrays.
        template: the first world's scene (its model is the structure every world shares).
    """

    num_worlds: int
    layout: WorldLayout
    template: MujocoScene

    @abstractmethod
    def step(
        self, ctrl: FloatArray, substeps: int, wrench: WrenchFn | None = None, *, first_ctrl: FloatArray | None = None
    ) -> None:
        """Advance every world ``substeps`` physics steps with actuator controls ``ctrl`` (N, nu) held.

        ``wrench`` (optional) gives the external wrench before each physics step from the state then.
        ``first_ctrl`` (N, nu) (optional) replaces ``ctrl`` during the first physics step.
        """

    @abstractmethod
    def world_scene(self, world: int) -> MujocoScene:
        """The scene world ``world`` runs now (as built: without its randomized parameters)."""

    @abstractmethod
    def set_world_scenes(self, worlds: IntArray, scenes: Sequence[MujocoScene]) -> None:
        """Give worlds ``worlds`` (W,) the scenes ``scenes`` (W of them, the backend's structure).

        Every model parameter of those worlds becomes the new scene's (sizes, masses, poses of
        props, frictions, gains); their state is left as it is (a `reset` follows). A scene of
        another structure raises `StructureError`.
        """

    @abstractmethod
    def qpos(self) -> FloatArray:
        """(N, nq) positions now."""

    @abstractmethod
    def qvel(self) -> FloatArray:
        """(N, nv) velocities now (free joints: linear in the world, angular in the body frame)."""

    @abstractmethod
    def contacts(self) -> FloatArray:
        """(N, 4) 1.0 where a `CONTACT_BODIES` body touched anything during the last physics step."""

    @abstractmethod
    def actuator_force(self) -> FloatArray:
        """(N, 29) canonical joints' actuator forces during the last physics step, N m."""

    @abstractmethod
    def body_poses(self, worlds: IntArray | None = None) -> tuple[FloatArray, FloatArray]:
        """World poses of `TRACKED_BODIES` now: positions (W, 6, 3), m, and rotations (W, 6, 3, 3).

        ``worlds`` selects W worlds (all by default).
        """

    @abstractmethod
    def reset(self, worlds: IntArray, qpos: FloatArray, qvel: FloatArray) -> None:
        """Set worlds ``worlds`` (W,) to ``qpos`` (W, nq) and ``qvel`` (W, nv), at rest otherwise.

        Time goes back to 0, and the contact and force readings of those worlds to 0 until their next step.
        """

    @abstractmethod
    def set_qvel(self, worlds: IntArray, qvel: FloatArray) -> None:
        """Set the velocities of worlds ``worlds`` (W,) to ``qvel`` (W, nv), the rest of their state kept (a push)."""

    @abstractmethod
    def set_model_field(self, name: str, values: FloatArray, worlds: IntArray | None = None) -> None:
        """Set the ``MjModel`` field ``name`` of worlds ``worlds`` (all by default) to ``values`` (W, *shape)."""

    @abstractmethod
    def model_field(self, name: str) -> FloatArray:
        """(N, *shape) the ``MjModel`` field ``name`` of every world."""

    def object_poses(self) -> FloatArray:
        """(N, M, 7) the movable objects' positions (m) and quaternions (w, x, y, z), world frame."""
        return self.qpos()[:, self.layout.object_pose_columns()]


def _check_rows(name: str, values: FloatArray, rows: int, width: int) -> FloatArray:
    a = np.asarray(values, dtype=np.float64)
    if a.shape != (rows, width):
        raise ValueError(f"{name}: expected shape ({rows}, {width}), got {a.shape}")
    return a


def _worlds(worlds: IntArray | None, n: int) -> IntArray:
    w = np.arange(n, dtype=np.intp) if worlds is None else np.asarray(worlds, dtype=np.intp).reshape(-1)
    if w.size and (w.min() < 0 or w.max() >= n):
        raise IndexError(f"worlds: indices must lie in [0, {n}), got {w.min()}..{w.max()}")
    return w


def prepare_scenes(scenes: Sequence[MujocoScene]) -> list[MujocoScene]:
    """The scenes with the env's sensors, checked to share one structure (`StructureError` naming the first odd one)."""
    if not scenes:
        raise ValueError("scenes: a backend needs at least one world")
    cache: dict[int, MujocoScene] = {}
    out = []
    for s in scenes:
        if id(s) not in cache:
            cache[id(s)] = add_env_sensors(s)
        out.append(cache[id(s)])
    key = structure_key(out[0].model)
    for i, s in enumerate(out):
        if structure_key(s.model) != key:
            raise StructureError(
                f"scenes[{i}] ({s.scene.name!r}) has another structure than scenes[0] ({out[0].scene.name!r}): "
                "objects, props or bodies differ; build one backend per train.env.backend.group_by_structure group"
            )
    return out


def _objects(scene: MujocoScene) -> str:
    """The scene's objects for an error message: name and kind, movable or a prop."""
    movable = {o.name for o in scene.scene.movable_objects}
    return ", ".join(f"{o.name} ({o.kind}, {'movable' if o.name in movable else 'prop'})" for o in scene.scene.objects) or "none"


def check_structure(template: MujocoScene, scenes: Sequence[MujocoScene], where: str = "scenes") -> list[MujocoScene]:
    """``scenes`` with the env's sensors, each checked to share ``template`` 's structure (`StructureError` otherwise)."""
    key = structure_key(template.model)
    out = []
    for i, s in enumerate(scenes):
        prepared = add_env_sensors(s)
        if structure_key(prepared.model) != key:
            raise StructureError(
                f"{where}[{i}] ({s.scene.name!r}, objects: {_objects(s)}) has another structure than the backend's "
                f"worlds ({template.scene.name!r}, objects: {_objects(template)}); give it to the env of its "
                "train.env.backend.group_by_structure group"
            )
        out.append(prepared)
    return out


def initial_vectors(scene: MujocoScene) -> tuple[FloatArray, FloatArray]:
    """(nq,) and (nv,) of the scene's initial state (robot at rest on its base pose, objects at their poses)."""
    data = scene.make_data()
    return data.qpos.copy(), data.qvel.copy()


class CpuBackend(PhysicsBackend):
    """N MuJoCo worlds on the CPU, stepped by ``mujoco.rollout`` on a persistent pool of ``threads`` threads.

    Every world's full physics state lives in one (N, nstate) array; a step hands it to
    ``rollout`` with the controls (and, with a wrench, one call per physics step with
    ``xfrc_applied`` in the control) and copies the last state back. ``rollout`` starts each
    call from the given states with a zero constraint warm start, so results do not depend
    on which thread steps which world (or on ``threads``).

    Args:
        scenes: one `MujocoScene` per world (the same object may repeat: such worlds share one
            ``MjModel`` until `set_model_field` gives them their own).
        threads: rollout threads (0: the calling thread).
    """

    def __init__(self, scenes: Sequence[MujocoScene], threads: int = 2) -> None:
        prepared = prepare_scenes(scenes)
        self.template = prepared[0]
        self.layout = WorldLayout.of(self.template)
        self.num_worlds = n = len(prepared)
        self._scenes: list[MujocoScene] = list(prepared)
        self._models: list[mujoco.MjModel] = [s.model for s in prepared]
        self._shared = len({id(m) for m in self._models}) == 1
        self._own_models = False
        self._threads = int(threads)
        self._pool = mj_rollout.Rollout(nthread=self._threads)
        self._datas = [mujoco.MjData(self.template.model) for _ in range(max(1, self._threads))]
        L = self.layout
        self._state = np.zeros((n, L.nstate))
        vectors = {id(s): initial_vectors(s) for s in prepared}
        for i, s in enumerate(prepared):
            q, v = vectors[id(s)]
            self._state[i, L.state_qpos] = q
            self._state[i, L.state_qvel] = v
        self._sensors = np.zeros((n, L.nsensordata))
        self._out_state: dict[int, FloatArray] = {}
        self._out_sensors: dict[int, FloatArray] = {}
        self._control: dict[tuple[int, int], FloatArray] = {}
        self._xfrc = np.zeros((n, L.nbody, 6))
        from oc_drake.reference import tracked_fk  # numpy FK (the reference module needs ruckig: imported here only)

        self._fk = tracked_fk()
        self._adapter = MujocoRobotAdapter(self.template.model, BASE_JOINT)

    def close(self) -> None:
        """Stop the thread pool (the backend cannot step after)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self) -> None:
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.close()

    # -- stepping ------------------------------------------------------------------------------

    def _buffers(self, nstep: int, spec: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        n, L = self.num_worlds, self.layout
        if nstep not in self._out_state:
            self._out_state[nstep] = np.empty((n, nstep, L.nstate))
            self._out_sensors[nstep] = np.empty((n, nstep, L.nsensordata))
        key = (nstep, spec)
        if key not in self._control:
            width = mujoco.mj_stateSize(self.template.model, spec)
            self._control[key] = np.zeros((n, nstep, width))
        return self._control[key], self._out_state[nstep], self._out_sensors[nstep]

    def _rollout(self, control: FloatArray, spec: int, nstep: int, state: FloatArray, sensors: FloatArray) -> None:
        if self._pool is None:
            raise RuntimeError("CpuBackend: stepped after close()")
        self._pool.rollout(
            self._models[0] if self._shared else self._models,
            self._datas,
            self._state,
            control,
            control_spec=spec,
            skip_checks=False,
            nstep=nstep,
            state=state,
            sensordata=sensors,
        )

    def step(
        self, ctrl: FloatArray, substeps: int, wrench: WrenchFn | None = None, *, first_ctrl: FloatArray | None = None
    ) -> None:
        """See `PhysicsBackend.step`."""
        L, n = self.layout, self.num_worlds
        ctrl = _check_rows("ctrl", ctrl, n, L.nu)
        first = ctrl if first_ctrl is None else _check_rows("first_ctrl", first_ctrl, n, L.nu)
        if substeps < 1:
            raise ValueError(f"substeps: expected at least 1, got {substeps}")
        if wrench is None:
            control, out, sensors = self._buffers(substeps, _CONTROL_PLAIN)
            control[:] = ctrl[:, None, :]
            control[:, 0] = first
            self._rollout(control, _CONTROL_PLAIN, substeps, out, sensors)
            self._state[:] = out[:, -1]
            self._sensors[:] = sensors[:, -1]
            return
        control, out, sensors = self._buffers(1, _CONTROL_WRENCH)
        xfrc = control[:, 0, L.nu :].reshape(n, L.nbody, 6)
        for s in range(substeps):
            control[:, 0, : L.nu] = first if s == 0 else ctrl
            w = np.asarray(wrench(s, self.qpos(), self.qvel()), dtype=np.float64)
            if w.shape != (n, len(WRENCH_BODIES), 6):
                raise ValueError(f"wrench: expected shape ({n}, {len(WRENCH_BODIES)}, 6), got {w.shape}")
            xfrc[:, L.wrench_body_ids] = w
            self._rollout(control, _CONTROL_WRENCH, 1, out, sensors)
            self._state[:] = out[:, 0]
        self._sensors[:] = sensors[:, 0]

    # -- readings ------------------------------------------------------------------------------

    def qpos(self) -> FloatArray:
        """See `PhysicsBackend.qpos` (a view: copy it to keep it past the next step)."""
        return self._state[:, self.layout.state_qpos]

    def qvel(self) -> FloatArray:
        """See `PhysicsBackend.qvel` (a view)."""
        return self._state[:, self.layout.state_qvel]

    def contacts(self) -> FloatArray:
        """See `PhysicsBackend.contacts`."""
        return (self._sensors[:, self.layout.contact_sensor] > 0.5).astype(np.float64)

    def actuator_force(self) -> FloatArray:
        """See `PhysicsBackend.actuator_force`."""
        return self._sensors[:, self.layout.force_sensor].copy()

    def body_poses(self, worlds: IntArray | None = None) -> tuple[FloatArray, FloatArray]:
        """See `PhysicsBackend.body_poses` (numpy forward kinematics of ``qpos``)."""
        w = _worlds(worlds, self.num_worlds)
        q = self._state[w][:, self.layout.state_qpos]
        state = self._adapter.from_vectors(q, np.zeros((len(w), self.layout.nv)))
        p, R = self._fk(state.base_position, state.base_quaternion, state.joint_positions)
        R_base = quat_to_rotation(state.base_quaternion)[:, None]
        return np.concatenate([state.base_position[:, None], p], axis=1), np.concatenate([R_base, R], axis=1)

    # -- resets and parameters -----------------------------------------------------------------

    def reset(self, worlds: IntArray, qpos: FloatArray, qvel: FloatArray) -> None:
        """See `PhysicsBackend.reset`."""
        w = _worlds(worlds, self.num_worlds)
        L = self.layout
        qpos = _check_rows("qpos", qpos, len(w), L.nq)
        qvel = _check_rows("qvel", qvel, len(w), L.nv)
        self._state[w] = 0.0
        self._state[w, L.state_qpos] = qpos
        self._state[w, L.state_qvel] = qvel
        self._sensors[w] = 0.0

    def set_qvel(self, worlds: IntArray, qvel: FloatArray) -> None:
        """See `PhysicsBackend.set_qvel`."""
        w = _worlds(worlds, self.num_worlds)
        self._state[w, self.layout.state_qvel] = _check_rows("qvel", qvel, len(w), self.layout.nv)

    def state(self) -> FloatArray:
        """(N, nstate) a copy of every world's full physics state (``mjSTATE_FULLPHYSICS``)."""
        return self._state.copy()

    def set_state(self, state: FloatArray) -> None:
        """Set every world's full physics state to ``state`` (N, nstate) (`state`'s inverse)."""
        self._state[:] = _check_rows("state", state, self.num_worlds, self.layout.nstate)

    def _ensure_own_models(self) -> None:
        if not self._own_models:
            self._models = [copy.copy(m) for m in self._models]
            self._own_models = True
            self._shared = False

    def world_model(self, world: int) -> mujoco.MjModel:
        """World ``world``'s ``MjModel`` (its own copy: edits change that world only)."""
        self._ensure_own_models()
        return self._models[int(_worlds(np.array([world]), self.num_worlds)[0])]

    def world_scene(self, world: int) -> MujocoScene:
        """See `PhysicsBackend.world_scene`."""
        return self._scenes[int(_worlds(np.array([world]), self.num_worlds)[0])]

    def set_world_scenes(self, worlds: IntArray, scenes: Sequence[MujocoScene]) -> None:
        """See `PhysicsBackend.set_world_scenes` (each world gets its own copy of the scene's ``MjModel``)."""
        w = _worlds(worlds, self.num_worlds)
        if len(scenes) != len(w):
            raise ValueError(f"scenes: expected {len(w)} (one per world), got {len(scenes)}")
        prepared = check_structure(self.template, scenes)
        self._ensure_own_models()
        for i, scene in zip(w.tolist(), prepared, strict=True):
            self._scenes[i] = scene
            self._models[i] = copy.copy(scene.model)

    def set_model_field(self, name: str, values: FloatArray, worlds: IntArray | None = None) -> None:
        """See `PhysicsBackend.set_model_field`."""
        w = _worlds(worlds, self.num_worlds)
        template = getattr(self.template.model, name, None)
        if not isinstance(template, np.ndarray):
            raise KeyError(f"set_model_field: {name!r} is not an array field of MjModel")
        v = np.asarray(values)
        if v.shape != (len(w),) + template.shape:
            raise ValueError(f"set_model_field({name!r}): expected shape {(len(w),) + template.shape}, got {v.shape}")
        self._ensure_own_models()
        for k, i in enumerate(w.tolist()):
            getattr(self._models[i], name)[...] = v[k]

    def model_field(self, name: str) -> FloatArray:
        """See `PhysicsBackend.model_field`."""
        template = getattr(self.template.model, name, None)
        if not isinstance(template, np.ndarray):
            raise KeyError(f"model_field: {name!r} is not an array field of MjModel")
        if self._shared:
            return np.repeat(template[None], self.num_worlds, axis=0)
        return np.stack([getattr(m, name) for m in self._models])
