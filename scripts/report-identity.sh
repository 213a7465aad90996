#!/usr/bin/env bash
# Runs every `bodyschema report` command with two binaries and diffs what they write, so a
# change that should only move code can be shown to leave every figure as it was.
#
#   scripts/report-identity.sh BEFORE_BIN AFTER_BIN OUT      both sides, then the diff
#   SIDE=before scripts/report-identity.sh BEFORE_BIN - OUT  one side only (SIDE=after: AFTER_BIN)
#   SIDE=diff scripts/report-identity.sh - - OUT             the diff of OUT/before and OUT/after
#   ONLY="chain pose" ...                                    a subset of the commands
#
# Run from the repository root (the world reports read examples/worlds/*.toml). Each command
# writes into the same staging path on both sides, because the reports record their command
# line (with --out); the staging folder is then moved to OUT/before or OUT/after.
# scripts/report-diff.py names what differs per file (CSV and table columns, JSON keys, lines);
# wall-clock figures (µs, seconds, × real time, throughput) are expected to differ, and the
# exit status is 1 when anything else does.
set -euo pipefail
before=${1:?BEFORE_BIN}
after=${2:?AFTER_BIN}
out=${3:?OUT}
side=${SIDE:-both}
mkdir -p "$out"
out=$(cd "$out" && pwd)
# One staging path whatever OUT is, so sides written into different OUTs compare too.
stage=${STAGE:-/tmp/report-identity-stage}

# name|arguments after `report`
commands=(
  "chain|chain --quick"
  "real|real --quick"
  "table1-icub|table1 --quick"
  "table1-tx90l|table1 --robot staubli-tx90l --quick"
  "table2-icub|table2 --quick"
  "table3-icub|table3 --quick --targets 100"
  "table3-tx90l|table3 --robot staubli-tx90l --schema reports/schema-staubli-tx90l/best.safetensors --quick --targets 100"
  "align|align --quick"
  "obstacles|obstacles --quick"
  "two-robots|two-robots --quick --targets 50"
  "planner|planner --quick --targets 50"
  "pose|pose --quick --targets 50"
  "world|world --quick --targets 5"
  "world-recovery|world-recovery --quick"
  "world-assembly|world-assembly --quick --targets 4"
)

run_side() {
  local bin=$1 dest=$2
  bin=$(realpath "$bin")
  mkdir -p "$dest"
  for c in "${commands[@]}"; do
    local name=${c%%|*} args=${c#*|}
    if [[ -n ${ONLY:-} && " $ONLY " != *" $name "* ]]; then continue; fi
    rm -rf "$stage" "$dest/$name"
    mkdir -p "$stage"
    local t0=$SECONDS
    # shellcheck disable=SC2086
    if ! nice -n 10 "$bin" report $args --out "$stage" >"$stage/.stdout" 2>"$stage/.stderr"; then
      echo "$name: FAILED (see $dest/$name/.stderr)"
    fi
    mv "$stage" "$dest/$name"
    echo "$name: $((SECONDS - t0)) s ($dest/$name)"
  done
}

diff_sides() {
  local bad=0
  for c in "${commands[@]}"; do
    local name=${c%%|*}
    if [[ -n ${ONLY:-} && " $ONLY " != *" $name "* ]]; then continue; fi
    echo "== $name"
    python3 "$(dirname "$0")/report-diff.py" "$out/before/$name" "$out/after/$name" || bad=1
  done
  return $bad
}

case $side in
  before) run_side "$before" "$out/before" ;;
  after) run_side "$after" "$out/after" ;;
  diff) diff_sides ;;
  both) run_side "$before" "$out/before"; run_side "$after" "$out/after"; diff_sides ;;
  *) echo "SIDE=$side: before, after, diff or both" >&2; exit 2 ;;
esac
