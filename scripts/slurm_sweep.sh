#!/usr/bin/env bash
# slurm_sweep.sh: submit a sweep (the same runs sweep.sh would run) to Slurm as one job array,
# one run per array task. Complete runs are left out; each task skips, resumes (--resume) or
# starts its run like sweep.sh does (scripts/run_one.sh), so a requeued task resumes from its
# checkpoint. Before the time limit Slurm sends SIGUSR1 (--signal=B:USR1@LEAD): the run writes a
# checkpoint and exits 75, and the task requeues itself. SIGTERM (scancel, preemption) also
# checkpoints. Resubmitting the same command later submits only what is not complete.
#
#   scripts/slurm_sweep.sh --preset table1 --partition cpu --time 24:00:00
#   scripts/slurm_sweep.sh --summary runs/.slurm/20260101-120000-1234   # after the array ran
set -euo pipefail
# shellcheck source=scripts/lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

PARTITION="" TIME="" CPUS=1 MEM=4G MAX_PARALLEL="" ACCOUNT="" QOS="" LEAD=300 JOB_NAME=sarc-sweep
SBATCH_ARGS=()

usage() {
  cat <<EOF
usage: scripts/slurm_sweep.sh [--preset NAME | --algos "..." --envs "..."] [--seeds "..."]
                              [--logdir DIR] [Slurm options] [--dry-run] [-- ARGS...]
       scripts/slurm_sweep.sh --summary SWEEP_DIR
$COMMON_USAGE
Slurm options:
  --partition P       partition (default: the cluster's default)
  --time T            time limit per run, e.g. 24:00:00 (default: the partition's); a run that
                      reaches it checkpoints and is requeued, so any limit works
  --cpus N            CPUs per run (default: $CPUS); OMP_NUM_THREADS is set to it
  --mem M             memory per run (default: $MEM; the 1M-transition replay buffer takes a few 100 MB)
  --max-parallel N    at most N runs at once (--array=...%N)
  --account A, --qos Q
  --signal-lead S     seconds before the time limit at which the run checkpoints (default: $LEAD)
  --job-name NAME     (default: $JOB_NAME)
  --sbatch-arg ARG    any other sbatch option, e.g. --sbatch-arg=--constraint=avx2 (repeatable)
  --dry-run           print the sbatch script (and the runs) instead of submitting
  --summary DIR       summarise a submitted sweep from its status files and exit
The sweep's files go to LOGDIR/.slurm/TIMESTAMP/: the run list, the sbatch script, status/ and
the Slurm output of each task (logs/). The python that runs the scripts is the one on PATH at
submission (override with PYTHON=...).
EOF
}

need() { [[ $# -ge 2 ]] || die "$1 needs a value"; }
SUMMARY_DIR=""
while (( $# )); do
  case $1 in
    -h|--help) usage; exit 0 ;;
    --partition) need "$@"; PARTITION=$2; shift 2 ;;
    --time) need "$@"; TIME=$2; shift 2 ;;
    --cpus) need "$@"; CPUS=$2; shift 2 ;;
    --mem) need "$@"; MEM=$2; shift 2 ;;
    --max-parallel) need "$@"; MAX_PARALLEL=$2; shift 2 ;;
    --account) need "$@"; ACCOUNT=$2; shift 2 ;;
    --qos) need "$@"; QOS=$2; shift 2 ;;
    --signal-lead) need "$@"; LEAD=$2; shift 2 ;;
    --job-name) need "$@"; JOB_NAME=$2; shift 2 ;;
    --sbatch-arg) need "$@"; SBATCH_ARGS+=("$2"); shift 2 ;;
    --sbatch-arg=*) SBATCH_ARGS+=("${1#*=}"); shift ;;
    --summary) need "$@"; SUMMARY_DIR=$2; shift 2 ;;
    *) parse_common_option "$@" || die "unknown option '$1' (see --help)"; shift "$COMMON_SHIFT" ;;
  esac
done

if [[ -n $SUMMARY_DIR ]]; then
  [[ -f $SUMMARY_DIR/runs.tsv ]] || die "$SUMMARY_DIR is not a sweep directory (no runs.tsv)"
  SUMMARY_MISSING_OK=1 SUMMARY_MISSING_LABEL="not finished (pending or running)"
  summarize "$SUMMARY_DIR/runs.tsv" "$SUMMARY_DIR/status"
  exit "$SUMMARY_RC"
fi
[[ $CPUS =~ ^[1-9][0-9]*$ ]] || die "--cpus must be a positive integer"
[[ -z $MAX_PARALLEL || $MAX_PARALLEL =~ ^[1-9][0-9]*$ ]] || die "--max-parallel must be a positive integer"
[[ $LEAD =~ ^[0-9]+$ ]] || die "--signal-lead must be a number of seconds"

WORK=$(mktemp -d "${TMPDIR:-/tmp}/sarc-slurm.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
build_run_list "$WORK/all.tsv"
# Leave complete runs out of the array.
: >"$WORK/runs.tsv"
N_ALL=$(wc -l <"$WORK/all.tsv")
while IFS= read -r line; do
  parse_run "$line"
  [[ $(run_state "$RUN_DIR" "$(total_steps_of "${RUN_ARGS[@]}")") == complete ]] || echo "$line" >>"$WORK/runs.tsv"
done <"$WORK/all.tsv"
N=$(wc -l <"$WORK/runs.tsv")
if (( N == 0 )); then echo "all $N_ALL runs are complete: nothing to submit"; exit 0; fi

SWEEP_DIR="$LOGDIR/.slurm/$(date +%Y%m%d-%H%M%S)-$$"
SWEEP_ABS="$(pwd)/$SWEEP_DIR"; [[ $LOGDIR == /* ]] && SWEEP_ABS=$SWEEP_DIR
PYTHON_ABS=$(command -v "$PYTHON" || echo "$PYTHON")

# sbatch_script: the job array script, on stdout.
sbatch_script() {
  local a
  echo "#!/bin/bash"
  echo "#SBATCH --job-name=$JOB_NAME"
  echo "#SBATCH --array=0-$(( N - 1 ))${MAX_PARALLEL:+%$MAX_PARALLEL}"
  echo "#SBATCH --ntasks=1"
  echo "#SBATCH --cpus-per-task=$CPUS"
  echo "#SBATCH --mem=$MEM"
  [[ -z $TIME ]] || echo "#SBATCH --time=$TIME"
  [[ -z $PARTITION ]] || echo "#SBATCH --partition=$PARTITION"
  [[ -z $ACCOUNT ]] || echo "#SBATCH --account=$ACCOUNT"
  [[ -z $QOS ]] || echo "#SBATCH --qos=$QOS"
  echo "#SBATCH --chdir=$(pwd)"
  echo "#SBATCH --output=$SWEEP_ABS/logs/%A_%a.out"
  echo "#SBATCH --open-mode=append"
  echo "#SBATCH --requeue"
  echo "#SBATCH --signal=B:USR1@$LEAD"
  for a in "${SBATCH_ARGS[@]}"; do echo "#SBATCH $a"; done
  cat <<EOF
# $N runs of a sarc sweep; one per array task. Written by scripts/slurm_sweep.sh.
set -euo pipefail
export PYTHON=$(printf '%q' "$PYTHON_ABS")
export SARC_SCRIPTS_DIR=$(printf '%q' "$SCRIPTS_DIR")
export SARC_SWEEP_STATUS_DIR=$(printf '%q' "$SWEEP_ABS/status")
export SARC_SWEEP_RESULTS=$(printf '%q' "$RESULTS") SARC_SWEEP_LOGDIR=$(printf '%q' "$LOGDIR")
export OMP_NUM_THREADS=\${SLURM_CPUS_PER_TASK:-$CPUS} MKL_NUM_THREADS=\${SLURM_CPUS_PER_TASK:-$CPUS}
# run_one.sh skips, resumes or starts the run; on SIGUSR1 it checkpoints and requeues the task.
exec bash $(printf '%q' "$SCRIPTS_LIB_DIR/run_one.sh") $(printf '%q' "$SWEEP_ABS/runs.tsv") "\$SLURM_ARRAY_TASK_ID"
EOF
}

if (( DRY_RUN )); then
  PYTHON=$PYTHON_ABS
  sbatch_script
  echo "# the $N runs (array task i runs line i of $SWEEP_DIR/runs.tsv; $(( N_ALL - N )) complete runs left out):"
  i=0
  while IFS= read -r line; do
    parse_run "$line"; run_command; echo "# $i: $(quote_cmd "${CMD[@]}")"; i=$(( i + 1 ))
  done <"$WORK/runs.tsv"
  exit 0
fi

command -v sbatch >/dev/null || die "sbatch not found: is this a Slurm login node?"
mkdir -p "$SWEEP_DIR/logs" "$SWEEP_DIR/status"
cp "$WORK/runs.tsv" "$SWEEP_DIR/runs.tsv"
sbatch_script >"$SWEEP_DIR/job.sbatch"
JOB_ID=$(sbatch --parsable "$SWEEP_DIR/job.sbatch")
JOB_ID=${JOB_ID%%;*}
echo "$JOB_ID" >"$SWEEP_DIR/job_id"
echo "submitted job array $JOB_ID: $N runs ($(( N_ALL - N )) complete runs left out)"
echo "  sweep files: $SWEEP_DIR (Slurm output in logs/, run output in RUN_DIR/sweep.log)"
echo "  progress:    squeue -j $JOB_ID;  scripts/slurm_sweep.sh --summary $SWEEP_DIR"
