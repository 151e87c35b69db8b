#!/usr/bin/env python3
"""Regenerate the OpenCV oracles in tests/data/opencv/ for the corner score, the matcher's SSD
and the remap kernel.

Run from the repository root (the venv of tests/data/corners/README.md):
    .venv/bin/python tests/data/opencv/make_opencv_oracles.py

Reads only files inside the repository; output is deterministic for a given OpenCV build.
"""
import csv
import os

import cv2
import numpy as np

OUT = os.path.join("tests", "data", "opencv")
CORNERS = os.path.join("tests", "data", "corners")


def grey(name):
    img = cv2.imread(os.path.join(CORNERS, name), cv2.IMREAD_UNCHANGED)
    assert img is not None and img.dtype == np.uint8 and img.ndim == 2, name
    return img


def rng(seed):
    return np.random.default_rng(seed)


def min_eigen():
    """cornerMinEigenVal on a 13 px grid of two images, for block sizes 3, 5 and 7."""
    with open(os.path.join(OUT, "min_eigen.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["image", "block_size", "x", "y", "min_eigen"])
        for name in ["gravel.png", "motorcycle_left.png"]:
            img = grey(name)
            for bs in [3, 5, 7]:
                e = cv2.cornerMinEigenVal(img, blockSize=bs, ksize=3)
                for y in range(0, img.shape[0], 13):
                    for x in range(0, img.shape[1], 13):
                        w.writerow([name, bs, x, y, repr(float(e[y, x]))])


def ssd():
    """matchTemplate(TM_SQDIFF) of 11x11 left templates along the same row of the right image:
    the SSD at every disparity 0..=70 for 60 points of the motorcycle pair."""
    left = grey("motorcycle_left.png")
    right = grey("motorcycle_right.png")
    h = 5
    r = rng(1)
    with open(os.path.join(OUT, "ssd_tm_sqdiff.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["x", "y", "disparity", "ssd"])
        for _ in range(60):
            x = int(r.integers(80, 640 - h))
            y = int(r.integers(h, 480 - h))
            tpl = left[y - h:y + h + 1, x - h:x + h + 1]
            # Search strip: right columns x - 70 - h .. x + h (disparities 70 .. 0).
            strip = right[y - h:y + h + 1, x - 70 - h:x + h + 1]
            res = cv2.matchTemplate(strip, tpl, cv2.TM_SQDIFF)
            assert res.shape == (1, 71), res.shape
            for d in range(71):
                # Column of the strip for disparity d: (x - d - h) - (x - 70 - h) = 70 - d.
                w.writerow([x, y, d, int(round(float(res[0, 70 - d])))])


def remap():
    """remap(INTER_LINEAR, BORDER_CONSTANT 0) of gravel.png through a table in 1/32 px, from
    2 px outside to 2 px beyond the image; the table and the result."""
    src = grey("gravel.png")
    hs, ws = src.shape
    dw, dh = 97, 61
    r = rng(2)
    fx = r.integers(-64, (ws + 2) * 32, size=(dh, dw)).astype(np.int32)
    fy = r.integers(-64, (hs + 2) * 32, size=(dh, dw)).astype(np.int32)
    mapx = (fx / 32.0).astype(np.float32)
    mapy = (fy / 32.0).astype(np.float32)
    out = cv2.remap(src, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    with open(os.path.join(OUT, "remap_gravel.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["u", "v", "sx_fixed", "sy_fixed", "value"])
        for v in range(dh):
            for u in range(dw):
                w.writerow([u, v, int(fx[v, u]), int(fy[v, u]), int(out[v, u])])


def sensor(path):
    """K, D, T_BS of a EuRoC camera sensor.yaml (the few keys this needs)."""
    text = open(path).read()
    def nums(key):
        start = text.index(key + ":")
        body = text[text.index("[", start) + 1:text.index("]", start)]
        return [float(v) for v in body.replace("\n", " ").split(",")]
    fu, fv, cu, cv = nums("intrinsics")
    K = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1]], dtype=np.float64)
    D = np.array(nums("distortion_coefficients"), dtype=np.float64)
    T = np.array(nums("  data"), dtype=np.float64).reshape(4, 4)
    return K, D, T


def rectified_euroc():
    """OpenCV's left rectification map of the EuRoC pair: stereoRectify(CALIB_ZERO_DISPARITY,
    alpha 0) of the EuRoC calibration and initUndistortRectifyMap, float maps on a 7 px grid."""
    K0, D0, T0 = sensor(os.path.join("tests", "data", "euroc", "cam0_sensor.yaml"))
    K1, D1, T1 = sensor(os.path.join("tests", "data", "euroc", "cam1_sensor.yaml"))
    T = np.linalg.inv(T1) @ T0
    R, t = T[:3, :3].copy(), T[:3, 3].reshape(3, 1).copy()
    size = (752, 480)
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(K0, D0, K1, D1, size, R, t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    mapx, mapy = cv2.initUndistortRectifyMap(K0, D0, R1, P1, size, cv2.CV_32FC1)
    with open(os.path.join(OUT, "euroc_left_map.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["u", "v", "map_x", "map_y"])
        for v in range(0, 480, 7):
            for u in range(0, 752, 7):
                w.writerow([u, v, repr(float(mapx[v, u])), repr(float(mapy[v, u]))])


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    min_eigen()
    ssd()
    remap()
    rectified_euroc()
    print("OpenCV", cv2.__version__)
