#!/bin/bash
# The DEM truths of spec/diagnosis.md: each fill-related mechanism once in the DEM twin (150 s at 117 deg,
# 90 rpm, the box topped up to 80 billets, seed 21), diagnosed with the surrogate like a measured trial.
# With each, the angle-of-repose test of its billets (tools/dem-truth/add-repose.sh). About 4.5 min per
# run on 2 threads, plus the repose tests'. Usage: tools/dem-truth/run.sh [OUT_DIR] [MECHANISM ...]
# (MECHANISM: an overlay's name in tools/dem-truth/overlays, default all). Prints one line per run.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/demtruth}
shift || true
mechs=("$@")
if [ ${#mechs[@]} -eq 0 ]; then
  mechs=(none chain_vibration chain_vibration_07 box_vibration defective_rake_bar billet_shape material_parameters)
fi
cargo build --release -q -p canetwin-cli
mkdir -p "$out"
for m in "${mechs[@]}"; do
  overlay=tools/dem-truth/overlays/$m.toml
  [ -f "$overlay" ] || { echo "no overlay $overlay" >&2; exit 2; }
  ./target/release/canetwin twin --fidelity dem --angle 117 --setpoint 90 --duration 150 --feed-level 80 \
    --seed 21 --overlay "$overlay" --quiet --trial-out "$out/$m"
  tools/dem-truth/add-repose.sh "$out" "$m"
  echo "$m: $(./target/release/canetwin diagnose --trial "$out/$m" --quiet --out "$out/$m-diagnosis" | tr '\n' ' ')"
done
