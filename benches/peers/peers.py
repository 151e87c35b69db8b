#!/usr/bin/env python3
"""The peers' side of `benches/peers/run.sh`: times OpenCV's corners, Open3D's / small_gicp's
voxel grid, point-to-point ICP and RANSAC plane, and PCL's (pcl::VoxelGrid,
pcl::IterativeClosestPoint, pcl::SACSegmentation, through the C++ program pcl_peers.cpp beside
this file) on the inputs that aerograsp's criterion benches use, in-process (no file I/O timed),
one thread, and prints one `peer STAGE/PEER MS` line per measurement (median of several runs after
a warm-up). A peer that is not installed is named on a `missing PEER` line and skipped.

PCL: the program runs from $PCL_PEERS when that is set (run.sh builds it once with build_pcl.sh
into its temp dir; set but empty: PCL is missing), else build_pcl.sh builds it into a temp dir
here (needs libpcl-dev, pkg-config and a C++ compiler; about 20 s). peers.py writes the two
clouds for it as raw float32 into a temp dir, passes its `peer` lines through, and checks what it
computed against Open3D and the true motion on stderr. Its plane/pcl draws exactly 1000
RANSAC samples, as aerograsp's fixed-count plane/cpu; plane_adaptive/pcl keeps PCL's adaptive
stop at probability 0.99 (137 samples on this cloud), as aerograsp's plane_adaptive/cpu.

Inputs: tests/data/corners/motorcycle_left.png (640x480) for corners; the parasaurolophus scan
tiled to 20,100 points (tests/data/clouds/peer_timings.py) for the cloud stages, voxel leaf 5 mm,
ICP 30 iterations at 50 mm from the benches' motion, plane threshold 5 mm with 1000 samples at
most.
"""
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "tests", "data", "clouds"))
sys.dont_write_bytecode = True


def median_ms(fn, runs, out=None):
    """Median of `runs` timed calls after one warm-up; the last result goes to `out` (a dict)."""
    fn()
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        r = fn()
        ts.append(time.perf_counter() - t)
    if out is not None:
        out["result"] = r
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
    ref = {}  # Open3D's results, for the PCL checks
    if o3d is not None:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
        ps = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
        out = {}
        report("voxelize/open3d", median_ms(lambda: pc.voxel_down_sample(5.0), 15, out))
        ref["voxels"] = len(out["result"].points)
        crit = o3d.pipelines.registration.ICPConvergenceCriteria(
            relative_fitness=0, relative_rmse=0, max_iteration=30)
        est = o3d.pipelines.registration.TransformationEstimationPointToPoint()
        report("icp/open3d", median_ms(lambda: o3d.pipelines.registration.registration_icp(
            ps, pc, 50.0, np.eye(4), est, crit), 3, out))
        ref["T"] = np.asarray(out["result"].transformation)
        report("plane/open3d", median_ms(lambda: pc.segment_plane(
            distance_threshold=5.0, ransac_n=3, num_iterations=1000), 9, out))
        ref["plane"] = (np.asarray(out["result"][0]), len(out["result"][1]))
    pcl(cloud, src, pt.timing_transform(), ref)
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


def pcl(cloud, src, motion, ref):
    """PCL's stages through pcl_peers (see the docstring); checks on stderr."""
    import numpy as np
    tmp = tempfile.mkdtemp(prefix="aerograsp_pcl_")
    try:
        exe = os.environ.get("PCL_PEERS")
        if exe is None:
            exe = os.path.join(tmp, "pcl_peers")
            b = subprocess.run(["bash", os.path.join(HERE, "build_pcl.sh"), exe],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            sys.stderr.write(b.stderr)
            if b.returncode != 0:
                exe = ""
        if not exe or not os.access(exe, os.X_OK):
            print("missing pcl (apt-get install libpcl-dev; see run.sh)", flush=True)
            return
        tgt, srcf = os.path.join(tmp, "target.f32"), os.path.join(tmp, "source.f32")
        np.ascontiguousarray(cloud, dtype="<f4").tofile(tgt)
        np.ascontiguousarray(src, dtype="<f4").tofile(srcf)
        r = subprocess.run([exe, tgt, srcf], capture_output=True, text=True,
                           env=dict(os.environ, OMP_NUM_THREADS="1"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for line in r.stdout.splitlines():
        if line.startswith("peer "):
            print(line, flush=True)
    checks = {}
    for line in r.stderr.splitlines():
        p = line.split()
        if len(p) > 2 and p[0] == "check":
            checks[p[1]] = p[2:]
        else:
            sys.stderr.write(line + "\n")
    if r.returncode != 0:
        print(f"missing pcl (pcl_peers exited {r.returncode}; see stderr)", flush=True)
        return
    try:
        pcl_checks(checks, motion, ref)
    except (KeyError, IndexError, ValueError) as e:
        sys.stderr.write(f"pcl check: cannot read pcl_peers' check lines ({e!r})\n")


def pcl_checks(checks, motion, ref):
    """What PCL computed against the true motion and Open3D's results, on stderr."""
    import numpy as np

    def err(T, want):  # rotation (degrees) and translation (mm) between two 4x4 transforms
        dR = T[:3, :3] @ want[:3, :3].T
        # atan2 of the skew part, not arccos of the trace: PCL's float32 rotation is orthonormal
        # to 1e-7 only, which arccos near 1 would read as 0.04 deg
        s = np.linalg.norm([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / 2
        a = np.degrees(np.arctan2(s, (np.trace(dR) - 1) / 2))
        return a, np.linalg.norm(T[:3, 3] - want[:3, 3])

    def say(ok, text):
        sys.stderr.write(f"pcl check {'ok' if ok else 'SUSPECT'}: {text}\n")

    sys.stderr.write(f"pcl check: PCL {checks['pcl'][1]}, {checks['pcl'][3]} target and "
                     f"{checks['pcl'][4]} source points\n")
    n = int(checks["voxelize"][1])
    o3 = ref.get("voxels")
    say(o3 is None or abs(n - o3) <= 0.05 * o3,
        f"voxelize {n} voxels (Open3D {o3 if o3 is not None else '-'}; the grids' origins differ)")
    it, state = int(checks["icp"][1]), int(checks["icp"][3])
    T = np.eye(4)
    T[:3, :] = np.array([float(v) for v in checks["icp_T"]]).reshape(3, 4)
    a, t = err(T, np.linalg.inv(motion))
    txt = f"icp {it} iterations (stopped by {'the cap' if state == 1 else f'state {state}'}), " \
          f"{a:.2g} deg / {t:.2g} mm from the inverse motion"
    ok = it == 30 and a < 0.01 and t < 0.01
    if "T" in ref:
        a2, t2 = err(T, ref["T"])
        txt += f", {a2:.2g} deg / {t2:.2g} mm from Open3D's"
        ok = ok and a2 < 0.01 and t2 < 0.01
    say(ok, txt)
    for stage in ("plane", "plane_adaptive"):
        c = checks[stage]
        inl, samples = int(c[1]), int(c[3])
        normal = np.array([float(v) for v in c[c.index("plane") + 1:]][:3])
        txt = f"{stage} {inl} inliers after {samples} samples"
        ok = True
        if "plane" in ref:
            m, o3n = ref["plane"]
            ang = np.degrees(np.arccos(min(1.0, abs(normal @ m[:3]) /
                                           (np.linalg.norm(normal) * np.linalg.norm(m[:3])))))
            txt += f" (Open3D {o3n} inliers, normals {ang:.2g} deg apart)"
            ok = inl >= 0.95 * o3n and ang < 2.0  # the same plane, found at least as well
        say(ok, txt)


if __name__ == "__main__":
    opencv()
    clouds()
