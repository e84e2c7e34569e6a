"""scripts/bench.py: its progress.csv parsing, ratios and table, without running any training
(the measurements are stubbed), and one brief real contention measurement; `python
scripts/bench.py --quick` is the real thing. scripts/ab_update.py, briefly."""
import os
import re
import sys
import types

import numpy as np
import pytest
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts"))
import bench  # noqa: E402

ab_update = bench.ab_update  # scripts/ab_update.py
SAC_PY, SARC_PY = (os.path.join(bench.ROOT, f) for f in ("sac.py", "sarc.py"))


def rows(*pairs):
    return [{"epoch": str(i + 1), "step": str(s), "SPS": str(v), "time": str(10 * (i + 1))}
            for i, (s, v) in enumerate(pairs)]


def fake_compare(path_a, path_b, env_id, threads):  # stands in for ab_update.compare (sac.py, sarc.py)
    return {"a_ms": 5.0, "b_ms": 5.2, "ratio": 1.04, "q1": 1.01, "q3": 1.06}


def test_steady_sps_skips_early_epochs_and_weights_by_time():
    r = rows((1000, 9999.0), (2000, 50.0), (3000, 100.0), (4000, 200.0))
    # epochs starting at >= 2000: 1000 steps at 100/s (10 s) + 1000 at 200/s (5 s) = 2000 / 15
    assert bench.steady_sps(r, 2000) == pytest.approx(2000 / 15)
    assert bench.steady_sps(r, 0) == pytest.approx(4000 / (0.1 + 20 + 10 + 5))
    with pytest.raises(ValueError):
        bench.steady_sps(r, 4000)


def test_eval_overhead_from_time_and_sps_columns():
    # epochs of 1000 steps at 100 steps/s (10 s); the evaluations before epochs 2 and 3 took 1 s and 3 s
    r = [{"step": "1000", "SPS": "100", "time": "12"}, {"step": "2000", "SPS": "100", "time": "23"},
         {"step": "3000", "SPS": "50", "time": "46"}]
    assert bench.eval_overhead(r) == pytest.approx((1 + 3) / (10 + 20))
    with pytest.raises(ValueError):
        bench.eval_overhead(r[:1])


def test_ratios():
    assert bench.paired_ratio([2.0, 3.0, 10.0], [1.0, 1.0, 1.0]) == 3.0
    assert bench.paired_ratio([2.0, None], [1.0, 4.0]) == 2.0
    assert bench.paired_ratio([None], [1.0]) is None
    assert bench.median([None, 1.0, 3.0]) == 2.0


def test_repeat_order_rotates_and_alternates_neighbours():
    algos = ["sac", "sarc", "td3", "ddpg", "sb3_sac", "sb3_td3"]
    orders = [bench.repeat_order(algos, r) for r in range(4)]
    assert orders == [algos, ["sarc", "sac", "sb3_td3", "sb3_sac", "ddpg", "td3"],
                      ["sb3_sac", "sb3_td3", "sac", "sarc", "td3", "ddpg"], algos[::-1]]
    assert all(sorted(o) == sorted(algos) for o in orders)
    assert [bench.repeat_order(["sac", "sarc"], r) for r in range(3)] == [["sac", "sarc"], ["sarc", "sac"], ["sac", "sarc"]]


def test_step_budget():
    cfg = bench.parse_args([])
    assert (cfg.first_measured, cfg.total_steps, cfg.steps_per_epoch) == (2000, 4000, 1000)
    q = bench.parse_args(["--quick"])
    assert (q.repeats, q.first_measured, q.total_steps, q.no_eval) == (1, 1500, 2000, True)


def test_table_from_stubbed_measurements(monkeypatch, capsys):
    speeds = {"sac": 300.0, "sarc": 290.0, "td3": 400.0, "ddpg": 420.0, "sb3_sac": 100.0, "sb3_td3": 160.0}

    def fake_ours(algo, seed, cfg, tmp, extra=(), steps_per_epoch=None, eval_episodes=0, eval_process=True):
        if steps_per_epoch == 4000:  # evaluation overhead: 20 s epochs, 0.4 s (child) or 2.4 s (in process) evaluations
            ev = 0.4 if eval_process else 2.4
            return [{"step": str(4000 * k), "SPS": "200", "time": str(20 * k + ev * (k - 1))} for k in (1, 2, 3)], 0.0
        s = speeds[algo] * (1 + 0.01 * seed)
        return rows((1000, 1e4), (2000, s), (3000, s), (4000, s)), 0.0

    def fake_sb3(algo, seed, cfg):
        return speeds[algo] * (1 + 0.01 * seed), 0.0

    monkeypatch.setitem(sys.modules, "stable_baselines3", types.ModuleType("stable_baselines3"))  # not needed
    monkeypatch.setattr(bench, "run_ours", fake_ours)
    monkeypatch.setattr(bench, "run_sb3", fake_sb3)
    monkeypatch.setattr(bench, "contention", lambda env_id: {1: (5.0, 1.07), 2: (4.25, 8.6)})
    monkeypatch.setattr(ab_update, "compare", fake_compare)
    monkeypatch.setattr(bench, "sb3_step_ratio", lambda algo, env_id, threads: (
        {"a_ms": 5.0, "b_ms": 7.5, "ratio": 1.5, "q1": 1.45, "q3": 1.55} if algo == "sb3_sac" else
        {"a_ms": 3.0, "b_ms": 4.2, "ratio": 1.4, "q1": 1.3, "q3": 1.45}))
    monkeypatch.setattr(bench.os, "cpu_count", lambda: 2)
    assert bench.main(["--repeats", "2"]) == 0
    out = capsys.readouterr().out
    assert "sac.py / SB3 SAC   3.000" in out
    assert "td3.py / SB3 TD3   2.500" in out
    assert "sarc.py / sac.py   0.967" in out
    assert re.search(r"test episodes in a child process \(default\) +\+2.0% +\(training meanwhile: 200.0 steps/s\)", out)
    assert re.search(r"test episodes in process \(--no-eval-process\) +\+12.0%", out)
    assert "sarc.py / sac.py gradient-step time, in one process, interleaved (scripts/ab_update.py): 1.040 " \
        "(quartiles 1.010-1.060; 5.20 against 5.00 ms)" in out
    assert re.search(r"SB3 SAC / sac.py time +1.500 \(quartiles 1.450-1.550; 7.50 against 5.00 ms\)", out)
    assert re.search(r"SB3 TD3 / td3.py time +1.400 \(quartiles 1.300-1.450; 4.20 against 3.00 ms\)", out)
    assert re.search(r"trainer 1 thread \(default with the child\) +x1.07 +\(child idle: 5.00 ms", out)
    assert re.search(r"trainer 2 threads \(one per core\) +x8.60 +\(child idle: 4.25 ms", out)


def test_contention_measures_each_trainer_thread_count():
    """The real measurement, briefly: a child process runs test episodes on request while the
    trainer times gradient steps, for (cores - 1) and one thread per core."""
    threads = torch.get_num_threads()
    result = bench.contention("Pendulum-v1", rounds=1, window=0.4)
    cores = os.cpu_count() or 1
    assert set(result) == {max(1, cores - 1), cores}
    assert all(ms > 0 and ratio > 0 for ms, ratio in result.values())
    assert torch.get_num_threads() == threads  # put back


def test_sb3_buffer_holds_our_transitions_in_its_action_convention():
    """The in-process SB3 comparison trains SB3 on our random-action transitions: the same rows,
    actions rescaled from Pendulum's [-2, 2] to SB3's [-1, 1]."""
    sys.path.insert(0, bench.ROOT)
    import envs
    import sac
    env = envs.make_env("Pendulum-v1", 0)
    rb, dims = ab_update.random_buffer(sac, env, size=40)
    model = bench.sb3_model("sb3_sac", env, 0, buffer_size=40)
    bench.fill_sb3_buffer(model, rb)
    o, a, r, o2, d = (x.numpy() for x in rb.data[:40].split(rb.dims, dim=1))
    sb = model.replay_buffer
    assert sb.full and sb.pos == 0
    np.testing.assert_array_equal(sb.observations[:, 0], o)
    np.testing.assert_array_equal(sb.next_observations[:, 0], o2)
    np.testing.assert_allclose(sb.actions[:, 0], a / 2, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(sb.rewards, r)
    np.testing.assert_array_equal(sb.dones, d)
    assert np.abs(a).max() > 1  # the rescaling was exercised


def test_sb3_step_ratio_times_both_and_restores_threads():
    """The real measurement, briefly (Pendulum, 2 pairs of 3 gradient steps each)."""
    threads = torch.get_num_threads()
    r = bench.sb3_step_ratio("sb3_td3", "Pendulum-v1", 1, blocks=2, block=3)
    assert r["a_ms"] > 0 and r["b_ms"] > 0 and r["q1"] <= r["ratio"] <= r["q3"]
    assert torch.get_num_threads() == threads


def test_baseline_checkout_is_interleaved_and_compared(monkeypatch, capsys, tmp_path):
    for name in ("sac.py", "sarc.py"):  # the baseline checkout has two of the scripts
        (tmp_path / name).write_text("")
    calls = []

    def fake_ours(algo, seed, cfg, tmp, extra=(), steps_per_epoch=None, eval_episodes=0, eval_process=True):
        calls.append(algo)
        s = 100.0 if algo.startswith("base:") else 150.0
        return rows((1000, 1e4), (2000, s), (3000, s), (4000, s)), 0.0

    monkeypatch.setattr(bench, "run_ours", fake_ours)
    monkeypatch.setattr(ab_update, "compare", fake_compare)
    assert bench.main(["--repeats", "1", "--no-eval", "--algos", "sac", "sarc", "td3", "--baseline", str(tmp_path)]) == 0
    assert calls == ["sac", "base:sac", "sarc", "base:sarc", "td3"]
    out = capsys.readouterr().out
    assert re.search(r"sarc.py \(base\) +100.0", out) and "sac.py / base      1.500" in out
    assert "td3.py / base" not in out


def test_ab_update_times_two_algorithm_files(capsys):
    r = ab_update.main([SAC_PY, SARC_PY, "--env", "Pendulum-v1",
                        "--blocks", "3", "--block", "4", "--batch-size", "16"])
    assert r["a_ms"] > 0 and r["b_ms"] > 0 and r["q1"] <= r["ratio"] <= r["q3"]
    assert re.search(r"B/A \d\.\d{3} \(quartiles .*3 pairs of 4 steps, Pendulum-v1, batch 16", capsys.readouterr().out)


def test_ab_update_gives_each_agent_its_own_flags(capsys):
    (a, b), batches = ab_update.agents_and_batches(SAC_PY, SAC_PY, "Pendulum-v1", 3, 16, b_args=["--hidden-sizes", "8"])
    assert [tuple(w.shape) for w in a.qf.weights] == [(2, 4, 256), (2, 256, 256), (2, 256, 1)]
    assert [tuple(w.shape) for w in b.qf.weights] == [(2, 4, 8), (2, 8, 1)]
    assert a.args.hidden_sizes == [256, 256] and b.args.hidden_sizes == [8] and a.args.batch_size == 16
    assert len(batches) == 3 and [tuple(x.shape) for x in batches[0]] == [(16, 3), (16, 1), (16,), (16, 3), (16,)]
    ab_update.main([SAC_PY, SAC_PY, "--env", "Pendulum-v1", "--blocks", "2", "--block", "2", "--batch-size", "16",
                    "--b-args=--hidden-sizes 8"])
    assert re.search(r"^A \S*sac.py: .* B \S*sac.py --hidden-sizes 8: .*, 1 thread\(s\), cpu\)$", capsys.readouterr().out)


@pytest.mark.skipif(torch.cuda.is_available(), reason="tests the refusal where there is no GPU")
def test_ab_update_refuses_cuda_without_a_gpu():
    with pytest.raises(SystemExit, match="--device cuda: no CUDA device here"):
        ab_update.main([SAC_PY, SAC_PY, "--env", "Pendulum-v1", "--device", "cuda"])


def test_interleave_alternates_blocks_after_one_warm_up_each():
    calls = []
    steps = [lambda j: calls.append(("A", j)), lambda j: calls.append(("B", j))]
    r = ab_update.interleave(steps, blocks=3, block=2, sync=lambda: calls.append(("sync", None)))
    blocks = [name for name, _ in calls if name != "sync"][::2]  # one entry per block
    assert blocks == ["A", "B", "A", "B", "B", "A", "A", "B"]  # warm-up A B, then A B, B A, A B
    assert calls[:3] == [("A", 0), ("A", 1), ("sync", None)] and len(calls) == 8 * 3  # a sync ends each block
    assert [j for name, j in calls if name != "sync"] == [0, 1] * 8
    assert r["a_ms"] >= 0 and r["q1"] <= r["ratio"] <= r["q3"]


def test_ab_update_refuses_a_file_without_agent(tmp_path):
    (tmp_path / "notes.py").write_text("x = 1\n")
    with pytest.raises(SystemExit, match="defines no Agent"):
        ab_update.main([str(tmp_path / "notes.py"), str(tmp_path / "notes.py"), "--env", "Pendulum-v1"])
    with pytest.raises(SystemExit, match="no such file"):
        ab_update.main([str(tmp_path / "missing.py"), str(tmp_path / "notes.py"), "--env", "Pendulum-v1"])


def test_timing_settings_put_threads_and_subnormal_flushing_back_even_after_an_error():
    threads, flushing = torch.get_num_threads(), torch.tensor(1e-40).item() == 0.0  # as the test found it
    torch.set_flush_denormal(False)
    with pytest.raises(RuntimeError):
        with ab_update.timing_settings(3):
            assert torch.get_num_threads() == 3
            assert torch.tensor(1e-40).item() == 0.0  # subnormal flushed
            raise RuntimeError
    assert torch.get_num_threads() == threads and torch.tensor(1e-40).item() != 0.0
    torch.set_flush_denormal(flushing)
