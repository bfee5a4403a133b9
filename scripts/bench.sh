#!/usr/bin/env bash
# Every benchmark, one command: scripts/bench.sh [--quick]
# Each case prints its ratios measured side by side in the same run; BENCHMARKS.md lists the
# figures measured with it, the machine and the exact command of each case. --quick runs every
# case on smaller inputs (to check that they run, not for the figures).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
quick=0
[[ "${1:-}" == "--quick" ]] && quick=1
"$root/scripts/setup.sh"
cargo build --release --workspace --all-targets
target="${CARGO_TARGET_DIR:-$root/target}"
examples="$target/release/examples"
run_case() { printf '\n== %s\n$ %s\n' "$1" "${*:2}"; "${@:2}"; }
if ((quick)); then
  render=200 rec=(600 3) pilot=(60 3) engines=(8 2) replay=(10 3) analysis=(2 1 50) rerun=(20 2) study=(2 1) liveview=(4 1) mirror=(1) read=3000 wire=60 live=5 batch=(100 1000) cores=(2 1) process=(5 1)
else
  render=2000 rec=(3000 9) pilot=(200 7) engines=(40 11) replay=(20 7) analysis=(60 3 1000) rerun=(60 5) study=(4 3) liveview=(30 5) mirror=(5) read=36000 wire=300 live=30 batch=(1000 10000) cores=(8 3) process=(40 5)
fi
run_case "simulator: render fps, and render + JPEG" "$examples/render_bench" "$render"
run_case "recorder: enqueue µs per frame, writer vs bare mcap (with and without fsync)" \
  "$examples/recorder_bench" "${rec[@]}"
run_case "pilot: Pilot::step and Model::run vs bare ort (bench CNN)" "$examples/pilot_bench" "${pilot[@]}"
run_case "inference engines: ONNX Runtime (two ways) and the exact engine on each kernel path, time and output bits" \
  "$examples/engine_bench" "${engines[@]}"
if grep -q avx512f /proc/cpuinfo 2> /dev/null; then
  run_case "the exact engine's register block: a multiply and an add against a fused multiply-add (AVX-512)" \
    "$examples/fma_bench"
fi
run_case "replay vs real time and vs bare ort; the exact engine's replay vs its bare inference; controller-only decisions/s" \
  "$examples/replay_bench" "${replay[@]}"
run_case "analysis of a long flight vs a bare read; a fleet" "$examples/analysis_bench" "${analysis[@]}"
run_case "Rerun export: cbl rerun vs rerun mcap convert" "$root/scripts/bench-rerun-export.sh" "${rerun[@]}"
run_case "study mode: cbl fly --no-images vs a recorded flight" "$root/scripts/bench-study.sh" "${study[@]}"
run_case "live Rerun view: the loop's CPU and the pilot's time per frame, view off / streaming / no viewer" \
  "$root/.venv/bin/python" "$root/scripts/bench-live-view.py" "$target/release/cbl" "${liveview[@]}"
run_case "mirror-averaged estimates: each network's time and the loop's latency, off / on (v2, exact engine)" \
  "$root/scripts/bench-mirror.sh" "${mirror[@]}"
replay_flight="$(mktemp -d)"
# Flown with ONNX Runtime, so its replay runs ONNX Runtime like the Python loop it is timed against.
"$target/release/cbl" fly --engine onnxruntime --angle-model samples/models/angle_v1.onnx \
  --distance-model samples/models/distance_v1.onnx --duration "${process[0]}" --seed 1 \
  -o "$replay_flight/f.mcap" > /dev/null
run_case "replay as a user times it: a whole cbl replay vs a Python onnxruntime loop" \
  "$root/.venv/bin/python" "$root/scripts/bench-replay-process.py" "$target/release/cbl" \
  "$replay_flight/f.mcap" "${process[1]}"
rm -rf "$replay_flight"
run_case "batch runs: plan, rows, status, merge, ab at two sizes; the skip path" \
  "$examples/batch_bench" "${batch[@]}"
run_case "batch runs: two shards on two cores vs one after the other on one" \
  "$root/scripts/bench-batch-cores.sh" "${cores[@]}"
# DDS on the wire: inside a network namespace of its own when root (discovery cannot leave the
# machine); otherwise the bench keeps discovery on 127.0.0.1 itself.
if [[ $(id -u) -eq 0 ]] && command -v ip > /dev/null; then
  ns="cbl-bench-$$"
  ip netns add "$ns"; ip -n "$ns" link set lo up; ip -n "$ns" link set lo multicast on
  ip -n "$ns" route add 224.0.0.0/4 dev lo
  status=0
  run_case "ROS 2 wire: publish -> take latency and sustained rate (loopback, netns)" \
    ip netns exec "$ns" "$examples/wire_bench" "$wire" || status=$?
  ((status == 0)) && run_case "ROS 2 wire: Cyclone DDS and Fast DDS cameras to cbl fly, side by side (netns)" \
    ip netns exec "$ns" "$root/.venv/bin/python" "$root/scripts/bench-wire-vendors.py" \
    "$target/release/cbl" "$wire" || status=$?
  ((status == 0)) && run_case "live flight over ROS 2: the recorder's CPU share (netns)" \
    ip netns exec "$ns" "$root/.venv/bin/python" "$root/scripts/bench-live-cpu.py" \
    "$target/release/cbl" "$live" || status=$?
  ip netns del "$ns"
  ((status == 0)) || exit "$status"
else
  run_case "ROS 2 wire: publish -> take latency and sustained rate (loopback)" "$examples/wire_bench" "$wire"
  printf '\n== live flight over ROS 2: skipped (a network namespace needs root and iproute2)\n'
fi

printf '\n== reading a flight: flightlog vs the Python mcap reader (every message, raw)\n'
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
"$examples/synthetic_flight" "$work/flight.mcap" "$read" > /dev/null
printf '%s frames of flightlog::synthetic, %s\n' "$read" "$(du -h "$work/flight.mcap" | cut -f1)"
py='import sys, time
from mcap.reader import make_reader
t = time.perf_counter(); n = b = 0
with open(sys.argv[1], "rb") as f:
    for _, _, m in make_reader(f).iter_messages(log_time_order=False):
        n += 1; b += len(m.data)
print(f"{n} messages, {b} bytes, {time.perf_counter() - t:.3f} s")'
ours=() theirs=()
for _ in 1 2 3; do
  ours+=("$("$examples/read_all" "$work/flight.mcap" | awk '{print $5}')")
  theirs+=("$("$root/.venv/bin/python" -c "$py" "$work/flight.mcap" | awk '{print $5}')")
done
median() { printf '%s\n' "$@" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
o=$(median "${ours[@]}"); t=$(median "${theirs[@]}")
"$examples/read_all" "$work/flight.mcap"
printf 'flightlog %.3f s, Python mcap %.3f s (medians of 3): flightlog / Python %.2f×\n' \
  "$o" "$t" "$(echo "$o / $t" | bc -l)"
