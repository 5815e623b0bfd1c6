"""The ``oc-drake`` command line.

A user's mistake ends with exit code 2 and one line ``error: <field>: <reason>`` on stderr,
never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from oc_drake import __version__
from oc_drake.errors import OcDrakeError


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


class _Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line in the project's form (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {self.prog}: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``oc-drake`` argument parser."""
    parser = _Parser(prog="oc-drake", description="OmniContact for the Unitree G1 as a Drake diagram.")
    parser.add_argument("--version", action="version", version=f"oc-drake {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    demo = sub.add_parser(
        "demo",
        help="simulate the G1 standing in a scene and write a Meshcat replay",
        description=(
            "Build a scene (the embedded default: the G1 in front of a box on the floor, or --scene FILE), "
            "simulate the robot standing under PD for --duration seconds in Drake, and write "
            "replay.html (a self-contained Meshcat recording), summary.json and scene.yaml into "
            "runs/<timestamp>-demo/ (or --out)."
        ),
    )
    demo.add_argument("--scene", type=Path, help="a scene YAML file (see oc_drake/models/scenes/)")
    demo.add_argument("--duration", type=_positive_float, default=2.0, help="simulated seconds (default 2)")
    demo.add_argument("--out", type=Path, help="output folder (default runs/<timestamp>-demo)")
    demo.add_argument("--no-progress", action="store_true", help="no progress bar")

    bench = sub.add_parser(
        "bench",
        help="run a benchmark (figures with a same-run baseline and their ratio)",
        description="Run a benchmark from benchmarks/ and print its figures; --json prints one JSON object.",
    )
    bench.add_argument("name", choices=["sampler"], help="sampler: contact flow + observation per tick, one env and batched")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--repeat", type=_positive_int, default=15, help="timing rounds (default 15)")
    return parser


def _demo(args: argparse.Namespace) -> int:
    from oc_drake.models.scene import default_scene, load_scene

    spec = load_scene(args.scene) if args.scene is not None else default_scene()
    from oc_drake.demo import run_demo
    from oc_drake.runs import new_run_dir

    out = args.out if args.out is not None else new_run_dir("demo")
    summary = run_demo(spec, out, duration_s=args.duration, progress=not args.no_progress)
    status = "stood" if summary["success"] else "FELL"
    print(
        f"{status}: pelvis moved {summary['pelvis_height_max_deviation_m'] * 100:.1f} cm over "
        f"{summary['sim_time_s']:.1f} s (realtime factor {summary['realtime_factor']:.1f})"
    )
    print(f"wrote {out / 'replay.html'} and {out / 'summary.json'}")
    return 0 if summary["success"] else 1


def _bench(args: argparse.Namespace) -> int:
    import json

    from benchmarks import sampler

    result = sampler.run(repeat=args.repeat)
    if args.json:
        print(json.dumps(result))
    else:
        width = max(len(k) for k in result)
        for key, value in result.items():
            print(f"{key:<{width}}  {value}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``oc-drake``; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "demo":
            return _demo(args)
        if args.command == "bench":
            return _bench(args)
    except OcDrakeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    raise AssertionError(f"unhandled command {args.command}")  # pragma: no cover - argparse guarantees one


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
