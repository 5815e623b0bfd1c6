"""Where runs leave their files (``runs/<timestamp>-<task>/``) and how a run that is stopped early ends.

A run stopped by SIGINT (Ctrl-C) or SIGTERM finishes the simulation step it is in, writes its
files (the log closed, ``summary.json`` with ``"interrupted": true``) and ends with `RunInterrupted`:
exit status 130 for SIGINT, 143 for SIGTERM (128 plus the signal number, what a shell reports for a
process the signal killed). `stop_on_signals` installs the handlers for the run only.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import yaml

from oc_drake.models.scene import SceneSpec

RUNS_DIR = Path("runs")

EXIT_CODES = {"SIGINT": 128 + signal.SIGINT, "SIGTERM": 128 + signal.SIGTERM, "KeyboardInterrupt": 128 + signal.SIGINT}
"""The exit status of a run stopped by each cause (`RunInterrupted.code`); an exception ends it with 1."""


def new_run_dir(task: str, root: Path | str = RUNS_DIR) -> Path:
    """Create and return a fresh ``<root>/<YYYYmmdd-HHMMSS>-<task>`` folder (suffixed when taken)."""
    root = Path(root)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for n in range(1000):
        path = root / (f"{stamp}-{task}" if n == 0 else f"{stamp}-{task}-{n}")
        try:
            path.mkdir(parents=True, exist_ok=False)
            return path
        except FileExistsError:
            continue
    raise RuntimeError(f"could not create a run folder under {root}")


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON (atomically: a reader never sees half a file)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    tmp.replace(path)


def write_scene(path: Path, spec: SceneSpec) -> None:
    """Write the resolved scene next to a run, as YAML that `load_scene` reads back."""
    path.write_text(yaml.safe_dump(spec.to_dict(), sort_keys=False))


class RunInterrupted(SystemExit):
    """A run stopped by SIGINT, SIGTERM or a `KeyboardInterrupt`, raised once its files are written.

    A `SystemExit`: uncaught, it ends the process with `code` (`EXIT_CODES`) and no traceback, and
    ``except Exception`` lets it through, as it does a `KeyboardInterrupt`.

    Attributes:
        code: the exit status, 130 (SIGINT, `KeyboardInterrupt`) or 143 (SIGTERM).
        interrupted_by: ``"SIGINT"``, ``"SIGTERM"`` or ``"KeyboardInterrupt"``.
        summary: the summary written to ``summary.json``.
        out_dir: the run's folder.
    """

    def __init__(self, interrupted_by: str, summary: dict[str, Any], out_dir: Path) -> None:
        if interrupted_by not in EXIT_CODES:
            raise ValueError(f"interrupted_by: expected one of {', '.join(EXIT_CODES)}, got {interrupted_by!r}")
        super().__init__(EXIT_CODES[interrupted_by])
        self.interrupted_by = interrupted_by
        self.summary = summary
        self.out_dir = out_dir

    def __str__(self) -> str:
        return f"run interrupted by {self.interrupted_by} (exit status {self.code}); its files are in {self.out_dir}"


@dataclass
class StopRequest:
    """What `stop_on_signals` received: the name of the first signal (``"SIGINT"``, ``"SIGTERM"``), or ``None``."""

    signal: str | None = None


_Handler = Callable[[int, FrameType | None], Any] | int | None


@contextmanager
def stop_on_signals() -> Iterator[StopRequest]:
    """Turn SIGINT and SIGTERM into a request to stop for the ``with`` block; the previous handlers come back after.

    The first of either signal sets `StopRequest.signal` and returns, so the run can end between
    two simulation steps with its files written; a second SIGINT raises `KeyboardInterrupt` at
    once (for a run that does not come back to check). A signal the process ignores (``SIG_IGN``)
    or whose handler was not set from Python is left alone, and outside the main thread, where
    Python cannot set handlers, nothing is installed.
    """
    request = StopRequest()
    previous: dict[signal.Signals, _Handler] = {}

    def handler(signum: int, frame: FrameType | None) -> None:
        if request.signal is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        if request.signal is None:
            request.signal = signal.Signals(signum).name

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            current = signal.getsignal(sig)
            if current is None or current == signal.SIG_IGN:
                continue
            signal.signal(sig, handler)
            previous[sig] = current
    try:
        yield request
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def interruption(error: BaseException) -> str:
    """How ``error`` is named as a summary's ``interrupted_by``: ``"KeyboardInterrupt"`` or ``"<type>: <message>"``."""
    if isinstance(error, KeyboardInterrupt):
        return "KeyboardInterrupt"
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__
