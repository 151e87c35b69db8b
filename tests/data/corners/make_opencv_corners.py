#!/usr/bin/env python3
"""Regenerate the OpenCV corner oracle data in tests/data/corners/.

Run from the repository root:
    .venv/bin/python tests/data/corners/make_opencv_corners.py

Reads only files inside the repository (tests/data/motorcycle/ and
tests/data/corners/sources/) and writes PNG images and CSV files into
tests/data/corners/. Output is deterministic for a given OpenCV build.
"""
import csv
import os
import sys

import cv2
import numpy as np

OUT = os.path.join("tests", "data", "corners")
SRC = os.path.join(OUT, "sources")
MOTO = os.path.join("tests", "data", "motorcycle")

# name -> (maxCorners, qualityLevel, minDistance, blockSize)
PARAM_SETS = {
    "default": (2000, 0.01, 5, 5),
    "b3": (500, 0.05, 10, 3),
    "b7": (1000, 0.02, 3, 7),
}

# Mask rectangle for the masked case: 255 for x in [X0, X1), y in [Y0, Y1).
MASK_X0, MASK_X1, MASK_Y0, MASK_Y1 = 100, 500, 50, 400

W, H = 640, 480


def read(path, flags):
    img = cv2.imread(path, flags)
    if img is None:
        sys.exit(f"cannot read {path}")
    return img


def moto_crop(path):
    bgr = read(path, cv2.IMREAD_COLOR)
    assert bgr.shape == (500, 741, 3), bgr.shape
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    return np.ascontiguousarray(grey[10:490, 50:690])


def texture(name):
    g = read(os.path.join(SRC, name + ".png"), cv2.IMREAD_UNCHANGED)
    assert g.shape == (512, 512) and g.dtype == np.uint8, g.shape
    return cv2.resize(g, (W, H), interpolation=cv2.INTER_LINEAR)


def rocket():
    bgr = read(os.path.join(SRC, "rocket.jpg"), cv2.IMREAD_COLOR)
    assert bgr.shape == (427, 640, 3), bgr.shape
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    return cv2.resize(grey, (W, H), interpolation=cv2.INTER_LINEAR)


def write_png(name, img):
    path = os.path.join(OUT, name)
    if not cv2.imwrite(path, img):
        sys.exit(f"cannot write {path}")
    # Round-trip check: the PNG must decode to exactly the array we used.
    back = read(path, cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint8 and np.array_equal(back, img), path


def write_corners(fname, pts):
    path = os.path.join(OUT, fname)
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["x", "y"])
        if pts is not None:
            for x, y in pts.reshape(-1, 2):
                xi, yi = int(round(float(x))), int(round(float(y)))
                assert float(x) == xi and float(y) == yi, (x, y)
                w.writerow([xi, yi])
    n = 0 if pts is None else len(pts)
    print(f"{fname}: {n} corners")
    return n


def gftt(img, params, mask=None):
    max_corners, quality, min_dist, block = params
    return cv2.goodFeaturesToTrack(
        img, max_corners, quality, min_dist,
        mask=mask, blockSize=block, useHarrisDetector=False)


def main():
    print("cv2.__version__ =", cv2.__version__)
    cv2.setNumThreads(1)  # results do not depend on it; keep runs identical

    # Full-size grey conversion oracle for Rust's RGB->grey check.
    full = cv2.cvtColor(read(os.path.join(MOTO, "im0.png"), cv2.IMREAD_COLOR),
                        cv2.COLOR_BGR2GRAY)
    assert full.shape == (500, 741)
    write_png("motorcycle_left_gray_oracle.png", full)

    images = {
        "motorcycle_left": moto_crop(os.path.join(MOTO, "im0.png")),
        "motorcycle_right": moto_crop(os.path.join(MOTO, "im1.png")),
        "gravel": texture("gravel"),
        "brick": texture("brick"),
        "grass": texture("grass"),
        "rocket": rocket(),
    }
    for name, img in images.items():
        assert img.shape == (H, W) and img.dtype == np.uint8, (name, img.shape)
        write_png(name + ".png", img)

    for name, img in images.items():
        for set_name, params in PARAM_SETS.items():
            write_corners(f"{name}__{set_name}.csv", gftt(img, params))

    mask = np.zeros((H, W), np.uint8)
    mask[MASK_Y0:MASK_Y1, MASK_X0:MASK_X1] = 255
    write_corners("motorcycle_left__default_mask.csv",
                  gftt(images["motorcycle_left"], PARAM_SETS["default"], mask))


if __name__ == "__main__":
    main()
