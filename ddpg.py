"""Deep Deterministic Policy Gradient (DDPG), as in OpenAI SpinningUp's PyTorch implementation:
a baseline of "SARC: Soft Actor Retrospective Critic". One file, read top to bottom: arguments,
networks, replay buffer, losses and update, training loop with evaluation. The run's bookkeeping
(checkpoints, resume, logs, the evaluation process) is runlib.py's.

    python ddpg.py --env walker-walk --seed 0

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
from runlib import adam_step, nonneg_float, nonneg_int, pos_float, pos_int, unit_float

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
    a("--pi-lr", type=pos_float, default=1e-3, help="actor Adam learning rate (SpinningUp)")
    a("--q-lr", type=pos_float, default=1e-3, help="critic Adam learning rate (SpinningUp)")
    a("--act-noise", type=nonneg_float, default=0.1, help="std of the Gaussian exploration noise, in action units (SpinningUp)")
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


class Actor(nn.Module):
    """Deterministic policy mu_theta(s) (SpinningUp's MLPActor): an MLP ending in tanh, mapped onto
    the action box."""

    def __init__(self, obs_dim, act_dim, hidden_sizes, act_low, act_high):
        super().__init__()
        self.net = mlp([obs_dim, *hidden_sizes, act_dim], nn.Tanh)
        # tanh output in [-1, 1] mapped onto the action box (SpinningUp: * act_limit)
        self.register_buffer("act_scale", torch.as_tensor((act_high - act_low) / 2, dtype=torch.float32))
        self.register_buffer("act_bias", torch.as_tensor((act_high + act_low) / 2, dtype=torch.float32))

    def forward(self, obs):
        return self.net(obs) * self.act_scale + self.act_bias


class Critics(nn.Module):
    """n Q-functions as one module (DDPG: n=1, its single Q_phi; SAC and TD3: the twin critics):
    each layer's weights are stacked along a leading critic axis so all critics run in one batched
    matmul per layer. Each critic is initialised exactly like its own nn.Linear MLP (SpinningUp's
    MLPQFunction)."""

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
class Agent:
    """Actor, one critic, their targets and optimizers, and one gradient step of DDPG."""

    def __init__(self, obs_dim, act_dim, act_low, act_high, args, device):
        self.args = args
        self.actor = Actor(obs_dim, act_dim, args.hidden_sizes, act_low, act_high).to(device)
        self.qf = Critics(obs_dim, act_dim, args.hidden_sizes, n=1).to(device)
        self.actor_targ = Actor(obs_dim, act_dim, args.hidden_sizes, act_low, act_high).to(device)
        self.actor_targ.load_state_dict(self.actor.state_dict())  # theta_targ <- theta
        self.actor_targ.requires_grad_(False)
        self.qf_targ = Critics(obs_dim, act_dim, args.hidden_sizes, n=1).to(device)
        self.qf_targ.load_state_dict(self.qf.state_dict())  # phi_targ <- phi
        self.qf_targ.requires_grad_(False)
        self.act_low, self.act_high = (torch.as_tensor(x, dtype=torch.float32, device=device) for x in (act_low, act_high))
        self.pi_params, self.q_params = list(self.actor.parameters()), list(self.qf.parameters())
        self.targ_params = [*self.actor_targ.parameters(), *self.qf_targ.parameters()]
        self.followed_params = [*self.pi_params, *self.q_params]  # what the targets follow
        self.pi_opt = torch.optim.Adam(self.pi_params, lr=args.pi_lr, fused=True)
        self.q_opt = torch.optim.Adam(self.q_params, lr=args.q_lr, fused=True)
        if args.compile or args.cudagraphs:
            runlib.compile_losses(self, args)
        self.n_updates, self.n_actor_updates, self.n_target_updates = 0, 0, 0
        self.logs = collections.defaultdict(list)  # per-step tensors, reduced once per epoch

    def critic_loss(self, o, a, r, o2, d):
        """MSE against the target y(r, s', d) (SpinningUp's loss_q); and the statistics logged."""
        # Target: the target critic at the target actor's action at s'.
        with torch.no_grad():
            q_targ = self.qf_targ(o2, self.actor_targ(o2))[0]
            y = r + self.args.gamma * (1 - d) * q_targ
        q = self.qf(o, a)
        qf_loss = ((q - y) ** 2).mean(1).sum()
        return qf_loss, {"qf_loss": qf_loss.detach(), "qf_values": q.detach().mean()}

    def actor_loss(self, o):
        """-Q_phi(s, mu(s)) (SpinningUp)."""
        return -self.qf(o, self.actor(o))[0].mean()

    def update(self, batch, j):
        """One gradient step on a minibatch (j, the step's number within its block, is unused:
        DDPG has no policy delay)."""
        args, logs = self.args, self.logs
        if args.cudagraphs:  # a new step: the graphs may reuse the previous step's output memory
            torch.compiler.cudagraph_mark_step_begin()

        # Critic step.
        qf_loss, stats = self.critic_loss(*batch)
        adam_step(self.q_opt, torch.autograd.grad(qf_loss, self.q_params))

        # Actor step on every critic step, maximising Q_phi(s, mu(s)) with the critic frozen
        # (SpinningUp) so no gradient is computed for it; then both targets follow:
        # targ <- polyak * targ + (1 - polyak) * current, for the actor and the critic.
        self.qf.requires_grad_(False)
        actor_loss = self.actor_loss(batch[0])
        adam_step(self.pi_opt, torch.autograd.grad(actor_loss, self.pi_params))
        self.qf.requires_grad_(True)
        stats["actor_loss"] = actor_loss.detach()
        self.n_actor_updates += 1
        with torch.no_grad():
            torch._foreach_lerp_(self.targ_params, self.followed_params, 1 - args.polyak)
        self.n_target_updates += 1
        for k, v in stats.items():
            logs[f"losses/{k}"].append(v.clone() if args.cudagraphs else v)
        self.n_updates += 1

    @torch.inference_mode()
    def act(self, obs, deterministic=False):
        """mu(s); for exploration plus N(0, act_noise) noise, clipped to the action box
        (SpinningUp's get_action: the noise is in action units, not scaled by the bound)."""
        obs = torch.as_tensor(obs, dtype=torch.float32, device=self.actor.act_scale.device)
        a = self.actor(obs)
        if not deterministic:
            a = torch.clamp(a + self.args.act_noise * torch.randn_like(a), self.act_low, self.act_high)
        return a.cpu().numpy()

    @torch.inference_mode()
    def q_value(self, obs, act):
        """Q_phi(s, a) (the min over the one critic), compared with Monte-Carlo returns."""
        dev = self.actor.act_scale.device
        obs, act = (torch.as_tensor(x, dtype=torch.float32, device=dev)[None] for x in (obs, act))
        return self.qf(obs, act).min(0).values.item()

    def modules(self):
        return dict(actor=self.actor, qf=self.qf, actor_targ=self.actor_targ, qf_targ=self.qf_targ,
                    pi_opt=self.pi_opt, q_opt=self.q_opt)

    def state_dict(self):
        state = {k: m.state_dict() for k, m in self.modules().items()}
        return {**state, "n_updates": self.n_updates, "n_actor_updates": self.n_actor_updates,
                "n_target_updates": self.n_target_updates}

    def load_state_dict(self, state):
        for k, m in self.modules().items():
            m.load_state_dict(state[k])
        self.n_updates = state["n_updates"]
        self.n_actor_updates, self.n_target_updates = state["n_actor_updates"], state["n_target_updates"]


# ---------------------------------------------------------------------------------------------
# Training loop
# ---------------------------------------------------------------------------------------------
def train(args):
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
