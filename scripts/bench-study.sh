#!/usr/bin/env bash
# Study mode speed, side by side in one run: the same closed-loop flights flown by `cbl fly`
# recording every frame, by `cbl fly --no-images` (what scripts/study.sh runs: only the
# frames the pilot processes are rendered and JPEG-encoded, none is logged) on both cores (the
# next frame made on the second while the pilot works), and the same pinned to one core
# (taskset -c 0: nothing made ahead), alternating, medians of ROUNDS. All fly exactly the same
# decisions (tests/cli/fly.rs, flightloop/tests/flight.rs check it).
#   scripts/bench-study.sh [FLIGHTS] [ROUNDS]
# Needs a release build and scripts/setup.sh.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
cbl="$target/release/cbl"
flights="${1:-4}"; rounds="${2:-3}"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
models="$root/samples/models"
fly=(--angle-model "$models/angle_v2.onnx" --distance-model "$models/distance_v2.onnx"
     --config "$root/samples/configs/tuned.toml" --corridor-family 7 --duration 120 --json)
now() { date +%s.%N; }
run() { # run MODE: fly every flight once, print the wall time
  local t0; t0=$(now)
  for k in $(seq 0 $((flights - 1))); do
    ${pin:+taskset -c 0} "$cbl" fly "${fly[@]}" --corridor "$k" --seed "$k" "$@" -o "$work/f$k.mcap" > "$work/f$k.json"
  done
  echo "$(now) - $t0" | bc -l
}
full=(); lean=(); one=()
for _ in $(seq "$rounds"); do
  full+=("$(run)"); lean+=("$(run --no-images)"); one+=("$(pin=1 run --no-images)")
done
median() { printf '%s\n' "$@" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
f=$(median "${full[@]}"); l=$(median "${lean[@]}"); o=$(median "${one[@]}")
run --no-images > /dev/null
stats=$(cat "$work"/f*.json | "$root/.venv/bin/python" -c '
import json, sys
text = sys.stdin.read()
dec = json.JSONDecoder(); i = 0; frames = processed = 0; flight_s = 0.0
while i < len(text):
    while i < len(text) and text[i].isspace(): i += 1
    if i >= len(text): break
    d, i = dec.raw_decode(text, i)
    frames += d["frames"]; processed += d["processed"]; flight_s += d["duration_s"]
print(frames, processed, flight_s)')
read -r frames processed flight_s <<< "$stats"
printf 'flights: %s (family 7, corridors 0-%s, tuned.toml, v2), %s rounds, one process at a time\n' \
  "$flights" "$((flights - 1))" "$rounds"
printf '%s s of flight, %s frames, %s processed\n' "$flight_s" "$frames" "$processed"
printf '| mode | wall time | per processed frame | flight time / wall time |\n|---|---|---|---|\n'
printf '| cbl fly (every frame rendered, encoded, logged) | %.2f s | %.2f ms | %.1f× |\n' \
  "$f" "$(echo "$f * 1000 / $processed" | bc -l)" "$(echo "$flight_s / $f" | bc -l)"
printf '| cbl fly --no-images | %.2f s | %.2f ms | %.1f× |\n' \
  "$l" "$(echo "$l * 1000 / $processed" | bc -l)" "$(echo "$flight_s / $l" | bc -l)"
printf '| cbl fly --no-images, one core (taskset -c 0) | %.2f s | %.2f ms | %.1f× |\n' \
  "$o" "$(echo "$o * 1000 / $processed" | bc -l)" "$(echo "$flight_s / $o" | bc -l)"
printf 'no-images / full: %.2f×; two cores / one core: %.2f×\n' "$(echo "$l / $f" | bc -l)" "$(echo "$o / $l" | bc -l)"
