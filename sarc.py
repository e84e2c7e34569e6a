"""Soft Actor Retrospective Critic (SARC): SpinningUp's SAC with the retrospective regulariser
added to each critic's loss (the paper's Algorithm 1, additions in blue). One file, read top to
bottom: arguments, networks, replay buffer, losses and update, training loop with evaluation.
The run's bookkeeping (checkpoints, resume, logs, the evaluation process) is runlib.py's.

    python sarc.py --env walker-walk --seed 0

`diff sac.py sarc.py` shows exactly what SARC adds: the retrospective term, the previous
critics phi_prev and their flags (docs/design.md section 3).

Every default is SpinningUp's (the paper keeps them; docs/design.md section 2). Outputs go to
{logdir}/{env}__{exp_name}__s{seed}/: TensorBoard events, progress.csv (one row per epoch),
config.json, final_model.pt, and while it runs checkpoint.pt (the latest, for --resume; removed at
the end unless --keep-checkpoint).
"""
import collections
import os

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import runlib
from runlib import adam_step, finite_float, nonneg_float, nonneg_int, pos_float, pos_int, unit_float

ALGO = os.path.splitext(os.path.basename(__file__))[0]


# ---------------------------------------------------------------------------------------------
# Arguments
# ---------------------------------------------------------------------------------------------
def parse_args(argv=None):
    p = runlib.Parser(__doc__)
    a = p.add_argument
    a("--env", default="walker-walk", help="task: DMC 'domain-task', PyBullet or gymnasium id")
    a("--seed", type=nonneg_int, default=0, help="seeds python, numpy, torch and the envs (unless --env-seed)")
    a("--env-seed", type=nonneg_int, help="seed of the training env, its action space and the test env (default: "
      "--seed; the test env --seed + 10000). The authors' runs: dmc2gym's default 1, the same in every run")
    a("--total-steps", type=pos_int, default=2_000_000, help="environment steps (paper: 2M)")
    a("--steps-per-epoch", type=pos_int, default=4000, help="evaluation and logging cadence (SpinningUp)")
    a("--eval-episodes", type=nonneg_int, default=10, help="deterministic test episodes per epoch (SpinningUp)")
    a("--start-steps", type=nonneg_int, default=10000, help="uniform random actions while t <= this (SpinningUp)")
    a("--update-after", type=nonneg_int, default=1000, help="no gradient step before this many env steps (SpinningUp)")
    a("--update-every", type=pos_int, default=50, help="every this many env steps, as many gradient steps (SpinningUp)")
    a("--batch-size", type=pos_int, default=100, help="minibatch size (SpinningUp)")
    a("--buffer-size", type=pos_int, default=1_000_000, help="replay capacity (SpinningUp)")
    a("--gamma", type=unit_float, default=0.99, help="discount (SpinningUp)")
    a("--polyak", type=unit_float, default=0.995, help="fraction of the target kept at each update (SpinningUp)")
    a("--hidden-sizes", type=pos_int, nargs="+", default=[256, 256], help="actor and critic MLP (SpinningUp; Fig. 5: 400 300)")
    a("--max-ep-len", type=pos_int, default=1000, help="episode horizon (SpinningUp)")
    a("--time-limit-done", action="store_true", help="store the end of an episode at the env's own time limit, "
      "where that comes before --max-ep-len, as done (the authors' loop: old gym's done, e.g. ReacherBulletEnv-v0's "
      "150 steps; off: bootstrapped through, as a truncation)")
    a("--lr", type=pos_float, default=1e-3, help="actor and critic Adam learning rate (SpinningUp)")
    a("--alpha", type=nonneg_float, default=0.2, help="entropy coefficient, fixed (SpinningUp; paper Fig. 3: 0.1, 0.4)")
    a("--autotune", action="store_true", help="learn alpha towards entropy -|A| (off: the paper keeps alpha fixed)")
    a("--policy-delay", type=pos_int, default=1, help="actor step on every n-th critic step (2 = the paper's delayed SAC)")
    a("--q-push", type=finite_float, default=0.0, help="C: adds -C mean(q) per critic to the critic loss (not in "
      "the paper; C = kappa is the push SARC exerts at --kink-grad 1, without its L1 part; docs/design.md section 3)")
    a("--kappa", type=nonneg_float, default=2.0, help="weight of the retrospective term (paper: 2 on every task)")
    a("--prev-update-every", type=pos_int, default=1, help="phi_prev <- phi every this many gradient steps (Algorithm 1: 1)")
    a("--kink-grad", type=float, default=1.0, help="derivative of |q - q_prev| at q == q_prev (1 reproduces the "
      "authors' results; 0 is PyTorch's abs convention, under which the term vanishes when prev-update-every is 1)")
    p.add_run_flags(ALGO)  # --logdir, --exp-name, --resume, --device, ... (runlib.py)
    return p.parse_args(argv)


# ---------------------------------------------------------------------------------------------
# Networks
# ---------------------------------------------------------------------------------------------
def mlp(sizes, out_act=nn.Identity):
    layers = []
    for j in range(len(sizes) - 1):
        layers += [nn.Linear(sizes[j], sizes[j + 1]), nn.ReLU() if j < len(sizes) - 2 else out_act()]
    return nn.Sequential(*layers)


LOG_STD_MIN, LOG_STD_MAX = -20, 2  # SpinningUp's clamp


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy (SpinningUp's SquashedGaussianMLPActor)."""

    def __init__(self, obs_dim, act_dim, hidden_sizes, act_low, act_high):
        super().__init__()
        self.net = mlp([obs_dim, *hidden_sizes], nn.ReLU)
        self.mu_layer = nn.Linear(hidden_sizes[-1], act_dim)
        self.log_std_layer = nn.Linear(hidden_sizes[-1], act_dim)
        # tanh output in [-1, 1] mapped onto the action box (SpinningUp: * act_limit)
        self.register_buffer("act_scale", torch.as_tensor((act_high - act_low) / 2, dtype=torch.float32))
        self.register_buffer("act_bias", torch.as_tensor((act_high + act_low) / 2, dtype=torch.float32))

    def forward(self, obs, deterministic=False, with_logprob=True):
        h = self.net(obs)
        mu = self.mu_layer(h)
        if deterministic:
            return torch.tanh(mu) * self.act_scale + self.act_bias, None
        log_std = torch.clamp(self.log_std_layer(h), LOG_STD_MIN, LOG_STD_MAX)
        eps = torch.randn_like(mu)
        u = mu + log_std.exp() * eps  # reparameterised sample
        logp = None
        if with_logprob:
            # Gaussian log-density of u, then the tanh change of variables in the numerically
            # stable form of SAC's appendix C (SpinningUp's expression).
            logp = (-0.5 * eps.pow(2) - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
            logp = logp - (2 * (np.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return torch.tanh(u) * self.act_scale + self.act_bias, logp


class Critics(nn.Module):
    """The twin Q-functions Q_phi_1, Q_phi_2 as one module: each layer's weights are stacked
    along a leading critic axis so both critics run in one batched matmul per layer. Each critic
    is initialised exactly like its own nn.Linear MLP (SpinningUp's MLPQFunction)."""

    def __init__(self, obs_dim, act_dim, hidden_sizes, n=2):
        super().__init__()
        nets = [mlp([obs_dim + act_dim, *hidden_sizes, 1]) for _ in range(n)]
        linears = [[m for m in net if isinstance(m, nn.Linear)] for net in nets]
        self.weights = nn.ParameterList(
            [nn.Parameter(torch.stack([ls[k].weight.detach().T for ls in linears])) for k in range(len(linears[0]))])
        self.biases = nn.ParameterList(
            [nn.Parameter(torch.stack([ls[k].bias.detach()[None] for ls in linears])) for k in range(len(linears[0]))])

    def forward(self, obs, act):
        """Q-values of every critic, shape (n, batch)."""
        x = torch.cat([obs, act], -1).expand(len(self.weights[0]), -1, -1)
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if k < len(self.weights) - 1:
                x = F.relu(x)
        return x.squeeze(-1)


# ---------------------------------------------------------------------------------------------
# Replay buffer
# ---------------------------------------------------------------------------------------------
class ReplayBuffer:
    """FIFO buffer of (o, a, r, o2, d) rows in one preallocated tensor on the training device,
    so a minibatch is one index operation and a few views."""

    def __init__(self, obs_dim, act_dim, size, device):
        self.dims = (obs_dim, act_dim, 1, obs_dim, 1)
        self.data = torch.zeros(size, sum(self.dims), dtype=torch.float32, device=device)
        self.ptr, self.size, self.max_size = 0, 0, size

    def store(self, o, a, r, o2, d):
        row = np.concatenate([o, a, [r], o2, [d]]).astype(np.float32)
        self.data[self.ptr] = torch.from_numpy(row)
        self.ptr = (self.ptr + 1) % self.max_size
        self.size = min(self.size + 1, self.max_size)

    def last_actions(self, n):
        """Actions of the n most recent transitions, oldest first (to replay an episode)."""
        idx = [(self.ptr - n + i) % self.max_size for i in range(n)]
        o_dim, a_dim = self.dims[:2]
        return self.data[idx, o_dim:o_dim + a_dim].cpu().numpy()

    def sample(self, batch_size):
        idx = torch.randint(0, self.size, (batch_size,), device=self.data.device)
        o, a, r, o2, d = self.data[idx].split(self.dims, dim=1)
        return o, a, r.squeeze(1), o2, d.squeeze(1)

    def state_dict(self):
        # a compact copy: saving a view would write the whole preallocated storage
        return {"data": self.data[:self.size].to("cpu", copy=True), "ptr": self.ptr, "size": self.size}

    def load_state_dict(self, state):
        self.data[:state["size"]] = state["data"].to(self.data.device)
        self.ptr, self.size = state["ptr"], state["size"]


# ---------------------------------------------------------------------------------------------
# Losses and update
# ---------------------------------------------------------------------------------------------
def retrospective_loss(q, q_prev, y, kappa, kink_grad):
    """L_ret = (kappa+1) mean|q - y| - kappa mean|q - q_prev|, per critic, summed over critics, plus
    the authors' kappa mean|y - q_prev| (no gradient: y and q_prev are constants). |q - q_prev| has
    derivative kink_grad where q == q_prev. Returns the loss and |q - q_prev|."""
    gap = q - q_prev
    gap_abs = torch.where(gap == 0, kink_grad * gap, gap.abs())  # value |gap|, slope kink_grad at 0
    per_critic = ((kappa + 1) * (q - y).abs() - kappa * gap_abs).mean(1) + kappa * (y - q_prev).abs().mean(1)
    return per_critic.sum(), gap_abs


class Agent:
    """Actor, twin critics, their targets and previous copies, optimizers, and one gradient step of SARC."""

    def __init__(self, obs_dim, act_dim, act_low, act_high, args, device):
        self.args = args
        self.actor = Actor(obs_dim, act_dim, args.hidden_sizes, act_low, act_high).to(device)
        self.qf = Critics(obs_dim, act_dim, args.hidden_sizes).to(device)
        self.qf_targ = Critics(obs_dim, act_dim, args.hidden_sizes).to(device)
        self.qf_targ.load_state_dict(self.qf.state_dict())  # phi_targ <- phi
        self.qf_targ.requires_grad_(False)
        if args.prev_update_every == 1:  # phi_prev <- phi after every step: at every loss phi_prev is phi
            self.qf_prev = self.qf
        else:
            self.qf_prev = Critics(obs_dim, act_dim, args.hidden_sizes).to(device)
            self.qf_prev.load_state_dict(self.qf.state_dict())  # phi_prev <- phi (the initial critic)
            self.qf_prev.requires_grad_(False)
        self.pi_params, self.q_params = list(self.actor.parameters()), list(self.qf.parameters())
        self.targ_params = list(self.qf_targ.parameters())
        self.pi_opt = torch.optim.Adam(self.pi_params, lr=args.lr, fused=True)
        self.q_opt = torch.optim.Adam(self.q_params, lr=args.lr, fused=True)
        self.log_alpha = torch.tensor(float(np.log(args.alpha)) if args.alpha > 0 else -np.inf,
                                      device=device, requires_grad=args.autotune)
        if args.autotune:
            self.target_entropy = -float(act_dim)
            self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=args.lr)
        if args.compile or args.cudagraphs:
            runlib.compile_losses(self, args)
        self.n_updates = 0
        self.logs = collections.defaultdict(list)  # per-step tensors, reduced once per epoch

    def critic_loss(self, o, a, r, o2, d, alpha):
        """MSE of each critic to the target y(r, s', d) plus its retrospective term, summed over the
        two; and the statistics logged."""
        # Target with a fresh action from the current policy at s'.
        with torch.no_grad():
            a2, logp_a2 = self.actor(o2)
            q_targ = self.qf_targ(o2, a2).min(0).values
            y = r + self.args.gamma * (1 - d) * (q_targ - alpha * logp_a2)
        q = self.qf(o, a)
        # With --prev-update-every 1, phi_prev is phi, so q_prev equals q bit for bit and the previous
        # critic's forward pass is skipped.
        q_prev = q.detach() if self.qf_prev is self.qf else self.qf_prev(o, a)
        retro_loss, gap_abs = retrospective_loss(q, q_prev, y, self.args.kappa, self.args.kink_grad)
        qf_mse = ((q - y) ** 2).mean(1).sum()
        qf_loss, stats = qf_mse + retro_loss, {"qf_values": q.detach().mean(), "qf_mse": qf_mse.detach(),
                                               "retro_loss": retro_loss.detach(), "retro_l1": (q - y).detach().abs().mean(),
                                               "retro_gap": gap_abs.detach().mean()}
        if self.args.q_push:  # -C mean(q) per critic: a constant upward pull on every q (docs/design.md section 3)
            q_push = -self.args.q_push * q.mean(1).sum()
            qf_loss = qf_loss + q_push
            stats.update(qf_mse=qf_mse.detach(), q_push=q_push.detach())
        return qf_loss, {"qf_loss": qf_loss.detach(), **stats}

    def actor_loss(self, o, alpha):
        """alpha log pi(a|s) - min_i Q_phi_i(s, a) for a fresh a ~ pi(.|s); and log pi."""
        pi, logp_pi = self.actor(o)
        q_pi = self.qf(o, pi).min(0).values
        return (alpha * logp_pi - q_pi).mean(), logp_pi.detach()

    def update(self, batch, j):
        """One gradient step on a minibatch; j numbers the step within its block (policy delay)."""
        args, logs = self.args, self.logs
        if args.cudagraphs:  # a new step: the graphs may reuse the previous step's output memory
            torch.compiler.cudagraph_mark_step_begin()
        alpha = self.log_alpha.detach().exp()

        # Critic step.
        qf_loss, stats = self.critic_loss(*batch, alpha)
        adam_step(self.q_opt, torch.autograd.grad(qf_loss, self.q_params))

        # Actor step on every policy_delay-th critic step, the critics frozen (SpinningUp) so no
        # gradient is computed for them.
        if j % args.policy_delay == 0:
            self.qf.requires_grad_(False)
            actor_loss, logp_pi = self.actor_loss(batch[0], alpha)
            adam_step(self.pi_opt, torch.autograd.grad(actor_loss, self.pi_params))
            self.qf.requires_grad_(True)
            # mean log pi(a|s) (SpinningUp's LogPi): at -act_dim*log 2 the policy is uniform on the
            # action box, and a critic that sees no reward holds alpha*(-log_pi)/(1-gamma).
            stats.update(actor_loss=actor_loss.detach(), log_pi=logp_pi.mean())
            if args.autotune:
                alpha_loss = -(self.log_alpha * (logp_pi + self.target_entropy)).mean()
                self.alpha_opt.zero_grad(set_to_none=True)
                alpha_loss.backward()
                self.alpha_opt.step()
                stats["alpha_loss"] = alpha_loss.detach()
        stats["alpha"] = alpha
        for k, v in stats.items():
            logs[f"losses/{k}"].append(v.clone() if args.cudagraphs else v)

        # Targets follow every critic step: phi_targ <- polyak * phi_targ + (1 - polyak) * phi.
        with torch.no_grad():
            torch._foreach_lerp_(self.targ_params, self.q_params, 1 - args.polyak)
        self.n_updates += 1
        if self.qf_prev is not self.qf and self.n_updates % args.prev_update_every == 0:  # phi_prev <- phi
            with torch.no_grad():
                torch._foreach_copy_(list(self.qf_prev.parameters()), self.q_params)

    @torch.inference_mode()
    def act(self, obs, deterministic=False):
        obs = torch.as_tensor(obs, dtype=torch.float32, device=self.actor.act_scale.device)
        return self.actor(obs, deterministic, with_logprob=False)[0].cpu().numpy()

    @torch.inference_mode()
    def q_value(self, obs, act):
        """min_i Q_phi_i(s, a): the value the actor maximises, compared with Monte-Carlo returns."""
        dev = self.actor.act_scale.device
        obs, act = (torch.as_tensor(x, dtype=torch.float32, device=dev)[None] for x in (obs, act))
        return self.qf(obs, act).min(0).values.item()

    def modules(self):
        mods = dict(actor=self.actor, qf=self.qf, qf_targ=self.qf_targ, qf_prev=self.qf_prev, pi_opt=self.pi_opt,
                    q_opt=self.q_opt)
        if self.args.autotune:
            mods["alpha_opt"] = self.alpha_opt
        return mods

    def state_dict(self):
        state = {k: m.state_dict() for k, m in self.modules().items()}
        return {**state, "log_alpha": self.log_alpha.detach().clone(), "n_updates": self.n_updates}

    def load_state_dict(self, state):
        for k, m in self.modules().items():
            m.load_state_dict(state[k])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.n_updates = state["n_updates"]


# ---------------------------------------------------------------------------------------------
# Training loop
# ---------------------------------------------------------------------------------------------
def train(args):
    if args.update_every % args.policy_delay:
        raise runlib.RunError("--update-every must be a multiple of --policy-delay")
    if args.autotune and args.alpha == 0:  # log alpha is what is learned, and log 0 = -inf stays -inf
        raise runlib.RunError("--autotune needs --alpha > 0: its value is where the learned alpha starts "
                              "(--alpha 0 is meaningful only fixed: no entropy term)")
    run = runlib.Run(args, ALGO)  # the run directory (or --resume's checkpoint), device, threads, seeds
    env = run.make_env()
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = Agent(obs_dim, act_dim, env.action_space.low, env.action_space.high, args, run.device)
    rb = ReplayBuffer(obs_dim, act_dim, args.buffer_size, run.device)
    t, o, ep_ret, ep_len = run.start(env, agent, rb)  # step 0, or where the checkpoint left off
    with run:  # an evaluation that finished before an error still reaches progress.csv
        while t < args.total_steps:
            # Uniform random actions while t <= start_steps (SpinningUp's `t > start_steps` test).
            a = agent.act(o) if t > args.start_steps else env.action_space.sample()
            o2, r, terminated, truncated, _ = env.step(a)
            ep_ret, ep_len = ep_ret + r, ep_len + 1
            # Only a true termination is stored as done: time limits are bootstrapped through
            # (SpinningUp also ignores a done at exactly max_ep_len). --time-limit-done: the
            # env's own earlier limit is done too, as old gym's done was in SpinningUp's loop.
            done = terminated or (truncated and args.time_limit_done)
            rb.store(o, a, r, o2, float(done and ep_len < args.max_ep_len))
            o = o2
            if terminated or truncated or ep_len == args.max_ep_len:
                run.log_episode(t + 1, ep_ret, ep_len)
                o, ep_ret, ep_len = run.reset(env), 0.0, 0

            if t >= args.update_after and t % args.update_every == 0:
                for j in range(args.update_every):
                    agent.update(rb.sample(args.batch_size), j)
            t += 1
            run.step(t)

            if t % args.steps_per_epoch == 0:  # the epoch's statistics, then its test episodes
                run.end_epoch(t, agent)
            if t % args.checkpoint_every == 0 or t == args.total_steps or run.stopped:  # stopped: exit 75 after it
                run.checkpoint(t, o, ep_ret, ep_len, agent, rb)
    return run.finish(agent)


def main(argv=None):
    runlib.main(train, parse_args(argv), ALGO)


if __name__ == "__main__":
    main()
