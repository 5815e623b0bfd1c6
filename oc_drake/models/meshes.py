"""Visual meshes of the G1 for Meshcat.

Drake's Meshcat draws OBJ but not STL, and the G1's STL meshes (about 500,000 triangles)
would make every replay tens of MB. So, once per machine, each STL mesh of the installed
example-robot-data package is simplified (quadric decimation, `fast_simplification`) and
written as OBJ into a cache folder. Nothing is downloaded; the source is the installed package.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np

from oc_drake.models import g1

CACHE_VERSION = "v1"
TARGET_REDUCTION = 0.9
"""Share of triangles removed from each visual mesh."""


def cache_dir() -> Path:
    """Where converted meshes live: ``$OC_DRAKE_CACHE`` or ``~/.cache/oc_drake``."""
    root = os.environ.get("OC_DRAKE_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "oc_drake"
    return base / f"g1_meshes_{CACHE_VERSION}"


def _read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from stl import mesh as stl_mesh  # numpy-stl

    m = stl_mesh.Mesh.from_file(str(path))
    vertices = m.vectors.reshape(-1, 3).astype(np.float64)
    unique, inverse = np.unique(np.round(vertices, 7), axis=0, return_inverse=True)
    faces = inverse.reshape(-1, 3)
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    return unique, faces


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


def obj_for(stl_name: str) -> Path:
    """The simplified OBJ for the G1 mesh file ``stl_name`` (e.g. ``pelvis.STL``), made on first use."""
    import fast_simplification

    out = cache_dir() / (Path(stl_name).stem + ".obj")
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    vertices, faces = _read_stl(g1.g1_description_dir() / "meshes" / stl_name)
    if len(faces) > 400:
        vertices, faces = fast_simplification.simplify(vertices.astype(np.float32), faces.astype(np.int32), TARGET_REDUCTION)
    _write_obj(out, np.asarray(vertices), np.asarray(faces))
    return out


@functools.cache
def visual_mesh_map() -> dict[str, Path]:
    """Every STL file name of the G1's visuals mapped to its OBJ (converting what is missing)."""
    return {p.name: obj_for(p.name) for p in sorted((g1.g1_description_dir() / "meshes").glob("*.STL"))}
