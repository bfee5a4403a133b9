#!/usr/bin/env bash
# The main job, end to end, on a fresh machine (README). Outputs go to out/demo/.
#   1. the simulator: frames with their exact labels, and the held-out test split of the
#      simulated NITRCorrV1-style dataset
#   2. fly: the simulator closed loop with the v1 sample models, recorded to MCAP
#   3. replay: the v1 flight through its own models (it says it reproduces the flight bit for
#      bit: the exact engine gives the same estimates on every CPU), through the v2 models
#      (open loop, frame for frame), through
#      Algorithm 1 alone with a narrower δθ, and re-flown closed loop with the v2 models and
#      samples/configs/smooth.toml
#   4. analysis: the v1 flight, its replay and its re-fly (time near the CBL, corrections,
#      latency, accuracy, failure windows); v1 against v2 frame for frame (cbl compare); a
#      threshold sweep on the recorded estimates (cbl sweep); the frame table as Parquet
#      and many flights: the paper's controller, samples/configs/tuned.toml and
#      samples/configs/smooth.toml on 8 corridors the models never saw (scripts/study.sh,
#      cbl fleet), with what smooth.toml changes against tuned.toml
#   5. cbl info; model accuracy of v1 and v2 on the test corridors (cbl eval); the frames where
#      v1 erred mined into a labelled set (cbl mine), v1 and v2 evaluated on them
#   6. a crash: the v1 log cut at 60 %, read anyway, and cbl recover'ed into a complete file
#   7. the Rerun timeline of the v1 flight and its v2 replay (cbl rerun), plots (cbl analyze
#      --plot) and the HTML report of the v1 flight against its v2 re-fly (cbl report)
#   9. a live flight over ROS 2 when the machine allows it (root and iproute2: DDS runs in a
#      network namespace of its own, so discovery never leaves the machine): the simulator
#      served as a ROS 2 drone, flown by cbl fly --source ros2: with the v2 models and
#      samples/configs/smooth.toml, with a shadow running angle_v3 beside it; analysed, and the
#      shadow compared with what flew
# The build comes in two parts, so that a fresh clone shows its first frames early: first cbl
# without default features (the simulator, the pilot, fly and replay: no polars, no Rerun SDK),
# which steps 1-3 run, while the Python tools install; then the whole of cbl for the rest. On
# a warm target directory both builds take a second.
# CBL_DEMO_OUT changes the output directory; CBL_DEMO_QUICK=1 shortens the flights (the demo
# test, tests/interop/test_demo.py).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
target="${CARGO_TARGET_DIR:-$root/target}"
models="$root/samples/models"
out="${CBL_DEMO_OUT:-$root/out/demo}"
mkdir -p "$out"
seconds=40 corridors=8
if [[ "${CBL_DEMO_QUICK:-0}" == 1 ]]; then seconds=10 corridors=2; fi

step() { printf '\n== %s\n' "$*"; }
started=$SECONDS
elapsed() { printf '%d min %02d s' $(((SECONDS - started) / 60)) $(((SECONDS - started) % 60)); }

"$root/scripts/setup.sh" --build-tools
# The Python tools (steps 4d and 7) and ONNX Runtime install while the first part builds.
"$root/scripts/setup.sh" > "$out/setup.log" 2>&1 &
setup=$!
trap 'kill "$setup" 2> /dev/null || true' EXIT
step "0. building cbl's recorder and pilot (cargo build --release --no-default-features): no polars, no Rerun SDK yet"
cargo build --release --workspace --bin cbl --no-default-features
# A copy: the second build puts the whole cbl in its place.
cp "$target/release/cbl" "$target/release/cbl-lite.part"
mv "$target/release/cbl-lite.part" "$target/release/cbl-lite"
cbl="$target/release/cbl-lite"
echo "built in $(elapsed)"

step "1. the simulator: frames with exact labels, and the test corridors of the dataset"
"$cbl" sim frame --y 0.4 --yaw -8deg --overlay -o "$out/frame-left-turned-right.png"
"$cbl" sim frame --corridor 5 -o "$out/frame-centre.jpg"
rm -rf "$out/dataset"
"$cbl" sim dataset --out "$out/dataset" --translation-train 0 --rotation-train 0

step "2. fly corridor 15 with the v1 models (virtual time, $seconds s)"
"$cbl" fly --duration "$seconds" -o "$out/flight-v1.mcap"

step "3. replay the v1 flight: through its own models (reproduced bit for bit, on any CPU), through the v2 models, with δθ = 3°, and re-flown with v2 and smooth.toml"
"$cbl" replay "$out/flight-v1.mcap" -o "$out/flight-v1.replay-v1.mcap" | grep -E "reproduces|platform"
v2=(--angle-model "$models/angle_v2.onnx" --distance-model "$models/distance_v2.onnx")
"$cbl" replay "$out/flight-v1.mcap" "${v2[@]}" -o "$out/flight-v1.replay-v2.mcap"
"$cbl" replay "$out/flight-v1.mcap" --reuse-estimates --set delta_theta_deg=3 \
  -o "$out/flight-v1.dtheta3.mcap"
"$cbl" refly "$out/flight-v1.mcap" "${v2[@]}" --config "$root/samples/configs/smooth.toml" \
  -o "$out/flight-v1.refly-v2.mcap"

step "3b. building the rest of cbl (cargo build --release): polars for the analysis, the Rerun SDK"
cargo build --release --workspace --bin cbl
cbl="$target/release/cbl"
if ! wait "$setup"; then
  cat "$out/setup.log" >&2
  echo "demo: scripts/setup.sh failed (above)" >&2
  exit 1
fi
trap - EXIT
echo "built in $(elapsed) since the start"

step "4. analysis: the v1 flight, its replay through v2 and its re-fly with v2 and smooth.toml"
"$cbl" analyze "$out/flight-v1.mcap" "$out/flight-v1.replay-v2.mcap" "$out/flight-v1.refly-v2.mcap"
step "4b. v1 against v2 on the same frames, and the v1 flight against its v2 + smooth.toml re-fly"
"$cbl" compare "$out/flight-v1.mcap" "$out/flight-v1.replay-v2.mcap"
"$cbl" compare "$out/flight-v1.mcap" "$out/flight-v1.refly-v2.mcap" | tail -n 4
step "4c. which δθ and δd would have corrected least on this flight (controller-only sweep)"
"$cbl" sweep "$out/flight-v1.mcap" --grid delta_theta_deg=2:8:1 --grid delta_d=0.03,0.05,0.08 \
  --sort corrections_per_min --ascending --top 8 -o "$out/sweep.csv"
"$cbl" table "$out/flight-v1.mcap" -o "$out/frames-v1.parquet"

step "4d. many flights: the paper's Algorithm 1, samples/configs/tuned.toml and samples/configs/smooth.toml, v2 models, $corridors unseen corridors, wind 0.3 m/s (docs/flight-quality.md has the 100-corridor studies)"
for config in paper tuned smooth; do
  "$root/scripts/study.sh" --out "$out/study/$config" --models v2 --family 7 --corridors "$corridors" \
    --wind 0.3 --duration 60 --config "$root/samples/configs/$config.toml" | grep "flights in"
done
"$cbl" fleet "$out/study/paper" "$out/study/tuned" "$out/study/smooth" --groups "$out/study/groups.csv"
echo "what smooth.toml changes against tuned.toml (the demo's live flight and the README's drones fly smooth.toml):"
"$root/.venv/bin/python" - "$root/samples/configs/tuned.toml" "$root/samples/configs/smooth.toml" <<'PY'
import sys, tomllib
def flat(path):
    def walk(table, prefix=""):
        for key, value in table.items():
            if isinstance(value, dict):
                yield from walk(value, f"{prefix}{key}.")
            else:
                yield f"{prefix}{key}", value
    return dict(walk(tomllib.load(open(path, "rb"))))
a, b = flat(sys.argv[1]), flat(sys.argv[2])
for key in sorted(a.keys() | b.keys()):
    if a.get(key) != b.get(key):
        show = lambda v: "(default)" if v is None else str(v).lower() if isinstance(v, bool) else str(v)
        print(f"  {key:32} {show(a.get(key)):>10} -> {show(b.get(key))}")
PY

step "5. what was recorded, and how accurate each model is on the 21 test corridors"
"$cbl" info "$out/flight-v1.mcap"
"$cbl" eval --dataset "$out/dataset" \
  --angle-model "$models/angle_v1.onnx" --distance-model "$models/distance_v1.onnx" "${v2[@]}"

step "5b. the data flywheel: the frames where v1 erred, mined into a labelled set, and v1 and v2 on them"
rm -rf "$out/mined"
"$cbl" mine "$out/flight-v1.mcap" --where "abs(theta_err_deg) > 3 or theta_wrong_side" --context 0.2 \
  -o "$out/mined"
if (($(wc -l < "$out/mined/translation/train/labels.csv") > 1)); then
  "$cbl" eval --dataset "$out/mined" --split train --angle-model "$models/angle_v1.onnx" \
    --angle-model "$models/angle_v2.onnx"
fi
echo "(retraining on such a set, and proving it by batch A/B: scripts/flywheel.sh, docs/flywheel.md)"

step "6. a crash: keep the first 60 % of the v1 log, read it, recover it"
size=$(stat -c %s "$out/flight-v1.mcap")
head -c $((size * 6 / 10)) "$out/flight-v1.mcap" > "$out/crashed.mcap"
"$cbl" info "$out/crashed.mcap" > /dev/null || [[ $? -eq 3 ]]
"$cbl" recover "$out/crashed.mcap" -o "$out/recovered.mcap" || [[ $? -eq 3 ]]
"$cbl" info "$out/recovered.mcap" > "$out/recovered-info.txt"
head -n 4 "$out/recovered-info.txt"

step "7. Rerun timeline: v1 and its v2 replay on the same frames, failures marked"
"$cbl" rerun "$out/flight-v1.mcap" "$out/flight-v1.replay-v2.mcap" --save "$out/flight-v1.rrd"
CI=1 "$root/.venv/bin/rerun" rrd verify "$out/flight-v1.rrd"

step "8. plots and the HTML report: the v1 flight against its re-fly with the v2 models and smooth.toml"
rm -rf "$out/plots"
"$cbl" analyze "$out/flight-v1.mcap" "$out/flight-v1.refly-v2.mcap" --plot "$out/plots" > /dev/null
"$cbl" compare "$out/flight-v1.mcap" "$out/flight-v1.refly-v2.mcap" --plot "$out/plots" > /dev/null
"$cbl" report "$out/flight-v1.mcap" "$out/flight-v1.refly-v2.mcap" -o "$out/report.html"

step "9. a live flight over ROS 2: cbl sim serve flown by cbl fly --source ros2: (v2, smooth.toml), an angle_v3 shadow beside it"
if [[ $(id -u) -eq 0 ]] && command -v ip > /dev/null; then
  ns="cbl-demo-$$"
  ip netns add "$ns"
  trap 'ip netns del "$ns" 2> /dev/null || true' EXIT
  ip -n "$ns" link set lo up; ip -n "$ns" link set lo multicast on
  ip -n "$ns" route add 224.0.0.0/4 dev lo
  live=(--source ros2:/camera/image_raw/compressed --duration "$seconds"
        --config "$root/samples/configs/smooth.toml")
  v3=(--angle-model "$models/angle_v3.onnx" --distance-model "$models/distance_v2.onnx")
  rm -f "$out/live.mcap" "$out/live-shadow-v3.mcap"
  ip netns exec "$ns" "$cbl" sim serve --corridor 3 --duration $((seconds + 10)) &
  served=$!
  ip netns exec "$ns" "$cbl" fly "${live[@]}" --shadow "${v3[@]}" -o "$out/live-shadow-v3.mcap" \
    > "$out/live-shadow-v3.txt" &
  shadow=$!
  ip netns exec "$ns" "$cbl" fly "${live[@]}" "${v2[@]}" -o "$out/live.mcap" || [[ $? -eq 3 ]]
  wait "$shadow" || [[ $? -eq 3 ]]
  wait "$served"
  ip netns del "$ns"; trap - EXIT
  cat "$out/live-shadow-v3.txt"
  # Through a file: `head` on a pipe would cut cbl off with SIGPIPE.
  "$cbl" analyze "$out/live.mcap" > "$out/live-analysis.txt"
  head -n 12 "$out/live-analysis.txt"
  "$cbl" compare "$out/live-shadow-v3.mcap" | grep -E "^  (commands|divergence|shadow) "
else
  echo "skipped: a network namespace for DDS needs root and iproute2 (ip)"
fi

step "done in $(elapsed): what was written"
ls -1 "$out" | sed "s|^|  $out/|"
echo "open the timeline with: $root/.venv/bin/rerun $out/flight-v1.rrd"
echo "open the report with:   a browser on file://$out/report.html"
