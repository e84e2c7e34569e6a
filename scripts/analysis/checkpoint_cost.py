"""What a 2M-step run's checkpoints cost, measured: a walker-sized SAC agent (sac.py's networks) and
a replay buffer of --buffer-size rows (default 1M, SpinningUp's) filled with synthetic rows, as it
is from step 1,000,000 on; then the run's own checkpoint writer (runlib.save_checkpoint) three
times into a temporary folder, as every --checkpoint-every steps.

    python scripts/analysis/checkpoint_cost.py                    # walker-walk's sizes, 1M rows
    python scripts/analysis/checkpoint_cost.py --env cheetah-run --dir /scratch

Prints: the checkpoint's size; each write's wall time; the disk a run needs at its peak (while the
third checkpoint is written, checkpoint.pt and checkpoint.prev.pt are both on disk beside the new
one, plus final_model.pt at the end); the trainer's peak resident memory (this process: networks,
full buffer, the copy the checkpoint takes of it, the env) and the evaluation child's (a real one,
started as a run starts it); and the stall: a write's time against the time the run takes for
--checkpoint-every steps, from --sps env steps a second (default: 184, a table1_100k walker run's
logged SPS two runs at a time on the 2-core machine).
"""
import argparse
import os
import resource
import shutil
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # scripts/analysis/ -> the repository
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402
import torch  # noqa: E402

import envs  # noqa: E402
import runlib  # noqa: E402
import sac  # noqa: E402

MB = 1e6


def peak_rss_mb(pid=None):
    """The peak resident memory (VmHWM) of a process, MB; this one by default."""
    if pid is None:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / MB
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) * 1024 / MB for line in f if line.startswith("VmHWM"))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="walker-walk", help="the task whose sizes the buffer has")
    p.add_argument("--buffer-size", type=int, default=1_000_000, help="rows, all filled (SpinningUp: 1M)")
    p.add_argument("--checkpoint-every", type=int, default=100_000, help="steps between checkpoints (the scripts' default)")
    p.add_argument("--sps", type=float, default=184.0, help="env steps a second of the run, for the stall")
    p.add_argument("--dir", help="where to write (default: a temporary folder; the disk checkpoints go to)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    env = envs.make_env(args.env, seed=0)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    run_args = sac.parse_args(["--env", args.env, "--buffer-size", str(args.buffer_size)])
    agent = sac.Agent(obs_dim, act_dim, env.action_space.low, env.action_space.high, run_args, torch.device("cpu"))
    rb = sac.ReplayBuffer(obs_dim, act_dim, args.buffer_size, torch.device("cpu"))
    rb.data.normal_(generator=torch.Generator().manual_seed(0))  # every row written, as after 1M steps
    rb.ptr, rb.size = 0, args.buffer_size
    rss_filled = peak_rss_mb()
    work = tempfile.mkdtemp(prefix="ckpt_cost.", dir=args.dir)
    try:
        times = []
        for k in range(3):
            state = {"t": (k + 1) * args.checkpoint_every, "agent": agent.state_dict(), "buffer": rb.state_dict(),
                     "obs": np.zeros(obs_dim, np.float32), "logs": {}, "config": {"args": vars(run_args)}}
            t0 = time.perf_counter()
            runlib.save_checkpoint(state, work)
            times.append(time.perf_counter() - t0)
            del state
        size = os.path.getsize(os.path.join(work, "checkpoint.pt")) / MB
        runlib.atomic_save({"actor": agent.actor.state_dict(), "qf": agent.qf.state_dict()},
                           os.path.join(work, "final_model.pt"))
        final = os.path.getsize(os.path.join(work, "final_model.pt")) / MB
    finally:
        shutil.rmtree(work, ignore_errors=True)
    rss_peak = peak_rss_mb()
    ev = runlib.Evaluator(argparse.Namespace(**{**vars(run_args), "eval_process": True}), sac.Agent,
                          (obs_dim, act_dim, env.action_space.low, env.action_space.high))
    ev.flush()  # the child has made its test env and agent
    ev.submit(agent, {"epoch": 1, "step": 4000})
    ev.flush()  # and evaluated once
    child = peak_rss_mb(ev.proc.pid)
    ev.close()
    rows = args.buffer_size * sum(rb.dims)
    between = args.checkpoint_every / args.sps
    print(f"{args.env}: obs {obs_dim}, act {act_dim}; buffer {args.buffer_size:,} rows x {sum(rb.dims)} float32 = "
          f"{rows * 4 / MB:.0f} MB")
    print(f"checkpoint.pt: {size:.0f} MB; final_model.pt: {final:.2f} MB")
    print(f"write times: {', '.join(f'{t:.2f} s' for t in times)} (the first without a previous checkpoint to move)")
    print(f"disk at the peak (checkpoint.pt + checkpoint.prev.pt + the one being written + final_model.pt): "
          f"{3 * size + final:.0f} MB")
    print(f"trainer peak resident memory: {rss_peak:.0f} MB ({rss_filled:.0f} MB with the buffer full, before a "
          f"checkpoint); evaluation child: {child:.0f} MB; together {rss_peak + child:.0f} MB")
    print(f"stall: a write of {max(times):.2f} s every {args.checkpoint_every:,} steps ({between:.0f} s at {args.sps:g} "
          f"steps/s) is {100 * max(times) / between:.2f}% of the run's time")


if __name__ == "__main__":
    main()
