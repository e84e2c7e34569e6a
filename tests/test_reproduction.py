"""Tests of the reproduction tooling (issue 21): the authors' released actors evaluated in our
tasks (scripts/analysis/authors_actors.py) and the scoreboard against their curves (scripts/board.py)."""
import contextlib
import io
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import authors_actors  # noqa: E402
import board  # noqa: E402
import sarc_gain  # noqa: E402
import envs  # noqa: E402
import stats  # noqa: E402
import table  # noqa: E402
from helpers import write_run  # noqa: E402

DMC6 = ["walker-stand", "walker-walk", "finger-spin", "cheetah-run", "reacher-easy", "reacher-hard"]


@pytest.mark.parametrize("task", DMC6)
def test_their_order_puts_each_observation_key_where_dm_control_puts_it(task):
    """ours[perm] is dm_control's observation dict concatenated in the task's own order (what
    dmc2gym gave their actors), and that order is the one the actors' index records."""
    layouts = {r["task"]: r["obs_layout"] for r in authors_actors.read_index()}
    env = envs.make_env(task, seed=0)
    perm, layout = authors_actors.their_order(env)
    assert layout == layouts[task]
    dm_env = env.unwrapped._env
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())
        theirs = np.concatenate([np.ravel(v) for v in dm_env.task.get_observation(dm_env.physics).values()])
        np.testing.assert_array_equal(obs[perm], theirs.astype(np.float32))
    assert sorted(perm) == list(range(len(obs)))
    env.close()


def test_a_released_actor_scores_its_logged_return_and_not_with_the_observation_scrambled(monkeypatch):
    """Their walker-walk SARC actor (seed 123) logged 959.6 ± 17.9 over its 10 test episodes at 2M
    steps; here its 10 deterministic episodes score within 30 of that (measured: 961.5 today). Fed
    our alphabetical order instead of theirs it falls far below (the test can fail)."""
    row = next(r for r in authors_actors.read_index() if r["file"] == "walker-walk__sarc__s123.npz")
    path = Path(authors_actors.ACTORS) / row["file"]
    returns = authors_actors.evaluate(path, "walker-walk", episodes=10, env_seed=0, layout=row["obs_layout"])
    assert returns.shape == (10,)
    assert abs(returns.mean() - row["logged_test_return"]) < 30
    identity = lambda env: (np.arange(env.observation_space.shape[0]), row["obs_layout"])  # noqa: E731
    monkeypatch.setattr(authors_actors, "their_order", identity)
    scrambled = authors_actors.evaluate(path, "walker-walk", episodes=2, env_seed=0)
    assert scrambled.mean() < row["logged_test_return"] - 300


def test_authors_actors_script_writes_both_tables(tmp_path):
    out, per = tmp_path / "actors.md", tmp_path / "each.md"
    authors_actors.main(["--tasks", "reacher-easy", "--algos", "sac", "--episodes", "1", "--out", str(out),
                         "--per-actor", str(per)])
    summary = out.read_text()
    row = next(line for line in summary.splitlines() if line.startswith("| Reacher-Easy | SAC |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "5" and cells[6].endswith("/ 5") and cells[7].endswith(")")
    logged = [r["logged_test_return"] for r in authors_actors.read_index()
              if r["task"] == "reacher-easy" and r["algo"] == "sac"]
    assert cells[3].startswith(f"{np.mean(logged):.1f} ± ")
    assert len([line for line in per.read_text().splitlines() if line.startswith("| Reacher-Easy | SAC |")]) == 5


def test_actors_table_adjusts_its_paired_tests_by_holm():
    """The summary's paired old − today test per row, and beside it that p adjusted by Holm for all
    the rows. By hand: row A differs by 1, 2, 3 (paired t = 2 / (1 / sqrt(3)) = 3.46, p = 0.0742);
    row B by 10, 10.5, 11 (t = 10.5 / (0.5 / sqrt(3)) = 36.37, p = 0.000755; with 2 degrees of
    freedom p = 1 - t / sqrt(2 + t^2)); Holm: B 2 x 0.000755 = 0.00151, A max(0.0742, 0.00151) = 0.0742."""
    rows, means = [], {}
    for task, diffs in (("walker-walk", [1.0, 2.0, 3.0]), ("reacher-easy", [10.0, 10.5, 11.0])):
        for seed, d in enumerate(diffs):
            f = f"{task}__sarc__s{seed}.npz"
            rows.append(dict(task=task, algo="sarc", seed=seed, file=f, logged_test_return=900.0))
            means[(f, "today")], means[(f, "legacy")] = 900.0 + seed, 900.0 + seed + d
    head, _ = authors_actors.tables(rows, means, 10, 0)
    assert "adjusted for the 2 tests" in head

    def cells(label):
        line = next(line for line in head.splitlines() if line.startswith(label))
        return [c.strip() for c in line.strip("|").split("|")]
    a, b = cells("| Walker-Walk | SARC |"), cells("| Reacher-Easy | SARC |")
    assert a[7] == "2.0 (0.074)" and a[8] == "0.074"
    assert b[7] == "10.5 (7.6e-04)" and b[8] == "0.002"
    assert 2 * stats.paired(np.array([10.0, 10.5, 11.0]), np.zeros(3))[1] == pytest.approx(0.00151, abs=1e-5)


def test_every_kept_run_names_a_commit_of_this_history_and_no_path_of_its_machine():
    """results/*/RUN/config.json: git_commit is a commit of this repository's history (the code the
    run ran), and args hold no logdir (a path of the machine it ran on)."""
    import json
    import subprocess
    configs = sorted((ROOT / "results").glob("*/*/config.json"))
    assert len(configs) >= 77
    shas = {}
    for path in configs:
        c = json.loads(path.read_text())
        assert "logdir" not in c["args"], path
        for versions in [c["versions"], *(r["versions"] for r in c.get("resumed", []))]:  # each resume's too
            shas.setdefault(versions["git_commit"], path)
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    found = subprocess.run(["git", "cat-file", "--batch-check"], cwd=ROOT, capture_output=True, text=True,
                           input="".join(f"{sha}^{{commit}}\n" for sha in shas)).stdout.splitlines()
    missing = [str(shas[line.split()[0].removesuffix("^{commit}")]) for line in found if line.endswith("missing")]
    assert not missing, f"config.json naming a commit not in this history: {missing}"


def write_reference(path, cells):
    """A reference file in the authors' format: cells {(task, algo): [[return per step] per seed]}
    at steps 4000, 8000."""
    lines = ["algo,task,seed,epoch,step,test_return,test_return_std,mean_q1,loss_q,loss_retro,time_s"]
    for (task, algo), seeds in cells.items():
        for seed, returns in zip((123, 4637, 637), seeds):
            lines += [f"{algo},{task},{seed},{e},{4000 * e},{r},1.0,{r / 10},0.1,,1.0" for e, r in enumerate(returns, 1)]
    Path(path).write_text("\n".join(lines) + "\n")
    return path


def test_board_adjusts_every_p_of_the_board_by_holm_and_ranks_the_algorithms(tmp_path):
    """Two cells at two steps on a legacy-inertia task against the task's reference runs: the sac
    cell at 4000 is 0 everywhere (no test), so 3 tests are made and Holm multiplies by 3, 2, 1;
    only td3 at 8000 (ours 310 against their 110) differs. A sac run from another folder stands
    in for its seed, and its config's differing alpha is named."""
    ref = write_reference(tmp_path / "ref.csv", {("walker-stand", "td3"): [[10, 100], [12, 110], [14, 120]],
                                                 ("walker-stand", "sac"): [[0, 50], [0, 60], [0, 70]]})
    task = "walker-stand-legacyinertia"
    ours = {"td3": [[11, 300], [13, 310], [15, 320]], "sac": [[0, 52], [0, 58], [0, 71]]}
    for exp, seeds in ours.items():
        for seed, returns in enumerate(seeds):
            folder = tmp_path / ("other" if (exp, seed) == ("sac", 2) else "main")
            d = write_run(folder, task, exp, seed, returns)
            alpha = 0.4 if folder.name == "other" else 0.2
            extra = {} if seed == 0 else {"env_seed": None}  # a flag the older runs' config lacks
            (d / "config.json").write_text(json.dumps({"args": {"env": task, "seed": seed, "alpha": alpha,
                                                                "total_steps": 8000, **extra}}))
    out = tmp_path / "board.md"
    with contextlib.redirect_stdout(io.StringIO()):
        board.main([str(tmp_path / "main"), str(tmp_path / "other"), "--reference", str(ref), "--step", "4000", "8000",
                    "--out", str(out)])
    text = out.read_text()
    p = {("td3", 4000): stats.welch([11, 13, 15], [10, 12, 14])[1], ("td3", 8000): stats.welch([300, 310, 320],
                                                                                          [100, 110, 120])[1],
         ("sac", 8000): stats.welch([52, 58, 71], [50, 60, 70])[1]}
    order = sorted(p, key=p.get)
    holm = {k: min(1.0, max((3 - i) * p[j] for i, j in enumerate(order[:order.index(k) + 1]))) for k in order}
    assert holm[("td3", 8000)] < 0.05 < holm[("td3", 4000)]
    rows = {c[1]: c for c in ([x.strip() for x in line.strip("|").split("|")] for line in text.splitlines()
                              if line.startswith("| Walker-Stand (legacy inertia) |") and " > " not in line)}
    assert rows["TD3"][2:] == ["13.0 ± 2.0 (3)", "12.0 ± 2.0 (3)", board.fmt_p(p[("td3", 4000)]),
                               board.fmt_p(holm[("td3", 4000)]), "310.0 ± 10.0 (3)", "110.0 ± 10.0 (3)",
                               board.fmt_p(p[("td3", 8000)]), f"**{board.fmt_p(holm[('td3', 8000)])}**"]
    assert rows["SAC"][2:6] == ["0.0 ± 0.0 (3)", "0.0 ± 0.0 (3)", "–", "–"]
    assert rows["SAC"][9] == board.fmt_p(holm[("sac", 8000)])
    assert "1 of 4 cells differ from the authors' (Holm-adjusted p < 0.05 over the 3 tests made; 1 cells" in text
    # across tasks, P(ours > theirs) over all pairs of seeds, ties half; 2 algorithms x 2 steps = 4 intervals,
    # each at 1 - 0.05 / 4 = 98.75%. By hand: td3 at 4000, 11 beats 10; 13 beats 10, 12; 15 beats all: 6 / 9;
    # at 8000 every pair: 1 (and every resample: [1, 1], excluding 0.5). sac at 4000, all ties: 0.5; at
    # 8000, 52 beats 50, 58 beats 50, 71 beats all three: 5 / 9.
    lean = {c[0]: c[1:] for c in ([x.strip() for x in line.strip("|").split("|")] for line in
                                  text.split("across tasks")[1].splitlines() if line.startswith(("| TD3", "| SAC")))}
    assert "98.8% each, Bonferroni for the 4 intervals" in text
    assert lean["TD3"][0] == f"{6 / 9:.3f}" and lean["TD3"][2] == "1"
    assert lean["TD3"][3:] == ["1.000", "**[1.000, 1.000]**", "1"]
    assert lean["SAC"][:2] == ["0.500", "[0.500, 0.500]"] and lean["SAC"][3] == f"{5 / 9:.3f}"
    # one run of a cell: its mean and n, no std, no test
    one = tmp_path / "one"
    write_run(one, task, "td3", 0, [11, 300])
    with contextlib.redirect_stdout(io.StringIO()):
        board.main([str(one), "--reference", str(ref), "--step", "8000", "--out", str(out)])
    assert "| Walker-Stand (legacy inertia) | TD3 | 300.0 (1) | 110.0 ± 10.0 (3) | – | – |" in out.read_text()
    assert "| TD3 | – | – | 0 |" in out.read_text()  # nor a probability of improvement the bootstrap cannot vary
    two = tmp_path / "two"
    for seed, returns in enumerate([[11, 300], [13, 310]]):
        write_run(two, task, "td3", seed, returns)
    with contextlib.redirect_stdout(io.StringIO()):
        board.main([str(two), "--reference", str(ref), "--step", "8000", "--out", str(out)])
    assert "| TD3 | – | – | 0 |" in out.read_text() and "with 3 runs or more a side" in out.read_text()
    assert "other/walker-stand-legacyinertia__sac__s{2}` (8,000 steps): **settings differ: alpha**" in text
    rank = next(line for line in text.splitlines() if line.startswith("| Walker-Stand (legacy inertia) |") and " > " in line)
    assert [c.strip() for c in rank.strip("|").split("|")] == [
        "Walker-Stand (legacy inertia)", "TD3 310.0 > SAC 60.3", "TD3 110.0 > SAC 60.0", "yes"]


def after_each_save(monkeypatch, look):
    """Call look(fig, renderer) after each Figure.savefig, to read what was drawn as it was saved."""
    from matplotlib.figure import Figure
    save = Figure.savefig

    def saving(fig, *a, **k):
        save(fig, *a, **k)
        look(fig, fig.canvas.get_renderer())
    monkeypatch.setattr(Figure, "savefig", saving)


def test_welch_interval_is_scipys_and_the_board_picture_draws_it(tmp_path, monkeypatch):
    """stats.welch_ci equals scipy's interval of Welch's test; board.py --plot draws, per cell at
    its step, ours - theirs with that interval, filled where the cell differs after Holm."""
    from scipy import stats as sps
    rng = np.random.default_rng(3)
    for n, k in ((5, 5), (3, 7)):
        a, b = rng.normal(10, 3, n), rng.normal(12, 1, k)
        ci = sps.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
        assert stats.welch_ci(a, b) == pytest.approx((ci.low, ci.high), rel=1e-12)
    assert np.isnan(stats.welch_ci([1.0], [2.0, 3.0])).all() and np.isnan(stats.welch_ci([1, 1], [2, 2])).all()
    ref = write_reference(tmp_path / "ref.csv", {("walker-stand", "td3"): [[10, 100], [12, 110], [14, 120]],
                                                 ("walker-stand", "sac"): [[0, 50], [0, 60], [0, 70]]})
    ours = {"td3": [[11, 300], [13, 310], [15, 320]], "sac": [[0, 52], [0, 58], [0, 71]]}
    for exp, seeds in ours.items():
        for seed, returns in enumerate(seeds):
            write_run(tmp_path / "main", "walker-stand-legacyinertia", exp, seed, returns)
    drawn, real = [], board.forest
    monkeypatch.setattr(board, "forest", lambda *a: drawn.extend(real(*a)) or drawn)
    titles = []

    def title_box(fig, renderer):  # where the title (the figure's one text) lies in the figure as it is saved
        (title,) = fig.texts
        titles.append((title.get_text(), title.get_window_extent(renderer), fig.bbox))
    after_each_save(monkeypatch, title_box)
    with contextlib.redirect_stdout(io.StringIO()):
        board.main([str(tmp_path / "main"), "--reference", str(ref), "--step", "4000", "8000",
                    "--out", str(tmp_path / "b.md"), "--plot", str(tmp_path / "pic.png")])
    assert (tmp_path / "pic.png").read_bytes()[:4] == b"\x89PNG" and (tmp_path / "pic.pdf").is_file()
    # one task: a figure narrower than the title's one line, so the title is wrapped to lie within it
    text, box, page = titles[0]
    assert "Holm over the board's 3 tests" in text.replace("\n", " ") and "\n" in text
    assert page.x0 <= box.x0 and box.x1 <= page.x1 and box.y1 <= page.y1
    got = {e: (d, lo, hi, hit) for _, e, d, lo, hi, hit in drawn}
    # td3 at 8000 by hand: difference 200; both variances 100, so se = sqrt(200/3) and Welch's df = 4
    half = sps.t.ppf(0.975, 4) * np.sqrt(200 / 3)
    assert got["td3"] == pytest.approx((200.0, 200 - half, 200 + half, True))
    assert got["sac"][0] == pytest.approx(np.mean([52, 58, 71]) - 60) and got["sac"][3] is False
    code = None
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            board.main([str(tmp_path / "main"), "--reference", str(ref), "--step", "8000", "--plot",
                        str(tmp_path / "x.png"), "--plot-step", "4000", "--out", str(tmp_path / "b.md")])
    except SystemExit as e:
        code = e.code
    assert code == 2 and not (tmp_path / "x.png").exists()


def test_sarc_gain_by_hand(tmp_path, monkeypatch):
    """sarc_gain.py: per task R* (the best final reference return of SAC and SARC), m = alpha dim(A)
    T / R*, SARC - SAC with Welch's interval, ours and theirs, and Spearman's rho of m against
    the normalised gain, here by hand from the ranks."""
    from scipy import stats as sps
    theirs = {("walker-stand", "sac"): [[0, 100], [0, 200], [0, 300]], ("walker-stand", "sarc"): [[0, 500], [0, 600], [0, 1000]],
              ("cheetah-run", "sac"): [[0, 50], [0, 60], [0, 70]], ("cheetah-run", "sarc"): [[0, 80], [0, 90], [0, 400]],
              ("finger-spin", "sac"): [[0, 10], [0, 20], [0, 800]], ("finger-spin", "sarc"): [[0, 10], [0, 30], [0, 20]]}
    ref = write_reference(tmp_path / "ref.csv", theirs)
    ours = {"walker-stand": ([100, 110, 120], [400, 420, 450]), "cheetah-run": ([10, 20, 30], [60, 65, 61])}
    for task, (sac, sarc) in ours.items():
        for exp, finals in (("sac", sac), ("sarc", sarc)):
            for seed, r in enumerate(finals):
                write_run(tmp_path / "runs", f"{task}-legacyinertia", exp, seed, [0, r])
    dims = {"walker-stand": (6, 1000), "cheetah-run": (6, 1000), "finger-spin": (2, 1000)}
    monkeypatch.setattr(sarc_gain, "action_dims", lambda tasks: {t: dims[t] for t in tasks})
    out, pic = tmp_path / "gain.md", tmp_path / "gain.png"
    with contextlib.redirect_stdout(io.StringIO()):
        sarc_gain.main([str(tmp_path / "runs"), "--reference", str(ref), "--step", "8000", "--out", str(out),
                        "--plot", str(pic)])
    rows = {c[0]: c for c in ([x.strip() for x in line.strip("|").split("|")] for line in out.read_text().splitlines()
                              if line.startswith("| ") and "Task" not in line)}
    r_star = {"walker-stand": 1000.0, "cheetah-run": 400.0, "finger-spin": 800.0}  # the best final of each task
    m = {t: 0.2 * dims[t][0] * 1000 / r_star[t] for t in dims}
    ws = rows["Walker-Stand (legacy inertia)"]
    assert ws[1:5] == ["6", "1000", "1000.0", f"{m['walker-stand']:.3f}"]
    ci = sps.ttest_ind([400, 420, 450], [100, 110, 120], equal_var=False).confidence_interval(0.95)
    assert ws[5] == f"{np.mean([400, 420, 450]) - 110:.1f} [{ci.low:.1f}, {ci.high:.1f}] (3, 3)"
    assert ws[6] == f"{(np.mean([400, 420, 450]) - 110) / 1000:.3f}"
    assert rows["Finger-Spin"][5:8] == ["–", "–", "–"]  # no run of ours: theirs only
    assert rows["Finger-Spin"][9] == f"{(20 - np.mean([10, 20, 800])) / 800:.3f}"
    # theirs over 3 tasks: m = 1.2, 3.0, 0.5; gains / R* = 0.5, 0.325, -0.3208 (ranks 2, 3, 1 and 3, 2, 1):
    # rho = 1 - 6 * sum(d^2) / (n (n^2 - 1)) = 1 - 6 * 2 / 24 = 0.5
    gains = {t: (np.mean([s[1] for s in theirs[(t, "sarc")]]) - np.mean([s[1] for s in theirs[(t, "sac")]])) / r_star[t]
             for t in dims}
    assert [round(gains[t], 4) for t in dims] == [0.5, 0.325, -0.3208]
    assert "authors': 0.500 (p = " in out.read_text()
    assert "ours: – (p = –, 2 tasks)" in out.read_text()  # fewer than 3 tasks: no rho
    assert pic.read_bytes()[:4] == b"\x89PNG"


def test_spread_is_brown_forsythe_by_hand_and_the_spread_board_counts_the_wider_side(tmp_path):
    """Brown-Forsythe: one-way ANOVA on |x - median of its group|. a = 1, 2, 3, 4, 10 (median 3):
    deviations 2, 1, 0, 1, 7 (mean 2.2); b = 5, 5, 6, 5, 4 (median 5): 0, 0, 1, 0, 1 (mean 0.4);
    grand mean 1.3; between 5 (0.9^2 + 0.9^2) = 8.1 on 1 df, within 30.8 + 1.2 = 32 on 8 df:
    W = 8.1 / (32 / 8) = 2.025."""
    from scipy.stats import f
    w, p = stats.spread([1, 2, 3, 4, 10], [5, 5, 6, 5, 4])
    assert w == pytest.approx(2.025) and p == pytest.approx(f.sf(2.025, 1, 8))
    assert np.isnan(stats.spread([1, 2], [3])[1]) and np.isnan(stats.spread([1, 1], [2, 2])[1])
    # the board: ours spread 1, 2, 30 at 4000 (std 16.4) against theirs 10, 12, 14 (std 2): wider;
    # at 8000 ours 300, 310, 320 against 100, 110, 120: equal (not the larger)
    ref = write_reference(tmp_path / "ref.csv", {("walker-stand", "td3"): [[10, 100], [12, 110], [14, 120]]})
    for seed, returns in enumerate([[1, 300], [2, 310], [30, 320]]):
        write_run(tmp_path / "main", "walker-stand-legacyinertia", "td3", seed, returns)
    out = tmp_path / "spread.md"
    with contextlib.redirect_stdout(io.StringIO()):
        board.main([str(tmp_path / "main"), "--reference", str(ref), "--step", "4000", "8000", "--spread",
                    "--out", str(out)])
    text = out.read_text()
    row = next(line for line in text.splitlines() if line.startswith("| Walker-Stand (legacy inertia) | TD3 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[4] == f"{np.std([1, 2, 30]) / np.std([10, 12, 14]):.1f}" == "8.2"  # the std ratio (ddof cancels)
    assert cells[5] == board.fmt_p(stats.spread([1, 2, 30], [10, 12, 14])[1])
    assert cells[9:11] == ["1.0", board.fmt_p(1.0)]  # equal deviations: W = 0, p = 1
    assert "Brown-Forsythe test of equal spread" in text and "cells differ from the authors' in spread" in text
    assert "Our std over seeds is the larger: at 4,000 in 1 of 1 cells; at 8,000 in 0 of 1 cells." in text
    assert "P(ours > authors')" not in text and " > " not in text.split("Our std")[1]


def test_an_adjusted_p_is_never_printed_on_the_threshold():
    assert board.fmt_adjusted(0.0497) == "0.0497" and board.fmt_adjusted(0.0503) == "0.0503"
    assert board.fmt_adjusted(0.05) == "0.050" and board.fmt_adjusted(0.2) == "0.200"
    assert board.fmt_adjusted(float("nan")) == "–"


def test_env_seed_gives_runs_of_different_seeds_the_authors_one_env_stream(tmp_path):
    """--env-seed S seeds the training env, its action space and the test env with S, as the
    authors' dmc2gym envs (seed 1 in every run): two runs of different --seed then fill their
    first episode (random actions only) identically; without it they do not."""
    from helpers import TINY, run_dir, run_script, tensorboard_scalars
    import runlib
    assert runlib.env_seeds(3) == (3, 10_003) and runlib.env_seeds(3, 1) == (1, 1)
    first = {}
    for seed, env_seed in ((0, ["--env-seed", "1"]), (5, ["--env-seed", "1"]), (6, [])):
        run_script("td3.py", tmp_path, *TINY, "--env", "Pendulum-v1", "--seed", str(seed), *env_seed)
        path = run_dir(tmp_path, "Pendulum-v1", "td3", seed)
        first[seed] = tensorboard_scalars(path)["charts/episodic_return"][0]
        assert json.loads((Path(path) / "config.json").read_text())["args"]["env_seed"] == (1 if env_seed else None)
    assert first[0] == first[5] != first[6]


def test_sarc_gain_picture_prints_no_task_name_over_another(tmp_path, monkeypatch):
    """Two tasks at the same m with the same gain: the picture draws them side by side (8% apart on
    m's axis, so neither their bars nor their numbers overlap), as saved; the key below the axes
    names each number (tasks numbered in order of m)."""
    same = {"sac": [[0, 100], [0, 200], [0, 300]], "sarc": [[0, 500], [0, 600], [0, 1000]]}
    curves = {(t, a): c for t in ("walker-stand", "walker-walk") for a, c in same.items()}
    curves.update({("cheetah-run", "sac"): [[0, 300], [0, 400], [0, 500]], ("cheetah-run", "sarc"): [[0, 10], [0, 20], [0, 30]]})
    ref = write_reference(tmp_path / "ref.csv", curves)
    write_run(tmp_path / "runs", "walker-stand-legacyinertia", "sac", 0, [0, 100])
    monkeypatch.setattr(sarc_gain, "action_dims", lambda tasks: {t: (2 if t == "cheetah-run" else 6, 1000) for t in tasks})
    boxes, ticks, keys = [], [], []

    def look(fig, renderer):
        boxes.append({t.get_text(): t.get_window_extent(renderer) for t in fig.axes[0].texts})
        keys.append(" ".join(t.get_text() for t in fig.texts))
        ticks.append([t.get_text() for t in fig.axes[0].get_xticklabels(which="both") if t.get_text()])
    after_each_save(monkeypatch, look)
    with contextlib.redirect_stdout(io.StringIO()):
        sarc_gain.main([str(tmp_path / "runs"), "--reference", str(ref), "--step", "8000", "--out",
                        str(tmp_path / "gain.md"), "--plot", str(tmp_path / "gain.png")])
    assert len(boxes) == 2  # png and pdf
    for named, key in zip(boxes, keys):
        assert sorted(named) == ["1", "2", "3"]
        assert "1 Cheetah-Run  2 Walker-Stand  3 Walker-Walk" in key  # cheetah-run's m is the smallest
        names = list(named.values())
        assert not any(a.overlaps(b) for i, a in enumerate(names) for b in names[i + 1:])
        walkers = named["2"], named["3"]
        assert walkers[0].x0 < walkers[1].x0 and walkers[0].y0 == walkers[1].y0  # set aside, not moved down
    # m's log axis labels its ticks as plain numbers (0.8, 1), not as mathtext powers of ten
    for labels in ticks:
        assert "1" in labels and all(re.fullmatch(r"\d+(\.\d+)?", t) for t in labels), labels


def test_a_cell_is_marked_on_its_holm_p_not_its_raw_p(tmp_path):
    """Four tests whose raw p's are all 0.03 (ours 27 above theirs, 3 seeds each, sd 10) and whose
    Holm p's are all 4 x 0.03 = 0.12: board.py marks no cell and says 0 of 4; table.py --compare
    bolds nothing either."""
    base = [0.0, 10.0, 20.0]
    p_raw = stats.welch([b + 27 for b in base], base)[1]
    assert p_raw < 0.05 < min(1.0, 4 * p_raw)
    tasks = ["walker-stand", "cheetah-run"]
    ref = write_reference(tmp_path / "ref.csv", {(t, "sac"): [[b, b] for b in base] for t in tasks})
    for t in tasks:
        for seed, b in enumerate(base):
            write_run(tmp_path / "main", t + "-legacyinertia", "sac", seed, [b + 27, b + 27])
            write_run(tmp_path / "main", t + "-legacyinertia", "sarc", seed, [b + 27, b + 27])
            write_run(tmp_path / "main", t + "-legacyinertia", "sac_other", seed, [b, b])
    out = tmp_path / "board.md"
    with contextlib.redirect_stdout(io.StringIO()):
        board.main([str(tmp_path / "main"), "--algos", "sac", "--reference", str(ref), "--step", "4000", "8000",
                    "--no-ranking", "--out", str(out)])
    text = out.read_text()
    assert "0 of 4 cells differ from the authors' (Holm-adjusted p < 0.05 over the 4 tests made" in text
    cells = [line for line in text.splitlines() if line.startswith(("| Walker-Stand", "| Cheetah-Run"))]
    assert len(cells) == 2 and all(line.count(f"| {board.fmt_p(p_raw)} |") == 2 and "**" not in line for line in cells)
    with contextlib.redirect_stdout(io.StringIO()) as buf:
        table.main([str(tmp_path / "main"), "--compare", "sarc", "sac_other", "--compare", "sac", "sac_other",
                    "--step", "8000", "--stats", "--bootstrap", "200"])
    compared = [line for line in buf.getvalue().splitlines() if line.startswith(("| Walker-Stand", "| Cheetah-Run"))
                and "±" not in line]
    assert len(compared) == 4 and all(f"| {board.fmt_p(p_raw)} | {board.fmt_p(4 * p_raw)} |" in r for r in compared)
    assert not any("**" in r for r in compared)


def test_the_committed_pybullet_board_verdict_is_what_its_command_gives_now(tmp_path):
    """docs/pybullet/board_return.md regenerated from results/ (its command in
    scripts/study_figures.sh) gives the verdict line that the committed table and docs/pybullet.md show."""
    out = tmp_path / "board.md"
    with contextlib.redirect_stdout(io.StringIO()):
        board.main([str(ROOT / "results" / "pybullet_100k"), "--algos", "sac", "sarc", "--reference",
                    str(ROOT / "results" / "reference" / "authors_curves.csv"),
                    "--step", "40000", "100000", "--out", str(out)])
    verdict = next(line for line in out.read_text().splitlines() if "cells differ" in line)
    assert verdict.startswith("0 of 20 cells differ")
    assert verdict in (ROOT / "docs" / "pybullet" / "board_return.md").read_text()
    assert verdict in (ROOT / "docs" / "pybullet.md").read_text()
