#!/usr/bin/env bash
# Overhead of a sweep as a Slurm job array against running the same variants by hand, on the
# single-node cluster of tests/slurm/cluster.sh (docs/BENCHMARKS.md, "Sweep as a Slurm array").
# Not part of CI (a few minutes).
#
#   tests/slurm/bench-overhead.sh [snowpen] [variants] [depth_m] [rounds] [cases]
#
# e.g. `… target/release/snowpen 100 2.0e-5 3 "hand array-1"` runs hand, array-1, hand, array-1,
# hand, array-1 (the cases alternate, so a change of the machine's load hits all alike) and prints
# each case's median. Cases (default: hand array-1 array-10 local, in this order):
#
# Every case starts from a copy of one run directory holding the demo chain (packing cached) and
# sweeps `dem.cohesion_pa` over N values with a push of depth_m (tiny variants):
#   hand      running the variants by hand: the commands one-variant array tasks run (`sweep
#             --plan DIR --only K`, K = 1 … N), as many at a time as the node has CPUs (xargs -P)
#             with 1 thread each, then `--collect` (hand-1 is the same);
#   array-B   `--slurm --submit --slurm-batch B`: ⌈N/B⌉ array tasks of B variants (1 CPU each),
#             then the collect job (array-1: one task per variant);
#   array-auto  the same with --slurm-batch auto (B from the DEM time the cache measured);
#   hand-B    the commands the array-B tasks run (`--only FIRST-LAST`, B variants each), as hand;
#   local     one `snowpen sweep --jobs CPUS` process (reference).
# Every local command runs in a session of its own (setsid), as each Slurm job does: with the
# kernel's autogroup scheduling (sched_autogroup_enabled) a session shares the CPUs as one group,
# so on a loaded machine two commands in one session get about half the CPU two jobs get.
# Wall time is from the start of the submission (or of the first command) to the write of the
# summary JSON; node time = wall × the node's CPUs: every CPU-second of the node from the start to
# the result, busy or idle. Each line also gives the load average at the start of the case, and an
# array case's line where Slurm kept CPUs idle (from slurmctld.log; see slurm_idle below).
# KEEP=1 keeps the work directory with the cluster's logs.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
SNOWPEN=$(realpath "${1:-${CARGO_TARGET_DIR:-$ROOT/target}/release/snowpen}")
N=${2:-100}
DEPTH=${3:-2.0e-5}
ROUNDS=${4:-1}
CASES=${5:-hand array-1 array-10 local}
CLUSTER=$ROOT/tests/slurm/cluster.sh
WORK=$(mktemp -d "${TMPDIR:-/tmp}/snowpen-slurm-bench.XXXXXX")
export SNOWPEN_SLURM_DIR=$WORK/cluster SNOWPEN_SLURM_PORT=${SNOWPEN_SLURM_PORT:-7017}
# KEEP=1 keeps $WORK (the cluster's logs: $WORK/cluster/log/slurmctld.log has every allocation).
trap '"$CLUSTER" stop || true; if [ "${KEEP:-}" = 1 ]; then echo "kept $WORK"; else rm -rf "$WORK"; fi' EXIT
trap 'exit 143' INT TERM
"$CLUSTER" start >/dev/null
export SLURM_CONF=$SNOWPEN_SLURM_DIR/slurm.conf
CPUS=$(nproc)

values=$(awk -v n="$N" 'BEGIN { for (k = 1; k <= n; k++) printf "%s%d", (k > 1 ? "," : ""), 100000 + 1000 * k }')
SETS=(--set "dem.cohesion_pa=$values")
"$SNOWPEN" --quiet --workdir "$WORK/base" demo --set dem.target_depth_m="$DEPTH"

now() { date +%s.%N; }
summary_time() { stat -c %.9Y "$(ls "$1"/sweeps/2*/sweep_summary.json)"; }
load() { cut -d' ' -f1 /proc/loadavg; }
RESULTS=$WORK/results.tsv
report() {
    printf '%s\t%s\n' "$1" "$(awk -v t0="$2" -v t1="$3" 'BEGIN { printf "%.3f", t1 - t0 }')" >>"$RESULTS"
    awk -v name="$1" -v t0="$2" -v t1="$3" -v c="$CPUS" -v n="$N" -v l="$4" \
        'BEGIN { printf "%-9s wall %8.2f s  node time %8.2f CPU·s  per variant %6.3f s  load at start %s\n", name, t1 - t0, (t1 - t0) * c, (t1 - t0) / n, l }'
}

wait_summary() {
    for _ in $(seq 36000); do
        ls "$1"/sweeps/2*/sweep_summary.json >/dev/null 2>&1 && return 0
        sleep 0.05
    done
    echo "no summary in $1" >&2; exit 1
}

# hand NAME BATCH: the array tasks' commands for batches of BATCH variants, CPUS at a time.
hand() {
    local name=$1 b=$2 dir=$WORK/run l; l=$(load)
    "$SNOWPEN" --quiet --workdir "$dir" sweep "${SETS[@]}" --slurm
    local plan; plan=$(ls -d "$dir"/sweeps/array-*)
    local t0; t0=$(now)
    awk -v n="$N" -v b="$b" 'BEGIN { for (f = 1; f <= n; f += b) { l = f + b - 1; if (l > n) l = n; print (b == 1 ? f : f "-" l) } }' \
        | RAYON_NUM_THREADS=1 xargs -P "$CPUS" -I{} setsid -w "$SNOWPEN" --quiet sweep --plan "$plan" --only {}
    setsid -w "$SNOWPEN" --quiet sweep --plan "$plan" --collect
    report "$name" "$t0" "$(summary_time "$dir")" "$l"
}

# slurm_idle ARRAY_JOB COLLECT_JOB: from the controller's log, where the node's CPUs waited on
# Slurm during one array: the wait from the array's submission to its first allocation, the
# node's idle CPU·s from that submission to the collect job's allocation (CPUs × time minus the
# array tasks' allocated time), of which the wait from the last task's end to the collect's
# allocation × CPUs. The tasks' own time includes snowpen's start-up, as a command by hand does.
slurm_idle() {
    local log=$SNOWPEN_SLURM_DIR/log/slurmctld.log
    for _ in $(seq 200); do
        grep -q "_job_complete: JobId=$2 done" "$log" && break
        sleep 0.05
    done
    awk -v a="$1" -v c="$2" -v cpus="$CPUS" '
        function t(s,   h) { split(substr(s, 13, 12), h, ":"); return h[1] * 3600 + h[2] * 60 + h[3] }
        $2 == "_slurm_rpc_submit_batch_job:" && $3 == "JobId=" a { sub_t = t($1) }
        # The main scheduler logs "sched: Allocate JobId=…", the backfill one
        # "sched/backfill: _start_job: Started JobId=…".
        ($2 == "sched:" && $3 == "Allocate") || ($2 ~ /backfill/ && $4 == "Started") {
            id = ($2 == "sched:") ? $4 : $5; sub(/^JobId=/, "", id); sub(/\(.*/, "", id)
            if (id == c) coll = t($1)
            else if (index(id, a "_") == 1) { start[id] = t($1); if (first == "" || t($1) < first) first = t($1) }
        }
        $2 == "_job_complete:" && $4 == "done" {
            id = $3; sub(/^JobId=/, "", id); sub(/\(.*/, "", id)
            if (index(id, a "_") == 1) { busy += t($1) - start[id]; if (t($1) > last) last = t($1) }
        }
        END {
            if (sub_t == "" || coll == "" || first == "") { print "          (no allocations of jobs " a ", " c " in the log)"; exit }
            printf "          Slurm: first task %.2f s after submission, collect %.2f s after the last task; idle %.1f CPU·s of %.1f until the collect starts\n", first - sub_t, coll - last, (coll - sub_t) * cpus - busy, (coll - sub_t) * cpus
        }' "$log"
}

array() {
    local name=$1 dir=$WORK/run l; shift; l=$(load)
    local t0; t0=$(now)
    "$SNOWPEN" --quiet --workdir "$dir" sweep "${SETS[@]}" --slurm --submit "$@"
    wait_summary "$dir"
    report "$name" "$t0" "$(summary_time "$dir")" "$l"
    echo "          $(grep -c ',ok,' "$(ls "$dir"/sweeps/2*/sweep_summary.csv)") of $N variants ok; $(grep -h '^batch=' "$dir"/sweeps/array-*/variants.sbatch) per task, $(grep -h '^#SBATCH --array' "$dir"/sweeps/array-*/variants.sbatch)"
    local jobs; jobs=$(ls "$dir"/sweeps/array-*/jobs.tsv)
    slurm_idle "$(awk -F'\t' '$1 == "variants" { print $2 }' "$jobs")" "$(awk -F'\t' '$1 == "collect" { print $2 }' "$jobs")"
}

local_sweep() {
    local dir=$WORK/run l; l=$(load)
    local t0; t0=$(now)
    setsid -w "$SNOWPEN" --quiet --workdir "$dir" sweep "${SETS[@]}" --jobs "$CPUS"
    report local "$t0" "$(summary_time "$dir")" "$l"
}

for round in $(seq "$ROUNDS"); do
    for case in $CASES; do
        rm -rf "$WORK/run"
        cp -a "$WORK/base" "$WORK/run"
        case $case in
            hand) hand hand 1 ;;
            hand-[1-9]*) hand "$case" "${case#hand-}" ;;
            array-[1-9]*) array "$case" --slurm-batch "${case#array-}" ;;
            array-auto) array array-auto --slurm-batch auto ;;
            local) local_sweep ;;
            *) echo "unknown case $case (hand, hand-B, array-B, array-auto, local; B a number of variants per task)" >&2; exit 2 ;;
        esac
    done
done
rm -rf "$WORK/run"
if [ "$ROUNDS" -gt 1 ]; then
    echo "medians over $ROUNDS rounds:"
    sort -k1,1 -k2,2n "$RESULTS" | awk -F'\t' -v c="$CPUS" '
        { v[$1] = v[$1] " " $2; n[$1]++ }
        END { for (k in v) { m = split(substr(v[k], 2), a, " ");
              med = (m % 2) ? a[(m + 1) / 2] : (a[m / 2] + a[m / 2 + 1]) / 2;
              printf "%-9s median wall %8.2f s  node time %8.2f CPU·s  (runs:%s)\n", k, med, med * c, v[k] } }'
fi
