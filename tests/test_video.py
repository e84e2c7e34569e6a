"""Videos (issue 16): envs render frames headless; --video-every records test episodes in the
evaluation process without changing any number; scripts/enjoy.py replays a run's actor."""
import os
import re
import shutil
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest

import envs
from helpers import ROOT, TINY, read_progress, run_dir, run_script

ENJOY = os.path.join(ROOT, "scripts", "enjoy.py")
# MuJoCo renders through EGL here (Debian's libegl1 and libegl-mesa0); where envs.py found no EGL
# library it set MUJOCO_GL=disable and DMC tasks cannot render at all: those tests say so and skip.
needs_egl = pytest.mark.skipif(os.environ.get("MUJOCO_GL") == "disable",
                               reason="no EGL library: MuJoCo cannot render")
SHORT = [f for f in TINY if f != "--no-eval-process"]  # episodes of 100 steps at most
SHORT[SHORT.index("--max-ep-len") + 1] = "25"  # rendering costs ~0.1 s a frame here


def read_video(path):
    reader = imageio.get_reader(path)
    frames = [f for f in reader]
    reader.close()
    return frames


def assert_real_frames(frames, n=None):
    assert frames and (n is None or len(frames) == n)
    assert all(f.shape == (*envs.FRAME_SIZE, 3) and f.dtype == np.uint8 for f in frames)
    assert all(f.std() > 5 for f in frames)  # a picture, not one colour
    assert any(np.abs(f.astype(int) - frames[0]).mean() > 0.5 for f in frames[1:])  # it moves


@pytest.mark.parametrize("env_id", [pytest.param("walker-stand", marks=needs_egl), "HopperBulletEnv-v0",
                                    "Pendulum-v1"])
def test_make_env_renders_frames_without_changing_the_env(env_id):
    plain, rendering = envs.make_env(env_id, 3), envs.make_env(env_id, 3, render_mode="rgb_array")
    for _ in range(5):
        a = plain.action_space.sample()
        o1, r1, *_ = plain.step(a)
        o2, r2, *_ = rendering.step(a)
        frame = rendering.render()
        assert np.array_equal(o1, o2) and r1 == r2
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 5
    if env_id != "Pendulum-v1":
        assert frame.shape == (*envs.FRAME_SIZE, 3)
    with pytest.raises(envs.RenderError, match="render_mode"):
        envs.make_env(env_id, 0, render_mode="human")


def test_no_renderer_is_a_clear_error():
    code = ("import envs\ntry:\n    envs.make_env('walker-stand', 0, render_mode='rgb_array')\n"
            "except envs.RenderError as e:\n    print(e)")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, MUJOCO_GL="disable"), timeout=120)
    assert "cannot render walker-stand" in p.stdout and "MUJOCO_GL" in p.stdout and p.stderr == "", p.stderr


@pytest.fixture(scope="module")
def video_run(tmp_path_factory):
    """A tiny walker-stand run recording every evaluation (in the evaluation child), and the same
    run without videos (in process)."""
    logdir = tmp_path_factory.mktemp("video")
    args = ["--env", "walker-stand", *SHORT, "--keep-checkpoint"]
    run_script("sarc.py", logdir, *args, "--video-every", "1", "--exp-name", "video")
    run_script("sarc.py", logdir, *args, "--no-eval-process", "--exp-name", "plain")
    return logdir


@needs_egl
def test_video_every_records_the_first_test_episode_and_changes_nothing(video_run):
    path = run_dir(video_run, "walker-stand", "video")
    assert sorted(os.listdir(os.path.join(path, "videos"))) == ["step_200.mp4", "step_400.mp4"]
    for step in (200, 400):
        assert_real_frames(read_video(os.path.join(path, "videos", f"step_{step}.mp4")), n=25)  # DMC: 25 steps
    assert read_progress(path) == read_progress(run_dir(video_run, "walker-stand", "plain"))


@pytest.mark.parametrize("flags, steps, video", [
    ([], 600, "step_400.mp4"),  # evaluations at 200, 400, 600: the 2nd
    (["--eval-every", "400"], 1200, "step_800.mp4"),  # evaluations at 400, 800, 1200 (epochs 2, 4, 6): the 2nd
], ids=["every-epoch", "eval-every"])
def test_video_every_k_records_every_kth_evaluation_in_process(tmp_path, flags, steps, video):
    run_script("sac.py", tmp_path, "--env", "HopperBulletEnv-v0", *SHORT, "--total-steps", str(steps),
               "--video-every", "2", "--no-eval-process", *flags)
    videos = os.path.join(run_dir(tmp_path, "HopperBulletEnv-v0", "sac"), "videos")
    assert sorted(os.listdir(videos)) == [video]
    frames = read_video(os.path.join(videos, video))
    assert 1 <= len(frames) <= 25
    assert all(f.shape == (*envs.FRAME_SIZE, 3) and f.std() > 5 for f in frames)


def enjoy(*args):
    return subprocess.run([sys.executable, ENJOY, *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


@needs_egl
def test_enjoy_prints_returns_and_writes_one_video(video_run, tmp_path):
    path = run_dir(video_run, "walker-stand", "plain")
    p = enjoy(path, "--episodes", "2", "--video", tmp_path / "out" / "w.mp4")
    assert p.returncode == 0, p.stderr
    lines = [line for line in p.stdout.splitlines() if line.startswith("episode")]
    assert [line.split("length ")[1] for line in lines] == ["25", "25"]
    returns = [float(line.split("return ")[1].split(",")[0]) for line in lines]  # printed to 0.1
    mean, std = map(float, re.search(r"^mean return over 2 episodes: (\S+) \(std (\S+)\)$", p.stdout, re.M).groups())
    assert mean == pytest.approx(np.mean(returns), abs=0.1) and std == pytest.approx(np.std(returns, ddof=1), abs=0.15)
    assert_real_frames(read_video(tmp_path / "out" / "w.mp4"), n=50)
    assert p.stderr == ""  # headless: no display warnings
    # the latest checkpoint of a finished run holds the final weights: the same returns
    q = enjoy(path, "--episodes", "2", "--checkpoint")
    assert q.returncode == 0 and "checkpoint.pt (step 400)" in q.stdout
    assert [line for line in q.stdout.splitlines() if line.startswith("episode")] == lines


def test_enjoy_a_pybullet_run(tmp_path):
    run_script("td3.py", tmp_path, "--env", "HopperBulletEnv-v0", *TINY)
    p = enjoy(run_dir(tmp_path, "HopperBulletEnv-v0", "td3"), "--video", tmp_path / "h.mp4", "--seed", "1")
    assert p.returncode == 0, p.stderr
    length = int(p.stdout.split("length ")[1].split()[0])
    assert_real_frames(read_video(tmp_path / "h.mp4"), n=length)


@needs_egl
def test_enjoy_bad_input_is_one_line_and_exit_2(video_run, tmp_path):
    path = str(tmp_path / "run")
    shutil.copytree(run_dir(video_run, "walker-stand", "plain"), path)
    garbage = tmp_path / "model.pt"
    garbage.write_bytes(b"not a model")
    for args, message in [((tmp_path / "nothing",), "no run in"),
                          ((path, "--model", garbage), "is not a model of these scripts"),
                          ((path, "--model", tmp_path / "missing.pt"), "no file"),
                          ((path, "--episodes", "0"), "must be > 0")]:
        p = enjoy(*args)
        assert p.returncode == 2 and message in p.stderr and len(p.stderr.splitlines()) == 1, (args, p.stderr)
    os.remove(os.path.join(path, "checkpoint.pt"))
    p = enjoy(path, "--checkpoint")
    assert p.returncode == 2 and "no usable checkpoint" in p.stderr
    p = subprocess.run([sys.executable, ENJOY, path, "--video", tmp_path / "x.mp4"], cwd=ROOT, capture_output=True,
                       text=True, env=dict(os.environ, MUJOCO_GL="disable"), timeout=300)
    assert p.returncode == 2 and "cannot render walker-stand" in p.stderr and "Traceback" not in p.stderr


@needs_egl
def test_model_files_load_without_running_code(video_run):
    """final_model.pt and checkpoint.pt load with weights_only=True (what enjoy.py and --resume use)."""
    import torch
    path = run_dir(video_run, "walker-stand", "video")
    with pytest.raises(Exception):
        torch.load(os.path.join(path, "checkpoint.pt"), weights_only=True)  # numpy RNG states need the allow-list
    import runlib
    assert runlib.safe_load(os.path.join(path, "checkpoint.pt"))["t"] == 400
    assert set(runlib.safe_load(os.path.join(path, "final_model.pt"))) == {"actor", "qf", "config"}
