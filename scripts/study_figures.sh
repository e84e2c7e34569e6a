#!/usr/bin/env bash
# study_figures.sh: regenerate docs/results/, docs/reproduction/, docs/autotune6/, docs/pybullet/ and
# docs/claims/ and docs/long_horizon/ (the figures and tables of docs/results.md, docs/reproduction.md,
# docs/autotune6.md, docs/pybullet.md, docs/claims.md and docs/long_horizon.md) from the runs kept in results/ and the authors' curves,
# actors and critics in results/reference/. Each line is one of the commands the page of its output shows under its
# figure or table.
set -euo pipefail
cd "$(dirname "$0")/.."
REF=results/reference/authors_curves.csv
OUT=docs/results
mkdir -p "$OUT"
M=results/mechanism
# Figure 1: sac.py and sarc.py against the authors' SAC and SARC (dashed)
python scripts/plot.py $M --algos sac sarc --reference $REF --cols 2 --out $OUT/reproduction.png
# Figure 2: the 2x2 of {L1, push}: sac (neither), sarc_kink0 (L1), sac_push2 (push), sarc (both)
python scripts/plot.py $M --algos sac sarc sarc_kink0 sac_push2 --cols 2 --out $OUT/mechanism.png
# Figure 3: mean Q over the training minibatches, ours and the authors' (their critic 1)
python scripts/plot.py $M --metric qf_values --algos sac sarc --reference $REF --cols 2 --out $OUT/mean_q.png
python scripts/plot.py $M --metric qf_values --algos sac sarc sarc_kink0 sac_push2 --cols 2 --out $OUT/mean_q_variants.png
# Tables: test return at 40k and 100k steps, against the authors' SAC and SARC; SARC vs SAC
python scripts/table.py $M --step 40000 100000 --reference $REF --against sac sarc --stats --bootstrap 2000 \
    --out $OUT/mechanism_return.md
# Q(s0, a0) of the test episodes and their Monte-Carlo return, at 100k steps
python scripts/table.py $M --metric q_s0a0 --step 100000 --out $OUT/q_s0a0.md
python scripts/table.py $M --metric mc_return --step 100000 --out $OUT/mc_return.md
python scripts/table.py $M --metric q_gap --step 40000 100000 --stats --bootstrap 2000 --out $OUT/q_gap.md
python scripts/table.py $M --metric qf_values --step 100000 --reference $REF --against sac sarc --out $OUT/mean_q.md
if [[ -d results/autotune ]]; then
  python scripts/plot.py results/autotune results/mechanism --algos sac sarc sac_autotune sarc_autotune --cols 2 \
      --out $OUT/autotune.png
  python scripts/table.py results/autotune results/mechanism --algos sac sarc sac_autotune sarc_autotune \
      --step 40000 100000 --stats --bootstrap 2000 --out $OUT/autotune.md
  # the alpha each tuned run settles on
  python scripts/table.py results/autotune --metric alpha --step 40000 100000 --digits 4 --out $OUT/autotune_alpha.md
fi
# κ, the weight of the retrospective term: sarc at κ 1, 2 and 4 on cheetah-run (today's physics), each against κ 2
K=results/kappa
if [[ -d $K ]]; then
  python scripts/plot.py $K --algos sarc_kappa1 sarc_kappa2 sarc_kappa4 --out $OUT/kappa.png
  python scripts/plot.py $K --algos sarc_kappa1 sarc_kappa2 sarc_kappa4 --metric qf_values --out $OUT/kappa_mean_q.png
  python scripts/table.py $K --step 40000 100000 --stats --compare sarc_kappa1 sarc_kappa2 --compare sarc_kappa4 sarc_kappa2 \
      --bootstrap 2000 --out $OUT/kappa_return.md
  python scripts/table.py $K --metric qf_values --step 40000 100000 --stats --compare sarc_kappa1 sarc_kappa2 \
      --compare sarc_kappa4 sarc_kappa2 --bootstrap 2000 --out $OUT/kappa_mean_q.md
  python scripts/table.py $K --metric q_gap --step 40000 100000 --stats --compare sarc_kappa1 sarc_kappa2 \
      --compare sarc_kappa4 sarc_kappa2 --bootstrap 2000 --out $OUT/kappa_q_gap.md
fi
if [[ -d results/fingerspin ]]; then
  python scripts/plot.py results/fingerspin --reference $REF --out $OUT/fingerspin.png
  python scripts/table.py results/fingerspin --step 40000 100000 200000 --reference $REF --against sac sarc --stats \
      --bootstrap 2000 --out $OUT/fingerspin.md
  # what the critic and the policy do on this sparse task: mean Q (with the authors'), mean log pi
  python scripts/plot.py results/fingerspin --metric qf_values --reference $REF --out $OUT/fingerspin_mean_q.png
  python scripts/plot.py results/fingerspin --metric log_pi --out $OUT/fingerspin_log_pi.png
  python scripts/table.py results/fingerspin --metric qf_values --step 40000 100000 200000 --reference $REF \
      --against sac sarc --out $OUT/fingerspin_mean_q.md
  python scripts/table.py results/fingerspin --metric log_pi --step 40000 100000 200000 --digits 3 --out $OUT/fingerspin_log_pi.md
fi
if [[ -d results/fingerspin_legacy ]]; then
  # the follow-up: finger-spin with MuJoCo < 2.1.2's capsule inertia, beside today's and the authors'
  python scripts/plot.py results/fingerspin results/fingerspin_legacy --reference $REF --cols 2 --sharey \
      --out $OUT/fingerspin_legacy.png
  python scripts/table.py results/fingerspin results/fingerspin_legacy --step 40000 100000 200000 --reference $REF \
      --against sac sarc --out $OUT/fingerspin_legacy.md
  python scripts/table.py results/fingerspin results/fingerspin_legacy --metric qf_values --step 100000 200000 \
      --reference $REF --against sac sarc --out $OUT/fingerspin_legacy_mean_q.md
fi
# the tests docs/results.md and its appendix quote outside the tables above
python scripts/analysis/results_tests.py ablations $M --variants sarc_kink0 sac_push2 --out $OUT/ablations.md
python scripts/analysis/results_tests.py physics results/table1_100k $M --out $OUT/physics.md
python scripts/analysis/results_tests.py ours-theirs $M:walker-stand $M:cheetah-run results/fingerspin:finger-spin \
    results/fingerspin_legacy:finger-spin-legacyinertia --out $OUT/ours_theirs.md
python scripts/analysis/results_tests.py seeds results/fingerspin_legacy results/fingerspin --exp sarc --out $OUT/fingerspin_seeds.md
python scripts/analysis/results_tests.py dod results/autotune6 results/autotune --task cheetah-run --out $OUT/autotune_dod.md
# docs/reproduction.md: Table 1 at 100k steps on the authors' physics, against their runs
RP=docs/reproduction
T=results/table1_100k
FL=results/fingerspin_legacy
E=results/envseed1_reacherhard
E23=results/envseed23_reacherhard
EW=results/envseed1_walkerwalk_20k
mkdir -p "$RP"
if [[ -d $T ]]; then
  python scripts/plot.py $T $FL --algos sac sarc td3 ddpg --reference $REF --max-step 100000 --out $RP/table1_100k.png
  python scripts/plot.py $T $FL --algos sac sarc td3 ddpg --metric qf_values --reference $REF --max-step 100000 \
      --out $RP/table1_100k_mean_q.png
  python scripts/board.py $T $FL --algos sac sarc td3 ddpg --reference $REF --step 40000 100000 --out $RP/board_return.md \
      --plot $RP/board_return.png
  python scripts/board.py $T $FL --algos sac sarc td3 ddpg --metric qf_values --reference $REF --step 40000 100000 \
      --no-ranking --out $RP/board_mean_q.md
  # the first epochs of td3 and ddpg: mean Q and critic loss, ours and theirs
  python scripts/board.py $T --algos td3 ddpg --metric qf_values --reference $REF --step 4000 8000 20000 --digits 2 \
      --no-ranking --out $RP/early_mean_q.md
  python scripts/board.py $T --algos td3 ddpg --metric qf_loss --reference $REF --step 4000 8000 20000 --digits 4 \
      --no-ranking --out $RP/early_qf_loss.md
  # the spread over seeds, ours against theirs (whose runs of a task share one env stream)
  python scripts/board.py $T --algos td3 ddpg --metric qf_loss --reference $REF --step 4000 8000 20000 --digits 4 \
      --spread --out $RP/early_qf_loss_spread.md
  python scripts/board.py $T --algos td3 ddpg --reference $REF --step 40000 100000 --spread --out $RP/spread_return.md
  # the cell that differs, reacher-hard: sac and sarc with the authors' one env stream (--env-seed 1)
  if [[ -d $E ]]; then
    python scripts/table.py $E $T --algos sarc sarc_envseed1 --envs 'reacher-hard*' --step 40000 100000 --reference $REF \
        --against sarc --stats --compare sarc_envseed1 sarc --bootstrap 2000 --out $RP/envseed1_sarc.md
    python scripts/table.py $E $T --algos sac sac_envseed1 --envs 'reacher-hard*' --step 40000 100000 --reference $REF \
        --against sac --stats --compare sac_envseed1 sac --bootstrap 2000 --out $RP/envseed1_sac.md
    python scripts/plot.py $E $T --algos sac sarc sac_envseed1 sarc_envseed1 --envs 'reacher-hard*' --reference $REF \
        --max-step 100000 --out $RP/envseed1_reacherhard.png
  fi
  # how far sarc.py's cell mean moves from one shared stream to another: --env-seed 1, 2, 3 beside our own streams
  if [[ -d $E23 && -d $E ]]; then
    python scripts/table.py $E23 $E $T --algos sarc sarc_envseed1 sarc_envseed2 sarc_envseed3 --envs 'reacher-hard*' \
        --step 40000 100000 --reference $REF --against sarc --out $RP/envseed23_reacherhard.md
    python scripts/table.py $E23 $E --algos sarc_envseed1 sarc_envseed2 sarc_envseed3 --envs 'reacher-hard*' --step 100000 \
        --stats --compare sarc_envseed2 sarc_envseed1 --bootstrap 2000 --out $RP/envseed23_streams.md
  fi
  # the mean-Q cell that differs, sac walker-walk: sac and sarc's first epochs on every task, and
  # sac on walker-walk with the authors' one env stream (--env-seed 1, 20k steps)
  python scripts/board.py $T $FL --algos sac sarc --metric qf_values --reference $REF --step 4000 8000 20000 --digits 2 \
      --no-ranking --out $RP/early_mean_q_sac_sarc.md
  if [[ -d $EW ]]; then
    python scripts/table.py $EW --metric qf_values --step 4000 8000 20000 --reference $REF --digits 2 \
        --out $RP/envseed1_walkerwalk_mean_q.md
  fi
  python scripts/table.py results/mechanism $T --algos sac --envs 'walker-stand*' 'cheetah-run*' --metric qf_values \
      --step 4000 8000 20000 --reference $REF --digits 2 --out $RP/early_mean_q_physics.md
  # sac and sarc on today's physics (results/mechanism, results/fingerspin) beside the old inertia
  python scripts/table.py results/mechanism results/fingerspin $T $FL --algos sac sarc \
      --envs 'walker-stand*' 'cheetah-run*' 'finger-spin*' --step 40000 100000 --reference $REF --out $RP/physics.md
fi
# docs/autotune6.md: sac and sarc with alpha tuned (--autotune) on the six tasks, beside the board's fixed alpha
A6=results/autotune6
AT=docs/autotune6
if [[ -d $A6 && -d $T ]]; then
  mkdir -p "$AT"
  python scripts/plot.py $A6 $T $FL --algos sac sarc sac_autotune sarc_autotune --max-step 100000 --out $AT/return.png
  # SARC - SAC at fixed and at tuned alpha, the probability of improvement and the IQM of all four
  python scripts/table.py $A6 $T $FL --algos sac sarc sac_autotune sarc_autotune --step 40000 100000 --stats \
      --bootstrap 2000 --out $AT/return.md
  # what tuning alone gives SAC, and SARC
  python scripts/table.py $A6 $T $FL --algos sac sac_autotune --step 40000 100000 --stats --compare sac_autotune sac \
      --bootstrap 2000 --out $AT/tuning_gain_sac.md
  python scripts/table.py $A6 $T $FL --algos sarc sarc_autotune --step 40000 100000 --stats \
      --compare sarc_autotune sarc --bootstrap 2000 --out $AT/tuning_gain_sarc.md
  # the alpha each tuned run settles at, and the mean log pi of all four
  python scripts/table.py $A6 --metric alpha --step 40000 100000 --digits 4 --out $AT/alpha.md
  python scripts/table.py $A6 $T $FL --algos sac sarc sac_autotune sarc_autotune --metric log_pi --step 40000 100000 \
      --digits 3 --out $AT/log_pi.md
fi
# their final actors on both physics, beside the return they logged
python scripts/analysis/authors_actors.py --jobs 2 --out $RP/actors.md --per-actor $RP/actors_each.md
# docs/pybullet.md: Appendix A at 100k steps (sac and sarc on the five PyBullet tasks), against the authors' runs
PB=docs/pybullet
PBR=results/pybullet_100k
RT=results/reacher_tld
mkdir -p "$PB"
if [[ -d $PBR ]]; then
  # the figure: our sac and sarc on the five tasks, the authors' dashed; test return and mean Q
  python scripts/plot.py $PBR --algos sac sarc --reference $REF --max-step 100000 --cols 3 --out $PB/pybullet_100k.png
  python scripts/plot.py $PBR --algos sac sarc --metric qf_values --reference $REF --max-step 100000 --cols 3 --band iqr \
      --out $PB/pybullet_100k_mean_q.png
  # the boards: every cell against the authors' runs, Holm over the board
  python scripts/board.py $PBR --algos sac sarc --reference $REF --step 40000 100000 --out $PB/board_return.md \
      --plot $PB/board_return.png
  python scripts/board.py $PBR --algos sac sarc --metric qf_values --reference $REF --step 40000 100000 \
      --no-ranking --out $PB/board_mean_q.md
  # the appendix: the policy's mean log pi (how far each critic pulls its policy toward determinism)
  python scripts/plot.py $PBR --algos sac sarc --metric log_pi --reference $REF --max-step 100000 --cols 3 \
      --out $PB/pybullet_100k_log_pi.png
  python scripts/board.py $PBR --algos sac sarc --metric log_pi --reference $REF --step 40000 100000 --digits 2 \
      --no-ranking --out $PB/board_log_pi.md
fi
# the cell that differs, Reacher's mean Q: sac and sarc with the authors' terminal 150-step time limit (--time-limit-done)
if [[ -d $RT && -d $PBR ]]; then
  python scripts/plot.py $RT $PBR --algos sac sac_tld sarc sarc_tld --envs 'Reacher*' --metric qf_values --reference $REF \
      --max-step 100000 --out $PB/reacher_tld_mean_q.png
  python scripts/table.py $RT $PBR --algos sac sac_tld --envs 'Reacher*' --metric qf_values --step 40000 100000 \
      --reference $REF --against sac --stats --compare sac_tld sac --bootstrap 2000 --out $PB/reacher_tld_sac_mean_q.md
  python scripts/table.py $RT $PBR --algos sac sac_tld --envs 'Reacher*' --step 40000 100000 --reference $REF \
      --against sac --out $PB/reacher_tld_sac_return.md
  python scripts/table.py $RT $PBR --algos sarc sarc_tld --envs 'Reacher*' --metric qf_values --step 40000 100000 \
      --reference $REF --against sarc --stats --compare sarc_tld sarc --bootstrap 2000 --out $PB/reacher_tld_sarc_mean_q.md
  python scripts/table.py $RT $PBR --algos sarc sarc_tld --envs 'Reacher*' --step 40000 100000 --reference $REF \
      --against sarc --out $PB/reacher_tld_sarc_return.md
  python scripts/table.py $RT $PBR --algos sac sac_tld --envs 'Reacher*' --metric log_pi --step 40000 100000 \
      --reference $REF --against sac --digits 2 --out $PB/reacher_tld_sac_log_pi.md
  python scripts/table.py $RT $PBR --algos sarc sarc_tld --envs 'Reacher*' --metric log_pi --step 40000 100000 \
      --reference $REF --against sarc --digits 2 --out $PB/reacher_tld_sarc_log_pi.md
fi
# their final PyBullet actors in our tasks, beside the return they logged
python scripts/analysis/authors_actors.py --suite pybullet --jobs 2 --out $PB/actors.md --per-actor $PB/actors_each.md
# what their logs show: episode lengths of the first epochs, the time limit, one env stream or one per run
python scripts/analysis/pybullet_logs.py --runs results/pybullet_100k --random-seeds 0 1 2 3 4 --early $PB/early_epochs.md \
    --streams $PB/streams.md
# where SARC helps: SARC - SAC at 100k on the eleven tasks (six DMC on the old inertia, five PyBullet), ours and theirs
python scripts/analysis/sarc_gain.py $T $FL $PBR --reference $REF --step 100000 --out $PB/sarc_gain.md --plot $PB/sarc_gain.png
# docs/claims.md: the paper's reasons (Figs. 2, 3, 4) at 100k on the authors' physics, and Fig. 4 on their final agents
CL=docs/claims
DL=results/delayed_100k
AL=results/alpha_100k
mkdir -p "$CL"
python scripts/analysis/claims.py qerror-authors --episodes 10 --plot $CL/qerror_authors.png --csv $CL/qerror_authors.csv \
    --per-agent $CL/qerror_each.md --out $CL/qerror_authors.md
python scripts/plot.py $T $FL $DL --envs 'walker-stand*' 'finger-spin*' 'cheetah-run*' --algos sac sarc sac_delayed \
    --metric q_error --logy --band geo --out $CL/qerror_runs.png
python scripts/analysis/claims.py qerror $T $FL $DL --step 40000 100000 200000 --out $CL/qerror_runs.md
if [[ -d $DL ]]; then
  python scripts/plot.py $T $FL $DL --envs 'walker-stand*' 'finger-spin*' 'cheetah-run*' --algos sac sarc sac_delayed \
      --max-step 100000 --out $CL/delayed.png
  python scripts/analysis/claims.py delayed $T $FL $DL --step 40000 100000 --out $CL/delayed.md
fi
if [[ -d $AL ]]; then
  python scripts/analysis/claims.py alpha $T $FL $AL --step 40000 100000 --plot $CL/alpha.png --out $CL/alpha.md
fi
# every test of the page under one Holm adjustment, beside each table's own
python scripts/analysis/claims.py page $T $FL $DL $AL --authors-csv $CL/qerror_authors.csv --out $CL/page_holm.md
# docs/long_horizon.md: the authors' SARC - SAC over their budget; the 500k study's tests once its runs are in
LH=docs/long_horizon
LR=results/long_500k
mkdir -p "$LH"
python scripts/analysis/long_horizon.py authors $REF --ours $T $FL $PBR --out $LH/authors.md --plot $LH/authors_gap.png
python scripts/analysis/long_horizon.py status $LR --out $LH/status.md
if [[ -d $LR ]]; then
  python scripts/plot.py $LR --reference $REF --max-step 500000 --cols 2 --one-panel --out $LH/curves.png
  python scripts/analysis/long_horizon.py same $LR --earlier $T results/autotune6 --out $LH/same.md
  # the 100k studies' own commits, rerun for 12k steps on each 500k run's CPU (AVX-512, AVX2)
  python scripts/analysis/long_horizon.py same $LR --earlier results/long_500k_code results/long_500k_code_avx2 --upto 12000 --out $LH/same_code.md
  # and on the AVX2 one (8k steps on cheetah-run, 4k on walker-walk) against every 100k run: which did it run alike?
  python scripts/analysis/long_horizon.py same results/long_500k_cpu_check results/long_500k_code_avx2 --earlier $T results/autotune6 --upto 12000 --out $LH/same_cpu.md
fi
# the page's three stated tests, made once and only once all 40 runs are in (status --check exits 3 before)
if python scripts/analysis/long_horizon.py status $LR --check > /dev/null; then
  python scripts/board.py $LR --reference $REF --algos sac sarc --step 200000 500000 --out $LH/board.md
  python scripts/table.py $LR --compare sarc sac --compare sarc_autotune sac_autotune --step 500000 --stats --bootstrap 2000 --out $LH/sarc_sac.md
  python scripts/analysis/long_horizon.py change $LR --pair sarc_autotune sac_autotune --from-step 100000 --to-step 500000 --out $LH/change.md
fi
# docs/algorithms.md: the four scripts' returns at 100k beside the authors', and Fig. 1's layout
mkdir -p docs/algorithms
python scripts/table.py $T $FL --algos sarc sac td3 ddpg --step 100000 --reference $REF --beside --out docs/algorithms/returns_100k.md
python scripts/plot.py $T $FL --algos sarc sac td3 ddpg --max-step 100000 --cols 3 --out docs/algorithms/table1_100k.png
# docs/methods.md: what n = 5 a side can detect, alone and as the first test of a Holm family
mkdir -p docs/methods
python scripts/analysis/results_tests.py detectable --n 5 --tests 1 2 4 8 20 46 55 57 --plot docs/methods/power.png --out docs/methods/power.md
# docs/speed.md and the README: what runs cost at the speeds the kept runs measured
mkdir -p docs/speed
python scripts/analysis/costs.py $T $FL $PBR --out docs/speed/costs.md
python scripts/analysis/costs.py --eval-saving results/speed_eval/every results/speed_eval/eval20k --out docs/speed/eval_every.md
# Put each table into its page (docs/results.md, docs/reproduction.md, docs/autotune6.md, docs/pybullet.md, docs/claims.md and the appendix pages docs/appendix/), between its markers <!-- table: FILE --> and <!-- end table -->.
python - <<'PY'
import re
def fill(m):
    body = open(m.group(1)).read().strip()
    return f"{m.group(0).split('-->')[0]}-->\n{body}\n<!-- end table -->"
import glob
for page in ["docs/results.md", "docs/reproduction.md", "docs/autotune6.md", "docs/pybullet.md", "docs/claims.md",
             "docs/long_horizon.md", "docs/methods.md", "docs/speed.md", "docs/algorithms.md", *sorted(glob.glob("docs/appendix/*.md"))]:
    text = open(page).read()
    new = re.sub(r"<!-- table: (\S+) -->.*?<!-- end table -->", fill, text, flags=re.S)
    open(page, "w").write(new)
    print(f"{page}: {len(re.findall(r'<!-- table: ', new))} tables filled in")
PY
