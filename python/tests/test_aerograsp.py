"""The Python bindings against the CLI on the same inputs, their errors, and the GIL.

Needs the `aerograsp` binary (AEROGRASP_BIN, default target/release/aerograsp of the repository)
and, with AEROGRASP_REQUIRE_GPU=1, a GPU adapter (lavapipe will do) for the GPU cases.
"""

import inspect
import json
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import aerograsp

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
BIN = os.environ.get("AEROGRASP_BIN", str(ROOT / "target" / "release" / "aerograsp"))
REQUIRE_GPU = os.environ.get("AEROGRASP_REQUIRE_GPU") == "1"


def cli(*args):
    """Runs the CLI and returns its stdout."""
    r = subprocess.run([BIN, *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, f"aerograsp {' '.join(map(str, args))}: {r.stderr}"
    return r.stdout


def gpu_or_skip():
    """True when a GPU backend opens; without one the GPU case fails under
    AEROGRASP_REQUIRE_GPU=1 and is skipped otherwise."""
    try:
        aerograsp.corners(np.zeros((32, 32), np.uint8), backend="gpu")
        return True
    except aerograsp.AerograspError as e:
        if REQUIRE_GPU:
            raise
        pytest.skip(f"no GPU adapter: {e}")


def test_keyword_defaults_are_the_librarys():
    lib = aerograsp._library_defaults()
    funcs = {
        "corners": aerograsp.corners,
        "match": aerograsp.match,
        "icp": aerograsp.icp,
        "remove_outliers": aerograsp.remove_outliers,
        "segment_plane": aerograsp.segment_plane,
        "cluster": aerograsp.cluster,
    }
    for name, f in funcs.items():
        params = inspect.signature(f).parameters
        for key, want in lib[name].items():
            got = params[key].default
            assert got == want, f"{name}({key}={got!r}), library default {want!r}"


def parse_corners(text):
    rows = [l.split(",") for l in text.strip().splitlines()[1:]]
    return np.array([[float(v) for v in r] for r in rows])


@pytest.mark.parametrize("name", ["brick.png", "grass.png"])
def test_corners_equal_the_cli(name):
    path = DATA / "corners" / name
    img = aerograsp.load_gray(str(path))
    assert img.dtype == np.uint8 and img.ndim == 2
    want = parse_corners(cli("corners", path, "--backend", "cpu"))
    got = aerograsp.corners(img, backend="cpu")
    assert got.shape == want.shape and len(got) > 100
    assert np.array_equal(got[:, :2], want[:, :2])
    # The CLI prints the score with 10 significant digits.
    np.testing.assert_allclose(got[:, 2], want[:, 2], rtol=1e-9)
    # Keywords reach the detector as the CLI's options do.
    want = parse_corners(
        cli("corners", path, "--backend", "cpu", "--max-corners", 50, "--block-size", 7)
    )
    got = aerograsp.corners(img, max_corners=50, block_size=7, backend="cpu")
    assert np.array_equal(got[:, :2], want[:, :2]) and len(got) == 50


def test_corners_gpu_equal_cpu():
    gpu_or_skip()
    img = aerograsp.load_gray(str(DATA / "corners" / "brick.png"))
    assert np.array_equal(
        aerograsp.corners(img, backend="gpu"), aerograsp.corners(img, backend="cpu")
    )


def test_rgb_and_strided_images_equal_grey():
    img = aerograsp.load_gray(str(DATA / "corners" / "grass.png"))
    want = aerograsp.corners(img, backend="cpu")
    rgb = np.repeat(img[:, :, None], 3, axis=2)
    assert np.array_equal(aerograsp.corners(rgb, backend="cpu"), want)
    wide = np.zeros((img.shape[0], img.shape[1] * 2), np.uint8)
    wide[:, ::2] = img
    assert np.array_equal(aerograsp.corners(wide[:, ::2], backend="cpu"), want)


def test_match_equals_the_cli():
    d = DATA / "motorcycle"
    out = cli("match", d / "im0.png", d / "im1.png", "--calib", d / "calib.txt",
              "--backend", "cpu", "--min-disparity", 0, "--max-disparity", 70)
    rows = [l.split(",") for l in out.strip().splitlines()[1:]]
    want = np.array([[float(v) for v in r] for r in rows])
    left = aerograsp.load_gray(str(d / "im0.png"))
    right = aerograsp.load_gray(str(d / "im1.png"))
    got = aerograsp.match(left, right, str(d / "calib.txt"), min_disparity=0,
                          max_disparity=70, backend="cpu")
    assert got.shape == want.shape and len(got) > 100
    assert np.array_equal(got[:, :2], want[:, :2])
    np.testing.assert_allclose(got[:, 2:], want[:, 2:], atol=1e-4)


def write_ply(path, pts):
    with open(path, "w") as f:
        f.write("ply\nformat ascii 1.0\nelement vertex %d\n" % len(pts))
        f.write("property float x\nproperty float y\nproperty float z\nend_header\n")
        for p in pts:
            f.write("%r %r %r\n" % tuple(float(v) for v in p))


def test_cloud_stages_equal_the_cli(tmp_path):
    bunny = DATA / "clouds" / "bunny.pcd"
    pts = aerograsp.read_points(str(bunny))
    assert pts.dtype == np.float32 and pts.shape[1] == 3 and len(pts) > 1000

    # Voxel grid: the same centroids as the CLI writes (float32).
    out = tmp_path / "v.ply"
    cli("voxel", bunny, out, "--leaf", 0.005, "--backend", "cpu")
    got = aerograsp.voxelize(pts, 0.005, backend="cpu")
    assert np.array_equal(got.astype(np.float32), aerograsp.read_points(str(out)))

    # Outliers: the same kept points.
    out = tmp_path / "o.ply"
    cli("outliers", bunny, out, "--mean-k", 20, "--std-dev", 2.0)
    kept, idx = aerograsp.remove_outliers(pts)
    want = aerograsp.read_points(str(out))
    assert np.array_equal(kept.astype(np.float32), want)
    assert np.array_equal(pts[idx], want)

    # Plane: the printed model and inlier count.
    text = cli("plane", bunny).split("\n")
    model, count = [float(v) for v in text[0].split()], int(text[1].split()[1])
    plane, inliers = aerograsp.segment_plane(pts)
    np.testing.assert_allclose(plane, model, atol=1e-9)
    assert len(inliers) == count

    # Clusters above the floor: as many, with the same points, as the CLI writes.
    scene = DATA / "clouds" / "scene.pcd"
    above = tmp_path / "above.ply"
    cli("plane", scene, "--outliers", above)
    outdir = tmp_path / "clusters"
    cli("cluster", above, outdir, "--tolerance", 0.02)
    files = sorted(outdir.glob("cluster_*.ply"))
    all_pts = aerograsp.read_points(str(scene))
    _, floor = aerograsp.segment_plane(all_pts)
    rest = np.delete(all_pts, floor, axis=0)
    got = aerograsp.cluster(rest, tolerance=0.02)
    assert len(got) == len(files) == 3
    for c, f in zip(got, files):
        assert np.array_equal(rest[c], aerograsp.read_points(str(f)))


def test_icp_equals_the_cli(tmp_path):
    src = DATA / "clouds" / "icp_bunny_source.pcd"
    tgt = DATA / "clouds" / "bunny.pcd"
    lines = cli("icp", src, tgt, "--backend", "cpu").strip().splitlines()
    want = np.array([float(v) for v in lines[0].split()]).reshape(4, 4)
    t, fitness, iterations, converged = aerograsp.icp(
        aerograsp.read_points(str(src)), aerograsp.read_points(str(tgt)), backend="cpu")
    np.testing.assert_allclose(t, want, atol=1e-9)
    assert abs(fitness - float(lines[1].split()[1])) <= 1e-9 * max(1.0, fitness)
    assert iterations == int(lines[2].split()[1])
    assert str(converged).lower() == lines[3].split()[1]
    # An initial guess is taken.
    t2, _, _, _ = aerograsp.icp(aerograsp.read_points(str(src)),
                                aerograsp.read_points(str(tgt)), init=t, backend="cpu")
    np.testing.assert_allclose(t2, t, atol=1e-3)


def recording(tmp_path):
    rec = tmp_path / "rec"
    cli("simulate", "--scenario", "laboratory", "--seconds", 3, "--out", rec)
    return rec


def replay(rec, backend, gyro_ahead=True):
    """Drives a Pipeline over a recording as `aerograsp run` does (the gyro ahead up to 50 ms
    past each pair's later capture with `gyro_ahead`); returns the reports and the objects."""
    mav = rec / "mav0"
    p = aerograsp.Pipeline(backend=backend)
    p.set_calibration((mav / "cam0" / "sensor.yaml").read_text(),
                      (mav / "cam1" / "sensor.yaml").read_text())
    p.set_imu_calibration((mav / "imu0" / "sensor.yaml").read_text())

    def csv(path):
        return [l.split(",") for l in path.read_text().splitlines() if l and l[0] != "#"]

    left = [(int(r[0]), r[1]) for r in csv(mav / "cam0" / "data.csv")]
    right = [(int(r[0]), r[1]) for r in csv(mav / "cam1" / "data.csv")]
    imu = [(int(r[0]), [float(v) for v in r[1:4]], [float(v) for v in r[4:7]])
           for r in csv(mav / "imu0" / "data.csv")]
    att = [(int(r[0]), [float(v) for v in r[1:5]]) for r in csv(mav / "imu0" / "orientation.csv")]
    reports, nxt, j, k = [], 0, 0, 0
    for t_l, name_l in left:
        # The right frame nearest in time, the earlier on a tie.
        while k < len(right) and right[k][0] < t_l:
            k += 1
        if k == 0:
            r = 0
        elif k == len(right):
            r = k - 1
        else:
            r = k if right[k][0] - t_l < t_l - right[k - 1][0] else k - 1
        while nxt < len(imu) and imu[nxt][0] <= t_l:
            t, g, a = imu[nxt]
            while j + 1 < len(att) and att[j + 1][0] <= t:
                j += 1
            near = min(att[j:j + 2], key=lambda o: abs(o[0] - t))
            p.push_imu(t, g, a, near[1] if abs(near[0] - t) <= 10_000_000 else None)
            nxt += 1
        if gyro_ahead:
            until = max(t_l, right[r][0]) + 50_000_000
            ahead = [s for s in imu[nxt:nxt + 1000] if s[0] <= until]
            p.push_gyro_ahead([s[0] for s in ahead], [s[1] for s in ahead])
        li = aerograsp.load_gray(str(mav / "cam0" / "data" / name_l))
        ri = aerograsp.load_gray(str(mav / "cam1" / "data" / right[r][1]))
        reports.append(p.push_stereo(li, ri, t_l, right[r][0]))
    return reports, p.objects()


def test_pipeline_equals_run(tmp_path):
    rec = recording(tmp_path)
    out = tmp_path / "out"
    cli("run", rec, "--out", out, "--backend", "cpu")
    want = [json.loads(l) for l in (out / "frames.jsonl").read_text().splitlines()]
    want_objects = json.loads((out / "objects.json").read_text())
    backends = ["cpu"]
    try:
        aerograsp.Pipeline(backend="gpu")
        backends.append("gpu")
    except aerograsp.AerograspError:
        if REQUIRE_GPU:
            raise
    for backend in backends:
        reports, objects = replay(rec, backend)
        assert len(reports) == len(want) >= 50
        for i, (g, w) in enumerate(zip(reports, want)):
            assert g == w, f"report {i} on {backend}"
        assert objects == want_objects and len(objects["objects"]) >= 2


def test_pipeline_equals_run_in_flight(tmp_path):
    """In flight the right camera turns by the gyro's integral between the captures: the
    samples given ahead make the reports `aerograsp run`'s, and without them they differ."""
    rec = tmp_path / "rec"
    cli("simulate", "--scenario", "street2", "--seconds", 2, "--out", rec)
    out = tmp_path / "out"
    cli("run", rec, "--out", out, "--backend", "cpu")
    want = [json.loads(l) for l in (out / "frames.jsonl").read_text().splitlines()]
    reports, objects = replay(rec, "cpu")
    assert len(reports) == len(want) >= 30
    assert reports == want
    assert objects == json.loads((out / "objects.json").read_text())
    without, _ = replay(rec, "cpu", gyro_ahead=False)
    assert without != want
    p = aerograsp.Pipeline(backend="cpu")
    with pytest.raises(RuntimeError):
        p.push_gyro_ahead([1], [[0.0, 0.0, 0.0]])  # no calibration yet
    p.set_calibration((rec / "mav0" / "cam0" / "sensor.yaml").read_text(),
                      (rec / "mav0" / "cam1" / "sensor.yaml").read_text())
    p.push_gyro_ahead([1, 2], [[0.1, 0, 0], [0.2, 0, 0]])
    with pytest.raises(ValueError):
        p.push_gyro_ahead([1, 2], [[0.1, 0, 0]])
    with pytest.raises(ValueError):
        p.push_gyro_ahead([2, 1], [[0.1, 0, 0], [0.2, 0, 0]])


def test_errors_are_python_exceptions():
    img = np.zeros((40, 40), np.uint8)
    with pytest.raises(ValueError, match="tpu"):
        aerograsp.corners(img, backend="tpu")
    with pytest.raises(TypeError, match="uint8"):
        aerograsp.corners(img.astype(np.float32))
    with pytest.raises(ValueError, match="shape"):
        aerograsp.corners(np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(ValueError):
        aerograsp.corners(img, quality=-1.0, backend="cpu")
    with pytest.raises(TypeError, match=r"\(N, 3\)"):
        aerograsp.voxelize(np.zeros((5, 2)), 0.01)
    with pytest.raises(ValueError):
        aerograsp.voxelize(np.zeros((5, 3)), -1.0, backend="cpu")
    with pytest.raises(ValueError, match="init"):
        aerograsp.icp(np.zeros((5, 3)), np.zeros((5, 3)), init=np.eye(3))
    with pytest.raises(aerograsp.AerograspError, match="nope.pcd"):
        aerograsp.read_points("/nonexistent/nope.pcd")
    with pytest.raises(ValueError, match="max_iteration"):
        aerograsp.Pipeline(config="[icp]\nmax_iteration = 3\n", backend="cpu")
    p = aerograsp.Pipeline(backend="cpu")
    assert p.backend == "cpu"
    with pytest.raises(RuntimeError, match="calibration"):
        p.push_imu(0, [0, 0, 0], [0, 0, 9.81])
    with pytest.raises(RuntimeError, match="calibration"):
        p.push_stereo(img, img, 0, 0)
    assert p.objects() == {"frame": "world", "objects": []}


def test_calibrated_pipeline_refuses_bad_pairs(tmp_path):
    rec = recording(tmp_path)
    mav = rec / "mav0"
    p = aerograsp.Pipeline(backend="cpu")
    p.set_calibration((mav / "cam0" / "sensor.yaml").read_text(),
                      (mav / "cam1" / "sensor.yaml").read_text())
    small = np.zeros((40, 40), np.uint8)
    with pytest.raises(ValueError):
        p.push_stereo(small, small, 1, 1)
    img = np.full((480, 640), 100, np.uint8)
    r = p.push_stereo(img, img, 5, 5)
    assert r["frame"] == 0
    with pytest.raises(ValueError, match="not after"):
        p.push_stereo(img, img, 5, 5)
    with pytest.raises(ValueError, match="finite"):
        p.push_imu(6, [float("nan"), 0, 0], [0, 0, 9.81])
    with pytest.raises(RuntimeError, match="before the first push"):
        p.set_calibration((mav / "cam0" / "sensor.yaml").read_text(),
                          (mav / "cam1" / "sensor.yaml").read_text())


def test_the_gil_is_released_while_computing():
    rng = np.random.default_rng(1)
    pts = rng.random((200_000, 3)).astype(np.float32)
    ticks = []
    done = threading.Event()

    def tick():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=tick)
    t.start()
    time.sleep(0.01)
    start = time.perf_counter()
    for _ in range(3):
        aerograsp.remove_outliers(pts, mean_k=20)
    end = time.perf_counter()
    done.set()
    t.join()
    during = [x for x in ticks if start < x < end]
    # Held, the GIL would let the other thread tick at most between the calls.
    assert end - start > 0.1
    assert len(during) >= 20, f"{len(during)} ticks in {end - start:.2f} s"
