#!/usr/bin/env bash
# Regenerates the sample flights from code in this repository.
#   sim-v1.mcap     6 s of `cbl fly` (virtual time, corridor 15 of family 0, seed 0) with the
#                   v1 sample models, JPEG quality 75: a real simulated flight
#   synthetic.mcap  150 frames of flightlog::synthetic with drawn JPEG frames: the format's
#                   fixture, whose exact contents tests check
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"
cargo build --release -q
target="${CARGO_TARGET_DIR:-$root/target}"
"$target/release/cbl" fly --duration 6 --jpeg-quality 75 -o samples/flights/sim-v1.mcap
cargo run --release -q -p flightlog --example synthetic_flight -- samples/flights/synthetic.mcap 150
