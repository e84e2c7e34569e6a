"""Paper-style learning curves from run directories: one panel per task, one curve per exp name
(algorithm or variant), the mean over seeds with a +-1 standard deviation band (sample std of the
per-seed values), x in environment steps. Seeds of unequal length are cut to their common steps.
Colours as in the paper: SARC red, SAC green, TD3 purple, DDPG blue, delayed SAC orange; variants
of one algorithm (alpha, 400x300) share its colour in another line style and shade.

    python scripts/plot.py runs                                   # runs/test_return.{png,pdf}
    python scripts/plot.py runs --metric q_error --envs finger-spin cheetah-run walker-stand
    python scripts/plot.py runs --algos 'sarc_alpha*' 'sac_alpha*' --out alpha.png
    python scripts/plot.py results/mechanism --reference results/reference/authors_curves.csv

A panel holds at most four curves: with more (four algorithms and their reference curves), each
algorithm gets a row of panels of its own, each task's column on one y range. --band iqr draws
the median and the 25-75% band instead of the mean and ± 1 std; --sharey puts every panel on one
y range.

--reference FILE overlays the authors' released curves (dashed, the same colour as ours) for every
exp name they have (sac, sarc, td3, ddpg), over the steps our runs cover; with --metric qf_values
their critic 1's mean Q (mean_q1) is drawn. --max-step S draws every run up to step S only.
"""
import argparse
import math
import os
import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

import runs as rundirs  # noqa: E402

# One colour-blind-safe palette for every figure of the repository (Okabe and Ito's eight colours),
# the same colour for the same algorithm everywhere: every script that draws takes its colours here.
PALETTE = {"vermillion": "#D55E00", "bluish green": "#009E73", "reddish purple": "#CC79A7", "blue": "#0072B2",
           "orange": "#E69F00", "sky blue": "#56B4E9", "yellow": "#F0E442", "black": "#000000"}
COLORS = {"sarc": PALETTE["vermillion"], "sac": PALETTE["bluish green"], "td3": PALETTE["reddish purple"],
          "ddpg": PALETTE["blue"], "sac_delayed": PALETTE["orange"]}
OTHER_COLORS = [PALETTE["sky blue"], PALETTE["black"], PALETTE["yellow"]]
NEUTRAL = "#888888"  # zero lines and guides; not a series
DARK_NEUTRAL = "#555555"  # a series that is no algorithm of ours (markers of the authors' side)
# "--" is the authors' (--reference): a variant of ours never takes it
LINESTYLES = ["-", ":", "-.", (0, (5, 1, 1, 1)), (0, (3, 1, 1, 1, 1, 1))]
METRIC_LABELS = {"test_return": "test return", "q_error": "Q-error", "qf_values": "mean Q (training minibatches)",
                 "q_s0a0": "Q(s0, a0) of test episodes"}


def shade(rgb, k):
    """Variant k of a colour: k = 0 the colour itself, odd k darker, even k lighter."""
    if k == 0:
        return rgb
    amount, target = 0.2 + 0.1 * ((k - 1) // 2), (0.0 if k % 2 else 1.0)
    return tuple(c + (target - c) * amount for c in rgb)


def styles(exps):
    """{exp: (colour, linestyle)}: the family's colour; each variant suffix (shared across
    families, so alpha0.1 looks alike for SARC and SAC) gets its own line style and shade."""
    variants = sorted({rundirs.variant(e) for e in exps if rundirs.family(e) and rundirs.variant(e)})
    others = sorted(e for e in exps if rundirs.family(e) is None)
    out = {}
    for e in exps:
        fam = rundirs.family(e)
        if fam is None:
            out[e] = (OTHER_COLORS[others.index(e) % len(OTHER_COLORS)], "-")
            continue
        var = rundirs.variant(e)
        k = variants.index(var) + 1 if var else 0
        out[e] = (shade(mcolors.to_rgb(COLORS[fam]), k), LINESTYLES[k % len(LINESTYLES)])
    return out


def steps_formatter(max_step):
    if max_step >= 1e6:
        return FuncFormatter(lambda x, _: f"{x / 1e6:g}M")
    if max_step >= 1e4:
        return FuncFormatter(lambda x, _: f"{x / 1e3:g}k")
    return FuncFormatter(lambda x, _: f"{x:g}")


MAX_SERIES = 4  # curves a panel holds before the figure becomes small multiples, one algorithm a row


def plot(groups, metric, out_base, cols=3, logy=False, title=None, reference=None, sharey=False, band="std",
         one_panel=False):
    """Draw the figure; write out_base.png and out_base.pdf; return their paths. reference:
    {(env, exp): runs} drawn dashed beside ours of the same (env, exp). Where a task's panel
    would hold more than MAX_SERIES curves (ours and the reference's), each algorithm gets a row
    of its own, one panel per task, the tasks' columns on one y range. sharey: every panel on
    one y range. band: "std", the mean and ± 1 std over seeds; "iqr", the median and the 25-75%
    quantiles (one runaway seed cannot stretch it). one_panel: every task in one panel, however
    many curves."""
    envs, exps = rundirs.envs_of(groups), rundirs.exps_of(groups)
    style = styles(exps)

    def has_ref(env, exp):
        ref = (reference or {}).get((rundirs.reference_task(env), exp))
        return bool(ref) and (env, exp) in groups and metric in ref[0].data

    series = max(sum((env, e) in groups for e in exps) + sum(has_ref(env, e) for e in exps) for env in envs)
    if series > MAX_SERIES and not one_panel:  # small multiples: a row per algorithm, a column per task
        panels = [(env, [exp]) for exp in exps for env in envs]
        cols, rows = len(envs), len(exps)
        fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows), squeeze=False,
                                 sharey="col" if not sharey else True)
    else:
        panels = [(env, exps) for env in envs]
        cols = min(cols, len(envs))
        rows = math.ceil(len(envs) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.4 * rows), squeeze=False, sharey=sharey)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)

    def centre_band(values):
        if band == "geo":  # the geometric mean the Q-error tables test, and x/÷ the geometric std
            logs = np.log10(np.asarray(values, float))
            mid, spread = rundirs.mean_std(logs)
            return 10 ** mid, 10 ** (mid - spread), 10 ** (mid + spread)
        if band == "iqr":
            q25, med, q75 = (np.percentile(values, q, axis=0) for q in (25, 50, 75))
            return med, q25, q75
        mean, std = rundirs.mean_std(values)
        return mean, mean - std, mean + std

    for ax, (env, panel_exps) in zip(axes.flat, panels):
        ax.set_title(rundirs.env_label(env) + (f": {rundirs.exp_label(panel_exps[0])}" if len(panel_exps) == 1
                                                and len(exps) > 1 else ""), fontsize=10)
        max_step = 0
        for exp in panel_exps:
            runs = groups.get((env, exp))
            if not runs:
                continue
            steps, values = rundirs.align(runs, metric)
            if len(steps) == 0:
                print(f"warning: {env} {exp}: the seeds share no step, not drawn", file=sys.stderr)
                continue
            mid, lo, hi = centre_band(values)
            colour, ls = style[exp]
            ax.plot(steps, mid, color=colour, linestyle=ls, linewidth=1.6,
                    label=f"{rundirs.exp_label(exp)} (n={len(runs)})")
            ax.fill_between(steps, lo, hi, color=colour, alpha=0.18, linewidth=0)
            max_step = max(max_step, steps[-1])
        for exp in panel_exps:
            if not has_ref(env, exp):
                continue
            ref = reference[(rundirs.reference_task(env), exp)]
            steps, values = rundirs.align(ref, metric)
            keep = steps <= max_step
            mid, lo, hi = centre_band(values[:, keep])
            colour, _ = style[exp]
            ax.plot(steps[keep], mid, color=colour, linestyle="--", linewidth=1.2,
                    label=f"{rundirs.exp_label(exp)}, authors (n={len(ref)})")
            ax.fill_between(steps[keep], lo, hi, color=colour, alpha=0.07, linewidth=0)
        ax.xaxis.set_major_formatter(steps_formatter(max_step))
        ax.set_xlabel("environment steps")
        ax.set_ylabel(METRIC_LABELS.get(metric, metric) + (" (log scale)" if logy else ""))
        if logy:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save(fig, out_base, dpi=150)


def save(fig, out_base, dpi):
    """Write the figure as out_base.png (at dpi) and out_base.pdf, close it; return the two paths.
    The scripts that draw (plot.py, board.py, sarc_gain.py) all save through this."""
    paths = [out_base + ".png", out_base + ".pdf"]
    os.makedirs(os.path.dirname(os.path.abspath(out_base)), exist_ok=True)
    fig.savefig(paths[0], dpi=dpi)
    fig.savefig(paths[1])
    plt.close(fig)
    return paths


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("logdirs", nargs="+", metavar="LOGDIR", help="folders holding run directories (searched recursively)")
    p.add_argument("--out", help="output file; .png and .pdf are both written (default: FIRST_LOGDIR/METRIC)")
    p.add_argument("--envs", nargs="+", help="tasks to plot (glob patterns; default: all found)")
    p.add_argument("--algos", nargs="+", help="exp names to plot (glob patterns, e.g. 'sarc*'; default: all found)")
    p.add_argument("--metric", default="test_return", help="progress.csv column: test_return, q_error, ...")
    p.add_argument("--cols", type=int, default=3, help="panels per row")
    p.add_argument("--logy", action="store_true", help="logarithmic y axis (useful for q_error)")
    p.add_argument("--title", help="figure title")
    p.add_argument("--max-step", type=int, metavar="S", help="draw only the epochs up to step S")
    p.add_argument("--reference", metavar="FILE", help="overlay the curves of a reference file, e.g. "
                   "results/reference/authors_curves.csv (the authors' released runs)")
    p.add_argument("--sharey", action="store_true", help="every panel on one y range (panels of one quantity "
                   "read side by side)")
    p.add_argument("--band", choices=("std", "iqr", "geo"), default="std", help="std: mean and +-1 std over seeds; iqr: "
                   "median and 25-75%% quantiles, which one runaway seed cannot stretch; geo: geometric mean and x/÷ "
                   "the geometric std (a positive metric such as q_error, tested on log10)")
    p.add_argument("--one-panel", action="store_true", help=f"one panel per task however many curves (default: past "
                   f"{MAX_SERIES} curves a panel, a row per algorithm)")
    args = p.parse_args(argv)
    try:
        runs = rundirs.load_runs(args.logdirs, args.envs, args.algos)
        if args.max_step is not None:
            runs = [r for r in rundirs.upto(runs, args.max_step) if len(r.steps)]
        if not runs:
            p.exit(1, f"plot.py: no runs with a progress.csv under {' '.join(args.logdirs)}"
                      f"{' matching the --envs/--algos given' if args.envs or args.algos else ''}\n")
        out = args.out or os.path.join(args.logdirs[0], args.metric)
        base, ext = os.path.splitext(out)
        ref = (rundirs.group_runs(rundirs.load_reference(args.reference, rundirs.reference_tasks(runs), args.algos))
               if args.reference else None)
        paths = plot(rundirs.group_runs(runs), args.metric, base if ext.lower() in (".png", ".pdf") else out,
                     args.cols, args.logy, args.title, ref, args.sharey, args.band, args.one_panel)
    except (KeyError, FileNotFoundError) as e:
        p.exit(1, f"plot.py: {e.args[0]}\n")
    print("\n".join(paths))


if __name__ == "__main__":
    main()
