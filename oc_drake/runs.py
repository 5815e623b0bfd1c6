"""Where runs leave their files: ``runs/<timestamp>-<task>/``."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import yaml

from oc_drake.models.scene import SceneSpec

RUNS_DIR = Path("runs")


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
