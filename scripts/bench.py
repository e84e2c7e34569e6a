"""Training throughput of sac.py, sarc.py, td3.py, ddpg.py against Stable-Baselines3's SAC and TD3.

    pip install -r requirements-bench.txt      # stable-baselines3, torch kept at the pinned build
    python scripts/bench.py                    # 11 to 26 minutes on a quiet 2-core machine (docs/speed.md)
    python scripts/bench.py --quick            # about 1 minute: one repeat, short runs, no eval part
    git worktree add /tmp/base HEAD~3 && python scripts/bench.py --baseline /tmp/base   # before/after

Measures steady-state environment steps per second once gradient steps have started, with
start-up (imports, env construction, buffer allocation), the random-action phase and the first
epoch of updates excluded. Every measurement is a fresh process; the repeats are interleaved
(sac, sarc, td3, ddpg, SB3 SAC, SB3 TD3, then again, each repeat's order rotated by two and
reversed in every other repeat), and the table gives medians over repeats and ratios (the median
over repeats of the per-repeat ratio, so slow drifts in machine load cancel).

Matched settings: walker-walk, batch 100, 256x256 MLPs, lr 1e-3, gamma 0.99, polyak 0.995
(SB3 tau 0.005), fixed alpha 0.2 (SB3 ent_coef=0.2), TD3 exploration noise 0.1, target noise
0.2 clipped at 0.5, policy delay 2, replay size 1e6, 1000 uniform random steps before learning,
no evaluation, CPU. One gradient step per env step in both, but scheduled differently: SB3
trains after every env step (train_freq=1, gradient_steps=1); ours take 50 gradient steps after
every 50 env steps (SpinningUp's update_every=50).

Ours are run as `python ALGO.py --total-steps N --start-steps 1000 --update-after 1000
--eval-episodes 0 --steps-per-epoch E --logdir TMP ...` and read through the SPS column of
progress.csv (steps per second of an epoch, evaluation and logging excluded) for the epochs after
the first one with updates. SB3 runs in a child process on envs.make_env('walker-walk', seed),
timed by a callback between the same step counts.

Evaluation overhead: sac.py at the paper's cadence (--steps-per-epoch 4000, --eval-episodes 10),
with the test episodes in a child process (the default) and in the training process
(--no-eval-process). Measured inside each run, so that drifts in machine speed between runs
cancel: progress.csv's time column (training-loop wall time at the end of an epoch, before its
evaluation) advances by the previous epoch's evaluation (in process) or the wait for it (child)
plus this epoch's training time, steps / SPS. Overhead = the sum of the former over the latter.

SARC's gradient step over SAC's is also timed in this process, interleaved, with
scripts/ab_update.py (whole runs in separate processes scatter by +-5% even in one invocation,
more than the few percent between the two).

The gradient step alone against SB3's: sac.py's against SB3 SAC's and td3.py's against SB3 TD3's,
timed in this process, interleaved (ab_update.interleave), on the same random-action transitions,
minibatch sampling included on both sides. The steps/s ratio above is this step's ratio diluted
(or helped) by what else each library does per env step: acting, the env step, storing, and for
SB3 its per-step bookkeeping (callbacks, logger, train() called once per env step).

Evaluation child and trainer threads: with the test episodes in a child process, a trainer
thread that shares a core with the busy child stalls each parallel region it is part of. Measured
in this process, interleaved: sac.py's gradient-step time while a one-thread child runs test
episodes over the time while it idles, for a trainer of (cores - 1) threads (the scripts' default
while the child is used) and of one thread per core.

--baseline DIR also measures DIR's sac.py ... ddpg.py (another checkout, e.g. a git worktree of an
older commit), interleaved with these, and prints this checkout's speed over the baseline's.

Threads: --threads 1 (default) runs every process with OMP_NUM_THREADS=MKL_NUM_THREADS=1, the
same for ours and SB3; on a machine shared with other jobs (or in a sweep of parallel runs) a
2-thread PyTorch process loses many times its speed to OpenMP threads waiting on a busy core.
--threads 0 leaves each library at its default (ours: PyTorch's, one thread fewer while
the evaluation child runs). The `other load` column is the CPU (in cores)
used by other processes on the machine while a measurement ran; above ~0.2 the numbers are
perturbed.
"""
import argparse
import csv
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time

import ab_update  # scripts/ab_update.py

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OURS = ("sac", "sarc", "td3", "ddpg")
SB3 = ("sb3_sac", "sb3_td3")
SB3_PEER = {"sb3_sac": "sac", "sb3_td3": "td3"}  # ours, for the in-process gradient-step comparison
LABELS = {"sac": "sac.py", "sarc": "sarc.py", "td3": "td3.py", "ddpg": "ddpg.py",
          "sb3_sac": "SB3 SAC", "sb3_td3": "SB3 TD3"}
RANDOM_STEPS = 1000  # uniform random actions, no gradient step (ours: start_steps = update_after)
EVAL_VARIANTS = (("child", True, "test episodes in a child process (default)"),  # (key, child process, label)
                 ("inline", False, "test episodes in process (--no-eval-process)"))


# ---------------------------------------------------------------------------------------------
# Pure helpers (tested in tests/test_bench.py)
# ---------------------------------------------------------------------------------------------
def steady_sps(rows, first_step):
    """Steps per second over the progress.csv rows whose epoch starts at or after first_step.

    rows: dicts with 'step' and 'SPS' (as read by csv.DictReader). Epochs are combined by total
    steps over total seconds (each epoch's seconds = its steps / its SPS), not by averaging SPS."""
    steps = seconds = 0.0
    prev = 0
    for row in rows:
        step, sps = int(float(row["step"])), float(row["SPS"])
        if prev >= first_step and sps > 0:
            steps += step - prev
            seconds += (step - prev) / sps
        prev = step
    if steps == 0:
        raise ValueError(f"no progress.csv epoch starts at or after step {first_step}")
    return steps / seconds


def eval_overhead(rows):
    """Fraction of wall time the training process spent on evaluation, from progress.csv rows:
    for each epoch after the first, (time - previous time) - steps / SPS, over steps / SPS."""
    spent = train = 0.0
    for prev, row in zip(rows, rows[1:]):
        seconds = (int(float(row["step"])) - int(float(prev["step"]))) / float(row["SPS"])
        spent += float(row["time"]) - float(prev["time"]) - seconds
        train += seconds
    if train == 0:
        raise ValueError("need at least two progress.csv rows")
    return spent / train


def paired_ratio(num, den):
    """Median over repeats of num[i] / den[i] (lists of equal length; None entries skipped)."""
    pairs = [a / b for a, b in zip(num, den) if a is not None and b is not None and b > 0]
    return statistics.median(pairs) if pairs else None


def median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def fmt(x, spec):
    return "-" if x is None else format(x, spec)


# ---------------------------------------------------------------------------------------------
# Load of other processes during a measurement
# ---------------------------------------------------------------------------------------------
def _cpu_counters():
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    busy, total = sum(v) - v[3] - v[4], sum(v)
    import resource
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    ours = (ru.ru_utime + ru.ru_stime) * os.sysconf("SC_CLK_TCK")
    return busy, total, ours


def other_load(before, after):
    """Cores used by processes other than our children between two _cpu_counters() readings."""
    busy, total, ours = (a - b for a, b in zip(after, before))
    ncpu = os.cpu_count() or 1
    return max(0.0, (busy - ours) / (total / ncpu)) if total > 0 else 0.0


# ---------------------------------------------------------------------------------------------
# One measurement = one fresh process
# ---------------------------------------------------------------------------------------------
def label(algo):
    return f"{LABELS[algo[5:]]} (base)" if algo.startswith("base:") else LABELS[algo]


def child_env(threads):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if threads > 0:
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    return env


def repeat_order(algos, r):
    """The order of repeat r: the list rotated by 2r, and reversed in odd repeats, so that no script
    always goes first and neighbours (sac.py, sarc.py) take turns at going first."""
    k = 2 * r % len(algos)
    order = algos[k:] + algos[:k]
    return order[::-1] if r % 2 else order


def run_ours(algo, seed, cfg, tmp, extra=(), steps_per_epoch=None, eval_episodes=0, eval_process=True):
    """Returns (progress rows, other load). Raises RuntimeError with the script's stderr tail.
    algo "base:sac" is the --baseline checkout's sac.py."""
    root = ROOT
    if algo.startswith("base:"):
        root, algo = cfg.baseline, algo[len("base:"):]
    spe = steps_per_epoch or cfg.steps_per_epoch
    logdir = tempfile.mkdtemp(prefix=f"{algo}_", dir=tmp)
    cmd = [sys.executable, os.path.join(root, f"{algo}.py"), "--env", cfg.env, "--seed", str(seed),
           "--total-steps", str(cfg.total_steps if steps_per_epoch is None else cfg.eval_total_steps),
           "--start-steps", str(RANDOM_STEPS), "--update-after", str(RANDOM_STEPS),
           "--eval-episodes", str(eval_episodes), "--steps-per-epoch", str(spe),
           "--logdir", logdir, "--exp-name", "bench", "--device", "cpu",
           *([] if eval_process else ["--no-eval-process"]), *extra]
    before = _cpu_counters()
    proc = subprocess.run(cmd, cwd=root, env=child_env(cfg.threads), capture_output=True, text=True)
    load = other_load(before, _cpu_counters())
    if proc.returncode != 0:
        raise RuntimeError(f"{algo}.py exited {proc.returncode}: {proc.stderr.strip()[-800:]}")
    with open(os.path.join(logdir, f"{cfg.env}__bench__s{seed}", "progress.csv"), newline="") as f:
        return list(csv.DictReader(f)), load


def run_sb3(algo, seed, cfg):
    """Returns (steps/s, other load) from a child process running sb3_child()."""
    cmd = [sys.executable, os.path.abspath(__file__), "--_sb3-child", algo, "--env", cfg.env, "--seed", str(seed),
           "--_warm", str(RANDOM_STEPS + cfg.warm_steps), "--_measure", str(cfg.measure_steps)]
    before = _cpu_counters()
    proc = subprocess.run(cmd, cwd=ROOT, env=child_env(cfg.threads), capture_output=True, text=True)
    load = other_load(before, _cpu_counters())
    if proc.returncode != 0:
        raise RuntimeError(f"{LABELS[algo]} exited {proc.returncode}: {proc.stderr.strip()[-800:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])["sps"], load


def sb3_model(algo, env, seed, buffer_size=1_000_000):
    """SB3 SAC or TD3 on env with the matched settings, logging nowhere."""
    import numpy as np
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise
    common = dict(learning_rate=1e-3, buffer_size=buffer_size, learning_starts=RANDOM_STEPS, batch_size=100,
                  tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1, policy_kwargs=dict(net_arch=[256, 256]),
                  seed=seed, device="cpu", verbose=0)
    if algo == "sb3_sac":
        model = SAC("MlpPolicy", env, ent_coef=0.2, **common)
    else:
        n = env.action_space.shape[0]
        model = TD3("MlpPolicy", env, action_noise=NormalActionNoise(np.zeros(n), 0.1 * np.ones(n)), policy_delay=2,
                    target_policy_noise=0.2, target_noise_clip=0.5, **common)
    model.set_logger(Logger(folder=None, output_formats=[]))  # no SB3-<date> folder in /tmp
    return model


def sb3_child(algo, env_id, seed, warm, measure):
    """Train SB3 SAC/TD3 with the matched settings; print {"sps": ...} for steps warm..warm+measure."""
    sys.path.insert(0, ROOT)
    import envs
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t0 = self.t1 = None

        def _on_step(self):  # called after each env step, before that step's gradient step
            if self.num_timesteps == warm:
                self.t0 = time.perf_counter()
            elif self.num_timesteps == warm + measure:
                self.t1 = time.perf_counter()
            return True

    model = sb3_model(algo, envs.make_env(env_id, seed), seed)
    clock = Clock()
    # +1: the step at warm + measure must also have been trained on, like the others before it
    model.learn(total_timesteps=warm + measure + 1, callback=clock)
    print(json.dumps({"sps": measure / (clock.t1 - clock.t0)}))


def fill_sb3_buffer(model, rb):
    """Copy our ReplayBuffer's (o, a, r, o2, d) rows into the SB3 model's replay buffer, actions
    rescaled to SB3's [-1, 1] convention."""
    import numpy as np
    for row in rb.data[:rb.size].numpy():
        o, a, r, o2, d = np.split(row, np.cumsum(rb.dims)[:-1])
        model.replay_buffer.add(o[None], o2[None], model.policy.scale_action(a)[None], r, d, [{}])


def sb3_step_ratio(algo, env_id, threads, blocks=30, block=50):
    """SB3's gradient step over ours (SB3_PEER: sac.py for SB3 SAC, td3.py for SB3 TD3), timed in this
    process, interleaved (ab_update.interleave; A = ours, B = SB3), both on the same random-action
    transitions. Each side's step is what its training loop does per gradient step: ours
    agent.update(buffer.sample(100), j), SB3 model.train(gradient_steps=1), sampling included.
    Subnormals are flushed for both (our train() does it, SB3 does not: this can only favour SB3)."""
    import torch
    sys.path.insert(0, ROOT)
    import envs
    ours = ab_update.load(os.path.join(ROOT, f"{SB3_PEER[algo]}.py"), f"ours_{algo}")
    env = envs.make_env(env_id, 0)
    with ab_update.timing_settings(threads):
        rb, dims = ab_update.random_buffer(ours, env)
        model = sb3_model(algo, env, 0, buffer_size=rb.size)
        fill_sb3_buffer(model, rb)
        torch.manual_seed(0)
        agent = ours.Agent(*dims, ours.parse_args([]), torch.device("cpu"))
        return ab_update.interleave([lambda j: agent.update(rb.sample(100), j),
                                     lambda j: model.train(gradient_steps=1, batch_size=100)], blocks, block)


def _test_episodes_child(conn, env_id, dims):
    """Acting and env steps, as the scripts' evaluation child does, for the seconds asked."""
    sys.path.insert(0, ROOT)
    import torch
    import envs
    import sac
    torch.set_num_threads(1)
    env = envs.make_env(env_id, 1)
    agent = sac.Agent(*dims, sac.parse_args([]), torch.device("cpu"))
    o, _ = env.reset()
    conn.send("ready")
    while (seconds := conn.recv()) is not None:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            o, _, terminated, truncated, _ = env.step(agent.act(o, deterministic=True))
            if terminated or truncated:
                o, _ = env.reset()
        conn.send("done")


def contention(env_id, rounds=6, window=1.5):
    """{trainer threads: (ms per gradient step with the child idle, busy/idle time ratio)} for
    (cores - 1) and one thread per core; medians over interleaved rounds of `window` seconds each."""
    import multiprocessing
    import torch
    sys.path.insert(0, ROOT)
    import envs
    import sac
    rb, dims = ab_update.random_buffer(sac, envs.make_env(env_id, 0))
    torch.manual_seed(0)
    agent = sac.Agent(*dims, sac.parse_args([]), torch.device("cpu"))

    def ms_per_step(seconds):
        t0, n = time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            agent.update(rb.sample(100), n)
            n += 1
        return (time.perf_counter() - t0) / n * 1e3

    cores = os.cpu_count() or 1
    counts = sorted({max(1, cores - 1), cores})
    ctx = multiprocessing.get_context("spawn")
    conn, child_conn = ctx.Pipe()
    proc = ctx.Process(target=_test_episodes_child, args=(child_conn, env_id, dims))
    proc.start()
    idle, ratio = {n: [] for n in counts}, {n: [] for n in counts}
    with ab_update.timing_settings(counts[0]):
        try:
            conn.recv()
            ms_per_step(0.5)  # warm-up
            for r in range(rounds):
                for n in counts if r % 2 == 0 else counts[::-1]:
                    torch.set_num_threads(n)
                    idle[n].append(ms_per_step(window - 0.2))
                    conn.send(window)
                    ratio[n].append(ms_per_step(window - 0.2) / idle[n][-1])
                    conn.recv()
        finally:
            try:
                conn.send(None)
            except OSError:  # the child is gone; the error that ended the measurement is the one to see
                pass
            proc.join()
    return {n: (median(idle[n]), median(ratio[n])) for n in counts}


# ---------------------------------------------------------------------------------------------
# The benchmark
# ---------------------------------------------------------------------------------------------
def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    a = p.add_argument
    a("--quick", action="store_true", help="one repeat, 500 measured steps, no evaluation-overhead part (~1 min)")
    a("--repeats", type=int, default=3, help="interleaved repeats of every measurement")
    a("--measure-steps", type=int, default=2000, help="steady-state env steps measured per run")
    a("--warm-steps", type=int, default=1000, help="env steps with updates before measuring (ours: whole epochs)")
    a("--threads", type=int, default=1, help="OMP/MKL threads of every process (0 = each library's default)")
    a("--env", default="walker-walk", help="task (ours: --env; SB3: envs.make_env)")
    a("--algos", nargs="+", default=[*OURS, *SB3], choices=[*OURS, *SB3], help="what to measure")
    a("--no-eval", action="store_true", help="skip the evaluation-overhead measurement")
    a("--eval-repeats", type=int, default=1, help="interleaved repeats of the evaluation-overhead pair")
    a("--script-args", default="", help="extra flags for sac.py/sarc.py/td3.py/ddpg.py, e.g. --script-args=--compile")
    a("--baseline", metavar="DIR", help="also measure DIR's scripts (another checkout), interleaved, for before/after")
    a("--json", help="also write the raw numbers here")
    a("--_sb3-child", help=argparse.SUPPRESS)
    a("--seed", type=int, default=0, help=argparse.SUPPRESS)
    a("--_warm", type=int, help=argparse.SUPPRESS)
    a("--_measure", type=int, help=argparse.SUPPRESS)
    cfg = p.parse_args(argv)
    if cfg.quick:
        cfg.repeats, cfg.measure_steps, cfg.warm_steps, cfg.no_eval = 1, 500, 500, True
    # ours: epochs of steps_per_epoch; the first RANDOM_STEPS are random, the next warm_steps
    # (rounded up to whole epochs) are discarded, the measured epochs follow
    cfg.steps_per_epoch = 500 if cfg.quick else 1000
    if RANDOM_STEPS % cfg.steps_per_epoch or cfg.warm_steps % cfg.steps_per_epoch or cfg.measure_steps % cfg.steps_per_epoch:
        p.error(f"--warm-steps and --measure-steps must be multiples of {cfg.steps_per_epoch}")
    cfg.first_measured = RANDOM_STEPS + cfg.warm_steps
    cfg.total_steps = cfg.first_measured + cfg.measure_steps
    cfg.eval_total_steps = 16000  # four epochs of 4000 steps: the waits for three evaluations are measured
    return cfg


def main(argv=None):
    cfg = parse_args(argv)
    if cfg._sb3_child:
        return sb3_child(cfg._sb3_child, cfg.env, cfg.seed, cfg._warm, cfg._measure)
    algos = [a for a in cfg.algos if a in SB3 or os.path.exists(os.path.join(ROOT, f"{a}.py"))]
    if cfg.baseline:
        if not os.path.isdir(cfg.baseline):
            sys.exit(f"bench.py: --baseline {cfg.baseline}: no such directory")
        cfg.baseline = os.path.abspath(cfg.baseline)
        ours = [a for a in algos if a in OURS]
        algos = [x for a in ours for x in (a, f"base:{a}") if x == a or os.path.exists(os.path.join(cfg.baseline, f"{a}.py"))
                 ] + [a for a in algos if a in SB3]
    skipped = [a for a in cfg.algos if a not in algos]
    if any(a in SB3 for a in algos):
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            sys.exit("bench.py: stable-baselines3 is not installed: pip install -r requirements-bench.txt "
                     "(or pass --algos without sb3_*)")
    import platform
    import torch
    print(f"bench: {cfg.env}, {cfg.repeats} repeat(s), {cfg.measure_steps} measured steps after "
          f"{RANDOM_STEPS} random + {cfg.warm_steps} warm-up steps; threads per process: "
          f"{cfg.threads or 'library default'}; {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), "
          f"torch {torch.__version__}" + (f"; our scripts get {cfg.script_args}" if cfg.script_args else "")
          + (f"; not found: {', '.join(f'{a}.py' for a in skipped)}" if skipped else ""),
          flush=True)
    sps = {a: [None] * cfg.repeats for a in algos}
    load = {a: [] for a in algos}
    errors = {}
    t_start = time.time()
    with tempfile.TemporaryDirectory(prefix="sarc_bench_") as tmp:
        for r in range(cfg.repeats):
            for a in repeat_order(algos, r):
                if a in errors:
                    continue
                try:
                    if a in SB3:
                        sps[a][r], l = run_sb3(a, r, cfg)
                    else:
                        rows, l = run_ours(a, r, cfg, tmp, extra=shlex.split(cfg.script_args))
                        sps[a][r] = steady_sps(rows, cfg.first_measured)
                except (RuntimeError, ValueError, OSError, KeyError) as e:
                    errors[a] = str(e)
                    print(f"  {label(a)}: FAILED: {e}", file=sys.stderr, flush=True)
                    continue
                load[a].append(l)
                print(f"  repeat {r + 1}/{cfg.repeats}  {label(a):14s} {sps[a][r]:7.1f} steps/s  "
                      f"(other load {l:.2f} cores, {time.time() - t_start:.0f}s)", flush=True)
        step_ratio, sb3_steps = None, {}  # gradient steps alone, timed in this process
        if not cfg.quick:
            threads = cfg.threads or torch.get_num_threads()
            if "sac" in algos and "sarc" in algos:  # SARC's over SAC's
                step_ratio = ab_update.compare(os.path.join(ROOT, "sac.py"), os.path.join(ROOT, "sarc.py"), cfg.env,
                                               threads=threads)
            for sb3, ours in SB3_PEER.items():  # SB3's over ours: how much of the steps/s ratio is the update
                if ours in algos and sb3 in algos:
                    sb3_steps[sb3] = sb3_step_ratio(sb3, cfg.env, threads)
        evals = None
        if not cfg.no_eval and os.path.exists(os.path.join(ROOT, "sac.py")):
            evals = {key: [] for key, *_ in EVAL_VARIANTS}
            evals.update(load=[], **{f"{key}_sps": [] for key, *_ in EVAL_VARIANTS})
            for r in range(cfg.eval_repeats):
                for key, child, what in EVAL_VARIANTS:
                    rows, l = run_ours("sac", r, cfg, tmp, extra=shlex.split(cfg.script_args), steps_per_epoch=4000,
                                       eval_episodes=10, eval_process=child)
                    evals[key].append(eval_overhead(rows))
                    evals[f"{key}_sps"].append(steady_sps(rows, 4000))  # training speed beside the evaluations
                    evals["load"].append(l)
                    print(f"  eval overhead {r + 1}/{cfg.eval_repeats}  sac.py, {what}: +{100 * evals[key][-1]:.1f}%, "
                          f"training {evals[f'{key}_sps'][-1]:.1f} steps/s (other load {l:.2f} cores)", flush=True)
            evals["contention"] = contention(cfg.env)

    print()
    print(f"{'':14s} {'steps/s':>9s} {'ms/step':>8s} {'other load':>10s}  gradient steps")
    for a in algos:
        m = median(sps[a])
        sched = "1 after every env step" if a in SB3 else "50 after every 50 env steps"
        print(f"{label(a):14s} {fmt(m, '9.1f')} {fmt(m and 1e3 / m, '8.2f')} {fmt(median(load[a]), '10.2f')}  {sched}"
              + ("  FAILED" if a in errors else ""))
    print("\nratios (median over repeats of the per-repeat ratio of steps/s):")
    for num, den, what in (("sac", "sb3_sac", "sac.py / SB3 SAC"), ("sarc", "sb3_sac", "sarc.py / SB3 SAC"),
                           ("td3", "sb3_td3", "td3.py / SB3 TD3"), ("ddpg", "sb3_td3", "ddpg.py / SB3 TD3"),
                           ("sarc", "sac", "sarc.py / sac.py")):
        if num in sps and den in sps:
            r = paired_ratio(sps[num], sps[den])
            extra = f"   (wall time sarc/sac {1 / r:.3f})" if (num, den) == ("sarc", "sac") and r else ""
            print(f"  {what:18s} {fmt(r, '.3f')}{extra}")
    if step_ratio:
        print(f"  sarc.py / sac.py gradient-step time, in one process, interleaved (scripts/ab_update.py): "
              f"{step_ratio['ratio']:.3f} (quartiles {step_ratio['q1']:.3f}-{step_ratio['q3']:.3f}; "
              f"{step_ratio['b_ms']:.2f} against {step_ratio['a_ms']:.2f} ms)")
    for a in OURS:
        base, sb3 = f"base:{a}", "sb3_sac" if a in ("sac", "sarc") else "sb3_td3"
        if a in sps and base in sps:
            vs_sb3 = f"   (base / {LABELS[sb3]} {fmt(paired_ratio(sps[base], sps[sb3]), '.3f')})" if sb3 in sps else ""
            print(f"  {LABELS[a] + ' / base':18s} {fmt(paired_ratio(sps[a], sps[base]), '.3f')}{vs_sb3}")
    if sb3_steps:
        print("\ngradient step alone, in one process, interleaved (sampling included; the rest of a training step is "
              "acting, env step, storing):")
        for sb3, r in sb3_steps.items():
            what = f"{LABELS[sb3]} / {LABELS[SB3_PEER[sb3]]} time"
            print(f"  {what:25s} {r['ratio']:.3f} (quartiles {r['q1']:.3f}-{r['q3']:.3f}; "
                  f"{r['b_ms']:.2f} against {r['a_ms']:.2f} ms)")
    if evals:
        print(f"\nevaluation overhead (sac.py, 10 test episodes every 4000 steps; wall time spent on evaluation "
              f"over training time, within each run):")
        for key, child, what in EVAL_VARIANTS:
            print(f"  {what:46s} +{100 * median(evals[key]):.1f}%   (training meanwhile: "
                  f"{median(evals[f'{key}_sps']):.1f} steps/s)")
        print("\nevaluation child and trainer threads (sac.py gradient-step time while a 1-thread child runs test "
              "episodes, over the time while it idles; interleaved in one process):")
        cores = os.cpu_count() or 1
        for n, (ms, ratio) in evals["contention"].items():
            what = f"trainer {n} thread{'s' * (n > 1)}" + (" (one per core)" if n == cores else " (default with the child)")
            print(f"  {what:46s} x{ratio:.2f}   (child idle: {ms:.2f} ms per gradient step)")
    busy = [x for a in algos for x in load[a]]
    if busy and max(busy) > 0.2:
        print(f"\nnote: other processes used up to {max(busy):.2f} cores during the measurements; "
              "the absolute numbers are perturbed (the interleaved ratios less so)")
    if cfg.json:
        with open(cfg.json, "w") as f:
            json.dump({"config": {k: v for k, v in vars(cfg).items() if not k.startswith("_")}, "sps": sps,
                       "other_load": load, "eval": evals, "step_ratio_sarc_sac": step_ratio,
                       "step_ratio_sb3": sb3_steps, "errors": errors},
                      f, indent=2)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
