"""An eval's outputs: ``results.json``, ``results.md`` (ours beside the paper's) and PNG plots."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from oc_drake.evaluation.metrics import PAPER, aggregate
from oc_drake.evaluation.protocol import Episode
from oc_drake.evaluation.runner import EvalConfig
from oc_drake.runs import write_json

PLOTS = ("success_per_seed.png", "error_per_seed.png", "error_histogram.png")
"""The plots `write_report` draws."""


def episodes_digest(eps: Sequence[Episode]) -> str:
    """SHA-256 (16 hex digits) of the episodes' digests in order: equal for two evals of the same episodes."""
    return hashlib.sha256(",".join(ep.digest for ep in eps).encode()).hexdigest()[:16]


def results_dict(
    config: EvalConfig,
    seeds: list[int],
    count: int,
    records: Sequence[dict[str, Any]],
    eps: Sequence[Episode],
    wall_time_s: float,
    command: str | None = None,
    code: dict[str, Any] | None = None,
    resumed_with: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The ``results.json`` object: the eval's settings, `aggregate`'s figures, the paper's for the task, the code."""
    figures = aggregate(records, seeds)
    return {
        "task": config.task,
        "executor": config.executor,
        "checkpoint": config.checkpoint,
        "assist_scale": config.assist_scale,
        "disturb": config.disturb,
        "max_time_s": config.max_time_s,
        "replanning": config.replanning,
        "episodes": count,
        "seeds": seeds,
        "episodes_digest": episodes_digest(eps),
        **figures,
        "paper": PAPER.get((config.task, config.disturb)),
        "command": command,
        "code": code,
        **({"resumed_with": resumed_with} if resumed_with else {}),
        "wall_time_s": wall_time_s,
        "episode_wall_time_s": float(sum(r["wall_time_s"] or 0.0 for r in records)),
    }


def format_figure(mean: float | None, std: float | None = None, *, scale: float = 1.0, digits: int = 3) -> str:
    """``mean`` (times ``scale``) to ``digits`` places, `` ± std`` when given; ``n/a`` for none."""
    if mean is None:
        return "n/a"
    text = f"{mean * scale:.{digits}f}"
    return text if std is None else f"{text} ± {std * scale:.{digits}f}"


def results_markdown(results: dict[str, Any]) -> str:
    """``results.md``: the eval's main figures beside the paper's, the stages, the failure causes, the plots."""
    paper = results.get("paper") or {}
    p = lambda key, digits=1: "n/a" if paper.get(key) is None else f"{paper[key]:.{digits}f}"  # noqa: E731
    setting = f"{results['executor']} executor"
    if results["executor"] == "policy":
        setting += f" ({results['checkpoint']}, assist scale {results['assist_scale']:g})"
    if results["disturb"]:
        setting += f", disturbance {results['disturb']}"
    replanning = results.get("replanning", True)
    if not replanning:
        setting += ", replanning off"
    lines = [
        f"# Eval: {results['task']}, {setting}",
        "",
        f"{results['episodes_total']} episodes: {results['episodes']} for each of the seeds {', '.join(str(s) for s in results['seeds'])} "
        f"(episode list {results['episodes_digest']}); mean ± standard deviation over seeds.",
        "",
        "| figure | ours | paper |",
        "|---|---|---|",
        f"| success, {'R_succ* (replanning on)' if replanning else 'R_succ (replanning off)'} (%) "
        f"| {format_figure(results['success_rate_mean'], results['success_rate_std'], scale=100, digits=1)} "
        f"| {p('success_replanning' if replanning else 'success')} |",
        f"| success without a replan (%{'; a lower bound on R_succ' if replanning else ''}) | "
        f"{format_figure(results['success_without_replans_rate_mean'], results['success_without_replans_rate_std'], scale=100, digits=1)} "
        f"| {p('success') if replanning else ''} |",
        f"| final object error E_obj^T (m) | {format_figure(results['final_object_error_mean'], results['final_object_error_std'])} "
        f"| {p('final_object_error', 2)} |",
        f"| replans per episode | {format_figure(results['replans_mean'], results['replans_std'], digits=2)} | {p('replans', 2)} |",
        f"| torso tracking error (m) | {format_figure(results['torso_tracking_error_mean'], results['torso_tracking_error_std'])} | |",
        f"| object tracking error (m) | {format_figure(results['object_tracking_error_mean'], results['object_tracking_error_std'])} | |",
        f"| drops per episode | {format_figure(results['drops_mean'], results['drops_std'], digits=2)} | |",
        f"| assist impulse per episode (N s) | {format_figure(results['assist_impulse_mean'], results['assist_impulse_std'], digits=0)} | |",
    ]
    if results.get("rounds_mean") is not None:
        lines.append(
            f"| rounds (carries completed) | {format_figure(results['rounds_mean'], results['rounds_std'], digits=1)} | |"
        )
    if results.get("rss_growth_mean") is not None:
        lines.append(
            f"| resident memory growth once warm | {format_figure(results['rss_growth_mean'], results['rss_growth_std'], scale=100, digits=1)} % | |"
        )
    if results["goal_distance_mean"] is not None:
        lines.append(
            f"| final goal distance (m) | {format_figure(results['goal_distance_mean'], results['goal_distance_std'])} | |"
        )
    stages = results["stage_success_rate_mean"]
    if len(stages) > 1:
        paper_stages = paper.get("stages") or []
        lines += ["", "| stage | success (%) | paper |", "|---|---|---|"]
        for k, (m, s) in enumerate(zip(stages, results["stage_success_rate_std"], strict=True)):
            lines.append(
                f"| {k + 1} | {format_figure(m, s, scale=100, digits=1)} | {paper_stages[k] if k < len(paper_stages) else 'n/a'} |"
            )
    lines += ["", "Failure causes:", ""]
    causes = results["failure_causes"]
    if causes:
        lines += ["| cause | episodes |", "|---|---|", *(f"| {c} | {n} |" for c, n in causes.items())]
    else:
        lines.append("none: every episode succeeded.")
    lines += [
        "",
        "Per seed:",
        "",
        "| seed | episodes | success (%) | final object error (m) | replans |",
        "|---|---|---|---|---|",
    ]
    for row in results["per_seed"]:
        lines.append(
            f"| {row['seed']} | {row['episodes']} | {format_figure(row['success_rate'], scale=100, digits=1)} "
            f"| {format_figure(row['final_object_error'])} | {format_figure(row['replans'], digits=2)} |"
        )
    lines += ["", *(f"![{name}]({name})" for name in PLOTS), ""]
    return "\n".join(lines)


def _jitter(x: int, n: int) -> np.ndarray:
    """``n`` x positions spread about ``x`` (so the dots of one seed do not hide each other)."""
    return x + np.linspace(-0.2, 0.2, n) if n > 1 else np.full(n, float(x))


def write_plots(out_dir: Path, results: dict[str, Any], records: Sequence[dict[str, Any]]) -> list[Path]:
    """`PLOTS`: success per seed, the final error per seed (each episode a dot), the errors' histogram."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = [row["seed"] for row in results["per_seed"]]
    error_key = "goal_distance_m" if results["goal_distance_mean"] is not None else "final_object_error_m"
    label = "final goal distance (m)" if error_key == "goal_distance_m" else "final object error (m)"
    title = f"{results['task']}, {results['executor']}"
    paths = [out_dir / name for name in PLOTS]

    fig, ax = plt.subplots(figsize=(5, 3.2))
    rates = [100 * (row["success_rate"] or 0.0) for row in results["per_seed"]]
    ax.bar([str(s) for s in seeds], rates, color="tab:blue")
    ax.axhline(100 * (results["success_rate_mean"] or 0.0), color="k", lw=1, ls="--", label="mean")
    paper = (results.get("paper") or {}).get("success_replanning")
    if paper is not None:
        ax.axhline(paper, color="tab:red", lw=1, label="paper R_succ*")
    ax.set(xlabel="seed", ylabel="success (%)", ylim=(0, 105), title=title)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(paths[0], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for i, s in enumerate(seeds):
        rs = [r for r in records if r["seed"] == s and r.get(error_key) is not None]
        ok = [r[error_key] for r in rs if r["success"]]
        bad = [r[error_key] for r in rs if not r["success"]]
        ax.scatter(_jitter(i, len(ok)), ok, s=10, color="tab:green", label="success" if i == 0 else None)
        ax.scatter(_jitter(i, len(bad)), bad, s=10, color="tab:red", marker="x", label="failure" if i == 0 else None)
    ax.set_xticks(range(len(seeds)), [str(s) for s in seeds])
    ax.set_xlim(-0.5, len(seeds) - 0.5)
    values = [float(r[error_key]) for r in records if r.get(error_key) is not None]
    if values and min(values) > 0 and max(values) / min(values) > 30:
        ax.set_yscale("log")  # successes at centimetres, failures at metres
    ax.set(xlabel="seed", ylabel=label, title=title)
    if records:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(paths[1], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.2))
    values = [r[error_key] for r in records if r.get(error_key) is not None]
    ax.hist(values, bins=min(30, max(5, len(values) // 3)), color="tab:blue")
    ax.set(xlabel=label, ylabel="episodes", title=title)
    fig.tight_layout()
    fig.savefig(paths[2], dpi=100)
    plt.close(fig)
    return paths


def write_report(
    out_dir: Path,
    config: EvalConfig,
    seeds: list[int],
    count: int,
    records: Sequence[dict[str, Any]],
    eps: Sequence[Episode],
    *,
    wall_time_s: float,
    command: str | None = None,
    code: dict[str, Any] | None = None,
    resumed_with: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Write ``results.json``, ``results.md`` and `PLOTS` into ``out_dir``; returns the results."""
    results = results_dict(config, seeds, count, records, eps, wall_time_s, command, code, resumed_with)
    write_json(out_dir / "results.json", results)
    (out_dir / "results.md").write_text(results_markdown(results))
    write_plots(out_dir, results, records)
    return results
