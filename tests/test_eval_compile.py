"""The speed paths change how the arithmetic runs, not its results: evaluation in a child process
(--eval-process, the default), the training process's thread count (--threads) and torch.compile
(--compile)."""
import copy
import json
import os

import numpy as np
import pytest
import torch

import ddpg
import runlib
import sac
import sarc
import td3
from helpers import TINY, random_batch, read_progress, run_dir, run_script

MODULES = {"sac.py": sac, "sarc.py": sarc, "td3.py": td3, "ddpg.py": ddpg}


@pytest.mark.parametrize("script", list(MODULES))
def test_evaluation_in_a_child_process_gives_the_same_rows(tmp_path, script):
    flags = [f for f in TINY if f != "--no-eval-process"] + ["--env", "Pendulum-v1", "--eval-episodes", "2"]
    run_script(script, tmp_path, *flags, "--exp-name", "child")
    run_script(script, tmp_path, *flags, "--no-eval-process", "--exp-name", "inline")
    child, inline = (read_progress(run_dir(tmp_path, "Pendulum-v1", n)) for n in ("child", "inline"))
    assert len(child) == 2 and "test_return" in child[0] and "q_error" in child[1]
    assert child == inline
    assert child[0]["test_return"] != child[1]["test_return"]  # two different snapshots were evaluated


def test_a_dead_evaluation_process_is_a_clear_error():
    args = sac.parse_args(["--env", "Pendulum-v1", "--eval-episodes", "1", "--max-ep-len", "20"])
    agent = sac.Agent(3, 1, -2 * np.ones(1), 2 * np.ones(1), args, torch.device("cpu"))
    evaluator = runlib.Evaluator(args, sac.Agent, (3, 1, -2 * np.ones(1), 2 * np.ones(1)))
    try:
        assert evaluator.submit(agent, {"epoch": 1, "step": 20}) == []  # in flight
        (row, evals), = evaluator.submit(agent, {"epoch": 2, "step": 40})
        assert row["epoch"] == 1 and set(evals) >= {"test_return", "q_error"}
        evaluator.proc.kill()
        evaluator.proc.join()
        # the child may have sent epoch 2's result before it died (a busy machine): then the
        # error comes with the next snapshot sent or result awaited
        with pytest.raises(runlib.RunError, match="the evaluation process exited") as e:
            evaluator.flush()
            evaluator.submit(agent, {"epoch": 3, "step": 60})
            evaluator.flush()
        assert e.value.code == runlib.EXIT_EVAL_FAILED == 1
    finally:
        evaluator.close()


@pytest.mark.parametrize("module", list(MODULES.values()))
def test_training_threads_leave_a_core_to_the_evaluation_child(monkeypatch, module):
    """--threads 0: PyTorch's default count, one less while test episodes run in a child process,
    unless OMP_NUM_THREADS / MKL_NUM_THREADS set the count; --threads N is N."""
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    monkeypatch.setattr(runlib, "TORCH_THREADS", 4)
    threads = lambda *flags: runlib.train_threads(module.parse_args(list(flags)))  # noqa: E731
    assert threads() == 3
    assert threads("--no-eval-process") == threads("--eval-episodes", "0") == 4
    assert threads("--threads", "2") == threads("--threads", "2", "--no-eval-process") == 2
    monkeypatch.setattr(runlib, "TORCH_THREADS", 1)
    assert threads() == 1  # never 0
    monkeypatch.setattr(runlib, "TORCH_THREADS", 4)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        with monkeypatch.context() as m:
            m.setenv(var, "3")
            assert threads() == torch.get_num_threads()  # what PyTorch made of the variable


def test_threads_flag_reaches_torch(tmp_path):
    # No gradient step (update_after = total_steps): two threads on a busy 2-core machine are slow,
    # and what is checked is the setting, not its speed.
    run_script("sac.py", tmp_path, *TINY, "--env", "Pendulum-v1", "--total-steps", "200", "--update-after", "200",
               "--eval-episodes", "0", "--threads", "2")
    with open(os.path.join(run_dir(tmp_path, "Pendulum-v1", "sac"), "config.json")) as f:
        config = json.load(f)
    assert config["torch_threads"] == 2 and config["args"]["threads"] == 2


@pytest.mark.parametrize("module,flag", [(sarc, "--compile"), (td3, "--compile"), (sac, "--cudagraphs"),
                                         (ddpg, "--cudagraphs")])
def test_compiled_update_equals_eager_update(module, flag):
    """--compile on CPU (inductor): the same parameters after a few gradient steps, to float
    rounding; fallback_random makes it draw the same noise. --cudagraphs' update path (mode
    reduce-overhead, a step mark per update, logged values copied) runs here too: train() allows
    it only on CUDA, but on a CPU agent inductor compiles the same losses without graphs."""
    agents = []
    for flags in ([], [flag]):
        torch.manual_seed(0)
        args = module.parse_args(["--batch-size", "16", *flags])
        agents.append(module.Agent(5, 2, -np.ones(2), np.ones(2), args, torch.device("cpu")))
    eager, compiled = agents
    start = copy.deepcopy(eager.actor)
    for step in range(4):
        for agent in agents:
            torch.manual_seed(step)
            agent.update(random_batch(step, 5, 2, 16), step)
    for a, b in [(eager.actor, compiled.actor), (eager.qf, compiled.qf), (eager.qf_targ, compiled.qf_targ)]:
        for p, q in zip(a.parameters(), b.parameters()):
            torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-4)
    moved = max((p - q).abs().max().item() for p, q in zip(eager.actor.parameters(), start.parameters()))
    assert moved > 1e-3  # the steps did change the actor


def test_epoch_line_gives_the_epochs_own_rate_and_the_eta_from_the_step_reached(monkeypatch, capsys):
    # Epoch 1's evaluation comes in during epoch 2: its line is printed at step 8000, 40 s in.
    clock = [1000.0]
    monkeypatch.setattr(runlib.time, "time", lambda: clock[0])
    lines = []
    for total in (20_000, 2_000_000):
        progress = runlib.Progress(total, 0)
        for t in (4000, 8000):
            clock[0] += 20
            progress.step(t)
        progress.epoch(1, 4000, {"epoch": 1, "step": 4000, "test_return": 12.34, "SPS": 250.0})
        lines += capsys.readouterr().out.splitlines()
    # 200 steps/s so far: 12,000 steps left = 60 s = 1 min; 1,992,000 steps = 9960 s = 166 min
    assert lines == ["epoch 1  step 4000/20000  test_return 12.3  250 steps/s  ETA 0h01m",
                     "epoch 1  step 4000/2000000  test_return 12.3  250 steps/s  ETA 2h46m"]


@pytest.mark.parametrize("script,process", [(s, "--no-eval-process") for s in MODULES] + [("sarc.py", "--eval-process")])
def test_evaluating_less_often_leaves_training_bit_for_bit(tmp_path, script, process):
    """--eval-every: the same losses, statistics and final weights as evaluating every epoch; the
    rows of the skipped epochs are kept, in order, with empty test columns, and the last epoch is
    evaluated."""
    flags = [f for f in TINY if f != "--no-eval-process"] + [process, "--env", "Pendulum-v1", "--total-steps", "600"]
    run_script(script, tmp_path, *flags, "--exp-name", "every")
    run_script(script, tmp_path, *flags, "--eval-every", "400", "--exp-name", "less")
    every, less = (read_progress(run_dir(tmp_path, "Pendulum-v1", n)) for n in ("every", "less"))
    test_cols = {"test_return", "test_return_std", "test_ep_len", "q_error", "q_s0a0", "mc_return"}
    assert [r["step"] for r in less] == [r["step"] for r in every] == [200, 400, 600]
    for a, b in zip(every, less):
        assert {k: v for k, v in a.items() if k not in test_cols} == {k: v for k, v in b.items() if k not in test_cols}
    tested = [r["step"] for r in less if r.get("test_return") is not None]
    assert tested == [400, 600]  # every 400 steps, and the last epoch (the first's row waited behind none)
    models = [torch.load(os.path.join(run_dir(tmp_path, "Pendulum-v1", n), "final_model.pt"), weights_only=False)
              for n in ("every", "less")]
    for net in ("actor", "qf"):
        for k, v in models[0][net].items():
            assert torch.equal(v, models[1][net][k]), (net, k)


def test_eval_every_must_fall_on_an_epoch_end(tmp_path):
    p = run_script("sac.py", tmp_path, *TINY, "--env", "Pendulum-v1", "--eval-every", "300", check=False)
    assert p.returncode == 2 and "--eval-every 300 must be a multiple of --steps-per-epoch 200" in p.stderr
    assert not os.path.exists(run_dir(tmp_path, "Pendulum-v1", "sac"))
