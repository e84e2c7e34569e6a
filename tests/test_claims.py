"""Tests of scripts/analysis/claims.py (docs/claims.md): the Q-error of an authors' released agent against
the same agent rebuilt here with plain matrix products, and the statistics of the Fig. 2-4 tables
against values computed by hand."""
import argparse
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from helpers import ROOT, holm_by_hand, write_run

sys.path.insert(0, os.path.join(ROOT, "scripts"))
import claims  # noqa: E402
import runs as rundirs  # noqa: E402

REF = Path(ROOT) / "results" / "reference"
AGENT = "walker-stand__sarc__s123.npz"
LAYOUT = "orientations:14 height:1 velocity:9"  # the authors' order (dmc2gym: the task's own)
STEPS = 30  # a short episode: the numbers are the same computation as a full one's first 30 steps


def plain_agent(file):
    """The released agent as numpy arrays: (deterministic action, sampled action and log pi, min Q)."""
    with np.load(REF / "authors_actors" / file) as z:
        a = {k: z[k].astype(np.float64) for k in z.files}
    with np.load(REF / "authors_critics" / file) as z:
        c = {k: z[k].astype(np.float64) for k in z.files}

    def hidden(o):
        return np.maximum(a["net.2.weight"] @ np.maximum(a["net.0.weight"] @ o + a["net.0.bias"], 0) + a["net.2.bias"], 0)

    def mean_action(o):
        return np.tanh(a["mu_layer.weight"] @ hidden(o) + a["mu_layer.bias"])

    def sampled(o, eps):
        h = hidden(o)
        mu = a["mu_layer.weight"] @ h + a["mu_layer.bias"]
        std = np.exp(np.clip(a["log_std_layer.weight"] @ h + a["log_std_layer.bias"], -20, 2))
        u = mu + std * eps
        # the naive change of volume, log(1 - tanh(u)^2): another formula than the script's
        return np.tanh(u), float(np.sum(sps.norm.logpdf(u, mu, std)) - np.sum(np.log(1 - np.tanh(u) ** 2)))

    def q(o, act):
        x = np.concatenate([o, act])
        return min((c[f"{k}.q.4.weight"] @ np.maximum(c[f"{k}.q.2.weight"] @ np.maximum(
            c[f"{k}.q.0.weight"] @ x + c[f"{k}.q.0.bias"], 0) + c[f"{k}.q.2.bias"], 0) + c[f"{k}.q.4.bias"])[0]
            for k in ("q1", "q2"))
    return mean_action, sampled, q


def authors_order(layout, sizes_in_our_order):
    """Index array: ours[idx] is the observation in the authors' layout. Ours is gymnasium's Dict
    flattened with its keys sorted."""
    offsets, at = {}, 0
    for key in sorted(sizes_in_our_order):
        offsets[key] = at
        at += sizes_in_our_order[key]
    return np.concatenate([np.arange(offsets[k], offsets[k] + int(n)) for k, n in (f.split(":") for f in layout.split())])


def test_authors_agent_qerror_equals_the_agent_rebuilt_by_hand():
    """One deterministic and one sampled 30-step episode of a released SARC agent in
    walker-stand (legacy inertia), computed here with numpy and the layout string, against
    claims.agent_qerror: Q(s0, a0), the discounted return, the soft return, both Q-errors."""
    import envs
    got = claims.agent_qerror("walker-stand", AGENT, LAYOUT, episodes=1, env_seed=0, max_steps=STEPS)
    mean_action, sampled, q = plain_agent(AGENT)
    env = envs.make_env("walker-stand-legacyinertia", seed=0)
    idx = authors_order(LAYOUT, {"height": 1, "orientations": 14, "velocity": 9})
    rng = np.random.default_rng(0)
    out = {}
    for kind in ("det", "sto"):
        obs, _ = env.reset()
        mc = soft = 0.0
        for k in range(STEPS):
            o = obs[idx].astype(np.float64)
            if kind == "det":
                act, logp = mean_action(o), 0.0
            else:
                act, logp = sampled(o, rng.standard_normal(6))
            if k == 0:
                q0 = q(o, act.astype(np.float32).astype(np.float64))
            else:
                soft -= 0.99 ** k * 0.2 * logp
            obs, r, *_ = env.step(act.astype(np.float32))
            mc += 0.99 ** k * r
        out[kind] = (q0, mc, mc + soft)
    assert got["q_det"] == pytest.approx(out["det"][0], abs=1e-3)
    assert got["mc_det"] == pytest.approx(out["det"][1], abs=1e-3)
    assert got["q_error"] == pytest.approx((out["det"][0] - out["det"][1]) ** 2, rel=1e-4)
    assert got["q_sto"] == pytest.approx(out["sto"][0], abs=1e-3)
    assert got["mc_sto"] == pytest.approx(out["sto"][1], abs=1e-3)
    assert got["soft_mc"] == pytest.approx(out["sto"][2], abs=1e-2)
    assert got["soft_q_error"] == pytest.approx((out["sto"][0] - out["sto"][2]) ** 2, rel=1e-3)
    assert got["soft_mc"] > got["mc_sto"]  # a sampled policy's entropy bonus is positive here


def test_authors_agent_with_a_wrong_layout_is_refused():
    with pytest.raises(ValueError, match="observation order"):
        claims.agent_qerror("walker-stand", AGENT, "height:1 orientations:14 velocity:9", 1, 0, max_steps=2)


def q_runs(root, env, exp, values_by_seed, steps=(4000, 8000)):
    for seed, vals in enumerate(values_by_seed):
        write_run(root, env, exp, seed, [0.0] * len(steps), steps=list(steps), q_error=vals)


def test_contrasts_on_log_values_and_holm_against_hand(tmp_path):
    env = "walker-stand-legacyinertia"
    sac, sarc = [[10, 100], [20, 300], [40, 200]], [[100, 100], [400, 200], [200, 400]]
    q_runs(tmp_path, env, "sac", sac)
    q_runs(tmp_path, env, "sarc", sarc)
    groups = rundirs.group_runs(rundirs.load_runs([tmp_path]))
    cs = claims.contrasts(groups, [("sarc", "sac")], "q_error", [4000, 8000], log=True)
    assert [c["step"] for c in cs] == [4000, 8000]
    ps = []
    for c, j in zip(cs, (0, 1)):
        x, y = np.log10([v[j] for v in sarc]), np.log10([v[j] for v in sac])
        assert c["diff"] == pytest.approx(x.mean() - y.mean())
        ps.append(sps.ttest_ind(x, y, equal_var=False).pvalue)
        assert c["p"] == pytest.approx(ps[-1])
    lo = sorted(ps)
    assert sorted(c["holm"] for c in cs) == pytest.approx([min(1, 2 * lo[0]), min(1, max(2 * lo[0], lo[1]))])
    text = claims.contrast_table(claims.Markdown(), "cap", cs, log=True)
    assert f"{10 ** cs[0]['diff']:.2g}×" in text and "Holm over the table's 2 tests" in text


def test_gain_change_and_stouffer_against_hand(tmp_path):
    """The gain at α 0.4 minus at α 0.1 of one task, its t and df (Welch-Satterthwaite over four
    cells) by hand; Stouffer's Z of two tasks' t by hand."""
    env = "finger-spin-legacyinertia"
    cells = {"sac_alpha0.1": [100, 120, 140], "sarc_alpha0.1": [150, 190, 170, 160],
             "sac_alpha0.4": [90, 60, 70], "sarc_alpha0.4": [300, 260, 280]}
    for exp, vals in cells.items():
        for seed, v in enumerate(vals):
            write_run(tmp_path, env, exp, seed, [v], steps=[100000])
    groups = rundirs.group_runs(rundirs.load_runs([tmp_path]))
    d, lo, hi, t, df, p = claims.gain_change(groups, env, 100000)
    m = {k: np.mean(v) for k, v in cells.items()}
    var = {k: np.var(v, ddof=1) / len(v) for k, v in cells.items()}
    assert d == pytest.approx((m["sarc_alpha0.4"] - m["sac_alpha0.4"]) - (m["sarc_alpha0.1"] - m["sac_alpha0.1"]))
    se = np.sqrt(sum(var.values()))
    assert (lo, hi) == pytest.approx((d - sps.t.ppf(0.975, df) * se, d + sps.t.ppf(0.975, df) * se))
    assert t == pytest.approx(d / se) and p == pytest.approx(2 * sps.t.sf(abs(d / se), df))
    assert df == pytest.approx(sum(var.values()) ** 2 / sum(var[k] ** 2 / (len(cells[k]) - 1) for k in cells))
    z, p = claims.stouffer([(2.0, 4.0), (-0.5, 9.0)])
    z1, z2 = sps.norm.isf(sps.t.sf(2.0, 4.0)), -sps.norm.isf(sps.t.cdf(-0.5, 9.0))
    assert z == pytest.approx((z1 + z2) / np.sqrt(2)) and p == pytest.approx(2 * sps.norm.sf(abs(z)))
    assert claims.gain_change(groups, "walker-walk-legacyinertia", 100000) is None


def test_alpha_subcommand_writes_its_three_tables_and_figure(tmp_path, capsys):
    """sac and sarc at α 0.1, 0.2 (the plain exp names) and 0.4 on walker-walk, 3 seeds: SARC's
    gain is 10, 20 and 40; the gain-change row is 40 − 10 = 30; the best of each is α 0.4's."""
    env = "walker-walk-legacyinertia"
    for a, base in (("0.1", 100.0), ("0.2", 200.0), ("0.4", 400.0)):
        gain = {"0.1": 10.0, "0.2": 20.0, "0.4": 40.0}[a]
        for algo, add in (("sac", 0.0), ("sarc", gain)):
            for seed, noise in enumerate((-1.0, 0.0, 1.0)):
                write_run(tmp_path, env, claims.alpha_exp(algo, a), seed, [0.0, base + add + noise], steps=[4000, 8000])
    png = tmp_path / "alpha.png"
    claims.main(["alpha", str(tmp_path), "--step", "8000", "--gain-step", "8000", "--plot", str(png)])
    out = capsys.readouterr().out
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG"
    gain_row = next(line for line in out.splitlines() if line.startswith("| Walker-Walk") and "[" in line
                    and line.count("|") == 6)
    assert gain_row.split("|")[2].strip().startswith("30.0 [")
    best = next(line for line in out.splitlines() if "0.4: " in line and "best" not in line)
    assert "0.4: 400.0 ± 1.0 (3)" in best and "0.4: 440.0 ± 1.0 (3)" in best and "| 40.0 [" in best


def test_alpha_figure_draws_each_seed_and_stays_within_the_runs(tmp_path):
    """SAC at α 0.1 with one learning seed of four: its panel has a thin line per seed and a mean
    line, and its y range starts at the runs' lowest value (0), not where a ± 1 std band would
    reach (mean − std < 0)."""
    env = "finger-spin-legacyinertia"
    for seed, final in enumerate((0.0, 0.0, 0.0, 800.0)):
        write_run(tmp_path, env, "sac_alpha0.1", seed, [0.0, final], steps=[50000, 100000])
    groups = rundirs.group_runs(rundirs.load_runs([tmp_path]))
    fig = claims.draw_alpha(groups, str(tmp_path / "alpha.png"), 100000)
    ax = fig.axes[0]
    assert len(ax.lines) == 4 + 1
    assert sorted(line.get_ydata()[-1] for line in ax.lines) == [0.0, 0.0, 0.0, 200.0, 800.0]
    assert ax.get_ylim()[0] >= 0.0 - 0.1 * 800.0  # matplotlib's 5% margin, not 200 − 400 = −200


def test_best_alpha_passes_over_a_cell_of_one_seed(tmp_path):
    """A sweep in progress: SARC at α 0.1 has one seed, far above the rest; the best SARC is the
    α 0.2 cell of three seeds, which has a test."""
    env = "walker-stand-legacyinertia"
    for exp, vals in (("sac", [100.0, 110.0, 120.0]), ("sarc", [500.0, 510.0, 520.0]), ("sarc_alpha0.1", [9999.0])):
        for seed, v in enumerate(vals):
            write_run(tmp_path, env, exp, seed, [v], steps=[100000])
    groups = rundirs.group_runs(rundirs.load_runs([tmp_path]))
    [(_, _, (a_sac, _), (a_sarc, v_sarc), p)] = claims.best_alpha(groups, [100000])
    assert (a_sac, a_sarc) == ("0.2", "0.2") and list(v_sarc) == [500.0, 510.0, 520.0] and np.isfinite(p)


def test_page_holm_adjusts_every_test_of_the_page_at_once(tmp_path, capsys):
    """The page's family: the authors' 9 tests (from a per-agent CSV) and our runs' contrasts;
    each row's page Holm p is Holm's over all of them, computed here from the rows' own p."""
    import csv as csv_
    agents = tmp_path / "agents.csv"
    keys = ["task", "algo", "seed", "q_det", "mc_det", "q_error", "q_sto", "soft_mc", "mc_sto", "soft_q_error"]
    with open(agents, "w", newline="") as f:
        w = csv_.writer(f)
        w.writerow(keys)
        for task in claims.FIG4_TASKS:
            for algo, k in (("sac", 1.0), ("sarc", 3.0)):
                for seed in range(3):
                    w.writerow([task, algo, seed, 0, 0, k * 100 + seed, 50 + k * 5 + seed, 40, 0, k * 10 + seed])
    for exp, k in (("sac", 1.0), ("sarc", 2.0)):
        for seed in range(3):
            write_run(tmp_path / "runs", "walker-stand-legacyinertia", exp, seed, [100.0 * k + seed, 200.0 * k + seed],
                      steps=[40000, 100000], q_error=[10.0 * k + seed, 20.0 * k + seed])
    argv = ["page", str(tmp_path / "runs"), str(tmp_path / "missing"), "--authors-csv", str(agents)]
    claims.main(argv)
    out = capsys.readouterr()
    assert "no " + str(tmp_path / "missing") in out.err
    tests = claims.page_tests(argparse.Namespace(logdirs=argv[1:3], authors_csv=str(agents), step=[40000, 100000],
                                                 qerror_step=[40000, 100000, 200000], gain_step=100000))
    # their 9; our Q-error at 40k and 100k; Fig. 2 none (no delayed SAC); walker-stand is a Fig. 3 task too:
    # SARC − SAC at α 0.2 and the best α, at 40k and 100k each
    assert [t[0] for t in tests] == (["Fig. 4, their agents"] * 9 + ["Fig. 4, our runs"] * 2 + ["Fig. 3, SARC − SAC"] * 2
                                     + ["Fig. 3, best α"] * 2)
    ps = np.array([t[2] for t in tests])
    m = len(ps)
    assert [t[4] for t in tests] == pytest.approx(holm_by_hand(ps))
    assert [t[3] for t in tests[:9]] == pytest.approx(holm_by_hand(ps[:9]))  # within its own table
    assert f"Holm's p over all {m} at once" in out.out and out.out.count("\n| Fig.") == m
