#!/usr/bin/env python3
"""Open3D's RANSAC plane on the clouds `cargo bench --bench cloud` uses (parasaurolophus tiled to
20,100 and 201,000 points, mm, demeaned), threshold 5 mm, 3-point samples, at most 1000 iterations
(Open3D 0.20 stops early at its own probability, 0.99999999). One thread (run with
OMP_NUM_THREADS=1). Prints the median of several runs per cloud and the inliers found.

  OMP_NUM_THREADS=1 .venv/bin/python benches/peers/plane_open3d.py
"""
import os
import statistics
import sys
import time

import numpy as np
import open3d as o3d

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tests", "data", "clouds"))
sys.dont_write_bytecode = True
import peer_timings as pt  # noqa: E402

for name, runs in (("20k", 15), ("200k", 7)):
    pts = pt.tiled(name)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        _, inliers = pc.segment_plane(distance_threshold=5.0, ransac_n=3, num_iterations=1000)
        times.append(time.perf_counter() - t)
    print("open3d plane %s: median %.2f ms (min %.2f) over %d runs, %d inliers"
          % (name, 1e3 * statistics.median(times), 1e3 * min(times), runs, len(inliers)))
