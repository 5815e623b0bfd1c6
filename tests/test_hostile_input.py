"""Hostile input: every bad scene file, plan file or flag ends in exit 2 and one line ``error: ...``, quickly.

The tables go through the real command line: `oc_drake.cli.main` in this process (stderr read
with capsys), and the cases that used to hang (an alias bomb, a 10 MB file, a pipe, a device, a
walk of 1e9 m, a plan of many subgoals) as subprocesses under a timeout. The scene parser is
fuzzed with hypothesis like the plan parser (`tests/tasks/test_plan_json.py`): whatever the
data, a `SceneSpec` or an `InvalidSceneError`, nothing else.
"""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oc_drake import cli
from oc_drake.errors import InvalidSceneError
from oc_drake.models.scene import SCENES_DIR, SceneSpec, parse_scene_yaml, scene_from_dict

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SCENE = SCENES_DIR / "default.yaml"
HANG_BOUND_S = 10.0
"""A case that used to hang must be refused within this, s (the interpreter's start included)."""


def _box(x: float = 0.8, y: float = 0.0, **extra: Any) -> dict[str, Any]:
    return {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [x, y, 0.15]}, **extra}


def _scene_yaml(*objects: dict[str, Any], **top: Any) -> str:
    return json.dumps({**top, "objects": list(objects)})  # JSON is YAML


def _alias_bomb(levels: int = 9, fan: int = 9) -> str:
    """The "billion laughs": each level a list of ``fan`` aliases of the one before, fan ** levels strings."""
    lines = ["objects:", "  - &l0 [" + ", ".join(["lol"] * fan) + "]"]
    lines += [f"  - &l{k} [" + ", ".join([f"*l{k - 1}"] * fan) + "]" for k in range(1, levels)]
    lines.append(f"name: *l{levels - 1}")
    return "\n".join(lines) + "\n"


def _plan(*subgoals: dict[str, Any]) -> str:
    return json.dumps({"task_type": "object_transfer", "subgoals": list(subgoals)})


def _subgoal(x: float = 1.0, y: float = 1.0, **extra: Any) -> dict[str, Any]:
    return {"object_id": "box", "skill": "pick_place", "target": {"type": "pose", "position_xy": [x, y]}, **extra}


def _assert_one_line_error(code: int, err: str, expected: str) -> None:
    assert code == 2, err
    assert err.count("\n") == 1 and err.endswith("\n"), repr(err)
    assert err.startswith("error: "), err
    assert "Traceback" not in err
    assert err.startswith(expected), f"expected {expected!r}, got {err!r}"


# ----------------------------------------------------------------------------------------------
# Scene files: `plan --plan-file P --scene S` reads the scene first

SCENES: list[tuple[str, str | bytes, str]] = [
    ("not UTF-8", b"name: caf\xe9\n", "error: scene: '{path}' is not UTF-8 text (byte 9)"),
    ("a UTF-16 file", "name: x\n".encode("utf-16"), "error: scene: '{path}' is not UTF-8 text (byte 0)"),
    ("an integer too large for a float", "floor: {friction: 1" + "0" * 400 + "}\n", "error: floor.friction: must be finite"),
    ("an integer too long to read", "floor: {friction: 1" + "0" * 5000 + "}\n", "error: scene: '{path}' holds a value YAML"),
    ("1e400", "floor: {friction: 1e400}\n", "error: floor.friction: must be finite, got inf"),
    ("a date that does not exist", "name: 2001-13-45\n", "error: scene: '{path}' holds a value YAML cannot read"),
    ("a list where a name belongs", "name: [a, b]\n", "error: name: expected a name of letters, digits, '_' or '-', got"),
    ("a list as an object's name", _scene_yaml(_box(name=["box"])), "error: objects[0].name: expected a name"),
    ("a mapping as an object kind", _scene_yaml(_box(kind={"box": 1})), "error: objects[0].kind: unknown object kind"),
    ("an int where a mapping belongs", "robot: 5\n", "error: robot: expected a mapping, got 5"),
    ("an int as a pose", _scene_yaml(_box(pose=3)), "error: objects[0].pose: expected a mapping, got 3"),
    ("an int as the floor", "floor: 7\n", "error: floor: expected a mapping, got 7"),
    ("an int as the scene", "42\n", "error: scene: expected a mapping, got 42"),
    ("an int as an object", "objects: [5]\n", "error: objects[0]: expected a mapping, got 5"),
    ("a list as a key", "{[1, 2]: 3}\n", "error: scene: '{path}' is not valid YAML at line 1"),
    ("a billion laughs", _alias_bomb(), "error: scene: '{path}' expands to more than 100000 values"),
    ("an alias inside its anchor", "objects: &a [*a]\n", "error: scene: '{path}' contains itself"),
    ("nested 20 deep", "objects: " + "[" * 20 + "]" * 20 + "\n", "error: scene: '{path}' nests deeper than 16 levels"),
    ("nested 5000 deep", "objects: " + "[" * 5000 + "]" * 5000 + "\n", "error: scene: '{path}' is not valid YAML"),
    ("a tab in the indentation", "robot:\n\tyaw: 1\n", "error: scene: '{path}' is not valid YAML at line 2"),
    ("a NUL byte", b"name: a\x00b\n", "error: scene: '{path}' is not valid YAML"),
    ("an object at 1e9 m", _scene_yaml(_box(x=1e9)), "error: objects[0].pose.position: the object reaches x = 1e+09 m"),
    ("an object inside the robot", _scene_yaml(_box(x=0.1)), "error: objects[0].pose.position: 'box' starts inside the robot"),
    ("a mass of 1e9 kg", _scene_yaml(_box(mass=1e9)), "error: objects[0].mass: mass 1e+09 kg is outside [0.05, 50] kg"),
    ("a friction of 5", _scene_yaml(_box(friction=5)), "error: objects[0].friction: friction coefficient 5 is outside"),
    ("a 10 m box", _scene_yaml(_box(size=[10, 0.3, 0.3])), "error: objects[0].size[0]: 10 m is a half extent of 5 m"),
    ("the robot off the floor", "robot: {position: [1e9, 0]}\n", "error: robot.position: x = 1e+09 m is outside the floor"),
    ("a pelvis 5 m up", "robot: {base_height: 5}\n", "error: robot.base_height: pelvis height 5 m is outside"),
    (
        "201 objects",
        _scene_yaml(*[_box(x=1 + 0.4 * (i % 20), y=-5 + 0.4 * (i // 20), name=f"b{i}") for i in range(201)]),
        "error: objects: holds 201 objects, more than the 200 a scene may hold",
    ),
    ("a box inside a table", _scene_yaml(
        {"name": "table", "kind": "table", "size": [0.6, 0.6, 0.6], "pose": {"position": [1.0, 0.0, 0.3]}},
        {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [1.0, 0.0, 0.6]}}),
     "error: objects[1].pose.position: 'box' starts inside 'table', 0.150 m deep"),
]  # fmt: skip


@pytest.mark.parametrize(("what", "content", "expected"), SCENES, ids=[s[0] for s in SCENES])
def test_a_bad_scene_file_is_one_line_exit_2(tmp_path, capsys, what, content, expected):
    path = tmp_path / "scene.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    out = tmp_path / "out"
    code = cli.main(["plan", "--plan-file", str(tmp_path / "plan.json"), "--scene", str(path), "--out", str(out)])
    _assert_one_line_error(code, capsys.readouterr().err, expected.format(path=path))
    assert not out.exists()


def test_1e9_style_numbers_are_numbers_in_a_scene(tmp_path):
    from oc_drake.models.scene import load_scene

    path = tmp_path / "scene.yaml"
    path.write_text(
        "objects:\n  - {name: b, kind: box, size: [3e-1, 0.3, 3E-1], mass: 2e0, pose: {position: [8e-1, 0, 1.5e-1]}}\n"
    )
    (obj,) = load_scene(path).objects
    assert obj.size == (0.3, 0.3, 0.3) and obj.mass == 2.0 and obj.pose.position == (0.8, 0.0, 0.15)


# ----------------------------------------------------------------------------------------------
# Plan files: `plan --plan-file P` against the default scene

PLANS: list[tuple[str, str | bytes, str]] = [
    ("not UTF-8", b'{"task_type": "caf\xe9"}', "error: plan: '{path}' is not UTF-8 text (byte 18)"),
    ("an integer too long to read", '{"task_type": ' + "9" * 5000 + "}", "error: plan: '{path}' is not readable JSON"),
    ("an integer too large for a float", _plan(_subgoal(x=10**400)), "error: subgoals[0].target.position_xy[0]: must be finite"),
    ("nested 100000 deep", "[" * 100_000, "error: plan: '{path}' is nested too deeply to read"),
    ("a list where a name belongs", _plan(_subgoal(object_id=["box"])), "error: subgoals[0].object_id: expected an object name"),
    ("an int where a mapping belongs", _plan({**_subgoal(), "target": 5}), "error: subgoals[0].target: expected a target object"),
    ("an int as a subgoal", _plan(7), "error: subgoals[0]: expected a subgoal object"),
    ("a goal 1e9 m away", _plan(_subgoal(x=1e9)), "error: subgoals[0].target.position_xy: x = 1e+09 m of [1e+09, 1] is outside"),
    ("201 subgoals", _plan(*[_subgoal() for _ in range(201)]), "error: subgoals: holds 201 subgoals, more than the 200"),
    ("NaN", '{"task_type": "object_transfer", "subgoals": [{"object_id": "box", "skill": "pick_place", '
     '"target": {"type": "pose", "position_xy": [NaN, 1]}}]}', "error: subgoals[0].target.position_xy[0]: must be finite"),
    ("not JSON", "{subgoals: []}", "error: plan: not valid JSON at line 1 column 2"),
]  # fmt: skip


@pytest.mark.parametrize(("what", "content", "expected"), PLANS, ids=[p[0] for p in PLANS])
def test_a_bad_plan_file_is_one_line_exit_2(tmp_path, capsys, what, content, expected):
    path = tmp_path / "plan.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    out = tmp_path / "out"
    code = cli.main(["plan", "--plan-file", str(path), "--out", str(out)])
    _assert_one_line_error(code, capsys.readouterr().err, expected.format(path=path))
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# Flags


@pytest.fixture
def sandbox(tmp_path: Path) -> Path:
    """A folder with: a file, a folder, a used run folder, links to a folder and to a file, a run file that is a link."""
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "a_folder").mkdir()
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "plan.npz").write_bytes(b"an earlier run")
    (tmp_path / "link").symlink_to(tmp_path / "a_folder")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    (tmp_path / "trap").mkdir()
    (tmp_path / "trap" / "summary.json").symlink_to(tmp_path / "a_file")
    (tmp_path / "svg_link.svg").symlink_to(tmp_path / "a_file")
    (tmp_path / "plan.json").write_text(_plan(_subgoal()))
    return tmp_path


SEED_RUN = ["--task", "carry-box", "--seed", "0"]
KIN = ["run", "--task", "carry-box", "--executor", "kinematic", "--seed", "0"]
FLAGS: list[tuple[str, list[str], str]] = [
    ("plan --seed -1", ["plan", "--task", "carry-box", "--seed", "-1", "--out", "S/o"], "error: oc-drake plan: argument --seed: must lie in"),
    ("run --seed -1", [*KIN[:-1], "-1", "--out", "S/o"], "error: oc-drake run: argument --seed: must lie in [0, 2**63 - 1], got -1"),
    ("demo --seed -1", ["demo", "--seed", "-1"], "error: oc-drake demo: argument --seed: must lie in"),
    ("diagram --seed -5", ["diagram", "--seed", "-5", "--out", "S/d.svg"], "error: oc-drake diagram: argument --seed: must lie in"),
    ("layout --seed -1", ["layout", "heart", "--seed", "-1", "--out", "S/l.json"], "error: oc-drake layout: argument --seed"),
    ("--seed 2**64", ["plan", "--task", "carry-box", "--seed", str(2**64), "--out", "S/o"], "error: oc-drake plan: argument --seed"),
    ("--seed 1.5", ["plan", "--task", "carry-box", "--seed", "1.5", "--out", "S/o"], "error: oc-drake plan: argument --seed: expected a whole"),
    ("--out an existing file", ["plan", *SEED_RUN, "--out", "S/a_file"], "error: --out: 'S/a_file' is a file, not a folder"),
    ("--out under a file", ["plan", *SEED_RUN, "--out", "S/a_file/x"], "error: --out: cannot create 'S/a_file/x': 'S/a_file' is not a folder"),
    ("--out a folder holding a run", ["plan", *SEED_RUN, "--out", "S/used"], "error: --out: 'S/used' already holds a run (plan.npz)"),
    ("--out a link to a folder", ["plan", *SEED_RUN, "--out", "S/link"], "error: --out: 'S/link' is a symbolic link"),
    ("--out a dangling link", ["plan", *SEED_RUN, "--out", "S/dangling"], "error: --out: 'S/dangling' is a symbolic link"),
    ("--out holding a link named summary.json", [*KIN, "--out", "S/trap"], "error: --out: 'S/trap' already holds a run (summary.json)"),
    ("--out the plan file's folder", ["plan", "--plan-file", "S/plan.json", "--out", "S"], "error: --out: 'S' already holds a run (plan.json)"),
    ("run --out a file", [*KIN, "--out", "S/a_file"], "error: --out: 'S/a_file' is a file, not a folder"),
    ("demo --out a link", ["demo", "--standing", "--out", "S/link"], "error: --out: 'S/link' is a symbolic link"),
    ("--out ''", ["plan", *SEED_RUN, "--out", ""], "error: oc-drake plan: argument --out: expected a path, got ''"),
    ("--out with a NUL", ["plan", *SEED_RUN, "--out", "S/a\0b"], "error: oc-drake plan: argument --out: a path cannot hold a NUL"),
    ("diagram --out a link", ["diagram", "--out", "S/svg_link.svg"], "error: --out: 'S/svg_link.svg' is a symbolic link"),
    ("diagram --out a folder", ["diagram", "--out", "S/a_folder"], "error: --out: must end in .svg"),
    ("layout --out a folder", ["layout", "heart", "--out", "S/a_folder"], "error: --out: 'S/a_folder' is a folder, not a file"),
    ("layout --out a link", ["layout", "heart", "--out", "S/link"], "error: --out: 'S/link' is a symbolic link"),
    ("--checkpoint to kinematic", [*KIN, "--checkpoint", "S/a_file", "--out", "S/o"],
     "error: --checkpoint: goes with --executor policy; the kinematic executor reads no policy"),
    ("--checkpoint to assisted", ["run", "--task", "carry-box", "--executor", "assisted", "--seed", "0", "--checkpoint", "x.pt2",
     "--out", "S/o"], "error: --checkpoint: goes with --executor policy; the assisted executor"),
    ("--scene a folder", ["plan", "--task", "carry-box", "--scene", "S/a_folder", "--out", "S/o"],
     "error: scene: cannot read 'S/a_folder': it is a folder, not a file"),
    ("--plan-file a folder", ["plan", "--plan-file", "S/a_folder", "--out", "S/o"], "error: plan: cannot read 'S/a_folder': it is a folder"),
    ("--plan-file missing", ["plan", "--plan-file", "S/absent.json", "--out", "S/o"], "error: plan: cannot read 'S/absent.json'"),
    ("demo --scene a folder", ["demo", "--standing", "--scene", "S/a_folder"], "error: scene: cannot read 'S/a_folder': it is a folder"),
    ("layout --scene a folder", ["layout", "heart", "--scene", "S/a_folder", "--out", "S/l.json"], "error: scene: cannot read"),
    ("--goal 1e9 0", ["plan", "--task", "carry-box", "--scene", str(DEFAULT_SCENE), "--goal", "1e9", "0", "--out", "S/o"],
     "error: --goal: [1e+09, 0] is outside the floor (|x|, |y| <= 10 m)"),
    ("--goal nan", ["plan", "--task", "carry-box", "--scene", str(DEFAULT_SCENE), "--goal", "nan", "0", "--out", "S/o"],
     "error: oc-drake plan: argument --goal: must be finite, got 'nan'"),
    ("--yaw inf", ["plan", "--task", "carry-box", "--scene", str(DEFAULT_SCENE), "--yaw", "inf", "--out", "S/o"],
     "error: oc-drake plan: argument --yaw: must be finite"),
    ("layout --objects 10**6", ["layout", "heart", "--objects", "1000000", "--out", "S/l.json"], "error: --objects: n = 1000000 boxes do not fit"),
    ("layout --word of 1000 letters", ["layout", "word", "--word", "A" * 1000, "--out", "S/l.json"],
     "error: --word: holds 1000 characters, more than the 40"),
    ("run --duration 1e300", [*KIN, "--duration", "1e300", "--out", "S/o"], "error: oc-drake run: argument --duration: must be at most 3600 s"),
    ("demo --duration inf", ["demo", "--standing", "--duration", "inf"], "error: oc-drake demo: argument --duration: must be a positive finite"),
    ("a line break in an argument", ["plan", *SEED_RUN, "--out", "S/o", "x\ny"], "error: oc-drake: unrecognized arguments: x y"),
]  # fmt: skip


@pytest.mark.parametrize(("what", "argv", "expected"), FLAGS, ids=[f[0] for f in FLAGS])
def test_a_bad_flag_is_one_line_exit_2(sandbox, capsys, what, argv, expected):
    argv = [a.replace("S/", f"{sandbox}/") if a != "S" else str(sandbox) for a in argv]
    expected = expected.replace("'S/", f"'{sandbox}/").replace("'S'", repr(str(sandbox)))
    try:
        code = cli.main(argv)
    except SystemExit as e:  # argparse's errors exit from inside parse_args
        code = int(e.code or 0)
    _assert_one_line_error(code, capsys.readouterr().err, expected)
    assert not (sandbox / "o").exists() and not (sandbox / "l.json").exists()
    assert (sandbox / "a_file").read_text() == "x"  # nothing followed a link to it


def test_an_unwritable_folder_is_refused(tmp_path, capsys):
    if os.geteuid() == 0:
        pytest.skip("root writes anywhere")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        code = cli.main(["plan", "--task", "carry-box", "--seed", "0", "--out", str(locked / "o")])
        _assert_one_line_error(
            code, capsys.readouterr().err, f"error: --out: cannot create '{locked}/o': '{locked}' is not writable"
        )
    finally:
        locked.chmod(0o700)


def test_a_failing_mkdir_is_a_usage_error(tmp_path):
    from oc_drake.errors import UsageError

    with pytest.raises(UsageError, match=r"--out: cannot create '/proc/oc-drake-no/x'"):
        cli._make_out_dir(Path("/proc/oc-drake-no/x"))


# ----------------------------------------------------------------------------------------------
# Internal errors: one line, exit 1, the traceback in a file


def test_an_internal_error_is_one_line_exit_1_with_the_traceback_saved(tmp_path, capsys, monkeypatch):
    def broken(args):
        raise RuntimeError("a bug\nover two lines")

    monkeypatch.setattr(cli, "_plan", broken)
    out = tmp_path / "out"
    out.mkdir()
    assert cli.main(["plan", "--task", "carry-box", "--seed", "0", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    saved = out / "traceback.txt"
    assert err == f"error: internal error: RuntimeError: a bug over two lines (traceback saved to {saved})\n"
    text = saved.read_text()
    assert text.startswith("Traceback") and "RuntimeError: a bug" in text and "broken" in text
    # Without an output folder (or with a traceback already there), a temporary file.
    assert cli.main(["plan", "--task", "carry-box", "--seed", "0", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    where = err.rsplit("(traceback saved to ", 1)[1].removesuffix(")\n")
    assert Path(where) != saved and Path(where).read_text().startswith("Traceback")
    Path(where).unlink()


# ----------------------------------------------------------------------------------------------
# The cases that used to hang, as subprocesses under a timeout


def _cli_subprocess(*args: str, cwd: Path) -> tuple[subprocess.CompletedProcess[str], float]:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    start = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "oc_drake.cli", *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=60
    )
    return r, time.perf_counter() - start


def _write(path: Path, content: str | bytes) -> str:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return str(path)


HANGS = [
    ("a billion laughs scene", lambda d: ["--scene", _write(d / "s.yaml", _alias_bomb(12, 10))], "error: scene: "),
    ("a 10 MB scene", lambda d: ["--scene", _write(d / "s.yaml", "name: x\n" + "#" * 10_000_000 + "\n")],
     "error: scene: '{d}/s.yaml' holds more than 1000000 bytes"),
    ("a 10 MB plan file", lambda d: [], "error: plan: '{d}/p.json' holds more than 1000000 bytes"),
    ("a scene that is a pipe", lambda d: ["--scene", _fifo(d / "s.yaml")], "error: scene: cannot read '{d}/s.yaml': not a regular file"),
    ("a plan file that is a pipe", lambda d: [], "error: plan: cannot read '{d}/p.json': not a regular file"),
    ("a scene that is /dev/zero", lambda d: ["--scene", "/dev/zero"], "error: scene: cannot read '/dev/zero': not a regular file"),
    ("an object 1e9 m away", lambda d: ["--scene", _write(d / "s.yaml", _scene_yaml(_box(x=1e9)))],
     "error: objects[0].pose.position: the object reaches x = 1e+09 m"),
]  # fmt: skip


def _fifo(path: Path) -> str:
    os.mkfifo(path)
    return str(path)


@pytest.mark.parametrize(("what", "scene_args", "expected"), HANGS, ids=[h[0] for h in HANGS])
def test_what_used_to_hang_is_refused_quickly(tmp_path, what, scene_args, expected):
    plan = tmp_path / "p.json"
    if what == "a 10 MB plan file":
        _write(plan, _plan(*[_subgoal(x=1.0 + i * 1e-9) for i in range(120_000)]))
    elif what == "a plan file that is a pipe":
        _fifo(plan)
    else:
        _write(plan, _plan(_subgoal()))
    r, wall = _cli_subprocess("plan", "--plan-file", str(plan), *scene_args(tmp_path), "--out", str(tmp_path / "o"), cwd=tmp_path)
    _assert_one_line_error(r.returncode, r.stderr, expected.format(d=tmp_path))
    assert wall < HANG_BOUND_S, f"{what}: {wall:.1f} s"


def test_a_goal_1e9_m_away_is_refused_quickly_from_the_command_line(tmp_path):
    r, wall = _cli_subprocess(
        "plan", "--task", "push-suitcase", "--scene", str(SCENES_DIR / "suitcase.yaml"), "--goal", "1e9", "0",
        "--out", str(tmp_path / "o"), cwd=tmp_path,
    )  # fmt: skip
    _assert_one_line_error(r.returncode, r.stderr, "error: --goal: [1e+09, 0] is outside the floor")
    assert wall < HANG_BOUND_S


def test_cf_gen_refuses_a_walk_of_1e9_m_before_planning_steps():
    import numpy as np

    from oc_drake.errors import PlanningError
    from oc_drake.planning.cfgen import CfGen, Goal, object_states_from_scene, robot_state_from_scene
    from oc_drake.planning.locomotion import MAX_WALK_DISTANCE_M, Stance, plan_footsteps
    from oc_drake.planning.scenarios import random_scenario
    from oc_drake.state import ObjectStates

    scene, _ = random_scenario("push-suitcase", 0)
    planner = CfGen(scene, warm=False)
    robot, objects = robot_state_from_scene(scene), object_states_from_scene(scene)
    start = time.perf_counter()
    with pytest.raises(PlanningError, match=r"push-suitcase: 1e\+09 m from the object to the goal is more than the 30 m"):
        planner.plan(robot, objects, Goal("push-suitcase", "suitcase", np.array([1e9, 0.0])))
    with pytest.raises(PlanningError, match="more than the 30 m"):
        planner.replan(robot, objects, Goal("push-suitcase", "suitcase", np.array([0.0, -1e9])))
    far = objects.poses.copy()
    far[0, :2] = [1e9, 0.0]
    with pytest.raises(PlanningError, match="from the robot to the object is more than the 30 m"):
        planner.plan(
            robot, ObjectStates(objects.names, far, objects.velocities), Goal("push-suitcase", "suitcase", np.array([1.0, 0.0]))
        )
    assert time.perf_counter() - start < 1.0
    with pytest.raises(PlanningError, match=r"walk: 1e\+09 m from \[0.0, 0.0\] to \[1000000000.0, 0.0\] is longer than the 30 m"):
        plan_footsteps(Stance(np.zeros(2), 0.0), Stance(np.array([1e9, 0.0]), 0.0))
    # Just inside the bound, the walk is planned: 29 m in 0.25 m steps.
    steps = plan_footsteps(Stance(np.zeros(2), 0.0), Stance(np.array([MAX_WALK_DISTANCE_M - 1.0, 0.0]), 0.0))
    assert len(steps) == math.ceil((MAX_WALK_DISTANCE_M - 1.0) / 0.25) + 1


# ----------------------------------------------------------------------------------------------
# Fuzzing the scene parser: a SceneSpec or InvalidSceneError, nothing else

_SCALARS = (
    st.none()
    | st.booleans()
    | st.integers()
    | st.integers(min_value=10**300, max_value=10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8)
    | st.sampled_from(["box", "ball", "table", "basket", "shelf", "wall", "knees_bent", "left_elbow", "position"])
)
YAML_VALUES = st.recursive(
    _SCALARS,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8) | st.integers(), inner, max_size=4),
    max_leaves=20,
)


def _parses_or_refuses(data: Any) -> None:
    try:
        spec = scene_from_dict(data)
    except InvalidSceneError as e:
        assert str(e) == f"{e.field}: {e.reason}"
        assert "\n" not in str(e)
    else:
        assert isinstance(spec, SceneSpec)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(YAML_VALUES)
def test_fuzz_arbitrary_data_at_the_top(data):
    _parses_or_refuses(data)


_NUMBERS = st.floats(allow_nan=True, allow_infinity=True) | st.integers() | st.floats(-3.0, 3.0)
_OBJECT_SHAPED = st.fixed_dictionaries(
    {
        "name": st.sampled_from(["a", "b", "box"]) | YAML_VALUES,
        "kind": st.sampled_from(["box", "suitcase", "ball", "table", "shelf", "basket", "wall"]) | YAML_VALUES,
        "size": st.lists(st.floats(0.0, 2.0) | _NUMBERS, min_size=1, max_size=3) | YAML_VALUES,
        "pose": st.fixed_dictionaries(
            {"position": st.lists(st.floats(-3.0, 3.0) | _NUMBERS, min_size=3, max_size=3) | YAML_VALUES},
            optional={"quaternion": st.lists(_NUMBERS, min_size=4, max_size=4) | YAML_VALUES},
        )
        | YAML_VALUES,
    },
    optional={"mass": _NUMBERS | YAML_VALUES, "friction": _NUMBERS | YAML_VALUES, "color": YAML_VALUES},
)
_SCENE_SHAPED = st.fixed_dictionaries(
    {},
    optional={
        "name": st.text(max_size=6) | YAML_VALUES,
        "robot": st.fixed_dictionaries(
            {},
            optional={
                "position": st.lists(_NUMBERS, min_size=2, max_size=2) | YAML_VALUES,
                "yaw": _NUMBERS | YAML_VALUES,
                "base_height": _NUMBERS | YAML_VALUES,
                "nominal_pose": st.sampled_from(["home", "knees_bent"]) | YAML_VALUES,
                "joint_positions": st.dictionaries(st.sampled_from(["left_elbow", "waist_yaw"]) | st.text(max_size=5), _NUMBERS)
                | YAML_VALUES,
            },
        )
        | YAML_VALUES,
        "objects": st.lists(_OBJECT_SHAPED, max_size=4) | YAML_VALUES,
        "floor": st.fixed_dictionaries({}, optional={"friction": _NUMBERS | YAML_VALUES}) | YAML_VALUES,
    },
)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_SCENE_SHAPED)
def test_fuzz_scene_shaped_data(data):
    _parses_or_refuses(data)


_GOOD = {
    "robot": {"position": [0.0, 0.0], "joint_positions": {"left_elbow": 0.5}},
    "objects": [_box(), {"name": "table", "kind": "table", "size": [0.6, 0.6, 0.6], "pose": {"position": [2.0, 0.0, 0.3]}}],
}
_PATHS = [
    ("robot",), ("robot", "position"), ("robot", "yaw"), ("robot", "joint_positions"), ("objects",), ("objects", 0),
    ("objects", 0, "size"), ("objects", 0, "pose"), ("objects", 0, "pose", "position"), ("objects", 1, "kind"),
    ("objects", 1, "name"), ("floor",), ("name",),
]  # fmt: skip


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(_PATHS), YAML_VALUES)
def test_fuzz_one_field_of_a_good_scene_replaced(path, value):
    data = copy.deepcopy(_GOOD)
    node: Any = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    _parses_or_refuses(data)


_YAML_TOKENS = st.sampled_from(
    ["objects:", "robot:", "name:", "floor:", "- ", "  ", "\n", "[", "]", "{", "}", ": ", ", ", "&a ", "*a", "&b ", "*b",
     "1e9", "-1e-3", "0x1F", ".inf", ".nan", "~", "!!binary ", "!!python/object ", "'", '"', "#", "2001-13-45", "99999999999",
     "box", "kind: box", "size: [0.3, 0.3, 0.3]", "pose: {position: [1, 0, 0.15]}", "\t", "\x00", "\ufeff", "---", "..."]
)  # fmt: skip


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_YAML_TOKENS, max_size=40).map("".join) | st.text(max_size=200))
def test_fuzz_yaml_text(text):
    try:
        spec = parse_scene_yaml(text)
    except InvalidSceneError as e:
        assert "\n" not in str(e)
    else:
        assert isinstance(spec, SceneSpec)


_LEAF = st.integers(0, 9)


def _expanded(value: Any) -> tuple[int, int]:
    """Values and depth of ``value`` counted the naive way: every shared object walked again (the reference)."""
    if isinstance(value, dict):
        parts = [_expanded(v) for pair in value.items() for v in pair]
    elif isinstance(value, list):
        parts = [_expanded(v) for v in value]
    else:
        return 1, 0
    return 1 + sum(n for n, _ in parts), 1 + max((d for _, d in parts), default=0)


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_bounded_data_counts_shared_objects_as_expanded(data):
    from oc_drake import validation

    pool: list[Any] = []

    def build(depth: int) -> Any:
        choice = data.draw(st.integers(0, 4 if depth < 5 else 0))
        if choice == 0:
            return data.draw(_LEAF)
        if choice == 1 and pool:
            return data.draw(st.sampled_from(pool))  # shared, as a YAML alias shares its anchor
        node: Any = [build(depth + 1) for _ in range(data.draw(st.integers(0, 3)))]
        if choice == 4:
            node = {f"k{i}": v for i, v in enumerate(node)}
        pool.append(node)
        return node

    value = [build(0) for _ in range(data.draw(st.integers(1, 3)))]
    values, depth = _expanded(value)
    validation.bounded_data(value, "x", InvalidSceneError, max_values=values, max_depth=depth)  # exactly at both bounds
    with pytest.raises(InvalidSceneError, match="expands to more than"):
        validation.bounded_data(value, "x", InvalidSceneError, max_values=values - 1, max_depth=depth)
    with pytest.raises(InvalidSceneError, match="nests deeper than"):
        validation.bounded_data(value, "x", InvalidSceneError, max_values=values, max_depth=depth - 1)


def test_an_alias_bomb_is_measured_without_expanding_it():
    from oc_drake.models.scene import SceneLoader

    bomb = yaml.load(_alias_bomb(30, 10), Loader=SceneLoader)  # noqa: S506 - a safe loader; 10 ** 30 strings
    start = time.perf_counter()
    with pytest.raises(InvalidSceneError, match="expands to more than 100000 values"):
        parse_scene_yaml(_alias_bomb(30, 10))
    assert time.perf_counter() - start < 1.0
    assert isinstance(bomb["name"], list)


def test_a_message_shows_a_value_cut_to_a_few_dozen_characters():
    from oc_drake.validation import SHOW_MAX_CHARACTERS

    deep: Any = "x" * 1000
    for _ in range(50):
        deep = [deep, deep, {"k" * 100: deep}]
    with pytest.raises(InvalidSceneError) as e:
        scene_from_dict({"objects": [{**_box(), "kind": deep}]})
    shown = e.value.reason.removeprefix("unknown object kind ").split(" (known:")[0]
    assert len(shown) <= SHOW_MAX_CHARACTERS <= 80 and shown.endswith("...")
