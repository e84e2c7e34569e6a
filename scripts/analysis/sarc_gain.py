"""Where does SARC help? Per task, SARC - SAC at one step (ours and the authors'), against how
large SAC's fixed entropy bonus is beside the task's reward.

    python scripts/analysis/sarc_gain.py results/table1_100k results/fingerspin_legacy results/pybullet_100k \\
        --reference results/reference/authors_curves.csv --step 100000 --out gain.md --plot gain.png

The measure of the bonus, per task: m = alpha * dim(A) * T / R*, where alpha * dim(A) is the scale
of the bonus -alpha * log pi a step (log pi of a d-dimensional policy grows with d; SAC's own
target entropy is -dim(A)), T the task's episode length (its time limit) and R* the best final
test return of the authors' SAC and SARC runs (their last epoch, 2M steps): the return a good
policy of the task reaches, so R* / T is the task's reward a step. R* is taken from the final
policies, not from SAC's return at the step compared, which would make the test circular (a SAC
that fails has a small return, and SARC a large gain beside it). The gain is normalised the
same way, (SARC - SAC) / R*, so that tasks with other reward scales can be ranked together.
Spearman's rho of m against the normalised gain, over the tasks each side has, with its p.
The interval of a gain is the one that goes with Welch's test (stats.welch_ci).
"""
import argparse
import os
import sys

import numpy as np
from scipy import stats as sps

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # scripts/analysis/ -> the repository
sys.path[:0] = [ROOT, os.path.join(ROOT, "scripts")]

import runs as rundirs  # noqa: E402
import stats  # noqa: E402
from table import Markdown, emit, fmt_num, fmt_p, summarise  # noqa: E402

ALGOS = ("sac", "sarc")
DMC_EPISODE = 1000  # a DeepMind Control episode: 1000 steps (dm_control's own time limit, no gymnasium spec)


def action_dims(tasks):
    """{task: dim(A), T}: the action dimension and the time limit of each task, from the task."""
    import envs  # lazily: gymnasium, dm_control and pybullet load with it
    out = {}
    for task in tasks:
        env = envs.make_env(task, 0)
        limit = getattr(env.spec, "max_episode_steps", None) if env.spec is not None else None
        out[task] = int(np.prod(env.action_space.shape)), int(limit or DMC_EPISODE)
        env.close()
    return out


def best_final(ref, task):
    """R*: the best final test return among the reference's SAC and SARC runs of task."""
    finals = [r.column("test_return")[-1] for a in ALGOS for r in ref.get((task, a), [])]
    return float(np.max(finals)) if finals else float("nan")


def gain(cells, key_sac, key_sarc):
    """(difference, lo, hi, p, n_sac, n_sarc) of SARC - SAC, or None where a side is missing."""
    a, b = cells.get(key_sarc), cells.get(key_sac)
    if a is None or b is None:
        return None
    lo, hi = stats.welch_ci(a.values, b.values)
    return a.mean - b.mean, lo, hi, stats.welch(a.values, b.values)[1], b.n, a.n


def gains(groups, ref, step, alpha, dims):
    """One row per task the reference has SAC and SARC for: (our env or the task, task, dim(A), T,
    R*, m, our gain or None, their gain or None)."""
    ours, theirs = summarise(groups, "test_return", step), summarise(ref, "test_return", step)
    mine = {rundirs.reference_task(env): env for env, _ in groups}
    tasks = sorted({t for t, a in ref if a in ALGOS}, key=rundirs.env_key)
    rows = []
    for task in tasks:
        if not all((task, a) in ref for a in ALGOS):
            continue
        env = mine.get(task, task)
        dim, horizon = dims[task]
        r_star = best_final(ref, task)
        m = alpha * dim * horizon / r_star
        rows.append((env, task, dim, horizon, r_star, m, gain(ours, (env, "sac"), (env, "sarc")),
                     gain(theirs, (task, "sac"), (task, "sarc"))))
    return rows


def spearman(rows, side):
    """(rho, p, n) of m against the normalised gain over the tasks with a gain on side (6 = ours,
    7 = theirs)."""
    pts = [(r[5], r[side][0] / r[4]) for r in rows if r[side] is not None]
    if len(pts) < 3:
        return float("nan"), float("nan"), len(pts)
    res = sps.spearmanr(*zip(*pts))
    return float(res.statistic), float(res.pvalue), len(pts)


def gain_text(g, r_star):
    if g is None:
        return ["–", "–", "–"]
    d, lo, hi, p, n_sac, n_sarc = g
    interval = f"[{fmt_num(lo)}, {fmt_num(hi)}]" if np.isfinite(lo) else "–"
    return [f"{fmt_num(d)} {interval} ({n_sarc}, {n_sac})", fmt_num(d / r_star, 3), fmt_p(p)]


def spread_labels(fig, labels):
    """Tasks of nearly equal m and gain would print their names over each other: left to right,
    move each name down a line at a time until its box overlaps no name placed before it."""
    renderer = fig.canvas.get_renderer()
    placed = []
    for label in sorted(labels, key=lambda t: (t.xy[0], -t.xy[1])):
        box = label.get_window_extent(renderer)
        while any(box.overlaps(b) for b in placed):
            dx, dy = label.xyann
            label.xyann = (dx, dy - box.height * 72 / fig.dpi - 1)  # offsets are in points
            box = label.get_window_extent(renderer)
        placed.append(box)


def draw(rows, step, rho, path):
    """m (log scale) against the normalised gain with its interval, ours filled, theirs open."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import plot
    fig, ax = plt.subplots(figsize=(7.5, 5.4))
    labels, key = [], {}
    # tasks of nearly equal m sit on one x: each task is a number beside its points, named in a key
    # below the axes; theirs a little left of the task's m, ours a little right, so the pair reads apart
    order = sorted(rows, key=lambda r: r[5])
    number = {r[0]: i + 1 for i, r in enumerate(order)}
    # tasks whose m lie within 10% of each other are drawn side by side around their mean m, 8% apart,
    # so that their bars and numbers do not overlap (x is then m only to within that spread)
    clusters, x_of = [], {}
    for r in order:
        if clusters and r[5] / clusters[-1][0][5] < 1.1:
            clusters[-1].append(r)
        else:
            clusters.append([r])
    for c in clusters:
        centre = np.exp(np.mean([np.log(r[5]) for r in c]))
        for i, r in enumerate(c):
            x_of[r[0]] = centre * 1.08 ** (i - (len(c) - 1) / 2)
    for side, label, style, nudge in ((7, "authors'", dict(mfc="white", color=plot.DARK_NEUTRAL, marker="s"), 0.985),
                                      (6, "ours", dict(color=plot.COLORS["sarc"], marker="o"), 1.015)):
        pts = [(x_of[r[0]], r[side], r[4], r[0]) for r in rows if r[side] is not None]
        for i, (m, (d, lo, hi, *_), r_star, env) in enumerate(pts):
            y = d / r_star
            err = [[y - lo / r_star], [hi / r_star - y]] if np.isfinite(lo) else None
            ax.errorbar(m * nudge, y, yerr=err, ls="none", capsize=3, ms=6, label=label if i == 0 else None, **style)
            if side == 7:
                key[number[env]] = rundirs.env_label(rundirs.reference_task(env)).replace("BulletEnv-v0", " (Bullet)")
                labels.append(ax.annotate(str(number[env]), (m * nudge, y), xytext=(-8, 3),
                                          textcoords="offset points", fontsize=8, ha="right"))
    fig.text(0.01, 0.01, "  ".join(f"{k} {v}" for k, v in sorted(key.items())), fontsize=7, wrap=True)
    ax.axhline(0, color=plot.NEUTRAL, lw=0.8)
    ax.set_xscale("log")
    from matplotlib.ticker import LogFormatterSciNotation

    class Plain(LogFormatterSciNotation):
        """matplotlib's choice of which log ticks to label, printed as 0.3 rather than 3 x 10^-1."""
        def __call__(self, x, pos=None):
            return f"{x:g}" if super().__call__(x, pos) else ""
    ax.xaxis.set_major_formatter(Plain())
    ax.xaxis.set_minor_formatter(Plain(labelOnlyBase=False))
    ax.set_xlabel("entropy bonus beside the reward: alpha * dim(A) * T / R* (log scale)")
    ax.set_ylabel(f"(SARC - SAC) / R* at {step:,} steps")
    ax.set_title("; ".join(f"{name}: Spearman rho {fmt_num(r, 2)} (p {fmt_p(p)}, {n} tasks)"
                           for name, (r, p, n) in rho.items()), fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    spread_labels(fig, labels)
    import plot
    plot.save(fig, os.path.splitext(path)[0], dpi=130)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("logdirs", nargs="+", metavar="LOGDIR", help="folders holding our sac and sarc runs")
    p.add_argument("--reference", required=True, metavar="FILE", help="the authors' curves")
    p.add_argument("--step", type=int, default=100000, help="the step SARC and SAC are compared at")
    p.add_argument("--alpha", type=float, default=0.2, help="SAC's fixed entropy coefficient (the paper's 0.2)")
    p.add_argument("--out", help="write the table to this file instead of stdout")
    p.add_argument("--plot", metavar="FILE", help="also draw the figure (FILE.png and FILE.pdf)")
    args = p.parse_args(argv)
    if not args.alpha > 0:
        p.error(f"--alpha must be positive, got {args.alpha}")
    try:
        runs = rundirs.load_runs(args.logdirs, None, list(ALGOS))
        ref = rundirs.group_runs(rundirs.load_reference(args.reference, None, list(ALGOS)))
    except (KeyError, FileNotFoundError) as e:
        p.exit(1, f"sarc_gain.py: {e.args[0]}\n")
    groups = rundirs.group_runs(runs)
    tasks = sorted({t for t, _ in ref}, key=rundirs.env_key)
    rows = gains(groups, ref, args.step, args.alpha, action_dims(tasks))
    if not rows:
        p.exit(1, "sarc_gain.py: the reference file has no task with both SAC and SARC runs\n")
    rho = {"ours": spearman(rows, 6), "authors'": spearman(rows, 7)}
    table = []
    for env, task, dim, horizon, r_star, m, mine, theirs in rows:
        table.append([rundirs.env_label(env), str(dim), str(horizon), fmt_num(r_star), fmt_num(m, 3),
                      *gain_text(mine, r_star), *gain_text(theirs, r_star)])
    header = ["Task", "dim(A)", "T", "R*", "m", "ours SARC − SAC [95%] (n SARC, SAC)", "ours / R*", "ours p",
              "authors' SARC − SAC [95%] (n)", "authors' / R*", "authors' p"]
    notes = [f"m = α·dim(A)·T / R* with α = {args.alpha}: the fixed entropy bonus's scale over an episode beside "
             "R*, the best final (2M-step) test return of the authors' SAC and SARC runs of the task. Intervals: "
             "Welch's, 95%, of the difference of means; p: Welch's test, not adjusted for the tasks."]
    notes += [f"Spearman's ρ of m against (SARC − SAC) / R*, {name}: {fmt_num(r, 3)} (p = {fmt_p(pv)}, {n} tasks)."
              for name, (r, pv, n) in rho.items()]
    emit(Markdown().table(f"SARC − SAC in test return at {args.step:,} steps, against the entropy bonus's scale",
                          header, table, notes), args.out)
    if args.plot:
        draw(rows, args.step, rho, args.plot)


if __name__ == "__main__":
    main()
