#!/usr/bin/env bash
# The tests, as the README gives them: the Rust suites (`cargo test --release`, the ROS 2 node
# against Cyclone DDS among them), then the Python package built by `pip install .` into a fresh
# virtual environment and its pytest suite. Needs python3 with venv; PyPI for the venv's packages.
set -euo pipefail
cd "$(dirname "$0")/.."

venv=target/test-venv
python3 -m venv --clear "$venv"
"$venv/bin/python" -m pip install -q --disable-pip-version-check \
  "cyclonedds==11.0.1" "numpy>=1.21" "pytest>=7"

BODYSCHEMA_PYTHON="$PWD/$venv/bin/python" cargo test --release

start=$(date +%s)
"$venv/bin/python" -m pip install -q --disable-pip-version-check .
echo "pip install . took $(( $(date +%s) - start )) s"
"$venv/bin/python" -m pytest -q
