"""The diagram renderer: the graph read from pydrake, the SVG it draws, and the files written."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Gain, Integrator, Multiplexer

from oc_drake.diagram_svg import (
    DiagramGraph,
    Edge,
    SystemNode,
    diagram_graph,
    render_svg,
    sorted_dot_edges,
    stable_names,
    write_diagram,
)

SVG = "{http://www.w3.org/2000/svg}"


def _feedback_diagram(gain_name: str = "gain", export: bool = False):
    """constant -> adder -> integrator -> gain -> adder (a loop), returned with the wires made."""
    builder = DiagramBuilder()
    const = builder.AddSystem(ConstantVectorSource([1.0]))
    const.set_name("constant")
    adder = builder.AddSystem(Adder(2, 1))
    adder.set_name("adder")
    integ = builder.AddSystem(Integrator(1))
    integ.set_name("integrator")
    gain = builder.AddSystem(Gain(-0.5, 1))
    gain.set_name(gain_name)
    wires = [
        (const.get_output_port(), adder.get_input_port(0)),
        (gain.get_output_port(), adder.get_input_port(1)),
        (adder.get_output_port(), integ.get_input_port()),
        (integ.get_output_port(), gain.get_input_port()),
    ]
    for src, dst in wires:
        builder.Connect(src, dst)
    if export:
        builder.ExportOutput(integ.get_output_port(), "y")
    diagram = builder.Build()
    diagram.set_name("feedback")
    made = {(s.get_system().get_name(), s.get_name(), d.get_system().get_name(), d.get_name()) for s, d in wires}
    return diagram, made


def _edge_paths(root: ET.Element) -> list[ET.Element]:
    return [p for p in root.iter(f"{SVG}path") if p.find(f"{SVG}title") is not None]


def _texts(root: ET.Element) -> set[str]:
    return {t.text or "" for t in root.iter(f"{SVG}text")}


def test_diagram_graph_finds_systems_and_exactly_the_connections():
    diagram, made = _feedback_diagram()
    graph = diagram_graph(diagram)
    assert [s.name for s in graph.systems] == ["adder", "constant", "gain", "integrator"]
    assert {(e.src, e.src_port, e.dst, e.dst_port) for e in graph.edges} == made
    assert len(graph.edges) == len(made)
    adder = next(s for s in graph.systems if s.name == "adder")
    assert adder.inputs == ("u0", "u1") and adder.outputs == ("sum",)
    assert graph.inputs == () and graph.outputs == ()


def test_diagram_graph_reads_exported_ports_and_is_deterministic():
    diagram, _ = _feedback_diagram(export=True)
    graph = diagram_graph(diagram)
    assert [(p.name, p.system, p.port) for p in graph.outputs] == [("y", "integrator", "y0")]
    assert graph == diagram_graph(diagram)
    assert list(graph.edges) == sorted(graph.edges)


def test_render_svg_parses_names_every_system_and_one_titled_path_per_edge():
    diagram, made = _feedback_diagram(export=True)
    graph = diagram_graph(diagram)
    svg = render_svg(graph, title="feedback")
    root = ET.fromstring(svg)
    assert root.tag == f"{SVG}svg"
    texts = _texts(root)
    for system in graph.systems:
        assert system.name in texts
        for port in system.inputs + system.outputs:
            assert port in texts
    paths = _edge_paths(root)
    assert len(paths) == len(made)
    assert {p.find(f"{SVG}title").text for p in paths} == {e.label() for e in graph.edges}
    assert all(p.get("marker-end", "").startswith("url(#") for p in paths)
    assert "http" not in svg.replace('xmlns="http://www.w3.org/2000/svg"', "")  # nothing external


def test_render_svg_layers_forward_edges_and_routes_the_loop_back():
    graph = diagram_graph(_feedback_diagram()[0])
    root = ET.fromstring(render_svg(graph))
    # The loop adder -> integrator -> gain -> adder has exactly one edge that goes back a column.
    back = [p for p in _edge_paths(root) if "back" in (p.get("class") or "")]
    assert [p.find(f"{SVG}title").text for p in back] == ["gain.y0 -> adder.u1"]
    # Boxes get taller with more ports: the adder (two inputs) is taller than the gain (one).
    rects = {}
    for group in root.iter(f"{SVG}g"):
        rect, name = group.find(f"{SVG}rect"), group.find(f"{SVG}text")
        if rect is not None and name is not None:
            rects[name.text] = rect
    assert float(rects["adder"].get("height")) > float(rects["gain"].get("height"))
    assert float(rects["constant"].get("x")) < float(rects["adder"].get("x")) < float(rects["integrator"].get("x"))
    assert float(rects["integrator"].get("x")) < float(rects["gain"].get("x"))


def test_render_svg_escapes_names():
    diagram, _ = _feedback_diagram(gain_name="a<b&c")
    svg = render_svg(diagram_graph(diagram), title="t<&>")
    root = ET.fromstring(svg)
    assert "a<b&c" in _texts(root)
    assert "a&lt;b&amp;c" in svg
    assert "a<b&c.y0 -> adder.u1" in {p.find(f"{SVG}title").text for p in _edge_paths(root)}


def test_render_svg_rejects_edges_to_unknown_ports():
    graph = DiagramGraph(systems=(SystemNode("a", (), ("y",)),), edges=(Edge("a", "y", "b", "u"),))
    with pytest.raises(ValueError, match="a.y -> b.u"):
        render_svg(graph)


def test_write_diagram_writes_svg_and_dot_with_our_renderer(tmp_path, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda *args, **kwargs: None)
    diagram, made = _feedback_diagram()
    out = tmp_path / "nested" / "diagram.svg"
    assert write_diagram(diagram, out) == out
    root = ET.fromstring(out.read_text(encoding="utf-8"))
    assert len(_edge_paths(root)) == len(made)
    assert out.with_suffix(".dot").read_text(encoding="utf-8").startswith("digraph")


def test_write_diagram_uses_dot_when_present(tmp_path, monkeypatch):
    calls = []

    def fake_run(cmd, **kwargs):
        calls.append((cmd, kwargs))
        return subprocess.CompletedProcess(cmd, 0, stdout="<svg>from dot</svg>", stderr="")

    monkeypatch.setattr(shutil, "which", lambda name, *args, **kwargs: "/opt/graphviz/dot" if name == "dot" else None)
    monkeypatch.setattr(subprocess, "run", fake_run)
    diagram, _ = _feedback_diagram()
    out = write_diagram(diagram, tmp_path / "d.svg")
    assert out.read_text(encoding="utf-8") == "<svg>from dot</svg>"
    [(cmd, kwargs)] = calls
    assert cmd == ["/opt/graphviz/dot", "-Tsvg"]
    assert kwargs["input"] == (tmp_path / "d.dot").read_text(encoding="utf-8")
    assert kwargs["timeout"] == 60 and kwargs["check"] is True


def test_write_diagram_rejects_non_svg(tmp_path):
    diagram, _ = _feedback_diagram()
    target = tmp_path / "diagram.png"
    with pytest.raises(ValueError, match="diagram.png"):
        write_diagram(diagram, target)
    assert not target.exists() and not target.with_suffix(".dot").exists()


def test_render_svg_draws_the_kinematic_loop():
    from oc_drake.planning.scenarios import random_scenario
    from oc_drake.systems.closed_loop import build_kinematic_loop
    from oc_drake.tasks.stages import single_skill_task

    scene, goal = random_scenario("carry-box", 0)
    loop = build_kinematic_loop(scene, single_skill_task(goal))
    root = ET.fromstring(render_svg(diagram_graph(loop.diagram), title=loop.diagram.get_name()))
    texts = _texts(root)
    for name in ("cf_gen", "contact_flow_sampler", "failure_monitor", "kinematic_executor"):
        assert name in texts
    assert len(_edge_paths(root)) == len(loop.diagram.connection_map())


def test_render_svg_routes_a_skip_edge_around_the_box_between():
    graph = DiagramGraph(
        systems=(SystemNode("a", (), ("y",)), SystemNode("b", ("u",), ("y",)), SystemNode("c", ("u0", "u1"), ())),
        edges=(Edge("a", "y", "b", "u"), Edge("a", "y", "c", "u1"), Edge("b", "y", "c", "u0")),
    )
    root = ET.fromstring(render_svg(graph))
    rect_b = next(
        g.find(f"{SVG}rect")
        for g in root.iter(f"{SVG}g")
        if g.find(f"{SVG}text") is not None and g.find(f"{SVG}text").text == "b"
    )
    top, bottom = float(rect_b.get("y")), float(rect_b.get("y")) + float(rect_b.get("height"))
    [skip] = [p for p in _edge_paths(root) if p.find(f"{SVG}title").text == "a.y -> c.u1"]
    channel_y = float(skip.get("d").split(" L")[1].split()[0].split(",")[1])
    assert not top <= channel_y <= bottom
    assert not any("back" in (p.get("class") or "") for p in _edge_paths(root))


def test_stable_names_call_address_named_systems_by_their_type():
    names = [
        "plant",
        "drake/systems/Multiplexer@000055e97e5cdcb0",
        "drake/systems/Gain@00007f00aa000010",
        "drake/systems/Multiplexer@000055e97e5cd000",
        "Gain",
        "an@email",
    ]
    assert stable_names(names) == ["plant", "Multiplexer#1", "Gain#1", "Multiplexer#2", "Gain", "an@email"]
    assert stable_names(["drake/systems/Adder@0000000000000001"]) == ["Adder"]
    assert stable_names(["drake/systems/Adder@01", "Adder#1", "drake/systems/Adder@02"]) == ["Adder#2", "Adder#1", "Adder#3"]


def test_diagram_graph_names_an_unnamed_system_by_its_type():
    builder = DiagramBuilder()
    const = builder.AddSystem(ConstantVectorSource([1.0]))
    const.set_name("constant")
    mux = builder.AddSystem(Multiplexer([1, 1]))  # unnamed: Drake names it after its address
    builder.Connect(const.get_output_port(), mux.get_input_port(0))
    builder.Connect(const.get_output_port(), mux.get_input_port(1))
    diagram = builder.Build()
    assert "@" in mux.get_name()
    graph = diagram_graph(diagram)
    assert [s.name for s in graph.systems] == ["Multiplexer", "constant"]
    assert {e.dst for e in graph.edges} == {"Multiplexer"}


def test_sorted_dot_edges_sorts_each_block_of_wires_by_node_and_port_number():
    text = "\n".join(
        [
            "digraph _10 {",
            "s10 [shape=none];",
            "s9:y0:e -> s10:u1:w",
            "s10:y0:e -> s2:u0:w",
            "s9:y0:e -> s10:u0:w",
            "s2:y1:e -> s9:u0:w",
        ]
        + ["}", "s3:y0:e -> s2:u0:w", "s2:y0:e -> s3:u0:w", "}", ""]
    )
    assert sorted_dot_edges(text) == "\n".join(
        [
            "digraph _10 {",
            "s10 [shape=none];",
            "s2:y1:e -> s9:u0:w",
            "s9:y0:e -> s10:u0:w",
            "s9:y0:e -> s10:u1:w",
            "s10:y0:e -> s2:u0:w",
        ]
        + ["}", "s2:y0:e -> s3:u0:w", "s3:y0:e -> s2:u0:w", "}", ""]
    )


@pytest.mark.parametrize("executor", ["kinematic", "assisted"])
def test_oc_drake_diagram_writes_the_same_bytes_in_two_fresh_processes(tmp_path, executor):
    """Two processes (with different string hashing) write the same SVG and DOT, with no memory address in them."""
    root = Path(__file__).resolve().parents[1]
    outputs = []
    for hash_seed in ("1", "2"):
        out = tmp_path / hash_seed / "diagram.svg"
        env = dict(os.environ, PYTHONPATH=str(root), PYTHONHASHSEED=hash_seed)
        command = [sys.executable, "-m", "oc_drake.cli", "diagram", "--executor", executor, "--out", str(out)]
        result = subprocess.run(command, cwd=root, env=env, capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
        outputs.append((out.read_bytes(), out.with_suffix(".dot").read_bytes()))
    (svg_1, dot_1), (svg_2, dot_2) = outputs
    assert svg_1 == svg_2
    assert dot_1 == dot_2
    assert b"@0000" not in svg_1
