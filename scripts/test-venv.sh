#!/usr/bin/env bash
# What the tests need from PyPI: MuJoCo 3.17's C library (scripts/mujoco-lib.sh), and the virtual
# environment (target/test-venv): Cyclone DDS's Python binding and Zenoh's (the same 1.10 as the
# zenoh crate, for the rmw_zenoh peer, with xxhash for its GIDs), the ROS 2 test's peer (tests/edges/ros2.rs finds it there), numpy and pytest for the Python
# package, and example-robot-data's URDFs (its wheel carries the 69 robots and their meshes, the
# corpus tests/core/urdf.rs loads; installed without its CMake helpers, which it lists as
# dependencies). Needs python3 with venv, and PyPI. An environment this script already made with the
# same packages is kept (a stamp names them); otherwise it is made afresh.
set -euo pipefail
cd "$(dirname "$0")/.."
# MuJoCo's library for the `mujoco` feature's tests (target/mujoco; kept when already there).
scripts/mujoco-lib.sh
packages=("cyclonedds==11.0.1" "eclipse-zenoh==1.10.2" "xxhash==4.1.0" "numpy>=1.21" "pytest>=7")
corpus="example-robot-data==6.0.0"
venv=target/test-venv
stamp="$venv/bodyschema-packages"
want="$(python3 --version 2>&1) ${packages[*]} $corpus"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] \
  && "$venv/bin/python" -c 'import cyclonedds, zenoh, xxhash, numpy, pytest' 2>/dev/null; then
  echo "$venv is ready (${packages[*]})"
  exit 0
fi
python3 -m venv --clear "$venv"
"$venv/bin/python" -m pip install -q --disable-pip-version-check "${packages[@]}"
"$venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps "$corpus"
printf '%s' "$want" >"$stamp"
