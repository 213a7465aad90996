#!/usr/bin/env bash
# A fresh virtual environment for the tests (target/test-venv): Cyclone DDS's Python binding,
# the ROS 2 test's peer (tests/ros2.rs finds it there), and numpy and pytest for the Python
# package. Needs python3 with venv, and PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv --clear target/test-venv
target/test-venv/bin/python -m pip install -q --disable-pip-version-check \
  "cyclonedds==11.0.1" "numpy>=1.21" "pytest>=7"
