"""`oc-drake bench loop`: the assisted closed loop's speed against the bare plant, in the same run.

Figures:
- ``rtf``: simulated over wall time of the assisted carry-box closed loop (random scene 0: the
  diagram `oc-drake run --executor assisted` builds, MCAP logger included), over its first
  ``duration_s`` of simulated time (the walk to the box), after the first plan.
- ``bare_plant_rtf``: the same plant and scene (robot, objects, PD actuators, 5 ms steps)
  stepped alone for the same simulated time, its PD targets fixed at the standing pose: the
  baseline, measured in the same run.
- ``overhead``: the share of the loop's wall time spent outside the plant,
  ``1 - rtf / bare_plant_rtf`` (an estimate: the walking robot's contacts differ a little from
  the standing one's).
- ``systems_ms``: each system's callback time in the loop (calls, mean, p95).

Goals: ``rtf`` at least 1.0 on one core, ``overhead`` at most 0.3. Each figure is the
median over ``repeat`` rounds.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import ConstantVectorSource

from oc_drake.models import g1
from oc_drake.models.drake_builder import build_drake_scene
from oc_drake.planning.scenarios import random_scenario
from oc_drake.systems.closed_loop import build_assisted_loop
from oc_drake.systems.profiling import timing
from oc_drake.tasks.stages import single_skill_task

GOAL_RTF = 1.0
GOAL_OVERHEAD = 0.3
DURATION_S = 4.0


def _loop_rtf(duration_s: float, log_dir: Path) -> tuple[float, dict[str, Any]]:
    scene, goal = random_scenario("carry-box", 0)
    loop = build_assisted_loop(scene, single_skill_task(goal), log_path=log_dir / "log.mcap")
    simulator = Simulator(loop.diagram)
    assert loop.scene is not None
    loop.scene.set_initial_state(loop.scene.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
    simulator.Initialize()
    simulator.AdvanceTo(0.02)  # the first plan (about 0.2 s of CF-Gen) is not the loop's steady cost
    with timing() as timer:
        start = time.perf_counter()
        simulator.AdvanceTo(0.02 + duration_s)
        wall = time.perf_counter() - start
    assert loop.logger is not None
    loop.logger.close()
    return duration_s / wall, timer.summary()


def _bare_rtf(duration_s: float) -> float:
    scene, _ = random_scenario("carry-box", 0)
    drake = build_drake_scene(scene, visual=False)
    q0 = np.asarray(scene.robot.joint_vector(), dtype=float)
    source = drake.builder.AddSystem(ConstantVectorSource(np.concatenate([q0, np.zeros(g1.NUM_JOINTS)])))
    drake.builder.Connect(source.get_output_port(), drake.plant.get_desired_state_input_port(drake.robot))
    diagram = drake.builder.Build()
    simulator = Simulator(diagram)
    drake.set_initial_state(drake.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration_s)
    return duration_s / (time.perf_counter() - start)


def run(*, repeat: int = 3, duration_s: float = DURATION_S) -> dict[str, Any]:
    """Measure the figures (see the module docstring) over ``repeat`` rounds of ``duration_s`` simulated seconds."""
    rtfs: list[float] = []
    bares: list[float] = []
    systems: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            bares.append(_bare_rtf(duration_s))
            rtf, systems = _loop_rtf(duration_s, Path(tmp))
            rtfs.append(rtf)
    rtf, bare = float(np.median(rtfs)), float(np.median(bares))
    return {
        "benchmark": "loop",
        "rtf": round(rtf, 3),
        "bare_plant_rtf": round(bare, 3),
        "overhead": round(1.0 - rtf / bare, 3),
        "ratio": round(rtf / bare, 3),
        "goal_rtf": GOAL_RTF,
        "goal_overhead": GOAL_OVERHEAD,
        "duration_s": duration_s,
        "rounds": repeat,
        "systems_ms": systems,
    }
