"""Tests of the reproduction tooling (issue 21): the authors' released actors evaluated in our
tasks (scripts/authors_actors.py) and the scoreboard against their curves (scripts/board.py)."""
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import authors_actors  # noqa: E402
import envs  # noqa: E402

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
        shas.setdefault(c["versions"]["git_commit"], path)
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    found = subprocess.run(["git", "cat-file", "--batch-check"], cwd=ROOT, capture_output=True, text=True,
                           input="".join(f"{sha}^{{commit}}\n" for sha in shas)).stdout.splitlines()
    missing = [str(shas[line.split()[0].removesuffix("^{commit}")]) for line in found if line.endswith("missing")]
    assert not missing, f"config.json naming a commit not in this history: {missing}"
