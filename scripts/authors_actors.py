"""The authors' released final actors (results/reference/authors_actors/: SAC and SARC, the six
DMC tasks of Table 1, 5 seeds, saved at 2M steps), evaluated in our environments on today's
physics and on MuJoCo < 2.1.2's capsule inertia (envs.py's -legacyinertia tasks), beside the
test return they logged: which physics do their runs belong to, and are our tasks theirs?

    python scripts/authors_actors.py                                  # all 60 actors, 10 episodes each
    python scripts/authors_actors.py --tasks walker-walk --algos sarc --episodes 3
    python scripts/authors_actors.py --jobs 2 --out docs/reproduction/actors.md --per-actor docs/reproduction/actors_runs.md

Each actor runs --episodes deterministic episodes (the squashed mean action tanh(mu), as their
test episodes), the env seeded with --env-seed and reset from that stream. Their actors read the
observation as dmc2gym built it: dm_control's observation dict concatenated in the task's own
order (walker: orientations, height, velocity); make_env flattens it in the order of gymnasium's
Dict space, alphabetical (height, orientations, velocity). `their_order` builds the permutation
from the task's observation spec and checks it against the layout the index records.

Output: a table per task and algorithm (mean ± std over the seeds of: the logged return, the
return here on today's physics, on the old inertia; in how many seeds the old inertia's return is
nearer the logged one; old minus today, paired over seeds, with its t-test and that p adjusted by
Holm's method for all the table's tests), and with --per-actor
one row per actor.
"""
import argparse
import csv
import os
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import envs  # noqa: E402
import runs as rundirs  # noqa: E402
import stats  # noqa: E402
from table import Markdown, emit, fmt_num, fmt_p  # noqa: E402

ACTORS = os.path.join(ROOT, "results", "reference", "authors_actors")
PHYSICS = {"today": "", "legacy": envs.LEGACY_INERTIA}  # the env id's suffix of each physics


def read_index(folder=ACTORS):
    """The actors' index.csv as a list of dicts (seed, epoch and step as int, returns as float)."""
    path = os.path.join(folder, "index.csv")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no {path}: the authors' actors are in results/reference/authors_actors/")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r.update(seed=int(r["seed"]), epoch=int(r["epoch"]), step=int(r["step"]),
                 logged_test_return=float(r["logged_test_return"]),
                 logged_test_return_std=float(r["logged_test_return_std"]))
    return rows


def their_order(env):
    """(perm, layout) for a DMC env made by envs.make_env: ours[perm] is the observation in the
    task's own order, as dmc2gym concatenated it; layout is that order as 'key:size ...'."""
    spec = env.unwrapped._env.observation_spec()  # an OrderedDict in the task's order
    ours = env.unwrapped.observation_space.spaces  # the Dict that FlattenObservation flattened, in its order
    offset, where = 0, {}
    for key, space in ours.items():
        size = int(np.prod(space.shape))
        where[key] = np.arange(offset, offset + size)
        offset += size
    perm = np.concatenate([where[key] for key in spec])
    layout = " ".join(f"{key}:{int(np.prod(s.shape))}" for key, s in spec.items())
    return perm, layout


def load_actor(path):
    """The actor's arrays (float32) from a released .npz (no pickle)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k].astype(np.float32) for k in z.files}


def act(w, obs):
    """SpinningUp's deterministic SquashedGaussianMLPActor action: tanh(mu(relu(relu(...))))."""
    h = np.maximum(w["net.0.weight"] @ obs + w["net.0.bias"], 0)
    h = np.maximum(w["net.2.weight"] @ h + w["net.2.bias"], 0)
    return np.tanh(w["mu_layer.weight"] @ h + w["mu_layer.bias"])


def evaluate(path, env_id, episodes, env_seed, layout=None):
    """The returns of `episodes` deterministic episodes of the actor at path on env_id."""
    env = envs.make_env(env_id, seed=env_seed)
    perm, theirs = their_order(env)
    if layout is not None and theirs != layout:
        raise ValueError(f"{env_id}: the task's observation order is {theirs}, the actor's index says {layout}")
    w = load_actor(path)
    if w["net.0.weight"].shape[1] != len(perm):
        raise ValueError(f"{path}: the actor reads {w['net.0.weight'].shape[1]} numbers, {env_id} gives {len(perm)}")
    returns = []
    for _ in range(episodes):
        obs, _ = env.reset()
        ret, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, _ = env.step(act(w, obs[perm]).astype(np.float32))
            ret += float(r)
            done = terminated or truncated
        returns.append(ret)
    env.close()
    return np.array(returns)


def _job(job):
    row, physics, folder, episodes, env_seed = job
    env_id = row["task"] + PHYSICS[physics]
    return evaluate(os.path.join(folder, row["file"]), env_id, episodes, env_seed, row["obs_layout"]).mean()


def evaluate_all(rows, folder, episodes, env_seed, jobs):
    """{(file, physics): mean return over the episodes} for every row and physics."""
    todo = [(r, p, folder, episodes, env_seed) for r in rows for p in PHYSICS]
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as pool:
            means = list(pool.map(_job, todo))
    else:
        means = [_job(j) for j in todo]
    return {(j[0]["file"], j[1]): m for j, m in zip(todo, means)}


def tables(rows, means, episodes, env_seed):
    """(summary table per task and algorithm, one row per actor), markdown."""
    out = Markdown()
    how = (f"{episodes} deterministic episodes per actor, env seed {env_seed}; logged: the return their "
           "progress.txt holds for the epoch the actor was saved at (2M steps)")
    cells = {}
    for r in rows:
        cells.setdefault((r["task"], r["algo"]), []).append(r)
    summary, ps = [], []
    for (task, algo), rs in sorted(cells.items(), key=lambda kv: (rundirs.env_key(kv[0][0]), rundirs.exp_key(kv[0][1]))):
        logged = np.array([r["logged_test_return"] for r in rs])
        today = np.array([means[(r["file"], "today")] for r in rs])
        legacy = np.array([means[(r["file"], "legacy")] for r in rs])
        closer = int(np.sum(np.abs(legacy - logged) < np.abs(today - logged)))

        def ms(v):
            m, s = rundirs.mean_std(v)
            return f"{fmt_num(m)} ± {fmt_num(s)}"
        diff, p = stats.paired(legacy, today)
        summary.append([rundirs.env_label(task), rundirs.exp_label(algo), str(len(rs)), ms(logged), ms(today),
                        ms(legacy), f"{closer} / {len(rs)}", f"{fmt_num(diff)} ({fmt_p(p)})"])
        ps.append(p)
    # one paired test per row: adjust them together, as the board does its cells
    for row, a in zip(summary, stats.holm(ps)):
        row.append(fmt_p(a))
    head = out.table(f"The authors' final actors in our tasks: test return, mean ± std over seeds ({how}); "
                     f"Holm: the paired p adjusted for the {sum(np.isfinite(ps))} tests of the table",
                     ["Task", "Algorithm", "seeds", "logged", "today's physics", "old inertia",
                      "old inertia closer to logged", "old − today (paired t, p)", "Holm p"], summary)
    per = [[rundirs.env_label(r["task"]), rundirs.exp_label(r["algo"]), str(r["seed"]),
            fmt_num(r["logged_test_return"]), fmt_num(means[(r["file"], "today")]),
            fmt_num(means[(r["file"], "legacy")])]
           for r in sorted(rows, key=lambda r: (rundirs.env_key(r["task"]), rundirs.exp_key(r["algo"]), r["seed"]))]
    each = out.table(f"Each actor: test return ({how})",
                     ["Task", "Algorithm", "seed", "logged", "today's physics", "old inertia"], per)
    return head, each


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--actors", default=ACTORS, help="folder of the actors and their index.csv")
    p.add_argument("--tasks", nargs="+", help="tasks (default: all in the index)")
    p.add_argument("--algos", nargs="+", help="sac, sarc (default: both)")
    p.add_argument("--episodes", type=int, default=10, help="deterministic episodes per actor (theirs: 10)")
    p.add_argument("--env-seed", type=int, default=0, help="seed of each actor's env")
    p.add_argument("--jobs", type=int, default=1, help="actors evaluated at once (processes)")
    p.add_argument("--out", help="write the summary table here (default: stdout)")
    p.add_argument("--per-actor", help="write the one-row-per-actor table here (default: stdout)")
    args = p.parse_args(argv)
    if args.episodes < 1 or args.jobs < 1:
        p.error("--episodes and --jobs must be at least 1")
    try:
        rows = [r for r in read_index(args.actors)
                if (not args.tasks or r["task"] in args.tasks) and (not args.algos or r["algo"] in args.algos)]
    except FileNotFoundError as e:
        p.exit(1, f"authors_actors.py: {e}\n")
    if not rows:
        p.exit(1, "authors_actors.py: no actor of those tasks and algorithms in the index\n")
    means = evaluate_all(rows, args.actors, args.episodes, args.env_seed, args.jobs)
    head, each = tables(rows, means, args.episodes, args.env_seed)
    emit(head, args.out)
    emit(each, args.per_actor)


if __name__ == "__main__":
    main()
