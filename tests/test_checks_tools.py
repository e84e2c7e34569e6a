"""Checks of the tooling behind the results pages, against numbers computed without it (issue 35):
the bootstrap intervals (scipy.stats.bootstrap, a plain stratified bootstrap, exact cases), the
board's intervals at the level it states, table.py's pairing of variants and --compare, and
plot.py's curves, bands and log axis."""
import contextlib
import io
import sys
from pathlib import Path

import matplotlib.figure
import matplotlib.pyplot
import numpy as np
import pytest
from scipy import stats as scipy_stats

from helpers import holm_by_hand, welch_by_hand, write_run
from test_reproduction import write_reference

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import board  # noqa: E402
import plot  # noqa: E402
import stats  # noqa: E402
import table  # noqa: E402


def stratified_reference(statistic, groups, n_boot, conf, seed):
    """A plain stratified percentile bootstrap: each resample draws every group's runs again, with
    replacement, from that group alone. statistic: [(n_boot, n_group) arrays] -> (n_boot,)."""
    rng = np.random.default_rng(seed)
    boot = statistic([rng.choice(g, size=(n_boot, len(g))) for g in groups])
    return np.percentile(boot, [50 * (1 - conf), 50 * (1 + conf)])


def assert_interval_close(got, want, tol):
    """Two intervals agree to tol times the width of want (Monte-Carlo error of two bootstraps)."""
    width = want[1] - want[0]
    assert width > 0
    np.testing.assert_allclose(got, want, atol=tol * width, rtol=0)


# --- 3. bootstrap intervals ------------------------------------------------------------------------
@pytest.mark.parametrize("conf", [0.5, 0.95])
def test_difference_interval_is_scipys_percentile_bootstrap(conf):
    """bootstrap_diff_ci against scipy.stats.bootstrap (percentile, each group resampled on its
    own), 20,000 resamples each, another seed: the same interval to 3% of its width (the
    Monte-Carlo error of each end is ~0.5%); the 50% interval is about a third as wide."""
    rng = np.random.default_rng(1)
    a, b = rng.normal(10, 3, 6), rng.normal(7, 3, 4)
    got = stats.bootstrap_diff_ci(a, b, n_boot=20_000, conf=conf)
    res = scipy_stats.bootstrap((a, b), lambda x, y, axis: x.mean(axis) - y.mean(axis), vectorized=True,
                                method="percentile", confidence_level=conf, n_resamples=20_000,
                                rng=np.random.default_rng(2))
    assert_interval_close(got, (res.confidence_interval.low, res.confidence_interval.high), 0.03)


def test_stratified_intervals_are_exact_where_each_task_is_constant():
    """Resampling the seeds within each task cannot change a task whose seeds all scored alike, so
    the interval is the point (resampling the pooled scores would move it). IQM of 0.2 x 5,
    0.5 x 3, 0.8 x 4 (12 scores, 3 cut at each end): (0.2 + 0.2 + 0.5 + 0.5 + 0.5 + 0.8) / 6 =
    0.45. P(X > Y): task 1, X = 3, 3 against Y = 1, 1, 1: 1; task 2, X = 5 x 3 against Y = 5, 5,
    all ties: 1/2; the mean 0.75."""
    point, lo, hi = stats.iqm_ci([np.full(5, 0.2), np.full(3, 0.5), np.full(4, 0.8)], n_boot=2000)
    assert (point, lo, hi) == pytest.approx((0.45, 0.45, 0.45), abs=1e-12)
    point, lo, hi = stats.prob_improvement([np.full(2, 3.0), np.full(3, 5.0)], [np.full(3, 1.0), np.full(2, 5.0)],
                                           n_boot=2000)
    assert (point, lo, hi) == pytest.approx((0.75, 0.75, 0.75), abs=1e-12)  # (1 + 1/2) / 2


@pytest.mark.parametrize("conf", [0.5, 0.95])
def test_iqm_and_probability_of_improvement_intervals_against_a_plain_stratified_bootstrap(conf):
    """The IQM of the 15 scores of 3 tasks (sorted, 3 cut at each end) and P(X > Y) over the 3
    tasks, each resample drawing every task's seeds from that task: the same intervals to 5% of
    their width with 10,000 resamples each."""
    rng = np.random.default_rng(3)
    xs = [rng.normal(m, 0.1, 5) for m in (0.3, 0.5, 0.7)]
    ys = [rng.normal(m, 0.1, 4) for m in (0.25, 0.5, 0.6)]

    def iqm(groups):
        scores = np.sort(np.concatenate(groups, axis=1), axis=1)
        return scores[:, 3:-3].mean(axis=1)
    _, lo, hi = stats.iqm_ci(xs, n_boot=10_000, conf=conf)
    assert_interval_close((lo, hi), stratified_reference(iqm, xs, 10_000, conf, seed=4), 0.05)

    def poi(groups):  # the three X tasks, then the three Y tasks: per task the share of pairs won, ties half
        won = [(x[:, :, None] > y[:, None, :]) + 0.5 * (x[:, :, None] == y[:, None, :])
               for x, y in zip(groups[:3], groups[3:])]
        return np.mean([w.mean(axis=(1, 2)) for w in won], axis=0)
    _, lo, hi = stats.prob_improvement(xs, ys, n_boot=10_000, conf=conf)
    assert_interval_close((lo, hi), stratified_reference(poi, xs + ys, 10_000, conf, seed=5), 0.05)


def test_board_computes_its_across_task_intervals_at_the_level_it_states(tmp_path, monkeypatch):
    """Two algorithms at two steps: 4 intervals, Bonferroni 1 - 0.05 / 4 = 98.75% each. Every
    interval the board asks for is at that level, and the table prints those intervals under it."""
    calls = []
    real = stats.prob_improvement

    def spy(*args, **kwargs):
        result = real(*args, **kwargs)
        calls.append((kwargs.get("conf"), result))
        return result
    monkeypatch.setattr(stats, "prob_improvement", spy)
    ref = write_reference(tmp_path / "ref.csv", {("walker-stand", "td3"): [[10, 100], [12, 110], [14, 120]],
                                                 ("walker-stand", "sac"): [[5, 50], [9, 60], [7, 70]]})
    for exp, seeds in {"td3": [[11, 300], [13, 105], [9, 320]], "sac": [[4, 52], [8, 58], [10, 71]]}.items():
        for seed, returns in enumerate(seeds):
            write_run(tmp_path / "main", "walker-stand", exp, seed, returns)
    out = tmp_path / "board.md"
    with contextlib.redirect_stdout(io.StringIO()):
        board.main([str(tmp_path / "main"), "--reference", str(ref), "--step", "4000", "8000", "--out", str(out)])
    text = out.read_text()
    assert [conf for conf, _ in calls] == [1 - 0.05 / 4] * 4
    assert "4k 98.8% CI" in text and "98.8% each, Bonferroni for the 4 intervals" in text
    printed = [line for line in text.split("across tasks")[1].splitlines() if line.startswith(("| TD3", "| SAC"))]
    cells = [c.strip() for line in printed for c in line.strip("|").split("|")]
    intervals = [c.strip("*") for c in cells if c.startswith(("[", "**["))]
    assert intervals == [f"[{lo:.3f}, {hi:.3f}]" for _, (_, lo, hi) in calls]


# --- 4. table.py's pairing of variants, and --compare ------------------------------------------------
# walker-stand: every variant; cheetah-run: the autotune pair only.
PAIRING = {("walker-stand", "sarc_autotune"): [900.0, 910.0, 920.0], ("walker-stand", "sac_autotune"): [800.0, 830.0],
           ("walker-stand", "sarc"): [500.0, 510.0, 520.0], ("walker-stand", "sac"): [505.0, 515.0],
           ("cheetah-run", "sarc_autotune"): [300.0, 310.0], ("cheetah-run", "sac_autotune"): [200.0, 305.0, 320.0]}


@pytest.fixture
def pairing(tmp_path):
    for (env, exp), finals in PAIRING.items():
        for seed, v in enumerate(finals):
            write_run(tmp_path, env, exp, seed, [1.0, v])
    return tmp_path


def table_text(*args):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        table.main([str(a) for a in args])
    return out.getvalue()


def difference_rows(text, a, b):
    """{task: cells} of the table 'A vs B'."""
    part = text.split(f"**{a} vs {b}:")[1].split("\n**")[0]
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in part.splitlines()
            if line.startswith("| ") and not line.startswith("| Task")]
    return {r[0]: r[1:] for r in rows}


def expected_rows(a, b, tasks):
    """The rows by hand: difference of means, Welch's t and p, Holm over the table's tests, n."""
    tests = {task: welch_by_hand(PAIRING[(task, a)], PAIRING[(task, b)]) for task in tasks}
    ps = sorted(p for _, p in tests.values())
    holm = {ps[0]: min(1.0, len(ps) * ps[0])}
    if len(ps) == 2:
        holm[ps[1]] = max(holm[ps[0]], ps[1])
    rows = {}
    for task, (t, p) in tests.items():
        x, y = PAIRING[(task, a)], PAIRING[(task, b)]
        label = task.replace("-", " ").title().replace(" ", "-")
        rows[label] = [f"{np.mean(x) - np.mean(y):.1f}", f"{t:.2f}", fmt(p), fmt(holm[p]), f"{len(x)} / {len(y)}"]
    return rows


def fmt(p):
    """A p as the tables print it: 3 decimals, below 0.001 in scientific notation."""
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def without_interval(rows):
    return {task: cells[:1] + cells[2:] for task, cells in rows.items()}


def test_table_pairs_each_sarc_variant_with_the_sac_variant_of_its_name(pairing):
    """Default: SARC vs SAC (walker-stand: 510 - 510 = 0) and SARC autotune vs SAC autotune
    (walker-stand 910 - 815 = 95, cheetah-run 305 - 275 = 30), nothing across the two; the
    probability of improvement of the autotune pair: walker-stand 1 (every pair), cheetah-run
    300 and 310 against 200, 305, 320: 3 of 6 pairs won, so (1 + 1/2) / 2 = 0.75."""
    text = table_text(pairing, "--stats", "--bootstrap", "200")
    captions = [line.split(":")[0].strip("*") for line in text.splitlines() if " vs " in line and line.startswith("**")]
    assert captions == ["SARC vs SAC", "SARC autotune vs SAC autotune"]
    assert without_interval(difference_rows(text, "SARC", "SAC")) == expected_rows("sarc", "sac", ["walker-stand"])
    got = without_interval(difference_rows(text, "SARC autotune", "SAC autotune"))
    assert got == expected_rows("sarc_autotune", "sac_autotune", ["walker-stand", "cheetah-run"])
    assert got["Walker-Stand"][0] == "95.0" and got["Cheetah-Run"][0] == "30.0"
    poi = {r.split("|")[1].strip(): r.split("|")[2].strip()
           for r in text.split("Probability of improvement")[1].splitlines() if r.startswith("| P(")}
    assert poi == {"P(SARC > SAC)": "0.500", "P(SARC autotune > SAC autotune)": "0.750"}


def test_table_compare_tests_the_two_exp_names_given(pairing):
    """--compare sarc_autotune sac: that pair alone, on the task both have (walker-stand: 910 - 510)."""
    text = table_text(pairing, "--stats", "--bootstrap", "200", "--compare", "sarc_autotune", "sac")
    captions = [line.split(":")[0].strip("*") for line in text.splitlines() if " vs " in line and line.startswith("**")]
    assert captions == ["SARC autotune vs SAC"]
    got = without_interval(difference_rows(text, "SARC autotune", "SAC"))
    assert got == expected_rows("sarc_autotune", "sac", ["walker-stand"]) and got["Walker-Stand"][0] == "400.0"
    assert "| P(SARC autotune > SAC) | 1.000 |" in text


def test_table_compare_given_twice_adjusts_over_both_pairs_tests(pairing):
    """--compare sarc sac --compare sarc_autotune sac_autotune: one table a pair, in that order, and
    Holm over the three tests of both (walker-stand; walker-stand and cheetah-run), by hand."""
    text = table_text(pairing, "--stats", "--bootstrap", "200", "--compare", "sarc", "sac",
                      "--compare", "sarc_autotune", "sac_autotune")
    captions = [line.split(":")[0].strip("*") for line in text.splitlines() if " vs " in line and line.startswith("**")]
    assert captions == ["SARC vs SAC", "SARC autotune vs SAC autotune"]
    assert text.count("Holm: p adjusted for the 3 tests of the 2 --compare pairs' tables at this step") == 2
    tests = {("SARC", "SAC", "walker-stand"): welch_by_hand(PAIRING[("walker-stand", "sarc")], PAIRING[("walker-stand", "sac")])}
    for task in ("walker-stand", "cheetah-run"):
        tests[("SARC autotune", "SAC autotune", task)] = welch_by_hand(PAIRING[(task, "sarc_autotune")],
                                                                       PAIRING[(task, "sac_autotune")])
    holm = dict(zip(tests, holm_by_hand([p for _, p in tests.values()])))
    for (a, b, task), (_, p) in tests.items():
        row = difference_rows(text, a, b)[task.replace("-", " ").title().replace(" ", "-")]
        assert row[3:5] == [fmt(p), fmt(holm[(a, b, task)])]
    # one pair alone keeps Holm over its own table's tests
    alone = table_text(pairing, "--stats", "--bootstrap", "200", "--compare", "sarc", "sac")
    assert "Holm: p adjusted for the table's 1 test" in alone


# --- 8. plot.py: the curves, the bands, the log axis ---------------------------------------------------
CURVES = {"sarc": [[10, 20, 30], [20, 40, 30], [30, 30, 60]], "sac": [[5, 5, 5], [15, 25, 35]]}


@pytest.mark.parametrize("logy", [False, True])
def test_plot_draws_the_mean_and_a_band_of_one_sample_std(tmp_path, monkeypatch, logy):
    """SARC's seeds at steps 4k, 8k, 12k: mean 20, 30, 40, sample std 10, 10, sqrt(300); SAC's:
    mean 10, 15, 20, std 5 sqrt(2) (1, 2, 3). Each curve is the mean; its band runs from mean - std
    to mean + std at each step; the y axis is logarithmic with --logy only."""
    for exp, seeds in CURVES.items():
        for seed, returns in enumerate(seeds):
            write_run(tmp_path / "runs", "walker-stand", exp, seed, returns)
    figures = []
    monkeypatch.setattr(plot.plt, "close", figures.append)  # keep the figure to read it back
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda self, *a, **k: None)  # no files: the axes are read
    with contextlib.redirect_stdout(io.StringIO()):
        plot.main([str(tmp_path / "runs"), "--out", str(tmp_path / "f.png"), *(["--logy"] if logy else [])])
    (fig,) = figures
    (ax,) = [a for a in fig.axes if a.get_visible()]
    want = {"SARC (n=3)": ([20, 30, 40], [10, 10, np.sqrt(300)]),
            "SAC (n=2)": ([10, 15, 20], [5 * np.sqrt(2), 10 * np.sqrt(2), 15 * np.sqrt(2)])}
    lines = {line.get_label(): line for line in ax.lines}
    assert set(lines) == set(want) and len(ax.collections) == 2
    for line, band in zip(ax.lines, ax.collections):  # drawn together, curve then band
        mean, std = map(np.array, want[line.get_label()])
        np.testing.assert_array_equal(line.get_xdata(), [4000, 8000, 12000])
        np.testing.assert_allclose(line.get_ydata(), mean, rtol=1e-12)
        vertices = band.get_paths()[0].vertices
        for x, m, s in zip([4000, 8000, 12000], mean, std):
            ys = vertices[vertices[:, 0] == x, 1]
            np.testing.assert_allclose([ys.min(), ys.max()], [m - s, m + s], rtol=1e-12)
    assert ax.get_yscale() == ("log" if logy else "linear")
    matplotlib.pyplot.close(fig)


# --- the statistics at their edges ------------------------------------------------------------------
def test_probability_of_improvement_with_very_unequal_groups_against_a_plain_bootstrap():
    """3 seeds of X against 8 of Y on each of two tasks, one task's X a runaway: each group is
    resampled at its own size. Resampling Y with X's 3 draws widens the interval by about a
    third; the tolerance is 5% of the width."""
    rng = np.random.default_rng(7)
    xs = [np.array([0.9, 0.1, 0.2]), rng.normal(0.5, 0.1, 3)]
    ys = [rng.normal(0.3, 0.2, 8), rng.normal(0.45, 0.1, 8)]

    def poi(groups):
        won = [(x[:, :, None] > y[:, None, :]) + 0.5 * (x[:, :, None] == y[:, None, :])
               for x, y in zip(groups[:2], groups[2:])]
        return np.mean([w.mean(axis=(1, 2)) for w in won], axis=0)
    point, lo, hi = stats.prob_improvement(xs, ys, n_boot=20_000)
    by_hand = np.mean([np.mean([(a > b) + 0.5 * (a == b) for a in x for b in y]) for x, y in zip(xs, ys)])
    assert point == pytest.approx(by_hand, abs=1e-12)
    assert_interval_close((lo, hi), stratified_reference(poi, xs + ys, 20_000, 0.95, seed=11), 0.05)


def test_iqm_cuts_a_quarter_from_each_end_where_other_trims_give_other_answers():
    """12 scores: a quarter is 3 from each end, leaving 0, 1, 2, 3, 4, 5 (mean 2.5); a trim of 0.2
    cuts 2 (mean 2.625), one of 0.125 cuts 1 (mean 7.1)."""
    x = [0, 0, 0, 0, 1, 2, 3, 4, 5, 6, 50, 100]
    assert stats.iqm(x) == pytest.approx(2.5)
    assert np.mean(sorted(x)[2:-2]) == pytest.approx(2.625) and np.mean(sorted(x)[1:-1]) == pytest.approx(7.1)
    point, lo, hi = stats.iqm_ci([np.array(x[:6], float), np.array(x[6:], float)], n_boot=500)
    assert point == pytest.approx(2.5) and lo <= point <= hi


def test_holm_on_ties_and_where_the_running_maximum_decides():
    """Ties: (0.01, 0.01, 0.04) -> 0.03, 0.03 (0.01 x 3, then 0.01 x 2 raised to 0.03), 0.04.
    Order: (0.04, 0.001, 0.03) -> 0.001 x 3 = 0.003; 0.03 x 2 = 0.06; 0.04 x 1 = 0.04, raised to
    0.06 by the running maximum, so the first test is 0.06, not 0.04."""
    np.testing.assert_allclose(stats.holm([0.01, 0.01, 0.04]), [0.03, 0.03, 0.04])
    np.testing.assert_allclose(stats.holm([0.04, 0.001, 0.03]), [0.06, 0.003, 0.06])


def test_plot_iqr_band_spans_the_quartiles(tmp_path, monkeypatch):
    """Five seeds ending at 1, 2, 3, 4 and 100: the band runs from the 25th to the 75th
    percentile, 2 to 4 (numpy's linear rule), and the std band from 22 - 43.6 to 22 + 43.6."""
    from helpers import write_run
    for s, v in enumerate([1.0, 2.0, 3.0, 4.0, 100.0]):
        write_run(tmp_path / "r", "walker-stand", "sac", s, [0.0, v])
    import matplotlib.axes
    bands = []
    real = matplotlib.axes.Axes.fill_between
    monkeypatch.setattr(matplotlib.axes.Axes, "fill_between",
                        lambda self, x, lo, hi, *a, **k: bands.append((list(lo), list(hi))) or real(self, x, lo, hi, *a, **k))
    std = np.std([1.0, 2.0, 3.0, 4.0, 100.0], ddof=1)
    for band, (lo, hi) in (("iqr", (2.0, 4.0)), ("std", (22.0 - std, 22.0 + std))):
        bands.clear()
        with contextlib.redirect_stdout(io.StringIO()):
            plot.main([str(tmp_path / "r"), "--band", band, "--out", str(tmp_path / f"{band}.png")])
        assert bands[0][0][-1] == pytest.approx(lo) and bands[0][1][-1] == pytest.approx(hi)


def test_every_figure_takes_its_colours_from_the_one_palette():
    """No script that draws writes a colour of its own: hex colours appear in scripts/plot.py alone,
    and each of its series colours is one of Okabe and Ito's eight (colour-blind safe), one per
    algorithm family, none shared."""
    import re
    scripts = [p for p in (ROOT / "scripts").rglob("*.py") if p.name != "plot.py"]
    found = {str(p.relative_to(ROOT)): re.findall(r"#[0-9a-fA-F]{6}\b", p.read_text()) for p in scripts}
    assert not {k: v for k, v in found.items() if v}, found
    okabe_ito = {"#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7", "#000000"}
    assert set(plot.PALETTE.values()) == okabe_ito
    series = list(plot.COLORS.values()) + plot.OTHER_COLORS
    assert set(series) <= okabe_ito and len(set(series)) == len(series)
    assert plot.COLORS["sarc"] == plot.PALETTE["vermillion"] and plot.COLORS["sac"] == plot.PALETTE["bluish green"]
