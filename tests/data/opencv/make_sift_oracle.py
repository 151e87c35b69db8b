#!/usr/bin/env python3
"""Regenerate tests/data/opencv/sift_compute.csv: OpenCV's SIFT descriptors at given keypoints.

Run from the repository root (the venv of tests/data/corners/README.md):
    .venv/bin/python tests/data/opencv/make_sift_oracle.py

For `gravel.png` and `motorcycle_left.png` (tests/data/corners/), the 150 strongest Shi-Tomasi
corners of `cv2.goodFeaturesToTrack` (quality 0.01, minimum distance 8, block size 5), plus a
seeded sub-pixel offset of up to half a pixel on every third one, get a size cycling through
4, 6, 8, 12 and 16 px and a seeded orientation in [0, 360) degrees. `cv2.SIFT.compute` then
describes them at octave 0, layer 0. Columns: `image,x,y,size,angle,d0..d127`, where `angle` is
the orientation in aerograsp's convention (counter-clockwise with y up, the angle OpenCV's
descriptor code uses internally) and the keypoint handed to OpenCV has `angle = 360 - angle`.

Reads only files inside the repository; output is deterministic for a given OpenCV build.
"""
import csv
import os

import cv2
import numpy as np

OUT = os.path.join("tests", "data", "opencv", "sift_compute.csv")
CORNERS = os.path.join("tests", "data", "corners")
SIZES = [4.0, 6.0, 8.0, 12.0, 16.0]


def main():
    sift = cv2.SIFT_create()
    rng = np.random.default_rng(2016)
    with open(OUT, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["image", "x", "y", "size", "angle"] + [f"d{i}" for i in range(128)])
        for name in ["gravel.png", "motorcycle_left.png"]:
            img = cv2.imread(os.path.join(CORNERS, name), cv2.IMREAD_UNCHANGED)
            assert img is not None and img.dtype == np.uint8 and img.ndim == 2, name
            pts = cv2.goodFeaturesToTrack(img, 150, 0.01, 8, blockSize=5)
            kps, ours = [], []
            for i, p in enumerate(pts.reshape(-1, 2)):
                x, y = float(p[0]), float(p[1])
                if i % 3 == 2:
                    x += float(rng.uniform(-0.5, 0.5))
                    y += float(rng.uniform(-0.5, 0.5))
                size = SIZES[i % len(SIZES)]
                angle = float(np.float32(rng.uniform(0.0, 360.0)))
                x, y = float(np.float32(x)), float(np.float32(y))
                kps.append(cv2.KeyPoint(x, y, size, 360.0 - angle, 0, 0))
                ours.append((x, y, size, angle))
            out_kps, desc = sift.compute(img, kps)
            assert len(out_kps) == len(kps) and desc.shape == (len(kps), 128), name
            for (x, y, size, angle), d in zip(ours, desc):
                w.writerow([name, repr(x), repr(y), repr(size), repr(angle)]
                           + [repr(float(v)) for v in d])


if __name__ == "__main__":
    main()
