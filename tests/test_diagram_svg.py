"""The diagram renderer: Drake's DOT text made stable, laid out by graphviz-pure, and the files written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Gain, Integrator, Multiplexer

from oc_drake.diagram_svg import (
    GRAPHVIZ_COMMAND,
    GraphvizNotFoundError,
    GraphvizRenderError,
    find_graphviz,
    render_svg,
    stable_dot,
    write_diagram,
)
from oc_drake.errors import OcDrakeError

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


def _texts(root: ET.Element) -> list[str]:
    return [t.text or "" for t in root.iter(f"{SVG}text")]


def _groups(root: ET.Element, css_class: str) -> list[ET.Element]:
    return [g for g in root.iter(f"{SVG}g") if g.get("class") == css_class]


def _node_titles(root: ET.Element) -> dict[str, str]:
    """SVG node id (``s2``) -> the system name its label shows (``name=...``)."""
    out = {}
    for group in _groups(root, "node"):
        names = [t[len("name=") :] for t in _texts(group) if t.startswith("name=")]
        out[group.find(f"{SVG}title").text] = names[0] if names else ""
    return out


def _wires_drawn(root: ET.Element, names: dict[str, str]) -> set[tuple[str, str]]:
    """(source system, destination system) of each drawn edge, from the edge titles ``s2:y0:e->s3:u0:w``."""
    out = set()
    for group in _groups(root, "edge"):
        src, dst = group.find(f"{SVG}title").text.split("->")
        out.add((names[src.split(":")[0]], names[dst.split(":")[0]]))
    return out


def test_stable_dot_renumbers_ids_in_order_and_sorts_each_block_of_wires():
    text = "\n".join(
        [
            "digraph _40 {",
            "subgraph cluster40diagram {",
            "label=<<B>s9 [x]</B>>;",  # label text that looks like a node is not a node line
            "subgraph cluster37diagram {",
            "subgraph clusters37in {",
            "s37in [shape=none, label=<",
            ">];",
            "}",
            "s12 [shape=none, border=0, label=<",
            ">];",
            "s9 [shape=none, border=0, label=<",
            ">];",
            "s9:y0:e -> s12:u1:w",
            "s37in:0:e -> s12:u0:w [color=blue];",
            "s9:y0:e -> s12:u0:w",
            "}",
            "s38 [shape=none, border=0, label=<",
            ">];",
            "s38:y10:e -> s37in:0:w",
            "s38:y9:e -> s37in:0:w",
            "}",
            "}",
            "",
        ]
    )
    # Ids by first appearance: 40 -> 1, 37 -> 2, 12 -> 3, 9 -> 4, 38 -> 5; y9 before y10.
    assert stable_dot(text) == "\n".join(
        [
            "digraph _1 {",
            "subgraph cluster1diagram {",
            "label=<<B>s9 [x]</B>>;",
            "subgraph cluster2diagram {",
            "subgraph clusters2in {",
            "s2in [shape=none, label=<",
            ">];",
            "}",
            "s3 [shape=none, border=0, label=<",
            ">];",
            "s4 [shape=none, border=0, label=<",
            ">];",
            "s2in:0:e -> s3:u0:w [color=blue];",
            "s4:y0:e -> s3:u0:w",
            "s4:y0:e -> s3:u1:w",
            "}",
            "s5 [shape=none, border=0, label=<",
            ">];",
            "s5:y9:e -> s2in:0:w",
            "s5:y10:e -> s2in:0:w",
            "}",
            "}",
            "",
        ]
    )


def test_stable_dot_is_the_same_for_the_same_diagram_built_twice_in_one_process():
    first, _ = _feedback_diagram()
    _feedback_diagram()  # more systems made in between: Drake's ids of the next diagram move on
    second, _ = _feedback_diagram()
    assert first.GetGraphvizString() != second.GetGraphvizString()
    assert stable_dot(first.GetGraphvizString()) == stable_dot(second.GetGraphvizString())


def test_stable_dot_keeps_every_wire_of_the_diagram():
    diagram, made = _feedback_diagram(export=True)
    dot = stable_dot(diagram.GetGraphvizString())
    internal = [line for line in dot.split("\n") if re.fullmatch(r"s\d+:y\d+:e -> s\d+:u\d+:w", line)]
    assert len(internal) == len(made) == len(diagram.connection_map())
    assert "@" not in dot


def test_render_svg_names_every_system_and_draws_every_wire():
    diagram, made = _feedback_diagram(export=True)
    svg = render_svg(stable_dot(diagram.GetGraphvizString()))
    root = ET.fromstring(svg)
    assert root.tag == f"{SVG}svg"
    names = _node_titles(root)
    assert sorted(n for n in names.values() if n) == sorted(s.get_name() for s in diagram.GetSystems())
    assert "name=feedback" in _texts(root)
    for system in diagram.GetSystems():
        for i in range(system.num_input_ports()):
            assert system.get_input_port(i).get_name() in _texts(root)
    drawn = _wires_drawn(root, names | {"s1out": "the diagram's output ports"})
    assert drawn == {(src, dst) for src, _, dst, _ in made} | {("integrator", "the diagram's output ports")}


def test_render_svg_is_the_same_bytes_twice():
    diagram, _ = _feedback_diagram()
    dot = stable_dot(diagram.GetGraphvizString())
    assert render_svg(dot).encode() == render_svg(dot).encode()


def test_render_svg_shows_names_drake_escaped():
    diagram, _ = _feedback_diagram(gain_name="a<b&c")
    root = ET.fromstring(render_svg(stable_dot(diagram.GetGraphvizString())))
    assert "name=a<b&c" in _texts(root)


def test_find_graphviz_prefers_the_one_beside_python_then_path(tmp_path, monkeypatch):
    beside, on_path = tmp_path / "venv-bin", tmp_path / "path-bin"
    for folder in (beside, on_path):
        folder.mkdir()
        program = folder / GRAPHVIZ_COMMAND
        program.write_text("#!/bin/sh\n")
        program.chmod(0o755)
    real_get_path = sysconfig.get_path
    monkeypatch.setattr(sysconfig, "get_path", lambda name, *a, **k: str(beside) if name == "scripts" else real_get_path(name))
    monkeypatch.setenv("PATH", str(on_path))
    assert find_graphviz() == beside / GRAPHVIZ_COMMAND
    (beside / GRAPHVIZ_COMMAND).unlink()
    assert find_graphviz() == on_path / GRAPHVIZ_COMMAND


def test_a_missing_program_raises_a_clear_error_and_the_dot_file_is_still_written(tmp_path, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    real_get_path = sysconfig.get_path
    monkeypatch.setattr(sysconfig, "get_path", lambda name, *a, **k: str(empty) if name == "scripts" else real_get_path(name))
    monkeypatch.setenv("PATH", str(empty))
    with pytest.raises(GraphvizNotFoundError, match="graphviz-pure: not found .*pip install graphviz-pure") as info:
        find_graphviz()
    assert isinstance(info.value, OcDrakeError) and str(empty) in str(info.value)
    diagram, _ = _feedback_diagram()
    out = tmp_path / "diagram.svg"
    with pytest.raises(GraphvizNotFoundError):
        write_diagram(diagram, out)
    assert not out.exists()
    assert out.with_suffix(".dot").read_text(encoding="utf-8") == stable_dot(diagram.GetGraphvizString())


def test_a_failing_program_raises_its_status_and_error_output(tmp_path):
    failing = tmp_path / "failing"
    failing.write_text("#!/bin/sh\necho 'syntax error in line 3' >&2\nexit 2\n")
    failing.chmod(0o755)
    with pytest.raises(GraphvizRenderError, match="exit status 2, syntax error in line 3"):
        render_svg("digraph {", program=failing)
    with pytest.raises(GraphvizRenderError, match="cannot be run"):
        render_svg("digraph {}", program=tmp_path / "absent")
    with pytest.raises(GraphvizRenderError, match="exit status 1"):
        render_svg("digraph { a -> }")  # the real program, on bad DOT text


def test_write_diagram_writes_the_svg_and_dot(tmp_path):
    diagram, _ = _feedback_diagram()
    out = tmp_path / "nested" / "diagram.svg"
    assert write_diagram(diagram, out) == out
    dot = out.with_suffix(".dot").read_text(encoding="utf-8")
    assert dot == stable_dot(diagram.GetGraphvizString()) and dot.startswith("digraph _1 {")
    assert out.read_text(encoding="utf-8") == render_svg(dot)


def test_write_diagram_rejects_non_svg(tmp_path):
    diagram, _ = _feedback_diagram()
    target = tmp_path / "diagram.png"
    with pytest.raises(ValueError, match="diagram.png"):
        write_diagram(diagram, target)
    assert not target.exists() and not target.with_suffix(".dot").exists()


def test_an_unnamed_system_is_drawn_by_its_type_without_its_address():
    builder = DiagramBuilder()
    const = builder.AddSystem(ConstantVectorSource([1.0]))
    const.set_name("constant")
    mux = builder.AddSystem(Multiplexer([1, 1]))  # unnamed: Drake names it after its address
    builder.Connect(const.get_output_port(), mux.get_input_port(0))
    builder.Connect(const.get_output_port(), mux.get_input_port(1))
    diagram = builder.Build()
    address = mux.get_name().split("@")[1]
    svg = render_svg(stable_dot(diagram.GetGraphvizString()))
    assert "Multiplexer" in _texts(ET.fromstring(svg))
    assert address not in svg and "@" not in svg


def test_render_svg_draws_the_kinematic_loop():
    from oc_drake.planning.scenarios import random_scenario
    from oc_drake.systems.closed_loop import build_kinematic_loop
    from oc_drake.tasks.stages import single_skill_task

    scene, goal = random_scenario("carry-box", 0)
    loop = build_kinematic_loop(scene, single_skill_task(goal))
    root = ET.fromstring(render_svg(stable_dot(loop.diagram.GetGraphvizString())))
    names = _node_titles(root)
    for name in ("cf_gen", "contact_flow_sampler", "failure_monitor", "kinematic_executor"):
        assert name in names.values()
    wires = {(src.get_name(), dst.get_name()) for (dst, _), (src, _) in loop.diagram.connection_map().items()}
    assert _wires_drawn(root, names) == wires


@pytest.mark.parametrize("executor", ["kinematic", "assisted"])
def test_oc_drake_diagram_writes_the_same_bytes_in_two_fresh_processes(tmp_path, executor):
    """Two processes (with different string hashing and memory layout) write the same SVG and DOT."""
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
    names = _node_titles(ET.fromstring(svg_1))
    for name in ("cf_gen", "contact_flow_sampler", "failure_monitor", f"{executor}_executor", "mcap_logger"):
        assert name in names.values()
