#!/usr/bin/env bash
# The speed benchmarks on CUDA, for when a GPU machine is lent. Runs in the repository root,
# budget under 8 minutes in all (each script has its own cap, so one slow script cannot eat
# the others' time). Results: benchmarks/results/*-cuda.json (and a copy under $OUT when
# that is set), the console log in benchmarks/results/gpu-log.txt.
#
#   bash benchmarks/gpu.sh            # PYTHON=... to pick the interpreter
#
# Only speed runs here: metric_speed (CPU-only devkit comparison) and grounding (training
# runs) are not part of the GPU check; nothing else in the project needs a GPU.
set -u
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
[ -x "$PY" ] || PY=python
LOG=benchmarks/results/gpu-log.txt
mkdir -p benchmarks/results
: > "$LOG"
"$PY" -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; \
print('GPU:', torch.cuda.get_device_name(), 'torch', torch.__version__)" 2>&1 | tee -a "$LOG" \
  || { echo 'gpu.sh: CUDA is not available' | tee -a "$LOG"; exit 1; }

status=0
run() {  # run <seconds> <script> [args...]
  local cap=$1; shift
  echo "=== $* (cap ${cap} s)" | tee -a "$LOG"
  local t0=$SECONDS
  timeout "$cap" "$PY" "$@" --device cuda 2>&1 | grep -v -e 'mmengine - INFO' -e UserWarning \
    | tee -a "$LOG"
  local rc=${PIPESTATUS[0]}
  echo "=== rc=$rc, $((SECONDS - t0)) s" | tee -a "$LOG"
  [ "$rc" -eq 0 ] || status=1
}

run 60 benchmarks/ggf_aggregation.py --reps 10
run 60 benchmarks/deformable_conv.py --reps 10
run 45 benchmarks/head_dcn.py --reps 10
run 100 benchmarks/model_speed.py --reps 20
run 75 benchmarks/multi_prompt.py --reps 10 --ks 1 4 8 16
run 120 benchmarks/train_memory.py --iters 200   # both variants, batch 4, paper grid

if [ -n "${OUT:-}" ]; then cp benchmarks/results/*cuda*.json "$LOG" "$OUT"/ 2>/dev/null; fi
echo "gpu.sh done in $SECONDS s (status $status)" | tee -a "$LOG"
exit $status
