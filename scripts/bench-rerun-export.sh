#!/usr/bin/env bash
# Rerun export speed, side by side in one run: `cbl rerun` (frames, CBL overlays, plots, log,
# blueprint) against Rerun's own `rerun mcap convert` of the same file (frames and raw structs),
# alternating, medians of ROUNDS: scripts/bench-rerun-export.sh [SECONDS] [ROUNDS]
# Needs a release build and scripts/setup.sh.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
cbl="$target/release/cbl"
rerun_cli="$root/.venv/bin/rerun"
seconds="${1:-60}"; rounds="${2:-5}"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
"$cbl" fly --duration "$seconds" -o "$work/flight.mcap" > /dev/null
frames=$("$cbl" info "$work/flight.mcap" --json | "$root/.venv/bin/python" -c 'import json,sys; t=[x for x in json.load(sys.stdin)[0]["topics"] if x["topic"]=="/camera/image/compressed"]; print(t[0]["message_count"])')
now() { date +%s.%N; }
ours=(); theirs=()
for _ in $(seq "$rounds"); do
  t0=$(now); "$cbl" rerun "$work/flight.mcap" --save "$work/ours.rrd" 2> /dev/null; t1=$(now)
  CI=1 "$rerun_cli" mcap convert "$work/flight.mcap" -o "$work/theirs.rrd" > /dev/null 2>&1; t2=$(now)
  ours+=("$(echo "$t1 - $t0" | bc -l)"); theirs+=("$(echo "$t2 - $t1" | bc -l)")
done
median() { printf '%s\n' "$@" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
o=$(median "${ours[@]}"); t=$(median "${theirs[@]}")
printf 'flight: %s s, %s frames, %s rounds\n' "$seconds" "$frames" "$rounds"
printf '| export | time | per 1000 frames | .rrd size |\n|---|---|---|---|\n'
printf '| cbl rerun | %.2f s | %.2f s | %s |\n' "$o" "$(echo "$o * 1000 / $frames" | bc -l)" "$(du -h "$work/ours.rrd" | cut -f1)"
printf '| rerun mcap convert | %.2f s | %.2f s | %s |\n' "$t" "$(echo "$t * 1000 / $frames" | bc -l)" "$(du -h "$work/theirs.rrd" | cut -f1)"
printf 'cbl rerun / rerun mcap convert: %.2f×\n' "$(echo "$o / $t" | bc -l)"
