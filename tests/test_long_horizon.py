"""Tests of scripts/analysis/long_horizon.py (docs/long_horizon.md): the change of a difference
between two steps, the authors' SARC - SAC over their budget, the same-computation check and the
runs-in count, against values computed by hand from synthetic runs."""
import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats as sps

from helpers import ROOT, holm_by_hand, welch_by_hand, write_run

sys.path.insert(0, os.path.join(ROOT, "scripts", "analysis"))
import long_horizon  # noqa: E402

TASKS = ["cheetah-run-legacyinertia", "walker-walk-legacyinertia"]
STEPS = [100_000, 300_000, 500_000]


def welch_interval(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    half = sps.t.ppf(0.975, df) * np.sqrt(va + vb)
    d = a.mean() - b.mean()
    return d - half, d + half


def study(tmp_path, n_seeds=5, upto=500_000):
    """Synthetic long runs: per (task, exp, seed) returns at 100k, 300k, 500k; returns the values."""
    rng = np.random.default_rng(0)
    values = {}
    for task in TASKS:
        for exp, base, slope in (("sac_autotune", 300.0, 100.0), ("sarc_autotune", 200.0, 260.0)):
            for seed in range(n_seeds):
                r100 = base + rng.normal(0, 30)
                rets = [r100, r100 + slope + rng.normal(0, 40), r100 + 2 * slope + rng.normal(0, 40)]
                steps = [s for s in STEPS if s <= upto]
                write_run(tmp_path / "long", task, exp, seed, rets[:len(steps)], steps=steps)
                values[(task, exp, seed)] = rets
    return tmp_path / "long", values


def test_change_is_the_within_run_gain_difference_with_welch_and_holm(tmp_path, capsys):
    logdir, v = study(tmp_path)
    long_horizon.main(["change", str(logdir)])
    out = capsys.readouterr().out
    ps = []
    for task in TASKS:
        ga = [v[(task, "sarc_autotune", s)][2] - v[(task, "sarc_autotune", s)][0] for s in range(5)]
        gb = [v[(task, "sac_autotune", s)][2] - v[(task, "sac_autotune", s)][0] for s in range(5)]
        lo, hi = welch_interval(ga, gb)
        ps.append(welch_by_hand(ga, gb)[1])
        row = next(line for line in out.splitlines() if line.startswith(f"| {long_horizon.rundirs.env_label(task)}"))
        d = float(re.search(r"\| \**([+-]\d+\.\d)", row).group(1))
        assert d == pytest.approx(np.mean(ga) - np.mean(gb), abs=0.05)
        assert f"[{lo:.1f}, {hi:.1f}]" in row and row.endswith("| 5 / 5 |")
    for task, p in zip(TASKS, holm_by_hand(ps)):
        row = next(line for line in out.splitlines() if line.startswith(f"| {long_horizon.rundirs.env_label(task)}"))
        assert f"Holm {long_horizon.fmt_p(p)}" in row
    assert "over the 2 tasks' tests" in out


def test_change_gives_no_verdict_from_part_of_a_cell_or_of_the_family(tmp_path, capsys):
    logdir, _ = study(tmp_path)
    # one walker-walk run has not reached 500k: its task waits, and so does cheetah-run's (Holm is over both)
    (logdir / "walker-walk-legacyinertia__sarc_autotune__s4" / "progress.csv").write_text(
        "epoch,step,test_return\n25,100000,1.0\n")
    long_horizon.main(["change", str(logdir)])
    out = capsys.readouterr().out
    assert "Walker-Walk (legacy inertia): 9 of 10 runs reach 500,000, no verdict yet." in out
    assert "No task is tested until all 2 are in" in out
    assert not any(line.startswith(("| Walker-Walk", "| Cheetah-Run")) for line in out.splitlines())
    assert not re.search(r"Holm \d", out)  # no adjusted p printed
    # a task with no run at all is waited for too
    long_horizon.main(["change", str(logdir), "--envs", "cheetah-run-legacyinertia", "finger-spin"])
    out = capsys.readouterr().out
    assert "Finger-Spin: 0 of 10 runs reach 500,000" in out and "| Cheetah-Run" not in out


def name_cpu(run_dir, cpu, capability):
    """Give a synthetic run the config.json a script writes, naming the CPU it ran on."""
    (run_dir / "config.json").write_text(json.dumps({"args": {}, "versions": {"cpu": cpu, "cpu_capability": capability}}))


def test_status_counts_runs_that_reach_the_last_step(tmp_path, capsys):
    logdir, _ = study(tmp_path, upto=300_000)
    write_run(logdir, "cheetah-run-legacyinertia", "sarc", 0, [1.0, 2.0], steps=[100_000, 500_000])
    long_horizon.main(["status", str(logdir), str(tmp_path / "not-yet")])
    out = capsys.readouterr().out
    assert "| Cheetah-Run (legacy inertia) | 0 | 1 | 0 | 0 | 1 of 20 | no verdict yet |" in out
    assert "| Walker-Walk (legacy inertia) | 0 | 0 | 0 | 0 | 0 of 20 | no verdict yet |" in out
    assert "ran on (its config.json): not recorded: 1." in out  # the runs short of 500k are not counted
    for seed, capability in ((1, "AVX2"), (2, "AVX512"), (3, "AVX2")):
        name_cpu(write_run(logdir, "walker-walk-legacyinertia", "sac", seed, [1.0, 2.0], steps=[100_000, 500_000]),
                 "AMD EPYC", capability)
    long_horizon.main(["status", str(logdir)])
    out = capsys.readouterr().out
    assert "| Walker-Walk (legacy inertia) | 3 | 0 | 0 | 0 | 3 of 20 | no verdict yet |" in out
    assert "ran on (its config.json): AMD EPYC, AVX2: 2; AMD EPYC, AVX512: 1; not recorded: 1." in out


def test_status_makes_the_tests_only_when_every_task_is_in(tmp_path, capsys):
    for seed in range(5):
        for exp in long_horizon.STUDY_ALGOS:
            write_run(tmp_path, TASKS[0], exp, seed, [1.0, 2.0], steps=[100_000, 500_000])
            write_run(tmp_path, TASKS[1], exp, seed, [1.0, 2.0], steps=[100_000, 500_000 if seed < 4 else 300_000])
    long_horizon.main(["status", str(tmp_path)])
    out = capsys.readouterr().out
    assert "| Cheetah-Run (legacy inertia) | 5 | 5 | 5 | 5 | 20 of 20 | all in; the tests wait for the other tasks' runs |" in out
    assert "| Walker-Walk (legacy inertia) | 4 | 4 | 4 | 4 | 16 of 20 | no verdict yet |" in out
    with pytest.raises(SystemExit) as stop:  # study_figures.sh makes no test yet
        long_horizon.main(["status", str(tmp_path), "--check"])
    assert stop.value.code == 3
    for exp in long_horizon.STUDY_ALGOS:
        shutil.rmtree(tmp_path / f"{TASKS[1]}__{exp}__s4")
        write_run(tmp_path, TASKS[1], exp, 4, [1.0, 2.0], steps=[100_000, 500_000])
    long_horizon.main(["status", str(tmp_path)])
    out = capsys.readouterr().out
    assert out.count("| 20 of 20 | all in: tests made |") == 2
    long_horizon.main(["status", str(tmp_path), "--check"])  # returns: the tests are made


def reference(path, cells):
    """A reference file with test returns {(task, algo): [[per-step value] per seed]} at BUDGET."""
    lines = ["algo,task,seed,epoch,step,test_return"]
    for (task, algo), seeds in cells.items():
        for i, vals in enumerate(seeds):
            for s, x in zip(long_horizon.BUDGET, vals):
                lines.append(f"{algo},{task},{i},{s // 4000},{s},{x}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_authors_table_is_welch_with_holm_over_every_cell(tmp_path, capsys):
    rng = np.random.default_rng(1)
    cells = {(t, a): [list(rng.normal(m, 20, 5)) for _ in range(5)]
             for t, gap in (("walker-stand", 0.0), ("cheetah-run", 80.0)) for a, m in (("sac", 100.0), ("sarc", 100.0 + gap))}
    long_horizon.main(["authors", str(reference(tmp_path / "ref.csv", cells))])
    out = capsys.readouterr().out
    ps, keys = [], []
    for t in ("walker-stand", "cheetah-run"):
        for j in range(5):
            a = [seed[j] for seed in cells[(t, "sarc")]]
            b = [seed[j] for seed in cells[(t, "sac")]]
            ps.append(welch_by_hand(a, b)[1])
            keys.append((t, j, np.mean(a) - np.mean(b)))
    holm = holm_by_hand(ps)
    for (t, j, d), p in zip(keys, holm):
        row = next(line for line in out.splitlines() if line.startswith(f"| {long_horizon.rundirs.env_label(t)} |"))
        cell = row.split(" | ")[1 + j]
        assert f"{d:+.1f}" in cell and f"Holm {long_horizon.fmt_p(p)}" in cell
        assert cell.startswith("**") == (p < 0.05)
    assert "Holm-adjusted Welch p over the table's 10 tests" in out
    assert "detected at both (+)" in out and "detected at neither" in out  # cheetah-run's gap of 80 at n = 5, sd 20


def test_same_finds_the_first_epoch_where_a_training_column_differs(tmp_path, capsys):
    earlier, later = tmp_path / "a", tmp_path / "b"
    for d in (earlier, later):
        write_run(d, "cheetah-run", "sac", 0, [1.0, 2.0, 3.0])
        write_run(d, "cheetah-run", "sac", 1, [1.0, 2.0, 3.0])
    csv = later / "cheetah-run__sac__s1" / "progress.csv"
    csv.write_text(csv.read_text().replace("3,12000,3.0,1.5,33.333333333333336,0.1", "3,12000,9.0,1.5,33.333333333333336,0.2"))
    name_cpu(later / "cheetah-run__sac__s1", "AMD EPYC", "AVX2")
    (earlier / "cheetah-run__sac__s1" / "config.json").write_text(json.dumps({"versions": {"git_commit": "0123456789abcdef"}}))
    long_horizon.main(["same", str(later), "--earlier", str(earlier)])
    out = capsys.readouterr().out
    assert "| cheetah-run__sac__s0 |" in out and "identical: 1 column at 3 epochs" in out  # qf_loss; test columns left out
    assert "| not recorded; not recorded | identical" in out and "| AMD EPYC, AVX2; not recorded | differs" in out
    assert "By the run's CPU: AMD EPYC, AVX2, 0 of 1; not recorded, 1 of 1." in out
    assert "By the earlier run's commit: 0123456, 0 of 1; not recorded, 1 of 1." in out
    assert "differs from step 12,000 on (qf_loss)" in out and "1 of the 2 runs compared are identical" in out
    assert "no run of their name" not in out


def test_same_counts_runs_without_an_earlier_run_but_does_not_list_them(tmp_path, capsys):
    earlier, later = tmp_path / "a", tmp_path / "b"
    write_run(earlier, "cheetah-run", "sac", 0, [1.0, 2.0])
    for seed in (0, 1, 2):
        write_run(later, "cheetah-run", "sac", seed, [1.0, 2.0, 3.0])  # longer than the earlier run: 2 epochs compared
    long_horizon.main(["same", str(later), "--earlier", str(earlier)])
    out = capsys.readouterr().out
    assert "| cheetah-run__sac__s0 |" in out and "identical: 1 column at 2 epochs" in out
    assert "__s1" not in out and "__s2" not in out
    assert ("1 of the 1 runs compared are identical. By the run's CPU: not recorded, 1 of 1. By the earlier run's commit: "
            "not recorded, 1 of 1. 2 have no run of their name there") in out
    long_horizon.main(["same", str(later), "--earlier", str(earlier), "--upto", "4000"])
    assert "identical: 1 column at 1 epoch |" in capsys.readouterr().out


def test_the_pages_runs_in_count_is_results_count():
    """The README's row, the page's bullet and its status table say as many runs in as
    results/long_500k holds at 500k (each count read from the runs, not from the pages)."""
    done, fixed = {t: 0 for t in TASKS}, 0  # fixed: the α 0.2 runs, the board's
    folder = os.path.join(ROOT, "results", "long_500k")
    for name in os.listdir(folder):
        task, exp, _ = name.split("__")
        with open(os.path.join(folder, name, "progress.csv")) as f:
            last = f.read().strip().splitlines()[-1]
        done[task] += last.split(",")[1] == "500000"
        fixed += last.split(",")[1] == "500000" and exp in ("sac", "sarc")
    total = sum(done.values())
    readme = open(os.path.join(ROOT, "README.md")).read()
    page = open(os.path.join(ROOT, "docs", "long_horizon.md")).read()
    status = open(os.path.join(ROOT, "docs", "long_horizon", "status.md")).read()
    if total < 40:
        assert f"| 500k | {total} of 40 |" in readme and f"| 500k | {fixed} of 20 |" in readme
    for task, label, word in [(TASKS[0], "Cheetah-Run", "cheetah-run"), (TASKS[1], "Walker-Walk", "walker-walk")]:
        assert re.search(rf"\| {label} \(legacy inertia\) \|.*\| {done[task]} of 20 \|", status)
        if done[task] < 20:
            assert f"{word} {done[task]} of 20" in " ".join(page.split())
    if total == 40:
        # all in: the page shows the three stated tests' tables and the README rows a verdict
        for table in ("board", "sarc_sac", "change"):
            assert f"<!-- table: docs/long_horizon/{table}.md -->" in page
        rows = [line for line in readme.splitlines() if line.startswith(("| 500k board |", "| 500k |"))]
        assert len(rows) == 2 and not any("no verdict yet" in row for row in rows)
        answers = [[c.strip() for c in row.strip("|").split("|")][-2] for row in rows]
        assert all(len(answer.split()) <= 15 for answer in answers), answers  # the limit


def test_study_figures_makes_the_stated_tests_only_once_all_40_runs_are_in(tmp_path):
    """scripts/study_figures.sh's block of the page's three tests, run as written on a synthetic
    study: with one run short of 500k it writes none of their tables; with all 40 in, it writes each,
    the board with its 8 cells and the change table with its 2 tasks."""
    script = open(os.path.join(ROOT, "scripts", "study_figures.sh")).read()
    block = re.search(r"^if python scripts/analysis/long_horizon.py status \$LR --check.*?^fi$", script, re.M | re.S).group(0)
    rng = np.random.default_rng(1)
    for task in TASKS:
        for exp in long_horizon.STUDY_ALGOS:
            for seed in range(5):
                rets = 100 + np.cumsum(rng.uniform(0, 100, 3))
                write_run(tmp_path / "long", task, exp, seed, list(rets), steps=[100_000, 200_000, 500_000])
    short = tmp_path / "long" / f"{TASKS[1]}__sarc__s4" / "progress.csv"
    full = short.read_text()
    short.write_text(full.replace(",500000,", ",400000,"))
    env = dict(os.environ, LR=str(tmp_path / "long"), LH=str(tmp_path / "lh"),
               REF=os.path.join(ROOT, "results", "reference", "authors_curves.csv"))
    os.mkdir(tmp_path / "lh")

    def run():
        # the block names python; the interpreter running the tests stands in for it
        return subprocess.run(["bash", "-euc", block.replace("python ", f"{sys.executable} ")], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=300)
    done = run()
    assert done.returncode == 0, done.stderr
    assert os.listdir(tmp_path / "lh") == []
    short.write_text(full)
    done = run()
    assert done.returncode == 0, done.stderr
    assert sorted(os.listdir(tmp_path / "lh")) == ["board.md", "change.md", "sarc_sac.md"]
    board = (tmp_path / "lh" / "board.md").read_text()
    assert len(re.findall(r"^\| (Cheetah-Run|Walker-Walk) \(legacy inertia\) \| (SAC|SARC) \|", board, re.M)) == 4
    assert "(Holm-adjusted p < 0.05 over the 8 tests made; 0 cells without a test" in board  # 200k and 500k a row
    change = (tmp_path / "lh" / "change.md").read_text()
    assert len(re.findall(r"^\| (Cheetah-Run|Walker-Walk) \(legacy inertia\) \|", change, re.M)) == 2, change
    assert "no verdict yet" not in change
    assert "SARC autotune" in (tmp_path / "lh" / "sarc_sac.md").read_text()
