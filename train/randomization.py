"""The paper's CF-Track domain randomization: typed ranges, per-world samples, and their MuJoCo writer.

`RandomizationConfig` holds every range of the paper's table (``tab:domain_randomization_tracking``;
the defaults are the paper's values). `sample` draws one `RandomizationSample` for N worlds from a
`numpy.random.Generator`; `apply_to_mujoco` writes one world's draw into an `MjModel` built by
`oc_drake.models.mujoco_builder.build_mujoco_model`, from the model's own defaults recorded once
in `RandomizationTargets` (so applying twice does not compound). The pushes are a schedule, a pure
function of the time and the generator's state (`start_push_schedule`, `push_step`).

Sampling is numpy only; `mujoco` is imported by the functions that write into a model.
``docs/training.md`` says how the paper's PhysX quantities map onto MuJoCo's: one friction per
geom (`RandomizationConfig.friction_combination`), restitution through the contact damping ratio
(`restitution_to_dampratio`), the contact priorities that make a geom's friction the one in force.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from oc_drake.models import g1
from oc_drake.planning.goals import SKILLS

if TYPE_CHECKING:
    import mujoco

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

ObjectTaskKind = Literal["push", "kick", "relocate", "default"]
"""The object classes of the paper's object friction rows."""
OBJECT_TASK_KINDS: tuple[str, ...] = get_args(ObjectTaskKind)

FrictionCombination = Literal["mean", "static", "dynamic"]
"""How the paper's static and dynamic friction become MuJoCo's one sliding friction."""

BASE_JOINT = "floating_base"
"""The pelvis free joint's name in `build_mujoco_model`'s models (`mujoco_builder.BASE_JOINT`)."""

ROBOT_GEOM_PRIORITY = 1
"""The contact priority `apply_to_mujoco` gives the robot's geoms (the floor and props keep 0)."""
OBJECT_GEOM_PRIORITY = 2
"""The contact priority `apply_to_mujoco` gives the movable objects' geoms."""


def object_task_kind(skill: str) -> ObjectTaskKind:
    """The friction class of the object a meta-skill handles.

    ``push-suitcase`` -> ``push``, ``kick-ball`` -> ``kick``, ``relocate-ball`` -> ``relocate``;
    the rest (``carry-box``, ``slide-box``) -> ``default``.

    Args:
        skill: a meta-skill of `oc_drake.planning.goals.SKILLS`.
    """
    if skill not in SKILLS:
        raise ValueError(f"skill: unknown meta-skill {skill!r} (known: {', '.join(SKILLS)})")
    kinds: dict[str, ObjectTaskKind] = {"push-suitcase": "push", "kick-ball": "kick", "relocate-ball": "relocate"}
    return kinds.get(skill, "default")


# ---------------------------------------------------------------- ranges and the configuration


def _number(where: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class UniformRange:
    """``U[low, high]``, in the unit of the quantity it draws.

    Attributes:
        low: the lower bound.
        high: the upper bound (``>= low``; ``low == high`` draws a constant).
    """

    low: float
    high: float

    def __post_init__(self) -> None:
        low, high = _number("UniformRange.low", self.low), _number("UniformRange.high", self.high)
        if high < low:
            raise ValueError(f"UniformRange: high must be >= low, got low={low!r}, high={high!r}")

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]) -> FloatArray:
        """An array of ``shape`` from ``U[low, high]``."""
        return rng.uniform(self.low, self.high, size=shape)

    def check(
        self, where: str, *, minimum: float | None = None, maximum: float | None = None, below: float | None = None
    ) -> None:
        """Raise a `ValueError` naming ``where`` unless the range lies within the given limits."""
        if minimum is not None and self.low < minimum:
            raise ValueError(f"{where}.low: must be >= {minimum}, got {self.low!r}")
        if maximum is not None and self.high > maximum:
            raise ValueError(f"{where}.high: must be <= {maximum}, got {self.high!r}")
        if below is not None and self.high >= below:
            raise ValueError(f"{where}.high: must be < {below}, got {self.high!r}")


@dataclass(frozen=True)
class LogUniformRange:
    """A scale whose logarithm is ``U[log low, log high]`` (median ``sqrt(low * high)``), unitless.

    Attributes:
        low: the smallest scale, > 0.
        high: the largest scale, ``>= low``.
    """

    low: float
    high: float

    def __post_init__(self) -> None:
        low, high = _number("LogUniformRange.low", self.low), _number("LogUniformRange.high", self.high)
        if low <= 0:
            raise ValueError(f"LogUniformRange.low: must be positive, got {low!r}")
        if high < low:
            raise ValueError(f"LogUniformRange: high must be >= low, got low={low!r}, high={high!r}")

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]) -> FloatArray:
        """An array of ``shape`` of log-uniform scales."""
        return np.exp(rng.uniform(math.log(self.low), math.log(self.high), size=shape))


@dataclass(frozen=True)
class FrictionRanges:
    """A material's friction coefficients, as PhysX has them (unitless).

    Attributes:
        static: the static (sticking) coefficient's range.
        dynamic: the dynamic (sliding) coefficient's range.
    """

    static: UniformRange
    dynamic: UniformRange

    def check(self, where: str) -> None:
        """Raise a `ValueError` naming ``where`` for a negative coefficient."""
        self.static.check(f"{where}.static", minimum=0.0)
        self.dynamic.check(f"{where}.dynamic", minimum=0.0)


@dataclass(frozen=True)
class ObjectFrictionRanges:
    """The object friction rows of the paper's table, per `ObjectTaskKind`.

    Attributes:
        push: the push task's object (the suitcase): static U[0.2, 0.4], dynamic U[0.1, 0.3].
        kick: the kick task's ball: static U[0.06, 0.12], dynamic U[0.04, 0.08].
        relocate: the relocation task's ball: static U[0.5, 0.8], dynamic U[0.4, 0.7].
        default: every other movable object: static U[0.5, 0.8], dynamic U[0.3, 0.6].
    """

    push: FrictionRanges = FrictionRanges(UniformRange(0.2, 0.4), UniformRange(0.1, 0.3))
    kick: FrictionRanges = FrictionRanges(UniformRange(0.06, 0.12), UniformRange(0.04, 0.08))
    relocate: FrictionRanges = FrictionRanges(UniformRange(0.5, 0.8), UniformRange(0.4, 0.7))
    default: FrictionRanges = FrictionRanges(UniformRange(0.5, 0.8), UniformRange(0.3, 0.6))

    def for_kind(self, kind: str) -> FrictionRanges:
        """The ranges of one of `OBJECT_TASK_KINDS`."""
        if kind not in OBJECT_TASK_KINDS:
            raise ValueError(f"object_kinds: unknown object task kind {kind!r} (known: {', '.join(OBJECT_TASK_KINDS)})")
        ranges: FrictionRanges = getattr(self, kind)
        return ranges


@dataclass(frozen=True)
class RandomizationConfig:
    """The paper's domain randomization for CF-Track; the defaults are the paper's values.

    Attributes:
        push_interval_s: time between two pushes of one world, s (U[1, 3]).
        push_velocity_xy: each of the x and y velocity added to the pelvis at a push, m/s (U[-0.5, 0.5]).
        push_velocity_z: the z velocity added at a push, m/s (U[-0.2, 0.2]).
        torso_com_offset_x: the torso's centre-of-mass shift along its x axis, m (U[-0.025, 0.025]).
        torso_com_offset_yz: the shift along y and along z, each, m (U[-0.05, 0.05]).
        encoder_bias: a constant error on each measured joint position, rad (U[-0.01, 0.01]); the env
            adds it to the joint positions it observes.
        default_joint_offset: a constant error on each default joint position, rad (U[-0.01, 0.01]);
            the env adds it to the default pose it uses for action offsets and observations.
        joint_gain_scale: the scale of each joint's PD stiffness and, drawn apart, of its damping
            (log-uniform in [0.75, 1.5]).
        robot_friction: every robot geom's friction (static U[0.3, 1.6], dynamic U[0.3, 1.2]).
        robot_restitution: every robot geom's restitution, unitless in [0, 1) (U[0, 0.5]).
        object_friction: the movable objects' friction per task kind.
        object_restitution: the movable objects' restitution (0).
        object_mass_scale: each movable object's mass as a multiple of its default (U[0.5, 1.5]); its
            inertia scales with it (the shape is kept, so the uniform-density inertia is ``scale`` times).
        friction_combination: MuJoCo's one sliding friction from the two drawn: ``mean`` (the
            default: the mean of static and dynamic), ``static`` or ``dynamic``.
    """

    push_interval_s: UniformRange = UniformRange(1.0, 3.0)
    push_velocity_xy: UniformRange = UniformRange(-0.5, 0.5)
    push_velocity_z: UniformRange = UniformRange(-0.2, 0.2)
    torso_com_offset_x: UniformRange = UniformRange(-0.025, 0.025)
    torso_com_offset_yz: UniformRange = UniformRange(-0.05, 0.05)
    encoder_bias: UniformRange = UniformRange(-0.01, 0.01)
    default_joint_offset: UniformRange = UniformRange(-0.01, 0.01)
    joint_gain_scale: LogUniformRange = LogUniformRange(0.75, 1.5)
    robot_friction: FrictionRanges = FrictionRanges(UniformRange(0.3, 1.6), UniformRange(0.3, 1.2))
    robot_restitution: UniformRange = UniformRange(0.0, 0.5)
    object_friction: ObjectFrictionRanges = ObjectFrictionRanges()
    object_restitution: UniformRange = UniformRange(0.0, 0.0)
    object_mass_scale: UniformRange = UniformRange(0.5, 1.5)
    friction_combination: FrictionCombination = "mean"

    def __post_init__(self) -> None:
        self.push_interval_s.check("RandomizationConfig.push_interval_s", minimum=1e-9)
        self.robot_friction.check("RandomizationConfig.robot_friction")
        for kind in OBJECT_TASK_KINDS:
            self.object_friction.for_kind(kind).check(f"RandomizationConfig.object_friction.{kind}")
        self.robot_restitution.check("RandomizationConfig.robot_restitution", minimum=0.0, below=1.0)
        self.object_restitution.check("RandomizationConfig.object_restitution", minimum=0.0, below=1.0)
        self.object_mass_scale.check("RandomizationConfig.object_mass_scale", minimum=1e-9)
        if self.friction_combination not in get_args(FrictionCombination):
            raise ValueError(
                "RandomizationConfig.friction_combination: must be one of "
                f"{', '.join(get_args(FrictionCombination))}, got {self.friction_combination!r}"
            )


def combine_friction(static: FloatArray, dynamic: FloatArray, combination: FrictionCombination) -> FloatArray:
    """MuJoCo's sliding friction from PhysX's two coefficients (same shapes, unitless)."""
    if combination == "mean":
        return np.asarray((static + dynamic) / 2, dtype=np.float64)
    if combination == "static":
        return np.asarray(static, dtype=np.float64).copy()
    if combination == "dynamic":
        return np.asarray(dynamic, dtype=np.float64).copy()
    raise ValueError(f"combination: must be one of {', '.join(get_args(FrictionCombination))}, got {combination!r}")


def restitution_to_dampratio(restitution: FloatArray | float) -> FloatArray:
    """The MuJoCo contact damping ratio (``solref[1]``) that bounces back with ``restitution``.

    A linear spring-damper that releases when it returns to its rest length bounces back with
    ``e = exp(-zeta pi / sqrt(1 - zeta^2))``; solving for zeta gives
    ``zeta = -ln e / sqrt(pi^2 + ln^2 e)``; ``e = 0`` gives 1 (critical damping, MuJoCo's default).
    MuJoCo's contact reference dynamics are such a spring-damper with damping ratio ``solref[1]``
    (``docs/training.md`` has the bounce measured in MuJoCo).

    Args:
        restitution: (...) in [0, 1).

    Returns:
        (...) damping ratios in (0, 1].
    """
    e = np.asarray(restitution, dtype=np.float64)
    if np.any(e < 0) or np.any(e >= 1):
        raise ValueError(f"restitution: must lie in [0, 1), got values in [{e.min()}, {e.max()}]")
    safe = np.where(e > 0, e, 0.5)
    log_e = np.log(safe)
    return np.asarray(np.where(e > 0, -log_e / np.sqrt(math.pi**2 + log_e**2), 1.0), dtype=np.float64)


# ---------------------------------------------------------------- one draw for N worlds


@dataclass(frozen=True)
class RandomizationSample:
    """One draw of the randomization for N worlds.

    J = 29 joints (canonical order, `g1.JOINT_NAMES`), G robot geoms (`RandomizationTargets.robot_geoms`
    order), M movable objects (`object_kinds` order, the targets' objects).

    Attributes:
        torso_com_offset: (N, 3) the torso's centre-of-mass shift in the torso frame, m.
        encoder_bias: (N, J) added to the observed joint positions, rad.
        default_joint_offset: (N, J) added to the default joint positions, rad.
        stiffness_scale: (N, J) multiplies each joint's PD stiffness, unitless.
        damping_scale: (N, J) multiplies each joint's PD damping, unitless.
        robot_static_friction: (N, G) PhysX static friction of each robot geom, unitless.
        robot_dynamic_friction: (N, G) PhysX dynamic friction, unitless.
        robot_friction: (N, G) the MuJoCo sliding friction made of the two, unitless.
        robot_restitution: (N, G) restitution of each robot geom, unitless.
        object_static_friction: (N, M) unitless.
        object_dynamic_friction: (N, M) unitless.
        object_friction: (N, M) the MuJoCo sliding friction of each object's geoms, unitless.
        object_restitution: (N, M) unitless.
        object_mass_scale: (N, M) each object's mass (and inertia) as a multiple of its default.
        object_kinds: (M,) the `ObjectTaskKind` of each object.
    """

    torso_com_offset: FloatArray
    encoder_bias: FloatArray
    default_joint_offset: FloatArray
    stiffness_scale: FloatArray
    damping_scale: FloatArray
    robot_static_friction: FloatArray
    robot_dynamic_friction: FloatArray
    robot_friction: FloatArray
    robot_restitution: FloatArray
    object_static_friction: FloatArray
    object_dynamic_friction: FloatArray
    object_friction: FloatArray
    object_restitution: FloatArray
    object_mass_scale: FloatArray
    object_kinds: tuple[str, ...]

    @property
    def num_worlds(self) -> int:
        """N."""
        return int(self.torso_com_offset.shape[0])


def sample(
    config: RandomizationConfig,
    rng: np.random.Generator,
    n_worlds: int,
    *,
    n_robot_geoms: int,
    object_kinds: Sequence[str] = (),
) -> RandomizationSample:
    """Draw the randomization of ``n_worlds`` worlds.

    Every quantity is drawn independently per world (and per joint, geom or object where it has
    that axis), in a fixed order, so one generator state gives one sample.

    Args:
        config: the ranges.
        rng: the generator (advanced).
        n_worlds: N, >= 1.
        n_robot_geoms: G, the robot geoms that get a material (`RandomizationTargets.n_robot_geoms`).
        object_kinds: the `ObjectTaskKind` of each randomized movable object (`object_task_kind`
            of the skill that handles it), in the targets' object order.
    """
    if isinstance(n_worlds, bool) or not isinstance(n_worlds, int) or n_worlds < 1:
        raise ValueError(f"n_worlds: must be an integer >= 1, got {n_worlds!r}")
    if isinstance(n_robot_geoms, bool) or not isinstance(n_robot_geoms, int) or n_robot_geoms < 0:
        raise ValueError(f"n_robot_geoms: must be an integer >= 0, got {n_robot_geoms!r}")
    kinds = tuple(object_kinds)
    object_ranges = [config.object_friction.for_kind(k) for k in kinds]
    n, J, G, M = n_worlds, g1.NUM_JOINTS, n_robot_geoms, len(kinds)
    com = np.concatenate([config.torso_com_offset_x.draw(rng, (n, 1)), config.torso_com_offset_yz.draw(rng, (n, 2))], axis=1)
    encoder = config.encoder_bias.draw(rng, (n, J))
    default_offset = config.default_joint_offset.draw(rng, (n, J))
    stiffness = config.joint_gain_scale.draw(rng, (n, J))
    damping = config.joint_gain_scale.draw(rng, (n, J))
    robot_static = config.robot_friction.static.draw(rng, (n, G))
    robot_dynamic = config.robot_friction.dynamic.draw(rng, (n, G))
    robot_restitution = config.robot_restitution.draw(rng, (n, G))
    object_static = np.empty((n, M))
    object_dynamic = np.empty((n, M))
    for m, ranges in enumerate(object_ranges):
        object_static[:, m] = ranges.static.draw(rng, (n,))
        object_dynamic[:, m] = ranges.dynamic.draw(rng, (n,))
    object_restitution = config.object_restitution.draw(rng, (n, M))
    mass_scale = config.object_mass_scale.draw(rng, (n, M))
    return RandomizationSample(
        torso_com_offset=com,
        encoder_bias=encoder,
        default_joint_offset=default_offset,
        stiffness_scale=stiffness,
        damping_scale=damping,
        robot_static_friction=robot_static,
        robot_dynamic_friction=robot_dynamic,
        robot_friction=combine_friction(robot_static, robot_dynamic, config.friction_combination),
        robot_restitution=robot_restitution,
        object_static_friction=object_static,
        object_dynamic_friction=object_dynamic,
        object_friction=combine_friction(object_static, object_dynamic, config.friction_combination),
        object_restitution=object_restitution,
        object_mass_scale=mass_scale,
        object_kinds=kinds,
    )


# ---------------------------------------------------------------- writing one world into a MuJoCo model


@dataclass(frozen=True)
class RandomizationTargets:
    """Where the randomization writes in one MuJoCo model, and that model's defaults.

    Read once, from the model as `build_mujoco_model` made it: `apply_to_mujoco` writes
    ``default * scale`` and ``default + offset`` from these, never from the model's current values.

    Attributes:
        torso_body: the torso's body id.
        actuators: (29,) the actuator id of each canonical joint (actuators are named as the joint
            without ``_joint``).
        robot_geoms: (G,) the geoms of the robot (every geom on a body under the pelvis).
        object_names: (M,) the randomized movable objects (body and free joint share the name).
        object_bodies: (M,) their body ids.
        object_geoms: per object, the ids of its geoms.
        base_qvel_address: the pelvis free joint's first velocity index (its linear world velocity).
        torso_ipos: (3,) the torso's default centre of mass in its body frame, m.
        kp: (29,) default PD stiffness of each canonical joint's actuator, N m/rad.
        kd: (29,) default PD damping, N m s/rad.
        object_mass: (M,) default masses, kg.
        object_inertia: (M, 3) default principal inertias, kg m^2.
        robot_timeconst: (G,) the robot geoms' default ``solref[0]``, s.
        object_timeconst: per object, (geoms,) its geoms' default ``solref[0]``, s.
    """

    torso_body: int
    actuators: IntArray
    robot_geoms: IntArray
    object_names: tuple[str, ...]
    object_bodies: IntArray
    object_geoms: tuple[IntArray, ...]
    base_qvel_address: int
    torso_ipos: FloatArray
    kp: FloatArray
    kd: FloatArray
    object_mass: FloatArray
    object_inertia: FloatArray
    robot_timeconst: FloatArray
    object_timeconst: tuple[FloatArray, ...]

    @property
    def n_robot_geoms(self) -> int:
        """G."""
        return int(self.robot_geoms.shape[0])

    @classmethod
    def from_model(
        cls,
        model: mujoco.MjModel,
        object_names: Sequence[str] = (),
        *,
        torso_body: str = g1.TORSO_BODY,
        base_body: str = g1.BASE_BODY,
        base_joint: str = BASE_JOINT,
    ) -> RandomizationTargets:
        """Find the targets by name in a model built by `build_mujoco_model` and record its defaults.

        Args:
            model: the model, as built (not yet randomized).
            object_names: the movable objects to randomize (their body names; the scene's object names).
            torso_body: the body whose centre of mass moves.
            base_body: the root of the robot's tree (its geoms and its descendants' are the robot's).
            base_joint: the pelvis free joint.
        """
        import mujoco

        def find(kind: mujoco.mjtObj, name: str, what: str) -> int:
            i = mujoco.mj_name2id(model, kind, name)
            if i < 0:
                raise ValueError(f"{what}: no {name!r} in the model")
            return int(i)

        torso = find(mujoco.mjtObj.mjOBJ_BODY, torso_body, "torso_body")
        base = find(mujoco.mjtObj.mjOBJ_BODY, base_body, "base_body")
        actuators = np.array(
            [find(mujoco.mjtObj.mjOBJ_ACTUATOR, j.removesuffix("_joint"), "actuators") for j in g1.JOINT_NAMES], dtype=np.intp
        )
        robot_geoms = np.flatnonzero(model.body_rootid[model.geom_bodyid] == base).astype(np.intp)
        bodies = np.array([find(mujoco.mjtObj.mjOBJ_BODY, name, "object_names") for name in object_names], dtype=np.intp)
        for name, body in zip(object_names, bodies, strict=True):
            joint = model.body_jntadr[body]
            free = model.body_jntnum[body] == 1 and model.jnt_type[joint] == mujoco.mjtJoint.mjJNT_FREE
            if not free or model.body_rootid[body] == base:
                raise ValueError(
                    f"object_names: {name!r} is not a movable object (a body of its own with a free joint, not the robot's)"
                )
        object_geoms = tuple(np.flatnonzero(model.geom_bodyid == body).astype(np.intp) for body in bodies)
        base_joint_id = find(mujoco.mjtObj.mjOBJ_JOINT, base_joint, "base_joint")
        bias = model.actuator_biasprm[actuators]
        return cls(
            torso_body=torso,
            actuators=actuators,
            robot_geoms=robot_geoms,
            object_names=tuple(object_names),
            object_bodies=bodies,
            object_geoms=object_geoms,
            base_qvel_address=int(model.jnt_dofadr[base_joint_id]),
            torso_ipos=model.body_ipos[torso].copy(),
            kp=model.actuator_gainprm[actuators, 0].copy(),
            kd=-bias[:, 2].copy(),
            object_mass=model.body_mass[bodies].copy(),
            object_inertia=model.body_inertia[bodies].copy(),
            robot_timeconst=model.geom_solref[robot_geoms, 0].copy(),
            object_timeconst=tuple(model.geom_solref[g, 0].copy() for g in object_geoms),
        )


def apply_to_mujoco(
    model: mujoco.MjModel,
    randomization: RandomizationSample,
    world: int,
    targets: RandomizationTargets,
    *,
    recompute_constants: bool = True,
) -> None:
    """Write world ``world``'s draw into ``model`` (in place), from the defaults in ``targets``.

    What it writes, and nothing else:

    - ``body_ipos`` of the torso: default + `RandomizationSample.torso_com_offset`.
    - ``actuator_gainprm[:, 0]`` and ``actuator_biasprm[:, 1]`` (stiffness ``kp`` and ``-kp`` of a
      position actuator) and ``actuator_biasprm[:, 2]`` (``-kd``): the defaults times the scales.
    - ``geom_friction[:, 0]`` (sliding) of the robot's and the objects' geoms; the torsional and
      rolling coefficients keep their values.
    - ``geom_solref[:, 1]``, the contact damping ratio of those geoms, from their restitution
      (`restitution_to_dampratio`); ``solref[0]`` keeps its default.
    - ``geom_priority``: robot geoms `ROBOT_GEOM_PRIORITY`, object geoms `OBJECT_GEOM_PRIORITY` (the
      floor and the static props keep 0). MuJoCo takes the friction and solref of a contact from the
      geom of higher priority (of equal priorities, the larger friction): without this the floor's
      0.8 would override every lower draw, the object's slipperiness included.
    - ``body_mass`` and ``body_inertia`` of each object: default times the mass scale.
    - With ``recompute_constants``, ``mujoco.mj_setConst``, which updates what MuJoCo derives from
      masses (``body_subtreemass``, ``body_invweight0``, ``dof_invweight0``, ``dof_M0``, ...).

    The encoder bias and the default joint offsets are not model fields: the env applies them.

    Args:
        model: a model built by `build_mujoco_model`, the one ``targets`` was read from (or a copy).
        randomization: the draw.
        world: which of its worlds, in [0, N).
        targets: where to write and the defaults.
        recompute_constants: run ``mj_setConst`` afterwards (needs a scratch `MjData`).
    """
    import mujoco

    s, t = randomization, targets
    if isinstance(world, bool) or not isinstance(world, int | np.integer) or not 0 <= world < s.num_worlds:
        raise ValueError(f"world: must be an integer in [0, {s.num_worlds}), got {world!r}")
    if s.robot_friction.shape[1] != t.n_robot_geoms:
        raise ValueError(
            f"randomization.robot_friction: drawn for {s.robot_friction.shape[1]} robot geoms, the model has {t.n_robot_geoms}"
        )
    if len(s.object_kinds) != len(t.object_names):
        raise ValueError(
            f"randomization.object_kinds: drawn for {len(s.object_kinds)} objects, the targets have {len(t.object_names)}"
        )
    w = int(world)
    model.body_ipos[t.torso_body] = t.torso_ipos + s.torso_com_offset[w]
    kp = t.kp * s.stiffness_scale[w]
    model.actuator_gainprm[t.actuators, 0] = kp
    model.actuator_biasprm[t.actuators, 1] = -kp
    model.actuator_biasprm[t.actuators, 2] = -t.kd * s.damping_scale[w]
    g = t.robot_geoms
    model.geom_friction[g, 0] = s.robot_friction[w]
    model.geom_solref[g, 0] = t.robot_timeconst
    model.geom_solref[g, 1] = restitution_to_dampratio(s.robot_restitution[w])
    model.geom_priority[g] = ROBOT_GEOM_PRIORITY
    for m, (body, geoms) in enumerate(zip(t.object_bodies, t.object_geoms, strict=True)):
        model.geom_friction[geoms, 0] = s.object_friction[w, m]
        model.geom_solref[geoms, 0] = t.object_timeconst[m]
        model.geom_solref[geoms, 1] = restitution_to_dampratio(s.object_restitution[w, m])
        model.geom_priority[geoms] = OBJECT_GEOM_PRIORITY
        model.body_mass[body] = t.object_mass[m] * s.object_mass_scale[w, m]
        model.body_inertia[body] = t.object_inertia[m] * s.object_mass_scale[w, m]
    if recompute_constants:
        mujoco.mj_setConst(model, mujoco.MjData(model))


# ---------------------------------------------------------------- pushes


@dataclass(frozen=True)
class PushSchedule:
    """When each world is pushed next.

    Attributes:
        next_push_time_s: (N,) the time of each world's next push, s (on the clock ``push_step`` is given).
    """

    next_push_time_s: FloatArray


@dataclass(frozen=True)
class PushStep:
    """What `push_step` decided at one tick.

    Attributes:
        schedule: the schedule after this tick (pushed worlds rescheduled).
        pushed: (N,) bool, the worlds pushed at this tick.
        velocity: (N, 3) the world-frame linear velocity to add to each pelvis, m/s (zero where not pushed).
    """

    schedule: PushSchedule
    pushed: NDArray[np.bool_]
    velocity: FloatArray


def _times(time_s: FloatArray | float, n: int) -> FloatArray:
    t = np.broadcast_to(np.asarray(time_s, dtype=np.float64), (n,))
    if not np.all(np.isfinite(t)):
        raise ValueError(f"time_s: must be finite, got {time_s!r}")
    return t


def start_push_schedule(
    config: RandomizationConfig, rng: np.random.Generator, n_worlds: int, time_s: FloatArray | float = 0.0
) -> PushSchedule:
    """Each world's first push, one `RandomizationConfig.push_interval_s` after ``time_s``.

    Args:
        config: the ranges.
        rng: the generator (advanced by N draws).
        n_worlds: N, >= 1.
        time_s: () or (N,) the current time, s.
    """
    if isinstance(n_worlds, bool) or not isinstance(n_worlds, int) or n_worlds < 1:
        raise ValueError(f"n_worlds: must be an integer >= 1, got {n_worlds!r}")
    return PushSchedule(next_push_time_s=_times(time_s, n_worlds) + config.push_interval_s.draw(rng, (n_worlds,)))


def restart_pushes(
    config: RandomizationConfig,
    schedule: PushSchedule,
    worlds: NDArray[np.bool_],
    rng: np.random.Generator,
    time_s: FloatArray | float,
) -> PushSchedule:
    """The schedule with the ``worlds`` (reset ones) given a new first push after ``time_s``.

    Draws for every world (N draws), whichever are reset, so the generator advances alike.

    Args:
        config: the ranges.
        schedule: the current schedule.
        worlds: (N,) bool, the worlds to restart.
        rng: the generator (advanced).
        time_s: () or (N,) their current time, s.
    """
    n = schedule.next_push_time_s.shape[0]
    mask = np.broadcast_to(np.asarray(worlds, dtype=bool), (n,))
    fresh = _times(time_s, n) + config.push_interval_s.draw(rng, (n,))
    return PushSchedule(next_push_time_s=np.where(mask, fresh, schedule.next_push_time_s))


def push_step(
    config: RandomizationConfig, schedule: PushSchedule, time_s: FloatArray | float, rng: np.random.Generator
) -> PushStep:
    """Push the worlds whose push is due at ``time_s`` and schedule their next one.

    A world whose ``next_push_time_s <= time_s`` gets a velocity of ``(U_xy, U_xy, U_z)`` and its next
    push one interval after ``time_s``. The generator draws for every world each call (N x 4 numbers),
    pushed or not: the result is a function of ``(schedule, time_s)`` and the generator's state.

    Args:
        config: the ranges.
        schedule: the current schedule.
        time_s: () or (N,) the current time, s.
        rng: the generator (advanced).
    """
    n = schedule.next_push_time_s.shape[0]
    t = _times(time_s, n)
    xy = config.push_velocity_xy.draw(rng, (n, 2))
    z = config.push_velocity_z.draw(rng, (n, 1))
    interval = config.push_interval_s.draw(rng, (n,))
    pushed = schedule.next_push_time_s <= t
    velocity = np.where(pushed[:, None], np.concatenate([xy, z], axis=1), 0.0)
    next_time = np.where(pushed, t + interval, schedule.next_push_time_s)
    return PushStep(schedule=PushSchedule(next_push_time_s=next_time), pushed=pushed, velocity=velocity)


def apply_push(data: mujoco.MjData, targets: RandomizationTargets, velocity: FloatArray) -> None:
    """Add a (3,) world-frame linear velocity (m/s) to the pelvis free joint of ``data`` (in place).

    MuJoCo's free joint velocity is linear (world frame) then angular (body frame); the push
    changes the first three.
    """
    v = np.asarray(velocity, dtype=np.float64)
    if v.shape != (3,):
        raise ValueError(f"velocity: expected shape (3,), got {v.shape}")
    a = targets.base_qvel_address
    data.qvel[a : a + 3] += v
