#!/usr/bin/env bash
# lbib beside two peer LBM codes on one card, everything written to the output folder as it goes
# (benchmarks/README.md says what is compared and how to install the peers):
#   1. lbib bench: copy-bandwidth probe + fluid MLUPS, float32, 256^3 and 120x100x100 (TRT) -> lbib.md
#   2. lbmpy 2.1.1 / pystencils 2.1 (cupy): SRT + TRT, default block and 128x1x1, graph and loop -> lbmpy.md
#   3. XLB 0.3.1 Warp stepper: BGK, graph / loop / block 128 -> xlb.md
#   4. lbib bench again with --collision bgk (the peers' collision), if time is left -> lbib_bgk.md
#   5. summary.md: every MLUPS row against the copy bandwidth measured in step 1 (152 B/cell) and
#      against lbib's row of the same lattice
# Each step runs under `timeout` and each benchmark also stops itself (--seconds); the whole run
# stays inside PEERS_SECONDS (default 420 s). peers.log holds all the output.
#
#   bash benchmarks/run_peers.sh                                     # on cuda:0, into out/peers/
#   OUT=DIR bash benchmarks/run_peers.sh                             # into DIR
#   PEERS_DEVICE=cpu PEERS_SHAPES=32x32x32 bash benchmarks/run_peers.sh   # a smoke test on a CPU
set -uo pipefail
out=${OUT:-out/peers}
mkdir -p "$out"
py=${PYTHON:-python3}
dev=${PEERS_DEVICE:-cuda:0}
read -r -a shapes <<< "${PEERS_SHAPES:-256x256x256 120x100x100}"
export PYTHONUNBUFFERED=1 MPLBACKEND=Agg
here=$(cd "$(dirname "$0")" && pwd)
deadline=$((SECONDS + ${PEERS_SECONDS:-420}))
log="$out/peers.log"
: > "$log"
say() { echo "$@" | tee -a "$log"; }

say "=== run_peers.sh $(date -u +%FT%TZ) on $(hostname), device $dev, lattices ${shapes[*]}, git $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
if command -v nvidia-smi >/dev/null; then
  nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm,clocks.max.mem,temperature.gpu,power.draw \
    --format=csv 2>&1 | tee -a "$log"
fi
"$py" - <<'PY' 2>&1 | tee -a "$log"
import importlib, platform
mods = ("numpy", "sympy", "cupy", "warp", "lbmpy", "pystencils", "xlb", "trimesh", "matplotlib", "jax")
vers = []
for m in mods:
    try:
        if m == "xlb":  # importing xlb needs the stubs of benchmarks/xlb_bench.py: only its metadata here
            import importlib.metadata as md
            vers.append(f"xlb {md.version('xlb')}")
            continue
        mod = importlib.import_module(m)
        vers.append(f"{m} {getattr(mod, '__version__', '?')}")
    except Exception as exc:  # noqa: BLE001
        vers.append(f"{m} MISSING ({type(exc).__name__})")
print("python", platform.python_version(), "|", ", ".join(vers))
PY

source "$here/timed_step.sh"
step() { local name=$1 secs=$2; shift 2; timed_step "$name" "$secs" "$log" "$@"; }  # all steps share peers.log
# the benchmarks' own limits (--seconds) sit inside the step's, so that they write their FAILED rows themselves
lim() { local left=$((deadline - SECONDS - 15)); [ "$left" -lt 5 ] && left=5; [ "$left" -lt "$1" ] && echo "$left" || echo "$1"; }
# lbib's lattices: --sizes 256 --shapes 120x100x100 for the default pair (the same lattices as --shapes
# 256x256x256 120x100x100, which is what other PEERS_SHAPES become)
if [ "${shapes[*]}" = "256x256x256 120x100x100" ]; then lat=(--sizes 256 --shapes 120x100x100)
else lat=(--sizes --shapes "${shapes[@]}"); fi
step lbib 130 "$py" -m lbib.bench --device "$dev" "${lat[@]}" --precisions float32 --no-coupled --out "$out/lbib.md"
step lbmpy 150 "$py" "$here/lbmpy_bench.py" --device "$dev" --shapes "${shapes[@]}" --seconds "$(lim 140)" \
  --out "$out/lbmpy.md"
step xlb 130 "$py" "$here/xlb_bench.py" --device "$dev" --shapes "${shapes[@]}" --seconds "$(lim 120)" \
  --out "$out/xlb.md"
step lbib_bgk 90 "$py" -m lbib.bench --device "$dev" "${lat[@]}" --precisions float32 --no-coupled --collision bgk \
  --out "$out/lbib_bgk.md"

"$py" - "$out" <<'PY' 2>&1 | tee -a "$log"
"""summary.md: the MLUPS rows of lbib.md, lbib_bgk.md, lbmpy.md and xlb.md against the copy bandwidth of lbib.md."""
import os, re, sys

out = sys.argv[1]


def table(path):
    """Rows of the first markdown table of a file, as dicts of its header."""
    try:
        lines = open(path).read().splitlines()
    except OSError:
        return []
    rows, head = [], None
    for line in lines:
        if not line.startswith("|"):
            if head is not None and rows:
                break
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if head is None:
            head = cells
        elif not set("".join(cells)) <= set("-: "):
            rows.append(dict(zip(head, cells)))
    return rows


def num(text):
    try:
        return float(str(text).replace(",", "").split()[0])
    except (ValueError, IndexError):
        return None


copy_bw = None
try:
    m = re.search(r"Copy bandwidth[^:]*:\s*([\d.]+)\s*GB/s", open(os.path.join(out, "lbib.md")).read())
    copy_bw = float(m.group(1)) if m else None
except OSError:
    pass
entries, base = [], {}
for name in ("lbib.md", "lbib_bgk.md"):
    for r in table(os.path.join(out, name)):
        lat, mlups, coll = r.get("lattice", ""), num(r.get("MLUPS")), r.get("collision", "").upper()
        graph = "" if r.get("device", "").startswith("CPU") else ", CUDA graph of 16 steps"
        entries.append(("lbib", lat, coll, f"block {r.get('launch', '')}{graph}", mlups, ""))
        if mlups:
            base[(lat, coll)] = mlups
for name in ("lbmpy.md", "xlb.md"):
    for r in table(os.path.join(out, name)):
        entries.append((r.get("peer", name), r.get("lattice", ""), r.get("collision", ""), r.get("block / launch", ""),
                        num(r.get("MLUPS")), r.get("note", "") if num(r.get("MLUPS")) is None else ""))
lines = ["# lbib beside lbmpy and XLB (one card, one run)", ""]
lines.append(f"Copy bandwidth (lbib's probe, read + write): {copy_bw:.1f} GB/s; roofline at 152 B/cell: "
             f"{copy_bw * 1e3 / 152:.0f} MLUPS." if copy_bw else "Copy bandwidth: not measured (lbib step failed).")
lines += ["lbib: Poiseuille channel with walls and body force; lbmpy/XLB: periodic box, no force. All float32.", "",
          "| code | lattice | collision | launch | MLUPS | of copy roofline | / lbib TRT | / lbib BGK | note |",
          "|---|---|---|---|---:|---:|---:|---:|---|"]
for code, lat, coll, launch, mlups, note in entries:
    frac = f"{100 * mlups * 152 / (copy_bw * 1e3):.1f} %" if mlups and copy_bw else "-"
    rel = [f"{mlups / base[(lat, c)]:.3f}" if mlups and base.get((lat, c)) else "-" for c in ("TRT", "BGK")]
    lines.append(f"| {code} | {lat} | {coll} | {launch} | {f'{mlups:,.0f}' if mlups else '-'} | {frac} | "
                 f"{rel[0]} | {rel[1]} | {note} |")
lines += ["", "lbib and XLB time Warp kernels, lbmpy cupy kernels; 'graph' rows replay CUDA graphs, 'loop' rows "
          "launch from Python every step. The notes of lbmpy.md and xlb.md hold the shear-wave checks."]
text = "\n".join(lines) + "\n"
open(os.path.join(out, "summary.md"), "w").write(text)
print(text)
PY
say "=== run_peers.sh done in $SECONDS s; files in $out:"
ls -la "$out" | tee -a "$log"
