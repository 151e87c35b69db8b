#!/usr/bin/env bash
# Regenerates bunny24_pcl_compressed.pcd, a `DATA binary_compressed` file as PCL writes it:
# the first 24 points of bunny.ply as a 6x4 organised cloud, points 5 and 11 set to NaN, a
# constant rgb, converted by PCL 1.13's pcl_convert_pcd_ascii_binary (Debian's pcl-tools).
# Run from the repository root: bash tests/data/clouds/make_pcl_compressed.sh
set -euo pipefail
dir=tests/data/clouds
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
{
  printf '# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\n'
  printf 'SIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 6\nHEIGHT 4\n'
  printf 'VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 24\nDATA ascii\n'
  # The vertex lines of bunny.ply: after end_header, x y z first.
  awk 'f && n < 24 { if (n == 5 || n == 11) print "nan nan nan 4286611584"; else print $1, $2, $3, 4286611584; n++ } /^end_header/ { f = 1 }' "$dir/bunny.ply"
} > "$tmp/ascii.pcd"
pcl_convert_pcd_ascii_binary "$tmp/ascii.pcd" "$tmp/out.pcd" 2 > /dev/null
cp "$tmp/out.pcd" "$dir/bunny24_pcl_compressed.pcd"
