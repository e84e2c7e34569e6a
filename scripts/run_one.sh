#!/usr/bin/env bash
# run_one.sh LIST INDEX: execute run INDEX (0-based line) of a sweep run list (see lib.sh).
#
# Used by sweep.sh (one per worker) and by the Slurm job array (one per array task). Skips a
# complete run (final_model.pt; copied to --results first if it is not there yet), resumes one
# with a checkpoint (--resume), moves a directory without a checkpoint aside to
# DIR.stale-TIMESTAMP and starts afresh. The run's output is
# appended to RUN_DIR/sweep.log. SIGTERM/SIGINT are passed on to the run, which writes a
# checkpoint and exits 75 ("interrupted"); SIGUSR1 too, and then, inside a Slurm job, the job is
# requeued (scontrol requeue) so that it resumes from that checkpoint. A lock (LOGDIR/.sweep-locks/NAME.lock, flock) keeps
# two sweeps from running the same run at once.
#
# Environment: PYTHON, SARC_SWEEP_STATUS_DIR (where to write the status line for the summary),
# SARC_SWEEP_RESULTS and SARC_SWEEP_LOGDIR (--results: skip a run it holds, copy a finished one),
# SARC_SWEEP_QUIET=1 (no progress line on stdout).
set -euo pipefail
# shellcheck source=scripts/lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

[[ $# == 2 ]] || die "usage: run_one.sh LIST INDEX"
LIST=$1 INDEX=$2
read_run "$LIST" "$INDEX"
run_command
NAME=$(basename "$RUN_DIR")
N=$(wc -l <"$LIST")
START=$SECONDS

# report STATUS RC: write the status line and a progress line.
report() {
  local status=$1 rc=$2 secs=$(( SECONDS - START ))
  if [[ -n ${SARC_SWEEP_STATUS_DIR:-} ]]; then
    printf '%s\t%s\t%s\t%s\t%s\n' "$status" "$rc" "$secs" "$RUN_DIR" "$(quote_cmd "${CMD[@]}")" \
      >"$SARC_SWEEP_STATUS_DIR/$INDEX"
  fi
  if [[ ${SARC_SWEEP_QUIET:-0} != 1 ]]; then
    printf '[%d/%d] %-11s %5ss  %s%s\n' "$(( INDEX + 1 ))" "$N" "$status" "$secs" "$NAME" \
      "$( [[ $status == failed ]] && if [[ $rc == locked ]]; then echo "  (another sweep is running it)"
          else echo "  (exit $rc, see $RUN_DIR/sweep.log)"; fi)"
  fi
}

# keep_result NOTE: copy the finished run to --results; on failure (e.g. a full disk) report it
# and exit 1, the run itself staying complete in RUN_DIR.
keep_result() {
  if ! save_result "$RUN_DIR" 2>>"$RUN_DIR/sweep.log"; then
    echo "=== could not copy progress.csv and config.json to $(result_dir_of "$RUN_DIR") (see above); the run is complete in $RUN_DIR" >>"$RUN_DIR/sweep.log"
    report failed results-copy
    exit 1
  fi
  echo "=== kept progress.csv and config.json in $(result_dir_of "$RUN_DIR")$1" >>"$RUN_DIR/sweep.log"
}

LOCK_DIR="$(dirname "$RUN_DIR")/.sweep-locks"
mkdir -p "$LOCK_DIR"
exec 9>"$LOCK_DIR/$NAME.lock"
if command -v flock >/dev/null && ! flock -n 9; then
  report failed locked
  exit 1
fi

case $(run_state "$RUN_DIR" "$(total_steps_of "${RUN_ARGS[@]}")") in
  complete)
    # finished but never copied (e.g. the session ended between the two): copy it now
    if [[ -n $RESULTS && -e $RUN_DIR/final_model.pt ]] && ! in_results "$RUN_DIR" "$(total_steps_of "${RUN_ARGS[@]}")"; then
      keep_result " (the run was complete)"
    fi
    report skipped 0; exit 0 ;;
  resume) CMD+=(--resume); ACTION=resume ;;
  stale)
    STALE="$RUN_DIR.stale-$(date +%Y%m%d-%H%M%S)"
    mv "$RUN_DIR" "$STALE"
    echo "$NAME: no checkpoint to resume from; moved the old directory to $STALE" >&2
    ACTION=fresh ;;
  *) ACTION=fresh ;;
esac

mkdir -p "$RUN_DIR"
LOG="$RUN_DIR/sweep.log"
{
  echo "=== $(date '+%Y-%m-%d %H:%M:%S') sweep ($ACTION) on $(hostname)${SLURM_JOB_ID:+, slurm job $SLURM_JOB_ID${SLURM_ARRAY_TASK_ID:+ task $SLURM_ARRAY_TASK_ID}${SLURM_RESTART_COUNT:+ restart $SLURM_RESTART_COUNT}}"
  echo "=== $(quote_cmd "${CMD[@]}")"
} >>"$LOG"

# SIGTERM/SIGINT: pass SIGTERM on (the run checkpoints and exits 75). SIGUSR1 (sent by Slurm
# before the time limit, see slurm_sweep.sh): the same, then requeue this array task.
PID="" TRAPPED=0 STOP=0 REQUEUE=0
# shellcheck disable=SC2317  # called by the traps
on_signal() { TRAPPED=1 STOP=1; [[ -z $PID ]] || kill -TERM "$PID" 2>/dev/null || true; }
trap on_signal TERM INT
trap 'REQUEUE=1; on_signal' USR1
RC=75
if (( ! STOP )); then
  "${CMD[@]}" >>"$LOG" 2>&1 </dev/null &  # inherits the lock: held while the run lives
  PID=$!
  (( ! STOP )) || kill -TERM "$PID" 2>/dev/null || true
  while :; do
    TRAPPED=0
    RC=0; wait "$PID" || RC=$?
    # wait returns >128 when a trapped signal interrupts it: the run may still be checkpointing
    (( TRAPPED && RC > 128 )) || break
  done
fi
trap - TERM INT USR1
echo "=== exit $RC after $(( SECONDS - START ))s" >>"$LOG"

if (( RC == 0 )) && [[ -e $RUN_DIR/final_model.pt ]]; then
  if [[ -n $RESULTS ]]; then
    keep_result ""
  fi
  report "done" 0
elif (( RC == 75 )); then
  report interrupted 75
  if (( REQUEUE )) && [[ -n ${SLURM_JOB_ID:-} ]]; then
    TASK=${SLURM_ARRAY_JOB_ID:+${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}}
    echo "$NAME: time limit near, checkpoint written: requeueing ${TASK:-$SLURM_JOB_ID}" | tee -a "$LOG"
    scontrol requeue "${TASK:-$SLURM_JOB_ID}"
  fi
else report failed "$RC"; fi
exit "$RC"
