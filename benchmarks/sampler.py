"""`oc-drake bench sampler`: the 50 Hz contact-flow and observation path, one env and a batch.

Figures:
- ``per_tick_us``: one env, one control tick: sample the contact flow from a packed plan,
  build the observation frame, push it into the history, assemble the policy vector.
- ``per_env_batched_us``: the same for a batch of 1024 envs, divided by 1024.
- ``baseline_us``: one numpy matmul that rotates the 55 sampled target vectors of one flow
  into the torso-yaw frame (``(55, 3) @ (3, 3)``): the least numpy work a flow sample needs,
  measured in the same run so the ratio is comparable across machines and loads.
- ``ratio``: ``per_tick_us / baseline_us``.
- ``per_tick_cpu_us``, ``per_env_batched_cpu_us``: the same two figures in this thread's CPU time
  (``time.thread_time``). On a machine shared with other work a niced process waits for a core,
  and the wait counts in the wall-clock figures only; the goals are judged on those.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.timing import median_us
from oc_drake.contact_flow import FlowTargets, sample_flow_vector
from oc_drake.models import g1
from oc_drake.observation import (
    ObjectPose,
    body_poses_from_state,
    frame_observation,
    initial_history,
    policy_observation,
    push_history,
)
from oc_drake.reference import Keyframe, Phase, build_reference
from oc_drake.spatial import yaw_quaternion
from oc_drake.state import RobotState

GOAL_PER_TICK_US = 100.0
GOAL_PER_ENV_BATCHED_US = 5.0
BATCH = 1024


def _setup(batch: int | None):
    q0 = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    start = Keyframe(np.array([0.0, 0.0, 0.757]), yaw_quaternion(0.0), q0)
    mid = Keyframe(np.array([1.0, 0.3, 0.70]), yaw_quaternion(0.6), q0 + 0.2)
    ref = build_reference(start, [Phase("walk", mid, (False, False, True, True)), Phase("back", start, (True, True, True, True))])
    rng = np.random.default_rng(0)
    n = 1 if batch is None else batch
    state = RobotState(
        base_position=np.tile([0.1, 0.0, 0.75], (n, 1)),
        base_quaternion=np.tile(yaw_quaternion(0.2), (n, 1)),
        base_linear_velocity=rng.normal(size=(n, 3)),
        base_angular_velocity=rng.normal(size=(n, 3)),
        joint_positions=q0 + rng.uniform(-0.1, 0.1, (n, 29)),
        joint_velocities=rng.normal(size=(n, 29)),
    )
    obj = ObjectPose(np.tile([0.8, 0.0, 0.15], (n, 1)), np.tile(yaw_quaternion(0.1), (n, 1)), np.full((n, 3), 0.15), np.ones(n))
    if batch is None:
        state = RobotState(*[getattr(state, f)[0] for f in RobotState.__dataclass_fields__])
        obj = ObjectPose(obj.position[0], obj.quaternion[0], obj.half_extents[0], obj.present[0])
        targets = FlowTargets.from_reference(ref)
        ticks: Any = 40
    else:
        targets = FlowTargets.stack([ref] * batch)
        ticks = rng.integers(0, ref.num_frames, batch)
    bodies = body_poses_from_state(state)
    action = np.zeros(state.joint_positions.shape)
    history = initial_history(frame_observation(state, bodies, obj, action))
    p_WT, R_WT = bodies.torso

    def tick() -> np.ndarray:
        flow = sample_flow_vector(targets, ticks, p_WT, R_WT)
        frame = frame_observation(state, bodies, obj, action)
        return policy_observation(flow, push_history(history, frame))

    return tick


def _median_cpu_us(fn: Callable[[], object], *, repeat: int, number: int) -> float:
    """`median_us` in this thread's CPU time instead of wall-clock time."""
    fn()
    rounds = []
    for _ in range(repeat):
        start = time.thread_time()
        for _ in range(number):
            fn()
        rounds.append((time.thread_time() - start) / number)
    return float(np.median(rounds) * 1e6)


def run(*, repeat: int = 15) -> dict[str, Any]:
    """Measure the figures (see the module docstring)."""
    single = _setup(None)
    batched = _setup(BATCH)
    vectors = np.random.default_rng(1).normal(size=(55, 3))
    R = np.eye(3)
    baseline = median_us(lambda: vectors @ R, repeat=repeat, number=2000)
    per_tick = median_us(single, repeat=repeat, number=300)
    per_env = median_us(batched, repeat=max(3, repeat // 3), number=3) / BATCH
    per_tick_cpu = _median_cpu_us(single, repeat=repeat, number=300)
    per_env_cpu = _median_cpu_us(batched, repeat=max(3, repeat // 3), number=3) / BATCH
    return {
        "benchmark": "sampler",
        "per_tick_us": round(per_tick, 2),
        "per_env_batched_us": round(per_env, 3),
        "batch": BATCH,
        "baseline_us": round(baseline, 3),
        "baseline": "one numpy (55, 3) @ (3, 3) matmul: rotating one flow's target vectors",
        "ratio": round(per_tick / baseline, 2),
        "per_tick_cpu_us": round(per_tick_cpu, 2),
        "per_env_batched_cpu_us": round(per_env_cpu, 3),
        "goal_per_tick_us": GOAL_PER_TICK_US,
        "goal_per_env_batched_us": GOAL_PER_ENV_BATCHED_US,
        "meets_goals": per_tick <= GOAL_PER_TICK_US and per_env <= GOAL_PER_ENV_BATCHED_US,
    }
