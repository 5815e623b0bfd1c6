"""The ``oc-drake`` command line.

A user's mistake (a bad flag, scene file or plan file) ends with exit code 2 and one line
``error: <field>: <reason>`` on stderr, never a traceback. Anything else that goes wrong is a
bug: it ends with exit code 1 and one line ``error: internal error: <type>: <message>
(traceback saved to <path>)``, the traceback written to ``traceback.txt`` in the output folder
when there is one, else to a temporary file.

Output folders (``--out`` of ``plan``, ``run`` and ``demo``) are checked before any work: a
folder that already holds one of `RUN_FILES` is refused (nothing is overwritten; give a new
folder), as are an existing file, a symbolic link (never followed, whatever it points to) and a
path that cannot be created or written. Output files (``layout`` and ``diagram``) may replace a
regular file, but never a folder or a symbolic link.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import stat
import sys
import tempfile
import traceback
from collections.abc import Sequence
from pathlib import Path

from oc_drake import __version__
from oc_drake.errors import OcDrakeError, UsageError

RUN_FILES: tuple[str, ...] = (
    "plan.npz",
    "plan.json",
    "summary.json",
    "log.mcap",
    "replay.html",
    "scene.yaml",
    "diagram.svg",
    "diagram.dot",
    "traceback.txt",
)
"""The files ``plan``, ``run`` and ``demo`` write into ``--out``; a folder holding any of them is refused."""
TRACEBACK_FILE = "traceback.txt"
"""Where an internal error's traceback goes in the output folder."""
MAX_SEED = 2**63 - 1
"""The largest ``--seed`` (seeds are 0 to a 64-bit integer)."""
MAX_DURATION_S = 3600.0
"""The longest ``--duration``, simulated s (a run's default is 900 s)."""
MAX_WORD_LENGTH = 40
"""The longest ``layout word --word``: every letter takes boxes, and a scene holds at most 200 objects."""
_MAX_MESSAGE = 300  # an internal error's message
_MAX_USER_MESSAGE = 2000  # a user error's message (it may name a long path)


def _one_line(text: str, limit: int | None = None) -> str:
    """``text`` on one line (line breaks become spaces), cut to ``limit`` characters."""
    line = " ".join(part.strip() for part in text.splitlines() if part.strip())
    if limit is not None and len(line) > limit:
        line = line[: limit - 3] + "..."
    return line


def _path(text: str) -> Path:
    if not text:
        raise argparse.ArgumentTypeError("expected a path, got ''")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"a path cannot hold a NUL character, got {text!r}")
    return Path(text)


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text[:40]!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must lie in [0, 2**63 - 1], got {text[:40]}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text[:40]!r}")
    return value


def _duration(text: str) -> float:
    value = _positive_float(text)
    if value > MAX_DURATION_S:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_DURATION_S:g} s, got {text[:40]!r}")
    return value


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text[:40]!r}")
    return value


def _seed_list(text: str) -> list[int]:
    seeds = [_seed(part.strip()) for part in text.split(",")]
    if len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"a seed appears twice in {text[:80]!r}")
    return seeds


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text[:40]!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text[:40]!r}")
    return value


class _Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line in the project's form (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {self.prog}: {_one_line(message, _MAX_USER_MESSAGE)}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``oc-drake`` argument parser."""
    parser = _Parser(prog="oc-drake", description="OmniContact for the Unitree G1 as a Drake diagram.")
    parser.add_argument("--version", action="version", version=f"oc-drake {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    demo = sub.add_parser(
        "demo",
        help="carry a box in physics with the assisted executor (or --standing: the G1 standing) and write a replay",
        description=(
            "By default: the closed loop of `oc-drake run --task carry-box --executor assisted --seed 0` (--seed N "
            "for another random scene), headless, into runs/<timestamp>-demo/ (or --out): summary.json, log.mcap, "
            "replay.html, diagram.svg, scene.yaml. Up to 120 s of simulated time, about 2 minutes here; exit 0 once the run is "
            "written, the task's outcome on the first line (the assisted carry fails on some seeds, docs/closed_loop.md). With --standing: "
            "the G1 standing under PD in a scene (the embedded default, or --scene FILE) for --duration seconds."
        ),
    )
    demo.add_argument("--seed", type=_seed, default=0, help="the carry-box scene (default 0)")
    demo.add_argument("--standing", action="store_true", help="the standing demo instead of the carry")
    demo.add_argument("--scene", type=_path, help="with --standing: a scene YAML file (see oc_drake/models/scenes/)")
    demo.add_argument("--duration", type=_duration, help="with --standing: simulated seconds (default 2)")
    demo.add_argument("--out", type=_path, help="a new output folder (default runs/<timestamp>-demo)")
    demo.add_argument("--no-progress", action="store_true", help="no progress bar")

    plan = sub.add_parser(
        "plan",
        help="plan one meta-skill with CF-Gen and write plan.npz and a kinematic replay",
        description=(
            "Plan a meta-skill from a random scene (--seed N) or a scene file (--scene S.yaml, with --object and "
            "--goal X Y); a chaining task (stack-boxes, push-stack, carry-push, relocate-kick, push-relocate) from "
            "--seed N; or a whole plan JSON (--plan-file F.json, against --scene or the default scene). Writes "
            "plan.npz (the dense reference, phase labels and the (T, 539) contact flow), plan.json and replay.html "
            "(the robot following the plan, the objects moving with it) into --out."
        ),
    )
    plan.add_argument("--task", choices=list(_SKILLS + _CHAINS), help="a meta-skill or a chaining task (see docs/tasks.md)")
    plan.add_argument(
        "--plan-file", type=_path, help="a plan JSON (the VLM format, docs/vlm.md), against --scene or the default scene"
    )
    source = plan.add_mutually_exclusive_group()
    source.add_argument("--seed", type=_seed, help="sample a scene and goal for the task from this seed")
    source.add_argument("--scene", type=_path, help="a scene YAML file")
    plan.add_argument("--object", help="with --scene: the object to act on (default: the first that suits the skill)")
    plan.add_argument(
        "--goal", type=_finite_float, nargs=2, metavar=("X", "Y"), help="with --scene: the object's target x, y (m)"
    )
    plan.add_argument("--yaw", type=_finite_float, help="with --scene: the object's target yaw (rad)")
    plan.add_argument("--support", help="with --scene: a static prop to place the object on")
    plan.add_argument("--out", type=_path, required=True, help="a new output folder (refused if it holds a run)")
    plan.add_argument("--no-replay", action="store_true", help="skip replay.html")

    run = sub.add_parser(
        "run",
        help="run a task in the closed-loop diagram (CF-Gen, sampler, executor, monitor, MCAP log)",
        description=(
            "Run a meta-skill, a chaining task or a locomotion task (stand, walk-to) from a random scene (--seed N) in the "
            "closed-loop diagram until it completes (a stand lasts --duration, 20 s by default). Writes log.mcap (every "
            "wire, Foxglove-readable), replay.html, summary.json and scene.yaml into --out. Executors: kinematic (the plan "
            "played back, no physics), assisted (the physical plant: joint PD on the plan plus a bounded pelvis wrench, whose "
            "impulse the summary reports) and policy (the plant driven by an exported actor, --checkpoint F.onnx: ONNX with "
            "its metadata, loaded without running code from the file; --assist-scale S adds the assisted executor's pelvis "
            "wrench times S)."
        ),
    )
    run.add_argument(
        "--task",
        required=True,
        choices=list(_SKILLS + _CHAINS + _LOCOMOTION),
        help="a meta-skill, a chaining or a locomotion task",
    )
    run.add_argument(
        "--executor", required=True, choices=["kinematic", "assisted", "policy"], help="what turns plans into motion"
    )
    run.add_argument("--seed", type=_seed, required=True, help="the random scene")
    run.add_argument("--checkpoint", type=Path, help="the policy file (.onnx, export_onnx) for --executor policy")
    run.add_argument(
        "--duration",
        type=_duration,
        help=f"simulated seconds at most (default {DEFAULT_RUN_S:g}; a stand's length, default {STAND_S:g}; at most 3600)",
    )
    run.add_argument(
        "--assist-scale",
        type=_finite_float,
        default=0.0,
        metavar="S",
        help="with --executor policy: add the assisted executor's pelvis wrench times S, in [0, 1] (default 0: none)",
    )
    run.add_argument("--out", type=_path, required=True, help="a new output folder (refused if it holds a run)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument(
        "--meshcat", action="store_true", help="draw the physical loop live in Meshcat (prints the URL; runs at real time)"
    )
    run.add_argument(
        "--disturb",
        choices=["drop", "offset", "push"],
        help=(
            "drop: the carried object falls mid-transport; offset: the object moves up to 10 cm / 90 deg after the first "
            "plan; push: every 1 to 3 s the pelvis gets up to 0.5 m/s in x and y, 0.2 in z (physical executors)"
        ),
    )

    diagram = sub.add_parser(
        "diagram",
        help="render the closed-loop diagram to SVG (and its Graphviz DOT text)",
        description=(
            "Build the closed loop `oc-drake run` would build for --task/--executor/--seed and write it to --out (.svg), "
            "with the DOT text next to it (.dot). Graphviz's dot renders the SVG when it is on PATH; otherwise oc_drake's "
            "own layered layout does (Graphviz is not a PyPI package)."
        ),
    )
    diagram.add_argument("--task", default="carry-box", choices=list(_SKILLS + _CHAINS + _LOCOMOTION), help="default carry-box")
    diagram.add_argument("--executor", default="assisted", choices=["kinematic", "assisted", "policy"], help="default assisted")
    diagram.add_argument("--seed", type=_seed, default=0, help="the random scene (default 0)")
    diagram.add_argument("--out", type=_path, default=Path("diagram.svg"), help="the SVG to write (default diagram.svg)")

    layout = sub.add_parser(
        "layout",
        help="write the plan JSON a VLM would for a concept layout (a heart, a word)",
        description=(
            "Generate target poses for a concept layout and write them as a plan JSON in the paper's schema "
            "(docs/vlm.md). Objects are the boxes of --scene, or --objects N boxes scattered in a new scene "
            "(written next to the plan as scene.yaml). Plan it with: oc-drake plan --plan-file F.json --scene S.yaml."
        ),
    )
    layout.add_argument("kind", choices=["heart", "word"], help="heart: a heart contour; word: block letters of --word")
    layout.add_argument("--objects", type=_positive_int, help="number of boxes (default: every box of --scene, or 6)")
    layout.add_argument("--word", help="the word to spell (word layouts)")
    layout.add_argument("--scene", type=_path, help="a scene YAML file whose boxes to arrange")
    layout.add_argument("--seed", type=_seed, default=0, help="seed of the generated scene (without --scene)")
    layout.add_argument("--out", type=_path, default=Path("plan.json"), help="the plan JSON to write (default plan.json)")

    ev = sub.add_parser(
        "eval",
        help="the paper's evaluation protocol: success, errors and replans over randomized episodes of a task",
        description=(
            "Run --episodes randomized episodes of --task for each of --seeds (the paper's protocol, docs/benchmark.md; the "
            "episodes depend only on the task, the seed and the index, so every executor, worker count and backend runs the "
            "same ones) in the closed loop, and write results.json, results.md, plots and one record per episode "
            "(episodes.jsonl) into --out. Rerunning the same command on the same --out resumes an interrupted eval."
        ),
    )
    ev.add_argument(
        "--task",
        required=True,
        choices=list(_SKILLS + _CHAINS + _LOCOMOTION + _LONG),
        help="a meta-skill, chaining or locomotion task, or a long-horizon protocol (protocol-i, protocol-iii)",
    )
    ev.add_argument("--executor", required=True, choices=["kinematic", "assisted", "policy"], help="what turns plans into motion")
    ev.add_argument("--checkpoint", type=Path, help="the policy file (.onnx) for --executor policy")
    ev.add_argument(
        "--assist-scale",
        type=_finite_float,
        default=0.0,
        metavar="S",
        help="with --executor policy: the pelvis wrench times S (default 0)",
    )
    ev.add_argument("--episodes", type=_positive_int, default=200, help="episodes per seed (default 200, the paper's)")
    ev.add_argument(
        "--seeds", type=_seed_list, default=[0, 1, 2, 3, 4], help="comma-separated seeds (default 0,1,2,3,4, the paper's five)"
    )
    ev.add_argument("--out", type=_path, required=True, help="the eval's folder (a new one, or the folder of the eval to resume)")
    ev.add_argument("--workers", type=_positive_int, default=1, help="episodes run at once: processes, or Ray tasks (default 1)")
    ev.add_argument("--backend", choices=["local", "ray"], default="local", help="local processes (default) or Ray tasks")
    ev.add_argument("--ray-address", help="with --backend ray: the cluster to join (default: start a local Ray instance)")
    ev.add_argument(
        "--disturb",
        choices=["drop", "offset", "push"],
        help="drop: the carried object falls mid-transport; offset: it moves up to 10 cm / 90 deg after the first plan; push: pelvis pushes",
    )
    ev.add_argument(
        "--max-time",
        type=_duration,
        metavar="S",
        help=f"simulated seconds per episode at most (default {DEFAULT_RUN_S:g}; a stand's length, {STAND_S:g}; a protocol's, 600)",
    )
    ev.add_argument(
        "--keep-runs", action="store_true", help="keep every episode's log.mcap and replay.html (default: its summary.json only)"
    )
    ev.add_argument(
        "--keep-failed", action="store_true", help="keep the log.mcap and replay.html of every episode that fails (to see why)"
    )
    ev.add_argument(
        "--no-replanning",
        action="store_true",
        help="switch CF-Gen's online replanning off (the paper's R_succ; default on: R_succ*)",
    )
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")

    bench = sub.add_parser(
        "bench",
        help="run a benchmark (figures with a same-run baseline and their ratio)",
        description="Run a benchmark from benchmarks/ and print its figures; --json prints one JSON object.",
    )
    bench.add_argument(
        "name",
        choices=["sampler", "plan", "loop"],
        help=(
            "sampler: contact flow + observation per tick; plan: CF-Gen plan times per skill; "
            "loop: the assisted closed loop's realtime factor against the bare plant"
        ),
    )
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--repeat", type=_positive_int, help="timing rounds (default: 15 for sampler and plan, 3 for loop)")
    return parser


DEMO_MAX_TIME_S = 120.0
"""Simulated seconds the carry demo runs at most."""
DEFAULT_RUN_S = 900.0
"""``run --duration``'s default, simulated s."""
STAND_S = 20.0
"""``run --task stand``'s default duration, simulated s (`oc_drake.tasks.locomotion.STAND_MIN_DURATION_S`)."""


# ----------------------------------------------------------------------------------------------
# Output paths: checked before any work, never through a symbolic link


def _lstat(path: Path, flag: str) -> os.stat_result | None:
    """``os.lstat(path)`` (the link itself, not what it points to), ``None`` when nothing is there."""
    try:
        return os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):  # nothing there (under a file, nothing can be)
        return None
    except (OSError, ValueError) as e:
        raise UsageError(flag, f"cannot use {str(path)!r}: {getattr(e, 'strerror', None) or e}") from None


def _check_creatable(path: Path, flag: str) -> None:
    """``path`` does not exist: its nearest existing ancestor must be a folder we may write into."""
    ancestor = path.parent
    while not os.path.lexists(ancestor) and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UsageError(flag, f"cannot create {str(path)!r}: {str(ancestor)!r} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise UsageError(flag, f"cannot create {str(path)!r}: {str(ancestor)!r} is not writable")


def check_out_dir(path: Path, flag: str = "--out") -> None:
    """Refuse an output folder that is a file, a symbolic link, unwritable, or already holds a run.

    A missing folder is fine when it can be created. A folder that holds any of `RUN_FILES`
    (a run, a plan, or a link or file of one of those names) is refused rather than
    overwritten: give a new folder.

    Raises:
        UsageError: naming ``flag`` and the path.
    """
    info = _lstat(path, flag)
    if info is None:
        _check_creatable(path, flag)
        return
    shown = repr(str(path))
    if stat.S_ISLNK(info.st_mode):
        raise UsageError(flag, f"{shown} is a symbolic link; give a real folder (links are not followed)")
    if not stat.S_ISDIR(info.st_mode):
        raise UsageError(flag, f"{shown} is a file, not a folder")
    if not os.access(path, os.W_OK | os.X_OK):
        raise UsageError(flag, f"{shown} is not writable")
    taken = [name for name in RUN_FILES if os.path.lexists(path / name)]
    if taken:
        raise UsageError(flag, f"{shown} already holds a run ({', '.join(taken)}); give a new folder (nothing is overwritten)")


def check_out_file(path: Path, flag: str = "--out") -> None:
    """Refuse an output file that is a folder, a symbolic link or not a regular file, or cannot be created.

    Raises:
        UsageError: naming ``flag`` and the path.
    """
    info = _lstat(path, flag)
    shown = repr(str(path))
    if info is None:
        _check_creatable(path, flag)
        return
    if stat.S_ISLNK(info.st_mode):
        raise UsageError(flag, f"{shown} is a symbolic link; give a real file (links are not followed)")
    if stat.S_ISDIR(info.st_mode):
        raise UsageError(flag, f"{shown} is a folder, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise UsageError(flag, f"{shown} is not a regular file")
    if not os.access(path, os.W_OK) or not os.access(path.parent, os.W_OK | os.X_OK):
        raise UsageError(flag, f"{shown} is not writable")


def _make_out_dir(path: Path, flag: str = "--out") -> Path:
    """Create the checked output folder (and its parents); `UsageError` when the system refuses."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(flag, f"cannot create {str(path)!r}: {e.strerror or e}") from None
    info = _lstat(path, flag)
    if info is None or stat.S_ISLNK(info.st_mode) or not stat.S_ISDIR(info.st_mode):
        raise UsageError(flag, f"{str(path)!r} is no longer a folder")
    return path


def _new_run_dir(task: str) -> Path:
    from oc_drake.runs import RUNS_DIR, new_run_dir

    try:
        return new_run_dir(task)
    except (OSError, RuntimeError) as e:
        raise UsageError(
            "--out", f"cannot create a run folder under {str(RUNS_DIR)!r}: {getattr(e, 'strerror', None) or e}"
        ) from None


def _demo(args: argparse.Namespace) -> int:
    from oc_drake.models.scene import default_scene, load_scene

    if args.out is not None:
        check_out_dir(args.out)
    if not args.standing:
        for flag, value in (("--scene", args.scene), ("--duration", args.duration)):
            if value is not None:
                raise UsageError(flag, "goes with --standing (the carry demo runs a random scene: --seed N)")
        from oc_drake.planning.scenarios import random_scenario
        from oc_drake.run import run_task
        from oc_drake.tasks.stages import single_skill_task

        scene, goal = random_scenario("carry-box", args.seed)
        out = _make_out_dir(args.out) if args.out is not None else _new_run_dir("demo")
        summary = run_task(
            scene,
            single_skill_task(goal),
            executor="assisted",
            out_dir=out,
            seed=args.seed,
            max_time_s=DEMO_MAX_TIME_S,
            progress=not args.no_progress,
        )
        print(
            f"{'succeeded' if summary['success'] else 'FAILED'}: carry-box (seed {args.seed}) with the assisted executor, "
            f"{summary['sim_time_s']:.1f} s simulated in {summary['wall_time_s']:.1f} s, {summary['replans']} replans, "
            f"final object error {summary['final_object_error_m'] * 100:.1f} cm, "
            f"assist impulse {summary['assist_impulse_Ns']:.0f} N s (mean {summary['mean_assist_force_N']:.0f} N)"
        )
        print(f"wrote {out}/: summary.json, log.mcap, replay.html, diagram.svg, scene.yaml")
        return 0  # the demo ran and wrote its run; the task's outcome is the first line and summary.json
    args.duration = 2.0 if args.duration is None else args.duration

    spec = load_scene(args.scene) if args.scene is not None else default_scene()
    from oc_drake.demo import run_demo

    out = _make_out_dir(args.out) if args.out is not None else _new_run_dir("demo")
    summary = run_demo(spec, out, duration_s=args.duration, progress=not args.no_progress)
    status = "stood" if summary["success"] else "FELL"
    print(
        f"{status}: pelvis moved {summary['pelvis_height_max_deviation_m'] * 100:.1f} cm over "
        f"{summary['sim_time_s']:.1f} s (realtime factor {summary['realtime_factor']:.1f})"
    )
    print(f"wrote {out / 'replay.html'} and {out / 'summary.json'}")
    return 0 if summary["success"] else 1


def _bench(args: argparse.Namespace) -> int:
    import importlib
    import json

    module = importlib.import_module(f"benchmarks.{args.name}")
    result = module.run() if args.repeat is None else module.run(repeat=args.repeat)
    if args.json:
        print(json.dumps(result))
    else:
        width = max(len(k) for k in result)
        for key, value in result.items():
            print(f"{key:<{width}}  {value}")
    return 0


_SKILLS = ("carry-box", "relocate-ball", "push-suitcase", "slide-box", "kick-ball")
_CHAINS = ("stack-boxes", "push-stack", "carry-push", "relocate-kick", "push-relocate")
_LOCOMOTION = ("stand", "walk-to")
_LONG = ("protocol-i", "protocol-iii")
_EVAL_DEFAULT_S = {"stand": STAND_S, "protocol-i": 600.0, "protocol-iii": 600.0}
"""``eval --max-time``'s default where it is not `DEFAULT_RUN_S`: a stand's length; the long protocols' 10 minutes."""


def _plan(args: argparse.Namespace) -> int:
    from oc_drake.models.scene import default_scene, load_scene

    check_out_dir(args.out)
    if args.plan_file is not None:
        if args.task is not None or args.seed is not None:
            raise UsageError("--plan-file", "takes its task from the file; use it with --scene only")
        from oc_drake.tasks.plan_json import load_plan_file

        scene = load_scene(args.scene) if args.scene is not None else default_scene()
        return _plan_task(args, scene, load_plan_file(args.plan_file, scene))
    if args.task is None:
        raise UsageError("--task", "give a meta-skill or a chaining task (or --plan-file)")
    if args.seed is None and args.scene is None:
        raise UsageError("--task", "give --seed N or --scene FILE")
    if args.task in _CHAINS:
        if args.scene is not None:
            raise UsageError("--scene", f"{args.task} samples its scene from --seed; for a scene file, write a plan JSON")
        from oc_drake.tasks.chains import chain_scenario

        scene, task = chain_scenario(args.task, args.seed)
        return _plan_task(args, scene, task)
    return _plan_skill(args)


def _plan_skill(args: argparse.Namespace) -> int:
    import numpy as np

    from oc_drake.models.scene import load_scene
    from oc_drake.planning.cfgen import SKILLS, CfGen, Goal, object_states_from_scene, robot_state_from_scene
    from oc_drake.planning.scenarios import random_scenario

    if args.seed is not None:
        if args.object or args.goal or args.support or args.yaw is not None:
            raise UsageError("--seed", "samples its own object and goal; --object, --goal, --yaw and --support go with --scene")
        scene, goal = random_scenario(args.task, args.seed)
    else:
        scene = load_scene(args.scene)
        kinds = SKILLS[args.task]
        name = args.object or next((o.name for o in scene.movable_objects if o.kind in kinds), None)
        if name is None:
            raise UsageError("--object", f"the scene has no {' or '.join(kinds)} for {args.task}")
        try:
            obj = scene.object(name)
        except KeyError:
            raise UsageError("--object", f"no object {name!r} in the scene") from None
        if args.goal is not None:
            from oc_drake.tasks.task import FLOOR_HALF_EXTENT

            target = np.array(args.goal, dtype=float)
            if not np.all(np.isfinite(target)):
                raise UsageError("--goal", f"must be finite, got {args.goal}")
            if np.any(np.abs(target) > FLOOR_HALF_EXTENT):
                raise UsageError(
                    "--goal", f"[{target[0]:g}, {target[1]:g}] is outside the floor (|x|, |y| <= {FLOOR_HALF_EXTENT:g} m)"
                )
        else:
            # Default: 1 m to the left of the object as the robot sees it (2.5 m ahead for a kick).
            p = np.array(obj.pose.position[:2])
            d = p - np.array(scene.robot.position)
            d /= max(float(np.linalg.norm(d)), 1e-9)
            target = p + (2.5 * d if args.task == "kick-ball" else 1.0 * np.array([-d[1], d[0]]))
        goal = Goal(args.task, name, target, args.yaw, args.support)
    planner = CfGen(scene)
    reference = planner.plan(robot_state_from_scene(scene), object_states_from_scene(scene), goal)
    extra = {"object": goal.object, "goal_position": [float(v) for v in goal.position], "ik_solves": planner.ik.stats.solves}
    return _write_plan(args, scene, reference, args.task, extra)


def _plan_task(args: argparse.Namespace, scene, task) -> int:  # type: ignore[no-untyped-def]
    from oc_drake.planning.goals import object_states_from_scene, robot_state_from_scene
    from oc_drake.planning.task_planner import TaskPlanner
    from oc_drake.tasks.stages import predicted_objects

    planner = TaskPlanner(scene, task)
    objects = object_states_from_scene(scene)
    plan = planner.plan_all(robot_state_from_scene(scene), objects)
    final = predicted_objects(plan, objects)
    extra = {
        "stages": [
            {"object": s.object, "skill": s.skill, "target": [float(v) for v in s.target.position_xy], "support": s.support}
            for s in task.stages
        ],
        "stage_starts": list(plan.stage_starts),
        "predicted_success": planner.success(final),
        "ik_solves": planner.cfgen.ik.stats.solves,
    }
    return _write_plan(args, scene, plan.reference, task.name, extra)


def _write_plan(args: argparse.Namespace, scene, reference, name: str, extra: dict) -> int:  # type: ignore[no-untyped-def]
    import numpy as np

    from oc_drake.planning.output import kinematic_replay, write_plan_npz
    from oc_drake.runs import write_json, write_scene

    out = _make_out_dir(args.out)
    write_plan_npz(out / "plan.npz", reference)
    write_scene(out / "scene.yaml", scene)
    phases = [reference.phase_names[i] for i in reference.phase[np.r_[True, reference.phase[1:] != reference.phase[:-1]]]]
    write_json(
        out / "plan.json",
        {"task": name, "frames": reference.num_frames, "duration_s": reference.duration_s, "phases": phases, **extra},
    )
    if not args.no_replay:
        kinematic_replay(scene, reference, out / "replay.html")
    print(f"planned {name}: {reference.num_frames} ticks ({reference.duration_s:.1f} s), phases {' > '.join(phases)}")
    print(f"wrote {out / 'plan.npz'}" + ("" if args.no_replay else f" and {out / 'replay.html'}"))
    return 0


def _scenario(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """The scene and task of ``--task`` and ``--seed`` (and a stand's ``--duration``)."""
    if args.task in _LOCOMOTION:
        from oc_drake.tasks.locomotion import locomotion_scenario

        duration = getattr(args, "duration", None)
        return locomotion_scenario(args.task, args.seed, duration_s=STAND_S if duration is None else duration)
    if args.task in _CHAINS:
        from oc_drake.tasks.chains import chain_scenario

        return chain_scenario(args.task, args.seed)
    from oc_drake.planning.scenarios import random_scenario
    from oc_drake.tasks.stages import single_skill_task

    scene, goal = random_scenario(args.task, args.seed)
    return scene, single_skill_task(goal)


def _diagram(args: argparse.Namespace) -> int:
    import tempfile

    from oc_drake.diagram_svg import write_diagram
    from oc_drake.systems.closed_loop import build_assisted_loop, build_kinematic_loop, build_policy_loop

    if args.out.suffix != ".svg":
        raise UsageError("--out", f"must end in .svg, got {str(args.out)!r}")
    check_out_file(args.out)
    check_out_file(args.out.with_suffix(".dot"))
    scene, task = _scenario(args)
    _make_out_dir(args.out.parent)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "log.mcap"  # the logger is part of the loop a run builds
        if args.executor == "kinematic":
            loop = build_kinematic_loop(scene, task, log_path=log)
        elif args.executor == "assisted":
            loop = build_assisted_loop(scene, task, log_path=log)
        else:
            from oc_drake.policy.model import random_checkpoint

            loop = build_policy_loop(scene, task, checkpoint=random_checkpoint(Path(tmp) / "random.onnx"), log_path=log)
        write_diagram(loop.diagram, args.out)
        if loop.logger is not None:
            loop.logger.close()
    print(f"wrote {args.out} and {args.out.with_suffix('.dot')}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from oc_drake.evaluation.evaluate import EVAL_FILE, EvalInterrupted, evaluate
    from oc_drake.evaluation.runner import EvalConfig

    check_out_dir(args.out)  # a new folder, or an eval's to resume (which holds none of a run's files at its top)
    if args.ray_address is not None and args.backend != "ray":
        raise UsageError("--ray-address", "goes with --backend ray")
    config = EvalConfig(
        task=args.task,
        executor=args.executor,
        checkpoint=None if args.checkpoint is None else str(args.checkpoint),
        assist_scale=args.assist_scale,
        disturb=args.disturb,
        max_time_s=args.max_time if args.max_time is not None else _EVAL_DEFAULT_S.get(args.task, DEFAULT_RUN_S),
        keep_runs=args.keep_runs,
        replanning=not args.no_replanning,
        keep_failed=args.keep_failed,
    )
    resumed = (args.out / EVAL_FILE).exists()
    try:
        result = evaluate(
            config,
            seeds=args.seeds,
            episodes_per_seed=args.episodes,
            out_dir=args.out,
            workers=args.workers,
            backend=args.backend,
            ray_address=args.ray_address,
            progress=not args.no_progress,
            command="oc-drake " + shlex.join(args.argv),
        )
    except EvalInterrupted as e:
        print(str(e), file=sys.stderr)
        return int(e.code)  # type: ignore[arg-type]
    r = result.results
    error = r["final_object_error_mean"] if r["final_object_error_mean"] is not None else r["goal_distance_mean"]
    print(
        f"{args.task} ({args.executor}): success {100 * r['success_rate_mean']:.1f} % ± {100 * r['success_rate_std']:.1f} over "
        f"{len(r['seeds'])} seed(s) of {r['episodes']} episodes; final error "
        f"{'n/a' if error is None else f'{error:.3f} m'}; replans {r['replans_mean'] if r['replans_mean'] is not None else float('nan'):.2f}"
        + (f" ({result.ran} run now, {len(result.records) - result.ran} from episodes.jsonl)" if resumed else "")
    )
    print(f"wrote {args.out}/: results.json, results.md, episodes.jsonl and plots")
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.checkpoint is not None and args.executor != "policy":
        raise UsageError("--checkpoint", f"goes with --executor policy; the {args.executor} executor reads no policy")
    check_out_dir(args.out)
    from oc_drake.run import check_run_options, load_checkpoint, run_task

    scene, task = _scenario(args)
    if args.duration is None:
        args.duration = STAND_S if args.task == "stand" else DEFAULT_RUN_S
    check_run_options(args.executor, task, args.disturb, args.assist_scale)
    meshcat = None
    if args.meshcat:
        if args.executor == "kinematic":
            raise UsageError("--meshcat", "draws the plant, which the kinematic executor has none of; open replay.html")
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
        print(f"Meshcat: {meshcat.web_url()}")
    policy = load_checkpoint(args.checkpoint) if args.executor == "policy" else None  # before anything is written
    _make_out_dir(args.out)
    summary = run_task(
        scene,
        task,
        executor=args.executor,
        out_dir=args.out,
        seed=args.seed,
        checkpoint=policy,
        max_time_s=args.duration,
        progress=not args.no_progress,
        meshcat=meshcat,
        disturb=args.disturb,
        assist_scale=args.assist_scale,
    )
    if args.task == "stand":
        outcome = f"upright throughout: {'yes' if summary['upright_throughout'] else 'no'}"
    elif args.task == "walk-to":
        outcome = f"goal error {summary['goal_distance_m'] * 100:.1f} cm, {summary['goal_heading_error_deg']:.1f} deg"
    else:
        outcome = f"final object error {summary['final_object_error_m'] * 100:.1f} cm"
    print(
        f"{'succeeded' if summary['success'] else 'FAILED'}: {summary['task']} with the {summary['executor']} executor, "
        f"{summary['sim_time_s']:.1f} s simulated in {summary['wall_time_s']:.1f} s, {summary['replans']} replans, "
        f"{outcome}, assist impulse {summary['assist_impulse_Ns']:.0f} N s"
    )
    print(summary["timing_table"])
    print(f"wrote {args.out / 'summary.json'}, {args.out / 'log.mcap'} and {args.out / 'replay.html'}")
    return 0 if summary["success"] else 1


def _layout(args: argparse.Namespace) -> int:
    import json

    from oc_drake.models.scene import load_scene
    from oc_drake.runs import write_scene
    from oc_drake.tasks.layouts import layout_plan, layout_scene

    if args.kind == "word" and not args.word:
        raise UsageError("--word", "a word layout needs --word")
    if args.kind == "heart" and args.word:
        raise UsageError("--word", "goes with the word layout")
    if args.word is not None and len(args.word) > MAX_WORD_LENGTH:
        raise UsageError("--word", f"holds {len(args.word)} characters, more than the {MAX_WORD_LENGTH} a layout spells")
    check_out_file(args.out)
    if args.scene is not None:
        scene = load_scene(args.scene)
        n = args.objects
    else:
        check_out_file(args.out.parent / "scene.yaml")
        count = args.objects or (len(args.word.replace(" ", "")) * 2 if args.word else 6)
        try:
            scene = layout_scene(count, seed=args.seed)
        except ValueError as e:
            raise UsageError("--objects", str(e)) from None
        n = None
        _make_out_dir(args.out.parent)
        write_scene(args.out.parent / "scene.yaml", scene)
    try:
        plan = layout_plan(args.kind, scene, n=n, word=args.word)
    except ValueError as e:
        raise UsageError(f"layout {args.kind}", str(e)) from None
    _make_out_dir(args.out.parent)
    args.out.write_text(json.dumps(plan, indent=2) + "\n")
    where = "" if args.scene is not None else f" (scene: {args.out.parent / 'scene.yaml'})"
    print(f"wrote {args.out}: {len(plan['subgoals'])} targets{where}")
    return 0


def _save_traceback(args: argparse.Namespace) -> str:
    """Write the current exception's traceback to the output folder (when it is one) or a temporary file; its path."""
    text = traceback.format_exc()
    out = getattr(args, "out", None)
    if args.command in ("plan", "run", "demo") and isinstance(out, Path):
        info = _lstat_or_none(out)
        if info is not None and stat.S_ISDIR(info.st_mode):
            path = out / TRACEBACK_FILE
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    f.write(text)
                return str(path)
            except OSError:
                pass  # a traceback.txt already there, or no room: a temporary file instead
    try:
        fd, name = tempfile.mkstemp(prefix="oc-drake-", suffix="-traceback.txt")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        return name
    except OSError as e:
        return f"nowhere: {e.strerror or e}"


def _lstat_or_none(path: Path) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except (OSError, ValueError):
        return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``oc-drake``; returns the exit code.

    0 on success (1 when a run or the standing demo fails its task), 2 on a user's mistake
    (one line ``error: <field>: <reason>``), 1 on an internal error (one line ``error: internal
    error: <type>: <message> (traceback saved to <path>)``).
    """
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if args.command == "demo":
            return _demo(args)
        if args.command == "bench":
            return _bench(args)
        if args.command == "plan":
            return _plan(args)
        if args.command == "layout":
            return _layout(args)
        if args.command == "run":
            return _run(args)
        if args.command == "diagram":
            return _diagram(args)
        if args.command == "eval":
            return _eval(args)
    except OcDrakeError as e:
        print(f"error: {_one_line(str(e), _MAX_USER_MESSAGE)}", file=sys.stderr)
        return 2
    except Exception as e:
        where = _save_traceback(args)
        message = _one_line(str(e), _MAX_MESSAGE)
        print(f"error: internal error: {type(e).__name__}: {message} (traceback saved to {where})", file=sys.stderr)
        return 1
    raise AssertionError(f"unhandled command {args.command}")  # pragma: no cover - argparse guarantees one


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
