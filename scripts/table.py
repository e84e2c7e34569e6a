"""The final test return (last epoch of each run; mean ± sample std over seeds, and the number of
seeds n) per task and algorithm, best mean per row in bold, as in the paper's Table 1.

    python scripts/table.py runs                      # markdown
    python scripts/table.py runs --paper --stats      # + the paper's numbers, + significance
    python scripts/table.py runs --format latex --out table1.tex
    python scripts/table.py results/mechanism --step 40000 100000 --reference results/reference/authors_curves.csv

--step S ... reports each run's value at step S instead of its last epoch (runs that lack S are
left out), one table per step. --reference FILE adds, for every exp name the file has (the authors'
sac, sarc, td3, ddpg), their runs at the same step beside ours, with Welch's t-test of ours
against theirs.

--paper adds, beside each of our columns that the paper reports, the paper's own number (Table 1,
Appendix A Table 2; its bold kept). --stats adds, per task, SARC vs SAC (and each SARC variant vs
the SAC variant of the same name, e.g. sarc_alpha0.1 vs sac_alpha0.1): the difference of means, its
95% percentile bootstrap interval (seeds resampled), Welch's t-test; across tasks the probability
of improvement P(SARC > SAC) and the interquartile mean (IQM) of normalised final returns, each
with a 95% stratified bootstrap interval (numpy/scipy; the estimators rliable uses).
"""
import argparse
import os
import sys
from dataclasses import dataclass

import numpy as np

import paper_results
import runs as rundirs
import stats


@dataclass
class Cell:
    """Final values of one (task, exp name) over its seeds."""
    values: np.ndarray
    steps: np.ndarray

    @property
    def n(self):
        return len(self.values)

    @property
    def mean(self):
        return rundirs.mean_std(self.values)[0]

    @property
    def std(self):
        return rundirs.mean_std(self.values)[1]

    @property
    def uneven(self):
        return self.steps.min() != self.steps.max()


def summarise(groups, metric, step=None):
    """{(env, exp): Cell} of final values, or of the values at step (runs lacking it left out)."""
    if step is None:
        return {key: Cell(*rundirs.final_values(runs, metric)) for key, runs in groups.items()}
    cells = {}
    for key, runs in groups.items():
        values, have = rundirs.values_at(runs, metric, step)
        if len(have):
            cells[key] = Cell(values, np.full(len(have), float(step)))
    return cells


def best(cells, lower_is_better=False):
    """The exp names with the best mean among cells {exp: Cell} (ties all count)."""
    means = {exp: c.mean for exp, c in cells.items() if np.isfinite(c.mean)}
    if not means:
        return set()
    target = (min if lower_is_better else max)(means.values())
    return {exp for exp, m in means.items() if m == target}


DIGITS = 1  # decimals of the means, stds and differences (--digits)


def fmt_num(x, digits=None):
    digits = DIGITS if digits is None else digits
    return "–" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def mean_std_text(c):
    """mean ± std over a cell's seeds; one seed has no std, so its mean alone."""
    return fmt_num(c.mean) if c.n == 1 else f"{fmt_num(c.mean)} ± {fmt_num(c.std)}"


def cell_text(c):
    """mean ± std (n)."""
    return f"{mean_std_text(c)} ({c.n})"


def mean_sd(v, digits=None):
    """mean ± sample std (n) of an array of values; one value: itself (1)."""
    v = np.asarray(v, float)
    if len(v) == 1:
        return f"{fmt_num(v[0], digits)} (1)"
    return f"{fmt_num(v.mean(), digits)} ± {fmt_num(v.std(ddof=1), digits)} ({len(v)})"


def fmt_p(p):
    if not np.isfinite(p):
        return "–"
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


class Markdown:
    def bold(self, s):
        return f"**{s}**"

    def note(self, s):
        return s

    def text(self, s):
        return s

    def table(self, caption, header, rows, notes=()):
        """caption, header and notes are plain text; rows are cells already formatted."""
        align = ["---"] + ["---:"] * (len(header) - 1)
        lines = [f"**{caption}**", "", "| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines + (["", "\n\n".join(notes)] if notes else []))  # a paragraph each


class Latex:
    REPLACE = {"\\": r"\textbackslash{}", "_": r"\_", "%": r"\%", "&": r"\&", "#": r"\#",
               "±": r"$\pm$", "α": r"$\alpha$", "×": r"$\times$", "−": "$-$", "–": "--", "†": r"$^\dagger$"}

    def bold(self, s):
        return rf"\textbf{{{s}}}"

    def note(self, s):
        return f"% {self.text(s)}"

    def text(self, s):
        return "".join(self.REPLACE.get(ch, ch) for ch in s)

    def table(self, caption, header, rows, notes=()):
        """caption, header and notes are plain text; rows are cells already formatted."""
        lines = [f"% {self.text(caption)}", r"\begin{tabular}{l" + "r" * (len(header) - 1) + "}", r"\toprule",
                 " & ".join(rf"\textbf{{{self.text(h)}}}" for h in header) + r" \\", r"\midrule"]
        lines += [" & ".join(r) + r" \\" for r in rows]
        lines += [r"\bottomrule", r"\end{tabular}"] + [f"% {self.text(n)}" for n in notes]
        return "\n".join(lines)


def results_table(cells, envs, exps, out, metric, paper, final=True, beside=None):
    """The main table: one row per task, a column per exp name (+ the paper's where it has one;
    + the reference's cell of the same name at the same step with beside, untested)."""
    lower = metric == "q_error"
    paper_cols = [e for e in exps if paper and any(paper_results.paper_value(env, e) is not None for env in envs)]
    header = ["Task"]
    for e in exps:
        header.append(rundirs.exp_label(e))
        if beside is not None:
            header.append(rundirs.exp_label(e) + " (authors')")
        if e in paper_cols:
            header.append(rundirs.exp_label(e) + " (paper)")
    rows, uneven = [], False
    for env in envs:
        row_cells = {e: cells[(env, e)] for e in exps if (env, e) in cells}
        winners = best(row_cells, lower)
        row = [out.text(rundirs.env_label(env))]
        for e in exps:
            c = row_cells.get(e)
            if c is None:
                row.append("–")
            else:
                s = out.text(mean_std_text(c))
                s = out.bold(s) if e in winners else s
                mark = out.text("†") if c.uneven else ""
                uneven |= c.uneven
                row.append(f"{s} ({c.n}){mark}")
            if beside is not None:
                theirs = beside.get((rundirs.reference_task(env), e))
                row.append("–" if theirs is None else f"{out.text(mean_std_text(theirs))} ({theirs.n})")
            if e in paper_cols:
                v = paper_results.paper_value(env, e)
                s = fmt_num(v, 2)
                row.append(out.bold(s) if v is not None and e in paper_results.BOLD.get(rundirs.reference_task(env), ()) else s)
        rows.append(row)
    all_steps = np.concatenate([c.steps for c in cells.values()])
    at = (f"at step {int(all_steps[0]):,}" if all_steps.min() == all_steps.max()
          else f"at each run's last epoch (steps {int(all_steps.min()):,}–{int(all_steps.max()):,})")
    caption = (f"{'Final ' if final else ''}{metric} {at}: mean ± std over seeds (n seeds); best mean per row in bold"
               + ("; paper: its Table 1 / Appendix A, bold as printed" if paper_cols else "")
               + ("; beside each, the authors' runs at the same step (no test here)" if beside is not None else ""))
    notes = ["† these seeds ended at different steps; each seed's last epoch is used"] if uneven else []
    return out.table(caption, header, rows, notes)


def reference_table(cells, ref_cells, envs, exps, out, metric, step, against=None):
    """Ours beside the reference runs, Welch's t-test between them: each exp name against the
    reference runs of the same name, or with against, every exp name against each of those."""
    def cell(c):
        return out.text(cell_text(c))
    rows = []
    for env in envs:
        for e in exps:
            if (env, e) not in cells:
                continue
            ours = cells[(env, e)]
            if against is None:
                theirs = ref_cells.get((rundirs.reference_task(env), e))
                if theirs is None:
                    continue
                rows.append([out.text(rundirs.env_label(env)), out.text(rundirs.exp_label(e)), cell(ours), cell(theirs),
                             fmt_num(ours.mean - theirs.mean), fmt_p(stats.welch(ours.values, theirs.values)[1])])
                continue
            row = [out.text(rundirs.env_label(env)), out.text(rundirs.exp_label(e)), cell(ours)]
            for a in against:
                theirs = ref_cells.get((rundirs.reference_task(env), a))
                row += ["–", "–"] if theirs is None else [cell(theirs), fmt_p(stats.welch(ours.values, theirs.values)[1])]
            rows.append(row)
    at = f"at step {step:,}" if step is not None else "at the last epoch"
    if not rows:
        return out.note(f"(no task and exp name {at} has runs both here and in the reference file)")
    if against is None:
        header = ["Task", "Algorithm", "ours", "authors", "ours − authors", "p"]
    else:
        header = ["Task", "ours", "mean ± std (n)"]
        for a in against:
            header += [f"authors' {rundirs.exp_label(a)}", f"p vs {rundirs.exp_label(a)}"]
    return out.table(f"{metric} {at}: ours against the reference runs (the authors'), mean ± std (n), "
                     "Welch's t-test", header, rows)


def comparison_pairs(exps, compare):
    """[(a, b)]: each --compare A B in turn, else every sarc* exp name with its sac* counterpart."""
    if compare:
        return [tuple(pair) for pair in compare]
    return [(e, "sac" + e[len("sarc"):]) for e in exps
            if rundirs.family(e) == "sarc" and "sac" + e[len("sarc"):] in exps]


ONE_RUN = ("–: no interval where a group it resamples has a single run (each resample of one run is that run, "
           "so the interval would be the point)")


def ci_text(out, lo, hi, groups, digits=1):
    """"[lo, hi]", or "–" where a resampled group has fewer than 2 runs."""
    if min(len(g) for g in groups) < 2:
        return "–"
    return out.text(f"[{fmt_num(lo, digits)}, {fmt_num(hi, digits)}]")


# the reason, once: docs/methods.md (the resampled mean of n runs takes few distinct values and
# its variance is (n - 1)/n of s^2/n)
FEW_RUNS = ("A seed-resampling interval from 2 to 4 runs a side is rough: it understates the uncertainty "
            "(docs/methods.md)")


def one_run_notes(rows):
    """[ONE_RUN] where a row's interval (its third cell) was left out, else []."""
    return [ONE_RUN] if any(r[2] == "–" for r in rows) else []


def few_runs_notes(sizes):
    """[FEW_RUNS] where a difference's smaller group (sizes: one per row) has 2 to 4 runs, else []."""
    return [FEW_RUNS] if any(2 <= n < 5 for n in sizes) else []


def stats_tables(cells, envs, exps, out, metric, compare, n_boot, step=None):
    parts, improvement, what = [], [], f"{metric} at step {step:,}" if step is not None else f"final {metric}"
    pairs = comparison_pairs(exps, compare)
    tested = []  # (a, b, rows, sizes) of each pair, p still raw
    for a, b in pairs:
        rows, sizes = [], []
        for env in envs:
            if (env, a) not in cells or (env, b) not in cells:
                continue
            ca, cb = cells[(env, a)], cells[(env, b)]
            sizes.append(min(ca.n, cb.n))
            t, p = stats.welch(ca.values, cb.values)
            lo, hi = stats.bootstrap_diff_ci(ca.values, cb.values, n_boot)
            rows.append([out.text(rundirs.env_label(env)), fmt_num(ca.mean - cb.mean),
                         ci_text(out, lo, hi, [ca.values, cb.values]), fmt_num(t, 2), p, f"{ca.n} / {cb.n}"])
        tested.append((a, b, rows, sizes))
    # Holm's p controls the chance of any false "differs" among a family of tests: the table's tasks,
    # or, where --compare names several pairs, every test of every pair's table at this step
    raw = [np.array([r[4] for r in rows], float) for _, _, rows, _ in tested]
    if compare is not None and len(pairs) > 1:
        flat = np.concatenate(raw)
        adjusted = np.split(stats.holm(flat), np.cumsum([len(ps) for ps in raw])[:-1])
        family = f"the {int(np.isfinite(flat).sum())} tests of the {len(pairs)} --compare pairs' tables at this step"
        families = [family] * len(raw)
    else:
        adjusted = [stats.holm(ps) for ps in raw]
        counts = [int(np.isfinite(ps).sum()) for ps in raw]
        families = [f"the table's {n} test{'' if n == 1 else 's'}" for n in counts]
    for (a, b, rows, sizes), adj, family in zip(tested, adjusted, families):
        for row, p_adj in zip(rows, adj):
            row[4:5] = [fmt_p(row[4]), fmt_p(p_adj)]
        la, lb = rundirs.exp_label(a), rundirs.exp_label(b)
        if not rows:
            parts.append(out.note(f"(no task has runs of both {la} and {lb} to compare)"))
        else:
            parts.append(out.table(
                f"{la} vs {lb}: {what}, difference of means, 95% bootstrap interval "
                f"({n_boot} resamples of the seeds), Welch's t-test; Holm: p adjusted for {family}",
                ["Task", f"{la} − {lb}", "95% CI", "t", "p", "p (Holm)", "n"], rows,
                one_run_notes(rows) + few_runs_notes(sizes)))
            both = [env for env in envs if (env, a) in cells and (env, b) in cells]
            groups = [cells[(env, e)].values for env in both for e in (a, b)]
            point, lo, hi = stats.prob_improvement([cells[(env, a)].values for env in both],
                                                   [cells[(env, b)].values for env in both], n_boot)
            # every resample equal to the point (each run of one side beats, or ties, each of the other's
            # on every task): an interval of width 0 says nothing, so none is printed
            fixed = lo == hi == point and min(len(g) for g in groups) >= 2
            improvement.append([out.text(f"P({la} > {lb})"), fmt_num(point, 3),
                                "– (no resample differs)" if fixed else ci_text(out, lo, hi, groups, 3), str(len(both))])
    if improvement:
        parts.append(out.table(
            f"Probability of improvement, {what}: the mean over tasks of the chance that a run of the first beats "
            f"a run of the second (all pairs of seeds, ties half; rliable's definition); 95% stratified bootstrap "
            f"interval ({n_boot} resamples)", ["", "P", "95% CI", "tasks"], improvement,
            one_run_notes(improvement)))
    # IQM across tasks of normalised returns: over one task, or of another metric, it would be no
    # aggregate (and "return / 1000" no normalisation), so it is left out
    if metric != "test_return" or len(envs) < 2:
        return "\n\n".join(parts)
    rows, rule = [], []
    lohi = {}
    for env in envs:
        if rundirs.is_dmc(env):
            lohi[env] = (0.0, 1000.0)
        else:
            allv = np.concatenate([cells[(env, e)].values for e in exps if (env, e) in cells])
            lohi[env] = (float(allv.min()), float(allv.max()))
    task_sets = {}
    for e in exps:
        task_sets[e] = tuple(env for env in envs if (env, e) in cells)
        per_task = [stats.normalise(cells[(env, e)].values, *lohi[env]) for env in task_sets[e]]
        point, lo, hi = stats.iqm_ci(per_task, n_boot)
        rows.append([out.text(rundirs.exp_label(e)), fmt_num(point, 3), ci_text(out, lo, hi, per_task, 3),
                     str(len(per_task)), str(sum(len(s) for s in per_task))])
    if any(rundirs.is_dmc(env) for env in envs):
        rule.append("DMC tasks: return / 1000")
    if any(not rundirs.is_dmc(env) for env in envs):
        rule.append("other tasks: min–max over all runs of the task in this table")
    # an IQM is over the tasks its algorithm has runs on: say so where the rows' tasks differ
    notes = one_run_notes(rows)
    if len(set(task_sets.values())) > 1:
        each = "; ".join(f"{rundirs.exp_label(e)}: {', '.join(map(rundirs.env_label, ts))}" for e, ts in task_sets.items())
        notes.append(f"The rows cover different tasks, so compare only rows with the same tasks: {each}.")
    parts.append(out.table(
        f"Interquartile mean of normalised {what} across tasks and seeds "
        f"({'; '.join(rule)}); 95% stratified bootstrap interval ({n_boot} resamples)",
        ["Algorithm", "IQM", "95% CI", "tasks", "runs"], rows, notes))
    return "\n\n".join(parts)


def paper_only(out):
    """The paper's tables alone (when there are no runs yet)."""
    parts = []
    for name, table in (("Table 1 (DMC)", paper_results.TABLE1), ("Appendix A, Table 2 (PyBullet)", paper_results.APPENDIX_A)):
        exps = sorted({e for v in table.values() for e in v}, key=rundirs.exp_key)
        rows = [[out.text(rundirs.env_label(env))] +
                [out.bold(fmt_num(v[e], 2)) if e in paper_results.BOLD[env] else fmt_num(v[e], 2) for e in exps]
                for env, v in table.items()]
        parts.append(out.table(f"The paper's {name}: average test return after 2M steps, 5 seeds",
                               ["Task"] + [rundirs.exp_label(e) for e in exps], rows))
    return "\n\n".join(parts)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("logdirs", nargs="+", metavar="LOGDIR", help="folders holding run directories (searched recursively)")
    p.add_argument("--format", choices=["markdown", "latex"], default="markdown")
    p.add_argument("--paper", action="store_true", help="add the paper's numbers (Table 1, Appendix A)")
    p.add_argument("--stats", action="store_true", help="add Welch tests, bootstrap intervals and, for test_return "
                   "over 2 tasks or more, the IQM")
    p.add_argument("--envs", nargs="+", help="tasks (glob patterns; default: all found)")
    p.add_argument("--algos", nargs="+", help="exp names (glob patterns; default: all found)")
    p.add_argument("--metric", default="test_return", help="progress.csv column (q_error: lower is better)")
    p.add_argument("--compare", nargs=2, action="append", metavar=("A", "B"), help="exp names to test against each "
                   "other (default: sarc* vs sac*); give it again for more pairs, and Holm is then over all their tests")
    p.add_argument("--bootstrap", type=int, default=stats.N_BOOT, help="bootstrap resamples")
    p.add_argument("--step", type=int, nargs="+", metavar="S", help="report the values at these steps "
                   "(one table each) instead of each run's last epoch")
    p.add_argument("--reference", metavar="FILE", help="compare with the runs of a reference file, e.g. "
                   "results/reference/authors_curves.csv (the authors' released runs), at the same steps")
    p.add_argument("--beside", action="store_true", help="with --reference and --step: the authors' cell beside each "
                   "of ours in the main table, instead of the tested comparison table")
    p.add_argument("--against", nargs="+", metavar="ALGO", help="with --reference: test every exp name against "
                   "the reference runs of these algorithms (default: each against the one of its own name)")
    p.add_argument("--digits", type=int, default=1, help="decimals of the means and stds (e.g. 4 for alpha)")
    p.add_argument("--out", help="write to this file instead of stdout")
    args = p.parse_args(argv)
    if not 0 <= args.digits <= 12:
        p.error(f"--digits must be between 0 and 12, got {args.digits}")
    global DIGITS
    DIGITS = args.digits
    out = Markdown() if args.format == "markdown" else Latex()
    try:
        runs = rundirs.load_runs(args.logdirs, args.envs, args.algos)
        if not runs and not args.paper:
            p.exit(1, f"table.py: no runs with a progress.csv under {' '.join(args.logdirs)}\n")
        if runs:
            groups = rundirs.group_runs(runs)
            envs, exps = rundirs.envs_of(groups), rundirs.exps_of(groups)
            ref = (rundirs.group_runs(rundirs.load_reference(args.reference, rundirs.reference_tasks(runs),
                                                             args.against or args.algos))
                   if args.reference else None)
            parts = []
            for step in args.step or [None]:
                cells = summarise(groups, args.metric, step)
                if not cells:
                    parts.append(out.note(f"(no run has step {step:,})"))
                    continue
                parts.append(results_table(cells, rundirs.envs_of(cells), rundirs.exps_of(cells), out, args.metric,
                                           args.paper, final=step is None,
                                           beside=summarise(ref, args.metric, step) if args.beside and step else None))
                if ref is not None and not args.beside:
                    # without --step: the reference at the step our runs ended at, when they all end there
                    ends = {float(s) for c in cells.values() for s in c.steps}
                    at = step if step is not None else (int(ends.pop()) if len(ends) == 1 else None)
                    parts.append(reference_table(cells, summarise(ref, args.metric, at), envs, exps, out, args.metric, at,
                                                 args.against)
                                 if at is not None else out.note("(--reference: our runs end at different steps; "
                                                                 "give --step)"))
                if args.stats:
                    parts.append(stats_tables(cells, rundirs.envs_of(cells), rundirs.exps_of(cells), out, args.metric,
                                              args.compare, args.bootstrap, step))
            text = "\n\n".join(parts)
            # the few-runs note once per output, under the first table it concerns, not under each
            if text.count(FEW_RUNS) > 1:
                head, tail = text.split(FEW_RUNS, 1)
                text = head + FEW_RUNS + " (here and in the tables below that have such rows)" + \
                    tail.replace("\n\n" + FEW_RUNS, "")
        else:
            text = paper_only(out)
    except (KeyError, FileNotFoundError) as e:
        p.exit(1, f"table.py: {e.args[0]}\n")
    emit(text, args.out)


def emit(text, path=None):
    """Write text to path (its folder made; the path printed), or to stdout without one."""
    if path:
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        with open(path, "w") as f:
            f.write(text + "\n")
        print(path)
    else:
        sys.stdout.write(text + "\n")


if __name__ == "__main__":
    main()
