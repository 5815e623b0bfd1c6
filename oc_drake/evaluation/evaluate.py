"""`evaluate`: an eval's episodes run serially, in worker processes or as Ray tasks, into one folder that resumes.

The folder holds:

- ``eval.json``: the eval's `EvalConfig`, seeds and episode count (a resumed eval must match them),
  the command and the code (`code_version`: package version, git commit, whether the tree was dirty);
- ``episodes.jsonl``: one record per finished episode (`oc_drake.evaluation.runner`), appended as
  each finishes, in the order they finish. An interrupted eval resumes from it: the episodes it
  holds (same seed, index and digest) are not run again;
- ``runs/seedS/IIIII/summary.json``: each episode's run summary (its log and replay too with ``keep_runs``);
- once every episode has run: ``results.json``, ``results.md`` and the plots (`oc_drake.evaluation.report`).

Every backend runs the same episodes (`oc_drake.evaluation.protocol.episode`), each in a fresh
closed loop, so the records, and the figures computed from them in seed-and-index order, do not
depend on the backend or on the number of workers.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from oc_drake.errors import UsageError
from oc_drake.evaluation.protocol import Episode, check_task, episodes
from oc_drake.evaluation.runner import EvalConfig, run_episode
from oc_drake.runs import write_json

BACKENDS = ("local", "ray")
EVAL_FILE = "eval.json"
EPISODES_FILE = "episodes.jsonl"
FORMAT_VERSION = 1
"""``eval.json``'s ``format``: a folder written by another version is refused on resume."""


class EvalInterrupted(SystemExit):
    """An eval stopped before every episode ran (SIGINT, SIGTERM, a worker lost); ``episodes.jsonl`` holds the rest.

    A `SystemExit` with code 143 after SIGTERM, else 130: uncaught, it ends the process without a
    traceback; rerunning the same command resumes the eval.
    """

    def __init__(self, done: int, total: int, out_dir: Path, why: str) -> None:
        super().__init__(143 if why == "SIGTERM" else 130)
        self.done, self.total, self.out_dir, self.why = done, total, out_dir, why

    def __str__(self) -> str:
        return f"eval interrupted ({self.why}) after {self.done} of {self.total} episodes; rerun the command to resume from {self.out_dir}"


@dataclass(frozen=True)
class EvalResult:
    """What `evaluate` produced.

    Attributes:
        results: the ``results.json`` object.
        records: every episode's record, in seed-and-index order.
        out_dir: the eval's folder.
        ran: how many episodes this call ran (the others came from ``episodes.jsonl``).
    """

    results: dict[str, Any]
    records: list[dict[str, Any]]
    out_dir: Path
    ran: int


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"`` as ``[0, 1, 2]``; a `UsageError` for ``--seeds`` on anything else (empty, negative, repeated)."""
    try:
        seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise UsageError("--seeds", f"expected comma-separated non-negative integers, got {text!r}") from None
    if any(s < 0 for s in seeds):
        raise UsageError("--seeds", f"seeds must be non-negative, got {text!r}")
    if len(set(seeds)) != len(seeds):
        raise UsageError("--seeds", f"a seed appears twice in {text!r}")
    return seeds


def _check(config: EvalConfig, seeds: Sequence[int], count: int, workers: int, backend: str) -> None:
    from oc_drake.run import EXECUTORS, check_run_options

    check_task(config.task)
    if config.executor not in EXECUTORS:
        raise UsageError("--executor", f"unknown executor {config.executor!r} (known: {', '.join(EXECUTORS)})")
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise UsageError("--episodes", f"must be a positive integer, got {count!r}")
    if not seeds:
        raise UsageError("--seeds", "give at least one seed")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise UsageError("--workers", f"must be a positive integer, got {workers!r}")
    if backend not in BACKENDS:
        raise UsageError("--backend", f"unknown backend {backend!r} (known: {', '.join(BACKENDS)})")
    if config.checkpoint is not None and config.executor != "policy":
        raise UsageError("--checkpoint", f"goes with --executor policy; the {config.executor} executor reads no policy")
    if not (config.max_time_s > 0):
        raise UsageError("--max-time", f"must be positive, got {config.max_time_s!r}")
    # The options against the task's first episode (a disturbance that needs an object, ...).
    from oc_drake.evaluation.protocol import build, episode

    _, task = build(episode(config.task, seeds[0], 0))
    check_run_options(config.executor, task, config.disturb, config.assist_scale)
    if config.executor == "policy":
        from oc_drake.run import load_checkpoint

        load_checkpoint(None if config.checkpoint is None else Path(config.checkpoint))  # a bad file is refused now


def _read_records(path: Path) -> list[dict[str, Any]]:
    """The records of ``episodes.jsonl``; a last line cut off by an interruption is dropped (and the file truncated)."""
    if not path.exists():
        return []
    text = path.read_text()
    records: list[dict[str, Any]] = []
    good = 0
    for line in text.splitlines(keepends=True):
        try:
            if not line.endswith("\n"):
                raise ValueError("no newline")
            records.append(json.loads(line))
        except ValueError:
            if text[good + len(line) :].strip():
                raise UsageError("--out", f"{path} has a line that is not a record (byte {good}); it is not an eval's") from None
            with path.open("r+") as f:
                f.truncate(good)
            break
        good += len(line)
    return records


def code_version() -> dict[str, Any]:
    """The code an eval runs: the package's version and, from a git checkout, its commit and whether tracked files differ.

    ``commit`` and ``dirty`` are ``None`` outside a checkout (an installed wheel) or without git.
    """
    from oc_drake import __version__

    root = Path(__file__).resolve().parents[2]
    out: dict[str, Any] = {"oc_drake": __version__, "commit": None, "dirty": None}
    git = ["git", "-C", str(root)]
    try:
        commit = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True)
        status = subprocess.run(
            [*git, "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, timeout=30, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return out
    out["commit"] = commit.stdout.strip() or None
    out["dirty"] = bool(status.stdout.strip())
    return out


def _prepare(
    out_dir: Path, config: EvalConfig, seeds: Sequence[int], count: int, command: str | None
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Make or reopen the eval's folder: the records it already holds for this eval, and the code that ran them.

    ``eval.json`` keeps the code the eval began with (``code``) and, when a resume ran other code, each
    other version (``resumed_with``): its records then mix them.
    """
    code = code_version()
    meta: dict[str, Any] = {
        "format": FORMAT_VERSION,
        "config": config.to_dict(),
        "seeds": list(seeds),
        "episodes": count,
        "command": command,
        "code": code,
    }
    eval_file = out_dir / EVAL_FILE
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError("--out", f"{out_dir} is a file, not a folder")
    if eval_file.exists():
        try:
            old = json.loads(eval_file.read_text())
        except ValueError:
            raise UsageError("--out", f"{eval_file} is not an eval's eval.json") from None
        try:  # a field added since the folder was written takes its default
            same = old.get("format") == FORMAT_VERSION and EvalConfig.from_dict(old["config"]) == config
        except (KeyError, TypeError):
            same = False
        if not same:
            raise UsageError("--out", f"{out_dir} holds an eval with other settings ({old.get('config')}); give a new folder")
        if "code" in old:
            meta["code"] = old["code"]
            others = list(old.get("resumed_with", []))
            if code != old["code"] and code not in others:
                others.append(code)
            if others:
                meta["resumed_with"] = others
    elif out_dir.exists() and any(out_dir.iterdir()):
        raise UsageError("--out", f"{out_dir} is not empty and holds no eval (no {EVAL_FILE})")
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(eval_file, meta)
    return _read_records(out_dir / EPISODES_FILE), meta


def _worker_run(ep: Episode, config: EvalConfig, root: str) -> dict[str, Any]:
    return run_episode(ep, config, Path(root))


PARENT_POLL_S = 1.0
"""How often a worker checks that the eval that started it still runs, s."""


def _worker_init(parent: int) -> None:
    """A worker ends itself when its eval's process is gone (killed): it would go on writing into the eval's folder."""

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="oc-drake-eval-parent-watch").start()


class _TerminatedError(Exception):
    """SIGTERM reached the eval's process."""


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """While the eval runs its episodes, SIGTERM raises `_TerminatedError` in the main thread (then the workers stop too)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise _TerminatedError

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run_local(todo: Sequence[Episode], config: EvalConfig, root: Path, workers: int) -> Iterator[dict[str, Any]]:
    if workers == 1:
        for ep in todo:
            yield run_episode(ep, config, root)
        return
    # spawn: a fresh interpreter per worker (Drake's and ONNX Runtime's threads do not survive a fork).
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init, initargs=(os.getpid(),)
    )
    finished = False
    try:
        pending: set[Future[dict[str, Any]]] = {pool.submit(_worker_run, ep, config, str(root)) for ep in todo}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield f.result()
        finished = True
    finally:
        if not finished:
            # Interrupted (Ctrl-C, a lost worker) or abandoned: stop the episodes still running now rather than
            # wait minutes for them; their episodes run again on resume. (No public call does this before 3.14.)
            processes = getattr(pool, "_processes", None) or {}
            for proc in list(processes.values()):
                proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)


def _run_ray(
    todo: Sequence[Episode], config: EvalConfig, root: Path, workers: int, address: str | None
) -> Iterator[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise UsageError("--backend", "ray is not installed: pip install 'oc-drake[cluster]'") from None
    started = False
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)  # a local instance
        else:
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(_worker_run)
        refs = {remote.remote(ep, config, str(root)): ep for ep in todo}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        if started:
            ray.shutdown()


def evaluate(
    config: EvalConfig,
    *,
    seeds: Sequence[int],
    episodes_per_seed: int,
    out_dir: Path,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    command: str | None = None,
) -> EvalResult:
    """Run (or resume) the eval of ``config`` over ``episodes_per_seed`` episodes of each seed; write its folder.

    ``command`` (the command line, for the record) is stored in ``eval.json`` and ``results.json``;
    ``on_record`` is called with each record as it is written.

    Raises:
        UsageError: a bad option (named as the CLI names it), or an ``out_dir`` that holds something else.
        EvalInterrupted: SIGINT, SIGTERM or a lost worker stopped it; the records so far are kept.
    """
    from oc_drake.evaluation.report import write_report

    _check(config, seeds, episodes_per_seed, workers, backend)
    todo_all = episodes(config.task, list(seeds), episodes_per_seed)
    wanted = {ep.key: ep for ep in todo_all}
    records_file = out_dir / EPISODES_FILE
    old, meta = _prepare(out_dir, config, seeds, episodes_per_seed, command)
    done: dict[tuple[int, int], dict[str, Any]] = {}
    for r in old:
        key = (r["seed"], r["index"])
        if key in wanted and wanted[key].digest == r["digest"]:
            done[key] = r
    todo = [ep for ep in todo_all if ep.key not in done]
    start = time.perf_counter()
    bar = tqdm(
        total=len(todo_all), initial=len(done), desc=f"eval {config.task} ({config.executor})", unit="ep", disable=not progress
    )
    ran = 0

    def postfix() -> None:
        if done:
            bar.set_postfix(success=f"{sum(bool(r['success']) for r in done.values()) / len(done):.0%}", refresh=False)

    postfix()
    stream = (
        _run_ray(todo, config, out_dir, workers, ray_address) if backend == "ray" else _run_local(todo, config, out_dir, workers)
    )
    why: str | None = None
    with records_file.open("a") as f, _sigterm_raises():
        try:
            for record in stream:
                f.write(json.dumps(record) + "\n")
                f.flush()
                os.fsync(f.fileno())
                done[(record["seed"], record["index"])] = record
                ran += 1
                bar.update(1)
                postfix()
                if on_record is not None:
                    on_record(record)
        except KeyboardInterrupt:
            why = "KeyboardInterrupt"
        except _TerminatedError:
            why = "SIGTERM"
        except BrokenProcessPool:
            why = "a worker process died"
        except SystemExit as e:  # RunInterrupted from a serial run: SIGINT (130) or SIGTERM (143)
            why = "SIGTERM" if e.code == 143 else "SIGINT"
    bar.close()
    if why is not None or len(done) < len(todo_all):
        raise EvalInterrupted(len(done), len(todo_all), out_dir, why or "episodes missing")
    records = [done[ep.key] for ep in todo_all]
    results = write_report(
        out_dir,
        config,
        list(seeds),
        episodes_per_seed,
        records,
        todo_all,
        wall_time_s=time.perf_counter() - start,
        command=command,
        code=meta["code"],
        resumed_with=meta.get("resumed_with"),
    )
    return EvalResult(results, records, out_dir, ran)
