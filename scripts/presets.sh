# shellcheck shell=bash
# shellcheck disable=SC2034  # the variables set here are used by the scripts that source this
# The paper's experiments (DESIGN.md section 6) as sweep presets. Sourced by scripts/lib.sh.
#
# A preset is a task list and a list of variants. A variant is one line
#     SCRIPT EXP_NAME [FLAGS...]
# meaning: run SCRIPT.py with --exp-name EXP_NAME and FLAGS. Every preset run also gets
# PAPER_FLAGS (2M steps, as in the paper). Presets reuse the plain exp names (sarc, sac, ...)
# for runs that are identical to table1's, so those run directories are shared: after table1,
# `--preset delayed` only has delayed SAC left to run.

DMC_TASKS="walker-stand walker-walk finger-spin cheetah-run reacher-easy reacher-hard"
BULLET_TASKS="AntBulletEnv-v0 HalfCheetahBulletEnv-v0 HopperBulletEnv-v0 ReacherBulletEnv-v0 Walker2DBulletEnv-v0"
PAPER_FLAGS="--total-steps 2000000"
PRESETS="table1 pybullet delayed alpha qerror net400300"

# preset_describe NAME: one line for --help and --list-presets.
preset_describe() {
  case $1 in
    table1)    echo "SARC, SAC, TD3, DDPG on the 6 DMC tasks, 5 seeds, 2M steps (Table 1, Fig. 1): 120 runs" ;;
    pybullet)  echo "SARC, SAC on the 5 PyBullet tasks (Appendix A, Table 2): 50 runs" ;;
    delayed)   echo "SARC, SAC, delayed SAC (--policy-delay 2) on finger-spin, cheetah-run, walker-stand (Fig. 2): 45 runs" ;;
    alpha)     echo "SARC, SAC at alpha 0.1 and 0.4 on finger-spin, walker-stand, walker-walk (Fig. 3): 60 runs" ;;
    qerror)    echo "SARC, SAC on finger-spin, cheetah-run, walker-stand; plot q_error (Fig. 4): 30 runs" ;;
    net400300) echo "SARC, SAC with hidden sizes 400 300 on the 6 DMC and 5 PyBullet tasks (Fig. 5, Appendix B): 110 runs" ;;
    *) return 1 ;;
  esac
}

# preset_envs NAME: the preset's tasks, space separated.
preset_envs() {
  case $1 in
    table1)    echo "$DMC_TASKS" ;;
    pybullet)  echo "$BULLET_TASKS" ;;
    delayed)   echo "finger-spin cheetah-run walker-stand" ;;
    alpha)     echo "finger-spin walker-stand walker-walk" ;;
    qerror)    echo "finger-spin cheetah-run walker-stand" ;;
    net400300) echo "$DMC_TASKS $BULLET_TASKS" ;;
    *) return 1 ;;
  esac
}

# preset_variants NAME: the preset's variants, one "SCRIPT EXP_NAME [FLAGS...]" per line.
preset_variants() {
  case $1 in
    table1)          printf '%s\n' "sarc sarc" "sac sac" "td3 td3" "ddpg ddpg" ;;
    pybullet|qerror) printf '%s\n' "sarc sarc" "sac sac" ;;
    delayed)         printf '%s\n' "sarc sarc" "sac sac" "sac sac_delayed --policy-delay 2" ;;
    alpha)           printf '%s\n' "sarc sarc_alpha0.1 --alpha 0.1" "sarc sarc_alpha0.4 --alpha 0.4" \
                                   "sac sac_alpha0.1 --alpha 0.1" "sac sac_alpha0.4 --alpha 0.4" ;;
    net400300)       printf '%s\n' "sarc sarc_400x300 --hidden-sizes 400 300" \
                                   "sac sac_400x300 --hidden-sizes 400 300" ;;
    *) return 1 ;;
  esac
}
