"""oc_drake.notebook: the quick flag, the notebooks' run folders, a document shown in an iframe."""

from __future__ import annotations

import json
import subprocess
import sys
from html.parser import HTMLParser

import pytest

from oc_drake.errors import UsageError
from oc_drake.notebook import DEFAULT_RUNS_DIR, QUICK_ENV, RUNS_ENV, inline_html, quick_mode, run_folder


@pytest.mark.parametrize("value", ["1", "true", "YES", " on "])
def test_the_quick_flag_is_on_for_one_and_its_spellings(value):
    assert quick_mode({QUICK_ENV: value}) is True


@pytest.mark.parametrize("value", ["0", "", "false", "No", "off"])
def test_the_quick_flag_is_off_for_zero_and_its_spellings(value):
    assert quick_mode({QUICK_ENV: value}) is False


def test_the_quick_flag_is_off_when_unset():
    assert quick_mode({}) is False


def test_the_quick_flag_reads_the_process_environment(monkeypatch):
    monkeypatch.setenv(QUICK_ENV, "1")
    assert quick_mode() is True
    monkeypatch.delenv(QUICK_ENV)
    assert quick_mode() is False


@pytest.mark.parametrize("value", ["2", "quick", "1.0"])
def test_any_other_value_of_the_quick_flag_names_the_variable_and_the_value(value):
    with pytest.raises(UsageError) as info:
        quick_mode({QUICK_ENV: value})
    assert info.value.flag == QUICK_ENV
    assert repr(value) in str(info.value)


def test_a_run_folder_is_made_under_the_folder_the_variable_names(tmp_path):
    first = run_folder("logs", {RUNS_ENV: str(tmp_path / "runs")})
    second = run_folder("logs", {RUNS_ENV: str(tmp_path / "runs")})
    assert first.parent == tmp_path / "runs" and second.parent == tmp_path / "runs"
    assert first != second and first.is_dir() and second.is_dir()
    assert first.name.endswith("-logs") and not any(first.iterdir())


def test_a_run_folder_goes_under_runs_of_the_current_folder_by_default(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    folder = run_folder("quickstart", {RUNS_ENV: ""})
    assert folder.parent == DEFAULT_RUNS_DIR and (tmp_path / "runs" / folder.name).is_dir()


def test_a_runs_variable_that_names_a_file_is_refused(tmp_path):
    file = tmp_path / "a-file"
    file.write_text("")
    with pytest.raises(UsageError) as info:
        run_folder("logs", {RUNS_ENV: str(file)})
    assert info.value.flag == RUNS_ENV and str(file) in str(info.value)


class _Frames(HTMLParser):
    """The attributes of every <iframe>, as an HTML parser (a browser's rules) reads them."""

    def __init__(self) -> None:
        super().__init__()
        self.frames: list[dict[str, str | None]] = []

    def handle_starttag(self, tag, attrs):
        if tag == "iframe":
            self.frames.append(dict(attrs))


def test_the_iframe_carries_the_document_back_unchanged_through_an_html_parser():
    document = '<!DOCTYPE html><html><body><p class="x">a & b < c > d \'quoted\' "double"</p>&amp;</body></html>'
    parser = _Frames()
    parser.feed(inline_html(document, height_px=321))
    parser.close()
    assert len(parser.frames) == 1
    assert parser.frames[0]["srcdoc"] == document
    assert "height: 321px" in (parser.frames[0]["style"] or "")


@pytest.mark.parametrize("height", [0, -5, 2.5, True])
def test_a_frame_height_that_is_not_a_positive_integer_is_refused(height):
    with pytest.raises(UsageError) as info:
        inline_html("<html></html>", height_px=height)
    assert info.value.flag == "height_px" and repr(height) in str(info.value)


def test_the_module_imports_neither_drake_mujoco_torch_nor_ipython():
    code = "import json, sys, oc_drake.notebook; print(json.dumps(sorted(m.split('.')[0] for m in sys.modules)))"
    loaded = set(json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout))
    assert not loaded & {"pydrake", "mujoco", "torch", "IPython"}
