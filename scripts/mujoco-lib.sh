#!/usr/bin/env bash
# MuJoCo 3.17.0's C library for the `mujoco` feature, from PyPI's wheel (no other download):
# target/mujoco/lib holds libmujoco.so (what the build links) and its soname (what the binaries
# load, through their rpath). .cargo/config.toml points MUJOCO_DYNAMIC_LINK_DIR there.
# A folder this script already made for the same version is kept.
set -euo pipefail
cd "$(dirname "$0")/.."
version=3.17.0
dir=target/mujoco
lib="$dir/wheel/mujoco/libmujoco.so.$version"
if [ -f "$lib" ] && [ -L "$dir/lib/libmujoco.so" ] && [ -f "$dir/lib/libmujoco.so.$version" ]; then
  echo "$dir is ready (mujoco $version)"
  exit 0
fi
rm -rf "$dir"
mkdir -p "$dir/lib"
python3 -m pip install -q --disable-pip-version-check --no-deps --target "$dir/wheel" "mujoco==$version"
ln -s "../wheel/mujoco/libmujoco.so.$version" "$dir/lib/libmujoco.so.$version"
ln -s "libmujoco.so.$version" "$dir/lib/libmujoco.so"
echo "$dir is ready (mujoco $version)"
