#!/usr/bin/env bash
# Times Open3D's and small_gicp's voxel grid and point-to-point ICP and aerograsp's CPU kernels on
# the same 20k-point cloud in one run, so that the numbers can be compared as ratios. Needs the
# oracle venv (python3 -m venv .venv && .venv/bin/pip install numpy open3d small_gicp).
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
.venv/bin/python - <<'PY'
import statistics, sys, time
sys.path.insert(0, "tests/data/clouds")
import numpy as np
import peer_timings as pt
import open3d as o3d
import small_gicp
cloud = pt.tiled("20k").astype(np.float64)
import pcl_oracles as po
src = np.asarray(po.apply(pt.timing_transform(), cloud), dtype=np.float64)
def med(fn, n=7):
    fn()
    ts = []
    for _ in range(n):
        t = time.perf_counter(); fn(); ts.append(time.perf_counter() - t)
    return 1e3 * statistics.median(ts)
pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
ps = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
print(f"open3d voxel_down_sample 20k: {med(lambda: pc.voxel_down_sample(5.0)):.2f} ms")
print(f"small_gicp voxelgrid_sampling 20k: {med(lambda: small_gicp.voxelgrid_sampling(cloud, 5.0, num_threads=1)):.2f} ms")
crit = o3d.pipelines.registration.ICPConvergenceCriteria(relative_fitness=0, relative_rmse=0, max_iteration=30)
est = o3d.pipelines.registration.TransformationEstimationPointToPoint()
print(f"open3d ICP p2p 20k, 30 it: {med(lambda: o3d.pipelines.registration.registration_icp(ps, pc, 50.0, np.eye(4), est, crit), 3):.1f} ms")
print(f"small_gicp ICP p2p 20k (incl. tree): {med(lambda: small_gicp.align(cloud, src, registration_type='ICP', max_correspondence_distance=50.0, num_threads=1, max_iterations=30), 3):.1f} ms")
PY
cargo bench --bench cloud -- 'voxelize/cpu/20k|icp/cpu/20k' 2>&1 | grep -E '^(voxelize|icp)/|time:'
