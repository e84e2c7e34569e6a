"""Tests of the PyBullet half (issue 34): the authors' PyBullet rows of results/reference/
authors_curves.csv through the reference loader, their released PyBullet actors in our tasks
(scripts/analysis/authors_actors.py --suite pybullet), and what their logs show about their runs
(scripts/analysis/pybullet_logs.py)."""
import csv
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as scipy_stats

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import authors_actors  # noqa: E402
import pybullet_logs  # noqa: E402
import runs as rundirs  # noqa: E402

REF = ROOT / "results" / "reference" / "authors_curves.csv"
BULLET5 = ["AntBulletEnv-v0", "HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0", "ReacherBulletEnv-v0",
           "Walker2DBulletEnv-v0"]
THEIR_SEEDS = [123, 637, 666, 742, 4637]
# their column -> ours, written out here rather than taken from runs.REFERENCE_COLUMNS
THEIRS_TO_OURS = {"test_return": "test_return", "test_return_std": "test_return_std", "mean_q1": "qf_values",
                  "loss_q": "qf_loss", "loss_retro": "retro_loss", "log_pi": "log_pi", "ep_len": "ep_len",
                  "test_ep_len": "test_ep_len", "ep_return": "ep_return"}


@pytest.fixture(scope="module")
def csv_rows():
    """The reference file's rows, read with the csv module alone: {(algo, task, seed, epoch): row}."""
    with open(REF, newline="") as f:
        return {(r["algo"], r["task"], int(r["seed"]), int(r["epoch"])): r for r in csv.DictReader(f)}


@pytest.fixture(scope="module")
def reference():
    """Every run of the reference file through the loader, grouped: {(task, algo): [runs]}."""
    return rundirs.group_runs(rundirs.load_reference(REF))


def test_the_pybullet_rows_load_through_the_same_loader_as_the_dmc_rows(csv_rows, reference):
    runs = rundirs.load_reference(REF, envs=["*Bullet*"])
    groups = rundirs.group_runs(runs)
    assert sorted(groups) == sorted((t, a) for t in BULLET5 for a in ("sac", "sarc"))
    for rs in groups.values():
        assert [r.seed for r in rs] == THEIR_SEEDS
        for r in rs:
            assert list(r.steps) == [4000 * e for e in range(1, 501)]  # 500 epochs, 2M steps
    # the same columns as a DMC run of the same algorithm, loaded by the same call
    assert set(reference[("walker-stand", "sarc")][0].data) == set(groups[("HopperBulletEnv-v0", "sarc")][0].data)
    for algo, task, seed, epoch in [("sac", "HopperBulletEnv-v0", 123, 1), ("sarc", "ReacherBulletEnv-v0", 742, 25),
                                    ("sac", "AntBulletEnv-v0", 4637, 500), ("sarc", "walker-walk", 666, 10)]:
        row = csv_rows[(algo, task, seed, epoch)]
        run = next(r for r in reference[(task, algo)] if r.seed == seed)
        i = int(np.nonzero(run.steps == float(row["step"]))[0][0])
        assert i == epoch - 1
        for theirs, ours in THEIRS_TO_OURS.items():
            expected = float(row[theirs]) if row[theirs] else np.nan
            np.testing.assert_equal(run.column(ours)[i], expected, err_msg=f"{task} {algo} s{seed} {theirs}")
    # by hand from the file: HopperBulletEnv-v0 sac s123, epoch 1 (uniform random actions)
    row = csv_rows[("sac", "HopperBulletEnv-v0", 123, 1)]
    assert 11 < float(row["ep_len"]) < 13 and row["log_pi"] != ""
    assert np.isnan(reference[("walker-walk", "td3")][0].column("log_pi")).all()  # TD3 logs no log pi


def test_a_pybullet_actor_scores_its_logged_return_and_not_with_the_observation_scrambled(monkeypatch):
    """Their HopperBulletEnv-v0 SAC actor (seed 123) logged 2459.4 ± 7.7 over its 10 test episodes
    at 2M steps (SpinningUp's std, ddof 0: 8.1 as a sample std). Three deterministic episodes here
    score within 25 of that: with the same spread per episode, the difference of a 10-episode and a
    3-episode mean has a standard error of sqrt(8.1²/10 + 8.1²/3) = 5.4, and 25 is over 4 of those
    (measured: 2444.8, the episodes 2431.0 to 2459.1, env seed 0 + 123; their spread, std 14.1, is
    wider than the logged one, which puts 25 at 2.9 such errors). Fed its observation reversed it
    falls at once (the test can fail)."""
    row = next(r for r in authors_actors.read_index() if r["file"] == "HopperBulletEnv-v0__sac__s123.npz")
    assert row["obs_layout"] == "flat:15" and authors_actors.suite_of(row) == "pybullet"
    path = Path(authors_actors.ACTORS) / row["file"]
    seed = authors_actors.env_seed_of(row, 0)
    returns = authors_actors.evaluate(path, "HopperBulletEnv-v0", episodes=3, env_seed=seed, layout=row["obs_layout"])
    assert returns.shape == (3,)
    assert abs(returns.mean() - row["logged_test_return"]) < 25
    reverse = lambda env: (np.arange(env.observation_space.shape[0])[::-1].copy(), row["obs_layout"])  # noqa: E731
    monkeypatch.setattr(authors_actors, "their_order", reverse)
    scrambled = authors_actors.evaluate(path, "HopperBulletEnv-v0", episodes=1, env_seed=seed)
    assert scrambled.mean() < row["logged_test_return"] - 1000


def test_welch_from_their_logged_mean_and_std_equals_welch_on_the_episodes():
    """Their episodes are known only as a mean and a population std (ddof 0); Welch's test from
    those equals scipy's Welch's test on the episodes themselves."""
    rng = np.random.default_rng(0)
    theirs, ours = rng.normal(100.0, 5.0, 10), rng.normal(104.0, 8.0, 7)
    p = authors_actors.welch_from_summaries(theirs.mean(), theirs.std(), 10, ours)
    assert p == pytest.approx(scipy_stats.ttest_ind(ours, theirs, equal_var=False).pvalue, rel=1e-12)
    assert np.isnan(authors_actors.welch_from_summaries(5.0, 0.0, 10, np.full(3, 5.0)))


def test_pybullet_actor_tables_pair_the_seeds_and_count_the_actors_that_differ():
    """Two cells, 3 seeds each. Hopper SAC: ours − logged = 1, 2, 3 (paired t = 2 / (1 / sqrt(3)),
    p = 0.0742, as in the DMC table's test); every actor's episodes sit on its logged mean, so none
    differs. Reacher SARC: seed 2's episodes are 50 above a logged 10 ± 1: it alone differs."""
    rows, returns = [], {}
    spread = np.array([-1.0, 0.0, 1.0]) * np.sqrt(1.5)  # ddof-1 std 1.22
    for task, algo, logged, ours in (("HopperBulletEnv-v0", "sac", [100.0, 200.0, 300.0], [101.0, 202.0, 303.0]),
                                     ("ReacherBulletEnv-v0", "sarc", [10.0, 10.0, 10.0], [10.0, 10.0, 60.0])):
        for seed, (lg, m) in enumerate(zip(logged, ours)):
            f = f"{task}__{algo}__s{seed}.npz"
            rows.append(dict(task=task, algo=algo, seed=seed, file=f, logged_test_return=lg, logged_test_return_std=1.0,
                             obs_layout="flat:9"))
            returns[(f, "today")] = m + spread
    head, each = authors_actors.pybullet_tables(rows, returns, 3, 0)

    def cells(text, label):
        return [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith(label)]
    hopper, = cells(head, "| HopperBulletEnv-v0 | SAC |")
    assert hopper[3] == "200.0 ± 100.0" and hopper[4] == "202.0 ± 101.0"
    assert hopper[5] == "2.0 (0.074)" and hopper[7] == "0 / 3"
    reacher, = cells(head, "| ReacherBulletEnv-v0 | SARC |")
    assert reacher[7] == "1 / 3"
    per = cells(each, "| ReacherBulletEnv-v0 | SARC |")
    assert [r[2] for r in per] == ["0", "1", "2"] and per[2][5] == "50.0"
    p = scipy_stats.ttest_ind_from_stats(60.0, 1.5 ** 0.5, 3, 10.0, np.sqrt(10 / 9), 10, equal_var=False).pvalue
    assert per[2][6] == (f"{p:.1e}" if p < 0.001 else f"{p:.3f}")


def test_the_actors_script_refuses_a_mix_of_suites():
    with pytest.raises(SystemExit) as e:
        authors_actors.main(["--tasks", "walker-walk", "ReacherBulletEnv-v0", "--episodes", "1"])
    assert e.value.code == 2


def test_their_dmc_runs_share_one_stream_and_their_pybullet_runs_do_not(csv_rows, reference):
    """Epochs 1 and 2 are uniform random actions: their DMC runs of a task log one AverageEpRet
    (dmc2gym's seed 1), their PyBullet runs ten (old pybullet_envs seeds itself from the OS)."""
    table = pybullet_logs.streams_table(reference, [])
    for task in BULLET5 + ["walker-walk", "reacher-hard"]:
        values = {r["ep_return"] for (a, t, s, e), r in csv_rows.items() if t == task and e == 1}
        runs = {(a, s) for (a, t, s, e) in csv_rows if t == task}
        line = next(x for x in table.splitlines() if x.startswith(f"| {rundirs.env_label(task)} |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[1] == str(len(runs)) and cells[2] == str(len(values))
        assert cells[5] == ("a stream per run" if "Bullet" in task else "one stream")
    assert len({r["ep_return"] for (a, t, s, e), r in csv_rows.items() if t == "HopperBulletEnv-v0" and e == 1}) == 10


class _Stub:
    """An env whose episodes last 3000, 500, 2500, 3000, ... steps (the last one terminated, the
    others truncated), reward 1 per step; random actions from a seeded action space."""
    LENGTHS = (3000, 500, 2500)

    def __init__(self):
        import gymnasium as gym
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,))
        self.episode, self.t = -1, 0

    def reset(self, seed=None):
        self.episode, self.t = self.episode + 1, 0
        return np.zeros(1), {}

    def step(self, a):
        self.t += 1
        end = self.t == self.LENGTHS[self.episode % 3]
        return np.zeros(1), 1.0, end and self.episode % 3 == 2, end and self.episode % 3 != 2, {}

    def close(self):
        pass


def test_random_epochs_count_an_episode_in_the_epoch_it_ends_in(monkeypatch):
    """Episodes of 3000 and 500 steps end at steps 3000 and 3500 (epoch 1), the next of 2500 at
    6000 (epoch 2), the next runs past 8000: epoch 1's mean length 1750, epoch 2's 2500 (counted
    in the epoch they start in, epoch 1 would be 2000)."""
    import envs
    monkeypatch.setattr(envs, "make_env", lambda task, seed: _Stub())
    (len1, ret1), (len2, ret2) = pybullet_logs.random_epochs("Stub-v0", 0, max_ep_len=10 ** 6)
    assert (len1, ret1, len2, ret2) == (1750.0, 1750.0, 2500.0, 2500.0)
    # max_ep_len 1000 cuts the long ones: 1000, 500, 1000, 1000, 500 end by step 4000, then 1000 x 3, 500
    (len1, _), (len2, _) = pybullet_logs.random_epochs("Stub-v0", 0)
    assert (len1, len2) == (800.0, 875.0)


def test_early_epoch_tables_from_their_logs(csv_rows, reference):
    """The first-epochs table holds their mean episode lengths (by hand from the file: Hopper SAC,
    epoch 1), and the time-limit table marks Reacher alone, its 150-step limit stored as terminal
    by their loop: 4000 / 150 = 26.7 transitions per epoch."""
    theirs = {k: v for k, v in reference.items() if "Bullet" in k[0]}
    lengths, random_table, ends = pybullet_logs.early_tables(theirs, [], {}, 5, [])
    # ours with random actions beside theirs pooled over sac and sarc: Welch's p as scipy computes it
    random = {(t, s): [(12.0 + 0.1 * s, 20.0 + s), (12.0 - 0.1 * s, 20.0 - s)] for t in BULLET5 for s in range(3)}
    _, with_ours, _ = pybullet_logs.early_tables(theirs, [], random, 5, [0, 1, 2])
    pooled = [float(csv_rows[(a, "HopperBulletEnv-v0", s, 1)]["ep_len"]) for a in ("sac", "sarc") for s in THEIR_SEEDS]
    p = scipy_stats.ttest_ind([12.0, 12.1, 12.2], pooled, equal_var=False).pvalue
    line = next(x for x in with_ours.splitlines() if x.startswith("| HopperBulletEnv-v0 | 1 |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[3] == "12.1 ± 0.1 (3)" and cells[4] == (f"{p:.3f}" if p >= 0.001 else f"{p:.1e}")
    assert "adjusted by Holm for the 20 tests" in with_ours  # 5 tasks x 2 epochs x 2 metrics
    # Holm by hand over the 20 Welch tests, in the table's order: sorted, times (m - rank), running max
    raw = [scipy_stats.ttest_ind([random[(t, s)][e][k] for s in range(3)],
                                 [float(csv_rows[(a, t, s, e + 1)][metric]) for a in ("sac", "sarc") for s in THEIR_SEEDS],
                                 equal_var=False).pvalue
           for t in BULLET5 for e in range(2) for k, metric in enumerate(("ep_len", "ep_return"))]
    order, adjusted, running = np.argsort(raw), np.empty(20), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (20 - rank) * raw[i]))
        adjusted[i] = running
    shown = [c.strip() for x in with_ours.splitlines() if x.startswith("| ") and "BulletEnv" in x
             for c in np.array(x.strip("|").split("|"))[[5, 9]]]
    assert shown == [f"{a:.3f}" if a >= 0.001 else f"{a:.1e}" for a in adjusted]
    hopper = [float(csv_rows[("sac", "HopperBulletEnv-v0", s, 1)]["ep_len"]) for s in THEIR_SEEDS]
    line = next(x for x in lengths.splitlines() if x.startswith("| HopperBulletEnv-v0 | SAC | authors' | ep_len |"))
    assert line.split("|")[5].strip() == f"{np.mean(hopper):.1f} ± {np.std(hopper, ddof=1):.1f} (5)"
    assert "no runs yet" in lengths and "not run (--random-seeds)" in random_table
    rows = {x.split("|")[1].strip(): [c.strip() for c in x.strip("|").split("|")] for x in ends.splitlines()
            if x.startswith("| ") and "BulletEnv" in x}
    assert rows["ReacherBulletEnv-v0"][1] == "150" and rows["ReacherBulletEnv-v0"][4] == "terminal (done = 1)"
    assert rows["ReacherBulletEnv-v0"][6] == "26.7"
    assert all(rows[t][1] == "1000" and rows[t][6] == "0" for t in BULLET5 if t != "ReacherBulletEnv-v0")


def test_our_runs_episode_lengths_and_streams_beside_theirs(tmp_path, reference):
    """Where our progress.csv has ep_len and test_ep_len, the first-epochs table shows ours under
    theirs; the streams table counts the env streams our config.json files name (two runs of
    their own seed, two that share --env-seed 1)."""
    import json
    for seed, env_seed, lens in ((0, None, (12.0, 14.0)), (1, None, (13.0, 15.0)), (2, 1, (14.0, 16.0)),
                                 (3, 1, (15.0, 17.0))):
        d = tmp_path / f"HopperBulletEnv-v0__sac__s{seed}"
        d.mkdir()
        (d / "progress.csv").write_text("epoch,step,test_return,ep_len,test_ep_len\n"
                                        + "".join(f"{e},{4000 * e},1.0,{n},{40 + n}\n" for e, n in enumerate(lens, 1)))
        (d / "config.json").write_text(json.dumps({"algo": "sac", "args": {"seed": seed, "env_seed": env_seed}}))
    ours = pybullet_logs.load_ours([str(tmp_path), str(tmp_path / "none")])
    theirs = {k: v for k, v in reference.items() if "Bullet" in k[0]}
    lengths, _, _ = pybullet_logs.early_tables(theirs, ours, {}, 2, [])
    row = next(x for x in lengths.splitlines() if x.startswith("| HopperBulletEnv-v0 | SAC | ours | ep_len |"))
    assert [c.strip() for c in row.strip("|").split("|")][4:] == ["13.5 ± 1.3 (4)", "15.5 ± 1.3 (4)"]
    assert "| HopperBulletEnv-v0 | SAC | ours | test_ep_len | 53.5 ± 1.3 (4) |" in lengths
    assert pybullet_logs.ms([12.0]) == "12.0 (1)" and pybullet_logs.ms([]) == "–"  # no std from one run
    assert "no runs yet" not in lengths and "| HopperBulletEnv-v0 | SARC | ours |" not in lengths
    line = next(x for x in pybullet_logs.streams_table(reference, ours).splitlines()
                if x.startswith("| HopperBulletEnv-v0 |"))
    assert line.rstrip().endswith("| 3 streams in 4 runs |")
