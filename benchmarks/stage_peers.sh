#!/usr/bin/env bash
# Download the peers' wheels for a machine without a package index: lbmpy 2.1.1, pystencils 2.1 and
# XLB 0.3.1 (pure-Python wheels) and the small dependencies of lbmpy and pystencils, for CPython 3.12
# on x86-64 Linux (PEERS_PYTHON_VERSION for another CPython), into DIR (default out/peer_wheels).
#
#   bash benchmarks/stage_peers.sh [DIR]          # on a machine that reaches PyPI
#   PEERS_SYMPY=0 bash benchmarks/stage_peers.sh   # leave out sympy 1.14 (6 MB) where it is installed
#
# Then, on the offline machine (numpy >= 2, warp-lang and a cupy for its CUDA already installed):
#   python3 -m pip install --no-index --no-deps DIR/*.whl
#
# Not downloaded, on purpose: jax and pyvista (benchmarks/xlb_bench.py stubs them), numpy-stl,
# pydantic, ruff (XLB's metadata names them, its Warp path does not import them), cupy (built for
# one CUDA version: install the one that fits the machine), warp-lang and trimesh (the project's own
# dependencies).
set -euo pipefail
dest=${1:-out/peer_wheels}
py=${PYTHON:-python3}
mkdir -p "$dest"
plat=(--python-version "${PEERS_PYTHON_VERSION:-3.12}" --implementation cp --only-binary=:all:
      --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64
      --platform manylinux1_x86_64)
pkgs=(lbmpy==2.1.1 pystencils==2.1 xlb==0.3.1 appdirs==1.4.4 joblib==1.6.0 fasteners==0.20 packaging==26.4
      pyyaml==6.0.4 cloudpickle==3.1.3)
[ "${PEERS_SYMPY:-1}" = 1 ] && pkgs+=(sympy==1.14.0)
"$py" -m pip download -q --no-deps "${plat[@]}" -d "$dest" "${pkgs[@]}"
n=$(ls "$dest"/*.whl 2>/dev/null | wc -l)
echo "stage_peers: $n wheels ($(du -sh "$dest" | cut -f1)) in $dest"
[ "$n" -ge "${#pkgs[@]}" ] || { echo "stage_peers: expected ${#pkgs[@]} wheels" >&2; exit 1; }
