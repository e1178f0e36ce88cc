#!/usr/bin/env bash
# Stage the peer LBM codes for a device machine that has no package index: lbmpy 2.1.1 +
# pystencils 2.1 and XLB 0.3.1 (pure-Python wheels) and the few dependencies the device image may
# lack, for CPython 3.12 on x86-64 Linux, into .device/peers/ (git-ignored), with recv_peers.sh
# beside them, which installs them there into /root/site (where the project's staging put warp).
#
#   bash scripts/peers/stage_peers.sh              # here, on a machine that reaches PyPI
#   STAGE_SYMPY=0 bash scripts/peers/stage_peers.sh   # leave out sympy 1.14 (6 MB; the image has one)
#
# On the device machine (second staging call; carry .device/p2 and .device/peers):
#   bash .device/p2/recv.sh && bash .device/peers/recv_peers.sh && export PYTHONPATH=/root/site:$PWD \
#     && bash scripts/peers/run_peers.sh
#
# Not staged, on purpose: jax (far too big for a device call; xlb_bench.py stubs it), pyvista (stubbed),
# numpy-stl, pydantic, ruff (XLB's metadata names them, its Warp path does not import them), cupy
# (in the image), trimesh (in the project's own staging, .device/p1).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
dest=${1:-$root/.device/peers}
py=${PYTHON:-python3}
rm -rf "$dest"
mkdir -p "$dest"
plat=(--python-version 3.12 --implementation cp --only-binary=:all:
      --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64
      --platform manylinux1_x86_64)
pkgs=(lbmpy==2.1.1 pystencils==2.1 xlb==0.3.1 appdirs==1.4.4 joblib==1.6.0 fasteners==0.20 packaging==26.4
      pyyaml==6.0.4 cloudpickle==3.1.3)
[ "${STAGE_SYMPY:-1}" = 1 ] && pkgs+=(sympy==1.14.0)
"$py" -m pip download -q --no-deps "${plat[@]}" -d "$dest" "${pkgs[@]}" 2>&1 | grep -v "is ignored" || true
n=$(ls "$dest"/*.whl 2>/dev/null | wc -l)
if [ "$n" -ne "${#pkgs[@]}" ]; then
  echo "stage_peers: expected ${#pkgs[@]} wheels, got $n in $dest" >&2
  ls -la "$dest" >&2
  exit 1
fi

cat > "$dest/recv_peers.sh" <<'EOF'
#!/usr/bin/env bash
# Install the staged peer wheels (lbmpy, pystencils, xlb and what the image lacks of their
# dependencies) into $PEERS_SITE (default /root/site) without an index. Dependencies the image
# already has are left alone (sympy: unless it is not 1.14.x; pystencils 2.1 wants sympy~=1.14).
set -e
here=$(cd "$(dirname "$0")" && pwd)
site=${PEERS_SITE:-/root/site}
py=${PYTHON:-python3}
mkdir -p "$site"
wheels=("$here"/lbmpy-*.whl "$here"/pystencils-*.whl "$here"/xlb-*.whl)
have() { PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}" "$py" -c "$1" >/dev/null 2>&1; }
for pair in appdirs:appdirs cloudpickle:cloudpickle joblib:joblib fasteners:fasteners packaging:packaging yaml:pyyaml; do
  mod=${pair%%:*}; whl=${pair##*:}
  if have "import $mod"; then echo "recv_peers: $mod already there"; else wheels+=("$here"/$whl-*.whl); fi
done
if have "import sympy, sys; sys.exit(0 if sympy.__version__.startswith('1.14') else 1)"; then
  echo "recv_peers: sympy 1.14 already there"
elif ls "$here"/sympy-*.whl >/dev/null 2>&1; then
  wheels+=("$here"/sympy-*.whl)
else
  echo "recv_peers: WARNING sympy is not 1.14.x and no sympy wheel was staged"
fi
"$py" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$site" "${wheels[@]}"
# xlb's wheel also carries a top-level package "tests", which would shadow the project's tests/ on PYTHONPATH
if grep -q '^tests/' "$site"/xlb-*.dist-info/RECORD 2>/dev/null; then rm -rf "$site/tests"; fi
echo "recv_peers: installed $(for w in "${wheels[@]}"; do basename "$w"; done | tr '\n' ' ')"
PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}" "$py" - <<'PY' || echo "recv_peers: WARNING the check above failed"
import importlib.metadata as md
import numpy, sympy
print("recv_peers: python", __import__("platform").python_version(), "numpy", numpy.__version__, "sympy",
      sympy.__version__, "|", ", ".join(f"{n} {md.version(n)}" for n in ("lbmpy", "pystencils", "xlb")))
try:
    import lbmpy, pystencils  # noqa: F401  (xlb needs xlb_bench.py's stubs to import)
    print("recv_peers: import lbmpy, pystencils: ok")
except Exception as exc:  # noqa: BLE001
    print(f"recv_peers: WARNING import lbmpy, pystencils failed: {type(exc).__name__}: {exc}")
if int(numpy.__version__.split(".")[0]) < 2:
    print("recv_peers: WARNING numpy < 2: pystencils 2.1 and XLB 0.3.1 need numpy >= 2")
PY
echo "PEERS READY: export PYTHONPATH=$site:\$PWD"
EOF
chmod +x "$dest/recv_peers.sh"

ls -la "$dest"
size=$(du -sb "$dest" | cut -f1)
echo "stage_peers: $(du -sh "$dest" | cut -f1) in $dest ($size bytes, $n wheels)"
# what a device call carries: the work tree (tracked + untracked-not-ignored) + the carried paths <= 64 MiB
p2=$(du -sb "$root/.device/p2" 2>/dev/null | cut -f1 || echo 0)
tree=$(cd "$root" && { git ls-files -z; git ls-files -z --others --exclude-standard; } | xargs -0 du -cb 2>/dev/null \
       | awk '/total$/ {s += $1} END {print s + 0}')
total=$((size + ${p2:-0} + tree))
echo "stage_peers: a call carrying .device/p2 + .device/peers moves about $((total / 1048576)) MiB" \
     "(peers $((size / 1024)) KiB, p2 $((${p2:-0} / 1048576)) MiB, work tree $((tree / 1024)) KiB; limit 64 MiB)"
[ "$total" -lt $((64 * 1048576)) ] || echo "stage_peers: WARNING over 64 MiB: STAGE_SYMPY=0 saves 6 MB"
