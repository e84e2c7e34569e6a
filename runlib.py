"""Run infrastructure shared by sac.py, sarc.py, td3.py and ddpg.py: none of it is algorithm.

It holds what a run needs around the algorithm (docs/design.md sections 1, 4, 8 and 9): the flags
that only say how and where to run, the run directory and its refusal to overwrite a run (--resume
moves one that has no checkpoint aside and starts afresh), checkpoints (atomic, with a fallback and
a compatibility check) and --resume (RNG states, the episode in flight replayed), progress.csv and
TensorBoard, the evaluation of test episodes (by default in a child process), the progress line,
non-finite checks, config.json, exit codes. The algorithm files keep their flags, networks, replay
buffer, losses, update and training loop, and call `Run` where the loop needs bookkeeping.
"""
import argparse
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

import envs

TORCH_THREADS = torch.get_num_threads()  # PyTorch's default, before a run changes it
EXIT_BAD_INPUT, EXIT_NON_FINITE, EXIT_CHECKPOINT_FAILED, EXIT_INTERRUPTED, EXIT_EVAL_FAILED = 2, 3, 4, 75, 1
# Flags that may change when a run is resumed; every other flag must match the checkpoint.
# (--compile, --cudagraphs, --eval-process and --threads change how the same arithmetic runs, not what it
# computes; --keep-checkpoint and --video-every only what is left on disk.)
RESUMABLE_FLAGS = {"total_steps", "resume", "checkpoint_every", "device", "logdir", "compile", "cudagraphs",
                   "eval_process", "threads", "keep_checkpoint", "video_every"}
# What checkpoints and final models hold besides tensors and plain Python values (numpy RNG states
# and observations, the torch version string): allowed by name, so loading a file with
# weights_only=True still cannot run code from it.
SAFE_GLOBALS = [np._core.multiarray._reconstruct, np._core.multiarray.scalar, np.ndarray, np.dtype,
                torch.torch_version.TorchVersion,
                *{type(np.dtype(t)) for t in (np.bool_, np.int32, np.int64, np.uint32, np.uint64, np.float32, np.float64)}]


class RunError(Exception):
    """A problem the user can fix; printed as one line, exit code attached."""

    def __init__(self, message, code=EXIT_BAD_INPUT):
        super().__init__(message)
        self.code = code


# ---------------------------------------------------------------------------------------------
# Flags
# ---------------------------------------------------------------------------------------------
def checked(kind, ok, what):
    """An argparse type: kind(text), refused with 'must be WHAT' unless ok(value)."""
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {kind.__name__}, got {text!r}")
        if not ok(value):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return value
    return parse


pos_int = checked(int, lambda v: v > 0, "> 0")
nonneg_int = checked(int, lambda v: v >= 0, ">= 0")
pos_float = checked(float, lambda v: v > 0, "> 0")
nonneg_float = checked(float, lambda v: v >= 0, ">= 0")
unit_float = checked(float, lambda v: 0 <= v <= 1, "in [0, 1]")
finite_float = checked(float, math.isfinite, "finite")


class Parser(argparse.ArgumentParser):
    """--help shows every default; an error is one line and exit code 2, no usage dump."""

    def __init__(self, doc):
        super().__init__(description=doc.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see --help)\n")

    def add_run_flags(self, algo):
        """The flags that say where and how a run executes, not what it computes."""
        a = self.add_argument
        a("--eval-process", action=argparse.BooleanOptionalAction, default=True, help="run the test episodes in a "
          "child process while training goes on (--no-eval-process: in this process, between epochs; same results)")
        a("--eval-every", type=nonneg_int, default=0, metavar="N", help="env steps between evaluations, a multiple "
          "of --steps-per-epoch; the last epoch is always evaluated (0: every epoch, SpinningUp's). Training is "
          "bit for bit the same; the other epochs' progress.csv rows leave the test columns empty. Saves the "
          "test episodes' cost in long runs (docs/speed.md)")
        a("--logdir", default="runs", help="parent of the run directory")
        a("--exp-name", default=algo, help="name of this variant in the run directory and plots")
        a("--device", choices=["auto", "cpu", "cuda"], default="auto", help="auto = cuda when available")
        a("--checkpoint-every", type=pos_int, default=100_000, help="env steps between checkpoints (and one at the end)")
        a("--keep-checkpoint", action="store_true", help="keep checkpoint.pt when the run ends, so that --resume "
          "with a larger --total-steps can extend it (off: a finished run removes it; with a full buffer it is 216 MiB)")
        a("--resume", action="store_true", help="continue the run in its directory from its latest checkpoint")
        a("--compile", action="store_true", help="torch.compile the losses (off: eager; equal results up to float rounding)")
        a("--threads", type=nonneg_int, default=0, help="PyTorch CPU threads of the training process (0: PyTorch's "
          "default, i.e. OMP_NUM_THREADS if set, else one per core less the core the evaluation child process needs)")
        a("--cudagraphs", action="store_true", help="with --device cuda: compile the losses into CUDA graphs "
          "(torch.compile mode reduce-overhead), removing the per-kernel launch cost")
        a("--video-every", type=nonneg_int, default=0, metavar="K", help="every K-th evaluation records its first "
          "test episode to RUN_DIR/videos/step_STEP.mp4, in the evaluation process (0: never). Rendering is "
          f"slow on a CPU: {VIDEO_COST}")


VIDEO_COST = ("recording a 1000-step walker-stand episode at 480x640 added 124 s (80 s of CPU) on the 2-core CI "
              "machine beside two training runs, and training waits for that, less the epoch's own time, at "
              "each recorded evaluation: --video-every 25 (every 100k steps) adds ~15%% to a run")


def main(train, args, algo):
    """train(args); a RunError becomes one line (stdout for exit code 0, else stderr) and its exit code."""
    try:
        train(args)
    except RunError as e:
        print(f"{chr(10) if sys.stdout.isatty() else ''}{algo}.py: {e}", file=sys.stderr if e.code else sys.stdout)
        sys.exit(e.code)


# ---------------------------------------------------------------------------------------------
# The optimizer step (equal to Adam.step(), faster)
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


def compile_losses(agent, args):
    """--compile / --cudagraphs: torch.compile the agent's critic_loss and actor_loss (the optimizer
    steps stay eager). fallback_random draws random numbers with the eager generator, so a compiled
    run samples the same ones."""
    from torch._inductor import config as inductor_config
    inductor_config.fallback_random = True
    mode = "reduce-overhead" if args.cudagraphs else None  # reduce-overhead = CUDA graphs
    agent.critic_loss = torch.compile(agent.critic_loss, mode=mode)
    agent.actor_loss = torch.compile(agent.actor_loss, mode=mode)


# ---------------------------------------------------------------------------------------------
# Run directory, checkpoints, config
# ---------------------------------------------------------------------------------------------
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
        failed = f"could not write a checkpoint in {run_dir} at step {state['t']} ({e.strerror or e})"
        if any(os.path.exists(os.path.join(run_dir, name)) for name in CHECKPOINTS):
            raise RunError(f"{failed}; the previous checkpoint is kept: free space, then rerun the same command "
                           "with --resume to continue from it", EXIT_CHECKPOINT_FAILED)
        raise RunError(f"{failed}, and the run has no earlier checkpoint to continue from: free space, then rerun the "
                       f"same command with --resume to start it afresh ({STALE_NOTE.format(run_dir)})",
                       EXIT_CHECKPOINT_FAILED)


CHECKPOINTS = ("checkpoint.pt", "checkpoint.pt.new", "checkpoint.prev.pt")
RUN_FILES = ("progress.csv", "config.json", *CHECKPOINTS, "final_model.pt")  # a directory with one of them holds a run
STALE_NOTE = "that directory is kept, moved to {}.stale-TIMESTAMP"


def stale_path(run_dir):
    """Where --resume moves a run directory that has no checkpoint (scripts/run_one.sh's name for it)."""
    base = f"{run_dir}.stale-{time.strftime('%Y%m%d-%H%M%S')}"
    path, n = base, 1
    while os.path.exists(path):
        path, n = f"{base}.{n}", n + 1
    return path


def already_holds(run_dir, present):
    """The refusal of a run directory that holds a run (present: its RUN_FILES), naming the next step."""
    holds, other = f"{run_dir} already holds a run", "choose another --exp-name, --seed or --logdir"
    if "final_model.pt" in present:
        if "checkpoint.pt" in present:
            return f"{holds}, finished, its checkpoint kept: --resume with a larger --total-steps extends it, or {other}"
        return f"{holds}, finished: {other} (or delete that directory)"
    if present.intersection(CHECKPOINTS):
        return f"{holds}: pass --resume to continue it from its checkpoint, or {other} (or delete that directory)"
    return (f"{holds} that wrote no checkpoint, so it cannot be continued: pass --resume to start it afresh "
            f"({STALE_NOTE.format(run_dir)}), or {other}")


def safe_load(path):
    """torch.load that cannot run code from the file (weights_only, SAFE_GLOBALS allowed)."""
    with torch.serialization.safe_globals(SAFE_GLOBALS):
        return torch.load(path, map_location="cpu", weights_only=True)


def latest_checkpoint(run_dir):
    """(state, file name, problems): the latest sound checkpoint of run_dir, or None, and what was
    wrong with the newer ones."""
    problems = []
    for name in CHECKPOINTS:
        path = os.path.join(run_dir, name)
        if not os.path.exists(path):
            continue
        try:
            state = safe_load(path)
            if not isinstance(state, dict) or "t" not in state:
                raise ValueError("not a checkpoint of these scripts")
        except Exception as e:
            problems.append(f"{name} is unreadable ({type(e).__name__})")
            continue
        return state, name, problems
    return None, None, problems


def load_checkpoint(run_dir, args):
    """The latest sound checkpoint: checkpoint.pt, else checkpoint.prev.pt (saying so)."""
    state, name, problems = latest_checkpoint(run_dir)
    if state is not None:
        if problems:
            print(f"warning: {'; '.join(problems)}; resuming from {name} (step {state['t']})", file=sys.stderr)
        return state
    final = os.path.join(run_dir, "final_model.pt")
    if not problems and os.path.exists(final):  # finished, and its checkpoint removed at the end
        try:
            done = safe_load(final)["config"]["args"]["total_steps"]
        except Exception as e:
            raise RunError(f"--resume: no usable checkpoint in {run_dir} (final_model.pt is unreadable "
                           f"({type(e).__name__}))")
        if args.total_steps <= done:
            raise RunError(f"{run_dir} is already complete ({done} steps)", 0)
        raise RunError(f"--resume: {run_dir} finished at {done} steps and removed its checkpoint, so it cannot be "
                       "extended (a run started with --keep-checkpoint can be)")
    if problems:
        raise RunError(f"--resume: no usable checkpoint in {run_dir} ({'; '.join(problems)}): to start the run afresh, "
                       "move that directory aside (or delete it) and run the command without --resume")
    raise RunError(f"--resume: no usable checkpoint in {run_dir}: it holds no run; start one without --resume")


def check_compatible(state, args, algo, source="checkpoint"):
    """--resume must not change what the run computes (source: where state's config comes from).
    A flag added after the checkpoint was written is accepted at its off value (0, False)."""
    old = state["config"]["args"]
    if state["config"]["algo"] != algo:
        raise RunError(f"--resume: the {source} in {run_dir_of(args)} was written by {state['config']['algo']}.py, not {algo}.py")
    diff = [f"--{k.replace('_', '-')} {old.get(k)!r} ({source}) vs {v!r}" for k, v in vars(args).items()
            if k not in RESUMABLE_FLAGS and (old[k] != v if k in old else bool(v))]
    if diff:
        raise RunError(f"--resume: flags differ from the {source}'s: " + "; ".join(diff))


def config_of(run_dir):
    """The run directory's config.json, or None where it is missing or unreadable."""
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            config = json.load(f)
        return config if isinstance(config, dict) and {"algo", "args"} <= set(config) else None
    except (OSError, ValueError):
        return None


def versions():
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=os.path.dirname(os.path.abspath(__file__)),
                                capture_output=True, text=True, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    import gymnasium
    # torch's CPU kernels round differently with the instruction set they dispatch to: the same
    # commit and seed give the same numbers only on the same kind (tests/test_golden.py)
    return {"python": platform.python_version(), "torch": str(torch.__version__), "numpy": np.__version__,
            "gymnasium": gymnasium.__version__, "git_commit": commit,
            "cpu_capability": torch.backends.cpu.get_cpu_capability(), "cpu": cpu_model()}


def resumed_config(before, now, t):
    """config.json's provenance on --resume: `versions` and `torch_threads` stay the run's start's
    (the checkpoint's config), and `resumed` gains this resume's step, versions and threads. Where
    the commit, CPU or torch differ from the start's, a note says the run's numbers from step t on
    are not the uninterrupted run's (the same commit and seed round otherwise on another CPU)."""
    start = before.get("versions", now["versions"])
    entry = {"step": t, "versions": now["versions"], "torch_threads": now["torch_threads"]}
    changed = [f"{k} {start[k]!r} -> {now['versions'].get(k)!r}" for k in ("git_commit", "cpu", "cpu_capability", "torch")
               if k in start and start[k] != now["versions"].get(k)]
    if before.get("torch_threads", now["torch_threads"]) != now["torch_threads"]:
        changed.append(f"torch threads {before['torch_threads']} -> {now['torch_threads']}")
    if changed:
        print(f"note: resumed at step {t} with another {'; '.join(changed)} than the run started with: from here "
              "on its numbers need not be those of an uninterrupted run (config.json's 'resumed' records it)",
              file=sys.stderr, flush=True)
    return {"versions": start, "torch_threads": before.get("torch_threads", now["torch_threads"]),
            "resumed": [*before.get("resumed", []), entry]}


def cpu_model():
    """The CPU's model name (Linux /proc/cpuinfo; elsewhere platform.processor())."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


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


# ---------------------------------------------------------------------------------------------
# progress.csv, statistics, the progress line
# ---------------------------------------------------------------------------------------------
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


def check_finite(agent, t):
    """Stop on a non-finite loss (naming it and its gradient step) or parameter. A statistic with
    fewer entries than qf_loss (the actor's, under a policy delay) has one every k-th step."""
    for k, v in agent.logs.items():
        vals = torch.stack(v)
        bad = ~torch.isfinite(vals)
        if k != "losses/alpha" and bad.any():
            n_steps = len(agent.logs["losses/qf_loss"])  # this epoch's gradient steps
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
# Evaluation: test episodes, in this process or a child
# ---------------------------------------------------------------------------------------------
def write_video(path, frames, fps):
    """frames (HxWx3 uint8) as an H.264 MP4 (imageio's ffmpeg plugin), written beside and renamed."""
    import imageio.v2 as imageio
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp.mp4"
    try:
        # macro_block_size 1: any frame size, no resizing; quality 8: crisp edges on flat colours
        imageio.mimwrite(tmp, frames, fps=fps, macro_block_size=1, quality=8)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def evaluate(agent, test_env, args, video=None):
    """Deterministic test episodes; online Q-error (paper section 6.3): Q(s0, a0) of the first
    deterministic action against the discounted Monte-Carlo return of that episode. video: a
    path to write the first episode to (one frame per step); a failure to write it is a warning."""
    rets, q0s, mcs, lens = [], [], [], []
    for i in range(args.eval_episodes):
        o, _ = test_env.reset()
        ep_ret, mc, discount, done, ep_len = 0.0, 0.0, 1.0, False, 0
        frames = [] if video and i == 0 else None
        while not done:
            a = agent.act(o, deterministic=True)
            if ep_len == 0:
                q0s.append(agent.q_value(o, a))
            o, r, term, trunc, _ = test_env.step(a)
            ep_ret, mc, discount, ep_len = ep_ret + r, mc + discount * r, discount * args.gamma, ep_len + 1
            done = term or trunc or ep_len == args.max_ep_len
            if frames is not None:
                frames.append(test_env.render())
        if frames is not None:
            try:
                write_video(video, frames, envs.frames_per_second(test_env))
            except OSError as e:
                print(f"warning: could not write the video {video} ({e.strerror or e}); training goes on",
                      file=sys.stderr)
        rets.append(ep_ret)
        mcs.append(mc)
        lens.append(ep_len)
    if not rets:
        return {}
    q0s, mcs = np.array(q0s), np.array(mcs)
    return {"test_return": float(np.mean(rets)), "test_return_std": float(np.std(rets)),
            "test_ep_len": float(np.mean(lens)),  # PyBullet's episodes end when the robot falls
            "q_error": float(np.mean((q0s - mcs) ** 2)), "q_s0a0": float(q0s.mean()), "mc_return": float(mcs.mean())}


def env_seeds(seed, env_seed=None):
    """(training env seed, test env seed): seed and seed + 10000, or with --env-seed that seed for
    both (as the authors' dmc2gym envs, seeded 1 in every run, had)."""
    return (seed, seed + 10_000) if env_seed is None else (env_seed, env_seed)


def make_test_env(args, rng_state=None):
    """The test env: its own seed (env_seeds); rng_state continues one from a checkpoint. With
    --video-every it renders frames (which changes nothing it computes)."""
    test_env = envs.make_env(args.env, env_seeds(args.seed, args.env_seed)[1],
                             render_mode="rgb_array" if args.video_every else None)
    if rng_state is not None:
        envs.set_rng_state(test_env, rng_state)
    return test_env


def eval_worker(conn, agent_cls, args, dims, test_env_rng):
    """The child process of Evaluator: its own test env and CPU copy of the agent; evaluates each
    snapshot of the actor and critics it receives, until it receives None."""
    for sig in (signal.SIGINT, signal.SIGTERM):  # the trainer decides when to stop (and tells us)
        signal.signal(sig, signal.SIG_IGN)
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    test_env = make_test_env(args, test_env_rng)
    agent = agent_cls(*dims, argparse.Namespace(**{**vars(args), "compile": False, "cudagraphs": False}),
                      torch.device("cpu"))
    try:
        conn.send(envs.get_rng_state(test_env))
        while (snapshot := conn.recv()) is not None:
            nets, video = snapshot
            for name, state in nets.items():
                getattr(agent, name).load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
            conn.send((evaluate(agent, test_env, args, video), envs.get_rng_state(test_env)))
    except (EOFError, OSError):  # the trainer is gone (killed): nothing left to report to
        pass


def is_eval_epoch(args, t):
    """Whether the epoch ending at env step t runs its test episodes (--eval-every; the last always)."""
    return not args.eval_every or t % args.eval_every == 0 or t >= args.total_steps


class Evaluator:
    """evaluate() once per epoch, by default in a child process on a snapshot of the actor and
    critics, so that the next epoch trains meanwhile: on one core the paper's 10 test episodes
    per 4000 steps otherwise add ~12% to a run (docs/speed.md: 11.9%). The child's test env continues exactly where an
    in-process one would, so the numbers are the same either way at the same thread count
    (tests/test_eval_compile.py).

    submit(agent, row, test) returns the (row, evaluation) pairs finished so far: in a child process,
    the previous evaluated epoch's and the unevaluated rows after it (test False, --eval-every: an
    empty evaluation, kept in epoch order behind the one in flight); in this process, this epoch's.
    flush() waits for the one in flight; after it, test_env_rng is the test env's RNG state for a
    checkpoint."""

    def __init__(self, args, agent_cls, dims, test_env_rng=None):
        self.args, self.pending, self.proc, self.behind = args, None, None, []
        if args.eval_process and args.eval_episodes > 0:
            ctx = multiprocessing.get_context("spawn")  # fork would copy this process's torch threads
            self.conn, child = ctx.Pipe()
            self.proc = ctx.Process(target=eval_worker, args=(child, agent_cls, args, dims, test_env_rng), daemon=True)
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

    def video_path(self, row):
        """RUN_DIR/videos/step_STEP.mp4 on every --video-every-th evaluation, else None. Evaluations, not
        epochs, are counted: under --eval-every only every N-th step is evaluated."""
        k, every = self.args.video_every, self.args.eval_every or self.args.steps_per_epoch
        if k and row["step"] % (k * every) == 0:
            return os.path.join(run_dir_of(self.args), "videos", f"step_{row['step']}.mp4")
        return None

    def submit(self, agent, row, test=True):
        if not test:
            self.behind.append(row)
            if self.pending is None or self.proc is None:
                done, self.behind = [(r, {}) for r in self.behind], []
                return done
            return self.flush() if self.conn.poll() else []  # the evaluation in flight, if in, and the rows behind it
        if self.proc is None:
            evals = evaluate(agent, self.test_env, self.args, self.video_path(row))
            self.test_env_rng = envs.get_rng_state(self.test_env)
            return [(row, evals)]
        done = self.flush()
        self._talk(({name: {k: v.detach().cpu().numpy() for k, v in getattr(agent, name).state_dict().items()}
                     for name in ("actor", "qf")}, self.video_path(row)))
        self.pending = row
        return done

    def flush(self):
        if self.proc is not None and self.starting:
            self.test_env_rng, self.starting = self._talk(), False
        if self.pending is None:
            return []
        evals, self.test_env_rng = self._talk()
        done = [(self.pending, evals), *((row, {}) for row in self.behind)]
        self.pending, self.behind = None, []
        return done

    def close(self):
        if self.proc is not None and self.proc.is_alive():
            try:
                self.conn.send(None)
            except OSError:
                pass
            self.proc.join(10)
            if self.proc.is_alive():
                self.proc.kill()


# ---------------------------------------------------------------------------------------------
# One run, as the training loops use it
# ---------------------------------------------------------------------------------------------
class EpisodeActions:
    """The training env, keeping the actions of the episode in flight: a checkpoint replays them on
    resume. The replay buffer cannot stand in for them once it holds fewer rows than the episode
    has steps (a --buffer-size below --max-ep-len): their first ones are overwritten."""

    def __init__(self, env):
        self.env, self.actions = env, []

    def __getattr__(self, name):  # everything else is the env's own (spaces, unwrapped, render, ...)
        return getattr(self.env, name)

    def reset(self, **kwargs):
        self.actions = []
        return self.env.reset(**kwargs)

    def step(self, a):
        self.actions.append(np.array(a, copy=True))
        return self.env.step(a)

    def episode_actions(self):
        """The actions as one tensor (an empty numpy array would not pass safe_load), dtype kept."""
        if not self.actions:
            return torch.zeros((0, *self.env.action_space.shape))
        return torch.from_numpy(np.stack(self.actions))


class Run:
    """The bookkeeping of one training run, used by an algorithm's train() in this order:

        run = Run(args, ALGO)            # run directory, --resume's checkpoint, device, threads, seeds
        env = run.make_env()
        t, o, ep_ret, ep_len = run.start(env, agent, rb)   # restores a checkpoint; evaluator, logs
        with run:                        # the evaluation in flight is kept, whatever ends the loop
            ... run.reset(env), run.log_episode(...), run.step(t), run.end_epoch(t, agent),
            ... run.checkpoint(t, o, ep_ret, ep_len, agent, rb) when due or run.stopped
        run.finish(agent)                # final_model.pt; checkpoints removed unless --keep-checkpoint
    """

    def __init__(self, args, algo):
        self.args, self.algo, self.dir = args, algo, run_dir_of(args)
        if args.eval_every % args.steps_per_epoch:
            raise RunError(f"--eval-every {args.eval_every} must be a multiple of --steps-per-epoch "
                           f"{args.steps_per_epoch} (evaluations come at the end of an epoch)")
        present = {f for f in RUN_FILES if os.path.exists(os.path.join(self.dir, f))}
        self.state, self.stale = None, False
        if args.resume and present and not present.intersection(CHECKPOINTS) and "final_model.pt" not in present:
            # Stopped before its first checkpoint (or that one could not be written): nothing to continue,
            # so start afresh, as the same command would, keeping the old directory (start() moves it).
            config = config_of(self.dir)
            if config is not None:
                check_compatible({"config": config}, args, algo, "config.json")
            self.stale = True
        elif args.resume:
            self.state = load_checkpoint(self.dir, args)
            check_compatible(self.state, args, algo)
            if self.state["t"] >= args.total_steps and os.path.exists(os.path.join(self.dir, "final_model.pt")):
                raise RunError(f"{self.dir} is already complete ({self.state['t']} steps); raise --total-steps to go on", 0)
        elif present:
            raise RunError(already_holds(self.dir, present))
        self.device = torch.device("cuda" if args.device == "auto" and torch.cuda.is_available() else
                                   "cpu" if args.device == "auto" else args.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise RunError("--device cuda: no CUDA device is available")
        if args.cudagraphs and self.device.type != "cuda":
            raise RunError("--cudagraphs needs a CUDA device (--device cuda); on a CPU use --compile")
        # Subnormal floats cost x86 CPUs a microcode assist per operation; Adam's moments of weights
        # whose gradient stays 0 (dead ReLU units) decay through that range. Flushing them to zero makes
        # a gradient step ~1.4x faster in a real run and leaves the results unchanged.
        torch.set_flush_denormal(True)
        torch.set_num_threads(train_threads(args))
        random.seed(args.seed)
        np.random.seed(args.seed)
        torch.manual_seed(args.seed)
        self.episodes = []  # (return, length) of the training episodes ended in this epoch
        self.stopped = []  # set by SIGTERM / SIGINT: checkpoint at the end of the current step, then exit
        self.evaluator = None

    def make_env(self):
        try:
            return EpisodeActions(envs.make_env(self.args.env, env_seeds(self.args.seed, self.args.env_seed)[0]))
        except envs.UnknownEnvError as e:
            raise RunError(str(e))

    def reset(self, env):
        """env.reset(), remembering the episode's RNG state: a resume replays the episode from it."""
        self.ep_rng = envs.get_rng_state(env)
        return env.reset()[0]

    def start(self, env, agent, rb):
        """Restore --resume's checkpoint into agent, rb and env (the episode in flight replayed);
        start the evaluator, config.json, TensorBoard, progress.csv and the signal handlers.
        Returns (t, o, ep_ret, ep_len) to continue from."""
        from torch.utils.tensorboard import SummaryWriter
        args, state, self.env = self.args, self.state, env
        if self.stale:
            stale = stale_path(self.dir)
            try:
                os.rename(self.dir, stale)
            except OSError as e:
                raise RunError(f"--resume: could not move {self.dir} aside to {stale} ({e.strerror or e})")
            print(f"--resume: {self.dir} has no checkpoint to continue from; moved it to {stale} and starting "
                  "the run afresh", file=sys.stderr, flush=True)
        os.makedirs(self.dir, exist_ok=True)
        t, ep_ret, ep_len, self.elapsed = 0, 0.0, 0, 0.0
        o = self.reset(env)
        if state is not None:
            agent.load_state_dict(state["agent"])
            rb.load_state_dict(state["buffer"])
            t, ep_ret, ep_len, self.elapsed, self.ep_rng = (state[k] for k in ("t", "ep_ret", "ep_len", "elapsed", "ep_rng"))
            self.episodes = list(state.get("episodes", []))  # a checkpoint written before this column: none
            random.setstate(state["rng"]["python"])
            np.random.set_state(state["rng"]["numpy"])
            torch.set_rng_state(state["rng"]["torch"])
            if self.device.type == "cuda" and state["rng"].get("cuda") is not None:
                torch.cuda.set_rng_state(state["rng"]["cuda"])
            env.action_space.np_random.bit_generator.state = state["rng"]["action_space"]
            # Put the training env back where it was: same episode start, then the episode's actions
            # again (the simulators are deterministic); if that fails, start a new episode.
            envs.set_rng_state(env, self.ep_rng)
            o, _ = env.reset()
            # the episode's own actions; a checkpoint written before they were kept: the buffer's last rows
            for a in state["ep_actions"].numpy() if "ep_actions" in state else rb.last_actions(ep_len):
                o, *_ = env.step(a)
            if not np.array_equal(o, state["obs"]):
                print(f"note: could not replay the episode in flight at step {t}; starting a new one", file=sys.stderr)
                o, ep_ret, ep_len = self.reset(env), 0.0, 0
            agent.logs.update(state["logs"])
            print(f"resumed {self.dir} at step {t}", flush=True)
        # The test env lives in the evaluator, which continues its RNG on resume.
        dims = (env.observation_space.shape[0], env.action_space.shape[0], env.action_space.low, env.action_space.high)
        self.evaluator = Evaluator(args, type(agent), dims, state["rng"]["test_env"] if state is not None else None)
        self.config = {"algo": self.algo, "args": vars(args), "versions": versions(),
                       "torch_threads": torch.get_num_threads()}
        if state is not None:
            self.config.update(resumed_config(state["config"], self.config, t))
        with open(os.path.join(self.dir, "config.json"), "w") as f:
            json.dump(self.config, f, indent=2)
        # On resume TensorBoard drops the events at steps >= purge_step: those after the checkpoint.
        # Step t's own (its epoch's row, an episode ending there) came before it, and are kept.
        self.writer = SummaryWriter(self.dir, purge_step=t + 1 if state is not None else None)
        self.csv = ProgressCsv(os.path.join(self.dir, "progress.csv"), t if state is not None else None)
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda signum, frame: self.stopped.append(signum))
        self.progress = Progress(args.total_steps, t)
        self.t_start, self.t_epoch, self.t_epoch_start = time.time(), time.time(), t
        return t, o, ep_ret, ep_len

    def log_episode(self, t, ep_ret, ep_len):
        self.episodes.append((float(ep_ret), int(ep_len)))  # for the epoch's ep_return, ep_len (SpinningUp's EpRet, EpLen)
        self.writer.add_scalar("charts/episodic_return", ep_ret, t)
        self.writer.add_scalar("charts/episodic_length", ep_len, t)

    def step(self, t):
        self.progress.step(t)

    def end_epoch(self, t, agent):
        """The epoch's means of agent.logs (non-finite ones stop the run) and its SPS, to
        TensorBoard; then its test episodes, whose row goes to progress.csv when they are in."""
        sps = (t - self.t_epoch_start) / (time.time() - self.t_epoch)
        row = {"epoch": t // self.args.steps_per_epoch, "step": t}
        if self.episodes:  # the training episodes that ended in this epoch
            row["ep_return"], row["ep_len"] = (float(np.mean(x)) for x in zip(*self.episodes))
        self.episodes = []
        for k, v in reduce_logs(agent, t).items():
            self.writer.add_scalar(k, v, t)
            row[k.split("/", 1)[1]] = v
        self.writer.add_scalar("charts/SPS", sps, t)
        row.update(SPS=sps, time=self.elapsed + time.time() - self.t_start)  # time: before this epoch's evaluation
        for done in self.evaluator.submit(agent, row, is_eval_epoch(self.args, t)):
            self._write_row(*done)
        self.t_epoch, self.t_epoch_start = time.time(), t

    def _write_row(self, row, evals):
        row = {"epoch": row["epoch"], "step": row["step"], **evals, **row}  # evaluation first, SPS and time last
        for k, v in evals.items():
            self.writer.add_scalar(f"eval/{k}", v, row["step"])
        self.csv.write(row)
        self.writer.flush()
        self.progress.epoch(row["epoch"], row["step"], row)

    def checkpoint(self, t, o, ep_ret, ep_len, agent, rb):
        """Write checkpoint.pt (after the rows up to it); after a stop signal, exit 75."""
        for done in self.evaluator.flush():
            self._write_row(*done)
        check_finite(agent, t)  # never replace the last good checkpoint with a broken one
        env = self.env
        save_checkpoint({
            "t": t, "ep_ret": ep_ret, "ep_len": ep_len, "ep_rng": self.ep_rng, "obs": o, "episodes": list(self.episodes),
            "ep_actions": env.episode_actions(),
            "elapsed": self.elapsed + time.time() - self.t_start,
            "agent": agent.state_dict(), "buffer": rb.state_dict(), "logs": dict(agent.logs), "config": self.config,
            "rng": {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
                    "cuda": torch.cuda.get_rng_state() if self.device.type == "cuda" else None,
                    "action_space": env.action_space.np_random.bit_generator.state,
                    "test_env": self.evaluator.test_env_rng},
        }, self.dir)
        if self.stopped:
            self.writer.close()
            raise RunError(f"stopped by signal {signal.Signals(self.stopped[0]).name} at step {t}; checkpoint "
                           "written, continue with the same command plus --resume", EXIT_INTERRUPTED)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        try:  # keep an evaluation that finished before an error
            for done in self.evaluator.flush():
                self._write_row(*done)
        except RunError:
            pass
        self.evaluator.close()
        return False

    def finish(self, agent):
        """final_model.pt (actor, critics, config); then the checkpoints go, unless --keep-checkpoint
        (which keeps checkpoint.pt, for --resume with a larger --total-steps)."""
        self.writer.close()
        atomic_save({"actor": agent.actor.state_dict(), "qf": agent.qf.state_dict(), "config": self.config},
                    os.path.join(self.dir, "final_model.pt"))
        for name in CHECKPOINTS[1:] if self.args.keep_checkpoint else CHECKPOINTS:
            if os.path.exists(os.path.join(self.dir, name)):
                os.remove(os.path.join(self.dir, name))
        print(f"done: {self.dir}", flush=True)
        return self.dir
