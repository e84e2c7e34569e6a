"""The paper's reasons, tested (docs/claims.md): its Fig. 2 (delayed SAC), Fig. 3 (α 0.1 and 0.4)
and Fig. 4 (the critic's Q-error), on our runs and on the authors' released final agents.

    python scripts/analysis/claims.py qerror results/table1_100k results/fingerspin_legacy results/delayed_100k
    python scripts/analysis/claims.py qerror-authors --plot docs/claims/qerror_authors.png --per-agent docs/claims/qerror_each.md
    python scripts/analysis/claims.py delayed results/table1_100k results/fingerspin_legacy results/delayed_100k
    python scripts/analysis/claims.py alpha results/table1_100k results/fingerspin_legacy results/alpha_100k
    python scripts/analysis/claims.py page results/table1_100k results/fingerspin_legacy results/delayed_100k \
        results/alpha_100k --authors-csv docs/claims/qerror_authors.csv

Every subcommand writes markdown (--out FILE, default stdout). The statistics are those of the
boards (scripts/board.py): Welch's t-test per cell, its 95% interval, and Holm's adjustment over
every test of the table, said in the caption.

qerror: our runs' online Q-error (docs/design.md 4.1: (Q(s0, a0) − Monte-Carlo return)², the mean
over the 10 deterministic test episodes of an evaluation). A square spreads over orders of
magnitude between seeds, so one seed's large error would carry a mean and its std; the test is
Welch's on log10 Q-error, i.e. of the ratio of the geometric means, reported with its interval.

qerror-authors: each released agent (results/reference/authors_actors/ and authors_critics/,
2M steps) in our task on the authors' physics (-legacyinertia). Two measurements per agent:
- the paper's: --episodes deterministic episodes, (min(Q1, Q2)(s0, a0) − Σ γ^k r_k)², a0 the
  mean action, the mean over episodes;
- the soft one: --episodes episodes sampled from the stochastic policy, against the quantity a
  soft critic estimates, Q(s0, a0) = Σ_k γ^k r_k − α Σ_{k≥1} γ^k log π(a_k|s_k) (a0 sampled).
Their difference separates "converges faster" from "is biased differently": a soft critic that
is exact still has a paper's Q-error, the entropy bonus plus the return lost to sampling.

delayed: Fig. 2, test return: delayed SAC − SAC and SARC − delayed SAC per task and step (SARC − SAC
is the board's: docs/reproduction.md).

page: Holm over every test of those tables at once (the page as one family), beside each table's own.

alpha: Fig. 3, test return: SARC − SAC per (task, α); whether the gain changes with α (the one
test stated before the runs: the gain at α 0.4 minus the gain at α 0.1, a t statistic per task
(Welch-Satterthwaite degrees of freedom) turned into a z and combined over the tasks by Stouffer's
method, at --gain-step); the best SAC over the α values against the best SARC, per task.
"""
import argparse
import csv
import os
import sys

import numpy as np
from scipy import stats as sps

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # scripts/analysis/ -> the repository
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import runs as rundirs  # noqa: E402
import stats  # noqa: E402
from table import Markdown, emit, fmt_num, fmt_p, mean_sd  # noqa: E402

REFERENCE = os.path.join(ROOT, "results", "reference")
FIG4_TASKS = ["walker-stand", "finger-spin", "cheetah-run"]  # the paper's Fig. 2 and Fig. 4 tasks
FIG3_TASKS = ["walker-stand", "walker-walk", "finger-spin"]
LEGACY = "-legacyinertia"  # the authors' physics (envs.LEGACY_INERTIA)
ALPHAS = ("0.1", "0.2", "0.4")
GAMMA, ALPHA_AUTHORS = 0.99, 0.2  # the authors' discount and (fixed) entropy coefficient
LEVEL = 0.05  # a Holm-adjusted p below this is reported as a difference


# ---- contrasts between two exp names, per task and step ----------------------------------------
def contrasts(groups, pairs, metric, steps, log=False):
    """One dict per (task, step, (a, b)) our runs have both sides of: the two sides' values, the
    difference of means a − b (of log10 values with log), its 95% Welch interval, Welch's p; and
    'holm', Holm's adjustment over all of them."""
    out = []
    for env in rundirs.envs_of(groups):
        for step in steps:
            for a, b in pairs:
                if (env, a) not in groups or (env, b) not in groups:
                    continue
                va, _ = rundirs.values_at(groups[env, a], metric, step)
                vb, _ = rundirs.values_at(groups[env, b], metric, step)
                if len(va) == 0 or len(vb) == 0:
                    continue
                x, y = (np.log10(va), np.log10(vb)) if log else (va, vb)
                lo, hi = stats.welch_ci(x, y)
                out.append(dict(env=env, step=step, a=a, b=b, va=va, vb=vb, diff=float(x.mean() - y.mean()),
                                lo=lo, hi=hi, p=stats.welch(x, y)[1]))
    for c, h in zip(out, stats.holm([c["p"] for c in out])):
        c["holm"] = h
    return out


def holm_text(h):
    return f"**{fmt_p(h)}**" if np.isfinite(h) and h < LEVEL else fmt_p(h)


def interval(lo, hi, f=fmt_num):
    return f"[{f(lo)}, {f(hi)}]" if np.isfinite(lo) else "–"


def contrast_table(out, caption, cs, log=False, digits=1):
    """A markdown table of contrasts: a − b with its interval (with log: the ratio of geometric
    means a / b), p and Holm p."""
    rows = []
    for c in cs:
        if log:
            eff = f"{10 ** c['diff']:.2g}× {interval(10 ** c['lo'], 10 ** c['hi'], lambda x: f'{x:.2g}')}"
            sides = [f"{stats_geo(c['va'])} ({len(c['va'])})", f"{stats_geo(c['vb'])} ({len(c['vb'])})"]
        else:
            eff = f"{fmt_num(c['diff'], digits)} {interval(c['lo'], c['hi'], lambda x: fmt_num(x, digits))}"
            sides = [mean_sd(c["va"], digits), mean_sd(c["vb"], digits)]
        rows.append([rundirs.env_label(c["env"]), f"{c['step'] // 1000}k",
                     f"{rundirs.exp_label(c['a'])} vs {rundirs.exp_label(c['b'])}", *sides, eff,
                     fmt_p(c["p"]), holm_text(c["holm"])])
    header = ["Task", "step", "a vs b", "a", "b", "a / b (geometric means) [95%]" if log else "a − b [95%]",
              "p (Welch" + (", log10)" if log else ")"), "Holm p"]
    n = int(np.isfinite([c["holm"] for c in cs]).sum())
    return out.table(f"{caption}; Holm over the table's {n} tests, bold below {LEVEL}", header, rows)


def stats_geo(v):
    """The geometric mean, 2 significant digits (a Q-error is a square: its scale is its order)."""
    return f"{10 ** np.mean(np.log10(v)):.3g}"


def load_groups(logdirs, tasks, exps):
    runs = rundirs.load_runs(logdirs, envs=[t + LEGACY for t in tasks], exps=exps)
    if not runs:
        raise SystemExit(f"claims.py: no runs of {exps} on {tasks} (legacy inertia) under {' '.join(logdirs)}")
    return rundirs.group_runs(runs)


# ---- Fig. 4 on our runs -----------------------------------------------------------------------
def qerror_runs(args):
    groups = load_groups(args.logdirs, FIG4_TASKS, ["sac", "sarc", "sac_delayed"])
    cs = contrasts(groups, [("sarc", "sac"), ("sac_delayed", "sac")], "q_error", args.step, log=True)
    return contrast_table(Markdown(), "Fig. 4 on our runs: online Q-error, geometric mean over seeds (n) and the "
                          "ratio of geometric means with its 95% interval (Welch on log10 Q-error), authors' "
                          "physics (MuJoCo < 2.1.2's capsule inertia)", cs, log=True)


# ---- Fig. 2 and Fig. 3: test return ------------------------------------------------------------
def delayed(args):
    groups = load_groups(args.logdirs, FIG4_TASKS, ["sac", "sarc", "sac_delayed"])
    cs = contrasts(groups, [("sac_delayed", "sac"), ("sarc", "sac_delayed")], "test_return", args.step)
    return contrast_table(Markdown(), "Fig. 2 on our runs: test return, mean ± std over seeds (n), differences of "
                          "means with their 95% Welch intervals, authors' physics", cs)


def alpha_exp(algo, a):
    return algo if a == "0.2" else f"{algo}_alpha{a}"


def gain_change(groups, env, step, lo_a="0.1", hi_a="0.4"):
    """(gain at hi_a − gain at lo_a, its 95% interval lo and hi, t, df, p) for one task: the
    difference of two SARC − SAC differences of means (stats.diff_of_diffs: the four cells' sample
    variances, Welch-Satterthwaite's degrees of freedom); None when a cell is missing or has < 2 seeds."""
    cells = {}
    for algo in ("sarc", "sac"):
        for a in (lo_a, hi_a):
            key = (env, alpha_exp(algo, a))
            if key not in groups:
                return None
            v, _ = rundirs.values_at(groups[key], "test_return", step)
            if len(v) < 2:
                return None
            cells[algo, a] = v
    return stats.diff_of_diffs(cells["sarc", hi_a], cells["sac", hi_a], cells["sarc", lo_a], cells["sac", lo_a])


def stouffer(ts_dfs):
    """Each task's t (df) as the z of the same one-sided tail, summed over tasks / sqrt(k): (Z, two-sided p)."""
    zs = [sps.norm.ppf(sps.t.cdf(t, df)) for t, df in ts_dfs]
    z = float(np.sum(zs) / np.sqrt(len(zs)))
    return z, float(2 * sps.norm.sf(abs(z)))


def best_alpha(groups, steps):
    """Per task and step: (env, step, (α, values) of the best SAC, of the best SARC, Welch's p):
    best = the highest mean over the α values run with at least 2 seeds there (a cell of one seed
    has no test, and its one value would win or lose by its luck alone)."""
    out = []
    for env in rundirs.envs_of(groups):
        for step in steps:
            best = {}
            for algo in ("sac", "sarc"):
                cands = {}
                for a in ALPHAS:
                    if (env, alpha_exp(algo, a)) in groups:
                        v, _ = rundirs.values_at(groups[env, alpha_exp(algo, a)], "test_return", step)
                        if len(v) >= 2:
                            cands[a] = v
                if cands:
                    best[algo] = max(cands.items(), key=lambda kv: kv[1].mean())
            if len(best) == 2:
                out.append((env, step, best["sac"], best["sarc"], stats.welch(best["sarc"][1], best["sac"][1])[1]))
    return out


def alpha(args):
    exps = [alpha_exp(algo, a) for algo in ("sac", "sarc") for a in ALPHAS]
    groups = load_groups(args.logdirs, FIG3_TASKS, exps)
    out = Markdown()
    pairs = [(alpha_exp("sarc", a), alpha_exp("sac", a)) for a in ALPHAS]
    parts = [contrast_table(out, "Fig. 3 on our runs: SARC − SAC per α (0.2: the default), test return, mean ± std "
                            "over seeds (n), authors' physics", contrasts(groups, pairs, "test_return", args.step))]
    rows, tds = [], []
    for env in rundirs.envs_of(groups):
        g = gain_change(groups, env, args.gain_step)
        if g is None:
            rows.append([rundirs.env_label(env), "–", "–", "–", "–"])
            continue
        d, lo, hi, t, df, p = g
        rows.append([rundirs.env_label(env), f"{fmt_num(d)} {interval(lo, hi)}", f"{t:.2f}", f"{df:.1f}", fmt_p(p)])
        tds.append((t, df))
    z_text = "no task has all four cells"
    if tds:
        z, p = stouffer(tds)
        z_text = f"Stouffer's Z over the {len(tds)} task(s) with all four cells: {z:.2f}, two-sided p {fmt_p(p)}"
    parts.append(out.table(f"Does SARC's gain change with α? The gain at α 0.4 minus the gain at α 0.1 "
                           f"(SARC − SAC at each), at {args.gain_step // 1000}k steps, with its 95% interval "
                           f"(Welch-Satterthwaite df); {z_text} (the one test stated before the runs)",
                           ["Task", "gain(0.4) − gain(0.1) [95%]", "t", "df", "p"], rows))
    rows, ps = [], []
    for env, step, (a_sac, v_sac), (a_sarc, v_sarc), p in best_alpha(groups, args.step):
        lo, hi = stats.welch_ci(v_sarc, v_sac)
        ps.append(p)
        rows.append([rundirs.env_label(env), f"{step // 1000}k", f"{a_sac}: {mean_sd(v_sac)}",
                     f"{a_sarc}: {mean_sd(v_sarc)}", f"{fmt_num(v_sarc.mean() - v_sac.mean())} {interval(lo, hi)}",
                     fmt_p(p)])
    for r, h in zip(rows, stats.holm(ps)):
        r.append(holm_text(h))
    parts.append(out.table(f"α tuned by hand: the best SAC over the α values run against the best SARC, per task "
                           f"(best: the highest mean at that step among the α cells with 2 or more seeds, chosen on "
                           f"the same runs, so both sides are optimistic); Holm over the table's {int(np.isfinite(ps).sum())} tests",
                           ["Task", "step", "best SAC (α: mean ± std (n))", "best SARC", "SARC − SAC [95%]", "p",
                            "Holm p"], rows))
    return "\n\n".join(parts)


# ---- Holm over the whole page ----------------------------------------------------------------------------
def read_agents(path):
    """The per-agent rows qerror-authors --csv wrote (numbers as float)."""
    with open(path, newline="") as f:
        return [{k: v if k in ("task", "algo") else float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def page(args):
    """Every test of docs/claims.md's tables, each with its table's Holm p and Holm's p over all of
    them: which verdicts hold when the page is one family."""
    flat = page_tests(args)
    n = int(np.isfinite([t[4] for t in flat]).sum())
    rows, changed = [], []
    for name, test, p, h, ph in flat:
        if np.isfinite(h) and (h < LEVEL) != (ph < LEVEL):
            changed.append(f"{name}, {test}")
        rows.append([name, test, fmt_p(p), holm_text(h), holm_text(ph)])
    below = int(sum(np.isfinite(t[4]) and t[4] < LEVEL for t in flat))
    per_table = int(sum(np.isfinite(t[3]) and t[3] < LEVEL for t in flat))
    return Markdown().table(
        f"Holm over the page: every test of the tables above ({n}), with its table's Holm p and Holm's p over all "
        f"{n} at once; {below} below {LEVEL} over the page, {per_table} per table; verdicts that change: "
        f"{'; '.join(changed) if changed else 'none'}",
        ["Figure", "test", "p", "Holm p (its table)", "Holm p (the page)"], rows)


def page_tests(args):
    """[(figure, test, p, Holm p within its table, Holm p over the page)] for page()."""
    logdirs = [d for d in args.logdirs if os.path.isdir(d)]
    for d in sorted(set(args.logdirs) - set(logdirs)):
        print(f"claims.py page: no {d} (its study is not run yet): its tests are not on the page", file=sys.stderr)
    families = []  # (name, [(test, p)])
    agents = read_agents(args.authors_csv)
    families.append(("Fig. 4, their agents", [(f"{rundirs.env_label(t)}: {lab}", p)
                                              for t, lab, _, _, _, p in authors_tests(agents)]))

    def named(cs):
        return [(f"{rundirs.env_label(c['env'])} {c['step'] // 1000}k: {rundirs.exp_label(c['a'])} vs "
                 f"{rundirs.exp_label(c['b'])}", c["p"]) for c in cs]
    g4 = load_groups(logdirs, FIG4_TASKS, ["sac", "sarc", "sac_delayed"])
    families.append(("Fig. 4, our runs", named(contrasts(g4, [("sarc", "sac"), ("sac_delayed", "sac")], "q_error",
                                                         args.qerror_step, log=True))))
    families.append(("Fig. 2", named(contrasts(g4, [("sac_delayed", "sac"), ("sarc", "sac_delayed")], "test_return",
                                               args.step))))
    g3 = load_groups(logdirs, FIG3_TASKS, [alpha_exp(algo, a) for algo in ("sac", "sarc") for a in ALPHAS])
    families.append(("Fig. 3, SARC − SAC", named(contrasts(g3, [(alpha_exp("sarc", a), alpha_exp("sac", a))
                                                                for a in ALPHAS], "test_return", args.step))))
    tds = [g[3:5] for env in rundirs.envs_of(g3) if (g := gain_change(g3, env, args.gain_step)) is not None]
    families.append(("Fig. 3, gain change", [("Stouffer over the tasks", stouffer(tds)[1])] if tds else []))
    families.append(("Fig. 3, best α", [(f"{rundirs.env_label(env)} {step // 1000}k: SARC α {bs[0]} vs SAC α {ba[0]}", p)
                                       for env, step, ba, bs, p in best_alpha(g3, args.step)]))
    flat = [(name, test, p, h) for name, tests in families
            for (test, p), h in zip(tests, stats.holm([p for _, p in tests]))]
    return [(*t, ph) for t, ph in zip(flat, stats.holm([t[2] for t in flat]))]


# ---- Fig. 4 on the authors' final agents -----------------------------------------------------------
def load_agent(actor_path, critic_path):
    """(actor arrays, [critic 1, critic 2] as torch modules) of a released agent, float32."""
    import torch
    from authors_actors import load_actor
    actor = load_actor(actor_path)
    with np.load(critic_path, allow_pickle=False) as z:
        w = {k: torch.as_tensor(z[k]) for k in z.files}
    critics = []
    for q in ("q1", "q2"):
        d_in = w[f"{q}.q.0.weight"].shape[1]
        net = torch.nn.Sequential(torch.nn.Linear(d_in, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                                  torch.nn.ReLU(), torch.nn.Linear(256, 1))
        net.load_state_dict({k[len(q) + 3:]: v for k, v in w.items() if k.startswith(q + ".")})
        critics.append(net.eval())
    return actor, critics


def q_min(critics, obs, act):
    """min(Q1, Q2)(obs, act), as our online Q-error and the soft target take it."""
    import torch
    x = torch.as_tensor(np.concatenate([obs, act]), dtype=torch.float32)
    with torch.no_grad():
        return float(min(c(x).item() for c in critics))


def sample(w, obs, rng):
    """SpinningUp's squashed Gaussian sample: (action, log pi(action | obs))."""
    h = np.maximum(w["net.0.weight"] @ obs + w["net.0.bias"], 0)
    h = np.maximum(w["net.2.weight"] @ h + w["net.2.bias"], 0)
    mu = w["mu_layer.weight"] @ h + w["mu_layer.bias"]
    std = np.exp(np.clip(w["log_std_layer.weight"] @ h + w["log_std_layer.bias"], -20, 2))
    u = mu + std * rng.standard_normal(mu.shape)
    logp = np.sum(-0.5 * ((u - mu) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi))
    logp -= np.sum(2 * (np.log(2) - u - np.logaddexp(0, -2 * u)))  # the tanh's change of volume
    return np.tanh(u), float(logp)


def episode(env, perm, actor, critics, rng=None, gamma=GAMMA, alpha=ALPHA_AUTHORS, max_steps=None):
    """One episode of the agent in env (observations reordered by perm, as the authors' actor
    reads them): deterministic (the mean action) without rng, sampled with it. Returns (Q(s0, a0),
    Σ γ^k r_k, Σ γ^k r_k − α Σ_{k≥1} γ^k log π(a_k|s_k))."""
    from authors_actors import act
    obs, _ = env.reset()
    q0, mc, soft, discount, k, done = None, 0.0, 0.0, 1.0, 0, False
    while not done:
        o = obs[perm]
        if rng is None:
            a, logp = act(actor, o), 0.0
        else:
            a, logp = sample(actor, o, rng)
        a = a.astype(np.float32)
        if k == 0:
            q0 = q_min(critics, o, a)
        elif rng is not None:
            soft -= discount * alpha * logp
        obs, r, term, trunc, _ = env.step(a)
        mc += discount * float(r)
        discount *= gamma
        k += 1
        done = term or trunc or (max_steps is not None and k >= max_steps)
    return q0, mc, mc + soft


def agent_qerror(task, file, layout, episodes, env_seed, folder=REFERENCE, max_steps=None):
    """The paper's and the soft Q-error of one released agent in task (legacy inertia): a dict of
    q_error, q_det, mc_det (deterministic episodes), soft_q_error, q_sto, soft_mc, mc_sto (sampled)."""
    import envs
    from authors_actors import their_order
    env = envs.make_env(task + LEGACY, seed=env_seed)
    perm, theirs = their_order(env)
    if theirs != layout:
        raise ValueError(f"{task}: the task's observation order is {theirs}, the agent's index says {layout}")
    actor, critics = load_agent(os.path.join(folder, "authors_actors", file), os.path.join(folder, "authors_critics", file))
    det = np.array([episode(env, perm, actor, critics, max_steps=max_steps) for _ in range(episodes)])
    rng = np.random.default_rng(env_seed)
    sto = np.array([episode(env, perm, actor, critics, rng, max_steps=max_steps) for _ in range(episodes)])
    env.close()
    return dict(q_error=float(np.mean((det[:, 0] - det[:, 1]) ** 2)), q_det=float(det[:, 0].mean()),
                mc_det=float(det[:, 1].mean()), soft_q_error=float(np.mean((sto[:, 0] - sto[:, 2]) ** 2)),
                q_sto=float(sto[:, 0].mean()), soft_mc=float(sto[:, 2].mean()), mc_sto=float(sto[:, 1].mean()))


def _agent_job(job):
    return agent_qerror(*job)


def authors_rows(folder, tasks, episodes, env_seed, jobs):
    from authors_actors import read_index
    rows = [r for r in read_index(os.path.join(folder, "authors_actors")) if r["task"] in tasks
            and os.path.isfile(os.path.join(folder, "authors_critics", r["file"]))]
    if not rows:
        raise SystemExit(f"claims.py: no released critic of {tasks} in {folder}/authors_critics/")
    todo = [(r["task"], r["file"], r["obs_layout"], episodes, env_seed, folder) for r in rows]
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(jobs) as pool:
            res = list(pool.map(_agent_job, todo))
    else:
        res = [_agent_job(j) for j in todo]
    return [dict(r, **m) for r, m in zip(rows, res)]


def authors_tests(rows):
    """SARC against SAC per task and measure on the agents' rows: (task, label, log, SARC's values,
    SAC's, Welch's p (of log10 values where log))."""
    by, out = {}, []
    for r in rows:
        by.setdefault(r["task"], {}).setdefault(r["algo"], []).append(r)
    measures = [("q_error", "paper's Q-error", True), ("soft_q_error", "soft Q-error", True),
                ("gap_soft", "Q − soft MC", False)]
    for task in [t for t in FIG4_TASKS if t in by and {"sac", "sarc"} <= set(by[t])]:
        for key, label, log in measures:
            a, b = (np.array([r["q_sto"] - r["soft_mc"] if key == "gap_soft" else r[key] for r in by[task][algo]])
                    for algo in ("sarc", "sac"))
            out.append((task, label, log, a, b, stats.welch(*((np.log10(a), np.log10(b)) if log else (a, b)))[1]))
    return out


def qerror_authors(args):
    rows = authors_rows(args.reference, args.tasks, args.episodes, args.env_seed, args.jobs)
    out, tests = Markdown(), []
    table_rows = []
    for task, label, log, a, b, p in authors_tests(rows):
        x, y = (np.log10(a), np.log10(b)) if log else (a, b)
        lo, hi = stats.welch_ci(x, y)
        d = x.mean() - y.mean()
        tests.append(p)
        if log:
            sides, eff = [stats_geo(a), stats_geo(b)], f"{10 ** d:.2g}× [{10 ** lo:.2g}, {10 ** hi:.2g}]"
        else:
            sides, eff = [mean_sd(a), mean_sd(b)], f"{fmt_num(d)} {interval(lo, hi)}"
        table_rows.append([rundirs.env_label(task), label, *sides, eff, fmt_p(tests[-1])])
    for row, h in zip(table_rows, stats.holm(tests)):
        row.append(holm_text(h))
    how = (f"{args.episodes} episodes per agent and measure, env seed {args.env_seed}, authors' physics (MuJoCo < "
           f"2.1.2's capsule inertia), γ {GAMMA}, α {ALPHA_AUTHORS}, Q = min(Q1, Q2)")
    head = out.table(f"Fig. 4's end point on the authors' final agents (2M steps, 5 seeds a side): SARC against SAC. "
                     f"Q-errors as geometric means over seeds and the ratio SARC / SAC [95%] (Welch on log10); "
                     f"Q − soft MC (the soft critic's bias) as mean ± std (n) and SARC − SAC [95%] ({how}); Holm "
                     f"over the table's {int(np.isfinite(tests).sum())} tests, bold below {LEVEL}",
                     ["Task", "measure", "SARC", "SAC", "SARC vs SAC [95%]", "p (Welch)", "Holm p"], table_rows)
    per = [[rundirs.env_label(r["task"]), rundirs.exp_label(r["algo"]), str(r["seed"]), fmt_num(r["q_det"]),
            fmt_num(r["mc_det"]), f"{r['q_error']:.3g}", fmt_num(r["q_sto"]), fmt_num(r["soft_mc"]),
            fmt_num(r["mc_sto"]), f"{r['soft_q_error']:.3g}"]
           for r in sorted(rows, key=lambda r: (FIG4_TASKS.index(r["task"]), rundirs.exp_key(r["algo"]), r["seed"]))]
    each = out.table(f"Each agent ({how}): deterministic episodes: Q(s0, a0), their discounted return MC, the "
                     "paper's Q-error; sampled episodes: Q(s0, a0), the soft Monte-Carlo return (the target of a soft "
                     "critic), the plain discounted return, the soft Q-error",
                     ["Task", "Algorithm", "seed", "Q det", "MC det", "Q-error", "Q sampled", "soft MC", "MC sampled",
                      "soft Q-error"], per)
    if args.plot:
        draw_authors(rows, args.plot)
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            keys = ["task", "algo", "seed", "q_det", "mc_det", "q_error", "q_sto", "soft_mc", "mc_sto", "soft_q_error"]
            wr = csv.DictWriter(f, keys, extrasaction="ignore")
            wr.writeheader()
            wr.writerows(rows)
    if args.per_agent:
        emit(each, args.per_agent)
        return head
    return head + "\n\n" + each


def draw_authors(rows, path):
    """Per task, each agent's paper's and soft Q-error (log axis), SAC and SARC side by side."""
    from plot import COLORS as colours, plt
    tasks = [t for t in FIG4_TASKS if any(r["task"] == t for r in rows)]
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.6 * len(tasks), 3.4), squeeze=False, sharey=True)
    for ax, task in zip(axes[0], tasks):
        for i, (key, label) in enumerate((("q_error", "paper's"), ("soft_q_error", "soft"))):
            for j, algo in enumerate(("sac", "sarc")):
                v = [r[key] for r in rows if r["task"] == task and r["algo"] == algo]
                x = i * 3 + j
                ax.scatter(np.full(len(v), x), v, color=colours[algo], s=18, zorder=3,
                           label=rundirs.exp_label(algo) if i == 0 else None)
                ax.hlines(10 ** np.mean(np.log10(v)), x - 0.3, x + 0.3, color=colours[algo], lw=2)
        ax.set_yscale("log")
        ax.set_xticks([0.5, 3.5], ["paper's Q-error", "soft Q-error"])
        ax.set_title(rundirs.env_label(task))
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("Q-error (log scale)")
    axes[0][0].legend(fontsize=8)
    finish(fig, "The authors' final agents (2M steps), legacy inertia: dots = agents, bar = geometric mean", path, 120)


def finish(fig, title, path, dpi):
    """Title, layout, then path (.png) and its .pdf twin through plot.py's writer."""
    from plot import save
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    print("\n".join(save(fig, os.path.splitext(path)[0], dpi)))


# ---- Fig. 3's figure: one panel per (task, α), SAC and SARC ------------------------------------------
def draw_alpha(groups, path, max_step=None):
    from plot import COLORS as colours, plt, steps_formatter
    envs_ = rundirs.envs_of(groups)
    fig, axes = plt.subplots(len(envs_), len(ALPHAS), figsize=(3.4 * len(ALPHAS), 2.6 * len(envs_)), squeeze=False)
    for i, env in enumerate(envs_):
        lim = [np.inf, -np.inf]
        for j, a in enumerate(ALPHAS):
            ax = axes[i][j]
            for algo in ("sac", "sarc"):
                key = (env, alpha_exp(algo, a))
                if key not in groups:
                    continue
                runs = rundirs.upto(groups[key], max_step) if max_step else groups[key]
                steps, v = rundirs.align(runs, "test_return")
                # Each seed as a thin line, not a ± 1 std band: with 4 or 5 seeds and one learning seed
                # of four, a band runs below 0, where no run is.
                for seed_curve in v:
                    ax.plot(steps, seed_curve, color=colours[algo], lw=0.6, alpha=0.35)
                ax.plot(steps, np.mean(v, axis=0), color=colours[algo], lw=1.8,
                        label=f"{rundirs.exp_label(algo)} (n={len(runs)})")
                lim = [min(lim[0], np.min(v)), max(lim[1], np.max(v))]
            ax.set_title(f"{rundirs.env_label(env)}, α = {a}", fontsize=9)
            if ax.lines:
                ax.legend(fontsize=7, loc="upper left")
                ax.xaxis.set_major_formatter(steps_formatter(max_step or 100000))
            else:  # a cell the sweep has not reached: said, not drawn as an empty axis
                ax.text(0.5, 0.5, "not run yet", ha="center", va="center", transform=ax.transAxes, color="0.4")
                ax.set_xticks([])
                ax.set_yticks([])
        for ax in axes[i]:
            if np.isfinite(lim[0]) and ax.lines:
                ax.set_ylim(lim[0], lim[1])  # one y range per task: the α panels read side by side
    for ax in axes[-1]:
        ax.set_xlabel("environment steps")
    for row in axes:
        row[0].set_ylabel("test return")
    finish(fig, "Fig. 3 at 100k, authors' physics: thick line = mean over seeds, thin lines = each seed", path, 110)
    return fig


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    for name, help_ in (("qerror", "Fig. 4 on our runs"), ("delayed", "Fig. 2 on our runs"),
                        ("alpha", "Fig. 3 on our runs")):
        s = sub.add_parser(name, help=help_)
        s.add_argument("logdirs", nargs="+", help="folders holding run directories (searched recursively)")
        s.add_argument("--step", type=int, nargs="+", default=[40000, 100000], help="steps to test at")
        s.add_argument("--out", help="write the tables here (default: stdout)")
        if name == "alpha":
            s.add_argument("--gain-step", type=int, default=100000, help="step of the gain-change test (stated: 100k)")
            s.add_argument("--plot", help="draw the per-(task, α) curves here (.png)")
    s = sub.add_parser("page", help="Holm over every test of the page at once")
    s.add_argument("logdirs", nargs="+", help="the folders of every study on the page (missing ones: not run yet)")
    s.add_argument("--authors-csv", required=True, help="the per-agent numbers qerror-authors --csv wrote")
    s.add_argument("--step", type=int, nargs="+", default=[40000, 100000], help="Figs. 2 and 3's steps")
    s.add_argument("--qerror-step", type=int, nargs="+", default=[40000, 100000, 200000], help="Fig. 4's steps")
    s.add_argument("--gain-step", type=int, default=100000, help="step of the gain-change test")
    s.add_argument("--out", help="write the table here (default: stdout)")
    s = sub.add_parser("qerror-authors", help="Fig. 4's end point on the authors' released agents")
    s.add_argument("--reference", default=REFERENCE, help="folder with authors_actors/ and authors_critics/")
    s.add_argument("--tasks", nargs="+", default=FIG4_TASKS, choices=FIG4_TASKS)
    s.add_argument("--episodes", type=int, default=10, help="episodes per agent and measure (the paper's test: 10)")
    s.add_argument("--env-seed", type=int, default=0, help="seed of every agent's env (and of the sampled actions)")
    s.add_argument("--jobs", type=int, default=1, help="agents at once (processes)")
    s.add_argument("--plot", help="draw each agent's two Q-errors here (.png)")
    s.add_argument("--csv", help="write each agent's numbers here")
    s.add_argument("--per-agent", help="write the one-row-per-agent table here (default: after the summary)")
    s.add_argument("--out", help="write the tables here (default: stdout)")
    args = p.parse_args(argv)
    if getattr(args, "episodes", 1) < 1 or getattr(args, "jobs", 1) < 1:
        p.error("--episodes and --jobs must be at least 1")
    text = {"qerror": qerror_runs, "delayed": delayed, "alpha": alpha, "qerror-authors": qerror_authors,
            "page": page}[args.cmd](args)
    if args.cmd == "alpha" and args.plot:
        exps = [alpha_exp(algo, a) for algo in ("sac", "sarc") for a in ALPHAS]
        draw_alpha(load_groups(args.logdirs, FIG3_TASKS, exps), args.plot, max(args.step))
    emit(text, args.out)


if __name__ == "__main__":
    main()
