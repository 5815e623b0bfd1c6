"""`oc-drake demo --standing`: the G1 standing in its scene, simulated in Drake, recorded for Meshcat.

One `SceneSpec` builds the plant, the standing controller holds the knees-bent pose for a few
seconds, and the run folder receives a self-contained Meshcat replay and a summary. (`oc-drake
demo` without ``--standing`` runs the closed loop instead: `oc_drake.run`.) Stopped early, by
SIGINT, SIGTERM or an exception, it writes them for the time simulated, the summary saying
``"interrupted": true``, as `oc_drake.run.run_task` does.
"""

from __future__ import annotations

import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.analysis import Simulator
from tqdm import tqdm

from oc_drake import __version__
from oc_drake.adapters import DrakeRobotAdapter, drake_object_state
from oc_drake.models.drake_builder import build_drake_scene
from oc_drake.models.scene import SceneSpec
from oc_drake.runs import RunInterrupted, interruption, stop_on_signals, write_json, write_scene
from oc_drake.state import RobotState
from oc_drake.systems.standing_controller import StandingControllerSystem
from oc_drake.timing import CONTROL_PERIOD_S

STAND_TOLERANCE_M = 0.03
"""The robot counts as standing while its pelvis stays this close to its start height."""


@dataclass
class StandingTrace:
    """What a standing simulation recorded, one row per 50 Hz tick.

    Attributes:
        time: (T,) s.
        pelvis_position: (T, 3) m.
        object_positions: object name -> (T, 3) m.
        wall_time_s: wall-clock time the simulation took.
        interrupted_by: what stopped it before ``duration_s`` (``"SIGINT"``, ``"SIGTERM"``,
            ``"KeyboardInterrupt"``, ``"<exception type>: <message>"``), or ``None``.
        error: the exception that stopped it, or ``None``.
    """

    time: np.ndarray
    pelvis_position: np.ndarray
    object_positions: dict[str, np.ndarray]
    wall_time_s: float
    interrupted_by: str | None = None
    error: Exception | None = None


def simulate_standing(
    spec: SceneSpec,
    *,
    duration_s: float,
    meshcat: Meshcat | None = None,
    progress: bool = False,
) -> StandingTrace:
    """Simulate the G1 standing in ``spec`` for ``duration_s`` in Drake (recording to ``meshcat`` if given).

    SIGINT and SIGTERM (`oc_drake.runs.stop_on_signals`), a `KeyboardInterrupt` or an exception
    inside the simulation stop it at the tick reached; the trace says so (``interrupted_by``,
    ``error``) and holds the ticks simulated until then.
    """
    scene = build_drake_scene(spec, visual=meshcat is not None)
    builder, plant = scene.builder, scene.plant
    pose = spec.robot.base_pose()
    initial = RobotState.standing(spec.robot.joint_vector(), np.array(pose.position), np.array(pose.quaternion))
    controller = builder.AddSystem(StandingControllerSystem(plant=plant, robot=scene.robot, initial_state=initial))
    controller.set_name("standing_controller")
    builder.Connect(plant.get_state_output_port(), controller.plant_state_input)
    builder.Connect(controller.desired_state_output, plant.get_desired_state_input_port(scene.robot))
    visualizer = None
    if meshcat is not None:
        params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=1 / 30)
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene.scene_graph, meshcat, params)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyContextFromRoot(context)
    scene.set_initial_state(plant_context)
    adapter = DrakeRobotAdapter(plant, scene.robot)
    if visualizer is not None:
        visualizer.StartRecording(set_transforms_while_recording=False)
    ticks = int(round(duration_s / CONTROL_PERIOD_S))
    times, pelvis = [], []
    objects: dict[str, list[np.ndarray]] = {name: [] for name in scene.objects}

    def sample() -> None:
        times.append(context.get_time())
        pelvis.append(adapter.robot_state(plant_context).base_position)
        for name, body in scene.objects.items():
            objects[name].append(drake_object_state(plant, plant_context, body).position)

    start = time.perf_counter()
    sample()
    interrupted_by: str | None = None
    error: Exception | None = None
    with stop_on_signals() as stop:
        try:
            for k in tqdm(range(1, ticks + 1), desc="simulating", unit="tick", disable=not progress, leave=False):
                if stop.signal is not None:
                    break
                simulator.AdvanceTo(k * CONTROL_PERIOD_S)
                sample()
        except KeyboardInterrupt as e:
            interrupted_by = interruption(e)
        except Exception as e:  # inside the simulation: the trace ends here and carries it
            interrupted_by, error = interruption(e), e
    interrupted_by = interrupted_by if interrupted_by is not None else stop.signal
    wall = time.perf_counter() - start
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    n = min(len(times), len(pelvis), *(len(v) for v in objects.values()))  # a tick cut short by an exception is dropped
    return StandingTrace(
        np.array(times[:n]),
        np.array(pelvis[:n]),
        {name: np.array(v[:n]) for name, v in objects.items()},
        wall,
        interrupted_by,
        error,
    )


def standing_summary(spec: SceneSpec, trace: StandingTrace) -> dict[str, Any]:
    """The demo's summary: did the robot stay up, did the objects stay put, how fast it ran."""
    z = trace.pelvis_position[:, 2]
    drift = {name: float(np.max(np.linalg.norm(p - p[0], axis=1))) for name, p in trace.object_positions.items()}
    sim_time = float(trace.time[-1] - trace.time[0])
    max_dz = float(np.max(np.abs(z - z[0])))
    return {
        "task": "stand",
        "executor": "standing_pd",
        "scene": spec.name,
        "interrupted": trace.interrupted_by is not None,
        "interrupted_by": trace.interrupted_by,
        "success": max_dz < STAND_TOLERANCE_M,
        "pelvis_height_start_m": float(z[0]),
        "pelvis_height_end_m": float(z[-1]),
        "pelvis_height_max_deviation_m": max_dz,
        "object_max_drift_m": drift,
        "sim_time_s": sim_time,
        "wall_time_s": trace.wall_time_s,
        "realtime_factor": sim_time / trace.wall_time_s if trace.wall_time_s > 0 else float("inf"),
        "versions": {"oc_drake": __version__, "python": platform.python_version()},
    }


def run_demo(spec: SceneSpec, out_dir: Path, *, duration_s: float = 2.0, progress: bool = True) -> dict[str, Any]:
    """Run the standing demo and write ``replay.html``, ``summary.json`` and ``scene.yaml`` into ``out_dir``.

    Raises:
        RunInterrupted: SIGINT, SIGTERM or a `KeyboardInterrupt` stopped the simulation (the files are written).
        Exception: the exception that stopped the simulation, again, once the files are written.
    """
    meshcat = Meshcat()
    robot_xy = np.array(spec.robot.position)
    meshcat.SetCameraPose(np.array([*(robot_xy + [2.2, -2.6]), 1.6]), np.array([*(robot_xy + [0.5, 0.0]), 0.5]))
    trace = simulate_standing(spec, duration_s=duration_s, meshcat=meshcat, progress=progress)
    summary = standing_summary(spec, trace)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "replay.html").write_text(meshcat.StaticHtml())
    write_scene(out_dir / "scene.yaml", spec)
    write_json(out_dir / "summary.json", summary)
    if trace.error is not None:
        trace.error.add_note(f"oc_drake: the demo stopped at t = {summary['sim_time_s']:.3f} s; its files are in {out_dir}")
        raise trace.error
    if trace.interrupted_by is not None:
        print(
            f"interrupted by {trace.interrupted_by} at t = {summary['sim_time_s']:.2f} s simulated; wrote {out_dir}/",
            file=sys.stderr,
        )
        raise RunInterrupted(trace.interrupted_by, summary, out_dir)
    return summary
