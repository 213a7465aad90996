#!/usr/bin/env bash
# The Python package's tests: `pip install .` into target/test-venv (made by
# scripts/test-venv.sh), then its pytest suite. Run after `cargo test --release`, whose
# compiled library the build reuses.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
target/test-venv/bin/python -m pip install -q --disable-pip-version-check .
echo "pip install . took $(( $(date +%s) - start )) s"
target/test-venv/bin/python -m pytest -q
