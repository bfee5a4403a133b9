#!/usr/bin/env bash
# Batch shards on two cores against one, side by side in one run: a run of FLIGHTS recorded
# flights × the v2 models (replay), 2 shards, run one after the other and then at once (two
# processes, as two array tasks on one node), each from a clean run directory, with index-mod-N
# shards and with size-balanced ones (--balance size); medians of ROUNDS. The flights differ in
# length (some crash early): index mod N leaves one shard with more frames. Every mode gives
# the same rows (tests/cli/batch.rs checks that sharding changes nothing).
#   scripts/bench-batch-cores.sh [FLIGHTS] [ROUNDS]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
cbl="$target/release/cbl"
flights="${1:-8}"; rounds="${2:-3}"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
mkdir -p "$work/flights"
for k in $(seq 1 "$flights"); do
  "$cbl" fly --corridor "$k" --duration 20 -o "$work/flights/c$k.mcap" > /dev/null
done
cat > "$work/v.toml" <<TOML
[[variant]]
name = "v2"
angle_model = "$root/samples/models/angle_v2.onnx"
distance_model = "$root/samples/models/distance_v2.onnx"
TOML
now() { date +%s.%N; }
balance=index
fresh() { rm -rf "$work/run"; "$cbl" batch plan "$work/flights" --variants "$work/v.toml" --shards 2 --balance "$balance" -o "$work/run" > /dev/null; }
one_core() {
  fresh; local t0; t0=$(now)
  taskset -c 0 "$cbl" batch run "$work/run" --shard 0 > /dev/null
  taskset -c 0 "$cbl" batch run "$work/run" --shard 1 > /dev/null
  echo "$(now) - $t0" | bc -l
}
two_cores() {
  fresh; local t0; t0=$(now)
  taskset -c 0 "$cbl" batch run "$work/run" --shard 0 > /dev/null &
  taskset -c 1 "$cbl" batch run "$work/run" --shard 1 > /dev/null
  wait
  echo "$(now) - $t0" | bc -l
}
median() { printf '%s\n' "$@" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
frames=$(for f in "$work"/flights/*.mcap; do "$cbl" info "$f" --json | python3 -c 'import json,sys; d=json.load(sys.stdin)[0]; print(d["frames"]["count"])'; done | paste -sd+ | bc)
for balance in index size; do
  one=(); two=()
  for _ in $(seq "$rounds"); do one+=("$(one_core)"); two+=("$(two_cores)"); done
  o=$(median "${one[@]}"); t=$(median "${two[@]}")
  printf '%s flights (%s frames) x v2 replay, 2 shards by %s: one core %.2f s, two cores %.2f s: %.2fx (medians of %s)\n' \
    "$flights" "$frames" "$balance" "$o" "$t" "$(echo "$o / $t" | bc -l)" "$rounds"
done
