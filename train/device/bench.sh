#!/usr/bin/env bash
# The GPU backend's bench: WarpBackend at 1024 and 4096 worlds (and the env on it), JSON in $OUT.
#
# Run from the repository root on the GPU machine, e.g. through the device tool:
#   bash train/device/bench.sh
# It needs a Python with torch, numpy, mujoco (4.0.1), mujoco-warp (4.0.0) and warp-lang. It uses, first found:
#   $OC_PYTHON; .venv/bin/python in the repo; python3.
# Wheels for what is missing there can travel in .whl/ (carry it): they are installed into /tmp/site first, e.g.
#   pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
#     --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 -d .whl \
#     mujoco==4.0.1 mujoco-core==4.0.1 mujoco-warp==4.0.0 warp-lang==1.20.1 ruckig
# (the warp-lang wheel is about 150 MB: more than one call may carry; see docs/performance.md).
# The G1 scene is built from the repo where example-robot-data is installed, else read from
# train/device/carry_box_0.xml (regenerate it with `python -m train.device.gpu_bench --export`).
# Writes $OUT/bench_gpu.json (and $OUT/bench_gpu.log); ends within 8 minutes.
# BENCH_WORLDS and BENCH_STEPS override the world counts and the timed steps (a small run on a CPU: 4 and 3).
set -u -o pipefail
cd "$(dirname "$0")/../.."
OUT="${OUT:-/tmp/oc_drake_bench_out}"
mkdir -p "$OUT"
LOG="$OUT/bench_gpu.log"
if [ -n "${OC_PYTHON:-}" ]; then PY="$OC_PYTHON"
elif [ -x .venv/bin/python ]; then PY=.venv/bin/python
else PY=python3
fi
if [ -d .whl ] && ls .whl/*.whl >/dev/null 2>&1; then
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site .whl/*.whl >>"$LOG" 2>&1 \
    && export PYTHONPATH="/tmp/site${PYTHONPATH:+:$PYTHONPATH}"
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
missing=$("$PY" - <<'PY' 2>>"$LOG"
import importlib
print(" ".join(m for m in ("numpy", "torch", "mujoco", "warp", "mujoco_warp") if importlib.util.find_spec(m) is None))
PY
)
if [ -n "$missing" ]; then
  printf '{"error": "missing Python packages: %s (python: %s)"}\n' "$missing" "$PY" | tee "$OUT/bench_gpu.json"
  exit 2
fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >>"$LOG" 2>&1 || true
# shellcheck disable=SC2086  # the world counts are words
timeout 470 "$PY" -m train.device.gpu_bench --worlds ${BENCH_WORLDS:-1024 4096} --steps "${BENCH_STEPS:-100}" \
  --out "$OUT/bench_gpu.json" 2>>"$LOG"
status=$?
if [ $status -ne 0 ]; then
  printf '{"error": "gpu_bench exited with status %s (124: over the time limit); see bench_gpu.log"}\n' "$status" >"$OUT/bench_gpu.json"
  tail -n 40 "$LOG"
fi
exit $status
