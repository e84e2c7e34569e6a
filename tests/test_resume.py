"""Crash-safe runs: exact --resume after kill -9 or SIGTERM, corrupt checkpoints, bad input."""
import errno
import os
import shutil
import signal
import subprocess
import time

import pytest
import torch

import kill_anywhere as ka
import runlib
import sac
import sarc
from helpers import ROOT, read_progress, run_dir, run_script, script_cmd

ENV = "walker-stand"
# Checkpoints every 200 steps while a 1000-step DMC episode is in flight: resuming must replay it.
ARGS = ["--env", ENV, "--total-steps", "800", "--steps-per-epoch", "200", "--start-steps", "100",
        "--update-after", "100", "--update-every", "50", "--eval-episodes", "1", "--batch-size", "32",
        "--checkpoint-every", "200"]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """The uninterrupted reference run."""
    logdir = tmp_path_factory.mktemp("full")
    run_script("sarc.py", logdir, *ARGS)
    return read_progress(run_dir(logdir, ENV, "sarc"))


def start(logdir, *extra):
    return subprocess.Popen(script_cmd("sarc.py", logdir, *ARGS, *extra), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(path, proc, timeout=300):
    t0 = time.time()
    while not os.path.exists(path):
        assert proc.poll() is None, "the run ended before the file appeared"
        assert time.time() - t0 < timeout
        time.sleep(0.05)


def test_kill_9_after_second_checkpoint_then_resume_equals_uninterrupted(tmp_path, full_run):
    proc = start(tmp_path)
    path = run_dir(tmp_path, ENV, "sarc")
    wait_for(os.path.join(path, "checkpoint.prev.pt"), proc)  # the second checkpoint replaced the first
    proc.kill()
    assert proc.wait() == -signal.SIGKILL
    # the pipes reach EOF once the evaluation child, which inherited them, has exited as well
    _, err = proc.communicate(timeout=60)
    assert "Traceback" not in err, err
    assert not os.path.exists(os.path.join(path, "final_model.pt"))
    p = run_script("sarc.py", tmp_path, *ARGS, "--resume")
    assert "resumed" in p.stdout
    assert read_progress(path) == full_run


def test_sigterm_checkpoints_exits_75_and_resumes_exactly(tmp_path, full_run):
    proc = start(tmp_path)
    path = run_dir(tmp_path, ENV, "sarc")
    wait_for(os.path.join(path, "checkpoint.pt"), proc)
    time.sleep(0.5)  # stop in the middle of an epoch and of an episode
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == runlib.EXIT_INTERRUPTED, err
    assert "SIGTERM" in err and "--resume" in err and "Traceback" not in err
    stopped_at = runlib.safe_load(os.path.join(path, "checkpoint.pt"))["t"]
    assert 200 <= stopped_at < 800
    run_script("sarc.py", tmp_path, *ARGS, "--resume")
    assert read_progress(path) == full_run


# Short Pendulum runs whose evaluation is not under test: in this process (no child to start).
FINISHED_ARGS = ["--env", "Pendulum-v1", "--total-steps", "400", "--steps-per-epoch", "200", "--start-steps", "100",
                 "--update-after", "100", "--eval-episodes", "1", "--checkpoint-every", "200", "--batch-size", "16",
                 "--no-eval-process"]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A short completed run kept extendable (--keep-checkpoint: it keeps only checkpoint.pt)."""
    logdir = tmp_path_factory.mktemp("finished")
    run_script("sarc.py", logdir, *FINISHED_ARGS, "--keep-checkpoint")
    path = run_dir(logdir, "Pendulum-v1", "sarc")
    assert sorted(f for f in os.listdir(path) if f.startswith("checkpoint")) == ["checkpoint.pt"]
    return logdir


@pytest.fixture
def finished(finished_run, tmp_path):
    """This test's own copy of finished_run: (logdir, run directory, the run's flags)."""
    logdir = tmp_path / "runs"
    shutil.copytree(finished_run, logdir)
    return logdir, run_dir(logdir, "Pendulum-v1", "sarc"), [*FINISHED_ARGS, "--keep-checkpoint"]


def test_truncated_checkpoint_falls_back_to_previous(finished):
    logdir, path, args = finished
    ckpt = os.path.join(path, "checkpoint.pt")
    shutil.copy(ckpt, os.path.join(path, "checkpoint.prev.pt"))
    with open(ckpt, "r+b") as f:
        f.truncate(os.path.getsize(ckpt) // 2)
    p = run_script("sarc.py", logdir, *args, "--resume", "--total-steps", "600")  # extend the run
    assert "checkpoint.pt is unreadable" in p.stderr and "checkpoint.prev.pt (step 400)" in p.stderr
    assert "resumed" in p.stdout
    assert [r["step"] for r in read_progress(path)] == [200, 400, 600]
    assert runlib.safe_load(ckpt)["t"] == 600


def test_all_checkpoints_corrupt_is_refused(finished):
    logdir, path, args = finished
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        with open(os.path.join(path, name), "wb") as f:
            f.write(b"garbage")
    p = run_script("sarc.py", logdir, *args, "--resume", check=False)
    assert p.returncode == 2 and "no usable checkpoint" in p.stderr and "Traceback" not in p.stderr
    assert "checkpoint.pt is unreadable" in p.stderr and "move that directory aside" in p.stderr


def test_resume_with_mismatched_flags_or_algorithm_is_refused(finished):
    logdir, path, args = finished
    before = open(os.path.join(path, "progress.csv")).read()
    p = run_script("sarc.py", logdir, *args, "--resume", "--kappa", "1", check=False)
    assert p.returncode == 2 and "--kappa 2.0 (checkpoint) vs 1.0" in p.stderr
    p = run_script("sac.py", logdir, *args, "--resume", "--exp-name", "sarc", check=False)
    assert p.returncode == 2 and "written by sarc.py" in p.stderr
    assert open(os.path.join(path, "progress.csv")).read() == before


BAD_INPUT = [
    (["--env", "walker-wlak"], "unknown environment 'walker-wlak'. Closest names: walker-walk"),
    (["--total-steps", "0"], "--total-steps: must be > 0"),
    (["--steps-per-epoch", "-5"], "--steps-per-epoch: must be > 0"),
    (["--batch-size", "0"], "--batch-size: must be > 0"),
    (["--buffer-size", "-1"], "--buffer-size: must be > 0"),
    (["--kappa", "-0.5"], "--kappa: must be >= 0"),
    (["--gamma", "1.5"], "--gamma: must be in [0, 1]"),
    (["--batch-size", "many"], "expected int, got 'many'"),
    (["--update-every", "5", "--policy-delay", "2"], "--update-every must be a multiple of --policy-delay"),
    (["--alpha", "0", "--autotune"], "--autotune needs --alpha > 0"),
    (["--resume"], "no usable checkpoint"),
    (["--cudagraphs", "--device", "cpu"], "--cudagraphs needs a CUDA device"),
    (["--threads", "-2"], "--threads: must be >= 0"),
]


@pytest.mark.parametrize("flags,message", BAD_INPUT)
def test_bad_input_one_line_exit_2(tmp_path, capsys, flags, message):
    """Through main(), the code path of the command line."""
    with pytest.raises(SystemExit) as e:
        sarc.main(["--logdir", str(tmp_path), "--env", "Pendulum-v1", *flags])
    err = capsys.readouterr().err
    assert e.value.code == 2 and message in err
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("flags,message", [BAD_INPUT[0], BAD_INPUT[1], BAD_INPUT[-2], BAD_INPUT[-1]])
def test_bad_input_as_a_user_runs_it(tmp_path, flags, message):
    p = run_script("sarc.py", tmp_path, "--env", "Pendulum-v1", *flags, check=False)
    assert p.returncode == 2 and message in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_nonfinite_loss_stops_with_step_and_keeps_last_checkpoint(tmp_path, monkeypatch):
    real_sample = sarc.ReplayBuffer.sample
    calls = []

    def poisoned(self, n):  # the 130th minibatch carries a NaN reward
        calls.append(1)
        o, a, r, o2, d = real_sample(self, n)
        return o, a, (r * float("nan") if len(calls) == 130 else r), o2, d

    monkeypatch.setattr(sarc.ReplayBuffer, "sample", poisoned)
    args = sarc.parse_args(["--logdir", str(tmp_path), "--env", "Pendulum-v1", "--total-steps", "600",
                            "--steps-per-epoch", "200", "--start-steps", "50", "--update-after", "50",
                            "--checkpoint-every", "100", "--eval-episodes", "0", "--batch-size", "16"])
    with pytest.raises(runlib.RunError) as e:
        sarc.train(args)
    assert e.value.code == runlib.EXIT_NON_FINITE
    assert "non-finite losses/qf_loss (nan) at gradient step 130" in str(e.value)
    ckpt = runlib.safe_load(os.path.join(run_dir(tmp_path, "Pendulum-v1", "sarc"), "checkpoint.pt"))
    assert ckpt["t"] == 100 and ckpt["agent"]["n_updates"] == 50  # only the block at t = 50 ran before it
    assert all(torch.isfinite(p).all() for p in ckpt["agent"]["qf"].values())


def test_disk_full_while_checkpointing_keeps_previous(tmp_path, monkeypatch):
    real_save = torch.save
    saves = []

    def full_disk(obj, f, *a, **k):
        saves.append(1)
        if len(saves) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", full_disk)
    flags = ["--logdir", str(tmp_path), "--env", "Pendulum-v1", "--total-steps", "400", "--steps-per-epoch", "200",
             "--start-steps", "50", "--update-after", "50", "--checkpoint-every", "100", "--eval-episodes", "0",
             "--batch-size", "16"]
    with pytest.raises(runlib.RunError) as e:
        sac.train(sac.parse_args(flags))
    assert e.value.code == runlib.EXIT_CHECKPOINT_FAILED and "No space left on device" in str(e.value)
    assert "at step 200" in str(e.value) and "the previous checkpoint is kept" in str(e.value)
    path = run_dir(tmp_path, "Pendulum-v1", "sac")
    assert sorted(f for f in os.listdir(path) if f.startswith("checkpoint")) == ["checkpoint.pt"]
    assert runlib.safe_load(os.path.join(path, "checkpoint.pt"))["t"] == 100
    monkeypatch.setattr(torch, "save", real_save)  # space freed: the run continues from step 100
    sac.train(sac.parse_args([*flags, "--resume"]))
    assert [r["step"] for r in read_progress(path)] == [200, 400]


def test_first_checkpoint_not_written_then_following_the_messages_restarts_the_run(tmp_path, monkeypatch, capsys):
    """A full disk at the first checkpoint leaves a run with no checkpoint. Its exit-4 message, and the
    plain command's refusal, say so and name --resume; --resume keeps the old directory (moved aside)
    and starts afresh, as an uninterrupted run. No message sends the user back to another."""
    flags = ["--env", "Pendulum-v1", "--total-steps", "200", "--steps-per-epoch", "100", "--start-steps", "50",
             "--update-after", "50", "--checkpoint-every", "150", "--eval-episodes", "1", "--batch-size", "16",
             "--no-eval-process"]

    def run(logdir, *extra):
        """sac.py's main as the command line runs it: (exit code, stderr)."""
        try:
            sac.main(["--logdir", str(logdir), *flags, *extra])
            code = 0
        except SystemExit as e:
            code = e.code
        return code, capsys.readouterr().err

    run(tmp_path / "uninterrupted")
    real_save = torch.save

    def full_disk(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", full_disk)
    path = run_dir(tmp_path, "Pendulum-v1", "sac")
    code, err = run(tmp_path)
    assert code == runlib.EXIT_CHECKPOINT_FAILED and len(err.strip().splitlines()) == 1
    assert "at step 150 (No space left on device), and the run has no earlier checkpoint" in err
    assert "rerun the same command with --resume to start it afresh" in err and f"{path}.stale-TIMESTAMP" in err
    old = {f: open(os.path.join(path, f), "rb").read() for f in ("progress.csv", "config.json")}  # epoch 1's row
    monkeypatch.setattr(torch, "save", real_save)  # space freed

    code, err = run(tmp_path)  # the same command again: refused, naming --resume
    assert code == 2 and "already holds a run that wrote no checkpoint" in err and "pass --resume to start it afresh" in err
    code, err = run(tmp_path, "--resume", "--gamma", "0.9")  # not the same command: refused, nothing moved
    assert code == 2 and "flags differ from the config.json's: --gamma 0.99 (config.json) vs 0.9" in err
    assert sorted(os.listdir(tmp_path)) == [os.path.basename(path), "uninterrupted"]
    code, err = run(tmp_path, "--resume")
    assert code == 0 and len(err.strip().splitlines()) == 1
    stale = err.split("moved it to ")[1].split(" and starting the run afresh")[0]
    assert stale.startswith(f"{path}.stale-") and f"{path} has no checkpoint to continue from" in err
    assert {f: open(os.path.join(stale, f), "rb").read() for f in old} == old  # the old directory, kept as it was
    assert read_progress(path) == read_progress(run_dir(tmp_path / "uninterrupted", "Pendulum-v1", "sac"))
    assert [r["step"] for r in read_progress(path)] == [100, 200]
    code, err = run(tmp_path)  # and now it is a finished run
    assert code == 2 and "already holds a run, finished: choose another --exp-name" in err


def test_pybullet_resume_mid_episode_equals_uninterrupted(tmp_path):
    """A hopper episode is in flight at step 270: resume replays it through the simulator."""
    args = ["--env", "HopperBulletEnv-v0", "--steps-per-epoch", "150", "--start-steps", "100", "--update-after", "100",
            "--eval-episodes", "1", "--batch-size", "32", "--no-eval-process"]
    run_script("sac.py", tmp_path / "full", *args, "--total-steps", "600")
    run_script("sac.py", tmp_path / "cut", *args, "--total-steps", "270", "--keep-checkpoint")
    ckpt = runlib.safe_load(os.path.join(run_dir(tmp_path / "cut", "HopperBulletEnv-v0", "sac"), "checkpoint.pt"))
    assert ckpt["ep_len"] > 0
    p = run_script("sac.py", tmp_path / "cut", *args, "--total-steps", "600", "--resume")
    assert "could not replay" not in p.stderr
    assert (read_progress(run_dir(tmp_path / "cut", "HopperBulletEnv-v0", "sac"))
            == read_progress(run_dir(tmp_path / "full", "HopperBulletEnv-v0", "sac")))


def test_finished_run_removes_its_checkpoints_and_says_so_on_resume(tmp_path):
    """Without --keep-checkpoint a finished run leaves no checkpoint (216 MiB with a full buffer);
    --resume then says it is complete, or that it cannot be extended, and changes nothing."""
    run_script("sac.py", tmp_path, *FINISHED_ARGS)
    path = run_dir(tmp_path, "Pendulum-v1", "sac")
    assert not [f for f in os.listdir(path) if f.startswith("checkpoint")]
    assert os.path.exists(os.path.join(path, "final_model.pt"))
    before = {f: open(os.path.join(path, f), "rb").read() for f in ("progress.csv", "config.json", "final_model.pt")}
    p = run_script("sac.py", tmp_path, *FINISHED_ARGS, "--resume", check=False)
    assert p.returncode == 0 and "already complete (400 steps)" in p.stdout
    p = run_script("sac.py", tmp_path, *FINISHED_ARGS, "--resume", "--total-steps", "600", check=False)
    assert p.returncode == 2 and "cannot be extended" in p.stderr and "--keep-checkpoint" in p.stderr
    assert "Traceback" not in p.stderr
    assert before == {f: open(os.path.join(path, f), "rb").read() for f in before}


# ---- a wrapped replay buffer: what every 2M-step run does after its first million steps -------
# A buffer of 150 rows filled 600 times: it wraps four times. Pendulum's episodes are 200 steps,
# so a checkpoint every 180 steps lands with 180 and 160 steps of its episode in flight, more than
# the buffer holds: the episode cannot be replayed from the buffer alone.
WRAP_ARGS = ["--env", "Pendulum-v1", "--total-steps", "600", "--steps-per-epoch", "200", "--start-steps", "100",
             "--hidden-sizes", "32", "32", "--update-after", "100", "--update-every", "50", "--eval-episodes", "1",
             "--batch-size", "16", "--buffer-size", "150", "--checkpoint-every", "180", "--no-eval-process"]


@pytest.mark.parametrize("script", ["sac.py", "sarc.py", "td3.py", "ddpg.py"])
def test_wrapped_buffer_kill_9_then_resume_equals_uninterrupted(tmp_path, script):
    algo = script[:-3]
    run_script(script, tmp_path / "full", *WRAP_ARGS)
    full = run_dir(tmp_path / "full", "Pendulum-v1", algo)
    cut = run_dir(tmp_path / "cut", "Pendulum-v1", algo)
    proc = subprocess.Popen(script_cmd(script, tmp_path / "cut", *WRAP_ARGS), cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    wait_for(os.path.join(cut, "checkpoint.prev.pt"), proc)  # the second checkpoint (step 360) is in
    proc.kill()
    proc.communicate(timeout=60)
    state = runlib.safe_load(os.path.join(cut, "checkpoint.pt"))
    assert state["t"] >= 360 and state["buffer"]["size"] == 150  # killed after the buffer wrapped
    p = run_script(script, tmp_path / "cut", *WRAP_ARGS, "--resume")
    assert "could not replay" not in p.stderr
    assert read_progress(cut) == read_progress(full)
    assert ka.same_weights(ka.final_weights(cut), ka.final_weights(full))


# ---- kill -9 at any moment: one kill in each window that timing alone would rarely hit ----------
def test_kill_9_in_a_checkpoint_write_an_evaluation_and_the_final_write_then_resume_is_exact(tmp_path):
    """tests/kill_anywhere.py's three targeted windows (its --n 20 adds 17 more moments): killed
    inside the first checkpoint's write (a slow writer makes the window 0.4 s wide), while the
    child evaluates the first epoch (its row not yet written), and inside final_model.pt's write;
    each time the rule (the same command plus --resume) ends the run with the uninterrupted
    run's progress.csv and final weights."""
    ref, wall = ka.reference("sac.py", str(tmp_path))
    for i, moment in enumerate(ka.moments(3, wall)):
        r = ka.kill_and_recover("sac.py", str(tmp_path), i, moment)
        assert r["landed"] == ["write-checkpoint.pt.new.tmp", "eval-200 (its row not yet in progress.csv)",
                               "write-final_model.pt.tmp"][i], r
        assert [(how, c) for how, c, _ in r["followed"]] == [("--resume", 0)], r  # one --resume, and it finishes
        assert ka.same(ka.outcome(r["run_dir"]), ref), moment


class Killed(Exception):
    """Stands for kill -9 the moment a checkpoint is on disk: nothing after it is kept."""


# A short schedule with every phase early: random actions while t <= 150, gradient steps from 100
# on, Pendulum episodes cut at 100 steps, a small buffer (each checkpoint holds it).
SCHEDULE = ["--env", "Pendulum-v1", "--total-steps", "400", "--steps-per-epoch", "200", "--start-steps", "150",
            "--update-after", "100", "--update-every", "50", "--eval-episodes", "1", "--max-ep-len", "100",
            "--batch-size", "16", "--hidden-sizes", "32", "32", "--buffer-size", "1000", "--no-eval-process",
            "--keep-checkpoint"]
# kill at: inside --start-steps before any update, at --update-after's first block, mid-episode after both
KILL_AT = {"start-steps": 70, "update-after": 100, "mid-episode": 330}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """Each script's uninterrupted run of SCHEDULE: {script: (rows, final model, buffer)}."""
    import ddpg
    import td3
    out = {}
    for module in (sac, sarc, td3, ddpg):
        logdir = tmp_path_factory.mktemp(module.__name__)
        module.main(["--logdir", str(logdir), *SCHEDULE])
        out[module.__name__] = finished_state(run_dir(logdir, "Pendulum-v1", module.__name__))
    return out


def finished_state(path):
    model = torch.load(os.path.join(path, "final_model.pt"), weights_only=False)
    buffer = torch.load(os.path.join(path, "checkpoint.pt"), weights_only=False)["buffer"]
    return read_progress(path), model, buffer


@pytest.mark.parametrize("when", list(KILL_AT))
@pytest.mark.parametrize("script", ["sac", "sarc", "td3", "ddpg"])
def test_resume_anywhere_in_the_schedule_equals_uninterrupted(tmp_path, monkeypatch, uninterrupted, script, when):
    """Killed right after a checkpoint at KILL_AT[when], then rerun with --resume: the same rows,
    replay buffer and final weights, bit for bit, as the run that was never stopped."""
    import importlib
    module = importlib.import_module(script)
    at = KILL_AT[when]
    real = runlib.Run.checkpoint

    def checkpoint_then_die(self, t, *a, **k):
        real(self, t, *a, **k)
        if t == at:
            raise Killed(t)
    monkeypatch.setattr(runlib.Run, "checkpoint", checkpoint_then_die)
    with pytest.raises(Killed):
        module.main(["--logdir", str(tmp_path), *SCHEDULE, "--checkpoint-every", str(at)])
    path = run_dir(tmp_path, "Pendulum-v1", script)
    assert runlib.safe_load(os.path.join(path, "checkpoint.pt"))["t"] == at
    monkeypatch.setattr(runlib.Run, "checkpoint", real)
    module.main(["--logdir", str(tmp_path), *SCHEDULE, "--checkpoint-every", str(at), "--resume"])
    rows, model, buffer = finished_state(path)
    want_rows, want_model, want_buffer = uninterrupted[script]
    assert rows == want_rows
    for net in ("actor", "qf"):
        for k, v in want_model[net].items():
            assert torch.equal(model[net][k], v), (net, k)
    assert buffer.keys() == want_buffer.keys()
    for k, v in want_buffer.items():
        assert torch.equal(torch.as_tensor(buffer[k]), torch.as_tensor(v)), k


def test_resume_keeps_where_the_run_started_and_records_each_resume(tmp_path, monkeypatch, capsys):
    """config.json after two resumes: versions and torch_threads are the start's, `resumed` lists
    each resume's step and versions in order; a resume on another commit and CPU says so in a note."""
    import json
    real = runlib.Run.checkpoint
    args = ["--logdir", str(tmp_path), *SCHEDULE, "--checkpoint-every", "100"]

    def die_at(step):
        def checkpoint_then_die(self, t, *a, **k):
            real(self, t, *a, **k)
            if t == step:
                raise Killed(t)
        monkeypatch.setattr(runlib.Run, "checkpoint", checkpoint_then_die)
    path = run_dir(tmp_path, "Pendulum-v1", "sac")
    config = lambda: json.loads(open(os.path.join(path, "config.json")).read())  # noqa: E731
    die_at(100)
    with pytest.raises(Killed):
        sac.main(args)
    started = config()
    die_at(300)
    with pytest.raises(Killed):
        sac.main([*args, "--resume"])  # the same machine and commit: no note
    assert "note: resumed" not in capsys.readouterr().err
    elsewhere = {**started["versions"], "git_commit": "0" * 40, "cpu": "Another CPU"}
    monkeypatch.setattr(runlib, "versions", lambda: dict(elsewhere))
    monkeypatch.setattr(runlib.Run, "checkpoint", real)
    sac.main([*args, "--resume"])
    err = capsys.readouterr().err
    assert "note: resumed at step 300" in err and "git_commit" in err and "'Another CPU'" in err
    final = config()
    assert final["versions"] == started["versions"] and final["torch_threads"] == started["torch_threads"]
    assert [r["step"] for r in final["resumed"]] == [100, 300]
    assert final["resumed"][0]["versions"] == started["versions"] and final["resumed"][1]["versions"] == elsewhere
    assert torch.load(os.path.join(path, "final_model.pt"), weights_only=False)["config"]["resumed"] == final["resumed"]
