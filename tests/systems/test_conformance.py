"""One conformance test for every LeafSystem of the project, in the diagrams it runs in.

For each system:

- **port contract**: its input and output ports are exactly those its docstring's
  ``.. pydrake_system::`` block lists, in that order, and no output depends directly on an input
  (every loop in the diagram is broken by state), but for the stateless readers of the plant's
  outputs;
- **hold**: each output changes only at multiples of the system's period (50 Hz, or the 200 Hz
  physics step for what the physics-rate servo and the plant readers produce), and at least one
  output does change over the run, so the check is not vacuous;
- **reset**: running, resetting the context from a clone of the initial one, and running again
  gives the very same outputs at every sample.

A new LeafSystem goes into `SYSTEMS` with the loop it lives in; `test_every_leaf_system_is_covered`
fails until it does.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import re
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, LeafSystem, PortDataType

import oc_drake.systems
from oc_drake.planning.scenarios import random_scenario
from oc_drake.tasks.stages import single_skill_task
from oc_drake.timing import CONTROL_PERIOD_S, PHYSICS_TIME_STEP_S

RUN_S = 0.2
"""Simulated time of each run, s (ten control ticks; the kinematic loop's runs are longer)."""
DISTURB_AT_S = 5 * CONTROL_PERIOD_S
"""When the kinematic loop's box is pushed away, s (a control tick)."""
SAMPLE_S = PHYSICS_TIME_STEP_S / 4
"""Outputs are sampled at odd multiples of this, so no sample falls on an update time."""

FAST = PHYSICS_TIME_STEP_S
SLOW = CONTROL_PERIOD_S


@dataclasses.dataclass(frozen=True)
class Spec:
    loop: str
    """The loop it runs in."""
    periods: dict[str, float] = dataclasses.field(default_factory=dict)
    """Output port -> its hold period, where it is not 50 Hz."""
    reader: bool = False
    """A stateless reader of the plant's state outputs: its outputs feed through (the plant's own state breaks the loop)."""


SYSTEMS: dict[str, Spec] = {
    "CfGenSystem": Spec("kinematic"),
    "ContactFlowSampler": Spec("kinematic"),
    "FailureMonitorSystem": Spec("kinematic"),
    "KinematicExecutor": Spec("kinematic"),
    "RobotStateSystem": Spec("assisted", {"robot": FAST}, reader=True),
    "ObjectStatesSystem": Spec("assisted", {"objects": FAST}, reader=True),
    "AssistedExecutor": Spec("assisted", {"desired_state": FAST, "pelvis_wrench": FAST, "assist": FAST}),
    "PolicyExecutor": Spec("policy"),
    "PelvisAssist": Spec("policy_assist", {"assist": FAST, "pelvis_wrench": FAST}),
    "StandingControllerSystem": Spec("standing"),
    "RollingResistance": Spec("assisted_ball", {"forces": FAST}, reader=True),
}
"""Every LeafSystem but `McapLogger`: it has no outputs, and its reset is refused by design (its own test checks that)."""
NOT_HERE = {"McapLogger", "AssistServo"}
"""`McapLogger` (see `SYSTEMS`) and `AssistServo`, the base that `AssistedExecutor` and `PelvisAssist` share (no ports of its own)."""


def _leaf_system_classes() -> dict[str, type]:
    found: dict[str, type] = {}
    for info in pkgutil.iter_modules(oc_drake.systems.__path__):
        module = importlib.import_module(f"oc_drake.systems.{info.name}")
        for name, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, LeafSystem) and cls.__module__ == module.__name__:
                found[name] = cls
    return found


def test_every_leaf_system_is_covered():
    assert set(_leaf_system_classes()) == set(SYSTEMS) | NOT_HERE


def _docstring_ports(cls: type) -> tuple[list[str], list[str]]:
    """The input and output port names listed in ``cls``'s ``.. pydrake_system::`` block."""
    doc = inspect.getdoc(cls) or ""
    match = re.search(r"\.\. pydrake_system::\n(.*?)(?:\n\S|\Z)", doc, re.S)
    assert match, f"{cls.__name__}: no pydrake_system block in its docstring"
    block = match.group(1)
    lists: dict[str, list[str]] = {"input_ports": [], "output_ports": []}
    current = None
    for line in block.splitlines():
        stripped = line.strip()
        if stripped.rstrip(":") in lists:
            current = stripped.rstrip(":")
        elif stripped.startswith("- ") and current is not None:
            lists[current].append(stripped[2:].strip())
        elif stripped and not stripped.startswith("name:"):
            current = None
    return lists["input_ports"], lists["output_ports"]


# ---- the loops ---------------------------------------------------------------------------------


@dataclasses.dataclass
class Loop:
    diagram: Diagram
    simulator: Simulator
    initial: Any
    """A clone of the initialized root context."""
    run_s: float = RUN_S
    disturb: Callable[[Any], None] | None = None
    """Applied to the root context at `DISTURB_AT_S` (an update time), so that the planner and the monitor have something to do."""


def _kinematic() -> Loop:
    """Carry-box with the box already at its target: CF-Gen stands by until the box is pushed away at `DISTURB_AT_S`."""
    from oc_drake.disturb import set_object_pose
    from oc_drake.systems.closed_loop import build_kinematic_loop

    scene, goal = random_scenario("carry-box", 0)
    goal = dataclasses.replace(goal, position=np.array(scene.object(goal.object).pose.position[:2]))
    built = build_kinematic_loop(scene, single_skill_task(goal))
    loop = _loop(built.diagram)

    def push_the_box(context: Any) -> None:
        pose = built.executor.objects_output.Eval(built.executor.GetMyContextFromRoot(context)).pose(goal.object).copy()
        pose[0] += 0.5  # the task is undone (CF-Gen plans again) and the box is off the plan (the monitor sees it)
        set_object_pose(built, context, goal.object, pose)

    loop.disturb = push_the_box
    return loop


def _physical(kind: str, tmp_path_factory) -> Loop:  # type: ignore[no-untyped-def]
    from oc_drake.systems.closed_loop import build_assisted_loop, build_policy_loop

    scene, goal = random_scenario("carry-box", 0)
    task = single_skill_task(goal)
    if kind in ("policy", "policy_assist"):
        from oc_drake.policy.model import random_checkpoint

        checkpoint = random_checkpoint(tmp_path_factory.mktemp("policy") / "random.onnx")
        built = build_policy_loop(scene, task, checkpoint=checkpoint, assist_scale=0.5 if kind == "policy_assist" else 0.0)
    elif kind == "assisted_ball":
        scene, goal = random_scenario("kick-ball", 0)
        built = build_assisted_loop(scene, single_skill_task(goal))
    else:
        built = build_assisted_loop(scene, task)
    loop = _loop(built.diagram, lambda ctx: built.scene.set_initial_state(built.scene.plant.GetMyContextFromRoot(ctx)))
    if kind == "assisted_ball":

        def roll_the_ball(context: Any) -> None:  # so that the floor's rolling resistance has something to resist
            from pydrake.multibody.math import SpatialVelocity

            plant = built.scene.plant
            (name,) = [o.name for o in scene.movable_objects if o.kind == "ball"]
            plant.SetFreeBodySpatialVelocity(
                plant.GetMyMutableContextFromRoot(context), built.scene.objects[name], SpatialVelocity([0, 5.0, 0], [0.5, 0, 0])
            )

        loop.disturb = roll_the_ball
    return loop


def _standing() -> Loop:
    from oc_drake.models.drake_builder import build_drake_scene
    from oc_drake.models.scene import default_scene
    from oc_drake.state import RobotState
    from oc_drake.systems.standing_controller import StandingControllerSystem

    spec = default_scene()
    scene = build_drake_scene(spec)
    pose = spec.robot.base_pose()
    initial = RobotState.standing(spec.robot.joint_vector(), np.array(pose.position), np.array(pose.quaternion))
    controller = scene.builder.AddSystem(StandingControllerSystem(plant=scene.plant, robot=scene.robot, initial_state=initial))
    scene.builder.Connect(scene.plant.get_state_output_port(), controller.plant_state_input)
    scene.builder.Connect(controller.desired_state_output, scene.plant.get_desired_state_input_port(scene.robot))
    diagram = scene.builder.Build()
    return _loop(diagram, lambda ctx: scene.set_initial_state(scene.plant.GetMyContextFromRoot(ctx)))


def _loop(diagram: Diagram, set_initial: Callable[[Any], None] | None = None) -> Loop:
    simulator = Simulator(diagram)
    if set_initial is not None:
        set_initial(simulator.get_mutable_context())
    initial = simulator.get_context().Clone()
    return Loop(diagram, simulator, initial)


@pytest.fixture(scope="module")
def loops(tmp_path_factory):
    built: dict[str, Loop] = {}

    def get(kind: str) -> Loop:
        if kind not in built:
            if kind == "kinematic":
                built[kind] = _kinematic()
            elif kind == "standing":
                built[kind] = _standing()
            else:
                built[kind] = _physical(kind, tmp_path_factory)
        return built[kind]

    return get


# ---- sampling ----------------------------------------------------------------------------------


def _flat(value: Any, memo: dict[int, tuple] | None = None) -> tuple:
    """A hashable, exactly comparable form of an output value (numbers, arrays, dataclasses, Drake values).

    ``memo`` keeps the form of large immutable payloads (a `Plan`) by identity within one run.
    """
    if memo is not None and hasattr(value, "reference"):
        key = id(value)
        if key not in memo:
            memo[key] = _flat(value)
        return memo[key]
    if value is None or isinstance(value, str | bool | int | float):
        return (value,)
    if isinstance(value, np.ndarray):
        return (value.shape, value.dtype.str, np.ascontiguousarray(value).tobytes())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value).__name__,) + tuple(_flat(getattr(value, f.name)) for f in dataclasses.fields(value))
    if isinstance(value, list | tuple):
        return tuple(_flat(v) for v in value)
    for attr in ("get_value", "value", "GetAsMatrix4"):  # BasicVector, AbstractValue, RigidTransform
        if hasattr(value, attr):
            return _flat(np.asarray(getattr(value, attr)()) if attr != "get_value" else getattr(value, attr)())
    if hasattr(value, "F_Bq_W"):  # ExternallyAppliedSpatialForce
        return (int(value.body_index), _flat(np.asarray(value.p_BoBq_B)), _flat(value.F_Bq_W.get_coeffs()))
    if hasattr(value, "get_coeffs"):
        return _flat(value.get_coeffs())
    if hasattr(value, "reference"):  # a Plan-like object with fields
        return _flat(vars(value))
    if isinstance(value, dict):
        return tuple((k, _flat(v)) for k, v in sorted(value.items()))
    raise TypeError(f"cannot compare an output of type {type(value).__name__}")


def _system(diagram: Diagram, class_name: str) -> LeafSystem:
    matches = [s for s in diagram.GetSystems() if type(s).__name__ == class_name]
    assert len(matches) == 1, f"{class_name}: {len(matches)} instances in the diagram"
    return matches[0]


def _run(loop: Loop, system: LeafSystem) -> list[tuple[float, dict[str, tuple]]]:
    """(time, port name -> value) at every sample of one run from the initial context."""
    sim = loop.simulator
    sim.get_mutable_context().SetTimeStateAndParametersFrom(loop.initial)
    sim.Initialize()
    samples = []
    memo: dict[int, tuple] = {}
    disturb = loop.disturb
    for i in range(int(round(loop.run_s / SAMPLE_S / 2))):
        t = (2 * i + 1) * SAMPLE_S
        if disturb is not None and t > DISTURB_AT_S:
            sim.AdvanceTo(DISTURB_AT_S)
            disturb(sim.get_mutable_context())
            disturb = None
        sim.AdvanceTo(t)
        ctx = system.GetMyContextFromRoot(sim.get_context())
        outputs = {
            system.get_output_port(k).get_name(): _flat(system.get_output_port(k).Eval(ctx), memo)
            for k in range(system.num_output_ports())
        }
        samples.append((t, outputs))
    return samples


@pytest.fixture(scope="module")
def runs(loops):
    cache: dict[str, tuple[list, list]] = {}

    def get(class_name: str) -> tuple[LeafSystem, list, list]:
        loop = loops(SYSTEMS[class_name].loop)
        system = _system(loop.diagram, class_name)
        if class_name not in cache:
            cache[class_name] = (_run(loop, system), _run(loop, system))
        return (system, *cache[class_name])

    return get


# ---- the checks --------------------------------------------------------------------------------


@pytest.mark.parametrize("class_name", list(SYSTEMS))
def test_port_contract(class_name, loops):
    system = _system(loops(SYSTEMS[class_name].loop).diagram, class_name)
    inputs, outputs = _docstring_ports(type(system))
    assert [system.get_input_port(i).get_name() for i in range(system.num_input_ports())] == inputs
    assert [system.get_output_port(i).get_name() for i in range(system.num_output_ports())] == outputs
    assert system.HasAnyDirectFeedthrough() == SYSTEMS[class_name].reader, f"{class_name}: direct feedthrough"
    for i in range(system.num_output_ports()):
        port = system.get_output_port(i)
        if port.get_data_type() == PortDataType.kVectorValued:
            assert port.size() > 0


@pytest.mark.parametrize("class_name", list(SYSTEMS))
def test_outputs_hold_between_updates(class_name, runs):
    system, samples, _ = runs(class_name)
    periods = SYSTEMS[class_name].periods
    changed = False
    for k in range(system.num_output_ports()):
        name = system.get_output_port(k).get_name()
        period = periods.get(name, SLOW)
        by_window: dict[int, set] = {}
        for t, outputs in samples:
            by_window.setdefault(int(t // period), set()).add(outputs[name])
        held = {w: len(v) for w, v in by_window.items()}
        assert all(n == 1 for n in held.values()), f"{class_name}.{name} changes within a {period * 1e3:.0f} ms period"
        changed |= len({outputs[name] for _, outputs in samples}) > 1
    assert changed, f"{class_name}: no output changed during the run, so the hold check shows nothing"


@pytest.mark.parametrize("class_name", list(SYSTEMS))
def test_reset_from_a_cloned_context_repeats_the_run(class_name, runs):
    _, first, second = runs(class_name)
    assert len(first) == len(second)
    for (t, a), (_, b) in zip(first, second, strict=True):
        assert a == b, f"{class_name}: outputs differ at t = {t:.5f} s after a reset"
