#!/usr/bin/env bash
# One shard of a cbl batch run as a Slurm array task: the task id is the shard index
# (`cbl batch run` reads SLURM_ARRAY_TASK_ID itself; the shard count comes from the manifest).
# Submit with deploy/slurm/submit.sh, which sizes the array from the run and resubmits what
# `cbl batch status` names. Exit codes: 0 complete, 3 complete with failed flights (bad input;
# do not resubmit), anything else: resubmit (the shard continues where it stopped).
#SBATCH --job-name=cbl-batch
#SBATCH --output=cbl-batch-%A_%a.out
#SBATCH --cpus-per-task=1
#SBATCH --ntasks=1
set -euo pipefail
: "${CBL_RUN:?set CBL_RUN to the run directory (submit.sh does)}"
exec "${CBL:-cbl}" batch run "$CBL_RUN"
