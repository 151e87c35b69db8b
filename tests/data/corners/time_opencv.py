#!/usr/bin/env python3
"""Time OpenCV goodFeaturesToTrack / cornerMinEigenVal on motorcycle_left.png.

Run from the repository root:
    .venv/bin/python tests/data/corners/time_opencv.py
Prints results and writes them to /tmp/opencv_timing.txt.
"""
import os
import platform
import statistics
import time

import cv2

WARMUP, RUNS = 5, 50
IMG = os.path.join("tests", "data", "corners", "motorcycle_left.png")


def median_ms(fn):
    for _ in range(WARMUP):
        fn()
    ts = []
    for _ in range(RUNS):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts) * 1e3, min(ts) * 1e3


def main():
    img = cv2.imread(IMG, cv2.IMREAD_GRAYSCALE)
    assert img is not None and img.shape == (480, 640)
    gftt = lambda: cv2.goodFeaturesToTrack(img, 2000, 0.01, 5, mask=None,
                                           blockSize=5, useHarrisDetector=False)
    eig = lambda: cv2.cornerMinEigenVal(img, 5, 3)

    default_threads = cv2.getNumThreads()
    lines = [f"OpenCV {cv2.__version__}, {platform.processor() or platform.machine()}, "
             f"os.cpu_count()={os.cpu_count()}, IPP={cv2.ipp.useIPP()}, optimized={cv2.useOptimized()}",
             f"image {IMG} 640x480, median (min) of {RUNS} runs after {WARMUP} warm-ups"]
    for label, nthreads in [("1 thread", 1), (f"default threads ({default_threads})", -1)]:
        cv2.setNumThreads(nthreads)
        for name, fn in [("goodFeaturesToTrack(2000,0.01,5,blockSize=5)", gftt),
                         ("cornerMinEigenVal(blockSize=5,ksize=3)", eig)]:
            med, mn = median_ms(fn)
            lines.append(f"{label:>22}  {name:<46} median {med:8.3f} ms  (min {mn:.3f} ms)")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    with open("/tmp/opencv_timing.txt", "w") as f:
        f.write(text)


if __name__ == "__main__":
    main()
