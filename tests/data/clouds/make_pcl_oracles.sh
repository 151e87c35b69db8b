#!/usr/bin/env bash
# Regenerates every oracle in tests/data/clouds/ (see README.md). Run from the repo root:
#   bash tests/data/clouds/make_pcl_oracles.sh
# Needs: Debian pcl-tools 1.13 (apt-get install -y pcl-tools libusb-1.0-0) and a python with numpy + open3d
# (default .venv/bin/python). Scratch outputs of the PCL tools go to $SCRATCH (default /tmp/aerograsp_clouds).
set -euo pipefail
D=tests/data/clouds
PY=${PY:-.venv/bin/python}
SCRATCH=${SCRATCH:-/tmp/aerograsp_clouds}
ROOT=$PWD
rm -rf "$SCRATCH"; mkdir -p "$SCRATCH"

# inputs: bunny.pcd, parasaurolophus.pcd, scene.ply, scene.pcd, icp_*_source.pcd
"$PY" $D/pcl_oracles.py inputs "$SCRATCH"

# 1. voxel grid
for L in 0.005 0.01 0.02; do pcl_voxel_grid $D/bunny.pcd "$SCRATCH/voxel_bunny_$L.pcd" -leaf $L,$L,$L >/dev/null 2>&1; done
for L in 5 10 20; do pcl_voxel_grid $D/parasaurolophus.pcd "$SCRATCH/voxel_parasaurolophus_$L.pcd" -leaf $L,$L,$L >/dev/null 2>&1; done

# 2. statistical outlier removal
for C in bunny parasaurolophus; do
  pcl_outlier_removal $D/$C.pcd "$SCRATCH/sor_${C}_k20_s2.0.pcd" -method statistical -mean_k 20 -std_dev_mul 2.0 >/dev/null 2>&1
  pcl_outlier_removal $D/$C.pcd "$SCRATCH/sor_${C}_k10_s1.0.pcd" -method statistical -mean_k 10 -std_dev_mul 1.0 >/dev/null 2>&1
done

# 3. plane, then clusters of what is left
pcl_sac_segmentation_plane $D/scene.pcd "$SCRATCH/scene_plane.pcd" -thresh 0.01 -max_it 1000 > "$SCRATCH/scene_plane.log" 2>&1
sed -n 's/.*Model coefficients: \[\(.*\)\].*/\1/p' "$SCRATCH/scene_plane.log" > "$SCRATCH/scene_plane.coeffs"
"$PY" $D/pcl_oracles.py nonplane "$SCRATCH"
for T in 0.035 0.02; do
  mkdir -p "$SCRATCH/clusters_tol$T"
  pcl_cluster_extraction "$SCRATCH/scene_nonplane.pcd" "$SCRATCH/clusters_tol$T/cluster.pcd" \
      -tolerance $T -min 15 -max 5000 > "$SCRATCH/clusters_tol$T.log" 2>&1
done

# 4. ICP (pcl_icp writes its outputs into the working directory, so run it in a scratch folder)
mkdir -p "$SCRATCH/icp_bunny" "$SCRATCH/icp_parasaurolophus"
(cd "$SCRATCH/icp_bunny" && pcl_icp -d 0.05 -r 0.05 -i 50 "$ROOT/$D/bunny.pcd" "$ROOT/$D/icp_bunny_source.pcd" > log.txt 2>&1)
(cd "$SCRATCH/icp_parasaurolophus" && pcl_icp -d 50 -r 50 -i 50 "$ROOT/$D/parasaurolophus.pcd" \
    "$ROOT/$D/icp_parasaurolophus_source.pcd" > log.txt 2>&1)

"$PY" $D/pcl_oracles.py collect "$SCRATCH"
echo "oracles written to $D"
