"""The docs: docs/cli.md against the parsers, every page linked from the README, the commands in the docs run.

The commands are the lines of the shell code blocks (```, ```bash, ```sh, ```console, ```shell) of
README.md and docs/*.md that start with ``oc-drake``, ``python -m train``, ``make`` or ``.venv/bin/``
(after any ``NAME=value`` assignments). Each one is either run here (a ``--help``, or one that `SHORT`
names) and must exit with 0, or is listed in `NOT_RUN` with the reason; a command in neither fails
`test_every_doc_command_is_run_or_listed`, so a new command in the docs has to be classified. Synopses
(``text`` code blocks, as docs/cli.md writes them) are not commands: the flag tests check them.
"""

from __future__ import annotations

import argparse
import functools
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS = REPO / "docs"
CLI_DOC = DOCS / "cli.md"
BIN = Path(sys.executable).parent
"""The virtualenv's executables (``oc-drake``, ``jupyter``): the folder of the interpreter running the tests."""

SHELL_FENCES = {"", "bash", "sh", "console", "shell"}
COMMAND_PREFIXES = ("oc-drake", "python -m train", "make", ".venv/bin/")
_ASSIGNMENTS = re.compile(r"^(?:[A-Za-z_][A-Za-z0-9_]*=\S*\s+)*")

SHORT: dict[str, str] = {
    "oc-drake --version": "prints the version",
    "oc-drake plan --task carry-box --seed 3 --out DIR": "one plan, about 2 s with Drake's import",
    "oc-drake bench sampler --repeat 3": "about 2 s",
    "oc-drake eval --task stand --executor kinematic --episodes 2 --seeds 0 --max-time 1 --out DIR": "two 1 s stands, about 8 s",
}
"""Commands the test runs besides the ``--help`` ones, short enough for a fast test."""

SUBSTITUTIONS: dict[str, str] = {"DIR": "{tmp}/out"}
"""Placeholders of the commands run, by the whole argument (or its first path part, ``DIR/x``), and what replaces them."""

SYNOPSIS = "a synopsis: [optional] flags, a|b alternatives or placeholders (its flags are checked against the parser)"
NOT_RUN: dict[str, str] = {
    # README.md
    "make demo": "sets up .venv when missing, then the carry demo in physics: minutes",
    "make test": "the whole non-slow suite with lint and mypy: 8 to 11 minutes",
    "oc-drake demo [--seed N] [--out DIR] [--no-progress]": SYNOPSIS,
    "oc-drake demo --standing [--scene FILE.yaml] [--duration S] [--out DIR]": SYNOPSIS,
    "oc-drake plan --task SKILL (--seed N | --scene S.yaml [--goal X Y]) --out DIR": SYNOPSIS,
    "oc-drake plan --task CHAIN --seed N --out DIR": SYNOPSIS,
    "oc-drake plan --plan-file F.json [--scene S.yaml] --out DIR": SYNOPSIS,
    "oc-drake run --task TASK --executor kinematic|assisted --seed N --out DIR [--meshcat] [--disturb drop|offset|push]": (
        SYNOPSIS
    ),
    "oc-drake run --task TASK --executor policy --checkpoint F.onnx --seed N [--duration S] [--assist-scale S] --out DIR": (
        SYNOPSIS
    ),
    "oc-drake run --task stand|walk-to --executor E --seed N --out DIR": SYNOPSIS,
    "oc-drake diagram [--task TASK] [--executor E] [--seed N] --out diagram.svg": SYNOPSIS,
    "oc-drake layout heart --objects 6 [--scene S.yaml] [--out F.json]": SYNOPSIS,
    "oc-drake layout word --word OC [--scene S.yaml] [--out F.json]": SYNOPSIS,
    "oc-drake bench sampler [--json] [--repeat N]": SYNOPSIS,
    "oc-drake eval --task TASK --executor E --episodes N --seeds 0,1,2,3,4 --out DIR [--workers N] [--backend local|ray]": SYNOPSIS,
    "oc-drake eval --task carry-box --executor assisted --episodes 20 --seeds 917 --workers 2 --out DIR": (
        "20 physics episodes: 10 to 30 minutes here (results/carry-box_assisted holds its run)"
    ),
    "oc-drake bench plan [--json] [--repeat N]": SYNOPSIS,
    "oc-drake bench loop [--json] [--repeat N]": SYNOPSIS,
    "python -m train references --skills carry-box,walk-to,... --count N --out DIR [--seed S] [--workers K]": SYNOPSIS,
    "python -m train fetch-clips [--out DIR]": SYNOPSIS,
    "python -m train train --config smoke|cpu|paper [--out DIR] [--resume CKPT] [--field.name VALUE ...]": SYNOPSIS,
    "python -m train export --checkpoint model_N.pt --out policy.onnx": "model_N.pt stands for a training run's checkpoint",
    "python -m train play --checkpoint CKPT.pt|F.onnx --out DIR [--task stand|walk-to|locomotion] [--seed N] [--steps N] "
    "[--worlds K]": SYNOPSIS,
    "python -m train plot --metrics DIR/metrics.jsonl --out curves.png": "DIR stands for a training run's folder",
    "python -m train bench [--json]": SYNOPSIS,
    # docs/closed_loop.md
    "oc-drake run --task carry-box --executor assisted --seed 0 --out DIR [--meshcat] [--disturb drop|offset|push]": SYNOPSIS,
    "oc-drake run --task carry-box --executor kinematic --seed 0 --out DIR": "the whole carry (about 35 s simulated): too long here",
    "oc-drake run --task carry-box --executor policy --checkpoint F.onnx --seed 0 --duration 2 --out DIR": (
        "F.onnx stands for a policy file"
    ),
    "oc-drake run --task stand --executor policy --checkpoint F.onnx --seed 0 [--assist-scale 0.5] [--disturb push] --out DIR": (
        SYNOPSIS
    ),
    "oc-drake run --task walk-to --executor assisted --seed 0 --out DIR": "a whole walk in physics: too long here",
    "oc-drake diagram [--task T --executor E --seed N] --out diagram.svg": SYNOPSIS,
    "oc-drake bench loop --json": "rounds of 4 s simulated in the closed loop and the bare plant: too long here",
    # docs/notebooks.md
    ".venv/bin/jupyter execute notebooks/01_quickstart.ipynb --output=../runs/01_quickstart": (
        "runs a whole notebook; tests/notebooks runs them all"
    ),
    "OC_DRAKE_NOTEBOOK_QUICK=1 .venv/bin/jupyter execute notebooks/04_training.ipynb": (
        "runs a whole notebook (about 36 s); tests/notebooks runs them all"
    ),
    '.venv/bin/python -c "import nbformat, sys ...': "rewrites the committed notebooks in place (clears their outputs)",
    # docs/planning.md
    "oc-drake plan --task carry-box --scene oc_drake/models/scenes/default.yaml --goal 0.5 1.2 [--yaw Y] [--support NAME] "
    "--out DIR": SYNOPSIS,
    # docs/training.md
    "python -m train references --skills carry-box,push-suitcase,walk-to --count 100 --out refs/ [--seed S] [--workers K]": (
        SYNOPSIS
    ),
    "python -m train fetch-clips [--out DIR] [--wheel FILE] [--force]": SYNOPSIS,
    # docs/vlm.md
    "oc-drake plan --plan-file plan.json [--scene scene.yaml] --out runs/vlm": SYNOPSIS,
}
"""Every command of the docs that the test does not run, and why."""

DYNAMIC_FLAGS = {"python -m train train"}
"""Commands whose dotted flags (``--env.num-envs``) are tyro's field overrides: not in the argparse parser."""


# ---------------------------------------------------------------------------------------------- the parsers


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


@functools.cache
def _parsers() -> dict[str, argparse.ArgumentParser]:
    """Every command of both programs, by its name (``oc-drake plan``), with the parser that reads its flags."""
    import train.__main__ as train_main
    from oc_drake.cli import build_parser
    from train import bench, export, play, train_cli

    parsers: dict[str, argparse.ArgumentParser] = {}
    for program, top, delegated in (
        ("oc-drake", build_parser(), {}),
        (
            "python -m train",
            train_main.build_parser(),
            {
                "train": train_cli.build_parser(),
                "plot": train_main.build_plot_parser(),
                "export": export.build_parser(),
                "play": play.build_parser(),
                "bench": bench.build_parser(),
            },
        ),
    ):
        parsers[program] = top
        for name, sub in _subcommands(top).items():
            parsers[f"{program} {name}"] = delegated.get(name, sub)
        assert set(delegated) <= set(_subcommands(top)), program
    return parsers


def _long_flags(parser: argparse.ArgumentParser) -> set[str]:
    return {o for a in parser._actions for o in a.option_strings if o.startswith("--") and o != "--help"}


# ---------------------------------------------------------------------------------------------- docs/cli.md


def _cli_sections() -> dict[str, str]:
    """docs/cli.md's ``## <command>`` sections: their text by command."""
    sections: dict[str, str] = {}
    title = None
    for line in CLI_DOC.read_text().splitlines():
        if line.startswith("## "):
            title = line[3:].strip()
            sections[title] = ""
        elif title is not None:
            sections[title] += line + "\n"
    return {t: text for t, text in sections.items() if t.startswith(("oc-drake", "python -m train"))}


def _table_flags(section: str) -> set[str]:
    """The flags a section lists: the first cell of its table rows."""
    return set(re.findall(r"^\|\s*`(--[^`\s]+)", section, flags=re.MULTILINE))


def test_cli_doc_has_one_section_per_command():
    assert set(_cli_sections()) == set(_parsers())


@pytest.mark.parametrize("command", sorted(_parsers()))
def test_cli_doc_lists_exactly_the_flags_of_the_parser(command):
    parser = _parsers()[command]
    section = _cli_sections()[command]
    documented = _table_flags(section)
    if command in DYNAMIC_FLAGS:
        documented = {f for f in documented if "." not in f}
        assert "--FIELD VALUE" in section, "the field overrides' pattern"
    defined = _long_flags(parser)
    assert defined - documented == set(), f"flags of {command} missing from docs/cli.md"
    assert documented - defined == set(), f"flags docs/cli.md lists for {command} that it does not define"
    for action in parser._actions:  # positional choices (layout heart|word, bench sampler|plan|loop, the subcommands)
        if not action.option_strings and action.choices:
            for choice in action.choices:
                assert f"{choice}" in section, f"{command}: {choice} is not in docs/cli.md"


# ---------------------------------------------------------------------------------------------- the README's links


def test_every_docs_page_is_linked_from_the_readme():
    readme = README.read_text()
    pages = sorted(p.name for p in DOCS.glob("*.md"))
    assert "cli.md" in pages and "benchmark.md" in pages
    assert [p for p in pages if f"](docs/{p})" not in readme] == []


# ---------------------------------------------------------------------------------------------- the commands


def _command_key(text: str) -> str:
    """A command as `SHORT` and `NOT_RUN` name it: its comment cut, blanks collapsed; a multi-line one by its first line."""
    lines = text.splitlines()
    first = re.sub(r"\s+#\s.*$", "", lines[0]).strip()
    first = " ".join(first.split())
    return first + " ..." if len(lines) > 1 else first


@functools.cache
def doc_commands() -> dict[str, list[str]]:
    """Every command of the shell code blocks of README.md and docs/*.md, by `_command_key`, with where it is."""
    commands: dict[str, list[str]] = {}
    for path in [README, *sorted(DOCS.glob("*.md"))]:
        lines = path.read_text().splitlines()
        fence: str | None = None
        i = 0
        while i < len(lines):
            line = lines[i]
            opening = re.match(r"^\s*```(\S*)\s*$", line)
            if opening:
                fence = opening.group(1) if fence is None else None
                i += 1
                continue
            text = line.strip().removeprefix("$ ")
            start = i
            if fence in SHELL_FENCES and _ASSIGNMENTS.sub("", text).startswith(COMMAND_PREFIXES):
                while True:  # a quote or a backslash carries a command onto the next lines
                    try:
                        shlex.split(text, comments=True)
                        complete = not text.endswith("\\")
                    except ValueError:
                        complete = False
                    if complete or i + 1 >= len(lines):
                        break
                    i += 1
                    text += "\n" + lines[i]
                commands.setdefault(_command_key(text), []).append(f"{path.relative_to(REPO)}:{start + 1}")
            i += 1
    return commands


def _is_help(command: str) -> bool:
    return command.split()[-1] in ("--help", "-h")


def _to_run() -> list[str]:
    return sorted(c for c in doc_commands() if _is_help(c) or c in SHORT)


def test_the_docs_hold_the_commands_this_test_knows():
    found = doc_commands()
    assert len(found) >= 40, sorted(found)
    assert {"oc-drake --help", "python -m train --help", "oc-drake --version"} <= set(found)


def test_every_doc_command_is_run_or_listed():
    found = doc_commands()
    unclassified = {c: where for c, where in found.items() if not _is_help(c) and c not in SHORT and c not in NOT_RUN}
    assert unclassified == {}, "add each to SHORT (the test runs it) or NOT_RUN (with the reason)"
    assert set(SHORT) & set(NOT_RUN) == set()
    stale = sorted((set(SHORT) | set(NOT_RUN)) - set(found))
    assert stale == [], "no longer in the docs"
    assert len(_to_run()) <= 8, "keep this test fast"


def _program(command: str) -> tuple[str, list[str]] | None:
    """The parser name (``oc-drake plan``) of a command and its words after the program; ``None`` for other programs."""
    words = _ASSIGNMENTS.sub("", command).split()
    if words[0] == "oc-drake":
        program, rest = "oc-drake", words[1:]
    elif words[:3] == ["python", "-m", "train"]:
        program, rest = "python -m train", words[3:]
    else:
        return None
    sub = next((w for w in rest if not w.startswith(("-", "["))), None)
    name = f"{program} {sub}" if sub is not None and f"{program} {sub}" in _parsers() else program
    return name, rest


@pytest.mark.parametrize("command", sorted(doc_commands()))
def test_doc_commands_use_only_flags_the_parsers_define(command):
    found = _program(command)
    if found is None:
        return  # make, .venv/bin/...
    name, rest = found
    flags = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9.-]*)", " ".join(rest)))
    if name in DYNAMIC_FLAGS:
        flags = {f for f in flags if "." not in f}
    parser = _parsers()[name]
    allowed = _long_flags(parser) | {"--help"}
    assert flags - allowed == set(), f"{command} ({', '.join(doc_commands()[command])})"


def _argv(command: str, tmp: Path) -> tuple[list[str], dict[str, str]]:
    """The command as an argument list for `subprocess.run`, placeholders substituted, and its environment."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
    words = shlex.split(command)
    while words and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*=.*", words[0]):
        key, value = words.pop(0).split("=", 1)
        env[key] = value
    for i, word in enumerate(words):
        head, sep, tail = word.partition("/")
        if head in SUBSTITUTIONS:
            words[i] = SUBSTITUTIONS[head].format(tmp=tmp) + sep + tail
    if words[0] == "oc-drake":
        words[0] = str(BIN / "oc-drake")
    elif words[:3] == ["python", "-m", "train"]:
        words[0] = sys.executable
    elif words[0].startswith(".venv/bin/"):
        words[0] = str(BIN / words[0].removeprefix(".venv/bin/"))
    return words, env


@pytest.mark.parametrize("command", _to_run())
def test_doc_command_runs(command, tmp_path):
    argv, env = _argv(command, tmp_path)
    r = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=180)
    assert r.returncode == 0, f"{command} ({', '.join(doc_commands()[command])}):\n{r.stdout}\n{r.stderr}"
    assert r.stdout.strip(), command
    if " --out DIR" in command and " plan " in f" {command} ":
        assert (tmp_path / "out" / "plan.npz").is_file()


def test_every_image_the_docs_show_exists():
    for page in [README, *sorted(DOCS.glob("*.md"))]:
        for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", page.read_text()):
            assert (page.parent / target).is_file(), f"{page.name}: image {target} does not exist"


def test_the_architecture_picture_is_the_diagram_a_run_draws_today(tmp_path):
    # docs/architecture.md shows it; write_diagram gives the same bytes every run, so a stale picture fails here.
    from oc_drake.planning.scenarios import random_scenario
    from oc_drake.run import run_task
    from oc_drake.tasks.stages import single_skill_task

    scene, goal = random_scenario("carry-box", 0)
    task = single_skill_task(goal)
    run_task(scene, task, executor="assisted", out_dir=tmp_path, seed=0, max_time_s=0.02, progress=False)
    assert (tmp_path / "diagram.svg").read_bytes() == (DOCS / "img" / "closed_loop_assisted.svg").read_bytes()
