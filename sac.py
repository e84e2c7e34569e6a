"""Soft Actor-Critic (SAC), as in OpenAI SpinningUp's PyTorch implementation: the baseline of
"SARC: Soft Actor Retrospective Critic". One file, read top to bottom: arguments, networks,
replay buffer, losses and update, training loop with evaluation, checkpoints.

    python sac.py --env walker-walk --seed 0

Every default is SpinningUp's (the paper keeps them; DESIGN.md section 2). Outputs go to
{logdir}/{env}__{exp_name}__s{seed}/: TensorBoard events, progress.csv (one row per epoch),
config.json, checkpoint.pt (latest, for --resume) and final_model.pt.
"""
import argparse
import collections
import csv
import json
import math
import multiprocessing
import os
import platform
import random
import signal
import subprocess
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import envs

ALGO = os.path.splitext(os.path.basename(__file__))[0]
TORCH_THREADS = torch.get_num_threads()  # PyTorch's default, before train() changes it
EXIT_BAD_INPUT, EXIT_NON_FINITE, EXIT_CHECKPOINT_FAILED, EXIT_INTERRUPTED, EXIT_EVAL_FAILED = 2, 3, 4, 75, 1
# Flags that may change when a run is resumed; every other flag must match the checkpoint.
# (--compile, --cudagraphs, --eval-process and --threads change how the same arithmetic runs, not what it
# computes.)
RESUMABLE_FLAGS = {"total_steps", "resume", "checkpoint_every", "device", "logdir", "compile", "cudagraphs",
                   "eval_process", "threads"}


# ---------------------------------------------------------------------------------------------
# Arguments
# ---------------------------------------------------------------------------------------------
def _checked(kind, ok, what):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {kind.__name__}, got {text!r}")
        if not ok(value):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return value
    return parse


pos_int = _checked(int, lambda v: v > 0, "> 0")
nonneg_int = _checked(int, lambda v: v >= 0, ">= 0")
nonneg_float = _checked(float, lambda v: v >= 0, ">= 0")
unit_float = _checked(float, lambda v: 0 <= v <= 1, "in [0, 1]")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def parse_args(argv=None):
    p = _Parser(description=__doc__.split("\n\n")[0],
                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    a = p.add_argument
    a("--env", default="walker-walk", help="task: DMC 'domain-task', PyBullet or gymnasium id")
    a("--seed", type=nonneg_int, default=0, help="seeds python, numpy, torch and the envs")
    a("--total-steps", type=pos_int, default=2_000_000, help="environment steps (paper: 2M)")
    a("--steps-per-epoch", type=pos_int, default=4000, help="evaluation and logging cadence (SpinningUp)")
    a("--eval-episodes", type=nonneg_int, default=10, help="deterministic test episodes per epoch (SpinningUp)")
    a("--eval-process", action=argparse.BooleanOptionalAction, default=True, help="run the test episodes in a "
      "child process while training goes on (--no-eval-process: in this process, between epochs; same results)")
    a("--start-steps", type=nonneg_int, default=10000, help="uniform random actions while t <= this (SpinningUp)")
    a("--update-after", type=nonneg_int, default=1000, help="no gradient step before this many env steps (SpinningUp)")
    a("--update-every", type=pos_int, default=50, help="every this many env steps, as many gradient steps (SpinningUp)")
    a("--batch-size", type=pos_int, default=100, help="minibatch size (SpinningUp)")
    a("--buffer-size", type=pos_int, default=1_000_000, help="replay capacity (SpinningUp)")
    a("--gamma", type=unit_float, default=0.99, help="discount (SpinningUp)")
    a("--polyak", type=unit_float, default=0.995, help="fraction of the target kept at each update (SpinningUp)")
    a("--hidden-sizes", type=pos_int, nargs="+", default=[256, 256], help="actor and critic MLP (SpinningUp; Fig. 5: 400 300)")
    a("--max-ep-len", type=pos_int, default=1000, help="episode horizon (SpinningUp)")
    a("--lr", type=_checked(float, lambda v: v > 0, "> 0"), default=1e-3, help="actor and critic Adam learning rate (SpinningUp)")
    a("--alpha", type=nonneg_float, default=0.2, help="entropy coefficient, fixed (SpinningUp; paper Fig. 3: 0.1, 0.4)")
    a("--autotune", action="store_true", help="learn alpha towards entropy -|A| (off: the paper keeps alpha fixed)")
    a("--policy-delay", type=pos_int, default=1, help="actor step on every n-th critic step (2 = the paper's delayed SAC)")
    a("--q-push", type=_checked(float, math.isfinite, "finite"), default=0.0, help="C: adds -C mean(q) per critic to "
      "the critic loss (not in the paper; C = kappa is the push SARC exerts at --kink-grad 1, without its L1 part)")
    a("--logdir", default="runs", help="parent of the run directory")
    a("--exp-name", default=ALGO, help="name of this variant in the run directory and plots")
    a("--device", choices=["auto", "cpu", "cuda"], default="auto", help="auto = cuda when available")
    a("--checkpoint-every", type=pos_int, default=100_000, help="env steps between checkpoints (and one at the end)")
    a("--resume", action="store_true", help="continue the run in its directory from its latest checkpoint")
    a("--compile", action="store_true", help="torch.compile the losses (off: eager; equal results up to float rounding)")
    a("--threads", type=nonneg_int, default=0, help="PyTorch CPU threads of the training process (0: PyTorch's "
      "default, i.e. OMP_NUM_THREADS if set, else one per core less the core the evaluation child process needs)")
    a("--cudagraphs", action="store_true", help="with --device cuda: compile the losses into CUDA graphs "
      "(torch.compile mode reduce-overhead), removing the per-kernel launch cost")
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
def adam_step(opt, grads):
    """opt.step() of a fused torch.optim.Adam, given the gradients instead of reading .grad: the
    fused kernel called directly, without Optimizer.step's per-call bookkeeping (on a CPU core that
    bookkeeping is a tenth of a gradient step). The state stays torch's, so checkpoints are too."""
    group = opt.param_groups[0]
    params = group["params"]
    if len(opt.state) < len(params):  # first step: let torch create the state
        for p, g in zip(params, grads):
            p.grad = g
        opt.step()
        opt.zero_grad(set_to_none=True)
        return
    state = [opt.state[p] for p in params]
    steps = [s["step"] for s in state]
    torch._foreach_add_(steps, 1)
    beta1, beta2 = group["betas"]
    torch._fused_adam_(params, [g.contiguous() for g in grads], [s["exp_avg"] for s in state],
                       [s["exp_avg_sq"] for s in state], [], steps, lr=group["lr"], beta1=beta1, beta2=beta2,
                       weight_decay=group["weight_decay"], eps=group["eps"], amsgrad=False, maximize=False)


class Agent:
    """Actor, twin critics, their targets and optimizers, and one gradient step of SAC."""

    def __init__(self, obs_dim, act_dim, act_low, act_high, args, device):
        self.args = args
        self.actor = Actor(obs_dim, act_dim, args.hidden_sizes, act_low, act_high).to(device)
        self.qf = Critics(obs_dim, act_dim, args.hidden_sizes).to(device)
        self.qf_targ = Critics(obs_dim, act_dim, args.hidden_sizes).to(device)
        self.qf_targ.load_state_dict(self.qf.state_dict())  # phi_targ <- phi
        self.qf_targ.requires_grad_(False)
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
            # Compiled losses (the optimizer steps stay eager); fallback_random draws random numbers
            # with the eager generator, so a compiled run samples the same ones.
            from torch._inductor import config as inductor_config
            inductor_config.fallback_random = True
            mode = "reduce-overhead" if args.cudagraphs else None  # reduce-overhead = CUDA graphs
            self.critic_loss = torch.compile(self.critic_loss, mode=mode)
            self.actor_loss = torch.compile(self.actor_loss, mode=mode)
        self.n_updates = 0
        self.logs = collections.defaultdict(list)  # per-step tensors, reduced once per epoch

    def critic_loss(self, o, a, r, o2, d, alpha):
        """MSE of each critic to the target y(r, s', d), summed over the two (SpinningUp's
        loss_q1 + loss_q2); and the statistics logged."""
        # Target with a fresh action from the current policy at s'.
        with torch.no_grad():
            a2, logp_a2 = self.actor(o2)
            q_targ = self.qf_targ(o2, a2).min(0).values
            y = r + self.args.gamma * (1 - d) * (q_targ - alpha * logp_a2)
        q = self.qf(o, a)
        qf_mse = ((q - y) ** 2).mean(1).sum()
        qf_loss, stats = qf_mse, {"qf_values": q.detach().mean()}
        if self.args.q_push:  # -C mean(q) per critic: a constant upward pull on every q (DESIGN.md section 3)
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
            stats["actor_loss"] = actor_loss.detach()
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
        mods = dict(actor=self.actor, qf=self.qf, qf_targ=self.qf_targ, pi_opt=self.pi_opt, q_opt=self.q_opt)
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
# Run directory, checkpoints, logging
# ---------------------------------------------------------------------------------------------
class RunError(Exception):
    """A problem the user can fix; printed as one line, exit code attached."""

    def __init__(self, message, code=EXIT_BAD_INPUT):
        super().__init__(message)
        self.code = code


def run_dir_of(args):
    return os.path.join(args.logdir, f"{args.env}__{args.exp_name}__s{args.seed}")


def atomic_save(obj, path):
    """torch.save to path.tmp, fsync, then rename: a crash leaves the old file or the new one."""
    tmp = path + ".tmp"
    try:
        with open(tmp, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def save_checkpoint(state, run_dir):
    """Write checkpoint.pt; the one it replaces stays as checkpoint.prev.pt until then."""
    path = os.path.join(run_dir, "checkpoint.pt")
    try:
        atomic_save(state, path + ".new")
        if os.path.exists(path):
            os.replace(path, os.path.join(run_dir, "checkpoint.prev.pt"))
        os.replace(path + ".new", path)
    except OSError as e:
        raise RunError(f"could not write a checkpoint in {run_dir} at step {state['t']} ({e.strerror or e}); "
                       "the previous checkpoint is kept: free space and --resume", EXIT_CHECKPOINT_FAILED)


def load_checkpoint(run_dir):
    """The latest sound checkpoint: checkpoint.pt, else checkpoint.prev.pt (saying so)."""
    problems = []
    for name in ("checkpoint.pt", "checkpoint.pt.new", "checkpoint.prev.pt"):
        path = os.path.join(run_dir, name)
        if not os.path.exists(path):
            continue
        try:
            state = torch.load(path, map_location="cpu", weights_only=False)
            if not isinstance(state, dict) or "t" not in state:
                raise ValueError("not a checkpoint of these scripts")
        except Exception as e:
            problems.append(f"{name} is unreadable ({type(e).__name__})")
            continue
        if problems:
            print(f"warning: {'; '.join(problems)}; resuming from {name} (step {state['t']})", file=sys.stderr)
        return state
    raise RunError(f"--resume: no usable checkpoint in {run_dir}" + (f" ({'; '.join(problems)})" if problems else ""))


def check_compatible(state, args):
    old = state["config"]["args"]
    if state["config"]["algo"] != ALGO:
        raise RunError(f"--resume: the checkpoint in {run_dir_of(args)} was written by {state['config']['algo']}.py, not {ALGO}.py")
    diff = [f"--{k.replace('_', '-')} {old[k]!r} (checkpoint) vs {v!r}" for k, v in vars(args).items()
            if k not in RESUMABLE_FLAGS and old.get(k) != v]
    if diff:
        raise RunError("--resume: flags differ from the checkpoint's: " + "; ".join(diff))


def versions():
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=os.path.dirname(os.path.abspath(__file__)),
                                capture_output=True, text=True, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    import gymnasium
    return {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
            "gymnasium": gymnasium.__version__, "git_commit": commit}


class ProgressCsv:
    """progress.csv, one row per epoch; on resume the rows after the checkpoint are dropped."""

    def __init__(self, path, keep_until_step=None):
        self.path, self.fields = path, None
        if keep_until_step is not None and os.path.exists(path):
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= keep_until_step]
            if rows:
                self.fields = list(rows[0])
            with open(path + ".tmp", "w", newline="") as f:
                if self.fields:
                    w = csv.DictWriter(f, self.fields)
                    w.writeheader()
                    w.writerows(rows)
            os.replace(path + ".tmp", path)
        elif os.path.exists(path):
            os.remove(path)

    def write(self, row):
        """Append a row; a column seen for the first time (losses begin after update_after)
        extends the header, earlier rows leaving it empty."""
        added = [k for k in row if k not in (self.fields or [])]
        if added and self.fields:
            with open(self.path, newline="") as f:
                rows = list(csv.DictReader(f))
            self.fields = self.fields[:-2] + added + self.fields[-2:]  # SPS and time stay last
            with open(self.path + ".tmp", "w", newline="") as f:
                w = csv.DictWriter(f, self.fields, restval="")
                w.writeheader()
                w.writerows(rows)
            os.replace(self.path + ".tmp", self.path)
        elif added:
            self.fields = list(row)
            with open(self.path, "w", newline="") as f:
                csv.DictWriter(f, self.fields).writeheader()
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, self.fields, restval="").writerow(row)


def evaluate(agent, test_env, args):
    """Deterministic test episodes; online Q-error (paper section 6.3): Q(s0, a0) of the first
    deterministic action against the discounted Monte-Carlo return of that episode."""
    rets, q0s, mcs = [], [], []
    for _ in range(args.eval_episodes):
        o, _ = test_env.reset()
        ep_ret, mc, discount, done, ep_len = 0.0, 0.0, 1.0, False, 0
        while not done:
            a = agent.act(o, deterministic=True)
            if ep_len == 0:
                q0s.append(agent.q_value(o, a))
            o, r, term, trunc, _ = test_env.step(a)
            ep_ret, mc, discount, ep_len = ep_ret + r, mc + discount * r, discount * args.gamma, ep_len + 1
            done = term or trunc or ep_len == args.max_ep_len
        rets.append(ep_ret)
        mcs.append(mc)
    if not rets:
        return {}
    q0s, mcs = np.array(q0s), np.array(mcs)
    return {"test_return": float(np.mean(rets)), "test_return_std": float(np.std(rets)),
            "q_error": float(np.mean((q0s - mcs) ** 2)), "q_s0a0": float(q0s.mean()), "mc_return": float(mcs.mean())}


def make_test_env(args, rng_state=None):
    """The test env: its own seed (seed + 10000); rng_state continues one from a checkpoint."""
    test_env = envs.make_env(args.env, args.seed + 10_000)
    if rng_state is not None:
        envs.set_rng_state(test_env, rng_state)
    return test_env


def eval_worker(conn, args, dims, test_env_rng):
    """The child process of Evaluator: its own test env and CPU copy of the agent; evaluates each
    snapshot of the actor and critics it receives, until it receives None."""
    for sig in (signal.SIGINT, signal.SIGTERM):  # the trainer decides when to stop (and tells us)
        signal.signal(sig, signal.SIG_IGN)
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    test_env = make_test_env(args, test_env_rng)
    agent = Agent(*dims, argparse.Namespace(**{**vars(args), "compile": False, "cudagraphs": False}), torch.device("cpu"))
    try:
        conn.send(envs.get_rng_state(test_env))
        while (snapshot := conn.recv()) is not None:
            for name, state in snapshot.items():
                getattr(agent, name).load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
            conn.send((evaluate(agent, test_env, args), envs.get_rng_state(test_env)))
    except (EOFError, OSError):  # the trainer is gone (killed): nothing left to report to
        pass


class Evaluator:
    """evaluate() once per epoch, by default in a child process on a snapshot of the actor and
    critics, so that the next epoch trains meanwhile: on one core the paper's 10 test episodes
    per 4000 steps otherwise add ~13% to a run. The child's test env continues exactly where an
    in-process one would, so the numbers are the same either way at the same thread count
    (tests/test_eval_compile.py).

    submit(agent, row) returns the (row, evaluation) pairs finished so far: in a child process,
    the previous epoch's; in this process, this epoch's. flush() waits for the one in flight;
    after it, test_env_rng is the test env's RNG state for a checkpoint."""

    def __init__(self, args, dims, test_env_rng=None):
        self.args, self.pending, self.proc = args, None, None
        if args.eval_process and args.eval_episodes > 0:
            ctx = multiprocessing.get_context("spawn")  # fork would copy this process's torch threads
            self.conn, child = ctx.Pipe()
            self.proc = ctx.Process(target=eval_worker, args=(child, args, dims, test_env_rng), daemon=True)
            self.proc.start()
            child.close()
            self.starting = True  # its first message, once started: the test env's RNG state
        else:
            self.test_env = make_test_env(args, test_env_rng)
            self.test_env_rng = envs.get_rng_state(self.test_env)

    def _talk(self, send=None):
        """Send a snapshot, or receive a result; a dead child is a RunError."""
        try:
            return self.conn.recv() if send is None else self.conn.send(send)
        except (EOFError, OSError):
            self.proc.join(5)
            raise RunError(f"the evaluation process exited (code {self.proc.exitcode}), see its message above; "
                           "the last checkpoint stays on disk (--no-eval-process evaluates in this process)",
                           EXIT_EVAL_FAILED)

    def submit(self, agent, row):
        if self.proc is None:
            evals = evaluate(agent, self.test_env, self.args)
            self.test_env_rng = envs.get_rng_state(self.test_env)
            return [(row, evals)]
        done = self.flush()
        self._talk({name: {k: v.detach().cpu().numpy() for k, v in getattr(agent, name).state_dict().items()}
                    for name in ("actor", "qf")})
        self.pending = row
        return done

    def flush(self):
        if self.proc is not None and self.starting:
            self.test_env_rng, self.starting = self._talk(), False
        if self.pending is None:
            return []
        evals, self.test_env_rng = self._talk()
        row, self.pending = self.pending, None
        return [(row, evals)]

    def close(self):
        if self.proc is not None and self.proc.is_alive():
            try:
                self.conn.send(None)
            except OSError:
                pass
            self.proc.join(10)
            if self.proc.is_alive():
                self.proc.kill()


def check_finite(agent, t):
    """Stop on a non-finite loss (naming it and its gradient step) or parameter."""
    for k, v in agent.logs.items():
        vals = torch.stack(v)
        bad = ~torch.isfinite(vals)
        if k != "losses/alpha" and bad.any():
            n_steps = len(agent.logs["losses/qf_loss"])  # this epoch's gradient steps; actor losses every k-th
            step = agent.n_updates - n_steps + bad.nonzero()[0].item() * (n_steps // len(v)) + 1
            raise RunError(f"non-finite {k} ({vals[bad][0].item()}) at gradient step {step} (before env step {t}); "
                           "the last good checkpoint stays on disk", EXIT_NON_FINITE)
    for name, p in [*agent.actor.named_parameters(), *agent.qf.named_parameters()]:
        if not torch.isfinite(p).all():
            raise RunError(f"non-finite parameter {name} before env step {t}; the last good checkpoint stays on disk",
                           EXIT_NON_FINITE)


def reduce_logs(agent, t):
    """Epoch means of the per-step statistics: one host sync per epoch."""
    check_finite(agent, t)
    out = {k: torch.stack(v).mean().item() for k, v in agent.logs.items()}
    agent.logs.clear()
    return out


class Progress:
    """A live line on a terminal; one line per epoch either way. An epoch's line comes when its
    evaluation is in (with the evaluation child, during a later epoch), so it gives that epoch's
    own steps/s (progress.csv's SPS) and the ETA as of the step the run has reached."""

    def __init__(self, total, start):
        self.total, self.tty, self.last = total, sys.stdout.isatty(), 0.0
        self.t0, self.s0, self.t = time.time(), start, start

    def rate_eta(self):
        """Mean steps/s since the start (or resume) and the time left at that rate, in whole minutes
        rounded up (so 0h00m only at the end)."""
        sps = (self.t - self.s0) / max(time.time() - self.t0, 1e-9)
        minutes = math.ceil((self.total - self.t) / max(sps, 1e-9) / 60)
        return sps, f"{minutes // 60}h{minutes % 60:02d}m"

    def step(self, t):
        self.t = t
        if self.tty and time.time() - self.last > 1:
            self.last = time.time()
            sps, eta = self.rate_eta()
            print(f"\rstep {t}/{self.total}  {sps:.0f} steps/s  ETA {eta}  ", end="", flush=True)

    def epoch(self, epoch, t, row):
        ret = f"{row['test_return']:.1f}" if "test_return" in row else "-"
        print(f"{chr(13) if self.tty else ''}epoch {epoch}  step {t}/{self.total}  test_return {ret}  "
              f"{row['SPS']:.0f} steps/s  ETA {self.rate_eta()[1]}", flush=True)


# ---------------------------------------------------------------------------------------------
# Training loop
# ---------------------------------------------------------------------------------------------
def train_threads(args):
    """--threads, else PyTorch's default count, less one core for the evaluation child process
    when it runs and neither OMP_NUM_THREADS nor MKL_NUM_THREADS sets the count. A trainer thread
    sharing a core with the busy child stalls every parallel region: on 2 cores, gradient steps of
    a 2-thread trainer ran 8x slower while the child evaluated, of a 1-thread trainer 1.07x."""
    if args.threads:
        return args.threads
    if "OMP_NUM_THREADS" in os.environ or "MKL_NUM_THREADS" in os.environ:
        return torch.get_num_threads()
    child = args.eval_process and args.eval_episodes > 0
    return max(1, TORCH_THREADS - 1) if child else TORCH_THREADS


def train(args):
    run_dir = run_dir_of(args)
    has_run = any(os.path.exists(os.path.join(run_dir, f))
                  for f in ("progress.csv", "config.json", "checkpoint.pt", "checkpoint.prev.pt", "final_model.pt"))
    state = None
    if args.resume:
        state = load_checkpoint(run_dir)
        check_compatible(state, args)
        if state["t"] >= args.total_steps and os.path.exists(os.path.join(run_dir, "final_model.pt")):
            raise RunError(f"{run_dir} is already complete ({state['t']} steps); raise --total-steps to go on", 0)
    elif has_run:
        raise RunError(f"{run_dir} already holds a run: pass --resume to continue it, or choose another "
                       "--exp-name, --seed or --logdir (or delete that directory)")
    if args.update_every % args.policy_delay:
        raise RunError("--update-every must be a multiple of --policy-delay")
    if args.autotune and args.alpha == 0:  # log alpha is what is learned, and log 0 = -inf stays -inf
        raise RunError("--autotune needs --alpha > 0: its value is where the learned alpha starts "
                       "(--alpha 0 is meaningful only fixed: no entropy term)")
    device = torch.device("cuda" if args.device == "auto" and torch.cuda.is_available() else
                          "cpu" if args.device == "auto" else args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise RunError("--device cuda: no CUDA device is available")
    if args.cudagraphs and device.type != "cuda":
        raise RunError("--cudagraphs needs a CUDA device (--device cuda); on a CPU use --compile")

    # Subnormal floats cost x86 CPUs a microcode assist per operation; Adam's moments of weights
    # whose gradient stays 0 (dead ReLU units) decay through that range. Flushing them to zero makes
    # a gradient step ~1.4x faster in a real run and leaves the results unchanged.
    torch.set_flush_denormal(True)
    torch.set_num_threads(train_threads(args))
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    try:
        env = envs.make_env(args.env, args.seed)
    except envs.UnknownEnvError as e:
        raise RunError(str(e))
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    agent = Agent(obs_dim, act_dim, low, high, args, device)
    rb = ReplayBuffer(obs_dim, act_dim, args.buffer_size, device)

    from torch.utils.tensorboard import SummaryWriter
    os.makedirs(run_dir, exist_ok=True)
    t, ep_ret, ep_len, elapsed = 0, 0.0, 0, 0.0
    ep_rng = envs.get_rng_state(env)
    o, _ = env.reset()
    if state is not None:
        agent.load_state_dict(state["agent"])
        rb.load_state_dict(state["buffer"])
        t, ep_ret, ep_len, elapsed, ep_rng = state["t"], state["ep_ret"], state["ep_len"], state["elapsed"], state["ep_rng"]
        random.setstate(state["rng"]["python"])
        np.random.set_state(state["rng"]["numpy"])
        torch.set_rng_state(state["rng"]["torch"])
        if device.type == "cuda" and state["rng"].get("cuda") is not None:
            torch.cuda.set_rng_state(state["rng"]["cuda"])
        env.action_space.np_random.bit_generator.state = state["rng"]["action_space"]
        # Put the training env back where it was: same episode start, then the episode's actions
        # again (the simulators are deterministic); if that fails, start a new episode.
        envs.set_rng_state(env, ep_rng)
        o, _ = env.reset()
        for a in rb.last_actions(ep_len):
            o, *_ = env.step(a)
        if not np.array_equal(o, state["obs"]):
            print(f"note: could not replay the episode in flight at step {t}; starting a new one", file=sys.stderr)
            ep_rng = envs.get_rng_state(env)
            o, _ = env.reset()
            ep_ret, ep_len = 0.0, 0
        agent.logs.update(state["logs"])
        print(f"resumed {run_dir} at step {t}", flush=True)
    # The test env lives in the evaluator, which continues its RNG on resume.
    evaluator = Evaluator(args, (obs_dim, act_dim, low, high), state["rng"]["test_env"] if state is not None else None)
    config = {"algo": ALGO, "args": vars(args), "versions": versions(), "torch_threads": torch.get_num_threads()}
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(config, f, indent=2)
    writer = SummaryWriter(run_dir, purge_step=t if state is not None else None)
    progress_csv = ProgressCsv(os.path.join(run_dir, "progress.csv"), t if state is not None else None)

    def write_row(row, evals):
        row = {"epoch": row["epoch"], "step": row["step"], **evals, **row}  # evaluation first, SPS and time last
        for k, v in evals.items():
            writer.add_scalar(f"eval/{k}", v, row["step"])
        progress_csv.write(row)
        writer.flush()
        progress.epoch(row["epoch"], row["step"], row)

    def checkpoint():
        for done in evaluator.flush():  # the rows up to the checkpoint are on disk before it
            write_row(*done)
        check_finite(agent, t)  # never replace the last good checkpoint with a broken one
        save_checkpoint({
            "t": t, "ep_ret": ep_ret, "ep_len": ep_len, "ep_rng": ep_rng, "obs": o, "elapsed": elapsed + time.time() - t_start,
            "agent": agent.state_dict(), "buffer": rb.state_dict(), "logs": dict(agent.logs), "config": config,
            "rng": {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
                    "cuda": torch.cuda.get_rng_state() if device.type == "cuda" else None,
                    "action_space": env.action_space.np_random.bit_generator.state,
                    "test_env": evaluator.test_env_rng},
        }, run_dir)

    stop = []  # set by SIGTERM / SIGINT: checkpoint at the end of the current step, then exit
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    progress = Progress(args.total_steps, t)
    t_start, t_epoch, t_epoch_start = time.time(), time.time(), t
    try:
        while t < args.total_steps:
            # Uniform random actions while t <= start_steps (SpinningUp's `t > start_steps` test).
            a = agent.act(o) if t > args.start_steps else env.action_space.sample()
            o2, r, terminated, truncated, _ = env.step(a)
            ep_ret, ep_len = ep_ret + r, ep_len + 1
            # Only a true termination is stored as done: time limits are bootstrapped through
            # (SpinningUp also ignores a done at exactly max_ep_len).
            rb.store(o, a, r, o2, float(terminated and ep_len < args.max_ep_len))
            o = o2
            if terminated or truncated or ep_len == args.max_ep_len:
                writer.add_scalar("charts/episodic_return", ep_ret, t + 1)
                writer.add_scalar("charts/episodic_length", ep_len, t + 1)
                ep_rng = envs.get_rng_state(env)
                o, _ = env.reset()
                ep_ret, ep_len = 0.0, 0

            if t >= args.update_after and t % args.update_every == 0:
                for j in range(args.update_every):
                    agent.update(rb.sample(args.batch_size), j)
            t += 1
            progress.step(t)

            if t % args.steps_per_epoch == 0:
                epoch = t // args.steps_per_epoch
                sps = (t - t_epoch_start) / (time.time() - t_epoch)
                stats = reduce_logs(agent, t)
                row = {"epoch": epoch, "step": t}
                for k, v in stats.items():
                    writer.add_scalar(k, v, t)
                    row[k.split("/", 1)[1]] = v
                writer.add_scalar("charts/SPS", sps, t)
                row.update(SPS=sps, time=elapsed + time.time() - t_start)  # time: before this epoch's evaluation
                for done in evaluator.submit(agent, row):
                    write_row(*done)
                t_epoch, t_epoch_start = time.time(), t
            if t % args.checkpoint_every == 0 or t == args.total_steps or stop:
                checkpoint()
            if stop:
                writer.close()
                raise RunError(f"stopped by signal {signal.Signals(stop[0]).name} at step {t}; checkpoint written, "
                               f"continue with the same command plus --resume", EXIT_INTERRUPTED)
    finally:
        try:  # keep an evaluation that finished before an error
            for done in evaluator.flush():
                write_row(*done)
        except RunError:
            pass
        evaluator.close()

    writer.close()
    atomic_save({"actor": agent.actor.state_dict(), "qf": agent.qf.state_dict(), "config": config},
                os.path.join(run_dir, "final_model.pt"))
    if os.path.exists(os.path.join(run_dir, "checkpoint.prev.pt")):  # a finished run keeps one checkpoint
        os.remove(os.path.join(run_dir, "checkpoint.prev.pt"))
    print(f"done: {run_dir}", flush=True)
    return run_dir


def main(argv=None):
    args = parse_args(argv)
    try:
        train(args)
    except RunError as e:
        print(f"{chr(10) if sys.stdout.isatty() else ''}{ALGO}.py: {e}", file=sys.stderr if e.code else sys.stdout)
        sys.exit(e.code)


if __name__ == "__main__":
    main()
