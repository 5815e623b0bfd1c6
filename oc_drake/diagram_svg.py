"""Render a Drake ``Diagram`` to a self-contained SVG, without Graphviz.

Drake describes a diagram as Graphviz DOT text (``Diagram.GetGraphvizString``), but turning DOT into
a picture needs Graphviz's ``dot``, a system binary that is not on PyPI and that our machines cannot
install. So this module reads the diagram's systems and wires straight from pydrake
(:func:`diagram_graph`), lays them out in columns with a simple layered layout and draws the SVG itself
(:func:`render_svg`). :func:`write_diagram` writes the DOT text next to the SVG either way, and when
``dot`` is on ``PATH`` it lets Graphviz draw the SVG instead.

The layout: feedback edges are found by a depth-first search and left out of the layering (they are
still drawn, routed below the boxes); every system sits in the column given by the longest forward path
that reaches it; systems within a column are ordered by the mean row of their neighbours in the
columns beside it, a cheap way to cut crossings.

Both files are the same bytes from one process to the next for the same diagram. Drake names a system
left unnamed after its address (``drake/systems/Multiplexer@000055e97e5cdcb0``): :func:`diagram_graph`
calls it by its class instead (``Multiplexer``, numbered in the order the systems were added when several
share it). Drake writes the DOT wires in the order of the systems' addresses: :func:`write_diagram` sorts
them by their node and port numbers.
"""

from __future__ import annotations

import pathlib
import re
import shutil
import subprocess
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING
from xml.sax.saxutils import escape

if TYPE_CHECKING:
    from pydrake.systems.framework import Diagram, System

__all__ = [
    "DiagramGraph",
    "Edge",
    "ExportedPort",
    "SystemNode",
    "diagram_graph",
    "render_svg",
    "sorted_dot_edges",
    "stable_names",
    "write_diagram",
]


@dataclass(frozen=True, order=True)
class SystemNode:
    """One system of a diagram and the names of its ports, in port-index order."""

    name: str
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()


@dataclass(frozen=True, order=True)
class Edge:
    """One wire: an output port of ``src`` connected to an input port of ``dst``."""

    src: str
    src_port: str
    dst: str
    dst_port: str

    def label(self) -> str:
        """The wire as ``"src.port -> dst.port"``."""
        return f"{self.src}.{self.src_port} -> {self.dst}.{self.dst_port}"


@dataclass(frozen=True, order=True)
class ExportedPort:
    """A port of the diagram itself, exported from port ``port`` of the inner system ``system``."""

    name: str
    system: str
    port: str


@dataclass(frozen=True)
class DiagramGraph:
    """The systems of a diagram and the wires between them, sorted.

    Attributes:
        systems: Every system, sorted by name.
        edges: Every internal connection, sorted.
        inputs: The diagram's exported input ports (one entry per inner port an input feeds).
        outputs: The diagram's exported output ports.
    """

    systems: tuple[SystemNode, ...]
    edges: tuple[Edge, ...]
    inputs: tuple[ExportedPort, ...] = field(default=())
    outputs: tuple[ExportedPort, ...] = field(default=())


_ADDRESS_NAME = re.compile(r"^(?:.*/)?([^/@]+)@[0-9a-fA-F]+$")
"""Drake's default name of a system left unnamed: its C++ type's path, ``@`` and its address in hexadecimal."""


def stable_names(names: Sequence[str]) -> list[str]:
    """``names`` with each of Drake's address-based default names replaced by its type, the same in every process.

    ``drake/systems/Multiplexer@000055e97e5cdcb0`` becomes ``Multiplexer``; when several would
    share a name (or take one already in ``names``), they become ``Multiplexer#1``, ``Multiplexer#2``, ...
    in the order of ``names`` (a diagram's `GetSystems` order: the order the systems were added).
    Every other name is kept.

    Args:
        names: The systems' names, in a stable order.

    Returns:
        The new names, one per name, all different when ``names`` are.
    """
    kinds = [m.group(1) if (m := _ADDRESS_NAME.match(name)) else None for name in names]
    taken = {name for name, kind in zip(names, kinds, strict=True) if kind is None}
    count: dict[str, int] = {}
    for kind in kinds:
        if kind is not None:
            count[kind] = count.get(kind, 0) + 1
    out: list[str] = []
    number: dict[str, int] = {}
    for name, kind in zip(names, kinds, strict=True):
        if kind is None:
            out.append(name)
            continue
        if count[kind] == 1 and kind not in taken:
            out.append(kind)
            continue
        while True:
            number[kind] = number.get(kind, 0) + 1
            candidate = f"{kind}#{number[kind]}"
            if candidate not in taken:
                break
        out.append(candidate)
    return out


def diagram_graph(diagram: Diagram) -> DiagramGraph:
    """Read the systems, connections and exported ports of a built Drake diagram.

    A system Drake named after its address is named by :func:`stable_names`.

    Args:
        diagram: A built ``pydrake.systems.framework.Diagram``.

    Returns:
        The diagram's graph, with systems sorted by name and edges sorted by their fields.
    """
    members = list(diagram.GetSystems())
    drake_names = [s.get_name() for s in members]  # unique within a diagram
    names = dict(zip(drake_names, stable_names(drake_names), strict=True))

    def name(system: System) -> str:
        return names[system.get_name()]

    systems = []
    for system in members:
        inputs = tuple(system.get_input_port(i).get_name() for i in range(system.num_input_ports()))
        outputs = tuple(system.get_output_port(i).get_name() for i in range(system.num_output_ports()))
        systems.append(SystemNode(name(system), inputs, outputs))
    edges = []
    for (dst, input_index), (src, output_index) in diagram.connection_map().items():
        src_port = src.get_output_port(int(output_index)).get_name()
        dst_port = dst.get_input_port(int(input_index)).get_name()
        edges.append(Edge(name(src), src_port, name(dst), dst_port))
    exported_inputs = []
    for i in range(diagram.num_input_ports()):
        port = diagram.get_input_port(i)
        for system, index in diagram.GetInputPortLocators(port.get_index()):
            exported_inputs.append(ExportedPort(port.get_name(), name(system), system.get_input_port(int(index)).get_name()))
    exported_outputs = []
    for i in range(diagram.num_output_ports()):
        port = diagram.get_output_port(i)
        system, index = diagram.get_output_port_locator(port.get_index())
        exported_outputs.append(ExportedPort(port.get_name(), name(system), system.get_output_port(int(index)).get_name()))
    return DiagramGraph(
        systems=tuple(sorted(systems)),
        edges=tuple(sorted(edges)),
        inputs=tuple(sorted(exported_inputs)),
        outputs=tuple(sorted(exported_outputs)),
    )


# Layout constants, in SVG user units (pixels). Text is monospace, so widths can be estimated.
_FONT_SIZE = 11
_NAME_FONT_SIZE = 12
_CHAR_W = 0.62 * _FONT_SIZE
_NAME_CHAR_W = 0.66 * _NAME_FONT_SIZE
_HEADER_H = 26.0
_PORT_ROW_H = 18.0
_BOX_PAD = 10.0
_PORT_R = 3.5
_MIN_BOX_W = 120.0
_COL_GAP = 120.0
_ROW_GAP = 36.0
_MARGIN = 24.0
_TITLE_H = 28.0
_LANE_GAP = 14.0
_CHANNEL_GAP = 7.0
_CLEARANCE = 8.0
_BACK_BEND = 48.0


def _free_y(blocked: Sequence[tuple[float, float]], target: float, taken: Sequence[tuple[float, float, float]]) -> float:
    """The height nearest ``target`` outside every ``blocked`` span and not on a channel already ``taken``."""
    merged: list[list[float]] = []
    for lo, hi in sorted(blocked):
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])

    def free(y: float) -> bool:
        return all(not lo < y < hi for lo, hi in merged) and all(abs(y - t) >= _CHANNEL_GAP for t, _, _ in taken)

    candidates = [target] + [edge for lo, hi in merged for edge in (lo, hi)]
    points = [y + k * _CHANNEL_GAP for y in candidates for k in range(-20, 21)]
    free_points = [y for y in points if free(y)]
    if free_points:
        return min(free_points, key=lambda y: (abs(y - target), y))
    return max(hi for _, hi in merged) + _CHANNEL_GAP if merged else target


@dataclass(frozen=True)
class _Box:
    """Where one system is drawn."""

    x: float
    y: float
    w: float
    h: float

    def input_at(self, i: int) -> tuple[float, float]:
        return self.x, self.y + _HEADER_H + (i + 0.5) * _PORT_ROW_H

    def output_at(self, i: int) -> tuple[float, float]:
        return self.x + self.w, self.y + _HEADER_H + (i + 0.5) * _PORT_ROW_H


def _text_w(text: str, char_w: float = _CHAR_W) -> float:
    return len(text) * char_w


def _box_size(node: SystemNode) -> tuple[float, float]:
    """Width and height of a system's box; the height grows with its port count."""
    widest_in = max((_text_w(p) for p in node.inputs), default=0.0)
    widest_out = max((_text_w(p) for p in node.outputs), default=0.0)
    w = max(_MIN_BOX_W, _text_w(node.name, _NAME_CHAR_W) + 2 * _BOX_PAD, widest_in + widest_out + 4 * _BOX_PAD)
    rows = max(len(node.inputs), len(node.outputs), 1)
    return w, _HEADER_H + rows * _PORT_ROW_H + _BOX_PAD / 2


def _layer(names: Sequence[str], edges: Iterable[Edge]) -> tuple[dict[str, int], set[tuple[str, str]], list[str]]:
    """Columns by longest path over the graph less its DFS back edges.

    Returns:
        The column of each system, the (src, dst) pairs dropped as back edges (self-loops included),
        and the systems in a topological order of what is left.
    """
    succ: dict[str, set[str]] = {n: set() for n in names}
    degree = dict.fromkeys(names, 0)
    has_input = dict.fromkeys(names, False)
    back: set[tuple[str, str]] = set()
    for e in edges:
        if e.src == e.dst:
            back.add((e.src, e.dst))
            continue
        succ[e.src].add(e.dst)
        degree[e.src] += 1
        degree[e.dst] -= 1
        has_input[e.dst] = True
    # Start from sources, then from systems that feed more wires than they take (few back edges that way).
    roots = sorted(names, key=lambda n: (has_input[n], -degree[n], n))
    state: dict[str, int] = {}  # 1: on the DFS stack, 2: finished
    postorder: list[str] = []
    for root in roots:
        if root in state:
            continue
        state[root] = 1
        stack = [(root, iter(sorted(succ[root])))]
        while stack:
            node, children = stack[-1]
            for child in children:
                seen = state.get(child)
                if seen is None:
                    state[child] = 1
                    stack.append((child, iter(sorted(succ[child]))))
                    break
                if seen == 1:
                    back.add((node, child))
            else:
                state[node] = 2
                postorder.append(node)
                stack.pop()
    topo = postorder[::-1]
    column = dict.fromkeys(names, 0)
    for node in topo:
        for child in succ[node]:
            if (node, child) not in back:
                column[child] = max(column[child], column[node] + 1)
    return column, back, topo


def _order_columns(column: dict[str, int], topo: list[str], forward: set[tuple[str, str]], sweeps: int = 2) -> list[list[str]]:
    """Systems per column, ordered by the mean row of their neighbours (a barycentre sweep each way)."""
    n_cols = max(column.values(), default=-1) + 1
    cols: list[list[str]] = [[] for _ in range(n_cols)]
    for node in topo:
        cols[column[node]].append(node)
    preds: dict[str, list[str]] = {n: [] for n in column}
    succs: dict[str, list[str]] = {n: [] for n in column}
    for src, dst in sorted(forward):
        preds[dst].append(src)
        succs[src].append(dst)

    def reorder(col: list[str], neighbours: dict[str, list[str]], row: dict[str, int]) -> list[str]:
        def key(node: str) -> float:
            rows = [row[m] for m in neighbours[node] if m in row]
            return sum(rows) / len(rows) if rows else float(row[node])

        return sorted(col, key=key)  # stable: ties keep their order

    for _ in range(sweeps):
        for c in range(1, n_cols):
            row = {n: i for col in cols for i, n in enumerate(col)}
            cols[c] = reorder(cols[c], preds, row)
        for c in range(n_cols - 2, -1, -1):
            row = {n: i for col in cols for i, n in enumerate(col)}
            cols[c] = reorder(cols[c], succs, row)
    return cols


def _f(value: float) -> str:
    return f"{value:.1f}"


_STYLE = """
.box { fill: #f7fafc; stroke: #2d3748; stroke-width: 1.2; }
.name { font-weight: bold; font-size: 12px; fill: #1a202c; }
.port { font-size: 11px; fill: #2d3748; }
.pin { fill: #ffffff; stroke: #2d3748; stroke-width: 1; }
.edge { fill: none; stroke: #4a5568; stroke-width: 1.3; }
.edge.back { stroke: #c05621; stroke-dasharray: 5 3; }
.edge:hover { stroke-width: 3; }
.exported { font-size: 11px; font-style: italic; fill: #2b6cb0; }
.stub { stroke: #2b6cb0; stroke-width: 1.3; }
.title { font-weight: bold; font-size: 14px; fill: #1a202c; }
"""


def render_svg(graph: DiagramGraph, *, title: str = "") -> str:
    """Draw a diagram graph as a self-contained SVG document.

    Each system is a rounded box with its name in bold and its input (left) and output (right) ports;
    each edge is one ``<path>`` of cubic Beziers from output to input, with an arrowhead and a
    ``<title>`` ``"src.port -> dst.port"``. Edges that skip columns pass the columns between in a free
    horizontal channel; feedback edges are dashed and routed below the boxes.

    Args:
        graph: The graph to draw, e.g. from :func:`diagram_graph`.
        title: Text drawn above the diagram (and used as the document's title), if not empty.

    Returns:
        The SVG document as a string.

    Raises:
        ValueError: If an edge or exported port names a system or port the graph does not have.
    """
    nodes = {node.name: node for node in graph.systems}
    in_index = {(n.name, p): i for n in graph.systems for i, p in enumerate(n.inputs)}
    out_index = {(n.name, p): i for n in graph.systems for i, p in enumerate(n.outputs)}
    for e in graph.edges:
        if (e.src, e.src_port) not in out_index or (e.dst, e.dst_port) not in in_index:
            raise ValueError(f"edge {e.label()} names a system or port not in the graph")
    for port in graph.inputs:
        if (port.system, port.port) not in in_index:
            raise ValueError(f"exported input {port.name!r} feeds {port.system}.{port.port}, not in the graph")
    for port in graph.outputs:
        if (port.system, port.port) not in out_index:
            raise ValueError(f"exported output {port.name!r} comes from {port.system}.{port.port}, not in the graph")

    names = [node.name for node in graph.systems]
    column, back, topo = _layer(names, graph.edges)
    forward = {(e.src, e.dst) for e in graph.edges if (e.src, e.dst) not in back}
    cols = _order_columns(column, topo, forward)

    sizes = {name: _box_size(nodes[name]) for name in names}
    col_w = [max((sizes[n][0] for n in col), default=0.0) for col in cols]
    col_h = [sum(sizes[n][1] for n in col) + _ROW_GAP * max(len(col) - 1, 0) for col in cols]
    content_h = max(col_h, default=0.0)
    is_back = [column[e.dst] <= column[e.src] for e in graph.edges]
    loop_room = _BACK_BEND if any(is_back) else 0.0  # feedback curves bulge past the outer columns
    left = _MARGIN + max([loop_room] + [_text_w(p.name) + 28 for p in graph.inputs])
    right_extra = max([loop_room] + [_text_w(p.name) + 28 for p in graph.outputs])
    top = _MARGIN + (_TITLE_H if title else 0.0)

    boxes: dict[str, _Box] = {}
    col_x: list[float] = []
    x = left
    for c, col in enumerate(cols):
        col_x.append(x)
        y = top + (content_h - col_h[c]) / 2
        for name in col:
            w, h = sizes[name]
            boxes[name] = _Box(x + (col_w[c] - w) / 2, y, w, h)
            y += h + _ROW_GAP
        x += col_w[c] + _COL_GAP
    content_w = sum(col_w) + _COL_GAP * max(len(cols) - 1, 0)
    blocked = [[(boxes[n].y - _CLEARANCE, boxes[n].y + boxes[n].h + _CLEARANCE) for n in col] for col in cols]

    # Edges first, so boxes and pins sit on top of their ends. Forward edges that skip columns run
    # through a free horizontal channel past the columns between; back edges go round below.
    paths: list[tuple[Edge, str, bool]] = []
    channels: list[tuple[float, float, float]] = []  # (y, x from, x to) of the channels taken so far
    bottom = top + content_h
    for e, back_edge in zip(graph.edges, is_back, strict=True):
        if back_edge:
            continue
        sx, sy = boxes[e.src].output_at(out_index[(e.src, e.src_port)])
        dx, dy = boxes[e.dst].input_at(in_index[(e.dst, e.dst_port)])
        dx -= _PORT_R  # the arrow's tip touches the pin
        c_src, c_dst = column[e.src], column[e.dst]
        if c_dst == c_src + 1:
            bend = max(40.0, (dx - sx) / 2)
            d = f"M{_f(sx)},{_f(sy)} C{_f(sx + bend)},{_f(sy)} {_f(dx - bend)},{_f(dy)} {_f(dx)},{_f(dy)}"
        else:
            xa = col_x[c_src + 1] - _COL_GAP / 4
            xb = col_x[c_dst - 1] + col_w[c_dst - 1] + _COL_GAP / 4
            between = [span for c in range(c_src + 1, c_dst) for span in blocked[c]]
            cy = max(_free_y(between, (sy + dy) / 2, [(y, a, b) for y, a, b in channels if a < xb and xa < b]), 4.0)
            channels.append((cy, xa, xb))
            bottom = max(bottom, cy)
            b1, b2 = (xa - sx) / 2, (dx - xb) / 2
            d = (
                f"M{_f(sx)},{_f(sy)} C{_f(sx + b1)},{_f(sy)} {_f(xa - b1)},{_f(cy)} {_f(xa)},{_f(cy)} "
                f"L{_f(xb)},{_f(cy)} C{_f(xb + b2)},{_f(cy)} {_f(dx - b2)},{_f(dy)} {_f(dx)},{_f(dy)}"
            )
        paths.append((e, d, False))
    lane_y = bottom + _LANE_GAP
    for e, back_edge in zip(graph.edges, is_back, strict=True):
        if not back_edge:
            continue
        # Back to an earlier column (or the same one): out right, down to a lane below every box and
        # channel, along it to the left, and up into the input.
        sx, sy = boxes[e.src].output_at(out_index[(e.src, e.src_port)])
        dx, dy = boxes[e.dst].input_at(in_index[(e.dst, e.dst_port)])
        dx -= _PORT_R
        k = _BACK_BEND
        d = (
            f"M{_f(sx)},{_f(sy)} C{_f(sx + k)},{_f(sy)} {_f(sx + k)},{_f(lane_y)} {_f(sx)},{_f(lane_y)} "
            f"L{_f(dx)},{_f(lane_y)} C{_f(dx - k)},{_f(lane_y)} {_f(dx - k)},{_f(dy)} {_f(dx)},{_f(dy)}"
        )
        paths.append((e, d, True))
        bottom = lane_y
        lane_y += _LANE_GAP
    paths.sort(key=lambda item: item[0])

    width = left + content_w + right_extra + _MARGIN
    height = max(bottom, top + content_h) + _MARGIN
    width = max(width, 2 * _MARGIN + (_text_w(title, 0.62 * 14) if title else 0.0))

    out: list[str] = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{_f(width)}" height="{_f(height)}" '
        f'viewBox="0 0 {_f(width)} {_f(height)}" font-family="ui-monospace, Menlo, Consolas, \'DejaVu Sans Mono\', monospace" '
        f'font-size="{_FONT_SIZE}">'
    ]
    if title:
        out.append(f"<title>{escape(title)}</title>")
    out.append(f"<style>{_STYLE}</style>")
    out.append(
        "<defs>"
        '<marker id="arrow" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7" orient="auto">'
        '<path d="M0,0 L10,5 L0,10 z" fill="#4a5568"/></marker>'
        '<marker id="arrow-back" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7" orient="auto">'
        '<path d="M0,0 L10,5 L0,10 z" fill="#c05621"/></marker>'
        "</defs>"
    )
    out.append(f'<rect x="0" y="0" width="{_f(width)}" height="{_f(height)}" fill="#ffffff"/>')
    if title:
        out.append(f'<text class="title" x="{_f(_MARGIN)}" y="{_f(_MARGIN + 14)}">{escape(title)}</text>')

    out.append('<g class="edges">')
    for e, d, back_edge in paths:
        css, marker = ("edge back", "arrow-back") if back_edge else ("edge", "arrow")
        out.append(f'<path class="{css}" d="{d}" marker-end="url(#{marker})"><title>{escape(e.label())}</title></path>')
    out.append("</g>")

    out.append('<g class="systems">')
    for name in names:
        node, box = nodes[name], boxes[name]
        out.append("<g>")
        out.append(f'<rect class="box" x="{_f(box.x)}" y="{_f(box.y)}" width="{_f(box.w)}" height="{_f(box.h)}" rx="8" ry="8"/>')
        out.append(
            f'<text class="name" x="{_f(box.x + box.w / 2)}" y="{_f(box.y + 17)}" text-anchor="middle">{escape(name)}</text>'
        )
        for i, port_name in enumerate(node.inputs):
            px, py = box.input_at(i)
            out.append(f'<circle class="pin" cx="{_f(px)}" cy="{_f(py)}" r="{_PORT_R}"/>')
            out.append(f'<text class="port" x="{_f(px + 8)}" y="{_f(py + 4)}">{escape(port_name)}</text>')
        for i, port_name in enumerate(node.outputs):
            px, py = box.output_at(i)
            out.append(f'<circle class="pin" cx="{_f(px)}" cy="{_f(py)}" r="{_PORT_R}"/>')
            out.append(f'<text class="port" x="{_f(px - 8)}" y="{_f(py + 4)}" text-anchor="end">{escape(port_name)}</text>')
        out.append("</g>")
    out.append("</g>")

    if graph.inputs or graph.outputs:
        out.append('<g class="exports">')
        for port in graph.inputs:
            px, py = boxes[port.system].input_at(in_index[(port.system, port.port)])
            label = f"diagram input {port.name} -> {port.system}.{port.port}"
            out.append(
                f'<g><title>{escape(label)}</title><line class="stub" x1="{_f(px - 20)}" y1="{_f(py)}" x2="{_f(px - _PORT_R)}" '
                f'y2="{_f(py)}"/><text class="exported" x="{_f(px - 24)}" y="{_f(py + 4)}" text-anchor="end">'
                f"{escape(port.name)}</text></g>"
            )
        for port in graph.outputs:
            px, py = boxes[port.system].output_at(out_index[(port.system, port.port)])
            label = f"{port.system}.{port.port} -> diagram output {port.name}"
            out.append(
                f'<g><title>{escape(label)}</title><line class="stub" x1="{_f(px + _PORT_R)}" y1="{_f(py)}" x2="{_f(px + 20)}" '
                f'y2="{_f(py)}"/><text class="exported" x="{_f(px + 24)}" y="{_f(py - 4)}">{escape(port.name)}</text></g>'
            )
        out.append("</g>")

    out.append("</svg>")
    return "\n".join(out) + "\n"


_DOT_EDGE = re.compile(r"^\S+ -> \S+$")
"""A wire of Drake's DOT text: ``s4:y0:e -> s6:u0:w`` (node, port, compass point at each end)."""


def _natural_key(text: str) -> tuple[tuple[int, int | str], ...]:
    """``text`` split into runs of digits (compared as numbers) and of other characters (``s10`` after ``s9``)."""
    return tuple((0, int(part)) if part.isdigit() else (1, part) for part in re.findall(r"\d+|\D+", text))


def sorted_dot_edges(dot_text: str) -> str:
    """Drake's DOT text with each block of consecutive wire lines sorted by node and port number, source first.

    Drake writes the wires in the order of the connected systems' memory addresses, which changes from
    one process to the next; the nodes, their ports and everything else stay as Drake wrote them.
    """
    lines = dot_text.split("\n")
    out: list[str] = []
    block: list[str] = []
    for line in lines:
        if _DOT_EDGE.match(line):
            block.append(line)
            continue
        out.extend(sorted(block, key=_natural_key))
        block = []
        out.append(line)
    out.extend(sorted(block, key=_natural_key))
    return "\n".join(out)


def write_diagram(diagram: Diagram, out: pathlib.Path) -> pathlib.Path:
    """Write a diagram as SVG to ``out`` and its Graphviz DOT text to ``out.with_suffix(".dot")``, the same bytes every run.

    The DOT text is Drake's with its wires sorted (:func:`sorted_dot_edges`).

    The SVG comes from Graphviz's ``dot -Tsvg`` when ``dot`` is on ``PATH``, else from
    :func:`render_svg`. Parent directories are created.

    Args:
        diagram: A built ``pydrake.systems.framework.Diagram``.
        out: Where to write the SVG; must end in ``.svg``.

    Returns:
        ``out``.

    Raises:
        ValueError: If ``out`` does not end in ``.svg``.
        subprocess.CalledProcessError: If ``dot`` is present but fails.
        subprocess.TimeoutExpired: If ``dot`` runs for more than 60 s.
    """
    out = pathlib.Path(out)
    if out.suffix.lower() != ".svg":
        raise ValueError(f"diagram output must be an .svg file, got {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    dot_text = sorted_dot_edges(diagram.GetGraphvizString())
    out.with_suffix(".dot").write_text(dot_text, encoding="utf-8")
    dot = shutil.which("dot")
    if dot is not None:
        result = subprocess.run([dot, "-Tsvg"], input=dot_text, capture_output=True, text=True, timeout=60, check=True)
        svg = result.stdout
    else:
        svg = render_svg(diagram_graph(diagram), title=diagram.get_name())
    out.write_text(svg, encoding="utf-8")
    return out
