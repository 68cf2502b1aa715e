#!/usr/bin/env bash
# Overhead of a sweep as a Slurm job array against running the same variants by hand, on the
# single-node cluster of tests/slurm/cluster.sh (docs/BENCHMARKS.md, "Sweep as a Slurm array").
# Not part of CI (a few minutes).
#
#   tests/slurm/bench-overhead.sh [snowpen] [variants] [depth_m]
#
# Every case starts from a copy of one run directory holding the demo chain (packing cached) and
# sweeps `dem.cohesion_pa` over N values with a push of depth_m (tiny variants):
#   hand      the commands the array tasks run (`sweep --plan DIR --only K`), 2 at a time with
#             xargs -P 2 and 1 thread each, then `--collect`;
#   array-1   `--slurm --submit`: one array task per variant (1 CPU each) and the collect job;
#   array-B   the same with --slurm-batch B (B = variants / 10);
#   local     one `snowpen sweep --jobs 2` process (reference).
# Wall time is from the start of the submission (or of the first command) to the write of the
# summary JSON; node time = wall × the node's CPUs (all cases keep both CPUs busy).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
SNOWPEN=$(realpath "${1:-${CARGO_TARGET_DIR:-$ROOT/target}/release/snowpen}")
N=${2:-100}
DEPTH=${3:-2.0e-5}
CLUSTER=$ROOT/tests/slurm/cluster.sh
WORK=$(mktemp -d "${TMPDIR:-/tmp}/snowpen-slurm-bench.XXXXXX")
export SNOWPEN_SLURM_DIR=$WORK/cluster SNOWPEN_SLURM_PORT=${SNOWPEN_SLURM_PORT:-7017}
trap '"$CLUSTER" stop || true; rm -rf "$WORK"' EXIT
trap 'exit 143' INT TERM
"$CLUSTER" start >/dev/null
export SLURM_CONF=$SNOWPEN_SLURM_DIR/slurm.conf
CPUS=$(nproc)

values=$(awk -v n="$N" 'BEGIN { for (k = 1; k <= n; k++) printf "%s%d", (k > 1 ? "," : ""), 100000 + 1000 * k }')
SETS=(--set "dem.cohesion_pa=$values")
"$SNOWPEN" --quiet --workdir "$WORK/base" demo --set dem.target_depth_m="$DEPTH"

now() { date +%s.%N; }
summary_time() { stat -c %.9Y "$(ls "$1"/sweeps/2*/sweep_summary.json)"; }
report() { awk -v name="$1" -v t0="$2" -v t1="$3" -v c="$CPUS" -v n="$N" \
    'BEGIN { printf "%-9s wall %8.2f s  node time %8.2f CPU·s  per variant %6.3f s\n", name, t1 - t0, (t1 - t0) * c, (t1 - t0) / n }'; }

wait_summary() {
    for _ in $(seq 36000); do
        ls "$1"/sweeps/2*/sweep_summary.json >/dev/null 2>&1 && return 0
        sleep 0.05
    done
    echo "no summary in $1" >&2; exit 1
}

# hand
cp -a "$WORK/base" "$WORK/hand"
"$SNOWPEN" --quiet --workdir "$WORK/hand" sweep "${SETS[@]}" --slurm
dir=$(ls -d "$WORK"/hand/sweeps/array-*)
t0=$(now)
seq 1 "$N" | RAYON_NUM_THREADS=1 xargs -P "$CPUS" -I{} "$SNOWPEN" --quiet sweep --plan "$dir" --only {}
"$SNOWPEN" --quiet sweep --plan "$dir" --collect
report hand "$t0" "$(summary_time "$WORK/hand")"

array() {
    local name=$1; shift
    cp -a "$WORK/base" "$WORK/$name"
    local t0; t0=$(now)
    "$SNOWPEN" --quiet --workdir "$WORK/$name" sweep "${SETS[@]}" --slurm --submit "$@"
    wait_summary "$WORK/$name"
    report "$name" "$t0" "$(summary_time "$WORK/$name")"
    echo "          $(grep -c ',ok,' "$(ls "$WORK/$name"/sweeps/2*/sweep_summary.csv)") of $N variants ok"
}
array array-1
B=$(( N / 10 > 1 ? N / 10 : 2 ))
array "array-$B" --slurm-batch "$B"

cp -a "$WORK/base" "$WORK/local"
t0=$(now)
"$SNOWPEN" --quiet --workdir "$WORK/local" sweep "${SETS[@]}" --jobs "$CPUS"
report local "$t0" "$(summary_time "$WORK/local")"
