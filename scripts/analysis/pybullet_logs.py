"""What the authors' PyBullet logs (results/reference/authors_curves.csv) show about their runs,
beside ours: the episode lengths of the first epochs (these tasks end an episode when the robot
falls), how their episodes end (the time limit), and whether their runs of a task share one
environment stream, as their DMC runs do.

    python scripts/analysis/pybullet_logs.py                                   # both pages' tables to stdout
    python scripts/analysis/pybullet_logs.py --random-seeds 0 1 2 3 4 --early docs/pybullet/early_epochs.md \\
        --streams docs/pybullet/streams.md

Their loop (SpinningUp's sac.py) takes uniform random actions while t <= 10000, i.e. in all of
epochs 1 and 2 of 4000 steps, whatever the algorithm: those epochs measure the task under random
actions. --random-seeds runs our task the same way (envs.make_env seeded as sac.py seeds its
training env, random actions from its seeded action space, an episode ending on termination,
the time limit or 1000 steps, counted in the epoch it ends in, as theirs): the first two epochs
of our runs of those seeds. Our runs under --runs are shown beside theirs from their
progress.csv's ep_len, test_ep_len and ep_return (runs made before progress.csv had these columns
sent them to TensorBoard only, and are left out).

Whether runs share a stream: in epochs 1 and 2 the training returns depend on the env's
randomness (start states, targets) and the random actions only, so runs that share one stream
log the same AverageEpRet to every digit (their DMC runs: dmc2gym seeds every task with 1), and
runs with a stream each log different ones.
"""
import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # scripts/analysis/ -> the repository
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import runs as rundirs  # noqa: E402
import stats  # noqa: E402
from table import Cell, Markdown, cell_text, emit, fmt_num, fmt_p  # noqa: E402

REFERENCE = os.path.join(ROOT, "results", "reference", "authors_curves.csv")
RUNS = os.path.join(ROOT, "results", "pybullet_100k")
STEPS_PER_EPOCH = 4000
RANDOM_EPOCHS = 2       # SpinningUp's start_steps 10000: epochs 1 and 2 are random actions only
MAX_EP_LEN = 1000       # SpinningUp's max_ep_len, and ours (--max-ep-len)
COLUMNS = ("ep_len", "test_ep_len", "ep_return")


def epoch_of(run):
    return np.rint(run.steps / STEPS_PER_EPOCH).astype(int)


def at_epoch(runs, metric, epoch):
    """Each run's metric at that epoch (runs without it or without the column left out)."""
    out = []
    for r in runs:
        hit = np.nonzero(epoch_of(r) == epoch)[0]
        if metric in r.data and len(hit):
            out.append(r.data[metric][hit[-1]])
    return np.array(out, dtype=float)


def ms(values):
    """mean ± std (n) as the tables print a cell (one value: no std), or – without values."""
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    return cell_text(Cell(values, np.zeros(len(values)))) if len(values) else "–"


def random_epochs(task, seed, epochs=RANDOM_EPOCHS, max_ep_len=MAX_EP_LEN):
    """[(mean episode length, mean episode return) per epoch] of uniform random actions in
    envs.make_env(task, seed), as sac.py's first start_steps steps run: its training env seeded
    with the run's seed, env.action_space.sample(), one continuous stream of episodes; an
    episode is counted in the epoch it ends in (NaN for an epoch where none ends)."""
    import envs
    env = envs.make_env(task, seed)
    o, _ = env.reset()
    ended = [[] for _ in range(epochs)]
    ep_ret, ep_len = 0.0, 0
    for t in range(epochs * STEPS_PER_EPOCH):
        o, r, terminated, truncated, _ = env.step(env.action_space.sample())
        ep_ret, ep_len = ep_ret + float(r), ep_len + 1
        if terminated or truncated or ep_len == max_ep_len:
            ended[t // STEPS_PER_EPOCH].append((ep_len, ep_ret))
            o, _ = env.reset()
            ep_ret, ep_len = 0.0, 0
    env.close()
    return [tuple(np.mean(e, axis=0)) if e else (np.nan, np.nan) for e in ended]


def time_limit(task):
    """The task's TimeLimit as pybullet-envs-gymnasium registers it (the values old gym's
    pybullet_envs registered: Reacher 150, the locomotion tasks 1000)."""
    import gymnasium as gym
    import envs
    envs._register_pybullet()
    return gym.registry[task].max_episode_steps if task in gym.registry else None


def load_ours(logdirs):
    """Our PyBullet runs under logdirs (those that exist), with their config.json's env seed."""
    dirs = [d for d in logdirs if os.path.isdir(d)]
    runs = rundirs.load_runs(dirs, envs=["*Bullet*"]) if dirs else []
    for r in runs:
        config = rundirs.read_config(r.path)
        a = config["args"] if config is not None else None
        r.stream = None if a is None else a.get("env_seed") if a.get("env_seed") is not None else f"own {a.get('seed', r.seed)}"
    return runs


def early_tables(theirs, ours, random, epochs, seeds):
    """(episode lengths of the first epochs, the random-action epochs against ours, how episodes end)."""
    out = Markdown()
    tasks = rundirs.envs_of(theirs)
    have = {c: any(c in r.data for r in ours) for c in COLUMNS}
    rows = []
    for (task, algo), rs in theirs.items():
        for metric in ("ep_len", "test_ep_len"):
            rows.append([task, rundirs.exp_label(algo), "authors'", metric]
                        + [ms(at_epoch(rs, metric, e)) for e in range(1, epochs + 1)])
            mine = [r for r in ours if r.env == task and r.exp == algo]
            if have[metric] and mine:
                rows.append([task, rundirs.exp_label(algo), "ours", metric]
                            + [ms(at_epoch(mine, metric, e)) for e in range(1, epochs + 1)])
    missing = [c for c in ("ep_len", "test_ep_len") if not have[c]]
    notes = []
    if missing:
        notes.append(f"Ours: {'no runs yet' if not ours else 'our progress.csv has no column ' + ', '.join(missing)}"
                     "; the next table has our task under random actions for epochs 1 and 2.")
    lengths = out.table(f"Episode lengths of the first {epochs} epochs (4000 steps each): ep_len, the mean length of "
                        "the epoch's training episodes; test_ep_len, of its 10 deterministic test episodes; mean ± "
                        "std over seeds (n). Epochs 1 and 2 are uniform random actions",
                        ["Task", "Algorithm", "whose", "metric"] + [f"epoch {e}" for e in range(1, epochs + 1)],
                        rows, notes)
    rand_rows, ps = [], []
    for task in tasks:
        pooled = [r for (t, _), rs in theirs.items() if t == task for r in rs]  # sac and sarc act alike here
        for e in range(1, RANDOM_EPOCHS + 1):
            row = [task, str(e)]
            for k, metric in enumerate(("ep_len", "ep_return")):
                a = at_epoch(pooled, metric, e)
                b = np.array([random[(task, s)][e - 1][k] for s in seeds]) if seeds else np.array([])
                ps.append(stats.welch(b, a)[1] if len(b) else float("nan"))
                row += [ms(a), ms(b), fmt_p(ps[-1]), None]
            rand_rows.append(row)
    holm = iter(stats.holm(ps))  # over every test of the table, in the order they were made
    rand_rows = [[fmt_p(next(holm)) if c is None else c for c in row] for row in rand_rows]
    random_table = out.table(
        "Epochs 1 and 2, uniform random actions: the training episodes' mean length and return, the authors' SAC "
        f"and SARC runs pooled (their policies do not act yet) against our task run the same way "
        f"(seeds {' '.join(map(str, seeds)) if seeds else '–'}: the first two epochs of our runs of those seeds); "
        f"mean ± std over runs (n), Welch's p and that p adjusted by Holm for the {sum(np.isfinite(ps))} tests of "
        "the table",
        ["Task", "epoch", "ep_len authors'", "ep_len ours", "p", "p (Holm)", "ep_return authors'", "ep_return ours",
         "p", "p (Holm)"],
        rand_rows, [] if seeds else ["Ours: not run (--random-seeds)."])
    end_rows = []
    for task in tasks:
        rs = [r for (t, _), runs in theirs.items() if t == task for r in runs]
        limit = time_limit(task)
        train = np.concatenate([r.data["ep_len"] for r in rs])
        test = np.concatenate([r.data["test_ep_len"] for r in rs])
        early = limit is not None and limit < MAX_EP_LEN
        # every episode at the limit: 4000 / limit of them end there per epoch; some: at most that many
        per_epoch = ("0" if not early else fmt_num(STEPS_PER_EPOCH / limit) if np.all(train == limit)
                     else f"≤ {fmt_num(STEPS_PER_EPOCH / limit)}")
        end_rows.append([task, str(limit), f"{fmt_num(train.min())} to {fmt_num(train.max())}",
                         f"{fmt_num(test.min())} to {fmt_num(test.max())}",
                         "terminal (done = 1)" if early else "not terminal (ep_len = max_ep_len)",
                         "not terminal (truncated)", per_epoch])
    ends = out.table(
        f"How an episode ends at the time limit: the task's TimeLimit (old gym's pybullet_envs and "
        f"pybullet-envs-gymnasium register the same), against max_ep_len {MAX_EP_LEN} (SpinningUp's and ours); the "
        "range over all epochs and runs of the authors' mean training and test episode lengths; how that last "
        "transition is stored in their replay buffer (old gym's done, kept unless ep_len == max_ep_len) and ours "
        "(sac.py: done = terminated only, unless --time-limit-done); transitions per 4000-step epoch stored "
        "differently (every episode at the limit)",
        ["Task", "time limit", "authors' ep_len", "authors' test_ep_len", "theirs at the limit", "ours at the limit",
         "per epoch"], end_rows)
    return lengths, random_table, ends


def streams_table(every, ours):
    """Per task: how many distinct epoch-1 and epoch-2 training returns their runs logged."""
    out = Markdown()
    rows = []
    for task in rundirs.envs_of(every):
        rs = [r for (t, _), runs in every.items() if t == task for r in runs]
        e1, e2 = at_epoch(rs, "ep_return", 1), at_epoch(rs, "ep_return", 2)
        n1, n2 = len(np.unique(e1)), len(np.unique(e2))
        verdict = ("one stream" if n1 == n2 == 1 else "a stream per run" if n1 == n2 == len(rs)
                   else f"{max(n1, n2)} streams")
        mine = [r for r in ours if rundirs.reference_task(r.env) == task]
        known = mine and all(r.stream is not None for r in mine)
        mine_text = f"{len({r.stream for r in mine})} stream{'s' * (len({r.stream for r in mine}) != 1)} in {len(mine)} runs" if known else "–"
        rows.append([rundirs.env_label(task), str(len(rs)), str(n1), str(n2),
                     f"{fmt_num(e1.min())} to {fmt_num(e1.max())}", verdict, mine_text])
    return out.table(
        "One environment stream per task, or one per run? Distinct values among the authors' runs of a task (all "
        "algorithms and seeds) of the epoch's mean training return (AverageEpRet) in epochs 1 and 2, whose actions "
        "are uniform random; ours: the streams our runs' config.json names (env seed = run seed unless --env-seed)",
        ["Task", "authors' runs", "distinct epoch 1", "distinct epoch 2", "epoch-1 return, min to max", "authors'",
         "ours"], rows)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reference", default=REFERENCE, help="the authors' curves")
    p.add_argument("--runs", nargs="*", default=[RUNS], help="folders of our PyBullet runs (missing: none yet)")
    p.add_argument("--epochs", type=int, default=5, help="first epochs shown")
    p.add_argument("--random-seeds", type=int, nargs="*", default=[],
                   help="seeds of our task run with random actions for epochs 1 and 2 (as sac.py's runs of them)")
    p.add_argument("--early", help="write the episode-length tables here (default: stdout)")
    p.add_argument("--streams", help="write the streams table here (default: stdout)")
    args = p.parse_args(argv)
    if args.epochs < 1:
        p.error("--epochs must be at least 1")
    try:
        every = rundirs.group_runs(rundirs.load_reference(args.reference))
    except (KeyError, FileNotFoundError) as e:
        p.exit(2, f"pybullet_logs.py: {e.args[0] if e.args else e}\n")
    theirs = {k: v for k, v in every.items() if "Bullet" in k[0]}
    if not theirs or any(c not in rs[0].data for rs in theirs.values() for c in COLUMNS):
        p.exit(2, f"pybullet_logs.py: {args.reference} has no PyBullet rows with the columns {', '.join(COLUMNS)}\n")
    ours = load_ours(args.runs)
    random = {(task, s): random_epochs(task, s) for task in rundirs.envs_of(theirs) for s in args.random_seeds}
    lengths, random_table, ends = early_tables(theirs, ours, random, args.epochs, args.random_seeds)
    emit("\n\n".join([lengths, random_table, ends]), args.early)
    emit(streams_table(every, ours), args.streams)


if __name__ == "__main__":
    main()
