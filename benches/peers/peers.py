#!/usr/bin/env python3
"""The peers' side of `benches/peers/run.sh`: times OpenCV's corners and Open3D's / small_gicp's
voxel grid, point-to-point ICP and RANSAC plane on the inputs that aerograsp's criterion benches
use, one thread, and prints one `peer STAGE MS` line per measurement (median of several runs).
A peer that is not installed is named on a `missing PEER` line and skipped.

Inputs: tests/data/corners/motorcycle_left.png (640x480) for corners; the parasaurolophus scan
tiled to 20,100 points (tests/data/clouds/peer_timings.py) for the cloud stages, voxel leaf 5 mm,
ICP 30 iterations at 50 mm from the benches' motion, plane threshold 5 mm with 1000 samples at
most.
"""
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tests", "data", "clouds"))
sys.dont_write_bytecode = True


def median_ms(fn, runs):
    fn()
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * statistics.median(ts)


def report(stage, ms):
    print(f"peer {stage} {ms:.4f}", flush=True)


def opencv():
    try:
        import cv2
    except ImportError:
        print("missing opencv (pip install opencv-python-headless)")
        return
    cv2.setNumThreads(1)
    img = cv2.imread(os.path.join(ROOT, "tests", "data", "corners", "motorcycle_left.png"),
                     cv2.IMREAD_GRAYSCALE)
    report("corners/opencv",
           median_ms(lambda: cv2.goodFeaturesToTrack(img, 2000, 0.01, 5, blockSize=5), 50))


def clouds():
    import numpy as np
    import peer_timings as pt
    import pcl_oracles as po
    cloud = pt.tiled("20k").astype(np.float64)
    src = np.asarray(po.apply(pt.timing_transform(), cloud), dtype=np.float64)
    try:
        import open3d as o3d
    except ImportError:
        print("missing open3d (pip install open3d)")
        o3d = None
    if o3d is not None:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
        ps = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
        report("voxelize/open3d", median_ms(lambda: pc.voxel_down_sample(5.0), 15))
        crit = o3d.pipelines.registration.ICPConvergenceCriteria(
            relative_fitness=0, relative_rmse=0, max_iteration=30)
        est = o3d.pipelines.registration.TransformationEstimationPointToPoint()
        report("icp/open3d", median_ms(lambda: o3d.pipelines.registration.registration_icp(
            ps, pc, 50.0, np.eye(4), est, crit), 3))
        report("plane/open3d", median_ms(lambda: pc.segment_plane(
            distance_threshold=5.0, ransac_n=3, num_iterations=1000), 9))
    try:
        import small_gicp
    except ImportError:
        print("missing small_gicp (pip install small_gicp)")
        return
    report("voxelize/small_gicp",
           median_ms(lambda: small_gicp.voxelgrid_sampling(cloud, 5.0, num_threads=1), 15))
    report("icp/small_gicp", median_ms(lambda: small_gicp.align(
        cloud, src, registration_type="ICP", max_correspondence_distance=50.0, num_threads=1,
        max_iterations=30), 3))


if __name__ == "__main__":
    opencv()
    clouds()
