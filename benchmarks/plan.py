"""`oc-drake bench plan`: CF-Gen plan times per meta-skill, from a standing robot.

Figures per skill, over the first ``scenes`` random scenarios (`oc_drake.planning.scenarios`):
``p50_ms`` and ``p95_ms`` of a full ``CfGen.plan`` (the planner is built beforehand, as in the
diagram, so program construction is not timed), ``ik_solves`` (mean Drake IK solves per plan)
and ``ik_ms`` (mean time inside SNOPT per plan). ``single_ik_ms``: one warm-started keyframe
solve (feet and both hands, the grasp of a box 0.4 m ahead), the baseline measured in the same
run; ``ratio`` = carry-box ``p95_ms / single_ik_ms``. ``p50_cpu_ms``, ``p95_cpu_ms``: the same
percentiles in this thread's CPU time (``time.thread_time``): on a machine shared with other work a
niced process waits for a core, and the wall-clock figures then say more about the scheduler than
about the planner (the goal is still judged on ``p95_ms``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from oc_drake.kinematics import standing_base_height
from oc_drake.models import g1
from oc_drake.planning.cfgen import SKILLS, CfGen, object_states_from_scene, robot_state_from_scene
from oc_drake.planning.ik import HandTarget, KeyframeSolver, KeyframeTargets
from oc_drake.planning.locomotion import feet_positions
from oc_drake.planning.scenarios import random_scenario
from oc_drake.reference import Keyframe

GOAL_CARRY_P95_MS = 20.0


def _single_ik_ms(repeat: int) -> float:
    solver = KeyframeSolver()
    q0 = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    start = Keyframe(np.array([0.0, 0.0, standing_base_height(q0)]), np.array([1.0, 0, 0, 0]), q0)
    left, right = feet_positions(start)
    targets = KeyframeTargets(
        np.zeros(2), 0.0, left, right, np.zeros(2),
        hands=(HandTarget(np.array([0.38, 0.165, 0.45]), np.array([0.0, -1.0, 0.0])), HandTarget(np.array([0.38, -0.165, 0.45]), np.array([0.0, 1.0, 0.0]))),
    )  # fmt: skip
    warm = solver.solve(targets, start, skill="bench", phase="grasp")
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        solver.solve(targets, warm, skill="bench", phase="grasp")
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def run(*, repeat: int = 15, scenes: int | None = None) -> dict[str, Any]:
    """Measure the figures (see the module docstring); ``repeat`` sets the scenes per skill (default 15)."""
    n = scenes if scenes is not None else repeat
    single = _single_ik_ms(max(5, repeat))
    skills: dict[str, Any] = {}
    for skill in SKILLS:
        times, cpu, solves, ik_ms, failures = [], [], [], [], 0
        for seed in range(n):
            scene, goal = random_scenario(skill, seed)
            planner = CfGen(scene)
            robot, objects = robot_state_from_scene(scene), object_states_from_scene(scene)
            before_solves, before_s = planner.ik.stats.solves, planner.ik.stats.seconds
            t, c = time.perf_counter(), time.thread_time()
            try:
                planner.plan(robot, objects, goal)
            except Exception:  # noqa: BLE001 - counted and reported, the benchmark goes on
                failures += 1
                continue
            times.append(time.perf_counter() - t)
            cpu.append(time.thread_time() - c)
            solves.append(planner.ik.stats.solves - before_solves)
            ik_ms.append((planner.ik.stats.seconds - before_s) * 1e3)
        skills[skill] = {
            "p50_ms": round(float(np.percentile(times, 50) * 1e3), 1) if times else None,
            "p95_ms": round(float(np.percentile(times, 95) * 1e3), 1) if times else None,
            "p50_cpu_ms": round(float(np.percentile(cpu, 50) * 1e3), 1) if cpu else None,
            "p95_cpu_ms": round(float(np.percentile(cpu, 95) * 1e3), 1) if cpu else None,
            "ik_solves": round(float(np.mean(solves)), 1) if solves else None,
            "ik_ms": round(float(np.mean(ik_ms)), 1) if ik_ms else None,
            "plans": len(times),
            "failures": failures,
        }
    carry = skills["carry-box"]["p95_ms"]
    return {
        "benchmark": "plan",
        "skills": skills,
        "single_ik_ms": round(single, 2),
        "baseline": "one warm-started keyframe IK solve (feet + both hands), SNOPT, at most 20 iterations",
        "ratio": round(carry / single, 1) if carry else None,
        "goal_carry_p95_ms": GOAL_CARRY_P95_MS,
        "meets_goal": bool(carry is not None and carry <= GOAL_CARRY_P95_MS),
    }
