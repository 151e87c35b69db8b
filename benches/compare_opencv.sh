#!/usr/bin/env bash
# Times OpenCV's goodFeaturesToTrack and aerograsp's CPU corners on the same 640x480 image in one
# run, so that the two numbers can be compared as a ratio. Needs the oracle venv
# (python3 -m venv .venv && .venv/bin/pip install opencv-python-headless numpy).
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python tests/data/corners/time_opencv.py
cargo bench --bench stereo -- 'shi_tomasi/cpu' 2>&1 | grep -E 'shi_tomasi|time:'
.venv/bin/python tests/data/corners/time_opencv.py | grep '1 thread'
