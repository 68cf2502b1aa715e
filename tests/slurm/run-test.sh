#!/usr/bin/env bash
# The Slurm test of `snowpen sweep --slurm` (issue #20), run by .ci/run:
#
#   1. starts a single-node Slurm cluster on this machine (tests/slurm/cluster.sh: installs
#      Debian's slurm-wlm and munge if needed);
#   2. runs the demo sample's chain once, then a 4-variant `dem.cohesion_pa` sweep two ways on
#      copies of that run directory: locally with `--jobs 1`, and as a Slurm array
#      (`--slurm --submit`: shared stages cached, so 4 array tasks and a collect job);
#   3. cancels array task 1 with scancel in the middle of its DEM (once a checkpoint is on disk),
#      checks that only temporary directories and the checkpoint are left and that
#      `snowpen status` calls it interrupted, requeues it (scontrol requeue) and checks that the
#      requeued task resumed from the checkpoint;
#   4. checks that the collected sweep_summary.csv equals the local one byte for byte once the
#      two timing columns are dropped, and that every variant's binned force curve is
#      byte-identical;
#   5. runs the tiny test study (tests/data/study_tiny.toml, its probe slowed down) locally and
#      as `study --slurm --submit` (shared job, 3 tasks of 2 runs, collect), cancels task 2 in the
#      middle of run 4's DEM and requeues it as in 3, and compares the runs CSVs, timing columns
#      aside, and the force curves, whole.
#
# Cheap on purpose: the push is 0.1 mm instead of the demo's 0.3 mm (a few seconds of DEM per
# variant), with a checkpoint every 0.3 s of wall time so that a kill lands mid-DEM. Where it
# cannot run (not root, no apt-get, no Slurm) it says SKIPPED and exits 0; under CI=true that is
# a failure instead, since CI runs as root with apt.
#
# Usage: tests/slurm/run-test.sh [path/to/snowpen]   (default: $CARGO_TARGET_DIR or target,
# /debug/snowpen, as `cargo test` builds it)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
SNOWPEN=${1:-${CARGO_TARGET_DIR:-$ROOT/target}/debug/snowpen}
CLUSTER=$ROOT/tests/slurm/cluster.sh

skip() {
    if [ "${CI:-}" = true ]; then
        echo "FAILED: slurm test cannot run in CI: $*" >&2
        exit 1
    fi
    echo "SKIPPED: slurm test: $* (it needs root and apt-get, or slurm-wlm and munge installed)"
    exit 0
}
fail() { echo "FAILED: slurm test: $*" >&2; exit 1; }
say() { printf '[slurm test %s] %s\n' "$(date -u +%H:%M:%S)" "$*"; }

[ -x "$SNOWPEN" ] || fail "no snowpen binary at $SNOWPEN (build it with cargo build -p snowpen)"
if ! command -v sbatch >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    why=$("$CLUSTER" can-install) || skip "slurm-wlm/munge are not installed and cannot be: $why"
fi

WORK=$(mktemp -d "${TMPDIR:-/tmp}/snowpen-slurm-test.XXXXXX")
export SNOWPEN_SLURM_DIR=$WORK/cluster
export SNOWPEN_SLURM_PORT=${SNOWPEN_SLURM_PORT:-6917}
cleanup() {
    "$CLUSTER" stop || true
    if [ "${KEEP:-}" = 1 ]; then echo "kept $WORK"; else rm -rf "$WORK"; fi
}
trap cleanup EXIT
trap "exit 143" INT TERM

# kill_mid_dem WORKDIR ARRAY_DIR VARIANT ARRAY_JOB TASK: waits until `snowpen status` shows
# VARIANT (a sweep's variant or a study's run) running with a DEM checkpoint on disk, cancels
# array task ARRAY_JOB_TASK with scancel, checks what the kill left (the DEM not committed, its
# checkpoint kept, nothing in the cache but temporary directories and checkpoints, no task
# record, status `interrupted`), then requeues the task and starts it at once. Sets KILLED_KEY to
# the cancelled DEM's key. Hold the array's collect job first: it must not start meanwhile.
kill_mid_dem() {
    local dir=$1 array=$2 v=$3 job=$4 task=$5 line state checkpoint=
    say "waiting for variant $v (task ${job}_$task) to checkpoint its DEM"
    for _ in $(seq 600); do
        line=$("$SNOWPEN" --workdir "$dir" status | awk -v v="#$v" '$1 == v' || true)
        state=$(echo "$line" | awk '{ print $2 }')
        case $state in
            running) case $line in *checkpoint*) checkpoint=$(echo "$line" | sed 's/.*checkpoint \([^ ]*\).*/\1/'); break ;; esac ;;
            done|failed) fail "variant $v ended ($state) before it could be cancelled mid-DEM (slow its DEM down: smaller dem.checkpoint_interval_s, deeper dem.target_depth_m, slower dem.probe_speed_m_per_s)" ;;
        esac
        sleep 0.1
    done
    [ -n "$checkpoint" ] || fail "variant $v never showed a DEM checkpoint; status: $("$SNOWPEN" --workdir "$dir" status)"
    KILLED_KEY=${checkpoint##*/.partial-}
    say "cancelling task ${job}_$task mid-DEM (variant $v, checkpoint $checkpoint)"
    scancel "${job}_$task"
    for _ in $(seq 300); do
        squeue -h -r -j "$job" -o '%K %t' | grep -q "^$task " || break
        sleep 0.1
    done
    squeue -h -r -j "$job" -o '%K %t' | grep -q "^$task " && fail "task ${job}_$task did not end after scancel"
    [ -d "$dir/stages/dem/$KILLED_KEY" ] && fail "the cancelled DEM $KILLED_KEY was committed"
    [ -n "$(ls -A "$checkpoint/checkpoint")" ] || fail "the cancelled task left no checkpoint in $checkpoint"
    [ -e "$array/tasks/$v.json" ] && fail "the cancelled task left a record of variant $v"
    # What the kill may leave in the cache: temporary directories and the checkpoint, nothing else.
    local leftover
    leftover=$(find "$dir/stages" -mindepth 2 -maxdepth 2 -name '.*' \
        ! -name '.lock-*' ! -name '.tmp-*' ! -name ".partial-*" -print)
    [ -z "$leftover" ] || fail "unexpected leftovers after the kill: $leftover"
    "$SNOWPEN" --workdir "$dir" status | awk -v v="#$v" '$1 == v' | grep -q interrupted \
        || fail "status does not show variant $v as interrupted: $("$SNOWPEN" --workdir "$dir" status)"
    say "requeueing task ${job}_$task"
    scontrol requeue "${job}_$task"
    # A requeued job waits out Slurm's requeue delay; start it now.
    scontrol update jobid="${job}_$task" StartTime=now
}

# True once task TASK's log in DIR shows its requeued run ("restart 1"): the job has left the
# queue by then, but its output file can be written a moment later, so wait up to 10 s.
log_has_restart() {
    local dir=$1 task=$2
    for _ in $(seq 40); do
        grep -q 'restart 1' "$dir"/variants-*_"$task".out 2>/dev/null && return 0
        sleep 0.25
    done
    return 1
}

say "starting the cluster"
"$CLUSTER" start
export SLURM_CONF=$SNOWPEN_SLURM_DIR/slurm.conf

SETS=(--set dem.cohesion_pa=2e5,5e5,2e6,5e6)
say "the demo sample's chain (once)"
"$SNOWPEN" --quiet --workdir "$WORK/local" demo \
    --set dem.target_depth_m=1.0e-4 --set dem.checkpoint_interval_s=0.3
cp -a "$WORK/local" "$WORK/slurm"

say "local sweep, --jobs 1"
"$SNOWPEN" --quiet --workdir "$WORK/local" sweep "${SETS[@]}" --jobs 1

say "Slurm sweep: write and submit"
"$SNOWPEN" --workdir "$WORK/slurm" sweep "${SETS[@]}" --slurm --submit | tee "$WORK/submit.out"
ARRAY=$(ls -d "$WORK"/slurm/sweeps/array-*)
VARIANTS=$(awk -F'\t' '$1 == "variants" { id = $2 } END { print id }' "$ARRAY/jobs.tsv")
COLLECT=$(awk -F'\t' '$1 == "collect" { id = $2 } END { print id }' "$ARRAY/jobs.tsv")
[ -n "$VARIANTS" ] && [ -n "$COLLECT" ] || fail "submit.sh recorded no variants/collect job ($ARRAY/jobs.tsv)"
grep -q '^shared' "$ARRAY/jobs.tsv" && fail "a shared job was submitted although the packing is cached"
# Keep the collect job from starting while task 1 is cancelled and not yet requeued.
scontrol hold "$COLLECT"

kill_mid_dem "$WORK/slurm" "$ARRAY" 1 "$VARIANTS" 1
key=$KILLED_KEY
scontrol release "$COLLECT"

say "waiting for the array and the collect job"
for _ in $(seq 1200); do
    [ -z "$(squeue -h -j "$VARIANTS,$COLLECT" -o %i)" ] && break
    sleep 0.25
done
[ -z "$(squeue -h -j "$VARIANTS,$COLLECT" -o %i)" ] || fail "jobs still queued after 300 s: $(squeue)"
grep -q '"resumed": true' "$WORK/slurm/stages/dem/$key/manifest.json" \
    || fail "the requeued task did not resume its DEM from the checkpoint ($WORK/slurm/stages/dem/$key/manifest.json)"
log_has_restart "$ARRAY/logs" 1 || fail "no log of the requeued run of task 1: $(tail -n 3 "$ARRAY"/logs/variants-*_1.out 2>&1)"

# The summary, timing columns aside (and the force curves, whole).
strip() {
    awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i !~ /wall_time_s$/ && $i != "cpu_time_s") keep[i] = 1 }
             { out = ""; for (i = 1; i <= NF; i++) if (keep[i]) out = out (out == "" ? "" : ",") $i; print out }' "$1"
}
local_csv=$(ls "$WORK"/local/sweeps/*/sweep_summary.csv)
slurm_csv=$(ls "$WORK"/slurm/sweeps/2*/sweep_summary.csv 2>/dev/null) || fail "the collect job wrote no summary (log: $(cat "$ARRAY"/logs/collect-*.out))"
for f in sweep_force_overlay.svg sweep_summary.json; do
    [ -e "$(dirname "$slurm_csv")/$f" ] || [ ! -e "$(dirname "$local_csv")/$f" ] || fail "collect did not write $f"
done
if ! diff <(strip "$local_csv") <(strip "$slurm_csv"); then
    fail "the Slurm summary differs from the local one"
fi
[ "$(strip "$local_csv" | grep -c ',ok,')" = 4 ] || fail "not all 4 variants are ok: $(cat "$local_csv")"
n=0
for d in "$WORK"/local/stages/dem/*/; do
    k=$(basename "$d")
    cmp "$d/probe_force_binned.csv" "$WORK/slurm/stages/dem/$k/probe_force_binned.csv" \
        || fail "force curve of dem $k differs"
    n=$((n + 1))
done
[ "$n" = 5 ] || fail "expected 5 DEM results (demo + 4 variants), found $n"
say "status after the run:"
"$SNOWPEN" --workdir "$WORK/slurm" status | grep -A6 'sweep array'

# A study as an array: the tiny test study (3 settings × 2 seeds of a 32³ sample), from an empty
# run directory, so with a shared job (each seed's source → packing), 3 tasks of 2 runs and the
# collect job. Its probe is slowed down 100× (0.01 m/s: 1–3 s of DEM per run instead of 20 ms),
# with the watchdog's speed limit kept at the unslowed study's 100 m/s (the default is 100 × the
# probe speed: 1 m/s stops seed 2's reference, where a clump reaches 1.03 m/s after bonds break;
# with the limit at 100 m/s the run ends without an energy alarm, and at safety 0.25 the clump
# stays below 1 m/s),
# and checkpoints every 0.3 s, so that run 4 (the longest; task 2 runs 3 and 4 one after the
# other) can be cancelled mid-DEM and requeued as the sweep's task 1 was; its runs CSV must be the
# local one's, timing columns aside, and every DEM's force curve byte-identical.
say "study: the tiny test study locally (--jobs 1), then as a Slurm array"
sed -e 's/^probe_speed_m_per_s = .*/probe_speed_m_per_s = 0.01/' \
    -e 's/^\[reference.dem\]$/[reference.dem]\ncheckpoint_interval_s = 0.3\nwatchdog_max_speed_m_per_s = 100.0/' \
    "$ROOT/tests/data/study_tiny.toml" >"$WORK/tiny.toml"
grep -q '^probe_speed_m_per_s = 0.01$' "$WORK/tiny.toml" && grep -q '^checkpoint_interval_s = 0.3$' "$WORK/tiny.toml" \
    && grep -q '^watchdog_max_speed_m_per_s = 100.0$' "$WORK/tiny.toml" \
    || fail "could not slow down the tiny study ($WORK/tiny.toml)"
"$SNOWPEN" --quiet --workdir "$WORK/study-local" study "$WORK/tiny.toml" --jobs 1
"$SNOWPEN" --workdir "$WORK/study-slurm" study "$WORK/tiny.toml" --slurm --slurm-batch 2 \
    --slurm-opt=--mem=1G --slurm-opt=--time=00:10:00 --submit
SARRAY=$(ls -d "$WORK"/study-slurm/studies/array-*)
grep -q '^shared' "$SARRAY/jobs.tsv" || fail "no shared job submitted for the study ($SARRAY/jobs.tsv)"
grep -q '^#SBATCH --array=1-3$' "$SARRAY/variants.sbatch" || fail "study array is not 1-3: $(grep array "$SARRAY/variants.sbatch")"
SVARIANTS=$(awk -F'\t' '$1 == "variants" { id = $2 } END { print id }' "$SARRAY/jobs.tsv")
SCOLLECT=$(awk -F'\t' '$1 == "collect" { id = $2 } END { print id }' "$SARRAY/jobs.tsv")
scontrol hold "$SCOLLECT"
kill_mid_dem "$WORK/study-slurm" "$SARRAY" 4 "$SVARIANTS" 2
skey=$KILLED_KEY
scontrol release "$SCOLLECT"
SJOBS=$(cut -f2 "$SARRAY/jobs.tsv" | paste -sd,)
for _ in $(seq 1200); do
    [ -z "$(squeue -h -j "$SJOBS" -o %i 2>/dev/null)" ] && break
    sleep 0.25
done
[ -z "$(squeue -h -j "$SJOBS" -o %i 2>/dev/null)" ] || fail "study jobs still queued after 300 s: $(squeue)"
grep -q '"resumed": true' "$WORK/study-slurm/stages/dem/$skey/manifest.json" \
    || fail "the requeued study task did not resume run 4's DEM from the checkpoint"
log_has_restart "$SARRAY/logs" 2 || fail "no log of the requeued run of study task 2: $(tail -n 3 "$SARRAY"/logs/variants-*_2.out 2>&1)"
slurm_runs=$WORK/study-slurm/studies/tiny/study_runs.csv
[ -e "$slurm_runs" ] || fail "the study's collect job wrote no study_runs.csv (log: $(cat "$SARRAY"/logs/collect-*.out))"
diff <(strip "$WORK/study-local/studies/tiny/study_runs.csv") <(strip "$slurm_runs") \
    || fail "the Slurm study's runs CSV differs from the local one"
[ "$(grep -c ',ok,' "$slurm_runs")" = 6 ] || fail "not all 6 study runs are ok: $(cat "$slurm_runs")"
grep -q '"dem_reused": 6' "$WORK/study-slurm/studies/tiny/study_summary.json" \
    || fail "the study's collect job computed a DEM the array should have"
n=0
for d in "$WORK"/study-local/stages/dem/*/; do
    k=$(basename "$d")
    cmp "$d/probe_force_binned.csv" "$WORK/study-slurm/stages/dem/$k/probe_force_binned.csv" \
        || fail "force curve of the study's dem $k differs"
    n=$((n + 1))
done
[ "$n" = 6 ] || fail "expected 6 DEM results of the study, found $n"
say "study status after the run:"
"$SNOWPEN" --workdir "$WORK/study-slurm" status | grep -A9 'study array'
say "PASSED: 4-variant array equals the local --jobs 1 sweep; the study array equals the local study; in both, the cancelled and requeued task resumed and changed nothing"
