"""Training curves from a run's ``metrics.jsonl`` as a PNG (``python -m train plot``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

CURVES = (
    ("mean_reward", "mean reward per step"),
    ("mean_episode_length", "mean episode length (steps)"),
    ("env/fall_rate", "falls per world-step"),
    ("assist_scale", "assist scale"),
)
"""The panels: metric key and axis label."""


def read_metrics(path: Path) -> list[dict]:
    """The rows of a ``metrics.jsonl`` (one JSON object a line); a line that is not one raises ``ValueError`` naming it."""
    rows = []
    for number, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: line {number}: not JSON ({e.msg})") from None
        if not isinstance(row, dict) or "iteration" not in row:
            raise ValueError(f"{path}: line {number}: expected an object with an 'iteration'")
        rows.append(row)
    if not rows:
        raise ValueError(f"{path}: no rows")
    return rows


def plot_metrics(metrics: Path, out: Path, *, title: str | None = None) -> Path:
    """Write the `CURVES` of the run in ``metrics`` against the environment steps into ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_metrics(metrics)
    steps = [row.get("env_steps", row["iteration"]) for row in rows]
    fig, axes = plt.subplots(len(CURVES), 1, figsize=(7, 2.2 * len(CURVES)), sharex=True)
    for ax, (key, label) in zip(axes, CURVES, strict=True):
        values = [row.get(key) for row in rows]
        points = [(s, v) for s, v in zip(steps, values, strict=True) if isinstance(v, int | float) and math.isfinite(v)]
        if points:
            ax.plot([p[0] for p in points], [p[1] for p in points], lw=1.2)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("environment steps")
    fig.suptitle(title or str(Path(metrics).parent.name), fontsize=10)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
