"""Checks of the code the results rest on, each against numbers computed without it (issue 35):
--autotune's arithmetic, the evaluation statistics, a resume told apart from a rerun (with
TensorBoard read back), safe loading, enjoy.py's episodes, and the smaller points: the legacy
inertia of every Table 1 task, delayed SAC's target schedule, exit codes 75 and 3, --env-seed's
test env."""
import argparse
import copy
import math
import os
import pickle
import signal
import sys
import time

import mujoco
import numpy as np
import pytest
import torch

import envs
import runlib
import sac
import sarc
from helpers import ROOT, random_batch, read_progress, run_dir, tensorboard_scalars, welch_by_hand
from test_sac_sarc import ACT, OBS, B, make_agent  # agents of 5 observations and 2 actions, minibatches of 8

sys.path.insert(0, os.path.join(ROOT, "scripts"))
import authors_actors  # noqa: E402
import enjoy  # noqa: E402
import stats  # noqa: E402


# --- 1. --autotune: one step of log alpha, by hand ------------------------------------------------
@pytest.mark.parametrize("module", [sac, sarc])
@pytest.mark.parametrize("log_std", [0.0, -5.0])
def test_autotune_first_step_moves_log_alpha_by_lr_towards_the_target_entropy(module, log_std):
    """alpha's loss is -log alpha * mean(log pi + target), target = -dim(A) = -2; its gradient in
    log alpha is -(mean log pi - 2). Adam's first step moves by lr * g / (|g| + eps), i.e. lr
    against the sign of g: a wide policy (std 1, entropy ~ 2 log 2 > -2) lowers alpha, a narrow
    one (std e^-5, log pi ~ +7, entropy below -2) raises it."""
    agent = make_agent(module, "--autotune")
    with torch.no_grad():  # the policy's spread, so that the sign of the step is known in advance
        agent.actor.log_std_layer.weight.zero_()
        agent.actor.log_std_layer.bias.fill_(log_std)
    ref = copy.deepcopy(agent)
    batch = random_batch(5, OBS, ACT, B)
    torch.manual_seed(11)
    agent.update(batch, 0)
    torch.manual_seed(11)  # the same draws: a' ~ pi(s') in the critic loss, then a ~ pi(s)
    ref.critic_loss(*batch, torch.tensor(0.2))
    with torch.no_grad():
        _, logp = ref.actor(batch[0])
    mean_logp = logp.mean().item()
    grad = -(mean_logp - ACT)  # d/d log alpha of -log alpha * (mean log pi - dim(A))
    assert (grad > 0) == (log_std == 0.0)  # the two cases step in opposite directions
    lr = 1e-3
    want = math.log(0.2) - lr * grad / (abs(grad) + 1e-8)
    assert agent.log_alpha.item() == pytest.approx(want, abs=1e-7)
    assert agent.logs["losses/alpha_loss"][-1].item() == pytest.approx(-math.log(0.2) * (mean_logp - ACT), rel=1e-5)
    assert agent.logs["losses/alpha"][-1].item() == pytest.approx(0.2, rel=1e-6)  # the step used alpha before it
    agent.update(random_batch(6, OBS, ACT, B), 1)  # the next step uses the new alpha
    assert agent.logs["losses/alpha"][-1].item() == pytest.approx(math.exp(want), rel=1e-6)


# --- 2. the evaluation statistics on a stub env and a stub critic -----------------------------------
class StubEnv:
    """Test episodes with known rewards: episode 0 ends by termination after 3 steps, episode 1
    never ends by itself (cut at max_ep_len 4), episode 2 is truncated after 1 step."""
    REWARDS = [[1.0, 2.0, 3.0], [4.0] * 10, [2.0]]
    ENDS = ["term", None, "trunc"]

    def __init__(self):
        self.episode, self.t = -1, 0

    def reset(self):
        self.episode, self.t = self.episode + 1, 0
        return np.array([self.episode, 0.0]), {}

    def step(self, a):
        assert a[0] == 10 * self.episode + self.t  # the action the agent chose at this observation
        r = self.REWARDS[self.episode][self.t]
        self.t += 1
        end = self.t == len(self.REWARDS[self.episode])
        obs = np.array([self.episode, float(self.t)])
        return obs, r, end and self.ENDS[self.episode] == "term", end and self.ENDS[self.episode] == "trunc", {}


class StubAgent:
    """A deterministic actor (action 10 episode + t) and a critic with a known Q(s0, a0) per episode."""
    Q0 = [3.0, 5.5, 2.0]

    def act(self, o, deterministic=False):
        assert deterministic
        return np.array([10 * o[0] + o[1]])

    def q_value(self, o, a):
        assert o[1] == 0 and a[0] == 10 * o[0]  # the first observation and its deterministic action
        return self.Q0[int(o[0])]


def test_evaluation_statistics_by_hand():
    """gamma 0.5. Returns 6, 16, 2 (mean 8); discounted returns 1 + 0.5 * 2 + 0.25 * 3 = 2.75,
    4 (1 + 0.5 + 0.25 + 0.125) = 7.5 and 2 (mean 12.25 / 3); Q(s0, a0) 3, 5.5, 2 (mean 3.5).
    q_error is the mean of the squared errors, (0.25^2 + 2^2 + 0^2) / 3 = 4.0625 / 3, not the
    square of the mean error; test_return_std is the std over the episodes, SpinningUp's
    (divided by n): sqrt((4 + 64 + 36) / 3); the episodes last 3, 4 (the cut) and 1 steps."""
    args = argparse.Namespace(eval_episodes=3, gamma=0.5, max_ep_len=4)
    got = runlib.evaluate(StubAgent(), StubEnv(), args)
    want = {"test_return": 8.0, "test_return_std": math.sqrt(104 / 3), "test_ep_len": (3 + 4 + 1) / 3, "q_error": 4.0625 / 3, "q_s0a0": 3.5,
            "mc_return": 12.25 / 3}
    assert got.keys() == want.keys()
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-12), k


# --- 5. resume: from the checkpoint's step, TensorBoard without what came after it --------------------
# An --autotune run (point 1: its resume equals the uninterrupted run) with two test episodes,
# epochs of 30 steps, checkpoints every 60, 100 gradient steps; evaluation in this process.
AUTO = ["--env", "Pendulum-v1", "--autotune", "--total-steps", "120", "--steps-per-epoch", "30", "--start-steps",
        "30", "--update-after", "20", "--update-every", "10", "--eval-episodes", "2", "--max-ep-len", "30",
        "--batch-size", "32", "--hidden-sizes", "32", "32", "--checkpoint-every", "60", "--no-eval-process"]


def auto_flags(logdir, *extra):
    return ["--logdir", str(logdir), *AUTO, *extra]


@pytest.fixture(scope="module")
def autotune_run(tmp_path_factory):
    """The uninterrupted run: (progress.csv rows, final actor weights)."""
    logdir = tmp_path_factory.mktemp("autotune")
    path = sarc.train(sarc.parse_args(auto_flags(logdir)))
    return read_progress(path), runlib.safe_load(os.path.join(path, "final_model.pt"))["actor"]


def assert_same_run(path, autotune_run):
    rows, actor = autotune_run
    assert read_progress(path) == rows
    assert rows[-1]["alpha"] != pytest.approx(0.2, abs=1e-3)  # alpha was learned, and resumed as learned
    final = runlib.safe_load(os.path.join(path, "final_model.pt"))["actor"]
    assert all(torch.equal(final[k], v) for k, v in actor.items())


def assert_tensorboard_is_progress(path):
    """eval/test_return in TensorBoard: one value per epoch, at its step, equal to progress.csv's."""
    rows = read_progress(path)
    tb = tensorboard_scalars(path)["eval/test_return"]
    assert [s for s, _ in tb] == [int(r["step"]) for r in rows] == [30, 60, 90, 120]
    assert [v for _, v in tb] == pytest.approx([r["test_return"] for r in rows], rel=1e-6)  # float32 there


def test_autotune_run_crashed_after_an_epoch_resumes_at_its_checkpoint(tmp_path, monkeypatch, capsys,
                                                                      autotune_run):
    """The run dies at step 105, after epoch 3 (step 90) was written and 45 steps after its
    checkpoint (step 60). --resume starts at step 60, not 0: it prints that, and only epochs 3
    and 4; progress.csv and TensorBoard hold each epoch once, equal to the uninterrupted run."""
    real_step = runlib.Run.step

    def crash(self, t):
        real_step(self, t)
        if t == 105:
            raise RuntimeError("crash")
    monkeypatch.setattr(runlib.Run, "step", crash)
    with pytest.raises(RuntimeError, match="crash"):
        sarc.train(sarc.parse_args(auto_flags(tmp_path)))
    path = run_dir(tmp_path, "Pendulum-v1", "sarc")
    assert [r["step"] for r in read_progress(path)] == [30, 60, 90]
    assert [s for s, _ in tensorboard_scalars(path)["eval/test_return"]] == [30, 60, 90]
    monkeypatch.setattr(runlib.Run, "step", real_step)
    capsys.readouterr()
    sarc.train(sarc.parse_args(auto_flags(tmp_path, "--resume")))
    out = capsys.readouterr().out
    assert f"resumed {path} at step 60" in out
    assert [line.split()[1] for line in out.splitlines() if line.startswith("epoch ")] == ["3", "4"]
    assert_same_run(path, autotune_run)
    assert_tensorboard_is_progress(path)


def test_ctrl_c_mid_epoch_exits_75_and_resume_continues_from_that_step(tmp_path, monkeypatch, capsys, autotune_run):
    """SIGINT (Ctrl-C) at step 75, in the middle of epoch 3: a checkpoint at 75, one line,
    exit 75; --resume continues from step 75 and ends equal to the uninterrupted run."""
    real_step = runlib.Run.step

    def interrupt(self, t):
        real_step(self, t)
        if t == 75:
            os.kill(os.getpid(), signal.SIGINT)  # the run's handler records it
    monkeypatch.setattr(runlib.Run, "step", interrupt)
    with pytest.raises(SystemExit) as e:
        sarc.main(auto_flags(tmp_path))
    err = capsys.readouterr().err
    assert e.value.code == runlib.EXIT_INTERRUPTED == 75
    assert err.strip() == ("sarc.py: stopped by signal SIGINT at step 75; checkpoint written, continue with the "
                           "same command plus --resume")
    path = run_dir(tmp_path, "Pendulum-v1", "sarc")
    assert runlib.safe_load(os.path.join(path, "checkpoint.pt"))["t"] == 75
    monkeypatch.setattr(runlib.Run, "step", real_step)
    sarc.main(auto_flags(tmp_path, "--resume"))
    out = capsys.readouterr().out
    assert f"resumed {path} at step 75" in out
    assert [line.split()[1] for line in out.splitlines() if line.startswith("epoch ")] == ["3", "4"]
    assert_same_run(path, autotune_run)
    assert_tensorboard_is_progress(path)


# --- 6. safe loading: a file whose unpickling would run code -------------------------------------------
class WritesMarker:
    """Unpickled by a plain pickle load, this calls open(path, 'w'): the marker file appears."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return open, (self.path, "w")


def test_every_loader_refuses_a_file_whose_unpickling_runs_code(tmp_path, capsys):
    marker = tmp_path / "marker"
    run = tmp_path / "runs" / "Pendulum-v1__sac__s0"
    run.mkdir(parents=True)
    args = sac.parse_args(["--logdir", str(tmp_path / "runs"), "--env", "Pendulum-v1"])
    (run / "config.json").write_text(__import__("json").dumps({"algo": "sac", "args": vars(args)}))
    poison = {"t": 100, "agent": {"actor": WritesMarker(str(marker))}, "actor": WritesMarker(str(marker)),
              "config": {"args": {"total_steps": 400}}}
    for name in ("checkpoint.pt", "final_model.pt"):
        torch.save(poison, run / name)
    # runlib: the loader, the checkpoint search, --resume
    with pytest.raises(pickle.UnpicklingError):
        runlib.safe_load(run / "checkpoint.pt")
    state, _, problems = runlib.latest_checkpoint(str(run))
    assert state is None and problems == ["checkpoint.pt is unreadable (UnpicklingError)"]
    with pytest.raises(SystemExit) as e:
        sac.main(["--logdir", str(tmp_path / "runs"), "--env", "Pendulum-v1", "--resume"])
    assert e.value.code == 2 and "no usable checkpoint" in capsys.readouterr().err
    os.remove(run / "checkpoint.pt")  # only final_model.pt left: --resume reads its config
    with pytest.raises(SystemExit) as e:
        sac.main(["--logdir", str(tmp_path / "runs"), "--env", "Pendulum-v1", "--resume"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "final_model.pt is unreadable (UnpicklingError)" in err
    assert len(err.strip().splitlines()) == 1
    torch.save(poison, run / "checkpoint.pt")
    # enjoy.py: final_model.pt, --checkpoint, --model
    for flags, message in (([], "is not a model of these scripts"), (["--checkpoint"], "no usable checkpoint"),
                           (["--model", str(run / "checkpoint.pt")], "is not a model of these scripts")):
        with pytest.raises(SystemExit) as e:
            enjoy.main([str(run), *flags])
        err = capsys.readouterr().err
        assert e.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, (flags, err)
    # the authors' actors (.npz): an object array would need pickle
    np.savez(tmp_path / "actor.npz", w=np.array([WritesMarker(str(marker))], dtype=object))
    with pytest.raises(ValueError, match="allow_pickle"):
        authors_actors.load_actor(tmp_path / "actor.npz")
    assert not marker.exists()
    torch.load(run / "checkpoint.pt", weights_only=False)  # the file does run code when trusted
    assert marker.exists()


# --- 7. enjoy.py plays the saved actor --------------------------------------------------------------------
# 100 gradient steps, then the final model; test episodes of 60 steps (Pendulum's own end at 200).
ENJOY_ARGS = ["--env", "Pendulum-v1", "--total-steps", "200", "--steps-per-epoch", "200", "--start-steps", "100",
              "--update-after", "100", "--eval-episodes", "0", "--max-ep-len", "60", "--batch-size", "32",
              "--hidden-sizes", "32", "32"]


@pytest.fixture(scope="module")
def enjoy_run(tmp_path_factory):
    logdir = tmp_path_factory.mktemp("enjoy")
    return sac.train(sac.parse_args(["--logdir", str(logdir), *ENJOY_ARGS]))


def episode_returns(actor, seed, episodes, max_ep_len):
    """Deterministic episodes of actor on Pendulum-v1 made with seed: tanh(mu) scaled to [-2, 2]."""
    env = envs.make_env("Pendulum-v1", seed)
    returns = []
    for _ in range(episodes):
        o, _ = env.reset()
        ret = 0.0
        for _ in range(max_ep_len):  # Pendulum's own limit is 200 steps
            with torch.no_grad():
                h = actor.net(torch.as_tensor(o, dtype=torch.float32))
                a = (2 * torch.tanh(actor.mu_layer(h))).numpy()
            o, r, term, trunc, _ = env.step(a)
            ret += float(r)
            assert not (term or trunc)
        returns.append(ret)
    return returns


def test_enjoy_plays_the_saved_actor_not_a_fresh_one(enjoy_run, capsys):
    """Its two returns are those of the final actor on the run's test-env seed (10000 + seed 0),
    episodes of --max-ep-len 60; the actor the run started from scores other returns."""
    enjoy.main([enjoy_run, "--episodes", "2"])
    out = capsys.readouterr().out
    printed = [float(line.split("return ")[1].split(",")[0]) for line in out.splitlines() if line.startswith("episode")]
    assert [line.split("length ")[1] for line in out.splitlines() if line.startswith("episode")] == ["60", "60"]
    saved = sac.Actor(3, 1, [32, 32], -2 * np.ones(1), 2 * np.ones(1))
    saved.load_state_dict(runlib.safe_load(os.path.join(enjoy_run, "final_model.pt"))["actor"])
    want = episode_returns(saved, 10_000, 2, 60)
    assert printed == pytest.approx(want, abs=0.051)  # printed to 0.1
    torch.manual_seed(0)  # the run's seed: the actor as it was before training
    fresh = episode_returns(sac.Actor(3, 1, [32, 32], -2 * np.ones(1), 2 * np.ones(1)), 10_000, 2, 60)
    assert all(abs(f - w) > 0.5 for f, w in zip(fresh, want))


# --- 9. the smaller points ----------------------------------------------------------------------------------
def volume(geom_type, size, legacy):
    """A geom's volume from its type and size; legacy: a capsule (radius r, half-length h) counts as
    the cylinder of length 2h + r that MuJoCo < 2.1.2 used (today: 2h plus two half-spheres)."""
    G = mujoco.mjtGeom
    r = size[0]
    if geom_type == G.mjGEOM_CAPSULE:
        return math.pi * r ** 2 * (2 * size[1] + (r if legacy else 4 / 3 * r))
    volumes = {G.mjGEOM_SPHERE: 4 / 3 * math.pi * r ** 3, G.mjGEOM_CYLINDER: math.pi * r ** 2 * 2 * size[1],
               G.mjGEOM_BOX: 8 * size[0] * size[1] * size[2], G.mjGEOM_ELLIPSOID: 4 / 3 * math.pi * np.prod(size)}
    return {int(k): v for k, v in volumes.items()}[int(geom_type)]


@pytest.mark.parametrize("task", ["walker-stand", "walker-walk", "finger-spin", "cheetah-run", "reacher-easy",
                                  "reacher-hard"])
def test_legacy_inertia_of_every_table1_task_by_value(task):
    """Each body's mass is the density (1000, MuJoCo's default; no geom of these models sets
    another) times the volume of its geoms, cheetah's scaled to its settotalmass of 14; a body
    made of one capsule along its axis has the principal inertia of the cylinder of length
    L = 2h + r: m r^2 / 2 about the axis, m (3 r^2 + L^2) / 12 across it."""
    for legacy in (False, True):
        env = envs.make_env(task + (envs.LEGACY_INERTIA if legacy else ""), seed=0)
        model = env.unwrapped._env.physics.model
        mass = np.zeros(model.nbody)
        for g in range(model.ngeom):
            if model.geom_bodyid[g]:
                mass[model.geom_bodyid[g]] += 1000 * volume(model.geom_type[g], model.geom_size[g], legacy)
        if task.startswith("cheetah"):
            mass *= 14 / mass.sum()
        np.testing.assert_allclose(model.body_mass, mass, rtol=1e-9, atol=1e-12)
        if legacy:
            capsules = [b for b in range(1, model.nbody) if model.body_geomnum[b] == 1
                        and model.geom_type[model.body_geomadr[b]] == mujoco.mjtGeom.mjGEOM_CAPSULE]
            for b in capsules:
                r, h = model.geom_size[model.body_geomadr[b]][:2]
                m, length = model.body_mass[b], 2 * h + r
                across = m * (3 * r ** 2 + length ** 2) / 12
                want = sorted([m * r ** 2 / 2, across, across])
                np.testing.assert_allclose(sorted(model.body_inertia[b]), want, rtol=1e-6)
            assert capsules or task.startswith("finger")  # finger's bodies each have more than one geom
        env.close()


def test_delayed_sac_targets_follow_every_critic_step_the_actor_every_second():
    """sac.py --policy-delay 2 (the paper's delayed SAC: the critic updated twice per actor update):
    after every critic step phi_targ = 0.995 phi_targ + 0.005 phi; the actor changes on steps
    j = 0, 2, 4, ... only."""
    agent = make_agent(sac, "--policy-delay", "2")
    for j in range(6):
        targ, actor = copy.deepcopy(agent.qf_targ), copy.deepcopy(agent.actor)
        agent.update(random_batch(j, OBS, ACT, B), j)
        for new, old, q in zip(agent.qf_targ.parameters(), targ.parameters(), agent.qf.parameters()):
            torch.testing.assert_close(new, 0.995 * old + 0.005 * q, rtol=0, atol=1e-7)
            assert not torch.equal(new, old)
        moved = [not torch.equal(p, o) for p, o in zip(agent.actor.parameters(), actor.parameters())]
        assert all(moved) if j % 2 == 0 else not any(moved), j


def test_welch_by_hand():
    """a = 1, 2, 3, 4 (mean 2.5, s^2 5/3), b = 2, 6, 10 (mean 6, s^2 16): t = -3.5 / sqrt(5/12 +
    16/3) = -1.4596, df = 5.75^2 / ((5/12)^2 / 3 + (16/3)^2 / 2) = 2.3153; Student's t with
    the pooled variance 7.4 would be -3.5 / sqrt(7.4 (1/4 + 1/3)) = -1.6846 on 5 df."""
    t, p = stats.welch([1, 2, 3, 4], [2, 6, 10])
    want_t, want_p = welch_by_hand([1, 2, 3, 4], [2, 6, 10])
    assert want_t == pytest.approx(-3.5 / math.sqrt(5 / 12 + 16 / 3))
    assert t == pytest.approx(want_t, rel=1e-12) and p == pytest.approx(want_p, rel=1e-9)
    assert 0.2 < p < 0.3 and t != pytest.approx(-3.5 / math.sqrt(7.4 * (1 / 4 + 1 / 3)), abs=0.1)


def test_a_non_finite_parameter_stops_the_run_with_exit_3_and_keeps_the_last_checkpoint(tmp_path, monkeypatch, capsys):
    """The 100th gradient step (the last before the epoch ends at step 200) leaves a NaN in the
    actor while every logged loss is finite: the epoch's check names the parameter, exit 3, and
    the checkpoint of step 100 stays."""
    real_update = sac.Agent.update

    def poisoned(self, batch, j):
        real_update(self, batch, j)
        if self.n_updates == 100:
            with torch.no_grad():
                self.actor.mu_layer.bias[0] = float("nan")
    monkeypatch.setattr(sac.Agent, "update", poisoned)
    with pytest.raises(SystemExit) as e:  # random actions throughout: the NaN actor never acts
        sac.main(["--logdir", str(tmp_path), "--env", "Pendulum-v1", "--total-steps", "400", "--steps-per-epoch",
                  "200", "--start-steps", "400", "--update-after", "100", "--checkpoint-every", "100",
                  "--eval-episodes", "0", "--batch-size", "16", "--hidden-sizes", "32", "32"])
    err = capsys.readouterr().err
    assert e.value.code == runlib.EXIT_NON_FINITE == 3
    assert err.strip() == ("sac.py: non-finite parameter mu_layer.bias before env step 200; the last good "
                           "checkpoint stays on disk")
    ckpt = runlib.safe_load(os.path.join(run_dir(tmp_path, "Pendulum-v1", "sac"), "checkpoint.pt"))
    assert ckpt["t"] == 100 and all(torch.isfinite(p).all() for p in ckpt["agent"]["actor"].values())


@pytest.mark.parametrize("flags,seed", [(["--seed", "5"], 10_005), (["--seed", "5", "--env-seed", "1"], 1),
                                        (["--seed", "0", "--env-seed", "1"], 1)])
def test_env_seed_seeds_the_test_env(flags, seed):
    """The evaluator's test env starts as a fresh env made with the seed: --seed + 10000, or
    --env-seed itself (the authors' one stream, also for the test episodes)."""
    args = sac.parse_args(["--env", "Pendulum-v1", "--no-eval-process", "--eval-episodes", "2", *flags])
    evaluator = runlib.Evaluator(args, sac.Agent, (3, 1, -2 * np.ones(1), 2 * np.ones(1)))
    want = envs.make_env("Pendulum-v1", seed)
    for _ in range(2):  # the first two test episodes start where that env's first two resets do
        np.testing.assert_array_equal(evaluator.test_env.reset()[0], want.reset()[0])


def quat_to_matrix(q):
    """The rotation of a unit quaternion (w, x, y, z), written out."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def legacy_geom_inertia(geom_type, size, mass):
    """Principal inertia about a geom's own centre and axes, a capsule as MuJoCo < 2.1.2's cylinder
    of length L = 2h + r; the other solids' textbook formulas."""
    G, geom_type = mujoco.mjtGeom, int(geom_type)
    r = size[0]
    if geom_type in (int(G.mjGEOM_CAPSULE), int(G.mjGEOM_CYLINDER)):
        length = 2 * size[1] + (r if geom_type == int(G.mjGEOM_CAPSULE) else 0)
        across = mass * (3 * r ** 2 + length ** 2) / 12
        return np.array([across, across, mass * r ** 2 / 2])
    if geom_type == int(G.mjGEOM_SPHERE):
        return np.full(3, 2 / 5 * mass * r ** 2)
    if geom_type == int(G.mjGEOM_BOX):
        a, b, c = 2 * np.asarray(size)
        return mass / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    raise AssertionError(f"no formula for geom type {geom_type}")


# The bodies whose centre of mass or principal axes the legacy rule moves (beside every capsule
# body's mass and inertia): finger-spin's proximal and distal each hold a capsule beside another
# geom (their centres move by 0.9 and 1.4 mm), cheetah-run's torso its head capsule beside the body
# capsule (3.3 mm, and its axes turn); the spinner's geoms are symmetric about its centre, and the
# walkers' and reachers' bodies are one geom each, so their centres stay at the geom's.
MOVED = {"walker-stand": set(), "walker-walk": set(), "finger-spin": {"proximal", "distal"},
         "cheetah-run": {"torso"}, "reacher-easy": set(), "reacher-hard": set()}


@pytest.mark.parametrize("task", sorted(MOVED))
def test_legacy_inertia_field_by_field(task):
    """Every field the legacy mode writes (body_mass, body_ipos, body_iquat, body_inertia) equals
    its computation from the model's geoms under MuJoCo < 2.1.2's rule: each geom of density 1000
    (cheetah's masses scaled to its total of 14, its inertias with them), the body's centre the
    mass-weighted mean of its geoms' centres, its inertia tensor about that centre the sum of the
    geoms' rotated into the body's frame plus the parallel-axis terms; the model's principal axes
    and moments must rebuild that tensor. The bodies of MOVED have another centre or axes than
    today's physics gives them, the others the same."""
    today = envs.make_env(task, seed=0).unwrapped._env.physics.model
    model = envs.make_env(task + envs.LEGACY_INERTIA, seed=0).unwrapped._env.physics.model
    scale = 1.0
    if task.startswith("cheetah"):
        scale = 14 / sum(1000 * volume(model.geom_type[g], model.geom_size[g], True)
                         for g in range(model.ngeom) if model.geom_bodyid[g])
    for b in range(1, model.nbody):
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == b]
        masses = np.array([scale * 1000 * volume(model.geom_type[g], model.geom_size[g], True) for g in geoms])
        centre = sum(m * model.geom_pos[g] for m, g in zip(masses, geoms)) / masses.sum()
        tensor = np.zeros((3, 3))
        for m, g in zip(masses, geoms):
            rot = quat_to_matrix(model.geom_quat[g])
            d = model.geom_pos[g] - centre
            tensor += rot @ np.diag(legacy_geom_inertia(model.geom_type[g], model.geom_size[g], m)) @ rot.T
            tensor += m * (d @ d * np.eye(3) - np.outer(d, d))
        name = mujoco.mj_id2name(model.ptr if hasattr(model, "ptr") else model, mujoco.mjtObj.mjOBJ_BODY, b)
        assert model.body_mass[b] == pytest.approx(masses.sum(), rel=1e-9), name
        np.testing.assert_allclose(model.body_ipos[b], centre, atol=1e-9, err_msg=name)
        rot = quat_to_matrix(model.body_iquat[b])
        np.testing.assert_allclose(rot @ np.diag(model.body_inertia[b]) @ rot.T, tensor,
                                   rtol=1e-6, atol=1e-9 * np.abs(tensor).max(), err_msg=name)
        frame_moved = (not np.allclose(model.body_ipos[b], today.body_ipos[b], atol=1e-9) or
                       not np.allclose(np.abs(model.body_iquat[b]), np.abs(today.body_iquat[b]), atol=1e-6))
        assert frame_moved == (name in MOVED[task]), (name, model.body_ipos[b], today.body_ipos[b])


def test_tensorboard_is_read_in_the_order_written_not_by_name(tmp_path):
    """A run and its resume, written by one process in one second: the resumed writer's file ends
    in .10, the first one's in .9 (the order in which the in-process resume test failed after nine
    writers in its pytest worker). Read by name the resumed values come first and are purged by
    the older file; read in the order written, the resume's values replace the run's from its
    purge step on."""
    from torch.utils.tensorboard import SummaryWriter
    for purge, values in ((None, [1.0, 2.0, 3.0]), (2, [20.0, 30.0])):
        w = SummaryWriter(str(tmp_path), purge_step=purge)
        for step, v in zip(range(purge or 1, 4), values):
            w.add_scalar("x", v, step)
        w.close()
        time.sleep(0.01)
    files = sorted(os.listdir(tmp_path), key=lambda f: os.path.getmtime(tmp_path / f))
    stamp = files[0].split(".")[3]
    for f, n in zip(files, (9, 10)):  # the names one process gives its 10th and 11th writer in one second
        parts = f.split(".")
        parts[3], parts[-1] = stamp, str(n)
        os.rename(tmp_path / f, tmp_path / ".".join(parts))
    assert sorted(os.listdir(tmp_path))[0].endswith(".10")  # by name, the resume's file comes first
    assert tensorboard_scalars(str(tmp_path))["x"] == [(1, 1.0), (2, 20.0), (3, 30.0)]
