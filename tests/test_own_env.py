"""Your own environment: `--env module:EnvName-v0` imports the module (which registers the id), then
makes the id, as gymnasium.make does, in the four scripts and the sweep. tests/tiny_env.py is such
a module: Tiny-v0, a 2-D point task whose registration limits episodes to 50 steps."""
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import ddpg
import sac
import sarc
import td3
from helpers import ROOT, TINY, read_progress, run_dir, run_script, tensorboard_scalars

TINY_ENV = "tests.tiny_env:Tiny-v0"
LIMIT = 50  # Tiny-v0's max_episode_steps; TINY's --max-ep-len is 100, so only the registration ends episodes at 50
BOUND = 2 * 2 ** 0.5  # |reward| = distance from the origin, at most that of a corner of [-2, 2]^2


def test_sac_trains_on_an_env_from_a_module_as_a_user_runs_it(tmp_path):
    run_script("sac.py", tmp_path, "--env", TINY_ENV, *TINY)
    path = run_dir(tmp_path, TINY_ENV, "sac")
    rows = read_progress(path)
    assert [r["step"] for r in rows] == [200, 400]
    # one test episode of at most 50 steps of reward in [-BOUND, 0]
    assert all(-LIMIT * BOUND <= r["test_return"] <= 0 for r in rows)
    tb = tensorboard_scalars(path)
    lengths = [v for _, v in tb["charts/episodic_length"]]
    assert len(lengths) >= 400 // LIMIT - 1 and max(lengths) == LIMIT  # the registration's time limit ends them
    # progress.csv's ep_return, ep_len: the means over the training episodes that ended in the epoch
    for row, (lo, hi) in zip(rows, [(0, 200), (200, 400)]):
        for col, tag in [("ep_len", "charts/episodic_length"), ("ep_return", "charts/episodic_return")]:
            ended = [v for s, v in tb[tag] if lo < s <= hi]
            assert row[col] == pytest.approx(sum(ended) / len(ended), rel=1e-5), (row["step"], col)
        assert 1 <= row["test_ep_len"] <= LIMIT


@pytest.mark.parametrize("module", [sac, sarc, td3, ddpg], ids=lambda m: m.__name__)
def test_every_script_trains_on_an_env_from_a_module(tmp_path, module):
    """The run trained on Tiny-v0 itself: gradient steps were taken (a finite critic loss, an actor
    that moved from its seeded start), the training episodes logged are the env's (at most 50
    steps, rewards in [-BOUND, 0] a step), and the test episode ran in the same env."""
    module.main(["--logdir", str(tmp_path), "--env", TINY_ENV, *TINY, "--total-steps", "200"])
    path = run_dir(tmp_path, TINY_ENV, module.__name__)
    rows = read_progress(path)
    assert [r["step"] for r in rows] == [200] and -LIMIT * BOUND <= rows[0]["test_return"] <= 0
    assert rows[0]["qf_loss"] is not None and 0 < rows[0]["qf_loss"] < float("inf")
    assert 1 <= rows[0]["ep_len"] <= LIMIT and -rows[0]["ep_len"] * BOUND <= rows[0]["ep_return"] <= 0
    assert 1 <= rows[0]["test_ep_len"] <= LIMIT
    final = torch.load(os.path.join(path, "final_model.pt"), weights_only=False)["actor"]
    torch.manual_seed(0)  # the run's seed: its actor as built before training
    start = module.Agent(2, 2, -np.ones(2, np.float32), np.ones(2, np.float32), module.parse_args([]),
                         torch.device("cpu")).actor.state_dict()
    assert start.keys() == final.keys() and any(not torch.equal(start[k], final[k]) for k in start)


@pytest.mark.parametrize("env,named", [
    ("tests.no_such_module:Tiny-v0", "cannot import module 'tests.no_such_module' (ModuleNotFoundError"),
    ("tests.tiny_env:Tiny-v9", "module 'tests.tiny_env' was imported, but no environment 'Tiny-v9' is registered. "
                               "Closest registered ids: Tiny-v0"),
])
def test_bad_module_or_id_is_one_line_exit_2(tmp_path, env, named):
    p = run_script("sac.py", tmp_path, "--env", env, *TINY, check=False)
    assert p.returncode == 2 and p.stderr.startswith(f"sac.py: --env {env}: {named}"), p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not os.path.exists(run_dir(tmp_path, env, "sac"))


def test_sweep_runs_an_env_from_a_module(tmp_path):
    # the interpreter running the tests runs the scripts, whatever `python` on PATH is
    p = subprocess.run(["bash", os.path.join(ROOT, "scripts", "sweep.sh"), "--algos", "sac", "--envs", TINY_ENV,
                        "--seeds", "0", "--jobs", "1", "--logdir", str(tmp_path), "--", *TINY, "--total-steps", "200"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300, env=dict(os.environ, PYTHON=sys.executable))
    assert p.returncode == 0 and "1 runs: 1 done" in p.stdout, p.stdout + p.stderr
    assert [r["step"] for r in read_progress(run_dir(tmp_path, TINY_ENV, "sac"))] == [200]


REACH_ENV = "tests.tiny_env:TinyReach-v0"  # terminates within 0.3 of the origin: both ends occur


CASES = [(m, [], False) for m in (sac, sarc, td3, ddpg)]                         # bootstrapped through the limit
CASES += [(m, ["--time-limit-done"], True) for m in (sac, sarc, td3, ddpg)]     # the authors' loop: old gym's done
CASES += [(sarc, ["--time-limit-done", "--max-ep-len", "50"], False)]           # at max_ep_len SpinningUp ignores it


@pytest.mark.parametrize("module,flags,done_at_limit", CASES,
                         ids=[f"{m.__name__}-{'-'.join(f) or 'default'}" for m, f, _ in CASES])
def test_time_limit_done_stores_the_registrations_limit_as_done(tmp_path, module, flags, done_at_limit):
    """TinyReach-v0's 50-step limit ends episodes before --max-ep-len 100, and reaching the origin
    ends others sooner: a termination is stored as done always, the limit only with
    --time-limit-done. The replay buffer's d column against the episode lengths TensorBoard logged."""
    module.main(["--logdir", str(tmp_path), "--env", REACH_ENV, *TINY, "--keep-checkpoint", *flags])
    path = run_dir(tmp_path, REACH_ENV, module.__name__)
    d = torch.load(os.path.join(path, "checkpoint.pt"), weights_only=False)["buffer"]["data"][:, -1]
    lengths = [int(v) for _, v in tensorboard_scalars(path)["charts/episodic_length"]]
    limit_len = 50 if "--max-ep-len" in flags else LIMIT
    assert limit_len in lengths and any(n < limit_len for n in lengths)  # both kinds of end occur
    expected = torch.zeros_like(d)
    end = -1
    for n in lengths:  # the last transition of each episode: done if it terminated, or at the limit with the flag
        end += n
        expected[end] = float(n < LIMIT or done_at_limit)
    assert torch.equal(d, expected)
