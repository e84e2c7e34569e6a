"""results_tests.py: the tests docs/results.md and its appendix quote that no table.py table
holds: Welch's tests between two folders, two exp names or our runs and the authors', one
difference of differences, and the power of n = 5 against 5. Each subcommand writes one markdown
table (--out FILE, default stdout); scripts/study_figures.sh runs them.

    python scripts/analysis/results_tests.py ablations results/mechanism --variants sarc_kink0 sac_push2
    python scripts/analysis/results_tests.py physics results/table1_100k results/mechanism
    python scripts/analysis/results_tests.py seeds results/fingerspin_legacy results/fingerspin --exp sarc
    python scripts/analysis/results_tests.py ours-theirs results/mechanism:walker-stand results/fingerspin:finger-spin
    python scripts/analysis/results_tests.py dod results/autotune6 results/autotune --task cheetah-run
    python scripts/analysis/results_tests.py power --n 5 --d 1 2
    python scripts/analysis/results_tests.py detectable --n 5 --tests 1 8 46

ablations: each variant − the baseline exp (default sac) per task, test return at --step.
physics: the same exp on the old inertia (OLD's TASK-legacyinertia) − today's physics (TODAY's TASK).
seeds: one exp of two folders, every seed's value and Welch's p, per step (finger-spin's physics).
ours-theirs: FOLDER:TASK against the authors' curves of that task, per algorithm, metric and step:
    the 95% Welch interval of ours − theirs.
dod: (a − b) in OLD − (a − b) in TODAY for one task (exps a and b, default sarc_autotune and
    sac_autotune), Welch-Satterthwaite's degrees of freedom over the four groups (stats.diff_of_diffs).
detectable: the difference such a test detects with 80% power as the smallest p of a Holm family
    of m tests (level 0.05 / m), per m.
power: the power of a two-sided two-sample t-test at 5% with n seeds a side, for true differences
    of d standard deviations (the noncentral t).
"""
import argparse
import os
import sys

import numpy as np
from scipy import stats as sps

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # scripts/analysis/ -> the repository
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import runs as rundirs  # noqa: E402
import stats  # noqa: E402
from table import Markdown, emit, fmt_num, fmt_p, mean_sd  # noqa: E402

REFERENCE = os.path.join("results", "reference", "authors_curves.csv")
LEGACY = "-legacyinertia"  # the authors' physics (envs.LEGACY_INERTIA)


def values(folder, task, exp, step):
    """The test return at step of every run of exp on task in folder (seed order)."""
    return rundirs.values_at(rundirs.load_runs([folder], envs=[task], exps=[exp]), "test_return", step)[0]


def welch_row(a, b):
    """a − b, its 95% Welch interval and p, as three cells."""
    lo, hi = stats.welch_ci(a, b)
    d = a.mean() - b.mean() if len(a) and len(b) else float("nan")
    return [fmt_num(d), f"[{fmt_num(lo)}, {fmt_num(hi)}]", fmt_p(stats.welch(a, b)[1])]


def ablations(args):
    rows = []
    for task in args.tasks:
        base = values(args.folder, task, args.baseline, args.step)
        for v in args.variants:
            a = values(args.folder, task, v, args.step)
            rows.append([task, rundirs.exp_label(v), mean_sd(a), mean_sd(base), *welch_row(a, base)])
    header = ["Task", "variant", "its return", rundirs.exp_label(args.baseline), "variant − " + rundirs.exp_label(args.baseline),
              "95% interval", "p (Welch)"]
    return Markdown().table(f"Test return at {args.step // 1000}k steps, each variant against our "
                            f"{rundirs.exp_label(args.baseline)} ({args.folder}); not adjusted", header, rows)


def physics(args):
    rows = []
    for task in args.tasks:
        for exp in args.exps:
            old, today = values(args.old, task + LEGACY, exp, args.step), values(args.today, task, exp, args.step)
            rows.append([task, rundirs.exp_label(exp), mean_sd(old), mean_sd(today), *welch_row(old, today)])
    header = ["Task", "algorithm", f"old inertia ({args.old})", f"today's physics ({args.today})", "old − today",
              "95% interval", "p (Welch)"]
    return Markdown().table(f"Test return at {args.step // 1000}k steps on the two physics; not adjusted", header, rows)


def seeds(args):
    rows = []
    for step in args.step:
        a, b = values(args.a, args.task_a, args.exp, step), values(args.b, args.task_b, args.exp, step)
        rows.append([f"{step // 1000}k", ", ".join(fmt_num(x) for x in a), ", ".join(fmt_num(x) for x in b),
                     *welch_row(a, b)])
    side = lambda folder, task: folder if task == "*" else f"{task} ({folder})"  # noqa: E731
    header = ["step", f"{side(args.a, args.task_a)}, seed 0, 1, ...", f"{side(args.b, args.task_b)}, seed 0, 1, ...",
              "difference", "95% interval", "p (Welch)"]
    return Markdown().table(f"{rundirs.exp_label(args.exp)}'s test return, seed by seed; not adjusted", header, rows)


def ours_theirs(args):
    rows = []
    for spec in args.pairs:
        folder, _, task = spec.partition(":")
        if not task:
            raise SystemExit(f"results_tests.py: '{spec}' is not FOLDER:TASK")
        for algo in args.algos:
            ours = rundirs.load_runs([folder], envs=[task], exps=[algo])
            theirs = rundirs.load_reference(args.reference, envs=[rundirs.reference_task(task)], exps=[algo])
            for metric in args.metrics:
                for step in args.step:
                    a, b = rundirs.values_at(ours, metric, step)[0], rundirs.values_at(theirs, metric, step)[0]
                    if len(a) and len(b):
                        rows.append([task, rundirs.exp_label(algo), metric, f"{step // 1000}k", mean_sd(a), mean_sd(b),
                                     *welch_row(a, b)])
    header = ["Task", "algorithm", "metric", "step", "ours", "theirs", "ours − theirs", "95% interval", "p (Welch)"]
    return Markdown().table("Our runs against the authors' curves (results/reference/authors_curves.csv); "
                            "not adjusted", header, rows)


def dod(args):
    a, b = args.exps
    cells = [values(f, args.task + "*", e, args.step) for f in (args.old, args.today) for e in (a, b)]
    d, lo, hi, t, df, p = stats.diff_of_diffs(*cells)
    la, lb = rundirs.exp_label(a), rundirs.exp_label(b)
    rows = [[args.task, fmt_num(cells[0].mean() - cells[1].mean()), fmt_num(cells[2].mean() - cells[3].mean()),
             fmt_num(d), f"[{fmt_num(lo)}, {fmt_num(hi)}]", fmt_num(df), fmt_p(p)]]
    header = ["Task", f"{la} − {lb} ({args.old})", f"{la} − {lb} ({args.today})", "difference of the two",
              "95% interval", "df (Welch-Satterthwaite)", "p"]
    return Markdown().table(f"Test return at {args.step // 1000}k steps: one difference of differences; "
                            "not adjusted", header, rows)


def power(n, d, level=0.05):
    """Power of the two-sided two-sample t-test at level with n a side, for a true difference of d
    standard deviations: P(|T| > t_crit) with T noncentral t, df 2n − 2, noncentrality d √(n/2)."""
    df, nc = 2 * n - 2, d * np.sqrt(n / 2)
    t = sps.t.ppf(1 - level / 2, df)
    # the far tail's cdf is NaN for a large noncentrality, where it is 0
    return float(sps.nct.sf(t, df, nc) + np.nan_to_num(sps.nct.cdf(-t, df, nc)))


def detectable(n, level=0.05, target=0.8):
    """The true difference, in standard deviations, that the test detects with probability target."""
    from scipy.optimize import brentq
    return float(brentq(lambda d: power(n, d, level) - target, 1e-3, 10))


def detectable_table(args):
    if args.plot:
        power_figure(args.n, args.tests, args.plot)
    rows = [[str(m), f"{0.05 / m:.4g}", f"{detectable(args.n, 0.05 / m):.2f}"] for m in args.tests]
    return Markdown().table(
        f"The true difference (in standard deviations of a cell) that a two-sided t-test of {args.n} against "
        f"{args.n} seeds detects with 80% power where it is its Holm family's smallest p (level 0.05 / m, Holm's "
        f"strictest step); Welch's test, which the pages use, has a little less power",
        ["tests in the family (m)", "level", "difference detected with 80% power"], rows)


def power_figure(n, tests, path):
    """Power against the true difference for the smallest, a middle and the largest Holm family
    size m of tests (level 0.05 / m)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import plot
    fig, ax = plt.subplots(figsize=(5.2, 3.2))
    d = np.linspace(0, 6, 121)
    drawn = sorted({tests[0], tests[len(tests) // 2], tests[-1]})
    for m, colour, style in zip(drawn, plot.OTHER_COLORS, plot.LINESTYLES):
        ax.plot(d, [power(n, x, 0.05 / m) for x in d], color=colour, linestyle=style, linewidth=1.6, label=f"m = {m}")
    ax.axhline(0.8, color=plot.NEUTRAL, linewidth=0.8, linestyle=":")
    ax.set_xlabel("true difference (standard deviations of a cell)")
    ax.set_ylabel("power")
    ax.set_title(f"Two-sided t-test, {n} against {n} seeds, at level 0.05 / m", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    plot.save(fig, os.path.splitext(path)[0], dpi=130)


def power_table(args):
    rows = [[f"{d:g}", f"{power(args.n, d):.2f}"] for d in args.d]
    return Markdown().table(f"Power of a two-sided t-test at 5%, {args.n} against {args.n} seeds",
                            ["true difference (standard deviations)", "power"], rows)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("ablations", help="variants against the baseline exp, per task")
    s.add_argument("folder")
    s.add_argument("--variants", nargs="+", required=True)
    s.add_argument("--baseline", default="sac")
    s.add_argument("--tasks", nargs="+", default=["walker-stand", "cheetah-run"])
    s.add_argument("--step", type=int, default=100000)
    s = sub.add_parser("physics", help="old inertia against today's physics, per task and exp")
    s.add_argument("old", help="folder of the TASK-legacyinertia runs")
    s.add_argument("today", help="folder of the TASK runs")
    s.add_argument("--tasks", nargs="+", default=["walker-stand", "cheetah-run"])
    s.add_argument("--exps", nargs="+", default=["sarc", "sac"])
    s.add_argument("--step", type=int, default=100000)
    s = sub.add_parser("seeds", help="one exp of two folders, seed by seed")
    s.add_argument("a")
    s.add_argument("b")
    s.add_argument("--exp", required=True)
    s.add_argument("--task-a", default="*", help="the task pattern in a (default: any)")
    s.add_argument("--task-b", default="*", help="the task pattern in b (default: any)")
    s.add_argument("--step", type=int, nargs="+", default=[100000, 200000])
    s = sub.add_parser("ours-theirs", help="our runs against the authors' curves")
    s.add_argument("pairs", nargs="+", metavar="FOLDER:TASK")
    s.add_argument("--reference", default=REFERENCE)
    s.add_argument("--algos", nargs="+", default=["sac", "sarc"])
    s.add_argument("--metrics", nargs="+", default=["test_return", "qf_values"])
    s.add_argument("--step", type=int, nargs="+", default=[40000, 100000, 200000])
    s = sub.add_parser("dod", help="one difference of differences between two folders")
    s.add_argument("old")
    s.add_argument("today")
    s.add_argument("--task", required=True, help="the task's name without -legacyinertia (both folders' runs of it)")
    s.add_argument("--exps", nargs=2, default=["sarc_autotune", "sac_autotune"])
    s.add_argument("--step", type=int, default=100000)
    s = sub.add_parser("power", help="power of n against n seeds")
    s.add_argument("--n", type=int, default=5)
    s.add_argument("--d", type=float, nargs="+", default=[1.0, 2.0])
    s = sub.add_parser("detectable", help="the difference n against n seeds detects with 80%% power, per Holm family size")
    s.add_argument("--n", type=int, default=5)
    s.add_argument("--tests", type=int, nargs="+", default=[1], metavar="M")
    s.add_argument("--plot", metavar="FILE", help="also draw power against the difference per m (FILE.png, .pdf)")
    for s in sub.choices.values():
        s.add_argument("--out", help="write the table here (default: stdout)")
    args = p.parse_args(argv)
    if args.cmd in ("power", "detectable") and args.n < 2:
        p.error("--n must be at least 2")
    text = {"ablations": ablations, "physics": physics, "seeds": seeds, "ours-theirs": ours_theirs, "dod": dod,
            "power": power_table, "detectable": detectable_table}[args.cmd](args)
    emit(text, args.out)


if __name__ == "__main__":
    main()
