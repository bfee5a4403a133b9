#!/usr/bin/env bash
# The cost of mirror-averaged estimates ([estimates] mirror_average, samples/configs/smooth.toml):
# the same 10 s simulator flight (v2 networks, measured time: the pilot's stages on this
# machine's clock, one thread) with smooth.toml as shipped and with mirror averaging off, in
# alternating rounds so both see the same machine state. Prints the medians over the rounds of
# each network stage's p50 and the ratio.
#   scripts/bench-mirror.sh [ROUNDS] [ENGINE]     (defaults: 5, exact)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
rounds="${1:-5}" engine="${2:-exact}"
cbl="${CARGO_TARGET_DIR:-$root/target}/release/cbl"
models="$root/samples/models"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
sed 's/^mirror_average = true/mirror_average = false/' "$root/samples/configs/smooth.toml" \
  > "$dir/plain.toml"
cp "$root/samples/configs/smooth.toml" "$dir/mirror.toml"
# One flight first, not counted: the models' files and the binary in the page cache.
"$cbl" fly --time-mode measured --engine "$engine" --duration 2 --config "$dir/mirror.toml" \
  --angle-model "$models/angle_v2.onnx" --distance-model "$models/distance_v2.onnx" \
  -o "$dir/warm-up.mcap" > /dev/null
for ((r = 0; r < rounds; r++)); do
  for variant in plain mirror; do
    "$cbl" fly --time-mode measured --engine "$engine" --duration 10 --corridor 5 \
      --corridor-family 7 --seed 5 --wind 0.3 --config "$dir/$variant.toml" \
      --angle-model "$models/angle_v2.onnx" --distance-model "$models/distance_v2.onnx" \
      -o "$dir/$variant-$r.mcap" > /dev/null
    "$cbl" analyze "$dir/$variant-$r.mcap" --json > "$dir/$variant-$r.json"
  done
done
python3 - "$dir" "$rounds" "$engine" << 'PY'
import json, statistics, sys
d, rounds, engine = sys.argv[1], int(sys.argv[2]), sys.argv[3]
def stage(variant, name):
    values = []
    for r in range(rounds):
        flight = json.load(open(f"{d}/{variant}-{r}.json"))["flights"][0]
        values.append(flight["latency"][name]["p50_ms"])
    return statistics.median(values)
print(f"mirror averaging, v2 networks, engine {engine}, {rounds} alternating rounds (median of p50):")
for name in ["angle", "distance", "end_to_end"]:
    plain, mirror = stage("plain", name), stage("mirror", name)
    print(f"  {name:11} off {plain:7.2f} ms   on {mirror:7.2f} ms   {mirror / plain:5.2f}x")
PY
