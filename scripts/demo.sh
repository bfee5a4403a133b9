#!/usr/bin/env bash
# The main job, end to end, on a fresh machine (README). What exists so far:
#   1. a flight log: the synthetic sample flight written by flightlog (stand-in for `cbl fly`)
#   2. cbl info: what it holds
#   3. a crash: the log cut at 60 %, read anyway, and `cbl recover`ed into a complete file
#   4. a Rerun recording of the flight (through Rerun's own MCAP importer for now)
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

step "1. record a flight (synthetic sample until the simulator flies: issues 3, 6)"
cargo run --release -q -p flightlog --example synthetic_flight -- "$out/flight.mcap" 300

step "2. cbl info $out/flight.mcap"
"$cbl" info "$out/flight.mcap"

step "3. a crash: keep the first 60 % of the file, read it, recover it"
size=$(stat -c %s "$out/flight.mcap")
head -c $((size * 6 / 10)) "$out/flight.mcap" > "$out/crashed.mcap"
"$cbl" info "$out/crashed.mcap" > /dev/null || [[ $? -eq 3 ]]
"$cbl" recover "$out/crashed.mcap" -o "$out/recovered.mcap" || [[ $? -eq 3 ]]
"$cbl" info "$out/recovered.mcap" | head -4

step "4. Rerun recording: $out/flight.rrd"
CI=1 "$root/.venv/bin/rerun" mcap convert "$out/flight.mcap" -o "$out/flight.rrd" 2>/dev/null
CI=1 "$root/.venv/bin/rerun" rrd verify "$out/flight.rrd"
echo "open it with: $root/.venv/bin/rerun $out/flight.rrd"
