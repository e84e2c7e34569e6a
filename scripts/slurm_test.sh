#!/usr/bin/env bash
# slurm_test.sh: test scripts/slurm_sweep.sh against a real single-node Slurm started here.
#
# Starts munged, slurmctld and slurmd on localhost (as root, from a generated minimal
# slurm.conf in a temporary folder, on ports of its own: it leaves any other Slurm alone), then
#  1. submits a 2-run tiny sweep (sarc, sac) as a job array and waits until both runs are
#     complete (final_model.pt) and the sweep summary says so;
#  2. resubmits it: nothing is left to submit;
#  3. requeue paths, with the stand-in algorithm tests/fake_algo.py: a task sent SIGUSR1 (what
#     Slurm sends before the time limit) checkpoints, requeues itself and resumes; a task
#     requeued by Slurm (scontrol requeue: SIGTERM) also resumes from its checkpoint.
# Stops the daemons (by their pid files) and removes the folder at the end.
#
#   scripts/slurm_test.sh [--install] [--require] [--keep] [--env ENV]
#     --install   apt-get install slurm-wlm munge if missing (Debian/Ubuntu; a failed install skips)
#     --require   fail (exit 1) instead of skipping (exit 0) when Slurm can't be run here
#     --keep      keep the temporary folder (logs, slurm.conf) for inspection
#     --env ENV   task of step 1 (default: Pendulum-v1)
# Environment: SARC_SCRIPTS_DIR (algorithm scripts of step 1; default: the repo's), PYTHON.
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
REPO=$(cd "$HERE/.." && pwd)
INSTALL=0 REQUIRE=0 KEEP=0 ENV_ID=Pendulum-v1
while (( $# )); do
  case $1 in
    --install) INSTALL=1 ;;
    --require) REQUIRE=1 ;;
    --keep) KEEP=1 ;;
    --env) ENV_ID=$2; shift ;;
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) echo "slurm_test.sh: unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
TINY=(--total-steps 300 --steps-per-epoch 150 --start-steps 100 --update-after 100 --update-every 50
      --eval-episodes 1 --max-ep-len 100)

skip() {
  echo "slurm_test.sh: SKIPPED: $*"
  if (( REQUIRE )); then exit 1; fi
  exit 0
}
fail() { echo "slurm_test.sh: FAILED: $*" >&2; show_logs; exit 1; }
log() { echo "slurm_test.sh: [$(( SECONDS ))s] $*"; }

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  if (( INSTALL )); then
    log "installing slurm-wlm and munge"
    if ! { DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null &&
           DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null; }; then
      skip "apt-get install slurm-wlm munge failed"
    fi
  else
    skip "slurmctld/munged not installed (apt-get install slurm-wlm munge, or pass --install)"
  fi
fi
[[ $(id -u) == 0 ]] || skip "needs root (the test cluster runs slurmd as root)"

T=$(mktemp -d /tmp/sarc-slurm-test.XXXXXX)
chmod 755 "$T"
mkdir -p "$T/munge" "$T/state" "$T/spool" "$T/log" "$T/work"
chmod 700 "$T/munge"

# alive PID: the process exists and is not a zombie.
alive() { [[ -r /proc/$1/status ]] && ! grep -q '^State:[[:space:]]*Z' "/proc/$1/status" 2>/dev/null; }
stop_daemons() {
  local f pid i
  for f in "$T/slurmd.pid" "$T/slurmctld.pid" "$T/munge/munged.pid"; do
    [[ -s $f ]] || continue
    pid=$(cat "$f")
    kill "$pid" 2>/dev/null || continue
    for (( i = 0; i < 100; i++ )); do alive "$pid" || break; sleep 0.1; done
  done
}
show_logs() {
  local f
  for f in "$T"/log/*.log; do [[ -f $f ]] && { echo "--- $f"; tail -n 20 "$f"; }; done
  for f in "$T"/work/runs/.slurm/*/logs/*.out; do [[ -f $f ]] && { echo "--- $f"; tail -n 20 "$f"; }; done
  return 0
}
cleanup() {
  stop_daemons
  if (( KEEP )); then echo "slurm_test.sh: kept $T"; else rm -rf "$T"; fi
}
trap cleanup EXIT

# Two free TCP ports on localhost.
read -r PORT1 PORT2 < <(python3 - <<'EOF'
import socket
socks = [socket.socket() for _ in range(2)]
for s in socks:
    s.bind(("127.0.0.1", 0))
print(*(s.getsockname()[1] for s in socks))
EOF
)
HOST=$(hostname -s)
NCPU=$(nproc)
MEM_MB=$(awk '/MemTotal/ { print int($2 / 1024 * 0.8) }' /proc/meminfo)

dd if=/dev/urandom of="$T/munge/munge.key" bs=1024 count=1 2>/dev/null
chmod 600 "$T/munge/munge.key"
munged --force --key-file="$T/munge/munge.key" --socket="$T/munge/munge.sock" \
  --pid-file="$T/munge/munged.pid" --log-file="$T/log/munged.log" --seed-file="$T/munge/seed" \
  || fail "munged did not start"

touch "$T/plugstack.conf"
cat >"$T/slurm.conf" <<EOF
ClusterName=sarctest
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=$PORT1
SlurmdPort=$PORT2
AuthType=auth/munge
AuthInfo=socket=$T/munge/munge.sock,cred_expire=5
CredType=cred/munge
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/log/slurmctld.log
SlurmdLogFile=$T/log/slurmd.log
PlugStackConfig=$T/plugstack.conf
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
SchedulerParameters=bf_interval=1,sched_interval=2
KillWait=30
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$NCPU RealMemory=$MEM_MB State=UNKNOWN
PartitionName=test Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$T/slurm.conf

slurmctld -f "$T/slurm.conf" || fail "slurmctld did not start"
slurmd -f "$T/slurm.conf" -N "$HOST" || fail "slurmd did not start"
for (( i = 0; i < 60; i++ )); do
  [[ $(sinfo -h -o %t 2>/dev/null) == idle ]] && break
  sleep 0.5
done
[[ $(sinfo -h -o %t 2>/dev/null) == idle ]] || fail "the node did not become idle: $(sinfo 2>&1)"
log "slurm is up: $(sinfo -h -o '%P %D %t %c CPUs')"

# wait_job ID [TIMEOUT]: until the job (all array tasks) has left the queue.
wait_job() {
  local id=$1 timeout=${2:-300} t0=$SECONDS
  while [[ -n $(squeue -h -j "$id" 2>/dev/null) ]]; do
    (( SECONDS - t0 < timeout )) || fail "job $id still queued after ${timeout}s: $(squeue -j "$id")"
    sleep 1
  done
}
# submit ARGS...: run slurm_sweep.sh, print its output, set SWEEP_DIR and JOB_ID.
submit() {
  local out
  out=$(bash "$HERE/slurm_sweep.sh" "$@") || fail "slurm_sweep.sh $* failed: $out"
  echo "$out"
  SWEEP_DIR=$(sed -n 's/^  sweep files: \([^ ]*\) .*/\1/p' <<<"$out")
  JOB_ID=$(sed -n 's/^submitted job array \([0-9]*\).*/\1/p' <<<"$out")
}
# task_state JOB_TASK: the state of one array task (e.g. RUNNING), empty once it has left.
task_state() { squeue -h -j "$1" -o %T 2>/dev/null | head -n 1; }

cd "$T/work"

# --- 1. a 2-run sweep to completion ---------------------------------------------------------
log "1. tiny sweep: sarc, sac on $ENV_ID, seed 0, via the job array"
submit --algos "sarc sac" --envs "$ENV_ID" --seeds 0 --logdir runs --cpus 1 --mem 1000M -- "${TINY[@]}"
[[ -n $JOB_ID ]] || fail "no job id"
wait_job "$JOB_ID" 400
bash "$HERE/slurm_sweep.sh" --summary "$SWEEP_DIR" || fail "the summary reports a failure"
for a in sarc sac; do
  [[ -f runs/${ENV_ID}__${a}__s0/final_model.pt ]] || fail "runs/${ENV_ID}__${a}__s0 is not complete"
done
log "1. ok: both runs complete"

# --- 2. resubmitting submits nothing --------------------------------------------------------
out=$(bash "$HERE/slurm_sweep.sh" --algos "sarc sac" --envs "$ENV_ID" --seeds 0 --logdir runs -- "${TINY[@]}")
[[ $out == "all 2 runs are complete: nothing to submit" ]] || fail "resubmission: $out"
log "2. ok: $out"

# --- 3. requeue: SIGUSR1 before the time limit, and scontrol requeue -------------------------
FAKE=$T/fake
mkdir -p "$FAKE"
for a in sarc sac td3 ddpg; do ln -s "$REPO/tests/fake_algo.py" "$FAKE/$a.py"; done
log "3. requeue: 2 runs of the stand-in algorithm, 8 epochs of 1s each"
export SARC_SCRIPTS_DIR=$FAKE
submit --algos sac --envs "walker-stand cheetah-run" --seeds 0 --logdir fake_runs \
  --cpus 1 --mem 100M -- --total-steps 8000 --steps-per-epoch 1000 --fake-sleep 1
for task in 0 1; do
  for (( i = 0; i < 60; i++ )); do [[ $(task_state "${JOB_ID}_$task") == RUNNING ]] && break; sleep 0.5; done
done
sleep 3
scancel --batch --signal=USR1 "${JOB_ID}_0"   # what --signal=B:USR1@LEAD does before the limit
scontrol requeue "${JOB_ID}_1"                # what a preemption or an admin does
wait_job "$JOB_ID" 240
bash "$HERE/slurm_sweep.sh" --summary "$SWEEP_DIR" || fail "the summary reports a failure after requeue"
for env in walker-stand cheetah-run; do
  d=fake_runs/${env}__sac__s0
  [[ -f $d/final_model.pt ]] || fail "$d is not complete after the requeue"
  inv=$(tr '\n' ' ' <"$d/invocations.txt")
  [[ $inv == "fresh resume "* ]] || fail "$d was not resumed after the requeue: $inv"
  log "3. ok: $d: $inv"
  steps=$(tail -n +2 "$d/progress.csv" | cut -d, -f2 | tr '\n' ' ')
  [[ $steps == "1000 2000 3000 4000 5000 6000 7000 8000 " ]] || fail "$d progress steps: $steps"
done
grep -q "requeueing" fake_runs/walker-stand__sac__s0/sweep.log || fail "task 0 did not requeue itself"
log "PASSED (slurm $(sinfo -V | cut -d' ' -f2))"
