# shellcheck shell=bash
# shellcheck disable=SC2034  # the variables set here are used by the scripts that source this
# The paper's experiments (docs/design.md section 6) as sweep presets. Sourced by scripts/lib.sh.
#
# A preset is a task list and a list of variants. A variant is one line
#     SCRIPT EXP_NAME [FLAGS...]
# meaning: run SCRIPT.py with --exp-name EXP_NAME and FLAGS. Every preset run also gets
# the preset's flags (preset_flags: PAPER_FLAGS, 2M steps as in the paper, for the paper's
# experiments). The paper's presets reuse the plain exp names (sarc, sac, ...) for runs that are
# identical to table1's, so those run directories are shared: after table1, `--preset delayed`
# only has delayed SAC left to run. Our own studies (table1_100k, pybullet_100k, autotune6, envseed1[_reacherhard], envseed23_reacherhard, reacher_tld, mechanism,
# autotune, fingerspin[_legacy], kappa) run fewer steps, so their runs live in LOGDIR/PRESET/
# (preset_subdir): a 100k-step walker-stand__sac__s0 must never pass for table1's 2M-step one.

DMC_TASKS="walker-stand walker-walk finger-spin cheetah-run reacher-easy reacher-hard"
# The paper's experiments run on the physics the authors' released curves belong to: MuJoCo
# < 2.1.2's capsule inertia (envs.py's -legacyinertia tasks; the evidence: docs/reproduction.md).
LEGACY_DMC_TASKS=$(for t in $DMC_TASKS; do printf '%s ' "$t-legacyinertia"; done); LEGACY_DMC_TASKS=${LEGACY_DMC_TASKS% }
BULLET_TASKS="AntBulletEnv-v0 HalfCheetahBulletEnv-v0 HopperBulletEnv-v0 ReacherBulletEnv-v0 Walker2DBulletEnv-v0"
PAPER_FLAGS="--total-steps 2000000"
PRESETS="table1 pybullet delayed alpha qerror net400300 table1_100k pybullet_100k delayed_100k alpha_100k autotune6 envseed1 envseed1_reacherhard envseed23_reacherhard reacher_tld mechanism autotune fingerspin fingerspin_legacy kappa long_500k"
STUDY_PRESETS="table1_100k pybullet_100k delayed_100k alpha_100k autotune6 envseed1 envseed1_reacherhard envseed23_reacherhard reacher_tld mechanism autotune fingerspin fingerspin_legacy kappa long_500k"  # ours, beyond the paper (docs/design.md section 6)

# preset_describe NAME: one line for --help and --list-presets.
preset_describe() {
  case $1 in
    table1)    echo "SARC, SAC, TD3, DDPG on the 6 DMC tasks, 5 seeds, 2M steps (Table 1, Fig. 1): 120 runs" ;;
    pybullet)  echo "SARC, SAC on the 5 PyBullet tasks (Appendix A, Table 2): 50 runs" ;;
    delayed)   echo "SARC, SAC, delayed SAC (--policy-delay 2) on finger-spin, cheetah-run, walker-stand (Fig. 2): 45 runs" ;;
    alpha)     echo "SARC, SAC at alpha 0.1 and 0.4 on finger-spin, walker-stand, walker-walk (Fig. 3): 60 runs" ;;
    qerror)    echo "SARC, SAC on finger-spin, cheetah-run, walker-stand; plot q_error (Fig. 4): 30 runs" ;;
    net400300) echo "SARC, SAC with hidden sizes 400 300 on the 6 DMC and 5 PyBullet tasks (Fig. 5, Appendix B): 110 runs" ;;
    table1_100k) echo "100k steps: Table 1 (SARC, SAC, TD3, DDPG on the 6 DMC tasks, 5 seeds) on the authors' physics: 120 runs" ;;
    pybullet_100k) echo "100k steps: Appendix A (SARC, SAC on the 5 PyBullet tasks, 5 seeds): 50 runs" ;;
    delayed_100k) echo "100k steps: Fig. 2's delayed SAC (--policy-delay 2) on finger-spin, cheetah-run, walker-stand, the authors' physics (SAC and SARC: table1_100k's runs): 15 runs" ;;
    alpha_100k) echo "100k steps: Fig. 3, SARC and SAC at alpha 0.1 and 0.4 on finger-spin, walker-stand, walker-walk, the authors' physics (alpha 0.2: table1_100k's runs): 60 runs" ;;
    autotune6) echo "100k steps: sac and sarc with --autotune on the 6 DMC tasks, the authors' physics (beside table1_100k's fixed alpha): 60 runs" ;;
    envseed1)  echo "100k steps: td3 and ddpg with --env-seed 1 (one env stream for all runs, as the authors' dmc2gym) on walker-walk, reacher-easy, the authors' physics: 20 runs" ;;
    envseed1_reacherhard) echo "100k steps: sac and sarc with --env-seed 1 (the authors' one env stream) on reacher-hard, the authors' physics: 10 runs" ;;
    envseed23_reacherhard) echo "100k steps: sarc with --env-seed 2 and 3 (two more shared env streams) on reacher-hard, the authors' physics: 10 runs" ;;
    reacher_tld) echo "100k steps: sac and sarc with --time-limit-done (the authors' terminal 150-step time limit) on ReacherBulletEnv-v0: 10 runs" ;;
    mechanism) echo "100k steps: sac, sarc, sarc_kink0 (the L1 alone), sac_push2 (the push alone) on walker-stand, cheetah-run: 40 runs" ;;
    autotune)  echo "100k steps: sac and sarc with --autotune on walker-stand, cheetah-run: 20 runs" ;;
    fingerspin) echo "200k steps: sac and sarc on finger-spin: 10 runs" ;;
    fingerspin_legacy) echo "200k steps: sac and sarc on finger-spin-legacyinertia (MuJoCo < 2.1.2's capsule inertia): 10 runs" ;;
    kappa)     echo "100k steps: sarc at kappa 1, 2 and 4 (tau 3/4, 5/6, 9/10) on cheetah-run: 15 runs" ;;
    long_500k) echo "500k steps: sac and sarc at alpha 0.2 and with --autotune on cheetah-run, walker-walk, the authors' physics (docs/long_horizon.md): 40 runs" ;;
    *) return 1 ;;
  esac
}

# preset_envs NAME: the preset's tasks, space separated.
preset_envs() {
  case $1 in
    table1|table1_100k) echo "$LEGACY_DMC_TASKS" ;;
    pybullet|pybullet_100k) echo "$BULLET_TASKS" ;;
    delayed|qerror|delayed_100k) echo "finger-spin-legacyinertia cheetah-run-legacyinertia walker-stand-legacyinertia" ;;
    alpha|alpha_100k) echo "finger-spin-legacyinertia walker-stand-legacyinertia walker-walk-legacyinertia" ;;
    net400300) echo "$LEGACY_DMC_TASKS $BULLET_TASKS" ;;
    autotune6) echo "$LEGACY_DMC_TASKS" ;;
    envseed1)  echo "walker-walk-legacyinertia reacher-easy-legacyinertia" ;;
    envseed1_reacherhard|envseed23_reacherhard) echo "reacher-hard-legacyinertia" ;;
    reacher_tld) echo "ReacherBulletEnv-v0" ;;
    mechanism|autotune) echo "walker-stand cheetah-run" ;;
    fingerspin) echo "finger-spin" ;;
    fingerspin_legacy) echo "finger-spin-legacyinertia" ;;
    kappa)     echo "cheetah-run" ;;
    # cheetah-run's 20 first: sweep it with --envs cheetah-run-legacyinertia, then walker-walk
    long_500k) echo "cheetah-run-legacyinertia walker-walk-legacyinertia" ;;
    *) return 1 ;;
  esac
}

# preset_variants NAME: the preset's variants, one "SCRIPT EXP_NAME [FLAGS...]" per line.
preset_variants() {
  case $1 in
    table1|table1_100k) printf '%s\n' "sarc sarc" "sac sac" "td3 td3" "ddpg ddpg" ;;
    pybullet|pybullet_100k|qerror) printf '%s\n' "sarc sarc" "sac sac" ;;
    delayed_100k)    printf '%s\n' "sac sac_delayed --policy-delay 2" ;;
    delayed)         printf '%s\n' "sarc sarc" "sac sac" "sac sac_delayed --policy-delay 2" ;;
    alpha|alpha_100k) printf '%s\n' "sarc sarc_alpha0.1 --alpha 0.1" "sarc sarc_alpha0.4 --alpha 0.4" \
                                   "sac sac_alpha0.1 --alpha 0.1" "sac sac_alpha0.4 --alpha 0.4" ;;
    net400300)       printf '%s\n' "sarc sarc_400x300 --hidden-sizes 400 300" \
                                   "sac sac_400x300 --hidden-sizes 400 300" ;;
    mechanism)       printf '%s\n' "sac sac" "sarc sarc" "sarc sarc_kink0 --kink-grad 0" "sac sac_push2 --q-push 2" ;;
    autotune|autotune6) printf '%s\n' "sac sac_autotune --autotune" "sarc sarc_autotune --autotune" ;;
    envseed1)        printf '%s\n' "td3 td3_envseed1 --env-seed 1" "ddpg ddpg_envseed1 --env-seed 1" ;;
    envseed1_reacherhard) printf '%s\n' "sac sac_envseed1 --env-seed 1" "sarc sarc_envseed1 --env-seed 1" ;;
    envseed23_reacherhard) printf '%s\n' "sarc sarc_envseed2 --env-seed 2" "sarc sarc_envseed3 --env-seed 3" ;;
    reacher_tld)     printf '%s\n' "sac sac_tld --time-limit-done" "sarc sarc_tld --time-limit-done" ;;
    fingerspin|fingerspin_legacy) printf '%s\n' "sac sac" "sarc sarc" ;;
    # kappa 2 (the default) again beside 1 and 4, so the three come from one commit's code (named
    # sarc_kappa2, not sarc: results/mechanism/ holds the earlier commit's cheetah-run__sarc__s*)
    kappa)           printf '%s\n' "sarc sarc_kappa1 --kappa 1" "sarc sarc_kappa2 --kappa 2" "sarc sarc_kappa4 --kappa 4" ;;
    long_500k)       printf '%s\n' "sac sac" "sarc sarc" "sac sac_autotune --autotune" "sarc sarc_autotune --autotune" ;;
    *) return 1 ;;
  esac
}

# preset_flags NAME: the flags every run of the preset gets (before the variant's own).
preset_flags() {
  case $1 in
    mechanism|autotune) echo "--total-steps 100000" ;;
    # checkpoints every 5 epochs: a run cut off when a session ends loses at most 20k steps
    table1_100k|pybullet_100k|delayed_100k|alpha_100k|autotune6|envseed1|envseed1_reacherhard|envseed23_reacherhard|reacher_tld|kappa) echo "--total-steps 100000 --checkpoint-every 20000" ;;
    fingerspin|fingerspin_legacy) echo "--total-steps 200000" ;;
    # test episodes every 5th epoch (docs/speed.md: what that saves); a checkpoint every 50k steps
    long_500k) echo "--total-steps 500000 --checkpoint-every 50000 --eval-every 20000" ;;
    *) echo "$PAPER_FLAGS" ;;
  esac
}

# preset_stand_ins SUBDIR: the study folders whose kept runs (in --results) stand in for a run of
# the same name in SUBDIR when they reach its total steps: the same script, task, seed and flags,
# only run longer. table1_100k's finger-spin sac and sarc are fingerspin_legacy's first 100k steps.
preset_stand_ins() {
  case $1 in
    table1_100k) echo "fingerspin_legacy" ;;
  esac
}

# preset_subdir NAME: the folder under LOGDIR (and under --results) of the preset's runs.
preset_subdir() { if [[ " $STUDY_PRESETS " == *" $1 "* ]]; then echo "$1"; fi; }
