"""Run directories written by sarc.py, sac.py, td3.py and ddpg.py: finding, loading, grouping
and aligning them, plus the names and orders used in figures and tables. Shared by plot.py and
table.py.

A run directory is {logdir}/{env}__{exp_name}__s{seed}/ holding progress.csv, one row per epoch
with the columns epoch, step, test_return, test_return_std, q_error, ... (docs/design.md section 4).
Directories moved aside by the sweep ({name}.stale-{time}) and hidden ones are ignored. One
column is derived: q_gap = q_s0a0 - mc_return (the critic's Q(s0, a0) of the test episodes minus
their discounted Monte-Carlo return; docs/design.md section 4 says how to read it).
"""
import csv
import fnmatch
import json
import os
import re
import sys
from dataclasses import dataclass

import numpy as np

RUN_DIR_RE = re.compile(r"^(?P<env>.+?)__(?P<exp>.+)__s(?P<seed>\d+)$")

# Task order of the paper's Table 1 then Appendix A; other tasks follow alphabetically.
TASK_ORDER = ["walker-stand", "walker-walk", "finger-spin", "cheetah-run", "reacher-easy", "reacher-hard",
              "AntBulletEnv-v0", "HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0", "ReacherBulletEnv-v0",
              "Walker2DBulletEnv-v0"]
# Algorithm families, matched on the exp name's prefix in this order (sac_delayed before sac),
# with their display names. Table columns follow the paper: TD3, DDPG, SAC, (delayed SAC), SARC.
FAMILIES = {"sarc": "SARC", "sac_delayed": "delayed SAC", "sac": "SAC", "td3": "TD3", "ddpg": "DDPG"}
COLUMN_ORDER = ["td3", "ddpg", "sac", "sac_delayed", "sarc"]


@dataclass
class Run:
    """One run directory and its progress.csv as float columns."""
    env: str
    exp: str
    seed: int
    path: str
    data: dict

    @property
    def steps(self):
        return self.data["step"]

    def column(self, metric):
        if metric not in self.data:
            raise KeyError(f"{self.path}/progress.csv has no column {metric!r} "
                           f"(it has: {', '.join(self.data)})")
        return self.data[metric]


def _num(text):
    """A cell as a float; an empty or non-numeric one is NaN."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def read_progress(path):
    """progress.csv as {column: float array}; empty or non-numeric cells are NaN. A last line
    without its newline (a run killed while writing it, a copy cut short) is left out, with a
    warning: its last number may be cut too."""
    with open(path, newline="") as f:
        text = f.read()
    if text and not text.endswith("\n"):
        cut = text.rsplit("\n", 1)
        print(f"warning: {path}: its last line is cut off ({cut[-1][:40]!r}...), left out", file=sys.stderr)
        text = cut[0] + "\n" if len(cut) > 1 else ""
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    rows = [r for r in reader if r]
    if not header:
        return {}
    data = {name: np.array([_num(r[i]) if i < len(r) else np.nan for r in rows], dtype=float)
            for i, name in enumerate(header)}
    if "q_s0a0" in data and "mc_return" in data:  # how far the critic's Q(s0, a0) sits above the episode's return
        data["q_gap"] = data["q_s0a0"] - data["mc_return"]
    return data


def read_config(run_path):
    """The run directory's config.json as a dict, or None with a one-line warning naming the file
    where it is missing, not JSON, or not a run's config (no "args")."""
    path = os.path.join(run_path, "config.json")
    try:
        with open(path) as f:
            config = json.load(f)
    except FileNotFoundError:
        print(f"warning: {path} is missing", file=sys.stderr)
        return None
    except (OSError, ValueError) as e:
        print(f"warning: {path} is not readable JSON ({e}), its settings are left out", file=sys.stderr)
        return None
    if not isinstance(config, dict) or not isinstance(config.get("args"), dict):
        print(f"warning: {path} holds no run's args, its settings are left out", file=sys.stderr)
        return None
    return config


def find_run_dirs(logdirs):
    """Run directories (matching {env}__{exp}__s{seed}, with a progress.csv) under logdirs."""
    found = []
    for logdir in logdirs:
        if not os.path.isdir(logdir):
            raise FileNotFoundError(f"no directory {logdir}")
        for root, dirs, files in os.walk(logdir):
            dirs[:] = sorted(d for d in dirs if not d.startswith(".") and ".stale-" not in d)
            if RUN_DIR_RE.match(os.path.basename(root)) and "progress.csv" in files:
                found.append(root)
                dirs[:] = []
    return found


def _matches(name, patterns):
    return patterns is None or any(fnmatch.fnmatchcase(name, p) for p in patterns)


def load_runs(logdirs, envs=None, exps=None):
    """Load every run under logdirs whose env and exp name match the given glob patterns (None:
    all). Runs without any epoch are skipped with a warning; of two runs with the same env, exp
    name and seed (e.g. in two logdirs) the first is kept."""
    runs, seen = [], {}
    for path in find_run_dirs(logdirs):
        m = RUN_DIR_RE.match(os.path.basename(path))
        env, exp, seed = m["env"], m["exp"], int(m["seed"])
        if not (_matches(env, envs) and _matches(exp, exps)):
            continue
        data = read_progress(os.path.join(path, "progress.csv"))
        if "step" not in data or len(data["step"]) == 0:
            print(f"warning: {path}: progress.csv has no epoch yet, skipped", file=sys.stderr)
            continue
        key = (env, exp, seed)
        if key in seen:
            print(f"warning: {path} duplicates {seen[key]}, skipped", file=sys.stderr)
            continue
        seen[key] = path
        runs.append(Run(env, exp, seed, path, data))
    return runs


# The authors' released curves (results/reference/authors_curves.csv): one row per (algo, task,
# seed, epoch); their column names mapped to ours. mean_q1 is their critic 1's mean Q over the
# epoch's gradient steps, our qf_values the mean over both critics; log_pi is the mean log pi(a|s)
# of the actor updates in both. ep_len, ep_return (the epoch's training episodes) and test_ep_len
# keep their names (our progress.csv has none of the three today).
REFERENCE_COLUMNS = {"test_return": "test_return", "test_return_std": "test_return_std", "mean_q1": "qf_values",
                     "loss_q": "qf_loss", "loss_retro": "retro_loss", "time_s": "time", "log_pi": "log_pi",
                     "ep_len": "ep_len", "test_ep_len": "test_ep_len", "ep_return": "ep_return"}


def load_reference(path, envs=None, exps=None):
    """The runs of a reference file (columns algo, task, seed, epoch, step and metrics, as the
    authors' curves in results/reference/) as Run objects named by algo and task, filtered by the
    same glob patterns as load_runs."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no reference file {path}")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = {"algo", "task", "seed", "step"} - set(reader.fieldnames or [])
        if missing:
            raise KeyError(f"{path} is not a reference file: it lacks the column(s) {', '.join(sorted(missing))}")
        rows = {}
        for r in reader:
            if _matches(r["task"], envs) and _matches(r["algo"], exps):
                rows.setdefault((r["task"], r["algo"], int(r["seed"])), []).append(r)
    runs = []
    for (env, exp, seed), rs in sorted(rows.items()):
        rs.sort(key=lambda r: float(r["step"]))
        data = {"step": np.array([_num(r["step"]) for r in rs])}
        for theirs, ours in REFERENCE_COLUMNS.items():
            if theirs in rs[0]:
                data[ours] = np.array([_num(r[theirs]) for r in rs])
        runs.append(Run(env, exp, seed, f"{path}#{exp}/{env}/s{seed}", data))
    return runs


def upto(runs, max_step):
    """The runs with only their epochs at steps <= max_step (a 200k-step run drawn to 100k)."""
    return [Run(r.env, r.exp, r.seed, r.path, {k: v[r.steps <= max_step] for k, v in r.data.items()}) for r in runs]


def values_at(runs, metric, step):
    """(values, runs that have step): each run's metric at exactly that step."""
    out, have = [], []
    for r in runs:
        hit = np.nonzero(r.steps == step)[0]
        if len(hit):
            out.append(r.column(metric)[hit[-1]])
            have.append(r)
    return np.array(out), have


def group_runs(runs):
    """{(env, exp): [runs sorted by seed]}, in task then column order."""
    groups = {}
    for r in sorted(runs, key=lambda r: (env_key(r.env), exp_key(r.exp), r.seed)):
        groups.setdefault((r.env, r.exp), []).append(r)
    return groups


def envs_of(groups):
    return sorted({env for env, _ in groups}, key=env_key)


def exps_of(groups):
    return sorted({exp for _, exp in groups}, key=exp_key)


def logged_steps(run, metric):
    """The steps at which run has a value of metric: a run with --eval-every leaves the test
    columns of its other epochs empty (NaN); a column with no value at all keeps every step."""
    col = run.column(metric)
    have = ~np.isnan(col)
    return run.steps[have] if have.any() else run.steps


def align(runs, metric):
    """(steps, values[seed, step]) over the steps every run has a value at: runs of unequal length
    are cut to their common steps, and epochs left unevaluated (--eval-every) are skipped."""
    common = logged_steps(runs[0], metric)
    for r in runs[1:]:
        common = np.intersect1d(common, logged_steps(r, metric))
    common = np.unique(common)
    values = np.empty((len(runs), len(common)))
    for i, r in enumerate(runs):
        col = r.column(metric)
        index = {s: j for j, s in enumerate(r.steps)}  # the last row wins if a step repeats
        values[i] = [col[index[s]] for s in common]
    return common, values


def final_values(runs, metric):
    """(values, steps): each run's last-epoch value of metric and the step it was logged at."""
    return (np.array([r.column(metric)[-1] for r in runs]),
            np.array([r.steps[-1] for r in runs]))


def mean_std(values, axis=0):
    """Mean and sample standard deviation (ddof=1; 0 for a single seed) over axis."""
    values = np.asarray(values, dtype=float)
    n = values.shape[axis]
    std = values.std(axis=axis, ddof=1) if n > 1 else np.zeros_like(values.mean(axis=axis))
    return values.mean(axis=axis), std


# ---- names and orders ------------------------------------------------------------------------
def family(exp):
    """The algorithm family of an exp name (sarc, sac_delayed, sac, td3, ddpg) or None."""
    for fam in FAMILIES:
        if exp == fam or exp.startswith(fam + "_") or exp.startswith(fam + "-"):
            return fam
    return None


def variant(exp):
    """The part of an exp name after its family ('' for the plain algorithm)."""
    fam = family(exp)
    return exp if fam is None else exp[len(fam):].lstrip("_-")


def exp_label(exp):
    """Display name: sarc -> SARC, sac_delayed -> delayed SAC, sarc_alpha0.1 -> SARC α = 0.1,
    sarc_kappa1 -> SARC κ = 1, sac_400x300 -> SAC 400×300, sarc_kink0, sac_push2 and _envseedN in
    words; unknown names stay as they are."""
    fam = family(exp)
    if fam is None:
        return exp
    var = variant(exp)
    # legends and tables in words: κ = 1, not kappa1
    for pattern, words in ((r"^alpha([0-9.]+)$", r"α = \1"), (r"^kappa([0-9.]+)$", r"κ = \1"), (r"^(\d+)x(\d+)$", r"\1×\2"),
                           (r"^kink0$", "kink derivative 0"), (r"^push(\d+)$", r"push C = \1"),
                           (r"^envseed(\d+)$", r"env seed \1")):
        var = re.sub(pattern, words, var)
    return f"{FAMILIES[fam]} {var}".strip()


LEGACY_SUFFIX = "-legacyinertia"  # envs.LEGACY_INERTIA, not imported: plotting needs no gymnasium


def is_dmc(env):
    """DeepMind Control Suite tasks are named domain-task (walker-walk, ball_in_cup-catch), and
    domain-task-legacyinertia for their MuJoCo < 2.1.2 inertia (envs.py)."""
    return re.fullmatch(rf"[a-z_]+-[a-z_]+({re.escape(LEGACY_SUFFIX)})?", env) is not None


def reference_task(env):
    """The reference file's task to compare one of our tasks with: a -legacyinertia variant is
    compared with the task itself (the authors' runs name no MuJoCo release, so which inertia they
    ran is what such a comparison asks)."""
    return env[:-len(LEGACY_SUFFIX)] if is_dmc(env) and env.endswith(LEGACY_SUFFIX) else env


def reference_tasks(runs):
    """The reference tasks that runs are compared with (reference_task of each run's task)."""
    return sorted({reference_task(r.env) for r in runs})


def env_label(env):
    """walker-stand -> Walker-Stand, finger-spin-legacyinertia -> Finger-Spin (legacy inertia);
    other ids stay as they are."""
    if not is_dmc(env):
        return env
    base = reference_task(env)
    label = "-".join(p.capitalize() for p in base.split("-"))
    return label + (" (legacy inertia)" if base != env else "")


def env_key(env):
    """Table 1's order; a -legacyinertia task right after the task itself."""
    base = reference_task(env)
    return (TASK_ORDER.index(base), env) if base in TASK_ORDER else (len(TASK_ORDER), env)


def exp_key(exp):
    fam = family(exp)
    return (COLUMN_ORDER.index(fam) if fam else len(COLUMN_ORDER), fam or exp, variant(exp))
