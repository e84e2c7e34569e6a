"""Tests of scripts/analysis/results_tests.py (the tests docs/results.md quotes outside table.py's
tables) and of stats.diff_of_diffs: the power against a simulation, the difference of
differences against its formula, and each subcommand's table against numbers computed here."""
import numpy as np
import pytest
from scipy import stats as sps

from helpers import welch_by_hand, write_run

import results_tests  # noqa: E402  (scripts/analysis/ is on the path: conftest.py)
import stats  # noqa: E402


@pytest.mark.parametrize("d", [1.0, 2.0])
def test_power_agrees_with_a_simulated_t_test(d):
    """The noncentral-t power of 5 against 5 seeds equals the rejection rate of Student's t-test
    on 40,000 simulated pairs of normal samples d standard deviations apart (±0.01)."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(d, 1, (40000, 5)), rng.normal(0, 1, (40000, 5))
    sp = np.sqrt((a.var(axis=1, ddof=1) + b.var(axis=1, ddof=1)) / 2)
    t = (a.mean(axis=1) - b.mean(axis=1)) / (sp * np.sqrt(2 / 5))
    rate = np.mean(np.abs(t) > sps.t.ppf(0.975, 8))
    assert results_tests.power(5, d) == pytest.approx(rate, abs=0.01)


def test_diff_of_diffs_with_equal_spreads_has_16_degrees_of_freedom():
    """Four groups of 5 with one sample variance s²: se = sqrt(4 s² / 5), and Welch-Satterthwaite's
    df = (4v)² / (4 v² / 4) = 16, whatever s."""
    base = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])  # sample variance 2.5
    a, b, c, d = base + 10, base + 4, base + 3, base + 1  # (10 − 4) − (3 − 1) = 4
    diff, lo, hi, t, df, p = stats.diff_of_diffs(a, b, c, d)
    se = np.sqrt(4 * 2.5 / 5)
    assert diff == pytest.approx(4.0) and df == pytest.approx(16.0) and t == pytest.approx(4.0 / se)
    assert p == pytest.approx(2 * sps.t.sf(4.0 / se, 16))
    assert (lo, hi) == pytest.approx((4 - sps.t.ppf(0.975, 16) * se, 4 + sps.t.ppf(0.975, 16) * se))
    assert np.isnan(stats.diff_of_diffs(a, b, c, d[:1])[3])  # a group of one: no test


def cells(text, first):
    """The cells of the table row whose first cell is `first`."""
    for line in text.splitlines():
        row = [c.strip() for c in line.strip("|").split("|")]
        if row[0] == first:
            return row
    raise AssertionError(f"no row {first!r} in\n{text}")


def test_ablations_and_physics_tables_hold_the_welch_numbers(tmp_path, capsys):
    mech, old = tmp_path / "mechanism", tmp_path / "table1_100k"
    sac, kink = [300.0, 310.0, 280.0], [250.0, 270.0, 260.0, 240.0]
    legacy_sac = [400.0, 420.0, 390.0]
    for seed, v in enumerate(sac):
        write_run(mech, "walker-stand", "sac", seed, [v], steps=[100000])
        write_run(old, "walker-stand-legacyinertia", "sac", seed, [legacy_sac[seed]], steps=[100000])
    for seed, v in enumerate(kink):
        write_run(mech, "walker-stand", "sarc_kink0", seed, [v], steps=[100000])
    results_tests.main(["ablations", str(mech), "--variants", "sarc_kink0", "--tasks", "walker-stand"])
    row = cells(capsys.readouterr().out, "walker-stand")
    assert row[4] == f"{np.mean(kink) - np.mean(sac):.1f}" and row[6] == f"{welch_by_hand(kink, sac)[1]:.3f}"
    results_tests.main(["physics", str(old), str(mech), "--tasks", "walker-stand", "--exps", "sac"])
    row = cells(capsys.readouterr().out, "walker-stand")
    lo, hi = stats.welch_ci(legacy_sac, sac)
    assert row[4] == f"{np.mean(legacy_sac) - np.mean(sac):.1f}" and row[5] == f"[{lo:.1f}, {hi:.1f}]"
    assert row[6] == f"{welch_by_hand(legacy_sac, sac)[1]:.3f}"


def test_seeds_and_dod_tables(tmp_path, capsys):
    a, b = tmp_path / "autotune6", tmp_path / "autotune"
    x = {(a, "sarc_autotune"): [100.0, 120.0, 90.0], (a, "sac_autotune"): [300.0, 280.0, 310.0],
         (b, "sarc_autotune"): [200.0, 230.0, 210.0], (b, "sac_autotune"): [220.0, 260.0, 200.0]}
    for (folder, exp), vals in x.items():
        task = "cheetah-run-legacyinertia" if folder == a else "cheetah-run"
        for seed, v in enumerate(vals):
            write_run(folder, task, exp, seed, [v, v + 1], steps=[100000, 200000])
    results_tests.main(["dod", str(a), str(b), "--task", "cheetah-run"])
    row = cells(capsys.readouterr().out, "cheetah-run")
    m = {k: np.mean(v) for k, v in x.items()}
    dod = (m[a, "sarc_autotune"] - m[a, "sac_autotune"]) - (m[b, "sarc_autotune"] - m[b, "sac_autotune"])
    assert row[3] == f"{dod:.1f}"
    results_tests.main(["seeds", str(a), str(b), "--exp", "sac_autotune"])
    row = cells(capsys.readouterr().out, "200k")
    assert row[1] == "301.0, 281.0, 311.0" and row[2] == "221.0, 261.0, 201.0"
    assert row[5] == f"{welch_by_hand([301, 281, 311], [221, 261, 201])[1]:.3f}"
