import json
import subprocess
import sys

import pytest

from train.plots import plot_metrics, read_metrics


def test_the_curves_are_written_as_a_png(tmp_path):
    metrics = tmp_path / "metrics.jsonl"
    rows = [{"iteration": i, "env_steps": 100 * i, "mean_reward": 0.1 * i, "assist_scale": 1.0} for i in range(1, 6)]
    metrics.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    out = plot_metrics(metrics, tmp_path / "curves.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
    assert [r["iteration"] for r in read_metrics(metrics)] == [1, 2, 3, 4, 5]


def test_a_bad_metrics_file_is_refused_in_one_line(tmp_path):
    bad = tmp_path / "metrics.jsonl"
    bad.write_text('{"iteration": 1}\nnot json\n')
    with pytest.raises(ValueError, match="line 2: not JSON"):
        read_metrics(bad)
    r = subprocess.run(
        [sys.executable, "-m", "train", "plot", "--metrics", str(bad), "--out", str(tmp_path / "x.png")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and r.stderr.startswith("error: --metrics: ")
