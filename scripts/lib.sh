# shellcheck shell=bash
# shellcheck disable=SC2034  # the variables set here are used by the scripts that source this
# Shared by sweep.sh, slurm_sweep.sh and run_one.sh: the common options, the run list (which
# runs a sweep is made of), the state of a run directory, and the end-of-sweep summary.
#
# A run list is a file with one run per line, fields separated by tabs:
#     RUN_DIR  SCRIPT_PATH  ARG...
# run_one.sh LIST INDEX executes line INDEX (0-based) of it; sweep.sh runs all lines with a
# pool of workers, slurm_sweep.sh as one Slurm job array (one line per array task).

if (( BASH_VERSINFO[0] < 4 || (BASH_VERSINFO[0] == 4 && BASH_VERSINFO[1] < 3) )); then
  echo "$(basename "$0"): needs bash >= 4.3 (this is $BASH_VERSION)" >&2; exit 2
fi
SCRIPTS_LIB_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# shellcheck source=scripts/presets.sh
source "$SCRIPTS_LIB_DIR/presets.sh"

# Where the algorithm scripts live (tests point this at stand-ins) and which python runs them.
SCRIPTS_DIR=${SARC_SCRIPTS_DIR:-$(cd "$SCRIPTS_LIB_DIR/.." && pwd)}
PYTHON=${PYTHON:-python}

die() { echo "$(basename "$0"): error: $*" >&2; exit 2; }
note() { echo "$(basename "$0"): $*" >&2; }

# ---- common options ----------------------------------------------------------------------
ALGOS="sarc sac td3 ddpg"; ALGOS_SET=0
ENVS=""; SEEDS="0 1 2 3 4"; LOGDIR=runs; PRESET_NAMES=""; DRY_RUN=0
# --results DIR (absolute once parsed); run_one.sh gets it, and LOGDIR, from the environment.
RESULTS=${SARC_SWEEP_RESULTS:-}; [[ -z ${SARC_SWEEP_LOGDIR:-} ]] || LOGDIR=$SARC_SWEEP_LOGDIR
EXTRA_ARGS=()

COMMON_USAGE="Runs: every (algorithm, task, seed) combination, or a preset of the paper's experiments.
  --algos \"A B ...\"   algorithm scripts (default: \"sarc sac td3 ddpg\"); with --preset, keeps the
                      preset's variants whose script or exp name is listed
  --envs \"E F ...\"    tasks (required without --preset; with --preset, replaces its tasks)
  --seeds \"S ...\"     seeds (default: \"0 1 2 3 4\")
  --logdir DIR        parent of the run directories (default: runs); the study presets'
                      runs go to DIR/PRESET/
  --results DIR       keep each finished run's progress.csv and config.json in DIR (the same
                      layout as under --logdir, e.g. DIR/mechanism/walker-stand__sac__s0/), and
                      count a run as complete when DIR holds it to its last step, whatever
                      --logdir holds: sweeps that span machines or sessions carry on from DIR
  --preset \"P ...\"    one or more of: $PRESETS (see --list-presets)
  --dry-run           print what would run, run nothing
  --list-presets      describe the presets and exit
  -- ARGS...          passed to every run, after the preset's flags (so they override them)
A run is complete when its directory holds final_model.pt: it is skipped. One with a checkpoint
is resumed (--resume). One without a checkpoint but with other files is moved aside to
DIR.stale-TIMESTAMP (never deleted) and started afresh. Each run's output is appended to
RUN_DIR/sweep.log. Environment: SARC_SCRIPTS_DIR (where sarc.py etc. are; default: the repo),
PYTHON (default: python)."

list_presets() {
  local p
  for p in $PRESETS; do printf '  %-10s %s\n' "$p" "$(preset_describe "$p")"; done
}

# parse_common_option "$@": handle one common option at the front of "$@". Sets COMMON_SHIFT to
# the number of words used, or returns 1 if the option is not a common one.
parse_common_option() {
  local opt=$1 val=""
  if [[ $opt == --*=* ]]; then val=${opt#*=}; opt=${opt%%=*}; COMMON_SHIFT=1
  else val=${2-}; COMMON_SHIFT=2; fi
  case $opt in
    --algos|--envs|--seeds|--logdir|--preset|--results)
      if [[ $COMMON_SHIFT == 2 && $# -lt 2 ]]; then die "$opt needs a value"; fi ;;
  esac
  case $opt in
    --algos)  ALGOS=$val; ALGOS_SET=1 ;;
    --envs)   ENVS=$val ;;
    --seeds)  SEEDS=$val ;;
    --logdir) [[ -n $val ]] || die "--logdir needs a value"
              LOGDIR=$val; [[ $LOGDIR == / ]] || LOGDIR=${LOGDIR%/} ;;
    --results) [[ -n $val ]] || die "--results needs a value"
               RESULTS=$(realpath -m -- "$val") ;;
    --preset) PRESET_NAMES="$PRESET_NAMES $val" ;;
    --dry-run) DRY_RUN=1; COMMON_SHIFT=1 ;;
    --list-presets) list_presets; exit 0 ;;
    --) shift; EXTRA_ARGS=("$@"); COMMON_SHIFT=$(( $# + 1 )) ;;
    *) return 1 ;;
  esac
}

# ---- the run list ------------------------------------------------------------------------
# _select_variants: fill VARIANT_LINES with "ENVS|SUBDIR|SCRIPT EXP_NAME [FLAGS...]", one per
# variant (with the preset's shared flags; SUBDIR: the folder under LOGDIR, usually empty), from
# --preset/--algos/--envs.
_select_variants() {
  local p envs line script exp
  VARIANT_LINES=()
  if [[ -z ${PRESET_NAMES// /} ]]; then
    [[ -n ${ENVS// /} ]] || die "give --envs \"TASK ...\" or --preset NAME (one of: $PRESETS)"
    for script in $ALGOS; do VARIANT_LINES+=("$ENVS||$script $script"); done
    return 0
  fi
  for p in $PRESET_NAMES; do
    preset_describe "$p" >/dev/null || die "unknown preset '$p' (one of: $PRESETS)"
    envs=${ENVS:-$(preset_envs "$p")}
    while read -r line; do
      read -r script exp _ <<<"$line"
      if (( ALGOS_SET )) && ! [[ " $ALGOS " == *" $script "* || " $ALGOS " == *" $exp "* ]]; then continue; fi
      VARIANT_LINES+=("$envs|$(preset_subdir "$p")|$line $(preset_flags "$p")")
    done < <(preset_variants "$p")
  done
  (( ${#VARIANT_LINES[@]} )) || die "no variant of preset(s)${PRESET_NAMES} left after --algos '$ALGOS'"
}

# build_run_list FILE: write the run list (seed-major, so that every task's first seeds finish
# first). Runs named twice (presets share runs) are kept once; two different commands for the
# same run directory are an error.
build_run_list() {
  local out=$1 seed envs variant env script exp rundir logdir sub entry line a n=0
  local -a flags args
  local -A seen=()
  : >"$out"
  for a in "${EXTRA_ARGS[@]}"; do
    [[ -n $a && $a != *$'\t'* ]] || die "arguments after -- must be non-empty and hold no tab"
  done
  _select_variants
  for seed in $SEEDS; do
    [[ $seed =~ ^[0-9]+$ ]] || die "seed '$seed' is not a non-negative integer"
    for line in "${VARIANT_LINES[@]}"; do
      IFS='|' read -r envs sub variant <<<"$line"
      logdir=$LOGDIR${sub:+/$sub}
      read -r script exp _ <<<"$variant"
      read -r -a flags <<<"$variant"; flags=("${flags[@]:2}")
      [[ -f $SCRIPTS_DIR/$script.py ]] || die "no $SCRIPTS_DIR/$script.py (algorithm '$script'; set SARC_SCRIPTS_DIR?)"
      for env in $envs; do
        rundir="$logdir/${env}__${exp}__s${seed}"
        args=(--env "$env" --seed "$seed" --logdir "$logdir" --exp-name "$exp" "${flags[@]}" "${EXTRA_ARGS[@]}")
        entry=$(IFS=$'\t'; echo "$rundir"$'\t'"$SCRIPTS_DIR/$script.py"$'\t'"${args[*]}")
        if [[ -n ${seen[$rundir]+x} ]]; then
          [[ ${seen[$rundir]} == "$entry" ]] || die "$rundir is asked for with different flags by the presets given"
          continue
        fi
        seen[$rundir]=$entry
        echo "$entry" >>"$out"; n=$((n + 1))
      done
    done
  done
  (( n > 0 )) || die "the selection is empty"
}

# parse_run LINE: sets RUN_DIR, RUN_SCRIPT and RUN_ARGS (array) from a line of a run list.
parse_run() {
  local -a f
  IFS=$'\t' read -r -a f <<<"$1"
  RUN_DIR=${f[0]}; RUN_SCRIPT=${f[1]}; RUN_ARGS=("${f[@]:2}")
}

# read_run LIST INDEX: parse_run of line INDEX (0-based) of LIST.
read_run() {
  local line
  line=$(sed -n "$(( $2 + 1 ))p" "$1")
  [[ -n $line ]] || die "no run $2 in $1"
  parse_run "$line"
}

# run_command: the command line of the run read by read_run, as an array CMD.
run_command() { CMD=("$PYTHON" "$RUN_SCRIPT" "${RUN_ARGS[@]}"); }

quote_cmd() { local s; s=$(printf '%q ' "$@"); echo "${s% }"; }

# ---- the state of a run directory ----------------------------------------------------------
# result_dir_of RUN_DIR: where --results keeps that run (RUN_DIR's path below LOGDIR, under RESULTS).
result_dir_of() { echo "$RESULTS/${1#"$LOGDIR"/}"; }

# in_results RUN_DIR [TOTAL_STEPS]: true when --results holds the run, to TOTAL_STEPS if given,
# or holds the run of the same name in a preset folder that stands in for RUN_DIR's
# (preset_stand_ins: e.g. results/fingerspin_legacy's 200k-step runs for table1_100k's).
in_results() {
  local r sub
  [[ -n $RESULTS ]] || return 1
  r=$(result_dir_of "$1")
  _result_reaches "$r" "${2-}" && return 0
  [[ $r == "$RESULTS"/*/* ]] || return 1
  sub=${r#"$RESULTS"/}; sub=${sub%%/*}
  for sub in $(preset_stand_ins "$sub"); do
    _result_reaches "$RESULTS/$sub/$(basename "$r")" "${2-}" && return 0
  done
  return 1
}

# _result_reaches DIR [TOTAL_STEPS]: DIR holds a config.json that is JSON and a progress.csv to
# TOTAL_STEPS. A progress.csv whose last line is cut off (no newline) or whose rows lack fields
# reaches only as far as its whole rows; a broken file is named on stderr, and never counts.
_result_reaches() {
  local last
  [[ -f $1/config.json && -f $1/progress.csv ]] || return 1
  if ! "$PYTHON" -c 'import json, sys; json.load(open(sys.argv[1]))' "$1/config.json" 2>/dev/null; then
    note "warning: $1/config.json is not JSON: the run there does not count as kept"; return 1
  fi
  [[ -n ${2-} ]] || return 0
  if [[ -n $(tail -c1 "$1/progress.csv") ]]; then
    note "warning: $1/progress.csv ends in a cut-off line: the run there does not count as kept"; return 1
  fi
  last=$(awk -F, 'NR == 1 { n = NF; next } NF == n && $2 != "" { s = $2 } END { print s + 0 }' "$1/progress.csv")
  (( last >= $2 ))
}

# save_result RUN_DIR: copy the finished run's progress.csv and config.json to --results (a
# complete copy or none: written beside, then renamed into place). The kept config.json leaves
# out args.logdir, a path of the machine the run ran on: the copy's place in --results says where
# it belongs.
save_result() {
  local r tmp
  r=$(result_dir_of "$1")
  mkdir -p "$(dirname "$r")" && tmp=$(mktemp -d "$r.tmp.XXXXXX") || return 1
  if ! { cp "$1/progress.csv" "$tmp/" && strip_logdir "$1/config.json" "$tmp/config.json"; }; then
    rm -rf "$tmp"; return 1
  fi
  rm -rf "$r" && mv "$tmp" "$r"
}

# strip_logdir SRC DEST: SRC's config.json without args.logdir, key order and layout kept.
strip_logdir() {
  "$PYTHON" -c 'import json, sys
c = json.load(open(sys.argv[1]))
c.get("args", {}).pop("logdir", None)
with open(sys.argv[2], "w") as f:
    json.dump(c, f, indent=2)' "$1" "$2"
}

# run_state DIR [TOTAL_STEPS]: complete (final_model.pt, or held by --results to TOTAL_STEPS),
# resume (a checkpoint, no final model), stale (other files, no checkpoint: the algorithm scripts
# refuse such a directory) or fresh.
run_state() {
  local d=$1
  if [[ -e $d/final_model.pt ]] || in_results "$d" "${2-}"; then echo complete
  elif [[ -e $d/checkpoint.pt || -e $d/checkpoint.prev.pt || -e $d/checkpoint.pt.new ]]; then echo resume
  elif [[ -d $d && -n $(find "$d" -mindepth 1 -maxdepth 1 ! -name sweep.log -print -quit) ]]; then echo stale
  else echo fresh; fi
}

# total_steps_of ARGS...: the last --total-steps value in ARGS, or empty.
total_steps_of() {
  local v="" prev=""
  for a in "$@"; do
    if [[ $prev == --total-steps ]]; then v=$a; fi
    if [[ $a == --total-steps=* ]]; then v=${a#*=}; fi
    prev=$a
  done
  echo "$v"
}

# dry_run LIST [SPS]: print each pending run's command (complete runs as comments) and a count;
# with SPS (env steps per second of one run), the CPU-hours the pending runs need.
dry_run() {
  local list=$1 sps=${2-} n line state pending=0 complete=0 steps unknown=0 total=0
  n=$(wc -l <"$list")
  while IFS= read -r line; do
    parse_run "$line"; run_command
    state=$(run_state "$RUN_DIR" "$(total_steps_of "${RUN_ARGS[@]}")")
    case $state in
      complete) echo "# complete, skipped: $RUN_DIR"; complete=$((complete + 1)); continue ;;
      resume) CMD+=(--resume) ;;
      stale) echo "# would move aside (no checkpoint): $RUN_DIR" ;;
    esac
    quote_cmd "${CMD[@]}"
    pending=$((pending + 1))
    steps=$(total_steps_of "${RUN_ARGS[@]}")
    if [[ -n $steps ]]; then total=$((total + steps)); else unknown=$((unknown + 1)); fi
  done <"$list"
  note "$n runs: $pending to run, $complete complete"
  if [[ -n $sps ]]; then
    local hours
    hours=$(awk -v s="$total" -v r="$sps" 'BEGIN { printf "%.1f", s / r / 3600 }')
    note "pending: $total env steps = $hours CPU-hours (one run per core) at $sps steps/s per run$( ((unknown)) && echo "; $unknown runs use the script's default --total-steps, not counted")"
  fi
}

# ---- status files and the summary ----------------------------------------------------------
# run_one.sh writes STATUS_DIR/INDEX: "STATUS<tab>EXIT_CODE<tab>SECONDS<tab>RUN_DIR<tab>COMMAND",
# STATUS one of done, skipped, failed, interrupted.

# summarize LIST STATUS_DIR: print the summary; set SUMMARY_RC to 1 if any run failed, else 75 if
# any was interrupted or has no status yet, else 0. A run without a status line counts as failed
# (its worker died) unless SUMMARY_MISSING_OK=1 (then as SUMMARY_MISSING_LABEL: "not started").
summarize() {
  local list=$1 dir=$2 n i=-1 line status rc secs rundir cmd
  local done=0 skipped=0 failed=0 interrupted=0 notrun=0
  local -a failed_lines=() interrupted_lines=()
  n=$(wc -l <"$list")
  while IFS= read -r line; do
    i=$(( i + 1 ))
    if [[ ! -s $dir/$i ]]; then
      parse_run "$line"; run_command
      if (( ${SUMMARY_MISSING_OK:-0} )); then notrun=$((notrun + 1))
      else failed=$((failed + 1)); failed_lines+=("  [no status: the run's worker died] $(quote_cmd "${CMD[@]}")"); fi
      continue
    fi
    IFS=$'\t' read -r status rc secs rundir cmd <"$dir/$i"
    case $status in
      done) done=$((done + 1)) ;;
      skipped) skipped=$((skipped + 1)) ;;
      interrupted) interrupted=$((interrupted + 1)); interrupted_lines+=("  $rundir (checkpoint written; the next sweep resumes it)") ;;
      *) failed=$((failed + 1))
         if [[ $rc == locked ]]; then failed_lines+=("  [another sweep is running it] $cmd"); continue; fi
         failed_lines+=("  [exit $rc] $cmd" "      log: $rundir/sweep.log: $(grep -v '^=== ' "$rundir/sweep.log" 2>/dev/null | tail -n 1 | cut -c1-200)") ;;
    esac
  done <"$list"
  echo "== sweep summary: $n runs: $done done, $skipped skipped (complete), $failed failed, $interrupted interrupted$( ((notrun)) && echo ", $notrun ${SUMMARY_MISSING_LABEL:-not started}")"
  if (( failed )); then echo "failed runs:"; printf '%s\n' "${failed_lines[@]}"; fi
  if (( interrupted )); then echo "interrupted runs:"; printf '%s\n' "${interrupted_lines[@]}"; fi
  if (( failed )); then SUMMARY_RC=1; elif (( interrupted || notrun )); then SUMMARY_RC=75; else SUMMARY_RC=0; fi
}
