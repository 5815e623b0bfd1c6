"""docs/results.md is the page `oc_drake.evaluation.summary` makes from the evals committed under results/."""

from __future__ import annotations

import json
from pathlib import Path

from oc_drake.evaluation.summary import main, results_page

REPO = Path(__file__).resolve().parents[2]


def _evals():
    return sorted(p.parent for p in (REPO / "results").glob("*/results.json"))


def test_docs_results_is_the_page_of_the_committed_evals():
    evals = _evals()
    assert evals, "no committed evals under results/"
    assert (REPO / "docs" / "results.md").read_text() == results_page(evals), (
        "docs/results.md is stale: python -m oc_drake.evaluation.summary results/*/ --out docs/results.md"
    )


def test_each_committed_eval_has_a_record_per_episode():
    for d in _evals():
        results = json.loads((d / "results.json").read_text())
        records = [json.loads(line) for line in (d / "episodes.jsonl").read_text().splitlines()]
        wanted = {(s, i) for s in results["seeds"] for i in range(results["episodes"])}
        assert {(r["seed"], r["index"]) for r in records} >= wanted, d.name
        assert results["episodes_total"] == len(wanted), d.name
        # The headline figure from the records themselves.
        mine = [r for r in records if (r["seed"], r["index"]) in wanted]
        if len(results["seeds"]) == 1:
            assert results["success_rate_mean"] == sum(r["success"] for r in mine) / len(mine), d.name


def test_an_unfinished_eval_is_refused(tmp_path, capsys):
    (tmp_path / "half").mkdir()
    assert main([str(tmp_path / "half"), "--out", str(tmp_path / "r.md")]) == 2
    assert "no results.json" in capsys.readouterr().err
