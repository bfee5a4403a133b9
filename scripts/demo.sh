#!/usr/bin/env bash
# The main job, end to end, on a fresh machine (README). What exists so far:
#   1. the simulator: a frame with its exact labels, and a small labelled dataset
#   2. the pilot on simulated frames (tiny test models until the sample models exist)
#   3. a flight log: the synthetic sample flight written by flightlog (stand-in for `cbl fly`)
#   4. cbl info: what it holds
#   5. a crash: the log cut at 60 %, read anyway, and `cbl recover`ed into a complete file
#   6. a Rerun recording of the flight (through Rerun's own MCAP importer for now)
# Outputs go to out/demo/.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
"$root/scripts/setup.sh"
target="${CARGO_TARGET_DIR:-$root/target}"
cargo build --release --workspace --all-targets
cbl="$target/release/cbl"
out="$root/out/demo"
mkdir -p "$out"

step() { printf '\n== %s\n' "$*"; }

step "1. the simulator: frames with exact labels, and a labelled dataset"
"$cbl" sim frame --y 0.4 --yaw -8deg --overlay -o "$out/frame-left-turned-right.png"
"$cbl" sim frame --corridor 5 -o "$out/frame-centre.jpg"
rm -rf "$out/dataset"
"$cbl" sim dataset --out "$out/dataset" --corridors 10 --test-corridors 3 \
  --translation-train 900 --translation-test 90 --rotation-train 450 --rotation-test 45

step "2. the pilot on simulated frames (tiny linear test models: numbers, not a good pilot)"
models="$root/pilot/tests/fixtures"
mapfile -t test_images < <(find "$out/dataset/translation/test/images" -name '*.jpg' | sort | head -n 6)
"$cbl" predict --angle-model "$models/angle_tiny.onnx" --distance-model "$models/distance_tiny.onnx" \
  "$out/frame-centre.jpg" "${test_images[@]}"

step "3. record a flight (synthetic sample until the simulator flies with the pilot: issue 6)"
cargo run --release -q -p flightlog --example synthetic_flight -- "$out/flight.mcap" 300

step "4. cbl info $out/flight.mcap"
"$cbl" info "$out/flight.mcap"

step "5. a crash: keep the first 60 % of the file, read it, recover it"
size=$(stat -c %s "$out/flight.mcap")
head -c $((size * 6 / 10)) "$out/flight.mcap" > "$out/crashed.mcap"
"$cbl" info "$out/crashed.mcap" > /dev/null || [[ $? -eq 3 ]]
"$cbl" recover "$out/crashed.mcap" -o "$out/recovered.mcap" || [[ $? -eq 3 ]]
"$cbl" info "$out/recovered.mcap" > "$out/recovered-info.txt"
head -n 4 "$out/recovered-info.txt"

step "6. Rerun recording: $out/flight.rrd"
CI=1 "$root/.venv/bin/rerun" mcap convert "$out/flight.mcap" -o "$out/flight.rrd" 2>/dev/null
CI=1 "$root/.venv/bin/rerun" rrd verify "$out/flight.rrd"
echo "open it with: $root/.venv/bin/rerun $out/flight.rrd"
