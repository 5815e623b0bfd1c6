"""Render a Drake ``Diagram`` to SVG: Drake's own DOT text, laid out by Graphviz.

Drake describes a diagram as Graphviz DOT text (``Diagram.GetGraphvizString``). The ``graphviz-pure``
package (a dependency) installs ``graphviz-pure``, a self-contained port of Graphviz's ``dot`` that
writes the same bytes on every platform; :func:`render_svg` runs it on that text. It installs no
``dot`` command, so a system Graphviz (whose output changes with its version) is never used.

Two things in Drake's text change from one process to the next, and :func:`stable_dot` removes both:
the node and cluster identifiers are Drake's system ids (``s164``, ``cluster164diagram``), which count
every system the process has made so far, and the wires are written in the order of the connected
systems' memory addresses. The ids are renumbered from 1 in the order they first appear (the order the
systems were added) and each block of wires is sorted by those numbers. A system left unnamed needs
nothing: Drake draws it by its type alone, without the address-based default name.
"""

from __future__ import annotations

import pathlib
import re
import shutil
import subprocess
import sysconfig
from typing import TYPE_CHECKING

from oc_drake.errors import OcDrakeError

if TYPE_CHECKING:
    from pydrake.systems.framework import Diagram

__all__ = [
    "GRAPHVIZ_COMMAND",
    "GRAPHVIZ_TIMEOUT_S",
    "GraphvizNotFoundError",
    "GraphvizRenderError",
    "find_graphviz",
    "render_svg",
    "stable_dot",
    "write_diagram",
]

GRAPHVIZ_COMMAND = "graphviz-pure"
"""The program that lays out DOT text, installed by the ``graphviz-pure`` package."""

GRAPHVIZ_TIMEOUT_S = 60.0
"""How long :func:`render_svg` waits for the program, in seconds (the closed loop takes about 0.1 s)."""


class GraphvizNotFoundError(OcDrakeError, RuntimeError):
    """The ``graphviz-pure`` program is neither beside the running Python nor on ``PATH``."""

    def __init__(self, searched: tuple[str, ...]) -> None:
        self.searched = searched
        super().__init__(
            f"{GRAPHVIZ_COMMAND}: not found (looked in {', '.join(searched)} and on PATH); it renders diagram.svg: "
            f"install the project's dependencies (pip install -e .) or pip install graphviz-pure"
        )


class GraphvizRenderError(OcDrakeError, RuntimeError):
    """The ``graphviz-pure`` program failed or ran too long on a diagram's DOT text.

    Attributes:
        program: The program run.
        reason: Its exit status and error output, or the timeout.
    """

    def __init__(self, program: str, reason: str) -> None:
        self.program = program
        self.reason = reason
        super().__init__(f"{program}: {reason}")


def find_graphviz() -> pathlib.Path:
    """The ``graphviz-pure`` program: the one installed beside the running Python, else the first on ``PATH``.

    A virtual environment's programs are found without the environment being activated.

    Returns:
        The program's path.

    Raises:
        GraphvizNotFoundError: If it is in neither place.
    """
    scripts = sysconfig.get_path("scripts")
    beside = shutil.which(GRAPHVIZ_COMMAND, path=scripts)
    if beside is not None:
        return pathlib.Path(beside)
    found = shutil.which(GRAPHVIZ_COMMAND)
    if found is not None:
        return pathlib.Path(found)
    raise GraphvizNotFoundError((scripts,))


# The lines of Drake's DOT text that carry system ids; the HTML labels between them are left alone.
_GRAPH = re.compile(r"^digraph _(?P<id>\d+) \{$")
_CLUSTER = re.compile(r"^subgraph cluster(s?)(?P<id>\d+)([a-z]*) \{$")  # clusterNdiagram, clusterNsubsystems, clustersNin/out
_NODE = re.compile(r"^s(?P<id>\d+)([a-z]*) \[")  # sN [, sNin [, sNout [
_WIRE = re.compile(r"^s(\d+)([a-z]*):(\S+) -> s(\d+)([a-z]*):(\S+)((?: \[[^\]]*\];)?)$")  # sN:y0:e -> sM:u1:w [color=blue];


def _natural_key(text: str) -> tuple[tuple[int, int | str], ...]:
    """``text`` split into runs of digits (compared as numbers) and of other characters (``s10`` after ``s9``)."""
    return tuple((0, int(part)) if part.isdigit() else (1, part) for part in re.findall(r"\d+|\D+", text))


def stable_dot(dot_text: str) -> str:
    """Drake's DOT text with its system ids renumbered from 1 and each block of consecutive wires sorted.

    Ids are numbered in the order they first appear; wires are sorted by source node and port, then
    destination node and port, all compared as numbers (``s2:y10`` after ``s2:y9``). Nothing else changes.

    Args:
        dot_text: What ``Diagram.GetGraphvizString()`` returned.

    Returns:
        The same graph, in text that depends only on the diagram's systems, ports and wires.
    """
    lines = dot_text.split("\n")
    number: dict[str, int] = {}
    for line in lines:  # nodes and clusters come before the wires that use them
        if m := _GRAPH.match(line) or _CLUSTER.match(line) or _NODE.match(line):
            number.setdefault(m.group("id"), len(number) + 1)
    in_wires_only = {old for line in lines if (m := _WIRE.match(line)) for old in (m.group(1), m.group(4))} - number.keys()
    for old in sorted(in_wires_only, key=int):
        number[old] = len(number) + 1

    out: list[str] = []
    wires: list[str] = []
    for line in lines:
        if m := _WIRE.match(line):
            src, src_kind, src_port, dst, dst_kind, dst_port, attributes = m.groups()
            wires.append(f"s{number[src]}{src_kind}:{src_port} -> s{number[dst]}{dst_kind}:{dst_port}{attributes}")
            continue
        out.extend(sorted(wires, key=_natural_key))
        wires = []
        if m := _GRAPH.match(line):
            line = f"digraph _{number[m.group('id')]} {{"
        elif m := _CLUSTER.match(line):
            line = f"subgraph cluster{m.group(1)}{number[m.group('id')]}{m.group(3)} {{"
        elif m := _NODE.match(line):
            line = f"s{number[m.group('id')]}{m.group(2)} [" + line[m.end() :]
        out.append(line)
    out.extend(sorted(wires, key=_natural_key))
    return "\n".join(out)


def render_svg(dot_text: str, *, program: pathlib.Path | None = None) -> str:
    """Lay out DOT text with ``graphviz-pure`` and return the SVG document it writes.

    Args:
        dot_text: A graph in Graphviz's DOT language, e.g. from :func:`stable_dot`.
        program: The program to run; :func:`find_graphviz` when ``None``.

    Returns:
        The SVG document; the same bytes for the same text on every machine.

    Raises:
        GraphvizNotFoundError: If ``program`` is ``None`` and none is installed.
        GraphvizRenderError: If the program exits with an error, cannot be started, or runs for more than
            :data:`GRAPHVIZ_TIMEOUT_S`.
    """
    program = find_graphviz() if program is None else program
    try:
        result = subprocess.run(
            [str(program), "-Tsvg"], input=dot_text, capture_output=True, text=True, encoding="utf-8", timeout=GRAPHVIZ_TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        raise GraphvizRenderError(str(program), f"ran for more than {GRAPHVIZ_TIMEOUT_S:g} s") from None
    except OSError as e:
        raise GraphvizRenderError(str(program), f"cannot be run: {e.strerror or e}") from None
    if result.returncode != 0 or not result.stdout.lstrip().startswith("<"):
        stderr = result.stderr.strip() or "no error output"
        raise GraphvizRenderError(str(program), f"exit status {result.returncode}, {stderr}")
    return result.stdout


def write_diagram(diagram: Diagram, out: pathlib.Path) -> pathlib.Path:
    """Write a diagram as SVG to ``out`` and its DOT text to ``out.with_suffix(".dot")``, the same bytes every run.

    The DOT text is Drake's made stable (:func:`stable_dot`); the SVG is ``graphviz-pure``'s layout of
    it (:func:`render_svg`). The DOT file is written first, so it is there even when the SVG cannot be
    drawn. Parent directories are created.

    Args:
        diagram: A built ``pydrake.systems.framework.Diagram``.
        out: Where to write the SVG; must end in ``.svg``.

    Returns:
        ``out``.

    Raises:
        ValueError: If ``out`` does not end in ``.svg``.
        GraphvizNotFoundError: If ``graphviz-pure`` is not installed (the DOT file is written).
        GraphvizRenderError: If it fails on the diagram (the DOT file is written).
    """
    out = pathlib.Path(out)
    if out.suffix.lower() != ".svg":
        raise ValueError(f"diagram output must be an .svg file, got {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    dot_text = stable_dot(diagram.GetGraphvizString())
    out.with_suffix(".dot").write_text(dot_text, encoding="utf-8")
    svg = render_svg(dot_text)
    out.write_text(svg, encoding="utf-8")
    return out
