#!/usr/bin/env bash
# Builds benches/peers/pcl_peers.cpp into OUT (a path outside the repo's tracked files: run.sh
# and peers.py pass a temp dir), for `benches/peers/run.sh` / peers.py:
#   benches/peers/build_pcl.sh OUT
# Only when a C++ compiler ($CXX, else c++ or g++) and PCL's pkg-config modules are present
# (Debian: apt-get install libpcl-dev, which names them pcl_registration etc.; upstream installs
# may name them pcl_registration-1.13 etc.: any version suffix is found). Exits 1, saying why on
# stderr, when either is missing or the build fails.
# Flags: -O2 -DNDEBUG plus what pkg-config gives, not -march=native: the stages' kernels that the
# PCL libraries precompile (VoxelGrid, the kd-tree, the sample consensus) keep the distribution's
# flags anyway, and Eigen types built for wider vectors than the libraries' would not match them.
set -euo pipefail
out=${1:?usage: build_pcl.sh OUT}
src="$(cd "$(dirname "$0")" && pwd)/pcl_peers.cpp"
cxx=${CXX:-}
if [ -z "$cxx" ]; then
  for c in c++ g++ clang++; do
    if command -v "$c" >/dev/null 2>&1; then cxx=$c; break; fi
  done
fi
if [ -z "$cxx" ] || ! command -v "$cxx" >/dev/null 2>&1; then
  echo "build_pcl.sh: no C++ compiler" >&2
  exit 1
fi
if ! command -v pkg-config >/dev/null 2>&1; then
  echo "build_pcl.sh: no pkg-config" >&2
  exit 1
fi
if pkg-config --exists pcl_registration; then
  sfx=
else
  sfx=$(pkg-config --list-all 2>/dev/null | awk '{print $1}' | sed -n 's/^pcl_registration//p' \
    | grep -E '^-[0-9]+(\.[0-9]+)*$' | sort -V | tail -n 1 || true)
  if [ -z "$sfx" ]; then
    echo "build_pcl.sh: no pkg-config module pcl_registration[-VERSION]" >&2
    exit 1
  fi
fi
mods="pcl_registration$sfx pcl_segmentation$sfx pcl_filters$sfx pcl_sample_consensus$sfx"
if ! pkg-config --exists $mods; then
  echo "build_pcl.sh: pkg-config lacks one of $mods" >&2
  exit 1
fi
# shellcheck disable=SC2046 # pkg-config's flags are meant to split
"$cxx" -std=c++17 -O2 -DNDEBUG -o "$out" "$src" $(pkg-config --cflags --libs $mods)
echo "build_pcl.sh: built $out with $cxx, PCL $(pkg-config --modversion "pcl_registration$sfx")" >&2
