#!/usr/bin/env bash
# One turn of the data flywheel, with the toolkit only (docs/flywheel.md shows what it found):
#
#   1. fly:   mining flights (corridor family MINE_FAMILY, the v2 models, the tuned controller,
#             with images) and A/B flights (family AB_FAMILY, telemetry only);
#   2. mine:  `cbl mine` the frames where v2 errs, from the first MINE_TRAIN mining flights
#             (split train) and, held out, from the rest (split test);
#   3. train: fine-tune v3 from v2 on the simulated dataset plus the mined frames
#             (training/finetune.py; needs TORCH_VENV, skipped without it or with --no-train);
#   4. prove: `cbl eval` of v2 and v3 on the held-out test corridors of the dataset and on the
#             held-out mined frames; a batch A/B (`cbl batch` re-flies of the A/B flights with
#             v2, with v3 and with v3's angle network beside v2's distance network, then
#             `cbl ab`) with paired confidence intervals.
#
#   scripts/flywheel.sh --out out/flywheel [--mine-corridors 40] [--mine-train 30]
#                       [--ab-corridors 40] [--jobs 2] [--no-train] [--v3 DIR]
#
# --v3 DIR takes angle_v3.onnx and distance_v3.onnx from DIR instead of training them. Families:
# the models were trained on family 0 (its test corridors are held out), tuned on family 3 and
# studied on family 7; mining uses family 5 and the A/B family 9, neither seen before.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="" mine_corridors=40 mine_train=30 ab_corridors=40 jobs=2 train=1 v3=""
mine_family=5 ab_family=9
where="abs(theta_err_deg) > 2 or theta_wrong_side or abs(d_err) > 0.05 or d_wrong_side"
while (($#)); do
  case "$1" in
    --out) out="$2"; shift 2 ;;
    --mine-corridors) mine_corridors="$2"; shift 2 ;;
    --mine-train) mine_train="$2"; shift 2 ;;
    --ab-corridors) ab_corridors="$2"; shift 2 ;;
    --jobs) jobs="$2"; shift 2 ;;
    --no-train) train=0; shift ;;
    --v3) v3="$2"; shift 2 ;;
    -h|--help) sed -n '2,22p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "flywheel.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
[[ -n "$out" ]] || { echo "flywheel.sh: --out DIR is required" >&2; exit 2; }
target="${CARGO_TARGET_DIR:-$root/target}"
cbl="${CBL:-$target/release/cbl}"
[[ -x "$cbl" ]] || { echo "flywheel.sh: $cbl not built: cargo build --release --workspace --all-targets" >&2; exit 1; }
models="$root/samples/models"
data="${DATA:-$root/out/sim-nitr}"
mkdir -p "$out"
log() { printf '[%s] %s\n' "$(date +%T)" "$*"; }

fly_many() { # DIR FAMILY COUNT EXTRA...
  local dir="$1" family="$2" count="$3"; shift 3
  mkdir -p "$dir"
  local start=$SECONDS
  export cbl dir
  seq 0 $((count - 1)) | xargs -P "$jobs" -I{} sh -c \
    '[ -s "$dir/c{}.mcap" ] && exit 0; "$cbl" fly --corridor {} --seed {} "$@" -o "$dir/c{}.mcap" > /dev/null 2> "$dir/c{}.err" || { rc=$?; [ $rc -eq 3 ] || { echo "corridor {}: cbl fly exit $rc: $(tail -n 1 "$dir/c{}.err")" >&2; exit 255; }; }' \
    _ --corridor-family "$family" --angle-model "$models/angle_v2.onnx" \
    --distance-model "$models/distance_v2.onnx" --config "$root/samples/configs/tuned.toml" \
    --wind 0.1 --duration 300 "$@"
  log "$count flights of family $family in $((SECONDS - start)) s -> $dir"
}

# 1. Fly.
fly_many "$out/mine-flights" "$mine_family" "$mine_corridors"
fly_many "$out/ab-flights" "$ab_family" "$ab_corridors" --no-images
mkdir -p "$out/mine-train" "$out/mine-test"
for f in "$out"/mine-flights/c*.mcap; do
  k="$(basename "$f" .mcap)"; k="${k#c}"
  if ((k < mine_train)); then ln -sf "../mine-flights/c$k.mcap" "$out/mine-train/"; else ln -sf "../mine-flights/c$k.mcap" "$out/mine-test/"; fi
done

# 2. Mine.
rm -rf "$out/mined" "$out/mined-test"
"$cbl" mine "$out/mine-train" --where "$where" --context 0.1 -o "$out/mined" --json > "$out/mined.json"
"$cbl" mine "$out/mine-test" --where "$where" --context 0.1 --split test -o "$out/mined-test" --json > "$out/mined-test.json"
log "mined: $(grep '"labelled"' "$out/mined.json" | tail -n 1 | tr -dc 0-9) frames to train on, $(grep '"labelled"' "$out/mined-test.json" | tail -n 1 | tr -dc 0-9) held out"

# 3. Train.
if [[ -z "$v3" ]]; then
  v3="$out/models"
  if ((train)) && [[ -n "${TORCH_VENV:-}" ]]; then
    [[ -d "$data" ]] || "$cbl" sim dataset --out "$data"
    mkdir -p "$v3"
    for t in angle distance; do
      "$TORCH_VENV/bin/python" "$root/training/finetune.py" --data "$data" --mined "$out/mined" \
        --target "$t" --init "$models/${t}_v2.onnx" --out "$v3/${t}_v3.onnx" --threads "$jobs"
    done
  fi
fi
if [[ ! -f "$v3/angle_v3.onnx" || ! -f "$v3/distance_v3.onnx" ]]; then
  log "no v3 models in $v3 (set TORCH_VENV to train them, or --v3 DIR): stopping after mining"
  exit 0
fi

# 4. Prove.
[[ -d "$data" ]] || "$cbl" sim dataset --out "$data"
evaluate() { # NAME DATASET SPLIT
  "$cbl" eval --dataset "$2" --split "$3" \
    --angle-model "$models/angle_v2.onnx" --angle-model "$v3/angle_v3.onnx" \
    --distance-model "$models/distance_v2.onnx" --distance-model "$v3/distance_v3.onnx" > "$out/eval-$1.txt"
}
evaluate dataset-test "$data" test
evaluate mined-test "$out/mined-test" test
cat > "$out/variants.toml" <<EOF
[[variant]]
name = "v2"
mode = "refly"
angle_model = "$models/angle_v2.onnx"
distance_model = "$models/distance_v2.onnx"

[[variant]]
name = "v3"
mode = "refly"
angle_model = "$v3/angle_v3.onnx"
distance_model = "$v3/distance_v3.onnx"

[[variant]]
name = "v3-angle"
mode = "refly"
angle_model = "$v3/angle_v3.onnx"
distance_model = "$models/distance_v2.onnx"
EOF
rm -rf "$out/ab-run"
"$cbl" batch plan "$out/ab-flights" --variants "$out/variants.toml" --shards "$jobs" -o "$out/ab-run" > /dev/null
start=$SECONDS
seq 0 $((jobs - 1)) | xargs -P "$jobs" -I{} "$cbl" batch run "$out/ab-run" --shard {} > /dev/null
log "batch A/B ($ab_corridors flights x 3 variants, re-flown) in $((SECONDS - start)) s"
for b in v3 v3-angle; do
  "$cbl" ab "$out/ab-run" --a v2 --b "$b" --all > "$out/ab-$b.txt"
  "$cbl" ab "$out/ab-run" --a v2 --b "$b" --all --json > "$out/ab-$b.json"
done
cat "$out/ab-v3-angle.txt"
log "done: $out/eval-*.txt, $out/ab-v3.txt, $out/ab-v3-angle.txt"
