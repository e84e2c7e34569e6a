#!/usr/bin/env bash
# sweep.sh: run many (algorithm, task, seed) combinations on this machine, each as its own
# process, a few at a time. Complete runs are skipped and interrupted ones resumed, so rerunning
# the same command continues a sweep. Ends with a summary and a non-zero exit if a run failed.
#
#   scripts/sweep.sh --preset table1                        # the paper's Table 1: 120 runs
#   scripts/sweep.sh --preset mechanism --results results   # 100k-step study, kept in results/
#   scripts/sweep.sh --algos "sarc sac" --envs walker-stand --seeds "0 1" -- --total-steps 20000
set -euo pipefail
# shellcheck source=scripts/lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

ncores() { nproc 2>/dev/null || getconf _NPROCESSORS_ONLN 2>/dev/null || echo 1; }
JOBS=$(ncores)
SPS=""

usage() {
  cat <<EOF
usage: scripts/sweep.sh [--preset NAME | --algos "..." --envs "..."] [--seeds "..."] [--jobs N]
                        [--logdir DIR] [--dry-run [--sps N]] [-- ARGS...]
$COMMON_USAGE
Local options:
  --jobs N            runs at once (default: the number of cores, $(ncores) here); each run gets
                      OMP_NUM_THREADS = cores / N (at least 1) unless OMP_NUM_THREADS is set
  --sps N             with --dry-run: also print the CPU-hours the pending runs take at N env
                      steps per second per run
Exit status: 0 all runs complete, 1 a run failed, 2 bad usage, 75 interrupted (rerun to resume).
EOF
}

while (( $# )); do
  case $1 in
    -h|--help) usage; exit 0 ;;
    --jobs) [[ $# -ge 2 ]] || die "--jobs needs a value"; JOBS=$2; shift 2 ;;
    --jobs=*) JOBS=${1#*=}; shift ;;
    --sps) [[ $# -ge 2 ]] || die "--sps needs a value"; SPS=$2; shift 2 ;;
    --sps=*) SPS=${1#*=}; shift ;;
    *) parse_common_option "$@" || die "unknown option '$1' (see --help)"; shift "$COMMON_SHIFT" ;;
  esac
done
[[ $JOBS =~ ^[1-9][0-9]*$ ]] || die "--jobs must be a positive integer, got '$JOBS'"
[[ -z $SPS || $SPS =~ ^[0-9]+([.][0-9]+)?$ ]] || die "--sps must be a number, got '$SPS'"

WORK=$(mktemp -d "${TMPDIR:-/tmp}/sarc-sweep.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
LIST=$WORK/runs.tsv
build_run_list "$LIST"
if (( DRY_RUN )); then dry_run "$LIST" "$SPS"; exit 0; fi

N=$(wc -l <"$LIST")
mkdir -p "$LOGDIR" "$WORK/status"
export SARC_SWEEP_STATUS_DIR=$WORK/status PYTHON SARC_SWEEP_RESULTS=$RESULTS SARC_SWEEP_LOGDIR=$LOGDIR
THREADS=$(( $(ncores) / JOBS )); (( THREADS >= 1 )) || THREADS=1
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-$THREADS}
export MKL_NUM_THREADS=${MKL_NUM_THREADS:-$OMP_NUM_THREADS}
echo "== sweep: $N runs in $LOGDIR, $JOBS at a time, OMP_NUM_THREADS=$OMP_NUM_THREADS; each run logs to RUN_DIR/sweep.log"

# On SIGTERM/SIGINT: start nothing more, pass SIGTERM to the running runs (each writes a
# checkpoint and exits 75), wait for them, then summarise.
SWEEP_STOPPED=0 SUMMARY_MISSING_OK=0
# shellcheck disable=SC2317  # called by the trap
stop() {
  SWEEP_STOPPED=1 SUMMARY_MISSING_OK=1
  local pid
  for pid in $(jobs -rp); do kill -TERM "$pid" 2>/dev/null || true; done
}
trap stop TERM INT
running() { jobs -rp | wc -l; }

i=0
while (( i < N && ! SWEEP_STOPPED )); do
  while (( $(running) >= JOBS && ! SWEEP_STOPPED )); do wait -n || true; done
  (( SWEEP_STOPPED )) && break
  bash "$SCRIPTS_LIB_DIR/run_one.sh" "$LIST" "$i" &
  i=$(( i + 1 ))
done
while (( $(running) > 0 )); do wait -n || true; done
wait || true

summarize "$LIST" "$SARC_SWEEP_STATUS_DIR"
exit "$SUMMARY_RC"
