"""Statistics for comparing algorithms over seeds, with numpy and scipy only (no rliable):
Welch's and the paired t-test, the Brown-Forsythe test of equal spread, a bootstrap interval of
a difference of means, Holm's adjustment of many p-values, and across tasks the interquartile mean (IQM) of normalised scores and the
probability of improvement, each with a stratified bootstrap interval (the estimators and the
bootstrap of Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice", which
rliable implements).

Why not rliable itself: `pip install rliable` (1.2.0) brings pandas 3.1.2 and arch 7.2.0, and
arch then fails to import (TypeError in pandas' deprecate_kwarg). With pandas 2.3.3 it imports,
and on 6 tasks x 5 seeds of random scores its probability_of_improvement and aggregate_iqm equal
prob_improvement and iqm here to the last digit (checked once, 2026-12-16, outside the project)."""
import numpy as np
from scipy import stats as _stats

N_BOOT = 10_000


def welch(a, b):
    """Welch's t-test of mean(a) != mean(b) (unequal variances): (t, two-sided p); NaNs when a
    group has fewer than 2 values or both have zero variance."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2 or (a.std() == 0 and b.std() == 0):
        return float("nan"), float("nan")
    res = _stats.ttest_ind(a, b, equal_var=False)
    return float(res.statistic), float(res.pvalue)


def welch_ci(a, b, conf=0.95):
    """The interval of mean(a) - mean(b) that goes with Welch's test: difference -+ t * se, with
    se^2 = var(a)/n_a + var(b)/n_b (sample variances) and t the Student quantile at the
    Welch-Satterthwaite degrees of freedom. (nan, nan) where welch() makes no test."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2 or (a.std() == 0 and b.std() == 0):
        return float("nan"), float("nan")
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    half = _stats.t.ppf(0.5 + conf / 2, df) * np.sqrt(va + vb)
    d = a.mean() - b.mean()
    return float(d - half), float(d + half)


def diff_of_diffs(a, b, c, d, conf=0.95):
    """(mean(a) - mean(b)) - (mean(c) - mean(d)), four independent groups: (difference, lo, hi,
    t, df, two-sided p), the standard error from the four sample variances and the Student
    quantile at Welch-Satterthwaite's degrees of freedom (welch_ci's interval, for four groups).
    NaNs where a group has fewer than 2 values or all four have zero variance."""
    groups = [np.asarray(g, float) for g in (a, b, c, d)]
    diff = (groups[0].mean() - groups[1].mean()) - (groups[2].mean() - groups[3].mean())
    if min(len(g) for g in groups) < 2 or all(g.std() == 0 for g in groups):
        return float(diff), *[float("nan")] * 5
    parts = [g.var(ddof=1) / len(g) for g in groups]
    se = np.sqrt(sum(parts))
    df = sum(parts) ** 2 / sum(v ** 2 / (len(g) - 1) for v, g in zip(parts, groups))
    half = _stats.t.ppf(0.5 + conf / 2, df) * se
    t = diff / se
    return float(diff), float(diff - half), float(diff + half), float(t), float(df), float(2 * _stats.t.sf(abs(t), df))


def spread(a, b):
    """The Brown-Forsythe test of equal spread (Levene's test on the absolute deviations from each
    group's median): (W, p); NaNs when a group has fewer than 2 values or both have zero variance."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2 or (a.std() == 0 and b.std() == 0):
        return float("nan"), float("nan")
    res = _stats.levene(a, b, center="median")
    return float(res.statistic), float(res.pvalue)


def paired(a, b):
    """Paired t-test of mean(a - b) != 0 (a[i], b[i]: the same seed two ways): (mean difference,
    two-sided p); p is NaN with fewer than 2 pairs or differences all equal."""
    d = np.asarray(a, float) - np.asarray(b, float)
    if len(d) < 2 or np.all(d == d[0]):
        return float(d.mean()) if len(d) else float("nan"), float("nan")
    return float(d.mean()), float(_stats.ttest_1samp(d, 0.0).pvalue)


def bootstrap_diff_ci(a, b, n_boot=N_BOOT, conf=0.95, seed=0):
    """Percentile bootstrap interval of mean(a) - mean(b), resampling each group's seeds."""
    rng = np.random.default_rng(seed)
    a, b = np.asarray(a, float), np.asarray(b, float)
    ma = a[rng.integers(0, len(a), (n_boot, len(a)))].mean(axis=1)
    mb = b[rng.integers(0, len(b), (n_boot, len(b)))].mean(axis=1)
    lo, hi = np.percentile(ma - mb, [50 * (1 - conf), 50 * (1 + conf)])
    return float(lo), float(hi)


def iqm(x):
    """Interquartile mean: the mean of the middle 50% (25% cut from each end, as rliable)."""
    return float(_stats.trim_mean(np.ravel(np.asarray(x, float)), 0.25))


def iqm_ci(scores_per_task, n_boot=N_BOOT, conf=0.95, seed=0):
    """IQM over all (task, seed) scores and its stratified bootstrap interval: each bootstrap
    sample resamples the seeds within every task. scores_per_task: list of 1-D arrays."""
    rng = np.random.default_rng(seed)
    point = iqm(np.concatenate(scores_per_task))
    samples = np.concatenate([s[rng.integers(0, len(s), (n_boot, len(s)))]
                              for s in map(np.asarray, scores_per_task)], axis=1)
    boot = _stats.trim_mean(samples, 0.25, axis=1)
    lo, hi = np.percentile(boot, [50 * (1 - conf), 50 * (1 + conf)])
    return point, float(lo), float(hi)


def normalise(values, lo, hi):
    """Scale values so that lo -> 0 and hi -> 1 (all 0 when hi == lo)."""
    values = np.asarray(values, float)
    return np.zeros_like(values) if hi == lo else (values - lo) / (hi - lo)


def holm(pvalues):
    """Holm's step-down adjustment of many p-values for the family-wise error rate: the i-th
    smallest of m becomes max over j <= i of min(1, (m - j + 1) * p_(j)). NaNs (no test made)
    stay NaN and do not count in m."""
    p = np.asarray(pvalues, float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    order = ok[np.argsort(p[ok], kind="stable")]
    m = len(order)
    out[order] = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    return out


def prob_improvement(x_per_task, y_per_task, n_boot=N_BOOT, conf=0.95, seed=0):
    """P(X > Y) as rliable defines it (Agarwal et al. 2021): the mean over tasks of the chance that
    a run of X beats a run of Y on that task (Mann-Whitney: every pair of seeds, ties count half),
    with a stratified bootstrap interval (the runs of X and of Y resampled within each task).
    x_per_task, y_per_task: lists of 1-D score arrays, one per task, in the same task order."""
    def per_task(x, y):  # x: (..., n), y: (..., k) -> (...)
        d = x[..., :, None] - y[..., None, :]
        return ((d > 0) + 0.5 * (d == 0)).mean(axis=(-2, -1))
    xs, ys = [np.asarray(x, float) for x in x_per_task], [np.asarray(y, float) for y in y_per_task]
    point = float(np.mean([per_task(x, y) for x, y in zip(xs, ys)]))
    rng = np.random.default_rng(seed)
    boot = np.mean([per_task(x[rng.integers(0, len(x), (n_boot, len(x)))], y[rng.integers(0, len(y), (n_boot, len(y)))])
                    for x, y in zip(xs, ys)], axis=0)
    lo, hi = np.percentile(boot, [50 * (1 - conf), 50 * (1 + conf)])
    return point, float(lo), float(hi)
