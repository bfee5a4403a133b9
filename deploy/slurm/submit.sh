#!/usr/bin/env bash
# Submits a cbl batch run as a Slurm job array, at most LIMIT tasks at once:
#   deploy/slurm/submit.sh RUN [LIMIT]            every shard: --array=0-(N-1)%LIMIT
#   deploy/slurm/submit.sh RUN [LIMIT] --resubmit the shards `cbl batch status` says are not done
# CBL names the cbl binary (default: cbl on PATH); extra sbatch options go in SBATCH_OPTIONS.
set -euo pipefail
run="${1:?usage: submit.sh RUN [LIMIT] [--resubmit]}"
limit="${2:-32}"
mode="${3:-}"
cbl="${CBL:-cbl}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
status="$("$cbl" batch status "$run" --json)"
field() { python3 -c 'import json,sys; v=json.load(sys.stdin)[sys.argv[1]]; print(v)' "$1" <<< "$status"; }
if [[ "$mode" == --resubmit ]]; then
  array="$(field slurm_array)"
  if [[ -z "$array" ]]; then
    echo "submit: $run is complete: nothing to resubmit" >&2
    exit 0
  fi
else
  array="0-$(( $(field shards) - 1 ))"
fi
# shellcheck disable=SC2086
exec sbatch --parsable --array="${array}%${limit}" --export=ALL,CBL_RUN="$(realpath "$run")",CBL="$cbl" \
  ${SBATCH_OPTIONS:-} "$here/cbl-batch.sbatch"
