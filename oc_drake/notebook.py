"""What the notebooks in ``notebooks/`` share: the quick flag, where their runs go, recordings shown inline.

The notebooks run headless as tests (``tests/notebooks``) with ``OC_DRAKE_NOTEBOOK_QUICK=1``
(`QUICK_ENV`), which shortens their simulations to a few seconds and their training to 2 iterations;
without it each does the real thing (a whole carry, the smoke training). ``docs/notebooks.md`` lists
what each notebook shows and what the flag changes.

Pure: no Drake, MuJoCo, torch or IPython. A notebook wraps the text of `inline_html` in
``IPython.display.HTML``.
"""

from __future__ import annotations

import html
import os
from collections.abc import Mapping
from pathlib import Path

from oc_drake.errors import UsageError
from oc_drake.runs import RUNS_DIR, new_run_dir

QUICK_ENV = "OC_DRAKE_NOTEBOOK_QUICK"
"""The environment variable that shrinks every notebook's loops: ``1`` quick, ``0`` or unset the real thing."""
RUNS_ENV = "OC_DRAKE_NOTEBOOK_RUNS"
"""The environment variable naming the folder the notebooks' runs go under (default `DEFAULT_RUNS_DIR`)."""
DEFAULT_RUNS_DIR = RUNS_DIR
"""Where the notebooks' runs go when `RUNS_ENV` is unset: ``runs/`` of the current folder, which in Jupyter is the
notebook's own (``notebooks/runs/``, which git ignores)."""

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("", "0", "false", "no", "off")


def quick_mode(environ: Mapping[str, str] | None = None) -> bool:
    """Whether `QUICK_ENV` asks for the short version of each notebook.

    Args:
        environ: the environment to read (default ``os.environ``).

    Returns:
        ``True`` for ``1``, ``true``, ``yes`` or ``on`` (any case); ``False`` when unset, empty, ``0``,
        ``false``, ``no`` or ``off``.

    Raises:
        UsageError: naming `QUICK_ENV` and its value, for anything else.
    """
    value = (os.environ if environ is None else environ).get(QUICK_ENV, "")
    word = value.strip().lower()
    if word in _TRUE:
        return True
    if word in _FALSE:
        return False
    raise UsageError(QUICK_ENV, f"expected 1 (quick) or 0 (the real thing), got {value!r}")


def run_folder(name: str, environ: Mapping[str, str] | None = None) -> Path:
    """A new ``<root>/<YYYYmmdd-HHMMSS>-<name>`` folder for a notebook's run (`oc_drake.runs.new_run_dir`).

    Args:
        name: what the run is (``quickstart``, ``logs``); the folder's name ends with it.
        environ: the environment to read `RUNS_ENV` from (default ``os.environ``).

    Returns:
        The folder, made and empty: under `RUNS_ENV` when it is set and not empty, else under
        `DEFAULT_RUNS_DIR`.

    Raises:
        UsageError: naming `RUNS_ENV`, when it names something that is not a folder.
    """
    root_text = (os.environ if environ is None else environ).get(RUNS_ENV, "")
    root = Path(root_text) if root_text else DEFAULT_RUNS_DIR
    if root.exists() and not root.is_dir():
        raise UsageError(RUNS_ENV, f"{str(root)!r} is not a folder")
    return new_run_dir(name, root)


def inline_html(document: str, *, height_px: int = 480) -> str:
    """An ``<iframe>`` that shows the HTML ``document`` (a Meshcat recording, a ``replay.html``) in a notebook cell.

    The document goes into the frame's ``srcdoc`` attribute, escaped, so it needs no server and no
    file beside the notebook: a notebook saved with its outputs shows it anywhere. The frame sits in
    a ``<div>``: IPython warns about HTML that starts with an ``<iframe>``.

    Args:
        document: a whole HTML document.
        height_px: the frame's height in pixels (its width is the cell's).

    Returns:
        The ``<iframe>`` element in a ``<div>``, as HTML text (``IPython.display.HTML(inline_html(...))`` shows it).

    Raises:
        UsageError: naming ``height_px`` when it is not a positive integer.
    """
    if isinstance(height_px, bool) or not isinstance(height_px, int) or height_px <= 0:
        raise UsageError("height_px", f"must be a positive integer, got {height_px!r}")
    frame = f'<iframe srcdoc="{html.escape(document, quote=True)}" style="width: 100%; height: {height_px}px; border: none">'
    return f"<div>{frame}</iframe></div>"
