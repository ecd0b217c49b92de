#!/bin/bash
# The load ripple of a shaken box: runs of the DEM twin (150 s at 117 deg, 90 rpm, the box topped up to 80
# billets) with box vibrations across the catalogue's range (0.5-2 mm, 10-30 Hz) and without, then
# `canetwin calibrate --box-ripple` reads each one's pressure line at the box's frequency, turns it into a
# force on the bars through the drive's response and writes the fitted ripple into the surrogate file.
# About 3-4 min per run on 2 threads; runs already in OUT_DIR are kept.
# Usage: tools/box-ripple/run.sh [OUT_DIR] [SURROGATE_FILE]   (defaults runs/boxripple, config/surrogate.toml)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/boxripple}
surrogate=${2:-config/surrogate.toml}
# overlay (tools/box-ripple/overlays/NAME.toml, or none) and seed
runs=("none 21" "none 22" "bv15_20 21" "bv15_20 22" "bv15_20 23" "bv05_20 21" "bv20_10 21" "bv10_30 21" "bv20_30 21" "bv20_30 22")
cargo build --release -q -p canetwin-cli
mkdir -p "$out"
dirs=()
for r in "${runs[@]}"; do
  set -- $r
  dir="$out/$1-s$2"
  dirs+=("$dir")
  [ -f "$dir/trial.toml" ] && continue
  overlay=()
  [ "$1" != none ] && overlay=(--overlay "tools/box-ripple/overlays/$1.toml")
  ./target/release/canetwin twin --fidelity dem --angle 117 --setpoint 90 --duration 150 --feed-level 80 \
    --seed "$2" "${overlay[@]}" --quiet --trial-out "$dir"
done
./target/release/canetwin calibrate --out "$surrogate" --box-ripple "${dirs[@]}"
