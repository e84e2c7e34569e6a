"""Shared test helpers: run an algorithm script as a user would, and read what it wrote."""
import csv
import os
import subprocess
import sys
from pathlib import Path

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Two tiny epochs: random actions for 100 steps, then updates in blocks of 50; evaluation in this
# process (a child process costs a few seconds of start-up; tests/test_eval_compile.py covers it).
TINY = ["--total-steps", "400", "--steps-per-epoch", "200", "--start-steps", "100", "--update-after", "100",
        "--update-every", "50", "--eval-episodes", "1", "--max-ep-len", "100", "--batch-size", "32",
        "--no-eval-process"]
WALL_CLOCK = ("SPS", "time")


def script_cmd(script, logdir, *args):
    return [sys.executable, os.path.join(ROOT, script), "--logdir", str(logdir), *args]


def run_script(script, logdir, *args, timeout=300, check=True):
    """Run `python script --logdir logdir args...`; return the CompletedProcess."""
    p = subprocess.run(script_cmd(script, logdir, *args), cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    if check and p.returncode != 0:
        raise AssertionError(f"{script} exited {p.returncode}:\n{p.stdout}\n{p.stderr}")
    return p


def run_dir(logdir, env, exp_name, seed=0):
    return os.path.join(str(logdir), f"{env}__{exp_name}__s{seed}")


def read_progress(path, drop=WALL_CLOCK):
    """progress.csv rows as dicts of floats, without the wall-clock columns; an empty cell (a column
    that began in a later epoch, an epoch in which no training episode ended) is None."""
    with open(os.path.join(path, "progress.csv"), newline="") as f:
        return [{k: None if v == "" else float(v) for k, v in row.items() if k not in drop}
                for row in csv.DictReader(f)]


def event_files_in_written_order(path):
    """The run directory's TensorBoard event files in the order they were written: by the time of
    each file's first event, then by the writer's counter at the end of its name. Not by name:
    two writers of one process in one second write `...1766.host.42.9` and `...1766.host.42.10`,
    which sort the other way round."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    files = [os.path.join(path, f) for f in os.listdir(path) if ".tfevents." in f]

    def first_time(f):
        return next(iter(EventFileLoader(f).Load())).wall_time

    def counter(f):
        tail = os.path.basename(f).rsplit(".", 1)[-1]
        return int(tail) if tail.isdigit() else -1
    return sorted(files, key=lambda f: (first_time(f), counter(f)))


def tensorboard_scalars(path):
    """{tag: [(step, value), ...]} from the run directory's TensorBoard events, read file by file in
    the order written; a resumed run's writer starts its file with a SessionLog START at its purge
    step, which drops the earlier files' events at that step and after (as TensorBoard does)."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    from tensorboard.compat.proto.event_pb2 import SessionLog
    scalars = {}
    for f in event_files_in_written_order(path):
        for e in EventFileLoader(f).Load():
            if e.HasField("session_log") and e.session_log.status == SessionLog.START:
                scalars = {tag: [(s, v) for s, v in pts if s < e.step] for tag, pts in scalars.items()}
            for v in e.summary.value:
                value = v.simple_value if v.HasField("simple_value") else float(v.tensor.float_val[0])
                scalars.setdefault(v.tag, []).append((e.step, value))
    return {tag: pts for tag, pts in scalars.items() if pts}


def random_batch(seed, obs_dim, act_dim, batch, low=-1.0, high=1.0):
    """A seeded minibatch (o, a, r, o2, d) as ReplayBuffer.sample returns it: actions uniform in
    [low, high] (per-dimension arrays allowed), 20% of transitions terminal."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)
    o, a = torch.randn(batch, obs_dim, generator=g), lo + torch.rand(batch, act_dim, generator=g) * (hi - lo)
    o2, r, d = torch.randn(batch, obs_dim, generator=g), torch.randn(batch, generator=g), torch.rand(batch, generator=g)
    return o, a, r, o2, (d < 0.2).float()


def write_run(logdir, env, exp, seed, returns, steps=None, q_error=None):
    """A synthetic run directory whose progress.csv has the given test returns per epoch."""
    d = Path(logdir) / f"{env}__{exp}__s{seed}"
    d.mkdir(parents=True)
    steps = steps or [4000 * (i + 1) for i in range(len(returns))]
    q_error = q_error or [100.0 / (i + 1) for i in range(len(returns))]
    lines = ["epoch,step,test_return,test_return_std,q_error,qf_loss,time"]
    lines += [f"{i + 1},{s},{r},1.5,{q},0.1,{i}" for i, (s, r, q) in enumerate(zip(steps, returns, q_error))]
    (d / "progress.csv").write_text("\n".join(lines) + "\n")
    return d


def welch_by_hand(a, b):
    """Welch's t and its two-sided p from the formula: t = (mean a - mean b) / sqrt(s_a^2/n_a +
    s_b^2/n_b) on the Welch-Satterthwaite degrees of freedom (what scripts/stats.py is checked against)."""
    import math
    import numpy as np
    from scipy.stats import t as student
    a, b = np.asarray(a, float), np.asarray(b, float)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    return t, 2 * student.sf(abs(t), df)


def holm_by_hand(ps):
    """The i-th smallest p times (m - i), made non-decreasing in that order, capped at 1."""
    import numpy as np
    ps = np.asarray(ps, float)
    order = np.argsort(ps)
    out = np.empty(len(ps))
    out[order] = np.minimum(1, np.maximum.accumulate(ps[order] * (len(ps) - np.arange(len(ps)))))
    return list(out)
