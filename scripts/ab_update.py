"""Gradient-step time of two algorithm files' Agent.update, interleaved in one process.

    python scripts/ab_update.py sac.py sarc.py                 # SARC's gradient step over SAC's
    python scripts/ab_update.py /tmp/before/sarc.py sarc.py    # after a change over before it
    python scripts/ab_update.py sarc.py sarc.py --b-args=--compile          # torch.compile over eager
    python scripts/ab_update.py sarc.py sarc.py --device cuda --b-args="--compile --cudagraphs"

scripts/bench.py times whole runs, one process each, and this machine's speed drifts by +-20% within
minutes; a change of a few percent in the gradient step drowns in that. Here both agents live in
one process and take turns: blocks of --block gradient steps alternate (A B, then B A, ...), each
block's time is paired with the other's next to it, and the median over --blocks pairs of B's time
over A's is printed with its quartiles (the same file against itself gives about 1.00 with
quartiles about +-0.04 at 40 blocks). Both agents start from the same seed and step on the same
minibatches, drawn from a replay buffer of random-action steps on --env; each agent gets its
file's defaults plus --a-args / --b-args. One thread by default, subnormals flushed as in train();
with --device cuda each block ends with a synchronize, so its time covers the GPU's work.
"""
import argparse
import contextlib
import importlib.util
import os
import shlex
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load(path, name):
    """The algorithm file at path as a module named name (two files may share a basename)."""
    if not os.path.isfile(path):
        sys.exit(f"ab_update.py: {path}: no such file")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    if not hasattr(module, "Agent"):
        sys.exit(f"ab_update.py: {path} defines no Agent (not one of sac.py, sarc.py, td3.py, ddpg.py)")
    return module


def random_buffer(module, env, size=2000):
    """module's ReplayBuffer filled with `size` random-action steps of env; and the agent's dims."""
    import torch
    dims = (env.observation_space.shape[0], env.action_space.shape[0], env.action_space.low, env.action_space.high)
    rb = module.ReplayBuffer(dims[0], dims[1], size, torch.device("cpu"))
    o, _ = env.reset(seed=0)
    for _ in range(size):
        a = env.action_space.sample()
        o2, r, terminated, truncated, _ = env.step(a)
        rb.store(o, a, r, o2, float(terminated))
        o = env.reset()[0] if terminated or truncated else o2
    return rb, dims


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("a", help="algorithm file A (the reference)")
    p.add_argument("b", help="algorithm file B")
    p.add_argument("--env", default="walker-walk", help="task whose dimensions and random transitions are used")
    p.add_argument("--blocks", type=int, default=40, help="pairs of blocks timed")
    p.add_argument("--block", type=int, default=50, help="gradient steps per block")
    p.add_argument("--batch-size", type=int, default=100, help="minibatch size")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu", help="where the agents and minibatches live")
    p.add_argument("--a-args", default="", help="flags for A's agent, e.g. --a-args='--hidden-sizes 400 300'")
    p.add_argument("--b-args", default="", help="flags for B's agent, e.g. --b-args=--compile")
    cfg = p.parse_args(argv)
    if cfg.blocks < 1 or cfg.block < 1 or cfg.threads < 1:
        p.error("--blocks, --block and --threads must be >= 1")
    return cfg


def compare(path_a, path_b, env_id="walker-walk", blocks=40, block=50, batch_size=100, threads=1,
            a_args=(), b_args=(), device="cpu"):
    """{a_ms, b_ms: median ms per gradient step; ratio, q1, q3: median and quartiles of B/A}.
    Sets torch's thread count and subnormal flushing for the measurement and puts them back."""
    import torch
    if device == "cuda" and not torch.cuda.is_available():
        sys.exit("ab_update.py: --device cuda: no CUDA device here")
    with timing_settings(threads):
        agents, batches = agents_and_batches(path_a, path_b, env_id, block, batch_size, a_args, b_args, device)
        steps = [lambda j, agent=agent: agent.update(batches[j], j) for agent in agents]
        return interleave(steps, blocks, block, torch.cuda.synchronize if device == "cuda" else None)


def agents_and_batches(path_a, path_b, env_id, n_batches, batch_size=100, a_args=(), b_args=(), device="cpu"):
    """The Agents of the two files, each from seed 0 with its file's defaults plus a_args / b_args,
    and n_batches minibatches of random-action transitions on env_id, all on device."""
    sys.path.insert(0, ROOT)
    import torch
    import envs
    modules = [load(os.path.abspath(path_a), "algo_a"), load(os.path.abspath(path_b), "algo_b")]
    try:
        env = envs.make_env(env_id, 0)
    except envs.UnknownEnvError as e:
        sys.exit(f"ab_update.py: {e}")
    rb, dims = random_buffer(modules[0], env)
    torch.manual_seed(0)
    batches = [tuple(x.to(device) for x in rb.sample(batch_size)) for _ in range(n_batches)]
    agents = []
    for m, extra in zip(modules, (a_args, b_args)):
        torch.manual_seed(0)
        agents.append(m.Agent(*dims, m.parse_args(["--batch-size", str(batch_size), *extra]), torch.device(device)))
    return agents, batches


@contextlib.contextmanager
def timing_settings(threads):
    """torch at `threads` threads with subnormals flushed, as train() runs it; both put back after."""
    import torch
    # torch has no getter for the flush mode (set_flush_denormal returns whether it is supported):
    # with flushing on, a float32 subnormal reads back as 0
    saved, flush = torch.get_num_threads(), torch.tensor(1e-40).item() == 0.0
    torch.set_flush_denormal(True)
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(saved)
        torch.set_flush_denormal(flush)


def interleave(steps, blocks, block, sync=None):
    """Time two step functions (called with j = 0 .. block-1, the step's number in its block) in
    alternating blocks: A B, then B A, ..., after one warm-up block each (optimizer state,
    allocator, compilation). sync(), if given, ends each block (torch.cuda.synchronize: queued GPU
    work). {a_ms, b_ms: median ms per step; ratio, q1, q3: median and quartiles of B/A}."""
    def one_block(step):
        t0 = time.perf_counter()
        for j in range(block):
            step(j)
        if sync is not None:
            sync()
        return (time.perf_counter() - t0) / block * 1e3

    for step in steps:
        one_block(step)
    times = ([], [])
    for k in range(blocks):
        for i in ((0, 1) if k % 2 == 0 else (1, 0)):
            times[i].append(one_block(steps[i]))
    ratios = [b / a for a, b in zip(*times)]
    q1, _, q3 = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else (ratios[0],) * 3
    return {"a_ms": statistics.median(times[0]), "b_ms": statistics.median(times[1]),
            "ratio": statistics.median(ratios), "q1": q1, "q3": q3}


def main(argv=None):
    cfg = parse_args(argv)
    r = compare(cfg.a, cfg.b, cfg.env, cfg.blocks, cfg.block, cfg.batch_size, cfg.threads,
                shlex.split(cfg.a_args), shlex.split(cfg.b_args), cfg.device)
    a, b = f"{cfg.a} {cfg.a_args}".strip(), f"{cfg.b} {cfg.b_args}".strip()
    print(f"A {a}: {r['a_ms']:.3f} ms per gradient step   B {b}: {r['b_ms']:.3f} ms   "
          f"B/A {r['ratio']:.3f} (quartiles {r['q1']:.3f}-{r['q3']:.3f}; {cfg.blocks} pairs of {cfg.block} steps, "
          f"{cfg.env}, batch {cfg.batch_size}, {cfg.threads} thread(s), {cfg.device})")
    return r


if __name__ == "__main__":
    main()
