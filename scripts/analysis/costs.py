"""What runs cost: each script's measured speed per task family, from the kept runs themselves,
and the CPU-hours of the paper's presets at those speeds (the README's table).

    python scripts/analysis/costs.py results/table1_100k results/pybullet_100k --out docs/speed/costs.md

A run's speed is its last row's step over its `time` column (wall seconds of training, the
evaluation child running beside it; the last epoch's test episodes not counted): whole-run
environment steps per second, two runs at a time on a 2-core machine, one thread each, as the
studies ran. Per (script, family) the median over the plain runs (exp name sac, sarc, td3 or
ddpg) found. A preset's CPU-hours: the sum over its runs of total steps / speed / 3600 (one run
a core); delayed SAC at SAC's speed, the 400x300 networks at 256x256's (a lower bound).
"""
import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # scripts/analysis/ -> the repository
sys.path[:0] = [ROOT, os.path.join(ROOT, "scripts")]

import runs as rundirs  # noqa: E402
from table import Markdown, emit  # noqa: E402

SCRIPTS = ["sarc", "sac", "td3", "ddpg"]
PAPER_STEPS = 2_000_000
DMC, BULLET = 6, 5  # tasks of Table 1 and of Appendix A
SEEDS = 5
# preset: [(script, family, runs)] at PAPER_STEPS each
PRESETS = {
    "table1": [(a, "DMC", DMC * SEEDS) for a in SCRIPTS],
    "pybullet": [(a, "PyBullet", BULLET * SEEDS) for a in ("sarc", "sac")],
    "delayed": [("sac", "DMC", 3 * SEEDS)],  # the runs beyond table1's: delayed SAC on 3 tasks
    "alpha": [(a, "DMC", 3 * SEEDS * 2) for a in ("sarc", "sac")],  # alpha 0.1 and 0.4 on 3 tasks
    "qerror": [],  # all of its runs are table1's
    "net400300": [(a, f, n * SEEDS) for a in ("sarc", "sac") for f, n in (("DMC", DMC), ("PyBullet", BULLET))],
}


def family(env):
    return "DMC" if rundirs.is_dmc(env) else "PyBullet"


def speeds(logdirs):
    """{(script, family): (median steps/s, runs)} over the plain runs found."""
    found = {}
    for r in rundirs.load_runs(logdirs, None, SCRIPTS):
        t = r.column("time")[-1] if "time" in r.data else np.nan
        if np.isfinite(t) and t > 0:
            found.setdefault((r.exp, family(r.env)), []).append(r.steps[-1] / t)
    return {k: (float(np.median(v)), len(v)) for k, v in found.items()}


def preset_hours(sps):
    """{preset: CPU-hours}, None where a speed it needs was not measured."""
    out = {}
    for name, parts in PRESETS.items():
        need = [(a, f) for a, f, _ in parts]
        out[name] = (None if any(k not in sps for k in need) else
                     sum(n * PAPER_STEPS / sps[(a, f)][0] for a, f, n in parts) / 3600)
    return out


def eval_saving(every, less, start, end):
    """{family: (seconds per 10k steps evaluating every epoch, with --eval-every, runs each)}: the
    `time` column's rise from step start to step end, per run, the mean over the runs."""
    out = {}
    for mode, folder in (("every", every), ("less", less)):
        for r in rundirs.load_runs([folder]):
            t = dict(zip(r.steps, r.column("time")))
            if start in t and end in t:
                out.setdefault(family(r.env), {}).setdefault(mode, []).append((t[end] - t[start]) / (end - start) * 1e4)
    return {f: (float(np.mean(v["every"])), float(np.mean(v["less"])), len(v["every"]), len(v["less"]))
            for f, v in out.items() if "every" in v and "less" in v}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("logdirs", nargs="*", metavar="LOGDIR", help="kept runs, e.g. results/table1_100k results/pybullet_100k")
    p.add_argument("--eval-saving", nargs=2, metavar=("EVERY", "LESS"), help="instead: the training time per 10k "
                   "steps of the runs in EVERY (test episodes every epoch) against those in LESS (--eval-every), "
                   "between --from and --to")
    p.add_argument("--from", dest="start", type=int, default=4000)
    p.add_argument("--to", dest="end", type=int, default=24000)
    p.add_argument("--out")
    args = p.parse_args(argv)
    if args.eval_saving:
        saving = eval_saving(*args.eval_saving, args.start, args.end)
        rows = [[f, f"{a:.1f} ({na})", f"{b:.1f} ({nb})", f"{100 * (a - b) / a:.1f}%"] for f, (a, b, na, nb) in
                sorted(saving.items())]
        emit(Markdown().table(f"Wall seconds per 10,000 training steps between steps {args.start:,} and {args.end:,} "
                              f"(mean over runs (n)), test episodes every epoch against `--eval-every`; two runs at "
                              f"a time ({args.eval_saving[0]}, {args.eval_saving[1]})",
                              ["tasks", "every epoch", "--eval-every", "saved"], rows), args.out)
        return
    if not args.logdirs:
        p.error("give the kept runs' folders, or --eval-saving EVERY LESS")
    sps = speeds(args.logdirs)
    out = Markdown()
    rows = [[rundirs.exp_label(a), f, f"{sps[(a, f)][0]:.1f}", str(sps[(a, f)][1])]
            for f in ("DMC", "PyBullet") for a in SCRIPTS if (a, f) in sps]
    hours = preset_hours(sps)
    runs_of = {name: sum(n for _, _, n in parts) for name, parts in PRESETS.items()}
    prow = [[f"`{name}`", str(runs_of[name]), "–" if h is None else f"{h:,.0f}"] for name, h in hours.items()]
    total = sum(h for h in hours.values() if h is not None)
    prow.append(["all six", str(sum(runs_of.values())), f"{total:,.0f}"])
    emit("\n\n".join([
        out.table("Measured speed: whole-run steps/s, median over the kept runs (two at a time, one thread each, "
                  f"2-core machines; {', '.join(args.logdirs)})", ["script", "tasks", "steps/s", "runs"], rows),
        out.table("The paper's presets at those speeds (2M steps a run; one run a core)", ["preset", "runs", "CPU-hours"],
                  prow)]), args.out)


if __name__ == "__main__":
    main()
