#!/usr/bin/env python3
"""Regenerate the OpenCV rectification oracle tests/data/euroc/opencv_rectify.txt.

Run from the repository root:
    .venv/bin/python tests/data/euroc/make_opencv_rectify.py

Reads cam0_sensor.yaml and cam1_sensor.yaml next to this script, calls
cv2.stereoRectify(K0, D0, K1, D1, size, R, T, flags=CALIB_ZERO_DISPARITY, alpha=a)
for a in (-1, 0, 1) with (R, T) = inverse(T_BS_cam1) * T_BS_cam0, and samples
cv2.initUndistortRectifyMap(K, D, R_k, P_k, size, CV_32FC1) on a coarse grid.
Output is deterministic for a given OpenCV build.
"""
import os
import re

import cv2
import numpy as np

HERE = os.path.join("tests", "data", "euroc")
ALPHAS = (-1, 0, 1)
GRID_STEP_X, GRID_STEP_Y = 94, 60
MAP_ALPHAS = (-1, 0)


def flow_list(text, key):
    m = re.search(r"^\s*" + re.escape(key) + r":\s*\[([^\]]*)\]", text, re.M)
    return [float(v) for v in m.group(1).replace("\n", " ").split(",")]


def camera(name):
    with open(os.path.join(HERE, name)) as f:
        text = f.read()
    fu, fv, cu, cv = flow_list(text, "intrinsics")
    k = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1]], dtype=np.float64)
    d = np.array(flow_list(text, "distortion_coefficients"), dtype=np.float64)
    w, h = (int(v) for v in flow_list(text, "resolution"))
    t_bs = np.array(flow_list(text, "data"), dtype=np.float64).reshape(4, 4)
    return k, d, (w, h), t_bs


def fmt(values):
    return " ".join(repr(float(v)) for v in np.asarray(values).ravel())


def main():
    k0, d0, size, t0 = camera("cam0_sensor.yaml")
    k1, d1, size1, t1 = camera("cam1_sensor.yaml")
    assert size == size1
    t_rl = np.linalg.inv(t1) @ t0
    r, t = t_rl[:3, :3].copy(), t_rl[:3, 3].reshape(3, 1).copy()
    lines = [
        f"# OpenCV {cv2.__version__} stereoRectify (CALIB_ZERO_DISPARITY) and initUndistortRectifyMap",
        "# on cam0_sensor.yaml (left) / cam1_sensor.yaml (right); regenerate with make_opencv_rectify.py.",
        "# rect ALPHA NAME values (R1, R2: 3x3 row-major; P1, P2: 3x4 row-major)",
        "# map ALPHA CAM U V X Y (CAM 0 = left, 1 = right; source position of rectified pixel (U, V))",
        f"T {fmt(t)}",
    ]
    for alpha in ALPHAS:
        r1, r2, p1, p2, _q, _roi1, _roi2 = cv2.stereoRectify(
            k0, d0, k1, d1, size, r, t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha
        )
        for name, m in (("R1", r1), ("R2", r2), ("P1", p1), ("P2", p2)):
            lines.append(f"rect {alpha} {name} {fmt(m)}")
        for cam, (k, d, rk, pk) in enumerate(((k0, d0, r1, p1), (k1, d1, r2, p2))):
            if alpha not in MAP_ALPHAS:
                continue
            mx, my = cv2.initUndistortRectifyMap(k, d, rk, pk, size, cv2.CV_32FC1)
            for v in range(0, size[1], GRID_STEP_Y):
                for u in range(0, size[0], GRID_STEP_X):
                    lines.append(f"map {alpha} {cam} {u} {v} {fmt([mx[v, u], my[v, u]])}")
    with open(os.path.join(HERE, "opencv_rectify.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
