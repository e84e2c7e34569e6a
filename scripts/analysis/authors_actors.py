"""The authors' released final actors (results/reference/authors_actors/: SAC and SARC, the six
DMC tasks of Table 1 and the five PyBullet tasks of Appendix A, 5 seeds, saved at 2M steps),
evaluated in our environments beside the test return they logged: the DMC actors on today's
physics and on MuJoCo < 2.1.2's capsule inertia (envs.py's -legacyinertia tasks), the PyBullet
actors in pybullet-envs-gymnasium's tasks (theirs ran in old gym's pybullet_envs): which physics
do their runs belong to, and are our tasks theirs?

    python scripts/analysis/authors_actors.py                                  # the 60 DMC actors, 10 episodes each
    python scripts/analysis/authors_actors.py --tasks walker-walk --algos sarc --episodes 3
    python scripts/analysis/authors_actors.py --jobs 2 --out docs/reproduction/actors.md --per-actor docs/reproduction/actors_runs.md
    python scripts/analysis/authors_actors.py --suite pybullet --out docs/pybullet/actors.md --per-actor docs/pybullet/actors_each.md

Each actor runs --episodes deterministic episodes (the squashed mean action tanh(mu), as their
test episodes), the env seeded with --env-seed (PyBullet: --env-seed + the run's seed, a stream per
run as theirs had) and reset from that stream. Their DMC actors read the observation as dmc2gym
built it: dm_control's observation dict concatenated in the task's own order (walker:
orientations, height, velocity); make_env flattens it in the order of gymnasium's Dict space,
alphabetical (height, orientations, velocity). `their_order` builds the permutation
from the task's observation spec and checks it against the layout the index records. A PyBullet
actor reads the flat observation as it is (layout `flat:N`); one physics only.

Output: a table per task and algorithm (mean ± std over the seeds of: the logged return, the
return here on today's physics, on the old inertia; in how many seeds the old inertia's return is
nearer the logged one; old minus today, paired over seeds, with its t-test and that p adjusted by
Holm's method for all the table's tests), and with --per-actor
one row per actor. --suite pybullet: per task and algorithm the logged return, ours, ours minus
logged paired over seeds (Holm over the table) and in how many seeds our episodes differ from
their logged ones; per actor, their 10 episodes' mean ± std against ours, by Welch's test from
those summaries (Holm over the actors).
"""
import argparse
import csv
import os
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy import stats as scipy_stats

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # scripts/analysis/ -> the repository
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import envs  # noqa: E402
import runs as rundirs  # noqa: E402
import stats  # noqa: E402
from table import Cell, Markdown, emit, fmt_num, fmt_p, mean_std_text  # noqa: E402

ACTORS = os.path.join(ROOT, "results", "reference", "authors_actors")
PHYSICS = {"today": "", "legacy": envs.LEGACY_INERTIA}  # the env id's suffix of each physics
SUITES = ("dmc", "pybullet")


def suite_of(row):
    """'pybullet' for an actor that reads a flat observation (obs_layout flat:N), else 'dmc'."""
    return "pybullet" if row["obs_layout"].startswith("flat:") else "dmc"


def physics_of(row):
    """The physics an actor is run on: both for DMC, PyBullet's one for PyBullet."""
    return PHYSICS if suite_of(row) == "dmc" else {"today": ""}


def env_seed_of(row, env_seed):
    """The seed of an actor's env. DMC: env_seed for every actor, one stream of episodes, as
    dmc2gym's seed 1 gave all their runs. PyBullet: env_seed + the run's seed, a stream per seed,
    as each of their runs had its own (old pybullet_envs seeded itself from the OS): with one
    stream the five actors of a cell would share their episodes' start states, and the paired
    test over seeds would take that one draw for five."""
    return env_seed if suite_of(row) == "dmc" else env_seed + row["seed"]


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
    task's own order, as dmc2gym concatenated it; layout is that order as 'key:size ...'. Any
    other env (PyBullet): the identity and 'flat:N', the observation as gym gave it."""
    inner = getattr(env.unwrapped, "_env", None)
    if inner is None or not hasattr(inner, "observation_spec"):
        n = env.observation_space.shape[0]
        return np.arange(n), f"flat:{n}"
    spec = inner.observation_spec()  # an OrderedDict in the task's order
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
    return evaluate(os.path.join(folder, row["file"]), env_id, episodes, env_seed_of(row, env_seed), row["obs_layout"])


def evaluate_all(rows, folder, episodes, env_seed, jobs):
    """{(file, physics): the returns of the episodes} for every row and each of its physics."""
    todo = [(r, p, folder, episodes, env_seed) for r in rows for p in physics_of(r)]
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as pool:
            returns = list(pool.map(_job, todo))
    else:
        returns = [_job(j) for j in todo]
    return {(j[0]["file"], j[1]): r for j, r in zip(todo, returns)}


def sorted_rows(rows):
    return sorted(rows, key=lambda r: (rundirs.env_key(r["task"]), rundirs.exp_key(r["algo"]), r["seed"]))


def by_cell(rows):
    """{(task, algo): [rows]} in the tables' task and algorithm order."""
    cells = {}
    for r in sorted_rows(rows):
        cells.setdefault((r["task"], r["algo"]), []).append(r)
    return cells


def mean_pm_std(values):
    return mean_std_text(Cell(np.asarray(values, float), np.zeros(len(values))))


def tables(rows, means, episodes, env_seed):
    """(summary table per task and algorithm, one row per actor), markdown."""
    out = Markdown()
    how = (f"{episodes} deterministic episodes per actor, env seed {env_seed}; logged: the return their "
           "progress.txt holds for the epoch the actor was saved at (2M steps)")
    summary, ps = [], []
    for (task, algo), rs in by_cell(rows).items():
        logged = np.array([r["logged_test_return"] for r in rs])
        today = np.array([means[(r["file"], "today")] for r in rs])
        legacy = np.array([means[(r["file"], "legacy")] for r in rs])
        closer = int(np.sum(np.abs(legacy - logged) < np.abs(today - logged)))
        diff, p = stats.paired(legacy, today)
        summary.append([rundirs.env_label(task), rundirs.exp_label(algo), str(len(rs)), mean_pm_std(logged),
                        mean_pm_std(today), mean_pm_std(legacy), f"{closer} / {len(rs)}", f"{fmt_num(diff)} ({fmt_p(p)})"])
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
           for r in sorted_rows(rows)]
    each = out.table(f"Each actor: test return ({how})",
                     ["Task", "Algorithm", "seed", "logged", "today's physics", "old inertia"], per)
    return head, each


def welch_from_summaries(logged_mean, logged_std, n_logged, ours):
    """Welch's two-sided p of their n_logged episodes (known only as mean and std; SpinningUp logs
    the population std, ddof 0) against our episodes' returns; NaN where neither varies."""
    ours = np.asarray(ours, float)
    sd_logged = logged_std * np.sqrt(n_logged / (n_logged - 1))  # to the sample std Welch's test takes
    sd_ours = ours.std(ddof=1) if len(ours) > 1 else float("nan")
    if len(ours) < 2 or (sd_logged == 0 and sd_ours == 0):
        return float("nan")
    return float(scipy_stats.ttest_ind_from_stats(ours.mean(), sd_ours, len(ours), logged_mean, sd_logged,
                                                  n_logged, equal_var=False).pvalue)


def pybullet_tables(rows, returns, episodes, env_seed, n_logged=10, alpha=0.05):
    """(summary table per task and algorithm, one row per actor), markdown, for actors with one
    physics: returns[(file, 'today')] are each actor's episode returns here."""
    out = Markdown()
    how = (f"{episodes} deterministic episodes per actor in envs.make_env's task, env seed {env_seed} + the run's "
           f"seed; logged: the mean ± std of the {n_logged} test episodes their progress.txt holds for the epoch "
           "the actor was saved at (2M steps)")
    order = sorted_rows(rows)
    welch_p = [welch_from_summaries(r["logged_test_return"], r["logged_test_return_std"], n_logged,
                                    returns[(r["file"], "today")]) for r in order]
    welch_holm = dict(zip((r["file"] for r in order), stats.holm(welch_p)))
    summary, ps = [], []
    for (task, algo), rs in by_cell(rows).items():
        logged = np.array([r["logged_test_return"] for r in rs])
        ours = np.array([returns[(r["file"], "today")].mean() for r in rs])
        diff, p = stats.paired(ours, logged)
        differ = sum(1 for r in rs if welch_holm[r["file"]] < alpha)
        summary.append([task, rundirs.exp_label(algo), str(len(rs)), mean_pm_std(logged), mean_pm_std(ours),
                        f"{fmt_num(diff)} ({fmt_p(p)})", f"{differ} / {len(rs)}"])
        ps.append(p)
    for row, a in zip(summary, stats.holm(ps)):
        row.insert(6, fmt_p(a))
    n_tests = sum(np.isfinite(welch_p))
    head = out.table(f"The authors' final PyBullet actors in our tasks: test return, mean ± std over seeds ({how}); "
                     f"Holm: the paired p adjusted for the {sum(np.isfinite(ps))} tests of the table; differ: "
                     f"actors whose episodes here differ from their logged ones (Welch, Holm over the {n_tests} "
                     f"actors, p < {alpha})",
                     ["Task", "Algorithm", "seeds", "logged", "ours", "ours − logged (paired t, p)", "Holm p",
                      "actors that differ"], summary)
    per = []
    for r, p in zip(order, welch_p):
        ours = returns[(r["file"], "today")]
        sd = ours.std(ddof=1) if len(ours) > 1 else float("nan")
        per.append([r["task"], rundirs.exp_label(r["algo"]), str(r["seed"]),
                    f"{fmt_num(r['logged_test_return'])} ± {fmt_num(r['logged_test_return_std'])}",
                    f"{fmt_num(ours.mean())} ± {fmt_num(sd)}", fmt_num(ours.mean() - r["logged_test_return"]),
                    fmt_p(p), fmt_p(welch_holm[r["file"]])])
    each = out.table(f"Each PyBullet actor: test return, mean ± std over episodes ({how}; their std as SpinningUp "
                     "logs it, ddof 0, ours ddof 1); Welch's test of the two sets of episodes from their means "
                     f"and stds, and its p adjusted by Holm over the {n_tests} actors",
                     ["Task", "Algorithm", "seed", "logged", "ours", "ours − logged", "Welch p", "Holm p"], per)
    return head, each


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--actors", default=ACTORS, help="folder of the actors and their index.csv")
    p.add_argument("--suite", choices=SUITES, help="dmc: the DMC actors, on both physics; pybullet: the PyBullet "
                   "actors (default: the suite of --tasks, else dmc)")
    p.add_argument("--tasks", nargs="+", help="tasks (default: all of the suite in the index)")
    p.add_argument("--algos", nargs="+", help="sac, sarc (default: both)")
    p.add_argument("--episodes", type=int, default=10, help="deterministic episodes per actor (theirs: 10)")
    p.add_argument("--env-seed", type=int, default=0, help="seed of each actor's env (PyBullet: plus the run's seed)")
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
    suites = sorted({suite_of(r) for r in rows})
    if args.suite is None and args.tasks and len(suites) > 1:
        p.exit(2, "authors_actors.py: --tasks names DMC and PyBullet tasks; run each suite on its own "
                  "(--suite dmc, --suite pybullet)\n")
    suite = args.suite or (suites[0] if args.tasks and suites else "dmc")
    rows = [r for r in rows if suite_of(r) == suite]
    if not rows:
        p.exit(1, f"authors_actors.py: no {suite} actor of those tasks and algorithms in the index\n")
    returns = evaluate_all(rows, args.actors, args.episodes, args.env_seed, args.jobs)
    if suite == "dmc":
        head, each = tables(rows, {k: v.mean() for k, v in returns.items()}, args.episodes, args.env_seed)
    else:
        head, each = pybullet_tables(rows, returns, args.episodes, args.env_seed)
    emit(head, args.out)
    emit(each, args.per_actor)


if __name__ == "__main__":
    main()
