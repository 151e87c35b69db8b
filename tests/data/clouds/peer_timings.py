#!/usr/bin/env python3
"""Peer timings for voxel-grid down-sampling and point-to-point ICP (run from the repo root):

  .venv/bin/python tests/data/clouds/peer_timings.py            # writes tests/data/clouds/peer_timings.txt

Big clouds are generated deterministically from parasaurolophus_6700.ply (units mm) into $SCRATCH_TIMING
(default /tmp/aerograsp_timing; never into the repo):
  tiled_20k  : 3 copies side by side, copy i shifted by (250 i, 0, 0) mm           -> 20,100 points
  tiled_200k : 30 copies on a 6 x 5 grid, copy (i, j) shifted by (250 i, 280 j, 0) mm -> 201,000 points
  (the parasaurolophus spans 230 x 262 x 103 mm, so copies do not touch), then the whole cloud is
  demeaned (float64 mean subtracted) and stored as float32.
ICP source = T applied to the tiled cloud, T = rotation 2 deg about (1,2,3)/|.| (about the demeaned
centroid) + translation (20, -10, 15) mm; target = the tiled cloud; max correspondence 50 mm;
at most 30 iterations (Open3D: relative_fitness = relative_rmse = 0, so always 30; small_gicp:
rotation/translation epsilon = 0, it still stops once an update is exactly zero: see "iterations"),
identity initial guess. Voxel leaf 5 mm.
Threads: "1" = OMP_NUM_THREADS=1 / num_threads=1; "2" = default (2 cores, OMP_NUM_THREADS unset,
small_gicp num_threads=2). PCL tools are single-threaded CLI programs and include file I/O.
"""
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.dont_write_bytecode = True  # keep __pycache__ out of tests/data/clouds
import pcl_oracles as po  # noqa: E402

SCRATCH = os.environ.get("SCRATCH_TIMING", "/tmp/aerograsp_timing")
LEAF = 5.0
MAXD = 50.0
ITERS = 30
RUNS = {"20k": 9, "200k": 5}
ICP_RUNS = {"20k": 5, "200k": 3}


def tiled(n):
    p = po.read_ply_xyz(os.path.join(HERE, "parasaurolophus_6700.ply")).astype(float)
    grid = [(0, 0), (1, 0), (2, 0)] if n == "20k" else [(i, j) for j in range(5) for i in range(6)]
    c = np.vstack([p + [250.0 * i, 280.0 * j, 0.0] for (i, j) in grid])
    return (c - c.mean(0)).astype(np.float32)


def timing_transform():
    T = np.eye(4)
    T[:3, :3] = po.rot_axis_angle((1.0, 2.0, 3.0), 2.0)
    T[:3, 3] = (20.0, -10.0, 15.0)
    return T


def gen():
    os.makedirs(SCRATCH, exist_ok=True)
    for n in RUNS:
        c = tiled(n)
        np.save(os.path.join(SCRATCH, "tiled_%s.npy" % n), c)
        np.save(os.path.join(SCRATCH, "tiled_%s_src.npy" % n), po.apply(timing_transform(), c))
        po.write_pcd_binary(os.path.join(SCRATCH, "tiled_%s.pcd" % n), c)
        po.write_pcd_binary(os.path.join(SCRATCH, "tiled_%s_src.pcd" % n), po.apply(timing_transform(), c))


def med(fn, runs):
    ts, out = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts) * 1e3, min(ts) * 1e3, out


def rot_err(A):
    Ti = np.linalg.inv(timing_transform())
    dR = A[:3, :3] @ Ti[:3, :3].T
    return float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))), float(np.linalg.norm(A[:3, 3] - Ti[:3, 3]))


def bench(threads):
    """In-process Open3D and small_gicp timings; one JSON object per line on stdout."""
    import open3d as o3d
    import small_gicp
    nt = int(threads)
    reg = o3d.pipelines.registration
    for n, runs in RUNS.items():
        tgt = np.load(os.path.join(SCRATCH, "tiled_%s.npy" % n)).astype(float)
        src = np.load(os.path.join(SCRATCH, "tiled_%s_src.npy" % n)).astype(float)
        pt, ps = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
        pt.points = o3d.utility.Vector3dVector(tgt)
        ps.points = o3d.utility.Vector3dVector(src)
        m, lo, out = med(lambda: pt.voxel_down_sample(LEAF), runs)
        print(json.dumps(dict(lib="open3d", op="voxel_down_sample", n=n, threads=threads, ms=m, min_ms=lo,
                              out_points=len(out.points))))
        crit = reg.ICPConvergenceCriteria(relative_fitness=0.0, relative_rmse=0.0, max_iteration=ITERS)
        est = reg.TransformationEstimationPointToPoint()
        m, lo, r = med(lambda: reg.registration_icp(ps, pt, MAXD, np.eye(4), est, crit), ICP_RUNS[n])
        a, t = rot_err(r.transformation)
        print(json.dumps(dict(lib="open3d", op="registration_icp p2p", n=n, threads=threads, ms=m, min_ms=lo,
                              fitness=r.fitness, rmse=r.inlier_rmse, rot_err_deg=a, trans_err_mm=t,
                              iterations=ITERS)))
        m, lo, out = med(lambda: small_gicp.voxelgrid_sampling(tgt, LEAF, num_threads=nt), runs)
        print(json.dumps(dict(lib="small_gicp", op="voxelgrid_sampling", n=n, threads=threads, ms=m, min_ms=lo,
                              out_points=out.size())))
        pcs_t, pcs_s = small_gicp.PointCloud(tgt), small_gicp.PointCloud(src)

        def sg():
            tree = small_gicp.KdTree(pcs_t, num_threads=nt)
            return small_gicp.align(pcs_t, pcs_s, tree, registration_type="ICP", max_correspondence_distance=MAXD,
                                    num_threads=nt, max_iterations=ITERS, rotation_epsilon=0.0,
                                    translation_epsilon=0.0)
        m, lo, r = med(sg, ICP_RUNS[n])
        Ttr = np.asarray(r.T_target_source)
        a, t = rot_err(Ttr)
        print(json.dumps(dict(lib="small_gicp", op="align ICP p2p (+KdTree build)", n=n, threads=threads, ms=m,
                              min_ms=lo, iterations=int(r.iterations), inliers=int(r.num_inliers),
                              rot_err_deg=a, trans_err_mm=t)))
        tree = small_gicp.KdTree(pcs_t, num_threads=nt)
        m, lo, _ = med(lambda: small_gicp.align(pcs_t, pcs_s, tree, registration_type="ICP",
                                               max_correspondence_distance=MAXD, num_threads=nt,
                                               max_iterations=ITERS, rotation_epsilon=0.0,
                                               translation_epsilon=0.0), ICP_RUNS[n])
        print(json.dumps(dict(lib="small_gicp", op="align ICP p2p (tree prebuilt)", n=n, threads=threads, ms=m,
                              min_ms=lo)))
        m, lo, _ = med(lambda: small_gicp.KdTree(pcs_t, num_threads=nt), runs)
        print(json.dumps(dict(lib="small_gicp", op="KdTree build", n=n, threads=threads, ms=m, min_ms=lo)))


def pcl_cli():
    import re
    rows = []
    for n, runs in RUNS.items():
        pcd = os.path.join(SCRATCH, "tiled_%s.pcd" % n)
        wall, parts = [], []
        for _ in range(runs):
            t0 = time.perf_counter()
            out = subprocess.run(["pcl_voxel_grid", pcd, os.path.join(SCRATCH, "vg_out.pcd"), "-leaf",
                                  "%g,%g,%g" % (LEAF, LEAF, LEAF)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 text=True, check=True).stdout
            wall.append((time.perf_counter() - t0) * 1e3)
            # the tool's own TicToc: "[done, X ms : N points]" for Loading, Computing, Saving
            parts.append([(float(x), int(k)) for x, k in re.findall(r"\[done, ([0-9.e+-]+) ms : (\d+) points\]", out)])
        load, comp, save = ([p[i][0] for p in parts] for i in range(3))
        rows.append(dict(lib="pcl", op="pcl_voxel_grid (CLI wall, incl. process start + I/O)", n=n, threads="1",
                         ms=statistics.median(wall), min_ms=min(wall), out_points=parts[0][1][1],
                         tool_load_ms=statistics.median(load), tool_save_ms=statistics.median(save)))
        rows.append(dict(lib="pcl", op="pcl_voxel_grid filter only (tool-reported Computing time)", n=n,
                         threads="1", ms=statistics.median(comp), min_ms=min(comp), out_points=parts[0][1][1]))
        wd = os.path.join(SCRATCH, "pcl_icp_%s" % n)
        os.makedirs(wd, exist_ok=True)

        def g():
            return subprocess.run(["pcl_icp", "-d", str(MAXD), "-r", str(MAXD), "-i", str(ITERS), pcd,
                                   os.path.join(SCRATCH, "tiled_%s_src.pcd" % n)], cwd=wd, capture_output=True,
                                  text=True).stdout
        m, lo, out = med(g, ICP_RUNS[n])
        L = out.split("\n")
        k = next(i for i, l in enumerate(L) if l.strip() == "saving result to tiled_%s_src.pcd" % n)
        M = np.array([[float(v) for v in L[k - 4 + r].split()] for r in range(4)])
        a, t = rot_err(M)
        rows.append(dict(lib="pcl", op="pcl_icp (CLI, incl. I/O, PCL default convergence, max 30 it)", n=n,
                         threads="1", ms=m, min_ms=lo, rot_err_deg=a, trans_err_mm=t))
    return rows


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "bench":
        bench(sys.argv[2])
        return
    gen()
    rows = []
    loads = [open("/proc/loadavg").read().split()[0]]
    for threads in ("1", "2"):
        env = dict(os.environ)
        env.pop("OMP_NUM_THREADS", None)
        if threads == "1":
            env["OMP_NUM_THREADS"] = "1"
        out = subprocess.run([sys.executable, os.path.abspath(__file__), "bench", threads], env=env, check=True,
                             capture_output=True, text=True).stdout
        rows += [json.loads(l) for l in out.split("\n") if l.startswith("{")]
        loads.append(open("/proc/loadavg").read().split()[0])
    rows += pcl_cli()
    loads.append(open("/proc/loadavg").read().split()[0])
    import open3d as o3d
    import small_gicp  # noqa: F401
    cpu = [l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")]
    pclv = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "pcl-tools"], capture_output=True, text=True).stdout
    sgv = subprocess.run([sys.executable, "-m", "pip", "show", "small_gicp"], capture_output=True,
                         text=True).stdout.split("Version: ")[1].split("\n")[0]
    with open(os.path.join(HERE, "peer_timings.txt"), "w") as fh:
        fh.write("# peer timings, generated by tests/data/clouds/peer_timings.py (see its docstring for the clouds)\n")
        fh.write("# machine: 2-core VM, %d x %s; timings are wall-clock, median (and min) of %s runs"
                 " (ICP: %s)\n" % (len(cpu), cpu[0] if cpu else "?", ", ".join("%d for %s" % (r, n) for n, r in RUNS.items()),
                                   ", ".join("%d for %s" % (r, n) for n, r in ICP_RUNS.items())))
        fh.write("# versions: pcl-tools %s, open3d %s, small_gicp %s, numpy %s\n"
                 % (pclv, o3d.__version__, sgv, np.__version__))
        fh.write("# clouds: tiled_20k = 20,100 points, tiled_200k = 201,000 points (mm); voxel leaf %g mm; ICP max corr "
                 "%g mm, %d iterations, true motion 2 deg + (20,-10,15) mm\n" % (LEAF, MAXD, ITERS))
        fh.write("# 1-min load average at start / after threads=1 / after threads=2 / after PCL: %s "
                 "(other jobs share the VM: prefer min_ms when load > 0.5)\n" % " / ".join(loads))
        fh.write("# columns: lib | op | cloud | threads | median_ms | min_ms | extra (JSON)\n")
        for r in rows:
            extra = {k: v for k, v in r.items() if k not in ("lib", "op", "n", "threads", "ms", "min_ms")}
            fh.write("%s | %s | %s | %s | %.2f | %.2f | %s\n" % (r["lib"], r["op"], r["n"], r["threads"], r["ms"],
                                                                r["min_ms"], json.dumps(extra)))
    print(open(os.path.join(HERE, "peer_timings.txt")).read())


if __name__ == "__main__":
    main()
