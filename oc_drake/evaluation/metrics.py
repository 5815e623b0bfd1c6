"""An eval's figures from its episode records (`oc_drake.evaluation.runner`): per seed, then mean and spread over seeds.

As the paper reports them: each figure is computed per seed (a rate over the seed's episodes, or a
mean over them), then averaged over the seeds, with the standard deviation over seeds (``ddof=0``,
the spread of the seeds' own figures; 0 for one seed). Error and tracking means are over the
episodes that have the figure (a crashed episode has none). Pure: numpy only.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

PAPER: dict[tuple[str, str | None], dict[str, Any]] = {
    ("carry-box", None): {"success": 98.7, "success_std": 0.6, "success_replanning": 99.7, "final_object_error": 0.07, "replans": 0.01},
    ("push-suitcase", None): {"success": 82.5, "success_std": 2.7, "success_replanning": 94.5, "final_object_error": 0.27, "replans": 0.77},
    ("stack-boxes", None): {"success": 56.6, "success_replanning": 80.5, "replans": 0.96, "stages": [89.0, 87.0, 56.5]},
    ("push-stack", None): {"success": 76.5, "success_replanning": 84.5, "replans": 0.84, "stages": [91.5, 76.5]},
    ("relocate-ball", None): {"success": 72.5, "success_replanning": 89.0, "final_object_error": 0.35},
    ("slide-box", None): {"success": 81.5, "success_replanning": 92.4, "final_object_error": 0.24},
    ("kick-ball", None): {"success": 76.5, "final_object_error": 1.39},
    ("relocate-kick", None): {"success": 53.1, "final_object_error": 1.87},
    ("push-relocate", None): {"success": 68.1, "success_replanning": 85.5, "final_object_error": 0.53},
    ("carry-box", "drop"): {"success_replanning": 92.5, "replans": 1.64, "final_object_error": 0.107},
    ("carry-box", "offset"): {"success_replanning": 97.5, "replans": 1.52, "final_object_error": 0.123},
    ("push-suitcase", "offset"): {"success_replanning": 89.5, "replans": 1.78, "final_object_error": 0.122},
}  # fmt: skip
"""The paper's figures per (task, disturbance): its Tables 1 and 2 (meta-skills and chaining, with and without
replanning), its disturbance table and its additional-task table. Success in %, errors in m. The paper's R_succ runs
without replanning, R_succ* (``success_replanning``) with it."""


def _finite(values: Sequence[Any]) -> list[float]:
    return [float(v) for v in values if v is not None and np.isfinite(float(v))]


def _mean(values: Sequence[Any]) -> float | None:
    v = _finite(values)
    return float(np.mean(v)) if v else None


def _over_seeds(per_seed: Sequence[float | None]) -> tuple[float | None, float | None]:
    v = _finite(per_seed)
    if not v:
        return None, None
    return float(np.mean(v)), float(np.std(v))


def aggregate(records: Sequence[dict[str, Any]], seeds: Sequence[int]) -> dict[str, Any]:
    """The eval's figures (see the module docstring); ``records`` may hold several seeds, in any order (the same figures).

    Raises:
        ValueError: a record of a seed not in ``seeds``, or two records of one episode.
    """
    records = sorted(records, key=lambda r: (r["seed"], r["index"]))  # the same sums, bit for bit, in any order
    keys = [(r["seed"], r["index"]) for r in records]
    if len(set(keys)) != len(keys):
        dup = next(k for k, n in Counter(keys).items() if n > 1)
        raise ValueError(f"records: episode {dup} appears more than once")
    by_seed: dict[int, list[dict[str, Any]]] = {int(s): [] for s in seeds}
    for r in records:
        if r["seed"] not in by_seed:
            raise ValueError(f"records: seed {r['seed']} is not one of {list(seeds)}")
        by_seed[r["seed"]].append(r)
    figures = {
        "success_rate": lambda rs: float(np.mean([bool(r["success"]) for r in rs])),
        "success_without_replans_rate": lambda rs: float(np.mean([bool(r["success_without_replans"]) for r in rs])),
        "final_object_error": lambda rs: _mean([r["final_object_error_m"] for r in rs]),
        "goal_distance": lambda rs: _mean([r.get("goal_distance_m") for r in rs]),
        "torso_tracking_error": lambda rs: _mean([r["torso_tracking_error_m"] for r in rs]),
        "object_tracking_error": lambda rs: _mean([r["object_tracking_error_m"] for r in rs]),
        "replans": lambda rs: _mean([r["replans"] for r in rs]),
        "drops": lambda rs: _mean([r["drops"] for r in rs]),
        "assist_impulse": lambda rs: _mean([r["assist_impulse_Ns"] for r in rs]),
        "sim_time": lambda rs: _mean([r["sim_time_s"] for r in rs]),
        "rounds": lambda rs: _mean([r.get("rounds") for r in rs]),
        "rss_growth": lambda rs: _mean([r.get("rss_growth") for r in rs]),
        "rss_max_mb": lambda rs: _mean([max((m for _, m in r.get("rss_mb") or []), default=None) for r in rs]),
    }
    per_seed: list[dict[str, Any]] = []
    for seed, rs in by_seed.items():
        row: dict[str, Any] = {"seed": seed, "episodes": len(rs)}
        for name, f in figures.items():
            row[name] = f(rs) if rs else None
        per_seed.append(row)
    out: dict[str, Any] = {"episodes_total": len(records)}
    for name in figures:
        mean, std = _over_seeds([row[name] for row in per_seed if row["episodes"]])
        out[f"{name}_mean"] = mean
        out[f"{name}_std"] = std
    stage_counts = {len(r["stage_success"]) for r in records if r["stage_success"]}
    stages = max(stage_counts) if stage_counts else 0
    stage_rates = []
    for k in range(stages):
        per = [
            float(np.mean([bool(r["stage_success"][k]) if len(r["stage_success"]) > k else False for r in rs]))
            for rs in by_seed.values()
            if rs
        ]
        stage_rates.append(_over_seeds(per))
    out["stage_success_rate_mean"] = [m for m, _ in stage_rates]
    out["stage_success_rate_std"] = [s for _, s in stage_rates]
    out["nonfinite_episodes"] = sum(1 for r in records if r.get("finite") is False)
    out["successes_with_tipped_objects"] = sum(1 for r in records if r["success"] and (r.get("tipped_objects") or 0) > 0)
    out["failure_causes"] = dict(Counter(r["cause"] for r in records if not r["success"]).most_common())
    out["per_seed"] = per_seed
    return out
