#!/usr/bin/env bash
# The sample flights, from code in this repository: samples/flights/generate.sh [OUT_DIR]
# (default: samples/flights). CBL names the cbl binary (default: the release build).
#   clean.mcap      8 s, v2 models, samples/configs/tuned.toml, wind 0.1 m/s: a clean flight
#   windy.mcap      the same corridor and seed in a 0.4 m/s wind: twice the roll decisions
#   crash.mcap      v1 models, the paper's configuration, wind 0.2 m/s, a 1.7 m wide corridor:
#                   the lateral swing grows until the left wall at 8.0 s (docs/flight-quality.md)
#   synthetic.mcap  150 frames of flightlog::synthetic with drawn JPEG frames: the format's
#                   fixture, whose exact contents tests check
#   sim-v1.mcap     kept as it was recorded by an earlier toolkit (before the cbl.sim record and
#                   the tilt vehicle model): 6 s of `cbl fly` with the v1 models; tests use it
#                   as a flight of the older format, so it is not regenerated
# All three simulated flights fly in virtual time on corridors of family 7, JPEG quality 50 to
# stay small. clean and windy have frames encoded by libjpeg-turbo (the default since issue 23);
# crash keeps the `image` crate's encoder of the earlier toolkits (`--jpeg-encoder image`): its
# crash is the one docs/flight-quality.md describes, and other frames fly it elsewhere. tests/cli/samples.rs regenerates them and checks every message and every metadata
# record but `cbl.recorder` (which names the toolkit revision that wrote the file) against the
# committed files.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
out="${1:-$root/samples/flights}"
target="${CARGO_TARGET_DIR:-$root/target}"
if [[ -z "${CBL:-}" ]]; then
  (cd "$root" && cargo build --release -q --workspace --all-targets)
  CBL="$target/release/cbl"
fi
models="$root/samples/models"
v1=(--angle-model "$models/angle_v1.onnx" --distance-model "$models/distance_v1.onnx")
v2=(--angle-model "$models/angle_v2.onnx" --distance-model "$models/distance_v2.onnx")
sim=(--corridor-family 7 --jpeg-quality 50)
mkdir -p "$out"
"$CBL" fly "${sim[@]}" "${v2[@]}" --config "$root/samples/configs/tuned.toml" \
  --corridor 3 --seed 3 --wind 0.1 --duration 8 -o "$out/clean.mcap" > /dev/null
"$CBL" fly "${sim[@]}" "${v2[@]}" --config "$root/samples/configs/tuned.toml" \
  --corridor 3 --seed 3 --wind 0.4 --duration 8 -o "$out/windy.mcap" > /dev/null
"$CBL" fly "${sim[@]}" "${v1[@]}" --config "$root/samples/configs/paper.toml" --jpeg-encoder image \
  --corridor 14 --seed 14 --wind 0.2 --duration 12 -o "$out/crash.mcap" > /dev/null
if [[ "$out" == "$root/samples/flights" ]]; then
  "$target/release/examples/synthetic_flight" "$root/samples/flights/synthetic.mcap" 150
fi
