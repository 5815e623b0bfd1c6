"""``python -m train.device.gpu_bench``: `WarpBackend` physics (and the env on it) at 1024 and 4096 worlds, JSON out.

Run by ``train/device/bench.sh`` on a machine with a GPU. Figures per world count N:

- ``first_step_s``: the first policy step (kernel compilation, cached afterwards, and the graph capture).
- ``physics_steps_per_s``: physics steps per second of N worlds, 4 per policy step, controls drawn
  on the device each policy step (no host copy anywhere), ``mujoco_warp.kinematics`` included.
- ``policy_steps_per_s``: the same divided by the 4 substeps.
- ``policy_steps_per_s_with_host_reads``: the same with qpos, qvel, the body poses, contacts and
  forces copied to the host after each policy step (what the env's numpy cores need).
- ``env_steps_per_s``: `TrackingEnv` on the backend (random actions, the numpy cores on the host),
  when the project's modules import there (else ``env_skipped`` says why).
- ``checks``: captured graphs against plain launches, the device against the CPU backend (`checks`).

The scene is random carry-box scene 0, built from the repo when the G1's URDF package is
installed, else read from the exported model next to this file (``--export`` writes it).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

HERE = Path(__file__).parent
MODEL_XML = HERE / "carry_box_0.xml"
SCENE_JSON = HERE / "carry_box_0.json"


def build_scene() -> Any:
    """Random carry-box scene 0 with the env's sensors, built from the repo (needs example-robot-data)."""
    from oc_drake.models.mujoco_builder import build_mujoco_model
    from oc_drake.planning.scenarios import random_scenario
    from train.env.backend import add_env_sensors

    scene, _ = random_scenario("carry-box", 0)
    return add_env_sensors(build_mujoco_model(scene))


def export(xml_path: Path = MODEL_XML, json_path: Path = SCENE_JSON) -> None:
    """Write the scene's compiled model (MJCF) and its `SceneSpec` (plain data, the pelvis height resolved)."""
    mscene = build_scene()
    xml_path.write_text(mscene.spec.to_xml())
    data = mscene.scene.to_dict()
    data["robot"]["base_height"] = float(mscene.scene.robot.base_pose().position[2])
    json_path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def load_exported(xml_path: Path = MODEL_XML, json_path: Path = SCENE_JSON) -> Any:
    """The exported scene as a `MujocoScene`, without the URDF (the `SceneSpec` rebuilt field by field)."""
    from oc_drake.models.mujoco_builder import MujocoScene
    from oc_drake.models.scene import FloorSpec, ObjectSpec, Pose, RobotSpec, SceneSpec

    d = json.loads(json_path.read_text())
    r = d["robot"]
    robot = RobotSpec(
        position=tuple(r["position"]),
        yaw=float(r["yaw"]),
        base_height=float(r["base_height"]),
        nominal_pose=r["nominal_pose"],
        joint_positions=dict(r["joint_positions"]),
    )
    objects = tuple(
        ObjectSpec(
            name=o["name"],
            kind=o["kind"],
            size=tuple(o["size"]),
            pose=Pose(tuple(o["pose"]["position"]), tuple(o["pose"]["quaternion"])),
            mass=float(o["mass"]),
            friction=o.get("friction"),
            color=tuple(o["color"]) if o.get("color") else None,
        )
        for o in d["objects"]
    )
    scene = SceneSpec(robot=robot, objects=objects, floor=FloorSpec(float(d["floor"]["friction"])), name=d["name"])  # type: ignore[arg-type]
    spec = mujoco.MjSpec.from_string(xml_path.read_text())
    return MujocoScene(spec, spec.compile(), scene, np.arange(29))


def _scene() -> tuple[Any, str]:
    try:
        return build_scene(), "built from the repo"
    except (ImportError, FileNotFoundError) as error:
        return load_exported(), f"exported model ({type(error).__name__}: {error})"


def checks(mscene: Any, worlds: int = 8, steps: int = 5) -> dict[str, float]:
    """Correctness on the device: captured graphs against plain launches, and the device against `CpuBackend`.

    From the same states with the same controls for ``steps`` policy steps: the largest qpos
    difference between ``graph=True`` and ``graph=False`` (should be rounding only), and between
    the device and the CPU backend (float32 against float64: about 1e-4 m after 3 steps on Warp's CPU device).
    """
    from oc_drake.actions import absolute_targets
    from train.env.backend import CpuBackend
    from train.env.warp_backend import WarpBackend

    rng = np.random.default_rng(0)
    ctrl = np.stack([absolute_targets(rng.normal(0.0, 0.2, 29)) for _ in range(worlds)])
    graphed, eager, cpu = (
        WarpBackend([mscene] * worlds),
        WarpBackend([mscene] * worlds, graph=False),
        CpuBackend([mscene] * worlds, threads=0),
    )
    for _ in range(steps):
        for b in (graphed, eager, cpu):
            b.step(ctrl, 4)
    return {
        "graph_vs_eager_qpos_max": float(np.abs(graphed.qpos() - eager.qpos()).max()),
        "device_vs_cpu_qpos_max": float(np.abs(graphed.qpos() - cpu.qpos()).max()),
    }


def measure(mscene: Any, worlds: int, steps: int) -> dict[str, Any]:
    """The figures for one world count (see the module docstring)."""
    import torch

    from train.env.warp_backend import WarpBackend

    backend = WarpBackend([mscene] * worlds)
    standing = torch.as_tensor(mscene.make_data().ctrl, dtype=torch.float32, device=backend.device)
    gen = torch.Generator(device=backend.device).manual_seed(0)

    def ctrl() -> Any:
        return standing + 0.1 * torch.randn(worlds, standing.shape[0], generator=gen, device=backend.device)

    start = time.perf_counter()
    backend.step(ctrl(), 4)
    backend.synchronize()
    first = time.perf_counter() - start
    for _ in range(5):
        backend.step(ctrl(), 4)
    backend.synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        backend.step(ctrl(), 4)
    backend.synchronize()
    device_rate = worlds * steps / (time.perf_counter() - start)
    start = time.perf_counter()
    for _ in range(steps):
        backend.step(ctrl(), 4)
        backend.qpos(), backend.qvel(), backend.body_poses(), backend.contacts(), backend.actuator_force()
    host_rate = worlds * steps / (time.perf_counter() - start)
    out: dict[str, Any] = {
        "worlds": worlds,
        "first_step_s": round(first, 2),
        "physics_steps_per_s": round(4 * device_rate, 1),
        "policy_steps_per_s": round(device_rate, 1),
        "policy_steps_per_s_with_host_reads": round(host_rate, 1),
    }
    try:
        from train.env.env import EnvConfig, TrackingEnv
        from train.env.episodes import StandSource

        env = TrackingEnv(backend, StandSource(mscene.scene), EnvConfig())
        env.reset()
        agen = torch.Generator().manual_seed(0)
        for _ in range(3):
            env.step(torch.randn(worlds, 29, generator=agen))
        env.reset_profile()
        start = time.perf_counter()
        env_steps = max(5, steps // 4)
        for _ in range(env_steps):
            env.step(torch.randn(worlds, 29, generator=agen))
        out["env_steps_per_s"] = round(worlds * env_steps / (time.perf_counter() - start), 1)
        out["env_profile_ms"] = {k: round(v / env_steps * 1e3, 3) for k, v in sorted(env.profile.items(), key=lambda kv: -kv[1])}
    except ImportError as error:
        out["env_skipped"] = f"{type(error).__name__}: {error}"
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m train.device.gpu_bench", description=__doc__.split("\n\n")[0] if __doc__ else None
    )
    parser.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096], help="world counts (default 1024 4096)")
    parser.add_argument("--steps", type=int, default=100, help="timed policy steps per count (default 100)")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    parser.add_argument("--export", action="store_true", help="write the exported model and scene next to this file, then exit")
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.export:
        export()
        return 0
    import torch
    import warp as wp

    mscene, source = _scene()
    result: dict[str, Any] = {
        "device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu",
        "warp": wp.__version__,
        "scene": source,
        "runs": [],
    }
    try:
        result["checks"] = checks(mscene)
    except ImportError as error:  # the actions core needs the project's dependencies
        result["checks"] = {"skipped": f"{type(error).__name__}: {error}"}
    print(json.dumps(result["checks"]), file=sys.stderr, flush=True)
    for n in args.worlds:
        result["runs"].append(measure(mscene, n, args.steps))
        print(json.dumps(result["runs"][-1]), file=sys.stderr, flush=True)
    text = json.dumps(result)
    if args.out is not None:
        args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
