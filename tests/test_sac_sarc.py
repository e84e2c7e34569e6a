"""sac.py and sarc.py: the retrospective term, the previous critic, the schedule, outputs."""
import copy
import math
import os

import numpy as np
import pytest
import torch
import torch.nn as nn

import runlib
import sac
import sarc
import helpers
from helpers import TINY, read_progress, run_dir, run_script, tensorboard_scalars

OBS, ACT, B = 5, 2, 8


def make_agent(module, *flags, seed=0):
    torch.manual_seed(seed)
    args = module.parse_args(["--batch-size", str(B), *flags])
    return module.Agent(OBS, ACT, -np.ones(ACT), np.ones(ACT), args, torch.device("cpu"))


def random_batch(seed):
    return helpers.random_batch(seed, OBS, ACT, B)


# --- the retrospective term ------------------------------------------------------------------
@pytest.mark.parametrize("kappa", [0.0, 1.0, 2.0])
def test_retrospective_term_hand_computed(kappa):
    q = torch.tensor([[1.0, -2.0, 0.5], [0.0, 3.0, -1.0]])
    q_prev = torch.tensor([[0.5, -2.0, 1.5], [0.0, 1.0, -1.5]])
    y = torch.tensor([2.0, -1.0, 0.0])
    loss, gap = sarc.retrospective_loss(q, q_prev, y, kappa, 1.0)
    # critic 1: mean|q-y| = (1+1+0.5)/3, mean|q-q_prev| = (0.5+0+1)/3, mean|y-q_prev| = (1.5+1+1.5)/3
    # critic 2: mean|q-y| = (2+4+1)/3,   mean|q-q_prev| = (0+2+0.5)/3, mean|y-q_prev| = (2+2+1.5)/3
    c1 = (kappa + 1) * 2.5 / 3 - kappa * 1.5 / 3 + kappa * 4.0 / 3
    c2 = (kappa + 1) * 7.0 / 3 - kappa * 2.5 / 3 + kappa * 5.5 / 3
    assert loss.item() == pytest.approx(c1 + c2, rel=1e-6)
    torch.testing.assert_close(gap, (q - q_prev).abs())


@pytest.mark.parametrize("kink", [0.0, 1.0, 0.5])
def test_kink_grad_is_derivative_at_zero_gap(kink):
    q = torch.tensor([[1.0, -2.0, 0.5, 4.0]], requires_grad=True)
    y = torch.tensor([2.0, -3.0, 0.5, 1.0])
    loss, _ = sarc.retrospective_loss(q, q.detach(), y, 2.0, kink)
    loss.backward()
    # d/dq of 3 mean|q-y| - 2 mean|q-q_prev| with |.|' = kink at the kink, sign(0) = 0 for |q-y|
    expected = (3 * torch.sign(q.detach() - y) - 2 * kink) / 4
    torch.testing.assert_close(q.grad, expected)


def test_prev_update_every_1_previous_critic_is_the_critic():
    """Algorithm 1 sets phi_prev <- phi after every step, so at every loss phi_prev is phi: the
    agent uses the critic itself, with no copy and no forward pass (the update equals a plain one
    that keeps a real copy: test_optimised_update_equals_plain_spinningup_update)."""
    agent = make_agent(sarc)
    start = [p.detach().clone() for p in agent.qf.parameters()]
    for step in range(6):
        agent.update(random_batch(step), step)
    assert all(p.requires_grad for p in agent.qf.parameters())  # freezing phi_prev must not freeze phi
    assert not any(torch.equal(p, s) for p, s in zip(agent.qf.parameters(), start))  # phi learns
    state = agent.state_dict()
    assert state["qf_prev"].keys() == state["qf"].keys()
    assert all(torch.equal(state["qf_prev"][k], v) for k, v in state["qf"].items())  # checkpointed phi_prev
    assert agent.logs["losses/retro_gap"][-1].item() == 0.0


def critic_grads_and_reference(kink, kappa=2.0):
    """The gradient of SARC's critic loss (what Agent.update steps on) vs the hand-derived one
    from a fresh copy; and the statistics the loss logs."""
    agent = make_agent(sarc, "--kink-grad", str(kink), "--kappa", str(kappa))
    ref_actor, ref_qf, ref_targ = (copy.deepcopy(m) for m in (agent.actor, agent.qf, agent.qf_targ))
    o, a, r, o2, d = batch = random_batch(42)
    torch.manual_seed(7)
    qf_loss, stats = agent.critic_loss(*batch, agent.log_alpha.detach().exp())
    got = torch.autograd.grad(qf_loss, agent.q_params)
    torch.manual_seed(7)  # same policy noise for the target action
    with torch.no_grad():
        a2, logp = ref_actor(o2)
        y = r + 0.99 * (1 - d) * (ref_targ(o2, a2).min(0).values - 0.2 * logp)
    q = ref_qf(o, a)
    base = ((q - y) ** 2).mean(1).sum() + (kappa + 1) * (q - y).abs().mean(1).sum()
    logged = (2 * kappa + 1) * (q - y).abs().mean(1).sum().item()  # q_prev == q, so |y - q_prev| = |q - y|
    return stats, got, ref_qf, base, q, logged


def test_kink_grad_0_gradient_is_mse_plus_l1():
    stats, got, ref_qf, base, _, logged = critic_grads_and_reference(0.0)
    want = torch.autograd.grad(base, list(ref_qf.parameters()))
    for g, w in zip(got, want):
        torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-6)
    assert stats["retro_loss"].item() == pytest.approx(logged, rel=1e-5)


def test_kink_grad_1_gradient_adds_minus_kappa_over_b_per_prediction():
    stats, got, ref_qf, base, q, logged = critic_grads_and_reference(1.0)
    # the extra term's gradient is -kappa/B on every prediction of both critics
    want = torch.autograd.grad(base - 2.0 * q.sum() / B, list(ref_qf.parameters()), retain_graph=True)
    for g, w in zip(got, want):
        torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-6)
    plain = torch.autograd.grad(base, list(ref_qf.parameters()))
    assert not all(torch.allclose(g, p) for g, p in zip(got, plain))  # the kink really matters
    assert stats["retro_loss"].item() == pytest.approx(logged, rel=1e-5)


def critic_grad(module, *flags, kappa=2.0, seed=42):
    """(gradient of the agent's critic loss w.r.t. its critics, the statistics it logs, and a fresh
    copy of the critics with q and y for that batch: what a hand-written loss is compared on)."""
    agent = make_agent(module, *flags)
    ref_actor, ref_qf, ref_targ = (copy.deepcopy(m) for m in (agent.actor, agent.qf, agent.qf_targ))
    o, a, r, o2, d = batch = random_batch(seed)
    torch.manual_seed(7)
    qf_loss, stats = agent.critic_loss(*batch, agent.log_alpha.detach().exp())
    got = torch.autograd.grad(qf_loss, agent.q_params)
    torch.manual_seed(7)
    with torch.no_grad():
        a2, logp = ref_actor(o2)
        y = r + 0.99 * (1 - d) * (ref_targ(o2, a2).min(0).values - 0.2 * logp)
    return got, stats, ref_qf, ref_qf(o, a), y


def assert_grads_equal(got, loss, params):
    want = torch.autograd.grad(loss, params, retain_graph=True)
    for g, w in zip(got, want):
        torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kappa", [0, 1, 2])
def test_sarc_gradient_is_mse_plus_pinball_at_tau(kappa):
    """docs/design.md section 3: at --kink-grad 1 with phi_prev = phi, SARC's critic loss has the gradient
    of MSE + (2 kappa + 2) pinball_tau(y - q), tau = (2 kappa + 1) / (2 kappa + 2), per critic."""
    got, _, ref_qf, q, y = critic_grad(sarc, "--kappa", str(kappa), "--kink-grad", "1", "--prev-update-every", "1")
    tau = (2 * kappa + 1) / (2 * kappa + 2)
    u = y - q
    pinball = (u * (tau - (u < 0).float())).mean(1)
    assert_grads_equal(got, (((q - y) ** 2).mean(1) + (2 * kappa + 2) * pinball).sum(), list(ref_qf.parameters()))


@pytest.mark.parametrize("kappa", [1, 2])
def test_sac_q_push_kappa_plus_l1_is_sarc(kappa):
    """sac.py --q-push kappa is the push of SARC's term alone: adding (kappa+1) mean|q - y| gives
    SARC's gradient; the push is logged and qf_loss = qf_mse + q_push."""
    want, _, _, _, _ = critic_grad(sarc, "--kappa", str(kappa))
    got, stats, ref_qf, q, y = critic_grad(sac, "--q-push", str(kappa))
    push = -kappa * q.mean(1).sum()
    assert stats["q_push"].item() == pytest.approx(push.item(), rel=1e-6)
    assert stats["qf_loss"].item() == pytest.approx(stats["qf_mse"].item() + push.item(), rel=1e-6)
    assert_grads_equal(got, ((q - y) ** 2).mean(1).sum() + push, list(ref_qf.parameters()))
    l1_grad = torch.autograd.grad((kappa + 1) * (q - y).abs().mean(1).sum(), list(ref_qf.parameters()))
    for g, l1, w in zip(got, l1_grad, want):
        torch.testing.assert_close(g + l1, w, rtol=1e-5, atol=1e-6)


def test_q_push_0_is_plain_sac():
    got, stats, ref_qf, q, y = critic_grad(sac, "--q-push", "0")
    assert set(stats) == {"qf_loss", "qf_values"}  # nothing added to the loss or the logs
    assert_grads_equal(got, ((q - y) ** 2).mean(1).sum(), list(ref_qf.parameters()))
    pushed, _, _, _, _ = critic_grad(sac, "--q-push", "2")
    assert not all(torch.allclose(g, p) for g, p in zip(got, pushed))


def test_sarc_q_push_adds_to_its_loss():
    base, _, _, _, _ = critic_grad(sarc, "--kink-grad", "0")
    got, stats, ref_qf, q, y = critic_grad(sarc, "--kink-grad", "0", "--q-push", "2")
    extra = torch.autograd.grad(-2 * q.mean(1).sum(), list(ref_qf.parameters()))
    for g, b, e in zip(got, base, extra):  # kink-grad 0 + push 2 = kink-grad 1, the same push
        torch.testing.assert_close(g, b + e, rtol=1e-5, atol=1e-6)
    kinked, _, _, _, _ = critic_grad(sarc, "--kink-grad", "1")
    for g, k in zip(got, kinked):
        torch.testing.assert_close(g, k, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("value", ["nan", "inf", "x"])
def test_q_push_refuses_nonsense(value, capsys):
    with pytest.raises(SystemExit) as e:
        sac.parse_args(["--q-push", value])
    assert e.value.code == 2 and "--q-push" in capsys.readouterr().err


def test_prev_update_every_5_lags():
    agent = make_agent(sarc, "--prev-update-every", "5")
    snapshots = [[p.detach().clone() for p in agent.qf.parameters()]]  # the initial critic
    for n in range(1, 13):
        agent.update(random_batch(n), n)
        snapshots.append([p.detach().clone() for p in agent.qf.parameters()])
        last = 5 * (n // 5)
        for prev, snap in zip(agent.qf_prev.parameters(), snapshots[last]):
            assert torch.equal(prev, snap), (n, last)
    assert agent.logs["losses/retro_gap"][-1].item() > 0  # genuinely lagged


def test_sarc_with_kappa_0_is_sac():
    """kappa 0 leaves (kappa+1) mean|q-y|: check the term, not equality with SAC."""
    a, b = make_agent(sac), make_agent(sarc, "--kappa", "0")
    assert all(torch.equal(p, q) for p, q in zip(a.qf.parameters(), b.qf.parameters()))
    batch = random_batch(3)
    torch.manual_seed(1)
    a.update(batch, 0)
    torch.manual_seed(1)
    b.update(batch, 0)
    assert b.logs["losses/qf_mse"][-1].item() == pytest.approx(a.logs["losses/qf_loss"][-1].item(), rel=1e-6)
    assert b.logs["losses/retro_loss"][-1].item() == pytest.approx(2 * b.logs["losses/retro_l1"][-1].item(), rel=1e-5)


@pytest.mark.parametrize("module", [sac, sarc])
def test_log_pi_is_the_actors_mean_log_prob_before_its_step(module):
    """log_pi: mean log pi(a|s) over the batch of the actor step (SpinningUp's LogPi), from the
    actor as it was before that step; computed again by hand from a copy and the same RNG draws."""
    agent = make_agent(module)
    ref = copy.deepcopy(agent)
    batch = random_batch(5)
    torch.manual_seed(11)
    agent.update(batch, 0)
    torch.manual_seed(11)
    ref.critic_loss(*batch, ref.log_alpha.detach().exp())  # draws a' ~ pi(s') first, as update does
    with torch.no_grad():
        _, logp = ref.actor(batch[0])
    assert agent.logs["losses/log_pi"][-1].item() == pytest.approx(logp.mean().item(), rel=1e-6)
    # a fresh tanh-Gaussian actor (std ~ e^0) is near uniform on [-1, 1]^2: mean log pi near -2 log 2
    assert -2 * math.log(2) - 0.5 < logp.mean().item() < -2 * math.log(2) + 1.0


def test_policy_delay_2_half_as_many_actor_updates():
    agent = make_agent(sac, "--policy-delay", "2")
    for j in range(50):
        agent.update(random_batch(j), j)
    assert len(agent.logs["losses/qf_loss"]) == 50 and len(agent.logs["losses/actor_loss"]) == 25


def test_actor_squashing_and_logprob():
    torch.manual_seed(0)
    actor = sac.Actor(OBS, ACT, [16], np.array([-2.0, 0.0]), np.array([2.0, 1.0]))
    obs = torch.randn(1000, OBS)
    pi, logp = actor(obs)
    assert (pi[:, 0].abs() <= 2).all() and (pi[:, 1] >= 0).all() and (pi[:, 1] <= 1).all()
    det1, _ = actor(obs[:3], deterministic=True)
    det2, _ = actor(obs[:3], deterministic=True)
    assert torch.equal(det1, det2)
    # log-prob equals torch.distributions with the tanh correction
    torch.manual_seed(1)
    pi, logp = actor(obs[:4])
    torch.manual_seed(1)
    h = actor.net(obs[:4])
    mu, log_std = actor.mu_layer(h), actor.log_std_layer(h).clamp(-20, 2)
    dist = torch.distributions.Normal(mu, log_std.exp())
    u = mu + log_std.exp() * torch.randn_like(mu)
    want = dist.log_prob(u).sum(-1) - torch.log(1 - torch.tanh(u) ** 2 + 1e-12).sum(-1)
    torch.testing.assert_close(logp, want, rtol=1e-4, atol=1e-4)


# --- the training loop -----------------------------------------------------------------------
def train_in_process(module, tmp_path, *flags):
    args = module.parse_args(["--logdir", str(tmp_path), "--keep-checkpoint", *flags])
    path = module.train(args)
    return path, runlib.safe_load(os.path.join(path, "checkpoint.pt"))


@pytest.mark.parametrize("total,after,every", [(730, 100, 50), (400, 0, 25), (1000, 1000, 50)])
def test_gradient_step_count_matches_spinningup(tmp_path, total, after, every):
    _, ckpt = train_in_process(sac, tmp_path, "--env", "Pendulum-v1", "--total-steps", str(total),
                               "--update-after", str(after), "--update-every", str(every), "--start-steps", "50",
                               "--steps-per-epoch", str(total), "--eval-episodes", "0", "--batch-size", "16")
    spinningup = sum(every for t in range(total) if t >= after and t % every == 0)
    assert ckpt["agent"]["n_updates"] == spinningup


def test_no_policy_action_until_start_steps(tmp_path, monkeypatch):
    calls = []
    real_act = sac.Agent.act
    monkeypatch.setattr(sac.Agent, "act", lambda self, o, deterministic=False: calls.append(deterministic)
                        or real_act(self, o, deterministic))
    train_in_process(sac, tmp_path, "--env", "Pendulum-v1", "--total-steps", "300", "--start-steps", "120",
                     "--update-after", "100", "--steps-per-epoch", "300", "--eval-episodes", "0")
    assert calls.count(False) == 300 - 120 - 1  # the policy acts for t = 121 .. 299


def episode_boundaries(ckpt, obs_dim):
    data = ckpt["buffer"]["data"]
    o, o2, d = data[:, :obs_dim], data[:, -obs_dim - 1:-1], data[:, -1]
    ends = [i for i in range(len(data) - 1) if not torch.equal(o2[i], o[i + 1])]
    return ends, d


def test_termination_stored_as_done_1_truncation_as_done_0(tmp_path):
    _, ckpt = train_in_process(sac, tmp_path / "h", "--env", "HopperBulletEnv-v0", "--total-steps", "300",
                               "--start-steps", "300", "--update-after", "300", "--steps-per-epoch", "300",
                               "--eval-episodes", "0")
    ends, d = episode_boundaries(ckpt, 15)
    assert len(ends) >= 3  # random actions make the hopper fall again and again
    assert torch.nonzero(d[:-1]).flatten().tolist() == ends
    _, ckpt = train_in_process(sac, tmp_path / "w", "--env", "walker-stand", "--total-steps", "2100",
                               "--start-steps", "2100", "--update-after", "2100", "--steps-per-epoch", "2100",
                               "--eval-episodes", "0")
    ends, d = episode_boundaries(ckpt, 24)
    assert ends == [999, 1999] and d.sum().item() == 0  # DMC time limits are truncations


# --- as a user runs it -----------------------------------------------------------------------
def test_same_seed_same_results_other_seed_differs(tmp_path):
    args = ["--env", "Pendulum-v1", *TINY]
    for name in ("a", "b"):
        run_script("sarc.py", tmp_path / name, *args)
    run_script("sarc.py", tmp_path / "c", *args, "--seed", "1")
    a = read_progress(run_dir(tmp_path / "a", "Pendulum-v1", "sarc"))
    b = read_progress(run_dir(tmp_path / "b", "Pendulum-v1", "sarc"))
    c = read_progress(run_dir(tmp_path / "c", "Pendulum-v1", "sarc", seed=1))
    assert a == b and len(a) == 2
    assert [r["test_return"] for r in a] != [r["test_return"] for r in c]


COMMON_TAGS = {"eval/test_return", "eval/test_return_std", "eval/q_error", "charts/episodic_return",
               "charts/episodic_length", "charts/SPS", "losses/qf_loss", "losses/actor_loss", "losses/qf_values",
               "losses/alpha", "losses/log_pi"}
SARC_TAGS = {"losses/retro_loss", "losses/retro_l1", "losses/retro_gap", "losses/qf_mse"}


@pytest.mark.parametrize("script", ["sac.py", "sarc.py"])
@pytest.mark.parametrize("env_id", ["walker-stand", "HopperBulletEnv-v0", "Pendulum-v1"])
def test_smoke_outputs(tmp_path, script, env_id):
    p = run_script(script, tmp_path, "--env", env_id, *TINY)
    name = script[:-3]
    path = run_dir(tmp_path, env_id, name)
    assert "epoch 2  step 400/400" in p.stdout
    for f in ("progress.csv", "config.json", "final_model.pt"):
        assert os.path.exists(os.path.join(path, f)), f
    assert not [f for f in os.listdir(path) if f.startswith("checkpoint")]  # removed at the end
    rows = read_progress(path, drop=())
    assert [r["epoch"] for r in rows] == [1, 2] and [r["step"] for r in rows] == [200, 400]
    assert list(rows[0])[:4] == ["epoch", "step", "test_return", "test_return_std"]
    assert all(math.isfinite(v) for r in rows for v in r.values())
    tags = tensorboard_scalars(path)
    want = COMMON_TAGS | (SARC_TAGS if name == "sarc" else set())
    assert want <= set(tags), want - set(tags)
    assert all(math.isfinite(v) for tag in want for _, v in tags[tag])
    assert [s for s, _ in tags["eval/test_return"]] == [200, 400]
    config = __import__("json").load(open(os.path.join(path, "config.json")))
    assert config["algo"] == name and config["args"]["env"] == env_id and "torch" in config["versions"]
    assert config["torch_threads"] == 1  # OMP_NUM_THREADS=1 (conftest) sets the count
    model = runlib.safe_load(os.path.join(path, "final_model.pt"))
    assert {"actor", "qf", "config"} <= set(model)


def test_progress_csv_gains_loss_columns_when_updates_begin(tmp_path):
    """An epoch that ends before the first gradient step has no losses: later rows add them."""
    path, _ = train_in_process(sac, tmp_path, "--env", "Pendulum-v1", "--total-steps", "300",
                               "--steps-per-epoch", "100", "--start-steps", "100", "--update-after", "150",
                               "--eval-episodes", "1", "--batch-size", "16")
    with open(os.path.join(path, "progress.csv")) as f:
        header, *rows = [line.rstrip("\n").split(",") for line in f]
    assert header[:4] == ["epoch", "step", "test_return", "test_return_std"] and header[-2:] == ["SPS", "time"]
    loss = header.index("qf_loss")
    assert [r[loss] == "" for r in rows] == [True, False, False] and all(len(r) == len(header) for r in rows)


def test_refuses_to_overwrite_a_run(tmp_path):
    args = ["--env", "Pendulum-v1", *TINY]
    run_script("sac.py", tmp_path, *args)
    before = open(os.path.join(run_dir(tmp_path, "Pendulum-v1", "sac"), "progress.csv")).read()
    p = run_script("sac.py", tmp_path, *args, check=False)
    assert p.returncode == 2 and "already holds a run, finished: choose another --exp-name" in p.stderr
    assert "Traceback" not in p.stderr
    assert open(os.path.join(run_dir(tmp_path, "Pendulum-v1", "sac"), "progress.csv")).read() == before


@pytest.mark.parametrize("module", [sac, sarc])
def test_autotune_from_alpha_0_is_refused_before_anything_is_written(tmp_path, capsys, module):
    # log alpha is what --autotune learns; from --alpha 0 it would start (and stay) at -inf
    with pytest.raises(SystemExit) as e:
        module.main(["--logdir", str(tmp_path), "--env", "Pendulum-v1", "--alpha", "0", "--autotune"])
    assert e.value.code == 2 and "--autotune needs --alpha > 0" in capsys.readouterr().err
    assert not os.listdir(tmp_path)
    assert module.Agent(OBS, ACT, -np.ones(ACT), np.ones(ACT), module.parse_args(["--alpha", "0"]),
                        torch.device("cpu")).log_alpha.exp().item() == 0.0  # fixed alpha 0: no entropy term


# --- the optimised update equals SpinningUp's, written the plain way -------------------------
def plain_critics(critics):
    """Two nn.Sequential MLPs (SpinningUp's MLPQFunction) holding the batched module's weights."""
    nets = []
    for i in range(len(critics.weights[0])):
        layers = []
        for k, (w, b) in enumerate(zip(critics.weights, critics.biases)):
            lin = nn.Linear(w.shape[1], w.shape[2])
            with torch.no_grad():
                lin.weight.copy_(w[i].T)
                lin.bias.copy_(b[i, 0])
            layers += [lin, nn.ReLU()] if k < len(critics.weights) - 1 else [lin]
        nets.append(nn.Sequential(*layers))
    return nets


def plain_step(actor, qs, q_targs, q_prevs, pi_opt, q_opt, batch, kappa=None):
    o, a, r, o2, d = batch
    with torch.no_grad():
        a2, logp_a2 = actor(o2)
        x2 = torch.cat([o2, a2], -1)
        backup = r + 0.99 * (1 - d) * (torch.min(q_targs[0](x2), q_targs[1](x2)).squeeze(-1) - 0.2 * logp_a2)
    x = torch.cat([o, a], -1)
    loss_q = 0
    for q, q_prev in zip(qs, q_prevs):
        pred = q(x).squeeze(-1)
        loss_q = loss_q + ((pred - backup) ** 2).mean()
        if kappa is not None:  # the retrospective term, |.| with slope 1 at 0
            with torch.no_grad():
                prev = q_prev(x).squeeze(-1)
            gap = pred - prev
            loss_q = loss_q + (kappa + 1) * (pred - backup).abs().mean() - kappa * torch.where(
                gap == 0, gap, gap.abs()).mean() + kappa * (backup - prev).abs().mean()
    q_opt.zero_grad()
    loss_q.backward()
    q_opt.step()
    for q in qs:
        q.requires_grad_(False)
    pi, logp_pi = actor(o)
    xp = torch.cat([o, pi], -1)
    loss_pi = (0.2 * logp_pi - torch.min(qs[0](xp), qs[1](xp)).squeeze(-1)).mean()
    pi_opt.zero_grad()
    loss_pi.backward()
    pi_opt.step()
    for q in qs:
        q.requires_grad_(True)
    with torch.no_grad():
        for q, q_targ in zip(qs, q_targs):
            for p, p_targ in zip(q.parameters(), q_targ.parameters()):
                p_targ.mul_(0.995)
                p_targ.add_((1 - 0.995) * p)
        for q, q_prev in zip(qs, q_prevs):
            q_prev.load_state_dict(q.state_dict())


@pytest.mark.parametrize("module", [sac, sarc])
def test_optimised_update_equals_plain_spinningup_update(module):
    agent = make_agent(module)
    actor = copy.deepcopy(agent.actor)
    qs, q_targs, q_prevs = plain_critics(agent.qf), plain_critics(agent.qf_targ), plain_critics(agent.qf)
    q_params = [p for q in qs for p in q.parameters()]
    pi_opt, q_opt = torch.optim.Adam(actor.parameters(), lr=1e-3), torch.optim.Adam(q_params, lr=1e-3)
    for step in range(6):
        batch = random_batch(100 + step)
        torch.manual_seed(step)
        agent.update(batch, step)
        torch.manual_seed(step)
        plain_step(actor, qs, q_targs, q_prevs, pi_opt, q_opt, batch, kappa=2.0 if module is sarc else None)
    for mine, plain in [(agent.qf, qs), (agent.qf_targ, q_targs)]:
        for got, want in zip(plain_critics(mine), plain):
            for p, w in zip(got.parameters(), want.parameters()):
                torch.testing.assert_close(p, w, rtol=1e-5, atol=1e-5)
    for p, w in zip(agent.actor.parameters(), actor.parameters()):
        torch.testing.assert_close(p, w, rtol=1e-5, atol=1e-5)
    moved = max((p - w).abs().max().item() for p, w in zip(agent.actor.parameters(), make_agent(module).actor.parameters()))
    assert moved > 1e-3  # six steps really changed the parameters being compared


# --- what no 100k run exercises: the defaults, a wrapped buffer, a lagged previous critic ------
def test_sac_and_sarc_defaults_are_spinningups():
    """SpinningUp's sac() defaults (spinup/algos/pytorch/sac/sac.py), written out here, and the
    paper's SARC settings (kappa 2, phi_prev <- phi after every step, the authors' derivative 1 at
    the kink); the total is the paper's 2M steps."""
    spinningup = dict(start_steps=10000, update_after=1000, update_every=50, steps_per_epoch=4000,
                      eval_episodes=10, batch_size=100, buffer_size=1_000_000, max_ep_len=1000, lr=1e-3,
                      alpha=0.2, gamma=0.99, polyak=0.995, hidden_sizes=[256, 256], total_steps=2_000_000,
                      policy_delay=1, autotune=False, q_push=0.0)
    for module in (sac, sarc):
        a = vars(module.parse_args([]))
        assert {k: a[k] for k in spinningup} == spinningup, module.__name__
    a = sarc.parse_args([])
    assert (a.kappa, a.prev_update_every, a.kink_grad) == (2.0, 1, 1.0)


@pytest.mark.parametrize("module", ["sac", "sarc", "td3", "ddpg"])
def test_replay_buffer_wraps_as_a_fifo(module):
    """23 rows into a buffer of 5 (it wraps four times): its rows, ptr, size and last_actions
    against a plain FIFO of the last 5 rows kept here; and its state saved and loaded mid-wrap."""
    import importlib
    m = importlib.import_module(module)
    rb = m.ReplayBuffer(2, 1, 5, torch.device("cpu"))
    fifo = []  # (slot it must sit in, row) of every row stored, newest last
    for t in range(23):
        o, a, r, o2, d = [t, t + 0.5], [-t / 100], t * 10.0, [t + 1, t + 1.5], float(t % 3 == 0)
        rb.store(np.array(o), np.array(a), r, np.array(o2), d)
        fifo.append([*o, *a, r, *o2, d])
        kept = fifo[-5:]
        assert rb.size == len(kept) and rb.ptr == (t + 1) % 5
        for i, row in enumerate(kept):  # the i-th oldest row kept sits in slot (t + 1 - len(kept) + i) % 5
            assert rb.data[(t + 1 - len(kept) + i) % 5].tolist() == pytest.approx(row)
        n = min(3, len(kept))
        assert rb.last_actions(n)[:, 0].tolist() == pytest.approx([row[2] for row in kept[-n:]])
    again = m.ReplayBuffer(2, 1, 5, torch.device("cpu"))
    again.load_state_dict(rb.state_dict())
    assert torch.equal(again.data, rb.data) and (again.ptr, again.size) == (rb.ptr, rb.size)
    torch.manual_seed(0)
    o, a, r, o2, d = rb.sample(1000)
    assert set(r.tolist()) == {row[3] for row in fifo[-5:]}  # samples only the 5 kept rows, all of them


def test_retrospective_loss_with_prev_update_every_5_reads_the_previous_copy():
    """With --prev-update-every 5, after 7 gradient steps phi_prev is the critic of step 5: the
    critic loss of step 8 equals MSE + (kappa+1) mean|q - y| - kappa mean|q - q_prev| + kappa
    mean|y - q_prev| with q_prev from a copy of the step-5 critic kept here (not from the
    agent's own qf_prev, nor its target)."""
    agent = make_agent(sarc, "--prev-update-every", "5")
    for n in range(1, 8):
        agent.update(random_batch(n), n)
        if n == 5:
            step5 = copy.deepcopy(agent.qf)
    o, a, r, o2, d = random_batch(99)
    alpha = agent.log_alpha.detach().exp()
    torch.manual_seed(7)
    loss, _ = agent.critic_loss(o, a, r, o2, d, alpha)
    torch.manual_seed(7)
    with torch.no_grad():
        a2, logp2 = agent.actor(o2)
        y = r + 0.99 * (1 - d) * (agent.qf_targ(o2, a2).min(0).values - alpha * logp2)
        q, q_prev = agent.qf(o, a), step5(o, a)
    k = 2.0
    by_hand = sum(((q[i] - y) ** 2).mean() + (k + 1) * (q[i] - y).abs().mean() - k * (q[i] - q_prev[i]).abs().mean()
                  + k * (y - q_prev[i]).abs().mean() for i in range(2))
    assert loss.item() == pytest.approx(by_hand.item(), rel=1e-5)
    assert not torch.allclose(q_prev, agent.qf_targ(o, a))  # the target would give another loss
