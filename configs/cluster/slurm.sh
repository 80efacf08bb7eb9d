#!/usr/bin/env bash
# The three build stages as Slurm jobs over a shared work folder: one partition job, an array of
# subtree jobs (each takes its share from SLURM_ARRAY_TASK_ID/COUNT), one merge job, chained with
# job dependencies. Run on a login node:
#   configs/cluster/slurm.sh INPUT OUTDIR WORKDIR [SHARDS] [-- more tessera-build options]
# INPUT (a file or a ContextCapture folder), OUTDIR and WORKDIR must be on a filesystem every node
# sees. A failed or preempted array task is simply resubmitted: its finished subtrees are kept.
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: $0 INPUT OUTDIR WORKDIR [SHARDS] [-- tessera-build options]" >&2
  exit 2
fi
INPUT=$1 OUT=$2 WORK=$3
SHARDS=${4:-16}
shift $(($# < 4 ? $# : 4))
[ "${1:-}" = "--" ] && shift
OPTIONS=("$@")                     # e.g. --tile-triangles 32768 --srs EPSG:32649
BUILD=${TESSERA_BUILD:-tessera-build}
MEMORY=${MEMORY:-16G}              # per job; --memory-limit leaves a margin below it
LIMIT=${LIMIT:-14G}
CPUS=${CPUS:-16}

partition=$(sbatch --parsable --job-name=tessera-partition --cpus-per-task=4 --mem="$MEMORY" \
  --wrap "$BUILD partition '$INPUT' --work '$WORK' --memory-limit $LIMIT ${OPTIONS[*]}")
subtrees=$(sbatch --parsable --job-name=tessera-subtrees --dependency=afterok:"$partition" \
  --array=0-$((SHARDS - 1)) --cpus-per-task="$CPUS" --mem="$MEMORY" --requeue \
  --wrap "$BUILD subtrees --work '$WORK' --memory-limit $LIMIT -j $CPUS -q")
merge=$(sbatch --parsable --job-name=tessera-merge --dependency=afterok:"$subtrees" \
  --cpus-per-task="$CPUS" --mem="$MEMORY" \
  --wrap "$BUILD merge --work '$WORK' -o '$OUT' --memory-limit $LIMIT -j $CPUS")
echo "partition $partition → subtrees $subtrees (array of $SHARDS) → merge $merge"
