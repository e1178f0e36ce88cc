#!/usr/bin/env bash
# All GPU checks and benchmarks, for the device tool (see ../shared/device/stage.sh for staging Warp).
#   bash scripts/gpu_all.sh A    # card info, every cuda:0-parametrised test, fluid checks + benchmark
#   bash scripts/gpu_all.sh B    # bead mobility checks + benchmark, IBM physics cases
#   bash scripts/gpu_all.sh ALL  # all of it in one call (< 10 min), the fluid roofline first
#   bash scripts/gpu_all.sh PERF # issue 12's performance run: scripts/gpu_perf.sh (lbib bench + IBM/fluid cuda checks)
# Logs and benchmark tables go to $OUT (or out/gpu when OUT is unset).
set -uo pipefail
part=${1:-A}
out=${OUT:-out/gpu}
mkdir -p "$out"
export PYTHONPATH=/root/site:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm,clocks.max.mem --format=csv | tee "$out/card_$part.txt"
run() {  # name, seconds, command...
  local name=$1 secs=$2; shift 2
  echo "=== $name (limit ${secs}s)"
  local t0=$SECONDS
  timeout "$secs" "$@" > "$out/$name.log" 2>&1
  local rc=$?
  echo "--- $name: rc=$rc in $((SECONDS - t0)) s"
  tail -n 40 "$out/$name.log"
}
if [ "$part" = PERF ]; then
  exec bash scripts/gpu_perf.sh all
fi
if [ "$part" = A ]; then
  run pytest_cuda 330 python3 -m pytest -q -k cuda -p no:cacheprovider \
      tests/test_lbm_lattice.py tests/test_lbm_collision.py tests/test_lbm_reference.py tests/test_lbm_flows.py \
      tests/test_lbm_params.py tests/test_particles_ring.py tests/test_particles_capsule.py \
      tests/test_particles_geometry.py tests/test_particles_model.py tests/test_mobility.py \
      tests/test_bead_flows.py tests/test_bead_integrators.py tests/test_bead_solver.py \
      tests/test_ibm_delta.py tests/test_ibm_spread_interp.py tests/test_ibm_inside.py tests/test_ibm_coupled.py \
      tests/test_ibm_fused.py
  run fluid 240 python3 scripts/gpu_fluid_check.py --no-pytest --bench-out "$out/fluid_bench.md"
elif [ "$part" = ALL ]; then
  run fluid 170 python3 scripts/gpu_fluid_check.py --no-pytest --bench-out "$out/fluid_bench.md"
  run pytest_cuda 150 python3 -m pytest -q -x -k cuda -p no:cacheprovider \
      tests/test_lbm_flows.py tests/test_lbm_reference.py tests/test_particles_capsule.py \
      tests/test_mobility.py tests/test_bead_solver.py tests/test_ibm_spread_interp.py tests/test_ibm_coupled.py \
      tests/test_ibm_fused.py
  run bead 60 python3 scripts/gpu_bead_check.py --no-pytest --quick
  run ibm 60 python3 scripts/gpu_ibm_check.py --no-pytest --no-wall --quick
  cp docs/bench/bead_*.md docs/bench/fluid_*.md "$out/" 2>/dev/null
else
  run bead 200 python3 scripts/gpu_bead_check.py --no-pytest
  run ibm 360 python3 scripts/gpu_ibm_check.py --no-pytest
  cp docs/bench/bead_*.md "$out/" 2>/dev/null
fi
ls -la "$out"
