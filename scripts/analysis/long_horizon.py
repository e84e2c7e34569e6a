"""Past 100k steps: the authors' SARC - SAC over their whole budget, and the tests of the 500k
study (docs/long_horizon.md) that no other tool makes.

    python scripts/analysis/long_horizon.py authors results/reference/authors_curves.csv \\
        --ours results/table1_100k results/fingerspin_legacy results/pybullet_100k --out authors.md
    python scripts/analysis/long_horizon.py change results/long_500k --pair sarc_autotune sac_autotune \\
        --from-step 100000 --to-step 500000 --out change.md
    python scripts/analysis/long_horizon.py status results/long_500k

authors: per task (all that the file has for both sac and sarc), the authors' SARC - SAC at 100k,
200k, 500k, 1M and 2M, with the interval that goes with Welch's test and Welch's p, Holm over every
test of the table; how each task's verdict at 100k stands at 2M; and their final-epoch means
beside the paper's Tables 1 and 2 (scripts/paper_results.py). --ours adds our own SARC - SAC at
100k (Holm over our column's tests alone).

change: does a difference between two variants move between two steps? Per run, the gain
R(to) - R(from) of its test return (the same run at both steps, so the pairing is within the run);
per task, the mean gain of A's runs minus that of B's, Welch's test and its interval on the runs'
gains, Holm over the tasks. Equal to (A - B at to) - (A - B at from). A task is tested only when
every cell has --require runs that reach --to-step; otherwise the line says how many are in.

same: each run's first --upto steps against the run of the same name in --earlier (a 100k study):
every training column of progress.csv (all but the test episodes' and the clock's) equal at every
epoch both have. The test columns are left out: the test env's episode starts follow from how many
test episodes came before, so evaluating every 20k steps instead of every 4k gives other starts.
Beside each, the CPU both config.json files name: torch's kernels round by instruction set, so
equality can hold only between runs on one kind of CPU.

status: per task, how many of the study's runs reach the final step (no statistics), and the
CPUs those runs ran on.
"""
import argparse
import collections
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # scripts/analysis/ -> the repository
sys.path[:0] = [ROOT, os.path.join(ROOT, "scripts")]

import paper_results  # noqa: E402
import runs as rundirs  # noqa: E402
import stats  # noqa: E402
from table import Markdown, emit, fmt_num, fmt_p  # noqa: E402

ALPHA = 0.05
BUDGET = [100_000, 200_000, 500_000, 1_000_000, 2_000_000]
STUDY_ALGOS = ["sac", "sarc", "sac_autotune", "sarc_autotune"]
STUDY_TASKS = ["cheetah-run-legacyinertia", "walker-walk-legacyinertia"]


def step_label(s):
    return f"{s // 1_000_000}M" if s % 1_000_000 == 0 else f"{s // 1000}k"


def at(groups, key, step):
    """The cell's test returns at step (the runs that have it)."""
    return rundirs.values_at(groups.get(key, []), "test_return", step)[0]


def difference(a, b):
    """(mean a - mean b, lo, hi, p) with Welch's interval and p; None where a side is empty."""
    if len(a) == 0 or len(b) == 0:
        return None
    lo, hi = stats.welch_ci(a, b)
    return float(np.mean(a) - np.mean(b)), lo, hi, stats.welch(a, b)[1]


def adjust(tests):
    """{key: Holm p} over the tests with a finite p."""
    keys = [k for k, t in tests.items() if t is not None and np.isfinite(t[3])]
    return dict(zip(keys, stats.holm([tests[k][3] for k in keys])))


def verdict(d, holm):
    """'+' / '−' where detected after Holm (the sign of the difference), '0' where not, None untested."""
    if d is None or holm is None:
        return None
    return ("+" if d[0] > 0 else "−") if holm < ALPHA else "0"


def fmt_diff(d, holm):
    if d is None:
        return "–"
    text = f"{d[0]:+.1f} [{fmt_num(d[1])}, {fmt_num(d[2])}], Holm {fmt_p(holm) if holm is not None else '–'}"
    return f"**{text}**" if holm is not None and holm < ALPHA else text


def course(v100, v2m):
    """How a task's verdict at 100k stands at 2M."""
    if v100 is None or v2m is None:
        return "–"
    if v100 == "0":
        return "detected at neither" if v2m == "0" else f"detected at 2M only ({v2m})"
    if v2m == "0":
        return f"detected at 100k only ({v100})"
    return f"detected at both ({v2m})" if v100 == v2m else f"reversed ({v100} to {v2m})"


def authors(args):
    out = Markdown()
    ref = rundirs.group_runs(rundirs.load_reference(args.reference, args.envs, ["sac", "sarc", "td3", "ddpg"]))
    tasks = [t for t in rundirs.envs_of(ref) if (t, "sac") in ref and (t, "sarc") in ref]
    tests = {(t, s): difference(at(ref, (t, "sarc"), s), at(ref, (t, "sac"), s)) for t in tasks for s in BUDGET}
    holm = adjust(tests)
    ours, ours_holm = {}, {}
    if args.ours:
        mine = rundirs.group_runs(rundirs.load_runs(args.ours, None, ["sac", "sarc"]))
        for t in tasks:
            env = next((e for e, _ in mine if rundirs.reference_task(e) == t), None)
            if env is not None:
                ours[t] = difference(at(mine, (env, "sarc"), args.ours_step), at(mine, (env, "sac"), args.ours_step))
        ours_holm = adjust(ours)
    rows = []
    for t in tasks:
        row = [rundirs.env_label(t)] + [fmt_diff(tests[(t, s)], holm.get((t, s))) for s in BUDGET]
        row.append(course(verdict(tests[(t, BUDGET[0])], holm.get((t, BUDGET[0]))),
                          verdict(tests[(t, BUDGET[-1])], holm.get((t, BUDGET[-1])))))
        if args.ours:
            row.append(fmt_diff(ours.get(t), ours_holm.get(t)))
        rows.append(row)
    header = ["Task"] + [f"{step_label(s)}" for s in BUDGET] + ["100k verdict at 2M"]
    header += [f"ours at {step_label(args.ours_step)}"] if args.ours else []
    n_tests = len(holm)
    caption = (f"The authors' SARC − SAC in test return (their released curves, 5 seeds a side): difference of "
               f"means, 95% Welch interval, Holm-adjusted Welch p over the table's {n_tests} tests; bold where Holm "
               f"p < {ALPHA}")
    notes = ["The verdict column compares the Holm verdicts at 100k and 2M: + SARC ahead, − SARC behind, 0 "
             "none detected."]
    if args.ours:
        notes.append(f"Ours: sac.py and sarc.py at step {args.ours_step:,} on the physics our runs name "
                     f"({', '.join(args.ours)}), Holm over that column's {len(ours_holm)} tests alone.")
    parts = [out.table(caption, header, rows, notes)]
    counts = {}
    for t in tasks:
        key = course(verdict(tests[(t, BUDGET[0])], holm.get((t, BUDGET[0]))),
                     verdict(tests[(t, BUDGET[-1])], holm.get((t, BUDGET[-1])))).split(" (")[0]
        counts.setdefault(key, []).append(rundirs.env_label(t))
    parts.append("Of the " + str(len(tasks)) + " tasks: " + "; ".join(
        f"{k}: {len(v)} ({', '.join(v)})" for k, v in sorted(counts.items())) + ".")
    parts.append(final_vs_paper(ref, out))
    emit("\n\n".join(parts), args.out)
    if args.plot:
        plot_gap(ref, tasks, {k: v for k, v in holm.items()}, args.plot)


def plot_gap(ref, tasks, holm, path):
    """Per task, the authors' SARC - SAC at every epoch with its 95% Welch band; the five budget
    steps marked, filled where detected after the table's Holm adjustment."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import plot
    cols = 4
    rows = -(-len(tasks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.5 * rows), squeeze=False)
    colour = plot.COLORS["sarc"]
    for ax, t in zip(axes.flat, tasks):
        steps, sarc = rundirs.align(ref[(t, "sarc")], "test_return")
        steps_sac, sac = rundirs.align(ref[(t, "sac")], "test_return")
        common = np.intersect1d(steps, steps_sac)
        a, b = sarc[:, np.isin(steps, common)], sac[:, np.isin(steps_sac, common)]
        d = a.mean(0) - b.mean(0)
        band = np.array([stats.welch_ci(a[:, j], b[:, j]) for j in range(len(common))])
        ax.fill_between(common, band[:, 0], band[:, 1], color=colour, alpha=0.18, linewidth=0)
        ax.plot(common, d, color=colour, linewidth=1.4)
        ax.axhline(0, color=plot.NEUTRAL, linewidth=0.8)
        for s in BUDGET:
            j = np.nonzero(common == s)[0]
            if len(j):
                hit = holm.get((t, s), 1.0) < ALPHA
                ax.plot(s, d[j[0]], "o", ms=6, color=colour, mfc=colour if hit else "white", mew=1.4)
        ax.set_xscale("log")
        ax.set_xlim(40_000, 2.4e6)
        ax.set_xticks(BUDGET, [step_label(s) if s != 200_000 else "" for s in BUDGET])
        ax.minorticks_off()
        ax.set_title(rundirs.env_label(t), fontsize=10)
        ax.tick_params(labelsize=8)
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    fig.suptitle("The authors' SARC − SAC, test return (5 seeds a side), 95% Welch band; circles at 100k, 200k, "
                 "500k, 1M, 2M, filled where detected after Holm", fontsize=9)
    fig.tight_layout()
    plot.save(fig, os.path.splitext(path)[0], dpi=130)


def final_vs_paper(ref, out):
    """The authors' last-epoch means (over their 5 seeds) beside the paper's printed numbers."""
    rows, worst, n = [], 0.0, 0
    for task, cols in paper_results.PAPER.items():
        for algo, printed in cols.items():
            runs = ref.get((task, algo), [])
            if not runs:
                continue
            finals, steps = rundirs.final_values(runs, "test_return")
            mean = float(np.mean(finals))
            worst, n = max(worst, abs(mean - printed)), n + 1
            rows.append([rundirs.env_label(task), rundirs.exp_label(algo), f"{int(steps.min()):,}", f"{mean:.2f}",
                         f"{printed:.2f}", f"{mean - printed:+.3f}"])
    note = (f"Largest |difference| over the {n} cells: {worst:.3f} (the paper prints two decimals, so 0.005 is "
            "rounding).")
    return out.table("The authors' final-epoch mean test return (5 seeds) beside the paper's Tables 1 and 2",
                     ["Task", "Algorithm", "last step", "curves' mean", "paper", "difference"], rows, [note])


def versions_of(path):
    """The versions a run's config.json names ({} where it has none: synthetic runs)."""
    try:
        with open(os.path.join(path, "config.json")) as f:
            return json.load(f).get("versions") or {}
    except (OSError, ValueError, AttributeError):
        return {}


def cpu_of(path, versions=None):
    """The CPU a run's config.json names ("AMD EPYC, AVX512"), or "not recorded" (runs from before
    versions.cpu, synthetic runs): bit-for-bit equality can hold only between runs on one kind."""
    v = versions_of(path) if versions is None else versions
    return ", ".join(x for x in (v.get("cpu"), v.get("cpu_capability")) if x) or "not recorded"


def complete(groups, key, step):
    return [r for r in groups.get(key, []) if np.any(r.steps == step)]


def change(args):
    out = Markdown()
    a, b = args.pair
    groups = rundirs.group_runs(rundirs.load_runs(args.logdirs, args.envs, [a, b]))
    tasks = args.envs  # the Holm family: no test is made until every one of its tasks is in
    cells_of = {t: [complete(groups, (t, e), args.to_step) for e in (a, b)] for t in tasks}
    waiting = {t: sum(map(len, cells)) for t, cells in cells_of.items() if min(map(len, cells)) < args.require}
    tests = {}
    for t, cells in cells_of.items() if not waiting else ():
        gains = []
        for runs in cells:
            start, _ = rundirs.values_at(runs, "test_return", args.from_step)
            end, _ = rundirs.values_at(runs, "test_return", args.to_step)
            gains.append(end - start)
        tests[t] = (difference(*gains), len(gains[0]), len(gains[1]))
    holm = adjust({t: d for t, (d, _, _) in tests.items()})
    la, lb = rundirs.exp_label(a), rundirs.exp_label(b)
    rows = [[rundirs.env_label(t), fmt_diff(d, holm.get(t)), f"{na} / {nb}"] for t, (d, na, nb) in tests.items()]
    notes = [f"{rundirs.env_label(t)}: {n} of {2 * args.require} runs reach {args.to_step:,}, no verdict yet."
             for t, n in waiting.items()]
    if waiting:
        notes.append(f"No task is tested until all {len(tasks)} are in (Holm is over the {len(tasks)}).")
    caption = (f"Change of {la} − {lb} in test return from {args.from_step:,} to {args.to_step:,} steps: per run "
               f"R({step_label(args.to_step)}) − R({step_label(args.from_step)}), {la}'s mean minus {lb}'s, 95% "
               f"Welch interval, Holm-adjusted Welch p over the {len(tasks)} tasks' tests; bold where Holm p < {ALPHA}")
    emit(out.table(caption, ["Task", "change of the difference", "n"], rows, notes), args.out)


# Columns that depend on the test env's stream or the clock, not on training: the test env's starts
# follow from how many test episodes came before, so --eval-every changes them.
NOT_TRAINING = {"test_return", "test_return_std", "test_ep_len", "q_error", "q_s0a0", "mc_return", "q_gap",
                "SPS", "time"}


def same(args):
    """Whether each study run's first --upto steps are the same computation as the run of the same
    name in --earlier: every training column equal at every epoch both have."""
    mine = rundirs.load_runs(args.logdirs, args.envs, None)
    earlier = {(r.env, r.exp, r.seed): r for r in rundirs.load_runs(args.earlier, args.envs, None)}
    rows, n_same, n_compared, n_alone = [], 0, 0, 0
    by_cpu = collections.defaultdict(lambda: [0, 0])  # the run's CPU: [identical, compared]
    by_commit = collections.defaultdict(lambda: [0, 0])  # the earlier run's commit: a hint of where it ran
    for r in sorted(mine, key=lambda r: (rundirs.env_key(r.env), rundirs.exp_key(r.exp), r.seed)):
        e = earlier.get((r.env, r.exp, r.seed))
        name = f"{r.env}__{r.exp}__s{r.seed}"
        if e is None:  # counted below, not listed: a check over a few seeds would list every other run
            n_alone += 1
            continue
        steps = np.intersect1d(r.steps[r.steps <= args.upto], e.steps[e.steps <= args.upto])
        cols = sorted((set(r.data) & set(e.data)) - NOT_TRAINING - {"epoch", "step"})
        first = None
        for s in steps:
            i, j = np.nonzero(r.steps == s)[0][-1], np.nonzero(e.steps == s)[0][-1]
            bad = [c for c in cols if not (r.data[c][i] == e.data[c][j] or (np.isnan(r.data[c][i]) and np.isnan(e.data[c][j])))]
            if bad:
                first = (int(s), bad)
                break
        n_same, n_compared = n_same + (first is None), n_compared + 1
        cpu, earlier_v = cpu_of(r.path), versions_of(e.path)
        commit = earlier_v.get("git_commit", "")[:7] or "not recorded"
        for counts, key in ((by_cpu, cpu), (by_commit, commit)):
            counts[key][0] += first is None
            counts[key][1] += 1
        verdict = (f"identical: {len(cols)} column{'s' * (len(cols) != 1)} at {len(steps)} epoch{'s' * (len(steps) != 1)}" if first is None else
                   f"differs from step {first[0]:,} on ({', '.join(first[1][:4])})")
        rows.append([name, os.path.relpath(e.path), f"{cpu}; {cpu_of(e.path, earlier_v)}", verdict])
    out = Markdown()
    emit(out.table(f"The first {args.upto:,} steps of each run against the run of the same name in "
                   f"{', '.join(args.earlier)}: every training column of progress.csv (all but the test episodes' "
                   "and the clock's), epoch by epoch", ["Run", "compared with", "CPU: run; earlier", "training columns"], rows,
                   [f"{n_same} of the {n_compared} runs compared are identical."
                    + (" By the run's CPU: " + "; ".join(f"{c}, {k} of {n}" for c, (k, n) in sorted(by_cpu.items())) + "."
                       if by_cpu else "")
                    + (" By the earlier run's commit: " + "; ".join(f"{c}, {k} of {n}" for c, (k, n) in sorted(by_commit.items()))
                       + "." if by_commit else "")
                    + (f" {n_alone} have no run of their name there (not listed)." if n_alone else "")]), args.out)


def status(args):
    present = [d for d in args.logdirs if os.path.isdir(d)]  # the study's folder comes with its first run
    groups = rundirs.group_runs(rundirs.load_runs(present, args.envs, STUDY_ALGOS)) if present else {}
    done = {t: [complete(groups, (t, e), args.step) for e in STUDY_ALGOS] for t in args.envs}
    counts = {t: [len(rs) for rs in cells] for t, cells in done.items()}
    cpus = collections.Counter(cpu_of(r.path) for cells in done.values() for rs in cells for r in rs)
    full = args.seeds * len(STUDY_ALGOS)
    every = all(sum(n) == full for n in counts.values())  # each test's family spans the tasks
    rows = [[rundirs.env_label(t), *map(str, n), f"{sum(n)} of {full}",
             "all in: tests made" if every else "all in; the tests wait for the other tasks' runs" if sum(n) == full
             else "no verdict yet"] for t, n in counts.items()]
    emit(Markdown().table(f"Runs in at {args.step:,} steps, per cell", ["Task", *map(rundirs.exp_label, STUDY_ALGOS),
                                                                       "runs", "verdict"], rows,
                          [f"The CPU each run in ran on (its config.json): "
                           + "; ".join(f"{c}: {n}" for c, n in sorted(cpus.items())) + "."] if cpus else ()), args.out)
    if args.check and not every:  # for scripts/study_figures.sh: make the tests only once every cell is in
        sys.exit(3)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("authors", help="the authors' SARC - SAC at 100k to 2M, and their finals against the paper")
    q.add_argument("reference", help="results/reference/authors_curves.csv")
    q.add_argument("--envs", nargs="+", help="tasks (glob patterns; default: all)")
    q.add_argument("--ours", nargs="+", metavar="LOGDIR", help="our runs: adds our SARC - SAC at --ours-step")
    q.add_argument("--ours-step", type=int, default=100_000)
    q.add_argument("--out")
    q.add_argument("--plot", metavar="FILE", help="also draw the authors' SARC - SAC over their budget (FILE.png, .pdf)")
    q = sub.add_parser("change", help="the change of a difference between two steps, within runs")
    q.add_argument("logdirs", nargs="+", metavar="LOGDIR")
    q.add_argument("--pair", nargs=2, metavar=("A", "B"), default=["sarc_autotune", "sac_autotune"])
    q.add_argument("--envs", nargs="+", default=STUDY_TASKS, help="the tasks of the Holm family")
    q.add_argument("--from-step", type=int, default=100_000)
    q.add_argument("--to-step", type=int, default=500_000)
    q.add_argument("--require", type=int, default=5, help="runs a cell needs at --to-step before its task is tested")
    q.add_argument("--out")
    q = sub.add_parser("same", help="the first steps of each run against an earlier run of the same name")
    q.add_argument("logdirs", nargs="+", metavar="LOGDIR")
    q.add_argument("--earlier", nargs="+", required=True, metavar="LOGDIR", help="e.g. results/table1_100k results/autotune6")
    q.add_argument("--envs", nargs="+")
    q.add_argument("--upto", type=int, default=100_000)
    q.add_argument("--out")
    q = sub.add_parser("status", help="runs in per task")
    q.add_argument("logdirs", nargs="+", metavar="LOGDIR")
    q.add_argument("--envs", nargs="+", default=STUDY_TASKS)
    q.add_argument("--seeds", type=int, default=5, help="runs a cell is made of")
    q.add_argument("--step", type=int, default=500_000)
    q.add_argument("--check", action="store_true", help="exit with status 3 unless every cell is in")
    q.add_argument("--out")
    args = p.parse_args(argv)
    try:
        {"authors": authors, "change": change, "same": same, "status": status}[args.cmd](args)
    except (KeyError, FileNotFoundError) as e:
        p.exit(1, f"long_horizon.py: {e.args[0]}\n")


if __name__ == "__main__":
    main()
