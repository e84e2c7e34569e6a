"""The scoreboard of a reproduction: every cell (task x algorithm) of our runs against the
reference runs of the same task and algorithm (the authors'), at the given steps, with Welch's
t-test and that p adjusted for all the tests on the board (Holm's method); then, per task, the
ranking of the algorithms, ours beside theirs.

    python scripts/board.py results/table1_100k results/fingerspin_legacy --algos sac sarc td3 ddpg \\
        --reference results/reference/authors_curves.csv --step 40000 100000
    python scripts/board.py ... --metric qf_values      # mean Q (theirs: critic 1, see docs/reproduction.md)

A cell differs only where its adjusted p < 0.05 (bold). A cell with fewer than 2 runs on a side,
or whose groups both have zero variance (e.g. every return 0), gets no test: it is shown, and not
counted among the tests.
Across tasks, per algorithm, the probability that a run of ours beats a run of theirs
(rliable's probability of improvement, with Bonferroni-level stratified bootstrap intervals):
where no single cell differs, it says whether the cells lean one way together.
`--no-ranking` leaves the ranking out (e.g. for mean Q). `--spread` tests the spread over seeds
instead of the mean (Brown-Forsythe), cell by cell with Holm: the authors' runs of a task share one
environment stream (docs/reproduction.md), which leaves the task's randomness out of their spread. Runs of another
folder that stand in for a cell (fingerspin_legacy's 200k-step runs for table1_100k's finger-spin
cells) are listed under the board with what their configs share.
"""
import argparse
import os
import sys
import textwrap

import numpy as np

import runs as rundirs
import stats
import table
from table import Markdown, cell_text, emit, fmt_num, fmt_p, summarise

ALPHA = 0.05
MIN_RUNS_LEAN = 3  # runs a side for a task to count in the across-task probability of improvement


def fmt_adjusted(a):
    """An adjusted p as fmt_p prints it, with a fourth decimal where three would round it onto
    the threshold (0.0497 is 0.0497, not 0.050)."""
    text = fmt_p(a)
    return f"{a:.4f}" if np.isfinite(a) and a != ALPHA and text == fmt_p(ALPHA) else text


def both_sides(groups, ref, metric, step):
    """(our cells, the reference's cells) at step."""
    return summarise(groups, metric, step), summarise(ref, metric, step)


def board(groups, ref, metric, steps, test=stats.welch):
    """(rows, tests made, cells that differ): one row per (task, algorithm) our runs and the
    reference both have; per step our cell, theirs, p and Holm's p over every test of the board.
    test(ours, theirs) -> (statistic, p): Welch's t-test of the means, or stats.spread."""
    keys = [(env, exp) for env, exp in groups if (rundirs.reference_task(env), exp) in ref]
    cells = {s: both_sides(groups, ref, metric, s) for s in steps}
    pairs = [(key, s, cells[s][0].get(key), cells[s][1].get((rundirs.reference_task(key[0]), key[1])))
             for key in keys for s in steps]
    ps = [test(o.values, t.values)[1] if o is not None and t is not None else np.nan for _, _, o, t in pairs]
    adjusted = stats.holm(ps)
    rows, differ = {}, set()
    for (key, s, ours, theirs), p, a in zip(pairs, ps, adjusted):
        hit = np.isfinite(a) and a < ALPHA
        if hit:
            differ.add((key, s))
        row = rows.setdefault(key, [rundirs.env_label(key[0]), rundirs.exp_label(key[1])])
        row += ["–" if ours is None else cell_text(ours), "–" if theirs is None else cell_text(theirs)]
        if test is stats.spread:  # the ratio of the stds, which the rounded cells may hide
            row.append(fmt_num(ours.std / theirs.std, 1) if ours is not None and theirs is not None
                       and ours.n > 1 and theirs.n > 1 and theirs.std > 0 else "–")
        row += [fmt_p(p), f"**{fmt_adjusted(a)}**" if hit else fmt_adjusted(a)]
    rows = list(rows.values())
    return rows, int(np.isfinite(adjusted).sum()), differ


def step_label(s):
    return f"{s // 1000}k" if s % 1000 == 0 else f"{s:,}"


def wider(groups, ref, metric, steps):
    """[(k, n)] per step: in k of the n cells both sides have (2 runs or more each), our std over
    seeds is the larger."""
    counts = []
    for s in steps:
        ours, theirs = both_sides(groups, ref, metric, s)
        pairs = [(c, theirs[(rundirs.reference_task(env), e)]) for (env, e), c in ours.items()
                 if (rundirs.reference_task(env), e) in theirs]
        pairs = [(o, t) for o, t in pairs if o.n > 1 and t.n > 1]
        counts.append((sum(o.std > t.std for o, t in pairs), len(pairs)))
    return counts


def ranking(groups, ref, metric, step):
    """One row per task: the algorithms by mean at step, best first, ours and theirs."""
    ours, theirs = both_sides(groups, ref, metric, step)
    rows = []
    for env in rundirs.envs_of(groups):
        exps = [e for e in rundirs.exps_of(groups) if (env, e) in ours and (rundirs.reference_task(env), e) in theirs]
        if not exps:
            continue

        def ranked(cells, task):
            return sorted(exps, key=lambda e: -cells[(task, e)].mean)

        def text(cells, task):
            return " > ".join(f"{rundirs.exp_label(e)} {fmt_num(cells[(task, e)].mean)}" for e in ranked(cells, task))
        task = rundirs.reference_task(env)
        a, b = text(ours, env), text(theirs, task)
        same = ranked(ours, env) == ranked(theirs, task)
        rows.append([rundirs.env_label(env), a, b, "yes" if same else "no"])
    return rows


def improvement(groups, ref, metric, steps, n_boot):
    """(rows, m): per algorithm, across the tasks both sides have (3 runs or more each),
    P(ours > theirs) at each step (rliable's probability of improvement: per task the chance that
    a run of ours beats a run of theirs, ties half, averaged over tasks) with a stratified
    bootstrap interval at the Bonferroni level 1 - 0.05 / m for the m intervals of the table, so
    that together they hold at 95%. A cell can be alike while every cell leans one way: this is
    the test of the lean."""
    cells = {s: both_sides(groups, ref, metric, s) for s in steps}
    exps = [e for e in rundirs.exps_of(groups)
            if any((rundirs.reference_task(env), e) in cells[s][1] and (env, e) in cells[s][0]
                   for env in rundirs.envs_of(groups) for s in steps)]
    m = len(exps) * len(steps)
    rows = []
    for e in exps:
        row = [rundirs.exp_label(e)]
        for s in steps:
            ours, theirs = cells[s]
            # a task with fewer than 3 runs on a side is left out: the bootstrap can hardly vary
            # them (2 runs have 3 distinct resamples), and the interval would look tighter than it is
            both = [env for env in rundirs.envs_of(groups)
                    if (env, e) in ours and (rundirs.reference_task(env), e) in theirs
                    and min(ours[(env, e)].n, theirs[(rundirs.reference_task(env), e)].n) >= MIN_RUNS_LEAN]
            if not both:
                row += ["–", "–", "0"]
                continue
            point, lo, hi = stats.prob_improvement([ours[(env, e)].values for env in both],
                                                   [theirs[(rundirs.reference_task(env), e)].values for env in both],
                                                   n_boot, conf=1 - ALPHA / m)
            hit = lo > 0.5 or hi < 0.5
            text = f"[{fmt_num(lo, 3)}, {fmt_num(hi, 3)}]"
            row += [fmt_num(point, 3), f"**{text}**" if hit else text, str(len(both))]
        rows.append(row)
    return rows, m


def stand_ins(runs, first):
    """Lines naming the runs that come from another folder than the first, each with the settings
    (config.json args, minus the ones a resume may change and the task and seed) it shares or not
    with the runs of the same algorithm in the first folder."""
    from runlib import RESUMABLE_FLAGS  # lazily: runlib imports torch

    def settings(run):
        config = rundirs.read_config(run.path)
        if config is None:
            return None
        return {k: v for k, v in config["args"].items() if k not in RESUMABLE_FLAGS | {"env", "seed"}}
    base = os.path.abspath(first)
    inside = [os.path.abspath(r.path).startswith(base + os.sep) for r in runs]
    home = {}
    for r, ok in zip(runs, inside):
        if ok:
            home.setdefault(r.exp, settings(r))
    found = {}  # (folder, env, exp, steps, verdict): seeds
    for r, ok in zip(runs, inside):
        if ok:
            continue
        mine, theirs = settings(r), home.get(r.exp)
        # a flag one config lacks counts as None (its default: added to the scripts later)
        differ = None if None in (mine, theirs) else sorted(k for k in set(mine) | set(theirs)
                                                            if mine.get(k) != theirs.get(k))
        if differ is None:
            verdict = f"no {r.exp} run in {first} to compare settings with"
        elif not differ:
            verdict = (f"config.json args as {first}'s {r.exp} runs but for the task, seed, and total steps "
                       "(and the flags a resume may change)")
        else:
            verdict = "**settings differ: " + ", ".join(differ) + "**"
        key = (os.path.relpath(os.path.dirname(r.path)), r.env, r.exp, int(r.steps[-1]), verdict)
        found.setdefault(key, []).append(r.seed)
    return [f"- `{folder}/{env}__{exp}__s{{{','.join(map(str, seeds))}}}` ({steps:,} steps): {verdict}"
            for (folder, env, exp, steps, verdict), seeds in found.items()]


def forest(groups, ref, metric, step, differ, n_tests, path):
    """The board at one step as a picture: per task a panel, per algorithm ours - authors' mean
    with the 95% interval that goes with Welch's test; a cell that differs after Holm's
    adjustment (over all the board's tests) is drawn filled and starred. Writes path (.png) and
    the same figure as .pdf beside it; returns what it drew, [(env, exp, difference, lo, hi, differs)]."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from plot import COLORS, DARK_NEUTRAL, NEUTRAL
    ours, theirs = both_sides(groups, ref, metric, step)
    panels, drawn = [], []
    for env in rundirs.envs_of(groups):
        task = rundirs.reference_task(env)
        exps = [e for e in rundirs.exps_of(groups) if (env, e) in ours and (task, e) in theirs]
        if exps:
            panels.append((env, [(e, ours[(env, e)], theirs[(task, e)]) for e in exps]))
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 0.5 + 0.45 * rows * max(len(c) for _, c in panels) + 0.6 * rows),
                             squeeze=False)
    for ax, (env, cells) in zip(axes.flat, panels):
        for y, (e, o, t) in enumerate(cells):
            d = o.mean - t.mean
            lo, hi = stats.welch_ci(o.values, t.values)
            hit = ((env, e), step) in differ
            drawn.append((env, e, d, lo, hi, hit))
            colour = COLORS.get(rundirs.family(e) or "", DARK_NEUTRAL)
            if np.isfinite(lo):
                ax.errorbar(d, y, xerr=[[d - lo], [hi - d]], fmt="none", ecolor=colour, capsize=3, lw=1.5)
            ax.plot(d, y, "D", ms=7, color=colour, mfc=colour if hit else "white", mew=1.5)
            if hit:
                ax.annotate("*", (d, y), xytext=(0, 5), textcoords="offset points", ha="center", fontsize=14)
        ax.axvline(0, color=NEUTRAL, lw=0.8)
        ax.set_yticks(range(len(cells)), [rundirs.exp_label(e) for e, _, _ in cells])
        ax.set_ylim(len(cells) - 0.5, -0.7)
        ax.set_title(rundirs.env_label(env), fontsize=10)
        ax.tick_params(labelsize=8)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    title = (f"{metric} at {step_label(step)}: ours - authors', mean with 95% Welch interval; filled and * = "
             f"differs after Holm over the board's {n_tests} tests")
    # wrapped to the figure's width (about 15 characters an inch at 9 pt): a one-task board is narrower than its title
    title = textwrap.fill(title, int(15 * fig.get_figwidth()))
    fig.set_figheight(fig.get_figheight() + 0.15 * title.count("\n"))
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    import plot
    plot.save(fig, os.path.splitext(path)[0], dpi=130)
    return drawn


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("logdirs", nargs="+", metavar="LOGDIR", help="folders holding run directories; runs in a "
                   "later folder that are not in the first are listed as stand-ins")
    p.add_argument("--reference", required=True, metavar="FILE", help="reference runs, e.g. "
                   "results/reference/authors_curves.csv")
    p.add_argument("--envs", nargs="+", help="tasks (glob patterns; default: all found)")
    p.add_argument("--algos", nargs="+", help="exp names (glob patterns; default: all found)")
    p.add_argument("--metric", default="test_return", help="progress.csv column (qf_values: mean Q)")
    p.add_argument("--step", type=int, nargs="+", default=[40000, 100000], metavar="S", help="steps of the board")
    p.add_argument("--rank-step", type=int, help="step of the ranking (default: the last --step)")
    p.add_argument("--digits", type=int, default=1, help="decimals of the means and stds (e.g. 4 for a loss)")
    p.add_argument("--no-ranking", action="store_true", help="leave out the ranking table")
    p.add_argument("--spread", action="store_true", help="test the spread over seeds instead of the mean "
                   "(Brown-Forsythe); the ranking and the across-task table are left out")
    p.add_argument("--bootstrap", type=int, default=2000, metavar="N",
                   help="bootstrap resamples of the probability-of-improvement intervals")
    p.add_argument("--out", help="write to this file instead of stdout")
    p.add_argument("--plot", metavar="FILE", help="also draw the board at --plot-step as a picture (FILE.png and "
                   "FILE.pdf): per cell ours - authors' with its 95%% Welch interval, the cells that differ marked")
    p.add_argument("--plot-step", type=int, metavar="S", help="the step of --plot (default: the last --step)")
    args = p.parse_args(argv)
    if not 0 <= args.digits <= 12:
        p.error(f"--digits must be between 0 and 12, got {args.digits}")
    if args.bootstrap < 100:
        p.error(f"--bootstrap must be at least 100, got {args.bootstrap}")
    table.DIGITS = args.digits
    out = Markdown()
    try:
        runs = rundirs.load_runs(args.logdirs, args.envs, args.algos)
        if not runs:
            p.exit(1, f"board.py: no runs with a progress.csv under {' '.join(args.logdirs)}\n")
        groups = rundirs.group_runs(runs)
        ref = rundirs.group_runs(rundirs.load_reference(args.reference, rundirs.reference_tasks(runs), args.algos))
        rows, n_tests, differ = board(groups, ref, args.metric, args.step, stats.spread if args.spread else stats.welch)
        rank_step = args.rank_step or args.step[-1]
        # the spread board has neither the ranking nor the across-task lean: not computed for it
        ranks = None if args.no_ranking or args.spread else ranking(groups, ref, args.metric, rank_step)
        lean, m = (None, 0) if args.spread else improvement(groups, ref, args.metric, args.step, args.bootstrap)
    except (KeyError, FileNotFoundError) as e:
        p.exit(1, f"board.py: {e.args[0]}\n")
    if not rows:
        p.exit(1, "board.py: no task and algorithm has runs both here and in the reference file\n")
    if args.plot:
        plot_step = args.plot_step or args.step[-1]
        if plot_step not in args.step:
            p.error(f"--plot-step {plot_step} is not one of the board's --step values {args.step}")
        forest(groups, ref, args.metric, plot_step, differ, n_tests, args.plot)
    header = ["Task", "Algorithm"]
    for s in args.step:
        k = step_label(s)
        ratio = [f"{k} std ratio"] if args.spread else []
        header += [f"{k} ours", f"{k} authors'", *ratio, f"{k} p", f"{k} p (Holm)"]
    cells = len(rows) * len(args.step)
    what = " in spread" if args.spread else ""
    verdict = (f"{len(differ)} of {cells} cells differ from the authors'{what} (Holm-adjusted "
               f"p < {ALPHA} over the {n_tests} tests made; {cells - n_tests} cells without a test: fewer than 2 runs "
               "on a side, or both sides without variance).")
    test = ("std ratio ours / theirs, the Brown-Forsythe test of equal spread over seeds" if args.spread
            else "Welch's t-test")
    parts = [out.table(f"{args.metric}: ours against the authors', mean ± std (n seeds), {test}, p adjusted "
                       f"for all {n_tests} tests of this board (Holm)", header, rows, [verdict])]
    if args.spread:
        parts.append("Our std over seeds is the larger: " + "; ".join(
            f"at {s:,} in {k} of {n} cells" for s, (k, n) in zip(args.step, wider(groups, ref, args.metric, args.step)))
            + ".")
    else:
        header = ["Algorithm"]
        level = f"{100 * (1 - ALPHA / m):.1f}%"
        for s in args.step:
            header += [f"{step_label(s)} P(ours > authors')", f"{step_label(s)} {level} CI", f"{step_label(s)} tasks"]
        parts.append(out.table(
            f"{args.metric}, across tasks: the probability that a run of ours beats a run of the authors' (rliable's "
            f"probability of improvement: per task over all pairs of seeds, ties half, then the mean over the tasks "
            f"with {MIN_RUNS_LEAN} runs or more a side; 0.5 = no lean), stratified bootstrap interval "
            f"({args.bootstrap} resamples) at {level} each, Bonferroni for the {m} intervals, so together 95%; "
            "bold where an interval excludes 0.5",
            header, lean))
    lines = stand_ins(runs, args.logdirs[0])
    if lines:
        parts.append("Runs from another folder standing in for their cells:\n\n" + "\n".join(lines))
    if ranks is not None:
        parts.append(out.table(f"{args.metric} at step {rank_step:,}: the algorithms of each task by mean, best first",
                               ["Task", "ours", "authors'", "same order"], ranks))
    emit("\n\n".join(parts), args.out)


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    main()
