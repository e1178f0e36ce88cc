#!/usr/bin/env bash
# The GPU checks still open after 2026-12-13, in one device call (after ../shared/device/stage.sh's
# two calls), each limited in time so that the whole stays under ~540 s; logs and tables come back
# in $OUT:
#   1. the watchdog's cost with the 65,536-thread launch (issue 11: < 2 % at K = 100);
#   2. the watchdog tripping and the LBM hard cases on cuda:0 (pytest -k cuda);
#   3. the accuracy study's resolution series (issue 10), resumable (scripts/gpu_study.sh).
#   usage (device call 2): bash .device/p2/recv.sh && export PYTHONPATH=/root/site:$PWD && bash scripts/gpu_checks.sh
set -u
export PYTHONPATH=/root/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
timeout 60 python3 -m lbib.bench_watchdog --device cuda:0 --sizes 128 192 --out "$OUT/watchdog_cuda.md" \
  > "$OUT/watchdog.log" 2>&1; echo "watchdog bench rc=$?"; tail -8 "$OUT/watchdog_cuda.md" 2>/dev/null
timeout 120 python3 -m pytest -q -p no:cacheprovider -k cuda tests/test_watchdog.py tests/test_hard_cases.py \
  2>&1 | tail -6 | tee "$OUT/pytest_cuda.txt"
GPU_STUDY_SECONDS=${GPU_STUDY_SECONDS:-300} bash scripts/gpu_study.sh
