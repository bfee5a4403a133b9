#!/usr/bin/env bash
# A live flight over ROS 2 against the simulator, for docs/flight-quality.md: `cbl sim serve`
# (corridor 5 of family 7, seed 5, wind 0.3 m/s: none of them used for tuning) flown by
# `cbl fly --source ros2:` with the v2 networks, measured time on this machine's clock, inside
# a network namespace of its own (DDS discovery never leaves it; needs root and iproute2).
#   scripts/live-flight.sh OUT.mcap [CONFIG.toml] [-- more cbl fly options]
# Prints the analysis of the flight (cbl analyze) and its decision rate.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:?usage: live-flight.sh OUT.mcap [CONFIG.toml] [-- cbl fly options]}"
shift
config="$root/samples/configs/smooth.toml"
if [[ $# -gt 0 && "$1" != "--" ]]; then config="$1"; shift; fi
[[ "${1:-}" == "--" ]] && shift
cbl="${CARGO_TARGET_DIR:-$root/target}/release/cbl"
models="$root/samples/models"
ns="cbl-live-$$"
ip netns add "$ns"
trap 'ip netns del "$ns" 2> /dev/null || true' EXIT
ip -n "$ns" link set lo up
ip -n "$ns" link set lo multicast on
ip -n "$ns" route add 224.0.0.0/4 dev lo
rm -f "$out"
ip netns exec "$ns" "$cbl" sim serve --corridor 5 --corridor-family 7 --seed 5 --wind 0.3 \
  --duration 90 > /dev/null &
served=$!
ip netns exec "$ns" "$cbl" fly --source ros2:/camera/image_raw/compressed --duration 80 \
  --angle-model "$models/angle_v2.onnx" --distance-model "$models/distance_v2.onnx" \
  --config "$config" "$@" -o "$out" > /dev/null || [[ $? -eq 3 ]]
kill "$served" 2> /dev/null || true
wait "$served" 2> /dev/null || true
"$cbl" analyze "$out"
