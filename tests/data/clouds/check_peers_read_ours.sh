#!/usr/bin/env bash
# Checks by hand that PCL reads the clouds aerograsp writes (measured, not part of CI: it needs
# Debian's pcl-tools). Writes the bunny through `aerograsp outliers` (binary PLY and binary PCD),
# converts both with PCL and compares the point counts.
# Run from the repository root: bash tests/data/clouds/check_peers_read_ours.sh
set -euo pipefail
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
bin=${AEROGRASP:-target/release/aerograsp}
"$bin" outliers tests/data/clouds/bunny.ply "$tmp/ours.pcd" --mean-k 1 --std-dev 1e9 > /dev/null
"$bin" outliers tests/data/clouds/bunny.ply "$tmp/ours.ply" --mean-k 1 --std-dev 1e9 > /dev/null
pcl_convert_pcd_ascii_binary "$tmp/ours.pcd" "$tmp/pcl_ascii.pcd" 0 > /dev/null 2>&1
pcl_ply2pcd "$tmp/ours.ply" "$tmp/from_ply.pcd" > /dev/null 2>&1
for f in pcl_ascii.pcd from_ply.pcd; do
  n=$(awk '/^POINTS/ {print $2}' "$tmp/$f")
  echo "PCL read $n points of ours ($f)"
  [ "$n" = 1889 ] || { echo "expected 1889"; exit 1; }
done
