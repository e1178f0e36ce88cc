#!/usr/bin/env bash
# Performance run of issue 12 in one device call (after ../shared/device/stage.sh's two calls):
#   1. lbib bench: copy-bandwidth probe, fluid MLUPS (256^3 and 120x100x100, float32/float64,
#      launch variants), the coupled IBM step of the comparison scene (fused and reference, surface
#      and interior force) against the fluid step, and the time of each kernel of a coupled step;
#   2. the cuda:0 cases of the fused-vs-reference and coupled IBM tests and of the fluid tests;
#   3. the fluid physics checks on cuda:0 (Poiseuille, Couette, mass, cuda vs cpu bit for bit).
# Everything is logged to $OUT (or out/gpu); the whole run stays inside ~430 s (PERF_SECONDS).
#   bash scripts/gpu_perf.sh            # all of it
#   bash scripts/gpu_perf.sh bench      # only 1
set -uo pipefail
part=${1:-all}
out=${OUT:-out/gpu}
mkdir -p "$out"
export PYTHONPATH=/root/site:$PWD PYTHONUNBUFFERED=1
deadline=$((SECONDS + ${PERF_SECONDS:-430}))
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm,clocks.max.mem,clocks.sm,clocks.mem,temperature.gpu,power.draw --format=csv \
  | tee "$out/card.txt"
source "$(dirname "$0")/timed_step.sh"
run() {  # name, seconds, command... : one capped step, its log in $out/<name>.log, a filtered tail shown
  local name=$1 secs=$2; shift 2
  timed_step "$name" "$secs" "$out/$name.log" "$@"
  grep -v "^Module \|^Warp \|^   \|took .* ms\|^=== \|^--- " "$out/$name.log" | tail -n 60
}
run bench 240 python3 -m lbib.bench --device cuda:0 --variants --coupled --profile --out "$out/bench.md"
if [ "$part" = all ]; then
  run pytest_cuda 130 python3 -m pytest -q -x -k cuda -p no:cacheprovider tests/test_ibm_fused.py \
      tests/test_ibm_coupled.py tests/test_lbm_reference.py tests/test_lbm_flows.py tests/test_lbm_params.py
  run fluid_checks 60 python3 scripts/gpu_fluid_check.py --no-pytest --no-bench
fi
cp "$out/bench.md" docs/bench/ 2>/dev/null
ls -la "$out"
