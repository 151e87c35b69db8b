#!/usr/bin/env bash
# aerograsp's CPU stages against the installed peers (OpenCV, Open3D, small_gicp, PCL) on the same
# inputs, one thread, interleaved in one run (peers, ours, peers again: the peers' figure is the
# better of their two medians), and the ratio of ours to the best peer per stage (below 1: ours
# is faster). Peers come from the oracle venv:
#   python3 -m venv .venv && .venv/bin/pip install numpy opencv-python-headless open3d small_gicp
# (Open3D needs libusb-1.0-0 on Debian). PCL is timed in-process too (voxelize, icp, plane; no
# file I/O) by benches/peers/pcl_peers.cpp, which build_pcl.sh compiles here once into the temp
# dir (-O2 -DNDEBUG plus pkg-config's flags) when a C++ compiler and PCL's pkg-config modules are
# present: apt-get install libpcl-dev pkg-config g++ (Debian 12: PCL 1.13). Without them peers.py
# prints `missing pcl` and goes on. The plane row is 1000 RANSAC samples for us and PCL (Open3D
# 0.20 stops by itself at probability 0.99999999); plane_adaptive is PCL's adaptive stop at
# probability 0.99 (137 samples on this cloud) against ours at the same probability.
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PYTHON:-.venv/bin/python}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
if bash benches/peers/build_pcl.sh "$tmp/pcl_peers"; then
  export PCL_PEERS="$tmp/pcl_peers"
else
  export PCL_PEERS=  # peers.py: PCL missing, no second try
fi
"$PY" benches/peers/peers.py | tee "$tmp/peers1.txt"
cargo bench --bench stereo -- 'shi_tomasi/cpu' 2>&1 | grep -E '^[a-z_]+/|time:' | tee "$tmp/ours.txt"
cargo bench --bench cloud -- 'voxelize/cpu/20k|icp/cpu/20k|cpu_stages/plane/cpu/20k|cpu_stages/plane_adaptive/cpu/20k' 2>&1 \
  | grep -E '^[a-z_]+/|time:' | tee -a "$tmp/ours.txt"
"$PY" benches/peers/peers.py | tee "$tmp/peers2.txt"
"$PY" - "$tmp" <<'PY'
import re, sys
tmp = sys.argv[1]
unit = {"ns": 1e-6, "µs": 1e-3, "us": 1e-3, "ms": 1.0, "s": 1e3}
ours, name = {}, None
stage_of = {"shi_tomasi/cpu/640x480": "corners", "voxelize/cpu/20k/leaf5mm": "voxelize",
            "icp/cpu/20k/30it": "icp", "cpu_stages/plane/cpu/20k": "plane",
            "cpu_stages/plane_adaptive/cpu/20k": "plane_adaptive"}
for line in open(f"{tmp}/ours.txt"):
    m = re.match(r"^([a-z_]+/\S+)", line)
    if m:
        name = m.group(1)
    t = re.search(r"time:\s+\[\S+ \S+ (\S+) (\S+)", line)
    if t and name in stage_of:
        ours[stage_of[name]] = float(t.group(1)) * unit[t.group(2)]
peers = {}
for f in ("peers1.txt", "peers2.txt"):
    for line in open(f"{tmp}/{f}"):
        p = line.split()
        if len(p) == 3 and p[0] == "peer":
            stage, peer = p[1].split("/")
            key = (stage, peer)
            peers[key] = min(peers.get(key, float("inf")), float(p[2]))
print(f"{'stage':<14} {'aerograsp':>11} {'best peer':>24} {'ratio':>7}")
for stage in ("corners", "voxelize", "icp", "plane", "plane_adaptive"):
    cands = [(ms, peer) for (s, peer), ms in peers.items() if s == stage]
    if stage not in ours or not cands:
        print(f"{stage:<14} {'-':>11} {'(no peer or no figure)':>24}")
        continue
    ms, peer = min(cands)
    print(f"{stage:<14} {ours[stage]:>8.2f} ms {peer + f' {ms:.2f} ms':>24} {ours[stage] / ms:>6.2f}x")
PY
