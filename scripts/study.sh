#!/usr/bin/env bash
# A flight-quality study: N seeded simulated corridors flown to the end (or to a crash, a land
# or the time limit) in parallel, telemetry only, then one table by models, controller and
# conditions (cbl fleet). docs/flight-quality.md shows what it found.
#
#   scripts/study.sh --out out/study/paper-v2-w0.1 --models v2 --wind 0.1 [--config F.toml]
#                    [--family 7] [--corridors 100] [--first 0] [--duration 300] [--jobs 2]
#                    [--rate HZ] [--truth]
#
# --rate HZ flies HZ decisions per second: the camera at HZ frames/s and the modelled compute
# 0.025 s (both networks), so the pilot is free for every frame and the loop's latency is the
# same at every rate (without --rate: 30 frames/s and 0.08 s, about 19 decisions/s).
# --truth flies the controller on the simulator's exact θ and d (no networks, no rendering):
# what the controller does with perfect estimates.
#
# Flight k flies corridor FIRST+k of corridor family FAMILY with disturbance seed FIRST+k.
# Families other than 0 are corridors the sample models never saw (they were trained on
# family 0). Each flight is `cbl fly --no-images`: the pilot sees exactly the JPEG frames a
# recorded flight would, but only the frames it processes are rendered and none is logged;
# `cbl refly FLIGHT.mcap` brings any flight back with its images. Extra arguments after `--`
# go to every `cbl fly`. Several --out directories together: `cbl fleet DIR1 DIR2 …`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="" models="v2" wind="0.1" config="" family=7 corridors=100 first=0 duration=300 jobs=2
rate="" truth=0
extra=()
while (($#)); do
  case "$1" in
    --out) out="$2"; shift 2 ;;
    --models) models="$2"; shift 2 ;;
    --wind) wind="$2"; shift 2 ;;
    --config) config="$2"; shift 2 ;;
    --family) family="$2"; shift 2 ;;
    --corridors) corridors="$2"; shift 2 ;;
    --first) first="$2"; shift 2 ;;
    --duration) duration="$2"; shift 2 ;;
    --jobs) jobs="$2"; shift 2 ;;
    --rate) rate="$2"; shift 2 ;;
    --truth) truth=1; shift ;;
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,/^set /p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "study.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
[[ -n "$out" ]] || { echo "study.sh: --out DIR is required" >&2; exit 2; }
target="${CARGO_TARGET_DIR:-$root/target}"
cbl="${CBL:-$target/release/cbl}"
[[ -x "$cbl" ]] || { echo "study.sh: $cbl not built: cargo build --release --workspace --all-targets" >&2; exit 1; }
case "$models" in
  v1|v2) angle="$root/samples/models/angle_$models.onnx"; distance="$root/samples/models/distance_$models.onnx" ;;
  *,*) angle="${models%%,*}"; distance="${models#*,}" ;;
  *) echo "study.sh: --models v1, v2 or ANGLE.onnx,DISTANCE.onnx" >&2; exit 2 ;;
esac
fly=(--wind "$wind" --duration "$duration" --corridor-family "$family" --no-images --json)
if ((truth)); then
  fly+=(--estimates truth)
else
  fly+=(--angle-model "$angle" --distance-model "$distance")
fi
[[ -n "$rate" ]] && fly+=(--camera-fps "$rate" --compute 0.025)
[[ -n "$config" ]] && fly+=(--config "$config")
fly+=("${extra[@]}")
mkdir -p "$out"
rm -f "$out"/*.mcap "$out"/*.json
export cbl out
start=$SECONDS
seq "$first" $((first + corridors - 1)) | xargs -P "$jobs" -I{} sh -c \
  '"$cbl" fly --corridor {} --seed {} "$@" -o "$out/c{}.mcap" > "$out/c{}.json" 2> "$out/c{}.err" || { rc=$?; [ $rc -eq 3 ] || { echo "corridor {}: cbl fly exit $rc: $(tail -n 1 "$out/c{}.err")" >&2; exit 255; }; }; printf .' \
  _ "${fly[@]}"
echo
echo "$corridors flights in $((SECONDS - start)) s ($jobs jobs) -> $out"
"$cbl" fleet "$out" -o "$out/flights.csv" --groups "$out/groups.csv"
