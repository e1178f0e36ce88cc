#!/usr/bin/env bash
# The open GPU checks in one device call (after ../shared/device/stage.sh's two calls). Each step is
# limited in time and writes its log/table into $OUT at once (a call killed at its limit keeps what
# was done); GPU_CHECKS picks and orders the steps (default: all, in this order):
#   watchdog  the watchdog's cost at K = 1/10/100/1000 (issue 11: < 2 % at K = 100)
#   profile   the coupled step of the comparison scene: fused/fluid ratio and each kernel's time (issue 12)
#   campaign  the main job at the paper's parameters, whole-campaign wall time (issue 12: 15 min on
#             one H100; by default 2 worker processes share the GPU, GPU_WORKERS=N for N), resumable; small results
#             (csv/json/h5/png) packed into $OUT
#   campaign1 the same campaign in one process (--executor local), to compare with the shared GPU
#   bead      the bead capsule step (N = 642, two walls; issue 12: <= 100 us): python3 -m bead_model.bench
#   pytest    the watchdog tripping, the LBM hard cases, fused == reference, the launch knobs on cuda:0
#   fused     only tests/test_ibm_fused.py on cuda:0 (fused coupled step == reference step)
#   fp16      the fluid step with float16 storage beside float32 (256^3, 120x100x100; fp16.md)
#   align     the fluid step (float32, float16) on 120x100x100 beside rows of 104 nodes (a multiple of 8:
#             the pull's y-shifted loads start on a 32-B sector) and beside 240x100x100 (twice the
#             cells, the same rows: separates the lattice's size from its row alignment; performance.md)
#   sizes     the float32 fluid step on 60/120/240 x 100 x 100 with the alternating and the forward node
#             order: a straight line t = t0 + n_cells / rate through each order's times gives the cost
#             per launch that does not scale with the lattice (t0) and what the L2 reuse saves
#             (sizes_alternate.md, sizes_forward.md; docs/performance.md run 14)
#   pdl       the PDL tests on cuda:0, then the float32 fluid step on 60/120/240 x 100 x 100 and 256^3
#             with and without programmatic edges between the graph's steps, in both node orders
#             (pdl_alternate.md, pdl_forward.md), then the coupled step with and without such edges into
#             its fluid launch (pdl_coupled.md; logs in /tmp)
#   baseline  the coupled profile of an older snapshot (directory GPU_BASELINE) in the same call
#   sweep     the fluid (256^3, 120x100x100; float32, float64) and coupled steps with the alternating
#             node order (the default) and with the forward one, back to back in the same call
#   overlap   can K4 -> K1 -> K2 on a side stream run beside the fluid launch cut into k = 1-4 chunks
#             (python3 -m lbib.bench_overlap; issue 12, the coupled step's fixed cost)
#   fluidvar  the fluid step's launch variants on 120x100x100 (block sizes, grid-stride, max_blocks)
#   minblocks the fluid step (256^3, 120x100x100, float32) with launch bounds of 5/6 blocks of 256 and
#             10/12 of 128 per SM against the default, in one table (minblocks.md)
#   fluidab   the fluid step alone (256^3 and 120x100x100; float32, float64, float16) of the older snapshot
#             GPU_BASELINE and of this one, alternating (baseline, current, baseline, current) in the same
#             call (fluidab_base_N.md, fluidab_new_N.md; the second round float32 only)
#   chainpdl  the coupled step of the comparison scene (profile's rows) plus the fused steps with programmatic
#             edges into the fluid launch, into the particle's kernels (IBMSolver(chain_pdl=True)) and both
#             (chain_pdl.md)
#   pytestlbm the LBM tests on cuda:0 (lattice, collision, reference, fp16, launch knobs, PDL)
#   ncufluid  Nsight Compute on the float32 / float16 stream-collide kernel of 120x100x100, GPU_BASELINE's
#             and this snapshot's (instructions executed, issue slots, stalls, DRAM bytes; ncu_fluid.txt)
#   ncu       Nsight Compute on the coupled step's kernels, serial and overlapped (scripts/ncu_coupled.py;
#             durations, registers, stall reasons) and the graph-node floor of an empty kernel (ncu.txt)
#   study     the accuracy study's resolution series (scripts/gpu_study.sh)
#   peers     lbib, lbmpy 2.1.1 and XLB 0.3.1 side by side (scripts/peers/run_peers.sh; needs the wheels
#             of scripts/peers/stage_peers.sh installed first: bash .device/peers/recv_peers.sh)
#   usage (device call 2): bash .device/p2/recv.sh && export PYTHONPATH=/root/site:$PWD && bash scripts/gpu_checks.sh
set -u
export PYTHONPATH=/root/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
deadline=$((SECONDS + ${GPU_SECONDS:-540}))
source "$(dirname "$0")/timed_step.sh"
left() { echo $((deadline - SECONDS)); }
cap() { capped "$1"; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
for step in ${GPU_CHECKS:-watchdog profile campaign pytest study}; do
  [ "$(left)" -gt 15 ] || { echo "no time left for $step"; break; }
  t0=$SECONDS
  case $step in
    watchdog) timeout "$(cap 70)" python3 -m lbib.bench_watchdog --device cuda:0 --sizes 128 192 \
                --out "$OUT/watchdog_cuda.md" > "$OUT/watchdog.log" 2>&1; echo "rc=$?"
              tail -12 "$OUT/watchdog_cuda.md" 2>/dev/null ;;
    profile)  timeout "$(cap 160)" python3 -m lbib.bench --device cuda:0 --sizes --precisions float32 \
                --coupled --profile --out "$OUT/coupled_profile.md" > "$OUT/profile.log" 2>&1; echo "rc=$?"
              grep "|" "$OUT/coupled_profile.md" 2>/dev/null | tail -30 ;;
    campaign) c=${GPU_CAMPAIGN:-comparison_quick}
              timeout --signal=INT "$(cap ${GPU_CAMPAIGN_SECONDS:-330})" python3 -m validation campaign \
                "campaigns/$c.toml" --device cuda:0 --no-progress ${GPU_WORKERS:+--workers $GPU_WORKERS} \
                > "$OUT/campaign_$c.log" 2>&1; echo "rc=$?"
              grep -v "^Module \|^Warp " "$OUT/campaign_$c.log" | tail -25
              tar czf "$OUT/campaign_$c.tgz" $(find "out/$c" -maxdepth 4 \( -name "*.csv" -o -name "*.png" \
                -o -name "campaign.h5" -o -name "comparison.h5" -o -name "*.json" \) 2>/dev/null) ;;
    campaign1) # the same campaign in one process (is sharing the GPU between two worth it?)
              c=${GPU_CAMPAIGN:-comparison_quick}
              timeout --signal=INT "$(cap ${GPU_CAMPAIGN_SECONDS:-330})" python3 -m validation campaign \
                "campaigns/$c.toml" --device cuda:0 --executor local --no-progress --no-report \
                --out "out/${c}_w1" > "$OUT/campaign1_$c.log" 2>&1; echo "rc=$?"
              grep -v "^Module \|^Warp " "$OUT/campaign1_$c.log" | tail -5
              cp "out/${c}_w1/campaign.csv" "$OUT/campaign1_$c.csv" 2>/dev/null ;;
    fp16)     timeout "$(cap 90)" python3 -m lbib.bench --device cuda:0 --sizes 256 --shapes 120x100x100 \
                --precisions float16 float32 --no-coupled --out "$OUT/fp16.md" > "$OUT/fp16.log" 2>&1; echo "rc=$?"
              grep "|" "$OUT/fp16.md" 2>/dev/null | grep -v "^| device\|---" ;;
    align)    timeout "$(cap 120)" python3 -m lbib.bench --device cuda:0 --sizes --shapes 120x100x100 120x100x104 \
                240x100x100 --precisions float32 float16 --no-coupled --out "$OUT/align.md" > "$OUT/align.log" 2>&1
              echo "rc=$?"; grep "|" "$OUT/align.md" 2>/dev/null | grep -v "^| device\|---" ;;
    sizes)    for sw in alternate forward; do
                timeout "$(cap 60)" python3 -m lbib.bench --device cuda:0 --sizes --shapes 60x100x100 120x100x100 \
                  240x100x100 --precisions float32 --no-coupled --sweep $sw --out "$OUT/sizes_$sw.md" \
                  > "$OUT/sizes_$sw.log" 2>&1; echo "rc=$?"
                grep "|" "$OUT/sizes_$sw.md" 2>/dev/null | grep -v "^| device\|---"; done ;;
    pdl)      timeout "$(cap 90)" python3 -m pytest -q -p no:cacheprovider -k "cuda and (pdl or programmatic)" \
                tests/test_pdl.py tests/test_ibm_fused.py 2>&1 | tail -4 | tee "$OUT/pytest_pdl_cuda.txt"
              for sw in alternate forward; do
                timeout "$(cap 100)" python3 -m lbib.bench --device cuda:0 --sizes 256 --shapes 60x100x100 120x100x100 \
                  240x100x100 --precisions float32 --no-coupled --sweep $sw --pdl --out "$OUT/pdl_$sw.md" \
                  > "/tmp/pdl_$sw.log" 2>&1; echo "rc=$?"; tail -3 "/tmp/pdl_$sw.log"
                grep "|" "$OUT/pdl_$sw.md" 2>/dev/null | grep -v "^| device\|---"; done
              # the coupled step of the comparison scene with programmatic edges into its fluid launch
              timeout "$(cap 120)" python3 -m lbib.bench --device cuda:0 --sizes --shapes 120x100x100 \
                --precisions float32 --coupled --pdl --out "$OUT/pdl_coupled.md" > /tmp/pdl_coupled.log 2>&1
              echo "rc=$?"; tail -3 /tmp/pdl_coupled.log; grep "coupled\|fluid" "$OUT/pdl_coupled.md" 2>/dev/null | grep "|" ;;
    bead)     timeout "$(cap 60)" python3 -m bead_model.bench --device cuda:0 --out "$OUT/bead_cuda.md" \
                > "$OUT/bead.log" 2>&1; echo "rc=$?"; grep "|" "$OUT/bead_cuda.md" 2>/dev/null | tail -12 ;;
    pytest)   timeout "$(cap 150)" python3 -m pytest -q -p no:cacheprovider -k cuda tests/test_watchdog.py \
                tests/test_hard_cases.py tests/test_ibm_fused.py tests/test_fluid_launch.py tests/test_graph_priority.py tests/test_ibm_overlap.py tests/test_pdl.py 2>&1 | tail -8 \
                | tee "$OUT/pytest_cuda.txt" ;;
    chainpdl) timeout "$(cap 200)" python3 -m lbib.bench --device cuda:0 --sizes --shapes 120x100x100 \
                --precisions float32 --coupled --pdl --out "$OUT/chain_pdl.md" > /tmp/chain_pdl.log 2>&1
              echo "rc=$?"; tail -3 /tmp/chain_pdl.log; grep "| coupled\|| fluid" "$OUT/chain_pdl.md" 2>/dev/null ;;
    pytestlbm) timeout "$(cap 150)" python3 -m pytest -q -p no:cacheprovider -k cuda tests/test_lbm_lattice.py \
                tests/test_lbm_collision.py tests/test_lbm_reference.py tests/test_lbm_fp16.py tests/test_lbm_flows.py \
                tests/test_fluid_launch.py tests/test_pdl.py 2>&1 | tail -6 | tee "$OUT/pytest_lbm_cuda.txt" ;;
    fused)    timeout "$(cap 60)" python3 -m pytest -q -p no:cacheprovider -k cuda tests/test_ibm_fused.py tests/test_graph_priority.py tests/test_ibm_overlap.py \
                2>&1 | tail -6 | tee "$OUT/pytest_fused_cuda.txt" ;;
    baseline) # the coupled profile of an older commit's snapshot (GPU_BASELINE: its directory), same call
              [ -d "${GPU_BASELINE:-}" ] && (cd "$GPU_BASELINE" && PYTHONPATH=/root/site:$GPU_BASELINE timeout "$(cap 160)" python3 -m lbib.bench \
                --device cuda:0 --sizes --precisions float32 --coupled --profile \
                --out "$OUT/coupled_profile_baseline.md" > "$OUT/baseline.log" 2>&1; echo "rc=$?")
              grep "|" "$OUT/coupled_profile_baseline.md" 2>/dev/null | grep -v reference | tail -14 ;;
    sweep)    for sw in alternate forward; do timeout "$(cap 100)" python3 -m lbib.bench --device cuda:0 --sizes 256 \
                --shapes 120x100x100 --precisions float32 float64 --coupled --sweep $sw \
                --out "$OUT/sweep_$sw.md" > "$OUT/sweep_$sw.log" 2>&1; echo "rc=$?"; done
              grep -h "|" "$OUT"/sweep_alternate.md "$OUT"/sweep_forward.md 2>/dev/null | grep -v "^| device\|---" ;;
    overlap)  timeout "$(cap 120)" python3 -m lbib.bench_overlap --device cuda:0 --out "$OUT/overlap.md" \
                > "$OUT/overlap.log" 2>&1; echo "rc=$?"; grep "|\|serial" "$OUT/overlap.md" 2>/dev/null ;;
    fluidvar) # launch variants of the fluid step on the comparison lattice (persistent grid-stride included)
              timeout "$(cap 120)" python3 -m lbib.bench --device cuda:0 --sizes --shapes 120x100x100 \
                --precisions float32 --variants --no-coupled --out "$OUT/fluid_variants.md" > "$OUT/fluidvar.log" 2>&1
              echo "rc=$?"; for mb in 396 264; do timeout "$(cap 40)" python3 -m lbib.bench --device cuda:0 --sizes \
                --shapes 120x100x100 --precisions float32 --max-blocks $mb --no-coupled \
                --out "$OUT/fluid_maxblocks_$mb.md" >> "$OUT/fluidvar.log" 2>&1; done
              grep -h "|" "$OUT"/fluid_variants.md "$OUT"/fluid_maxblocks_*.md 2>/dev/null | grep -v "^| device\|---" ;;
    minblocks) # launch bounds (min blocks per SM: fewer registers, more threads in flight) against the default
              for lb in "256 0" "256 5" "256 6" "128 10" "128 12"; do set -- $lb
                extra=""; [ "$2" != 0 ] && extra="--min-blocks $2"
                timeout "$(cap 40)" python3 -m lbib.bench --device cuda:0 --sizes 256 --shapes 120x100x100 \
                  --precisions float32 --no-coupled --block-dim $1 $extra --out "$OUT/mb_$1_$2.md" >> "$OUT/minblocks.log" 2>&1
                echo "rc=$? block $1 min_blocks $2"; done
              grep -h "^| NVIDIA" "$OUT"/mb_*.md > "$OUT/minblocks.md" 2>/dev/null; rm -f "$OUT"/mb_*.md; cat "$OUT/minblocks.md" ;;
    fluidab)  # the fluid step of an older snapshot (GPU_BASELINE) against this one, alternating
              for r in 1 2; do pr="float32 float64 float16"; [ $r = 2 ] && pr=float32
                for v in base new; do
                d=$PWD; [ $v = base ] && d=${GPU_BASELINE:-}
                [ -d "$d" ] || { echo "no GPU_BASELINE"; continue; }
                (cd "$d" && PYTHONPATH=/root/site:$d timeout "$(cap 100)" python3 -m lbib.bench --device cuda:0 \
                  --sizes 256 --shapes 120x100x100 --precisions $pr --no-coupled \
                  --out "$OUT/fluidab_${v}_$r.md" > "/tmp/fluidab_${v}_$r.log" 2>&1; echo "rc=$? $v $r")
                grep "^| NVIDIA" "$OUT/fluidab_${v}_$r.md" 2>/dev/null | sed "s/^/$v $r /"; done; done ;;
    ncufluid) # Nsight Compute on the fluid kernel, baseline and current snapshot
              NCU=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
              for v in base new; do
                d=$PWD; [ $v = base ] && d=${GPU_BASELINE:-}
                [ -d "$d" ] || continue
                for pr in float32 float16; do
                  PYTHONPATH=/root/site:$d timeout "$(cap 60)" "$NCU" --clock-control none -k regex:stream_collide \
                    --launch-skip 4 --launch-count 2 --section SpeedOfLight --section Occupancy --section WarpStateStats \
                    --section LaunchStats --section SchedulerStats --section InstructionStats --metrics \
                    smsp__inst_executed.sum,dram__bytes_read.sum,dram__bytes_write.sum,lts__t_sector_hit_rate.pct,smsp__issue_active.avg.pct_of_peak_sustained_active \
                    python3 scripts/ncu_fluid.py --shape 120x100x100 --precision $pr >> "$OUT/ncu_fluid.txt" 2>&1
                  echo "rc=$? (ncu $v $pr)"; done; done
              grep -v "^Module \|^Warp " "$OUT/ncu_fluid.txt" | grep "ncu_fluid:\|stream_collide\|Duration\|inst_executed\|dram__bytes\|issue_active\|Registers Per\|Achieved Occupancy\|Memory Throughput\|Issue Slots Busy\|rc=\|rror" | head -60 ;;
    ncu)      # Nsight Compute on the particle kernels and K3 of the coupled step (durations, stalls)
              NCU=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
              timeout "$(cap 60)" python3 scripts/ncu_coupled.py > "$OUT/ncu.txt" 2>&1; echo "rc=$? (node floor)"
              for m in surface interior; do
                timeout "$(cap 120)" "$NCU" --clock-control none --graph-profiling node -k regex:"ibm_|stream_collide" \
                  --launch-skip 16 --launch-count 8 --section SpeedOfLight --section LaunchStats --section Occupancy \
                  --section WarpStateStats --section MemoryWorkloadAnalysis --section SchedulerStats \
                  python3 scripts/ncu_coupled.py --mode $m --steps 16 --no-floor >> "$OUT/ncu.txt" 2>&1
                echo "rc=$? (ncu $m)"; done
              timeout "$(cap 90)" "$NCU" --clock-control none --graph-profiling node -k regex:"_bulk|_region" \
                --launch-skip 4 --launch-count 4 --section SpeedOfLight --section LaunchStats --section Occupancy \
                --section WarpStateStats python3 scripts/ncu_coupled.py --overlap --steps 16 --no-floor \
                >> "$OUT/ncu.txt" 2>&1; echo "rc=$? (ncu overlapped)"
              grep -v "^Module \|^Warp " "$OUT/ncu.txt" | grep "ibm_\|stream_collide\|Duration\|Stall\|node\|rc=\|Error\|error" | head -60 ;;
    study)    GPU_STUDY_SECONDS=$(cap 300) bash scripts/gpu_study.sh ;;
    peers)    OUT="$OUT/peers" PEERS_SECONDS=$(cap 420) bash scripts/peers/run_peers.sh > /dev/null 2>&1; echo "rc=$?"
              cat "$OUT/peers/summary.md" 2>/dev/null | tail -20 ;;
    *)        echo "unknown step $step" ;;
  esac
  echo "== $step took $((SECONDS - t0)) s, $(left) s left" | tee -a "$OUT/steps.txt"
done
ls -la "$OUT"
# the device tool brings back at most 8 files: pack them into one when there are more (a call killed
# at its limit never gets here; then only 8 of its files come back)
n=$(find "$OUT" -type f | wc -l)
if [ "$n" -gt 8 ]; then
  # subfolders too (peers/ writes its own): everything under $OUT into one tarball
  (cd "$OUT" && find . -mindepth 1 -maxdepth 1 ! -name gpu_checks_out.tgz -printf '%f\n' > /tmp/gpu_pack.lst \
    && tar czf /tmp/gpu_checks_out.tgz -T /tmp/gpu_pack.lst && xargs rm -rf < /tmp/gpu_pack.lst \
    && mv /tmp/gpu_checks_out.tgz .)
  echo "packed $n files into gpu_checks_out.tgz"
fi
