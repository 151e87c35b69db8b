#!/usr/bin/env python3
"""Oracle helper for tests/data/clouds (run by make_pcl_oracles.sh from the repo root).

  pcl_oracles.py inputs  SCRATCH   write the PCD inputs, scene.ply/.pcd and the ICP source clouds
  pcl_oracles.py collect SCRATCH   turn the PCL tool outputs found in SCRATCH into the *.txt oracles
  pcl_oracles.py nonplane SCRATCH  write SCRATCH/scene_nonplane.pcd (scene minus the PCL plane inliers)

All coordinates are float32 (as PCL stores them); text is written with %.9g, which round-trips
float32 exactly. Needs numpy and open3d (open3d only reads PCL's binary_compressed PCD output and
scores the ICP results).
"""
import glob
import math
import os
import sys

import numpy as np

D = "tests/data/clouds"
CLOUDS = {"bunny": "bunny.ply", "parasaurolophus": "parasaurolophus_6700.ply"}
VOXEL_LEAVES = {"bunny": ["0.005", "0.01", "0.02"], "parasaurolophus": ["5", "10", "20"]}
SOR_PARAMS = [(20, "2.0"), (10, "1.0")]
CLUSTER_TOLS = ["0.035", "0.02"]
ICP = {  # cloud: (translation, max correspondence distance)
    "bunny": ((0.02, -0.01, 0.015), 0.05),
    "parasaurolophus": ((20.0, -10.0, 15.0), 50.0),
}
ICP_ANGLE_DEG = 10.0
ICP_AXIS = (1.0, 2.0, 3.0)
BUNNY_SPOTS = [(-0.3, -0.3), (0.3, 0.0), (-0.1, 0.35)]


def f9(v):
    return "%.9g" % float(v)


def read_ply_xyz(path):
    with open(path) as fh:
        lines = fh.read().split("\n")
    n = next(int(l.split()[2]) for l in lines if l.startswith("element vertex"))
    h = lines.index("end_header")
    return np.array([[float(v) for v in l.split()[:3]] for l in lines[h + 1:h + 1 + n]], dtype=np.float32)


def write_pcd_ascii(path, pts):
    pts = np.asarray(pts, dtype=np.float32)
    with open(path, "w") as fh:
        fh.write("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n"
                 "TYPE F F F\nCOUNT 1 1 1\nWIDTH %d\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA ascii\n"
                 % (len(pts), len(pts)))
        for p in pts:
            fh.write("%s %s %s\n" % (f9(p[0]), f9(p[1]), f9(p[2])))


def write_pcd_binary(path, pts):
    pts = np.ascontiguousarray(pts, dtype="<f4")
    with open(path, "wb") as fh:
        fh.write(("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n"
                  "TYPE F F F\nCOUNT 1 1 1\nWIDTH %d\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA binary\n"
                  % (len(pts), len(pts))).encode())
        fh.write(pts.tobytes())


def write_ply_ascii(path, pts, comment):
    pts = np.asarray(pts, dtype=np.float32)
    with open(path, "w") as fh:
        fh.write("ply\nformat ascii 1.0\ncomment %s\nelement vertex %d\nproperty float x\nproperty float y\n"
                 "property float z\nend_header\n" % (comment, len(pts)))
        for p in pts:
            fh.write("%s %s %s\n" % (f9(p[0]), f9(p[1]), f9(p[2])))


def read_pcd(path):
    """Any PCD that PCL writes (ascii / binary / binary_compressed) -> float32 Nx3, order kept."""
    import open3d as o3d
    pc = o3d.io.read_point_cloud(path, format="pcd", remove_nan_points=False, remove_infinite_points=False)
    return np.asarray(pc.points).astype(np.float32)


def match_in_order(inp, sub):
    """Indices into inp of the points of sub; sub must be an order-preserving subset (PCL filters are)."""
    out, j = [], 0
    for i in range(len(inp)):
        if j < len(sub) and np.array_equal(inp[i], sub[j]):
            out.append(i)
            j += 1
    if j != len(sub):
        raise SystemExit("could not match %d of %d points in order" % (len(sub) - j, len(sub)))
    return out


def match_any_order(inp, sub):
    pos = {q.tobytes(): i for i, q in enumerate(inp)}
    assert len(pos) == len(inp), "duplicate points"
    return [pos[q.tobytes()] for q in sub]


def kabsch(a, b):
    """4x4 rigid T minimising |T a - b| for paired points."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ca, cb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ S @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cb - R @ ca
    return T


def pca_plane(pts):
    q = np.asarray(pts, float)
    c = q.mean(0)
    n = np.linalg.eigh(np.cov((q - c).T))[1][:, 0]
    n = n if n[2] > 0 else -n
    return list(n) + [-float(n @ c)]


def rot_axis_angle(axis, deg):
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    t = math.radians(deg)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


def true_transform(name):
    T = np.eye(4)
    T[:3, :3] = rot_axis_angle(ICP_AXIS, ICP_ANGLE_DEG)
    T[:3, 3] = ICP[name][0]
    return T


def apply(T, pts):
    return (np.asarray(pts, float) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def make_scene():
    rng = np.random.default_rng(1)
    n = 78  # 78 x 78 = 6084 floor points, spacing h = 1/78 m
    h = 1.0 / n
    gx, gy = np.meshgrid((np.arange(n) + 0.5) * h - 0.5, (np.arange(n) + 0.5) * h - 0.5, indexing="xy")
    jit = rng.uniform(-0.25 * h, 0.25 * h, size=(n * n, 2))
    z = rng.normal(0.0, 0.002, size=n * n)
    floor = np.column_stack([gx.ravel() + jit[:, 0], gy.ravel() + jit[:, 1], z])
    b = read_ply_xyz(os.path.join(D, "bunny.ply")).astype(float)
    up = np.column_stack([b[:, 0], -b[:, 2], b[:, 1]])  # rotate +90 deg about x: bunny's +y becomes +z
    parts = [floor]
    for (x, y) in BUNNY_SPOTS:
        c = up.copy()
        c[:, 0] += x - c[:, 0].mean()
        c[:, 1] += y - c[:, 1].mean()
        c[:, 2] += 0.005 - c[:, 2].min()
        parts.append(c)
    return np.vstack(parts).astype(np.float32), n * n


def cmd_inputs(scratch):
    os.makedirs(scratch, exist_ok=True)
    for name, ply in CLOUDS.items():
        write_pcd_ascii(os.path.join(D, name + ".pcd"), read_ply_xyz(os.path.join(D, ply)))
    scene, nfloor = make_scene()
    write_ply_ascii(os.path.join(D, "scene.ply"), scene,
                    "aerograsp scene: %d floor points then 3 x 1889 bunny points (make_pcl_oracles.sh)" % nfloor)
    write_pcd_ascii(os.path.join(D, "scene.pcd"), scene)
    for name in CLOUDS:
        src = apply(true_transform(name), read_ply_xyz(os.path.join(D, CLOUDS[name])))
        write_pcd_ascii(os.path.join(D, "icp_%s_source.pcd" % name), src)


def header(fh, lines):
    for l in lines:
        fh.write("# %s\n" % l)


def cmd_nonplane(scratch):
    scene = read_ply_xyz(os.path.join(D, "scene.ply"))
    inl = read_pcd(os.path.join(scratch, "scene_plane.pcd"))
    idx = set(match_any_order(scene, inl))
    rest = np.array([p for i, p in enumerate(scene) if i not in idx], dtype=np.float32)
    write_pcd_ascii(os.path.join(scratch, "scene_nonplane.pcd"), rest)


def cmd_collect(scratch):
    import open3d as o3d
    # 1. voxel grid
    for name, leaves in VOXEL_LEAVES.items():
        for leaf in leaves:
            out = read_pcd(os.path.join(scratch, "voxel_%s_%s.pcd" % (name, leaf)))
            out = out[np.lexsort((out[:, 2], out[:, 1], out[:, 0]))]
            with open(os.path.join(D, "voxel_%s_leaf%s.txt" % (name, leaf)), "w") as fh:
                header(fh, ["tool: pcl_voxel_grid %s.pcd out.pcd -leaf %s,%s,%s (PCL 1.13.0)" % (name, leaf, leaf, leaf),
                            "input: tests/data/clouds/%s.pcd (= %s x y z as float32)" % (name, CLOUDS[name]),
                            "format: x y z of every output point (voxel centroid), sorted by x, then y, then z",
                            "count: %d" % len(out)])
                for p in out:
                    fh.write("%s %s %s\n" % (f9(p[0]), f9(p[1]), f9(p[2])))
    # 2. statistical outlier removal
    for name in CLOUDS:
        inp = read_ply_xyz(os.path.join(D, CLOUDS[name]))
        for k, s in SOR_PARAMS:
            kept = read_pcd(os.path.join(scratch, "sor_%s_k%d_s%s.pcd" % (name, k, s)))
            idx = match_in_order(inp, kept)
            with open(os.path.join(D, "sor_%s_k%d_s%s.txt" % (name, k, s)), "w") as fh:
                header(fh, ["tool: pcl_outlier_removal %s.pcd out.pcd -method statistical -mean_k %d -std_dev_mul %s"
                            % (name, k, s),
                            "format: 0-based index (vertex order of %s) of every kept point, ascending" % CLOUDS[name],
                            "input: %d" % len(inp), "kept: %d" % len(idx), "removed: %d" % (len(inp) - len(idx))])
                for i in idx:
                    fh.write("%d\n" % i)
    # 3a. plane
    scene = read_ply_xyz(os.path.join(D, "scene.ply"))
    inl = read_pcd(os.path.join(scratch, "scene_plane.pcd"))
    idx = sorted(match_any_order(scene, inl))
    coeffs = [float(v) for v in open(os.path.join(scratch, "scene_plane.coeffs")).read().split()]
    nfloor = 78 * 78
    with open(os.path.join(D, "scene_plane.txt"), "w") as fh:
        header(fh, ["tool: pcl_sac_segmentation_plane scene.pcd out.pcd -thresh 0.01 -max_it 1000 (SAC_RANSAC, "
                    "SACMODEL_PLANE, coefficients as printed by the tool)",
                    "plane: %s" % " ".join(f9(c) for c in coeffs),
                    "plane_pca_refit: %s (float64 PCA plane of the inliers, normal z > 0; PCL refines in float32)"
                    % " ".join(f9(c) for c in pca_plane(scene[idx])),
                    "inliers: %d" % len(idx),
                    "inliers_floor: %d (of %d floor points, indices < %d)" % (sum(i < nfloor for i in idx), nfloor, nfloor),
                    "inliers_bunny: %d (bunny points within the threshold)" % sum(i >= nfloor for i in idx),
                    "format: 0-based index into scene.ply of every inlier, ascending"])
        for i in idx:
            fh.write("%d\n" % i)
    # 3b. clusters
    rest = read_pcd(os.path.join(scratch, "scene_nonplane.pcd"))
    for tol in CLUSTER_TOLS:
        files = sorted(glob.glob(os.path.join(scratch, "clusters_tol%s" % tol, "*.pcd")))
        cl = [read_pcd(f) for f in files]
        cl.sort(key=lambda c: (-len(c), float(c[:, 0].mean())))
        with open(os.path.join(D, "scene_clusters_tol%s.txt" % tol), "w") as fh:
            header(fh, ["tool: pcl_cluster_extraction scene_nonplane.pcd out.pcd -tolerance %s -min 15 -max 5000" % tol,
                        "input: scene.ply minus the %d plane inliers of scene_plane.txt, order kept = %d points"
                        % (len(inl), len(rest)),
                        "format: one line per cluster: size cx cy cz (centroid, float64 mean) xmin ymin zmin xmax ymax zmax;"
                        " sorted by size descending",
                        "clusters: %d" % len(cl),
                        "clustered_points: %d" % sum(len(c) for c in cl)])
            for c in cl:
                m = c.astype(float).mean(0)
                fh.write("%d %s %s %s %s\n" % (len(c), f9(m[0]), f9(m[1]), f9(m[2]),
                                               " ".join(f9(v) for v in list(c.min(0)) + list(c.max(0)))))
    # 4. ICP
    for name in CLOUDS:
        T = true_transform(name)
        tgt = read_ply_xyz(os.path.join(D, CLOUDS[name]))
        src = read_pcd(os.path.join(D, "icp_%s_source.pcd" % name))
        maxd = ICP[name][1]
        lines = open(os.path.join(scratch, "icp_%s" % name, "log.txt")).read().split("\n")
        # pcl_icp prints the final 4x4 (6 significant digits) just before "saving result to <source>"
        k = next(i for i, l in enumerate(lines) if l.strip() == "saving result to icp_%s_source.pcd" % name)
        M_print = np.array([[float(v) for v in lines[k - 4 + r].split()] for r in range(4)])
        # full precision: rigid (Kabsch) fit of source -> the aligned source cloud pcl_icp saved
        M = kabsch(src, read_pcd(os.path.join(scratch, "icp_%s" % name, "icp_%s_source.pcd" % name)))
        assert np.abs(M - M_print).max() < 1e-4 * max(1.0, np.abs(M_print).max()), (M, M_print)
        ps, pt = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
        ps.points = o3d.utility.Vector3dVector(src.astype(float))
        pt.points = o3d.utility.Vector3dVector(tgt.astype(float))
        reg = o3d.pipelines.registration
        ev = reg.evaluate_registration(ps, pt, maxd, M)
        tree = o3d.geometry.KDTreeFlann(pt)
        moved = apply(M, src).astype(float)
        d2 = np.array([tree.search_knn_vector_3d(p, 1)[2][0] for p in moved])
        est = reg.TransformationEstimationPointToPoint()
        crit = reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=50)
        r3 = reg.registration_icp(ps, pt, maxd, np.eye(4), est, crit)
        Tinv = np.linalg.inv(T)

        def err(A):
            dR = A[:3, :3] @ T[:3, :3]
            ang = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1) / 2))))
            dt = np.linalg.norm(A[:3, 3] - Tinv[:3, 3])
            return ang, dt

        with open(os.path.join(D, "icp_%s.txt" % name), "w") as fh:
            unit = "m" if name == "bunny" else "mm"
            header(fh, ["source: icp_%s_source.pcd = T_true applied to %s (p' = R p + t, about the origin); target: %s"
                        % (name, CLOUDS[name], CLOUDS[name]),
                        "T_true: rotation %g deg about axis (1,2,3)/|(1,2,3)|, translation %s %s" %
                        (ICP_ANGLE_DEG, " ".join("%g" % v for v in ICP[name][0]), unit),
                        "expected result (source -> target) = inverse(T_true)",
                        "pcl: pcl_icp -d %g -r %g -i 50 %s.pcd icp_%s_source.pcd (IterativeClosestPoint, "
                        "PCL 1.13.0; first file = target); pcl_T = rigid fit of the source to the aligned cloud pcl_icp saves "
                        "(matches the tool's 6-digit print)" % (maxd, maxd, name, name),
                        "open3d: registration_icp point-to-point, max_correspondence_distance %g, max_iteration 50, "
                        "relative_fitness = relative_rmse = 1e-6, init identity (open3d %s)" % (maxd, o3d.__version__),
                        "fitness = fraction of source points whose nearest target point after the transform is within %g %s"
                        " (Open3D definition); inlier_rmse over those" % (maxd, unit),
                        "pcl_fitness_score = mean squared nearest-neighbour distance over all source points "
                        "(PCL getFitnessScore definition, %s^2)" % unit,
                        "format: 'key: value' lines; matrices are 4 rows of 4 numbers, row-major, after their key line"])
                
            def mat(key, A):
                fh.write("%s:\n" % key)
                for r in range(4):
                    fh.write(" ".join("%.9g" % v for v in A[r]) + "\n")
            mat("T_true", T)
            mat("T_expected", Tinv)
            mat("pcl_T", M)  # Kabsch fit to pcl_icp's saved output; agrees with its 6-digit print
            a, t = err(M)
            fh.write("pcl_fitness: %.9g\npcl_inlier_rmse: %.9g\npcl_fitness_score: %.9g\n"
                     "pcl_rot_err_deg: %.6g\npcl_trans_err: %.6g\n" % (ev.fitness, ev.inlier_rmse, d2.mean(), a, t))
            mat("open3d_T", r3.transformation)
            a, t = err(r3.transformation)
            fh.write("open3d_fitness: %.9g\nopen3d_inlier_rmse: %.9g\nopen3d_rot_err_deg: %.6g\nopen3d_trans_err: %.6g\n"
                     % (r3.fitness, r3.inlier_rmse, a, t))


if __name__ == "__main__":
    {"inputs": cmd_inputs, "collect": cmd_collect, "nonplane": cmd_nonplane}[sys.argv[1]](sys.argv[2])
