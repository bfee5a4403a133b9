#!/usr/bin/env bash
# Regenerates the sample flights from code in this repository.
#   synthetic.mcap  150 frames of flightlog::synthetic with rendered JPEG frames: a stand-in
#                   for a simulated flight until `cbl fly` exists (issue 6).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"
cargo run --release -q -p flightlog --example synthetic_flight -- samples/flights/synthetic.mcap 150
