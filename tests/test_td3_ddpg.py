"""td3.py and ddpg.py: target smoothing, policy delay, exploration, a textbook SpinningUp reference,
and the outputs of a run as a user starts it."""
import concurrent.futures
import copy
import itertools
import json
import math
import os

import numpy as np
import pytest
import torch
import torch.nn as nn

import ddpg
import runlib
import td3
import helpers
from helpers import TINY, read_progress, run_dir, run_script, tensorboard_scalars

OBS, ACT, B = 5, 2, 32
LOW, HIGH = np.array([-2.0, 0.0]), np.array([2.0, 1.0])  # one symmetric, one shifted dimension


def make_agent(module, *flags, low=LOW, high=HIGH, seed=0):
    torch.manual_seed(seed)
    args = module.parse_args(["--batch-size", str(B), "--hidden-sizes", "64", "64", *flags])
    return module.Agent(OBS, ACT, low, high, args, torch.device("cpu"))


def random_batch(seed, low=LOW, high=HIGH):
    return helpers.random_batch(seed, OBS, ACT, B, low, high)


def params(module):
    return [p.detach().clone() for p in module.parameters()]


# --- target policy smoothing -----------------------------------------------------------------
@pytest.mark.parametrize("target_noise,noise_clip", [(0.2, 0.5), (2.0, 0.5), (0.5, 0.0), (0.3, 5.0), (0.0, 0.5)])
def test_target_smoothing_noise_within_clip_action_within_bounds(target_noise, noise_clip):
    torch.manual_seed(0)
    low, high = torch.tensor([-1.0, 0.0, -3.0]), torch.tensor([1.0, 2.0, -1.0])
    u = torch.rand(100_000, 3)
    u[:5000], u[5000:10000] = 0.0, 1.0  # target actions on the faces of the box too
    mu = low + u * (high - low)
    a2 = td3.smoothed_target_action(mu, target_noise, noise_clip, low, high)
    assert ((a2 >= low) & (a2 <= high)).all()
    # Clipping to the box only moves a2 towards mu (mu is inside), so |a2 - mu| <= |noise|.
    noise = (a2 - mu).abs()
    assert (noise <= noise_clip + 1e-6).all()
    interior = (mu - low > noise_clip) & (high - mu > noise_clip)  # where the box clip cannot act
    if target_noise == 0 or noise_clip == 0:
        assert torch.equal(a2, mu)
    elif target_noise > noise_clip:  # the clip binds: much of the noise sits exactly at +-noise_clip
        assert (noise[interior] > noise_clip - 1e-6).float().mean() > 0.5


def test_target_smoothing_noise_distribution_at_defaults():
    torch.manual_seed(1)
    mu = torch.zeros(200_000, 2)  # far from the bounds: no box clipping
    eps = td3.smoothed_target_action(mu, 0.2, 0.5, -torch.ones(2), torch.ones(2))
    assert abs(eps.mean().item()) < 0.005
    # N(0, 0.2) clipped (not truncated) at 2.5 sigma has std 0.2 * 0.98872
    assert eps.std().item() == pytest.approx(0.2 * 0.98872, rel=0.005)
    assert eps.abs().max().item() == pytest.approx(0.5)


# --- policy delay ----------------------------------------------------------------------------
@pytest.mark.parametrize("module,flags,delay", [(td3, [], 2), (td3, ["--policy-delay", "5"], 5), (ddpg, [], 1)])
def test_actor_and_targets_update_every_policy_delay_steps_of_a_block(module, flags, delay):
    agent = make_agent(module, *flags)
    watched = (agent.actor, agent.actor_targ, agent.qf_targ)
    for j in range(50):  # one block of update_every = 50 gradient steps
        before = [params(m) for m in watched]
        agent.update(random_batch(j), j)
        changed = [any(not torch.equal(p, q) for p, q in zip(b, m.parameters())) for b, m in zip(before, watched)]
        assert changed == [j % delay == 0] * 3, j
    assert agent.n_updates == 50
    assert agent.n_actor_updates == agent.n_target_updates == 50 // delay
    assert len(agent.logs["losses/qf_loss"]) == 50 and len(agent.logs["losses/actor_loss"]) == 50 // delay


def test_td3_paper_defaults_25_actor_and_target_updates_per_block():
    agent = make_agent(td3)
    assert agent.args.policy_delay == 2 and agent.args.update_every == 50
    for j in range(agent.args.update_every):
        agent.update(random_batch(j), j)
    assert (agent.n_updates, agent.n_actor_updates, agent.n_target_updates) == (50, 25, 25)
    agent = make_agent(ddpg)
    for j in range(agent.args.update_every):
        agent.update(random_batch(j), j)
    assert (agent.n_updates, agent.n_actor_updates, agent.n_target_updates) == (50, 50, 50)


# --- acting ----------------------------------------------------------------------------------
@pytest.mark.parametrize("module", [td3, ddpg])
def test_exploration_within_bounds_evaluation_deterministic(module):
    obs = np.random.default_rng(0).normal(size=(400, OBS)).astype(np.float32) * 3
    # Default noise 0.1: in action units on every dimension (SpinningUp does not scale it).
    agent = make_agent(module)
    explore = np.stack([agent.act(o) for o in obs])
    det = np.stack([agent.act(o, deterministic=True) for o in obs])
    assert explore.dtype == np.float32 and explore.shape == (400, ACT)
    assert (explore >= LOW).all() and (explore <= HIGH).all()
    assert (det >= LOW).all() and (det <= HIGH).all()
    noise = explore - det
    assert noise.std(0) == pytest.approx([0.1, 0.1], rel=0.15)
    # Same observation, same evaluation action, whatever random numbers are drawn in between.
    torch.manual_seed(123)
    np.random.seed(123)
    torch.randn(10)
    assert np.array_equal(det, np.stack([agent.act(o, deterministic=True) for o in obs]))
    # Large noise and a saturated actor: the clip to the box binds on both faces of each dimension.
    agent = make_agent(module, "--act-noise", "3")
    with torch.no_grad():
        agent.actor.net[-2].weight.mul_(100)
    explore = np.stack([agent.act(o) for o in obs])
    det = np.stack([agent.act(o, deterministic=True) for o in obs])
    assert (explore >= LOW).all() and (explore <= HIGH).all() and (det >= LOW).all() and (det <= HIGH).all()
    assert (explore == LOW).any(0).all() and (explore == HIGH).any(0).all()


# --- the update against a textbook SpinningUp implementation ---------------------------------
def critic_as_sequential(qf, i):
    """Critic i of the batched Critics module as the plain nn.Sequential MLP SpinningUp builds."""
    sizes = [w.shape[1] for w in qf.weights] + [1]  # weights[k]: (n, in, out)
    layers = []
    for k in range(len(sizes) - 1):
        layers += [nn.Linear(sizes[k], sizes[k + 1]), nn.ReLU()]
    net = nn.Sequential(*layers[:-1])
    with torch.no_grad():
        for k, lin in enumerate(m for m in net if isinstance(m, nn.Linear)):
            lin.weight.copy_(qf.weights[k][i].T)
            lin.bias.copy_(qf.biases[k][i][0])
    return net


class TextbookActorCritic(nn.Module):
    """SpinningUp's core.MLPActorCritic: pi(o) = act_limit * tanh-MLP(o), q_i(o, a) = MLP([o, a])."""

    def __init__(self, agent, n_q):
        super().__init__()
        self.pi_net = copy.deepcopy(agent.actor.net)
        self.act_limit = float(agent.actor.act_scale[0])
        self.qs = nn.ModuleList([critic_as_sequential(agent.qf, i) for i in range(n_q)])

    def pi(self, o):
        return self.act_limit * self.pi_net(o)

    def q(self, i, o, a):
        return torch.squeeze(self.qs[i](torch.cat([o, a], dim=-1)), -1)


def textbook_td3_update(ac, ac_targ, pi_optimizer, q_optimizer, data, timer, gamma=0.99, polyak=0.995,
                        target_noise=0.2, noise_clip=0.5, policy_delay=2):
    """SpinningUp's td3.py compute_loss_q / compute_loss_pi / update, line for line."""
    o, a, r, o2, d = data
    act_limit = ac.act_limit
    q_params = list(ac.qs.parameters())
    q1, q2 = ac.q(0, o, a), ac.q(1, o, a)
    with torch.no_grad():
        pi_targ = ac_targ.pi(o2)
        epsilon = torch.randn_like(pi_targ) * target_noise
        epsilon = torch.clamp(epsilon, -noise_clip, noise_clip)
        a2 = pi_targ + epsilon
        a2 = torch.clamp(a2, -act_limit, act_limit)
        q_pi_targ = torch.min(ac_targ.q(0, o2, a2), ac_targ.q(1, o2, a2))
        backup = r + gamma * (1 - d) * q_pi_targ
    loss_q = ((q1 - backup) ** 2).mean() + ((q2 - backup) ** 2).mean()
    q_optimizer.zero_grad()
    loss_q.backward()
    q_optimizer.step()
    if timer % policy_delay == 0:
        for p in q_params:
            p.requires_grad = False
        pi_optimizer.zero_grad()
        loss_pi = -ac.q(0, o, ac.pi(o)).mean()
        loss_pi.backward()
        pi_optimizer.step()
        for p in q_params:
            p.requires_grad = True
        with torch.no_grad():
            for p, p_targ in zip(ac.parameters(), ac_targ.parameters()):
                p_targ.data.mul_(polyak)
                p_targ.data.add_((1 - polyak) * p.data)


def textbook_ddpg_update(ac, ac_targ, pi_optimizer, q_optimizer, data, timer, gamma=0.99, polyak=0.995):
    """SpinningUp's ddpg.py compute_loss_q / compute_loss_pi / update, line for line."""
    o, a, r, o2, d = data
    q = ac.q(0, o, a)
    with torch.no_grad():
        q_pi_targ = ac_targ.q(0, o2, ac_targ.pi(o2))
        backup = r + gamma * (1 - d) * q_pi_targ
    loss_q = ((q - backup) ** 2).mean()
    q_optimizer.zero_grad()
    loss_q.backward()
    q_optimizer.step()
    for p in ac.qs.parameters():
        p.requires_grad = False
    pi_optimizer.zero_grad()
    loss_pi = -ac.q(0, o, ac.pi(o)).mean()
    loss_pi.backward()
    pi_optimizer.step()
    for p in ac.qs.parameters():
        p.requires_grad = True
    with torch.no_grad():
        for p, p_targ in zip(ac.parameters(), ac_targ.parameters()):
            p_targ.data.mul_(polyak)
            p_targ.data.add_((1 - polyak) * p.data)


def run_textbook(agent, module, batches, seed, **kw):
    n_q = 2 if module is td3 else 1
    ac = TextbookActorCritic(agent, n_q)
    ac_targ = copy.deepcopy(ac)
    for p in ac_targ.parameters():
        p.requires_grad = False
    pi_optimizer = torch.optim.Adam(ac.pi_net.parameters(), lr=1e-3)
    q_optimizer = torch.optim.Adam(itertools.chain(*(q.parameters() for q in ac.qs)), lr=1e-3)
    update = textbook_td3_update if module is td3 else textbook_ddpg_update
    torch.manual_seed(seed)
    for j, batch in enumerate(batches):
        update(ac, ac_targ, pi_optimizer, q_optimizer, batch, j, **kw)
    return ac, ac_targ


def max_difference(agent, ac, ac_targ):
    """Largest parameter difference between the agent and the textbook networks, targets included."""
    n_q = len(ac.qs)
    pairs = [(agent.actor.net, ac.pi_net), (agent.actor_targ.net, ac_targ.pi_net)]
    pairs += [(critic_as_sequential(qf, i), net.qs[i]) for qf, net in ((agent.qf, ac), (agent.qf_targ, ac_targ))
              for i in range(n_q)]
    return max((p - q).abs().max().item() for m1, m2 in pairs for p, q in zip(m1.parameters(), m2.parameters()))


@pytest.mark.parametrize("module", [td3, ddpg])
def test_update_matches_textbook_spinningup(module):
    bound = 2 * np.ones(ACT)  # SpinningUp's act_limit 2: exercises the scaling of the tanh actor
    agent = make_agent(module, low=-bound, high=bound)
    start = copy.deepcopy(agent)
    batches = [random_batch(100 + k, -bound, bound) for k in range(6)]
    ac, ac_targ = run_textbook(start, module, batches, seed=5)
    torch.manual_seed(5)  # the same target smoothing draws as the textbook run
    for j, batch in enumerate(batches):
        agent.update(batch, j)
    assert max_difference(agent, ac, ac_targ) < 1e-5
    # The comparison has power: the networks moved, and a slightly different algorithm is told apart.
    assert max_difference(start, ac, ac_targ) > 1e-3
    if module is td3:
        wrong = [dict(target_noise=0.0), dict(noise_clip=0.1), dict(policy_delay=1)]
    else:
        wrong = [dict(gamma=0.9), dict(polyak=0.9)]
    for kw in wrong:
        assert max_difference(agent, *run_textbook(start, module, batches, seed=5, **kw)) > 1e-4, kw


# --- flags -----------------------------------------------------------------------------------
def test_flags_and_spinningup_defaults():
    a = td3.parse_args([])
    assert (a.pi_lr, a.q_lr, a.act_noise, a.target_noise, a.noise_clip, a.policy_delay) == (1e-3, 1e-3, 0.1, 0.2, 0.5, 2)
    a = ddpg.parse_args([])
    assert (a.pi_lr, a.q_lr, a.act_noise) == (1e-3, 1e-3, 0.1)
    for module in (td3, ddpg):
        a = module.parse_args([])
        assert (a.hidden_sizes, a.steps_per_epoch, a.buffer_size, a.gamma, a.polyak, a.batch_size, a.start_steps,
                a.update_after, a.update_every, a.eval_episodes, a.max_ep_len, a.total_steps) == (
            [256, 256], 4000, 1_000_000, 0.99, 0.995, 100, 10000, 1000, 50, 10, 1000, 2_000_000)
        assert a.exp_name == module.__name__
    bad = [(td3, "--alpha"), (td3, "--lr"), (td3, "--autotune"), (ddpg, "--policy-delay"), (ddpg, "--target-noise"),
           (ddpg, "--noise-clip"), (ddpg, "--alpha")]
    for module, flag in bad:
        with pytest.raises(SystemExit) as e:
            module.parse_args([flag, "1"] if flag != "--autotune" else [flag])
        assert e.value.code == 2, (module, flag)


# --- as a user runs it -----------------------------------------------------------------------
ENVS = {"walker-stand": (24, 1.0), "HopperBulletEnv-v0": (15, 1.0), "Pendulum-v1": (3, 2.0)}  # obs dim, bound
SCRIPTS = ["td3.py", "ddpg.py"]


def runs_needed(item):
    """The tiny runs (script, env_id, variant) a selected test asks tiny_run for."""
    params = item.callspec.params if hasattr(item, "callspec") else {}
    key = (params.get("script", "td3.py"), params.get("env_id", "Pendulum-v1"))
    return [(*key, "a"), (*key, "b")] if item.originalname == "test_same_seed_same_progress_csv" else [(*key, "a")]


@pytest.fixture(scope="module")
def tiny_run(request, tmp_path_factory, one_thread):
    """Runs shared by the tests below. On first use, every run the selected tests need starts, two
    at a time (one thread each, 2 cores); tiny_run(script, env_id, variant) waits for one of them
    and returns (logdir, run directory, process)."""
    pool, futures = concurrent.futures.ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1)), {}

    def start(key):
        script, env_id, variant = key
        # here, not in the pool's threads: mktemp is not thread-safe (two threads creating the
        # xdist worker's base folder at once fail)
        logdir = tmp_path_factory.mktemp(f"{script[:-3]}_{variant}")
        return pool.submit(lambda: (logdir, run_dir(logdir, env_id, script[:-3]),
                                    run_script(script, logdir, "--env", env_id, *TINY, "--keep-checkpoint")))

    def run(script, env_id, variant="a"):
        if not futures:
            wanted = [key for item in request.session.items if item.module is request.module
                      and "tiny_run" in item.fixturenames for key in runs_needed(item)]
            for key in dict.fromkeys(wanted):
                futures[key] = start(key)
        key = (script, env_id, variant)
        if key not in futures:
            futures[key] = start(key)
        return futures[key].result()

    yield run
    pool.shutdown(wait=True, cancel_futures=True)


TAGS = {"eval/test_return", "eval/test_return_std", "eval/q_error", "charts/episodic_return",
        "charts/episodic_length", "charts/SPS", "losses/qf_loss", "losses/actor_loss", "losses/qf_values"}


@pytest.mark.parametrize("env_id", list(ENVS))
@pytest.mark.parametrize("script", SCRIPTS)
def test_smoke_outputs(tiny_run, script, env_id):
    _, path, p = tiny_run(script, env_id)
    name = script[:-3]
    assert "epoch 2  step 400/400" in p.stdout
    for f in ("progress.csv", "config.json", "checkpoint.pt", "final_model.pt"):
        assert os.path.exists(os.path.join(path, f)), f
    rows = read_progress(path, drop=())
    assert [r["epoch"] for r in rows] == [1, 2] and [r["step"] for r in rows] == [200, 400]
    assert list(rows[0])[:4] == ["epoch", "step", "test_return", "test_return_std"]
    assert {"q_error", "qf_loss", "actor_loss", "qf_values", "SPS", "time"} <= set(rows[0])
    assert "alpha" not in rows[0]
    assert all(math.isfinite(v) for r in rows for v in r.values())
    tags = tensorboard_scalars(path)
    assert TAGS <= set(tags), TAGS - set(tags)
    assert not any("alpha" in tag or "retro" in tag for tag in tags)
    assert all(math.isfinite(v) for tag in TAGS for _, v in tags[tag])
    assert [s for s, _ in tags["eval/test_return"]] == [200, 400]
    with open(os.path.join(path, "config.json")) as f:
        config = json.load(f)
    assert config["algo"] == name and config["args"]["env"] == env_id and "torch" in config["versions"]
    assert config["torch_threads"] == 1  # OMP_NUM_THREADS=1 (conftest) sets the count
    model = runlib.safe_load(os.path.join(path, "final_model.pt"))
    assert {"actor", "qf", "config"} <= set(model)
    ckpt = runlib.safe_load(os.path.join(path, "checkpoint.pt"))
    # SpinningUp's schedule: blocks of 50 gradient steps at t = 100, 150, ..., 350
    n_actor = 150 if name == "td3" else 300
    agent = ckpt["agent"]
    assert (agent["n_updates"], agent["n_actor_updates"], agent["n_target_updates"]) == (300, n_actor, n_actor)
    obs_dim, bound = ENVS[env_id]
    actions = ckpt["buffer"]["data"][:, obs_dim:-obs_dim - 2]  # rows are (o, a, r, o2, d)
    assert len(actions) == 400 and (actions.abs() <= bound).all()  # random, then exploring policy
    assert len(model["qf"]["weights.0"]) == (2 if name == "td3" else 1)


@pytest.mark.parametrize("script", SCRIPTS)
def test_same_seed_same_progress_csv(tiny_run, script):
    _, a, _ = tiny_run(script, "Pendulum-v1")
    _, b, _ = tiny_run(script, "Pendulum-v1", "b")
    assert read_progress(a) == read_progress(b) and len(read_progress(a)) == 2


def test_resume_continues_exactly(tiny_run, tmp_path):
    """td3.py stopped at step 200 and resumed reaches the uninterrupted run's results (ddpg.py
    shares this code, counters and RNG handling)."""
    _, a, _ = tiny_run("td3.py", "Pendulum-v1")
    assert TINY[:2] == ["--total-steps", "400"]
    run_script("td3.py", tmp_path, "--env", "Pendulum-v1", *TINY[2:], "--total-steps", "200", "--keep-checkpoint")
    p = run_script("td3.py", tmp_path, "--env", "Pendulum-v1", *TINY, "--resume")
    assert "resumed" in p.stdout
    assert read_progress(run_dir(tmp_path, "Pendulum-v1", "td3")) == read_progress(a)


def test_refuses_to_overwrite_a_run(tiny_run):
    logdir, path, _ = tiny_run("td3.py", "Pendulum-v1")
    before = open(os.path.join(path, "progress.csv")).read()
    p = run_script("td3.py", logdir, "--env", "Pendulum-v1", *TINY, check=False)
    assert p.returncode == 2 and "already holds a run, finished, its checkpoint kept: --resume with a larger" in p.stderr
    assert "Traceback" not in p.stderr
    assert open(os.path.join(path, "progress.csv")).read() == before
