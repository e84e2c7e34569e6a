"""Tests of the experiment tooling (issue 6): scripts/sweep.sh and slurm_sweep.sh (with the
stand-in algorithm tests/fake_algo.py, and once with the real sac.py/sarc.py), the presets'
expansion, and plot.py / table.py on synthetic run directories with known values. The test of a
real Slurm is scripts/slurm_test.sh (it starts daemons; .ci/run calls it)."""
import contextlib
import io
import itertools
import json
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import matplotlib.axes
import numpy as np
import pytest
from scipy import stats as scipy_stats

from helpers import write_run

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"
sys.path.insert(0, str(SCRIPTS))

import board  # noqa: E402
import plot  # noqa: E402
import runs as rundirs  # noqa: E402
import stats  # noqa: E402
import table  # noqa: E402

DMC6 = ["walker-stand", "walker-walk", "finger-spin", "cheetah-run", "reacher-easy", "reacher-hard"]
# The paper's experiments run on the authors' physics, MuJoCo < 2.1.2's capsule inertia (issue 21).
OLD = [f"{t}-legacyinertia" for t in DMC6]
BULLET5 = ["AntBulletEnv-v0", "HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0", "ReacherBulletEnv-v0",
           "Walker2DBulletEnv-v0"]
SEEDS = range(5)
# The paper's experiments (docs/design.md section 6), written out independently of presets.sh:
# preset: (tasks, {exp name: (script, flags)}).
PAPER_EXPERIMENTS = {
    "table1": (OLD, {"sarc": ("sarc", []), "sac": ("sac", []), "td3": ("td3", []), "ddpg": ("ddpg", [])}),
    "pybullet": (BULLET5, {"sarc": ("sarc", []), "sac": ("sac", [])}),
    "delayed": ([OLD[2], OLD[3], OLD[0]],
                {"sarc": ("sarc", []), "sac": ("sac", []), "sac_delayed": ("sac", ["--policy-delay", "2"])}),
    "alpha": ([OLD[2], OLD[0], OLD[1]],
              {f"{a}_alpha{v}": (a, ["--alpha", v]) for a in ("sarc", "sac") for v in ("0.1", "0.4")}),
    "qerror": ([OLD[2], OLD[3], OLD[0]], {"sarc": ("sarc", []), "sac": ("sac", [])}),
    "net400300": (OLD + BULLET5, {f"{a}_400x300": (a, ["--hidden-sizes", "400", "300"]) for a in ("sarc", "sac")}),
}
PAPER_COUNTS = {"table1": 120, "pybullet": 50, "delayed": 45, "alpha": 60, "qerror": 30, "net400300": 110}


# ---- helpers ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fake_dir(tmp_path_factory):
    """A folder with sarc.py, sac.py, td3.py, ddpg.py linked to the stand-in algorithm."""
    d = tmp_path_factory.mktemp("fake_algos")
    for algo in ("sarc", "sac", "td3", "ddpg"):
        (d / f"{algo}.py").symlink_to(ROOT / "tests" / "fake_algo.py")
    return d


def sh(script, *args, cwd, scripts_dir=None, timeout=120, **popen):
    """Run scripts/SCRIPT with bash; SARC_SCRIPTS_DIR=scripts_dir when given."""
    env = dict(os.environ, PYTHON=sys.executable)
    env.pop("OMP_NUM_THREADS", None)
    if scripts_dir is not None:
        env["SARC_SCRIPTS_DIR"] = str(scripts_dir)
    cmd = ["bash", str(SCRIPTS / script), *map(str, args)]
    if popen:
        return subprocess.Popen(cmd, cwd=cwd, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    return subprocess.run(cmd, cwd=cwd, env=env, text=True, capture_output=True, timeout=timeout)


def commands(stdout):
    """The run commands a --dry-run printed (comment lines left out), split into words."""
    return [shlex.split(line) for line in stdout.splitlines() if line.strip() and not line.startswith("#")]


def flag(words, name):
    return words[words.index(name) + 1]


def has_flags(words, flags):
    """Each --flag of flags is in words followed by the value(s) it has in flags, at its last
    occurrence (argparse's last one wins): a value cannot be matched by another flag's."""
    for i, name in enumerate(flags):
        if name.startswith("--"):
            values = list(itertools.takewhile(lambda v: not v.startswith("--"), flags[i + 1:]))
            if name not in words:
                return False
            j = len(words) - 1 - words[::-1].index(name)
            if words[j + 1:j + 1 + len(values)] != values:
                return False
    return True


def invocations(run_dir):
    return (Path(run_dir) / "invocations.txt").read_text().split("\n")[:-1]


def md_row(text, first_cell):
    return next(line for line in text.splitlines() if line.startswith(f"| {first_cell} |"))


def md_cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


# ---- presets and the run list -----------------------------------------------------------------
@pytest.mark.parametrize("preset", list(PAPER_EXPERIMENTS))
def test_preset_dry_run_expands_to_the_papers_runs(preset, fake_dir, tmp_path):
    r = sh("sweep.sh", "--preset", preset, "--dry-run", "--logdir", "runs", cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0, r.stderr
    cmds = commands(r.stdout)
    assert len(cmds) == PAPER_COUNTS[preset]
    tasks, variants = PAPER_EXPERIMENTS[preset]
    got = {}
    for w in cmds:
        assert w[0] == sys.executable
        key = (flag(w, "--env"), flag(w, "--exp-name"), int(flag(w, "--seed")))
        got[key] = w
        assert flag(w, "--total-steps") == "2000000" and flag(w, "--logdir") == "runs"
    assert set(got) == {(t, e, s) for t in tasks for e in variants for s in SEEDS}
    for (task, exp, seed), w in got.items():
        script, flags = variants[exp]
        assert Path(w[1]) == fake_dir / f"{script}.py"
        if flags:
            i = w.index(flags[0])
            assert w[i:i + len(flags)] == flags
        if "--policy-delay" not in flags:
            assert "--policy-delay" not in w
    assert not (tmp_path / "runs").exists(), "a dry run must not create anything"


# Our studies (issue 15, docs/design.md section 6), written out independently of presets.sh:
# preset: (tasks, total steps, {exp name: (script, flags)}).
STUDIES = {
    "table1_100k": (OLD, "100000", {a: (a, ["--checkpoint-every", "20000"]) for a in ("sarc", "sac", "td3", "ddpg")}),
    "pybullet_100k": (BULLET5, "100000", {a: (a, ["--checkpoint-every", "20000"]) for a in ("sarc", "sac")}),
    "envseed1": ([OLD[1], OLD[4]], "100000", {f"{a}_envseed1": (a, ["--env-seed", "1", "--checkpoint-every", "20000"])
                                               for a in ("td3", "ddpg")}),
    "envseed1_reacherhard": ([OLD[5]], "100000", {f"{a}_envseed1": (a, ["--env-seed", "1", "--checkpoint-every", "20000"])
                                                   for a in ("sac", "sarc")}),
    "envseed23_reacherhard": ([OLD[5]], "100000", {f"sarc_envseed{e}": ("sarc", ["--env-seed", e, "--checkpoint-every", "20000"])
                                                    for e in ("2", "3")}),
    "delayed_100k": ([OLD[2], OLD[3], OLD[0]], "100000",
                     {"sac_delayed": ("sac", ["--policy-delay", "2", "--checkpoint-every", "20000"])}),
    "alpha_100k": ([OLD[2], OLD[0], OLD[1]], "100000",
                   {f"{a}_alpha{v}": (a, ["--alpha", v, "--checkpoint-every", "20000"])
                    for a in ("sarc", "sac") for v in ("0.1", "0.4")}),
    "reacher_tld": (["ReacherBulletEnv-v0"], "100000", {f"{a}_tld": (a, ["--time-limit-done", "--checkpoint-every", "20000"])
                                                        for a in ("sac", "sarc")}),
    "autotune6": (OLD, "100000", {f"{a}_autotune": (a, ["--autotune", "--checkpoint-every", "20000"]) for a in ("sac", "sarc")}),
    "mechanism": (["walker-stand", "cheetah-run"], "100000",
                  {"sac": ("sac", []), "sarc": ("sarc", []), "sarc_kink0": ("sarc", ["--kink-grad", "0"]),
                   "sac_push2": ("sac", ["--q-push", "2"])}),
    "autotune": (["walker-stand", "cheetah-run"], "100000",
                 {"sac_autotune": ("sac", ["--autotune"]), "sarc_autotune": ("sarc", ["--autotune"])}),
    "fingerspin": (["finger-spin"], "200000", {"sac": ("sac", []), "sarc": ("sarc", [])}),
    "fingerspin_legacy": (["finger-spin-legacyinertia"], "200000", {"sac": ("sac", []), "sarc": ("sarc", [])}),
    "kappa": (["cheetah-run"], "100000", {"sarc_kappa1": ("sarc", ["--kappa", "1", "--checkpoint-every", "20000"]),
                                          "sarc_kappa2": ("sarc", ["--kappa", "2", "--checkpoint-every", "20000"]),
                                          "sarc_kappa4": ("sarc", ["--kappa", "4", "--checkpoint-every", "20000"])}),
    "long_500k": ([OLD[3], OLD[1]], "500000",
                  {e: (e.split("_")[0], [*(["--autotune"] if "autotune" in e else []), "--checkpoint-every", "50000",
                                         "--eval-every", "20000"])
                   for e in ("sac", "sarc", "sac_autotune", "sarc_autotune")}),
}


@pytest.mark.parametrize("preset", list(STUDIES))
def test_study_presets_expand_into_their_own_folder(preset, fake_dir, tmp_path):
    r = sh("sweep.sh", "--preset", preset, "--dry-run", "--logdir", "runs", cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0, r.stderr
    tasks, steps, variants = STUDIES[preset]
    got = {}
    for w in commands(r.stdout):
        got[flag(w, "--env"), flag(w, "--exp-name"), int(flag(w, "--seed"))] = w
        assert flag(w, "--total-steps") == steps and flag(w, "--logdir") == f"runs/{preset}"
        script, flags = variants[flag(w, "--exp-name")]
        assert Path(w[1]) == fake_dir / f"{script}.py"
        assert has_flags(w, flags), (w, flags)
    assert set(got) == {(t, e, s) for t in tasks for e in variants for s in SEEDS}
    # never shares a run directory with the paper's 2M-step runs of the same name
    r = sh("sweep.sh", "--preset", f"table1 {preset}", "--dry-run", cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0 and len(commands(r.stdout)) == 120 + len(got), r.stderr


def test_table1_100k_is_120_runs_on_the_old_inertia_and_reuses_fingerspin_legacys_kept_runs(fake_dir, tmp_path):
    """table1_100k: 24 cells x 5 seeds, every task with MuJoCo < 2.1.2's capsule inertia. With
    --results, a fingerspin_legacy run kept to >= 100k steps stands for its finger-spin cell; one
    kept to fewer steps, or a run of another preset folder, does not."""
    r = sh("sweep.sh", "--preset", "table1_100k", "--dry-run", cwd=tmp_path, scripts_dir=fake_dir)
    cmds = commands(r.stdout)
    assert len(cmds) == 120 and {flag(w, "--env") for w in cmds} == set(OLD)
    assert all(flag(w, "--checkpoint-every") == "20000" for w in cmds)

    def keep(sub, name, last_step):
        d = tmp_path / "res" / sub / name
        d.mkdir(parents=True)
        (d / "config.json").write_text("{}")
        (d / "progress.csv").write_text("epoch,step,test_return\n" + "".join(
            f"{i},{s},0\n" for i, s in enumerate(range(4000, last_step + 1, 4000), 1)))
    keep("fingerspin_legacy", "finger-spin-legacyinertia__sarc__s0", 200000)
    keep("fingerspin_legacy", "finger-spin-legacyinertia__sac__s1", 96000)
    keep("fingerspin", "finger-spin-legacyinertia__sac__s2", 200000)
    keep("table1_100k", "walker-walk-legacyinertia__td3__s3", 100000)
    r = sh("sweep.sh", "--preset", "table1_100k", "--dry-run", "--results", "res", cwd=tmp_path, scripts_dir=fake_dir)
    assert "120 runs: 118 to run, 2 complete" in r.stderr, r.stderr
    skipped = {line.split("/")[-1] for line in r.stdout.splitlines() if line.startswith("# complete")}
    assert skipped == {"finger-spin-legacyinertia__sarc__s0", "walker-walk-legacyinertia__td3__s3"}


def test_sweep_results_keeps_finished_runs_and_skips_them(fake_dir, tmp_path):
    """--results: a finished run's progress.csv and config.json are copied there; a run held there
    to its last step is skipped whatever --logdir holds (a fresh machine, a new session); one held
    there to fewer steps is not."""
    sweep = ["--preset", "fingerspin", "--seeds", "0", "--jobs", "2", "--results", "res"]
    args = [*sweep, "--", *FAKE_TINY]
    r = sh("sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0 and "2 runs: 2 done" in r.stdout, r.stdout + r.stderr
    for exp in ("sac", "sarc"):
        kept = tmp_path / "res" / "fingerspin" / f"finger-spin__{exp}__s0"
        assert sorted(p.name for p in kept.iterdir()) == ["config.json", "progress.csv"]
        run = tmp_path / "runs" / "fingerspin" / f"finger-spin__{exp}__s0"
        assert (kept / "progress.csv").read_text() == (run / "progress.csv").read_text()
        # the kept config names no path of this machine: all but args.logdir as the run wrote it
        ran, copy = json.loads((run / "config.json").read_text()), json.loads((kept / "config.json").read_text())
        assert ran["args"].pop("logdir") == "runs/fingerspin" and copy == ran
    shutil.rmtree(tmp_path / "runs")  # as on a new machine: only the results are there
    r = sh("sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0 and "0 done, 2 skipped (complete)" in r.stdout, r.stdout
    assert not (tmp_path / "runs" / "fingerspin" / "finger-spin__sac__s0" / "invocations.txt").exists()
    r = sh("sweep.sh", *sweep, "--dry-run", "--", *FAKE_TINY, cwd=tmp_path, scripts_dir=fake_dir)
    assert commands(r.stdout) == [] and "2 runs: 0 to run, 2 complete" in r.stderr
    # asked for more steps than the results hold: it runs again, and its copy is replaced
    r = sh("sweep.sh", *sweep, "--", "--total-steps", "4000", "--steps-per-epoch", "1000", cwd=tmp_path,
           scripts_dir=fake_dir)
    assert r.returncode == 0 and "2 done, 0 skipped" in r.stdout, r.stdout
    kept = tmp_path / "res" / "fingerspin" / "finger-spin__sac__s0" / "progress.csv"
    assert kept.read_text().splitlines()[-1].split(",")[1] == "4000"
    assert not list((tmp_path / "res" / "fingerspin").glob("*.tmp.*"))


def test_sweep_does_not_count_a_broken_results_copy_as_kept(fake_dir, tmp_path):
    """A kept progress.csv cut off mid-line (its last row's step field whole, the rest cut) or a
    config.json that is not JSON: the run is not counted as complete, and the warning names the file."""
    args = ["--preset", "fingerspin", "--seeds", "0", "--results", "res", "--", *FAKE_TINY]
    r = sh("sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0 and "2 runs: 2 done" in r.stdout, r.stdout + r.stderr
    shutil.rmtree(tmp_path / "runs")
    kept = tmp_path / "res" / "fingerspin"
    csv_path = kept / "finger-spin__sac__s0" / "progress.csv"
    text = csv_path.read_text()
    last = text.rstrip("\n").splitlines()[-1]
    csv_path.write_text(text.rstrip("\n")[: len(text.rstrip("\n")) - len(last)] + ",".join(last.split(",")[:3]))
    (kept / "finger-spin__sarc__s0" / "config.json").write_text("{not json")
    r = sh("sweep.sh", *args[:-len(FAKE_TINY) - 1], "--dry-run", "--", *FAKE_TINY, cwd=tmp_path, scripts_dir=fake_dir)
    assert "2 runs: 2 to run, 0 complete" in r.stderr, r.stderr
    assert f"warning: {csv_path} ends in a cut-off line" in r.stderr
    assert f"warning: {kept / 'finger-spin__sarc__s0' / 'config.json'} is not JSON" in r.stderr


def test_tools_on_broken_run_files_warn_in_one_line_naming_the_file(tmp_path):
    """progress.csv cut off mid-line, an empty one, a config.json that is not JSON, none at all:
    table.py and plot.py read the rest, board.py names the configs it cannot read; no traceback."""
    runs = tmp_path / "runs"
    for seed in range(4):
        write_run(runs, "walker-stand", "sarc", seed, [100.0 + seed, 200.0 + seed])
    cut = runs / "walker-stand__sarc__s0" / "progress.csv"
    cut.write_text(cut.read_text().rstrip("\n")[:-4])  # the last row's last numbers cut
    (runs / "walker-stand__sarc__s1" / "progress.csv").write_text("")
    (runs / "walker-stand__sarc__s2" / "config.json").write_text("{not json")
    code, out, err = call(table.main, runs, "--step", "8000")
    assert code == 0 and "Traceback" not in err
    assert f"warning: {cut}: its last line is cut off" in err and "progress.csv has no epoch yet, skipped" in err
    assert "| Walker-Stand | **202.5 ± 0.7** (2) |" in out  # seeds 2 and 3; seed 0 reached 4000 only
    code, out, err = call(plot.main, runs, "--out", tmp_path / "f.png")
    assert code == 0 and "Traceback" not in err and f"{cut}: its last line is cut off" in err
    other = tmp_path / "other"
    write_run(other, "walker-stand", "sarc", 9, [1.0, 2.0])
    ref = write_reference(tmp_path / "ref.csv")
    code, out, err = call(board.main, runs, other, "--reference", ref, "--step", "8000", "--out", tmp_path / "b.md")
    assert code == 0 and "Traceback" not in err, err
    assert f"warning: {runs / 'walker-stand__sarc__s2' / 'config.json'} is not readable JSON" in err
    assert f"warning: {runs / 'walker-stand__sarc__s3' / 'config.json'} is missing" in err


def test_sweep_results_copies_a_complete_run_that_was_never_copied(fake_dir, tmp_path):
    """A run that finished but was not copied (the session ended between the two) is copied when
    the sweep is run again, and not run again."""
    args = ["--preset", "fingerspin", "--algos", "sac", "--seeds", "0", "--results", "res", "--", *FAKE_TINY]
    r = sh("sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0 and "1 runs: 1 done" in r.stdout, r.stdout + r.stderr
    shutil.rmtree(tmp_path / "res")
    run = tmp_path / "runs" / "fingerspin" / "finger-spin__sac__s0"
    invocations = (run / "invocations.txt").read_text()
    r = sh("sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0 and "1 runs: 0 done, 1 skipped (complete)" in r.stdout, r.stdout + r.stderr
    assert (run / "invocations.txt").read_text() == invocations  # not run again
    kept = tmp_path / "res" / "fingerspin" / "finger-spin__sac__s0"
    assert sorted(p.name for p in kept.iterdir()) == ["config.json", "progress.csv"]
    assert (kept / "progress.csv").read_text() == (run / "progress.csv").read_text()
    assert "(the run was complete)" in (run / "sweep.log").read_text()


def test_sweep_results_copy_that_fails_is_reported_and_the_run_kept(fake_dir, tmp_path):
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "fingerspin").write_text("a file where the results folder should be\n")
    r = sh("sweep.sh", "--preset", "fingerspin", "--algos", "sac", "--seeds", "0", "--results", "res", "--",
           *FAKE_TINY, cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 1 and "1 runs: 0 done, 0 skipped (complete), 1 failed" in r.stdout, r.stdout
    assert "[exit results-copy]" in r.stdout
    run = tmp_path / "runs" / "fingerspin" / "finger-spin__sac__s0"
    assert (run / "final_model.pt").exists() and "the run is complete in" in (run / "sweep.log").read_text()


def test_dry_run_options_and_errors(fake_dir, tmp_path):
    r = sh("sweep.sh", "--algos", "sarc sac", "--envs", "walker-stand", "--seeds", "0 1", "--dry-run",
           "--", "--total-steps", "300", "--alpha", "0.3", cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0, r.stderr
    cmds = commands(r.stdout)
    assert [(Path(w[1]).name, flag(w, "--seed")) for w in cmds] == [
        ("sarc.py", "0"), ("sac.py", "0"), ("sarc.py", "1"), ("sac.py", "1")]
    assert all(w[-4:] == ["--total-steps", "300", "--alpha", "0.3"] for w in cmds)
    # the user's flags come after the preset's, so they override it (argparse: last one wins)
    r = sh("sweep.sh", "--preset", "table1", "--dry-run", "--", "--total-steps", "1000", cwd=tmp_path, scripts_dir=fake_dir)
    w = commands(r.stdout)[0]
    assert w.index("2000000") < len(w) - 1 and w[-2:] == ["--total-steps", "1000"]
    # presets share identical runs: table1 + qerror is table1; table1 + delayed adds delayed SAC
    for presets, n in (("table1 qerror", 120), ("table1 delayed", 135)):
        r = sh("sweep.sh", "--preset", presets, "--dry-run", cwd=tmp_path, scripts_dir=fake_dir)
        assert r.returncode == 0 and len(commands(r.stdout)) == n, r.stderr
    # --algos filters a preset by script or exp name; --envs and --seeds replace its lists
    r = sh("sweep.sh", "--preset", "delayed", "--algos", "sac", "--envs", "walker-walk", "--seeds", "3", "--dry-run",
           cwd=tmp_path, scripts_dir=fake_dir)
    assert sorted(flag(w, "--exp-name") for w in commands(r.stdout)) == ["sac", "sac_delayed"]
    r = sh("sweep.sh", "--preset", "alpha", "--algos", "sarc_alpha0.4", "--dry-run", cwd=tmp_path, scripts_dir=fake_dir)
    assert len(commands(r.stdout)) == 15
    r = sh("sweep.sh", "--preset", "table1", "--dry-run", "--sps", "100", cwd=tmp_path, scripts_dir=fake_dir)
    assert "240000000 env steps = 666.7 CPU-hours" in r.stderr
    for bad in (["--preset", "nope"], ["--algos", "sac"], ["--envs", "x", "--seeds", "a"], ["--bogus"],
                ["--envs", "x", "--algos", "nosuchalgo"], ["--envs", "x", "--jobs", "0"]):
        r = sh("sweep.sh", *bad, "--dry-run", cwd=tmp_path, scripts_dir=fake_dir)
        assert r.returncode == 2 and "error" in r.stderr and len(r.stderr.splitlines()) == 1, (bad, r.stderr)
    r = sh("sweep.sh", "--list-presets", cwd=tmp_path)
    assert r.returncode == 0 and all(p in r.stdout for p in PAPER_EXPERIMENTS)


def test_slurm_sweep_dry_run(fake_dir, tmp_path):
    args = ["--algos", "sarc sac", "--envs", "walker-stand", "--seeds", "0 1", "--logdir", "runs",
            "--partition", "cpu", "--time", "04:00:00", "--cpus", "2", "--mem", "3G", "--max-parallel", "3",
            "--sbatch-arg=--constraint=avx2", "--dry-run", "--", "--total-steps", "300"]
    r = sh("slurm_sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert out.startswith("#!/bin/bash\n")
    for line in ("#SBATCH --array=0-3%3", "#SBATCH --cpus-per-task=2", "#SBATCH --mem=3G", "#SBATCH --time=04:00:00",
                 "#SBATCH --partition=cpu", "#SBATCH --requeue", "#SBATCH --signal=B:USR1@300",
                 "#SBATCH --constraint=avx2", f"#SBATCH --chdir={tmp_path}"):
        assert line in out.splitlines(), line
    assert "run_one.sh" in out and '"$SLURM_ARRAY_TASK_ID"' in out
    assert len([line for line in out.splitlines() if line.startswith("# ") and "--total-steps 300" in line]) == 4
    # complete runs are left out of the array; nothing left: nothing submitted
    done = tmp_path / "runs" / "walker-stand__sarc__s0"
    done.mkdir(parents=True)
    (done / "final_model.pt").write_text("x")
    r = sh("slurm_sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir)
    assert "#SBATCH --array=0-2%3" in r.stdout.splitlines()
    for seed in (0, 1):
        for a in ("sarc", "sac"):
            d = tmp_path / "runs" / f"walker-stand__{a}__s{seed}"
            d.mkdir(parents=True, exist_ok=True)
            (d / "final_model.pt").write_text("x")
    r = sh("slurm_sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0 and r.stdout.strip() == "all 4 runs are complete: nothing to submit"


# ---- the local sweep, with the stand-in algorithm -------------------------------------------
FAKE_TINY = ["--total-steps", "3000", "--steps-per-epoch", "1000"]
SWEEP_2x2 = ["--algos", "sarc sac", "--envs", "walker-stand", "--seeds", "0 1", "--jobs", "2", "--logdir", "runs"]


def test_sweep_skips_complete_resumes_interrupted_and_reports_failures(fake_dir, tmp_path):
    run = lambda *extra: sh("sweep.sh", *SWEEP_2x2, "--", *FAKE_TINY, *extra, cwd=tmp_path, scripts_dir=fake_dir)
    dirs = {(a, s): tmp_path / "runs" / f"walker-stand__{a}__s{s}" for a in ("sarc", "sac") for s in (0, 1)}
    r = run()
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 runs: 4 done, 0 skipped (complete), 0 failed" in r.stdout
    for d in dirs.values():
        assert (d / "final_model.pt").exists() and invocations(d) == ["fresh"]
        assert "=== exit 0" in (d / "sweep.log").read_text()
    # rerun: all four skipped, none started
    r = run()
    assert r.returncode == 0 and "0 done, 4 skipped (complete)" in r.stdout
    assert all(invocations(d) == ["fresh"] for d in dirs.values())
    # one run's final model gone: only that one is resumed
    (dirs["sac", 1] / "final_model.pt").unlink()
    r = run()
    assert r.returncode == 0 and "1 done, 3 skipped (complete)" in r.stdout
    assert invocations(dirs["sac", 1]) == ["fresh", "resume 3000"]
    assert all(invocations(d) == ["fresh"] for k, d in dirs.items() if k != ("sac", 1))
    # one run's final files and checkpoint gone: moved aside (kept), redone from scratch
    for f in ("final_model.pt", "checkpoint.pt"):
        (dirs["sarc", 0] / f).unlink()
    r = run()
    assert r.returncode == 0 and "1 done, 3 skipped (complete)" in r.stdout
    stale = list((tmp_path / "runs").glob("walker-stand__sarc__s0.stale-*"))
    assert len(stale) == 1 and (stale[0] / "progress.csv").exists()
    assert invocations(dirs["sarc", 0]) == ["fresh"] and (dirs["sarc", 0] / "final_model.pt").exists()
    # a bad flag (--kappa: sarc.py only) fails the sac runs; the sarc runs finish; exit 1
    shutil.rmtree(tmp_path / "runs")
    r = run("--kappa", "3")
    assert r.returncode == 1, r.stdout
    assert "4 runs: 2 done, 0 skipped (complete), 2 failed" in r.stdout
    failed = r.stdout.split("failed runs:")[1]
    assert failed.count("[exit 2]") == 2 and failed.count("/sac.py --env") == 2 and "sarc.py" not in failed
    assert "unrecognized arguments: --kappa 3" in failed
    assert all((dirs["sarc", s] / "final_model.pt").exists() for s in (0, 1))


def test_sweep_sigterm_checkpoints_and_next_sweep_resumes(fake_dir, tmp_path):
    args = ["--algos", "sarc sac td3", "--envs", "walker-stand", "--seeds", "0 1", "--jobs", "2", "--logdir", "runs",
            "--", *FAKE_TINY, "--fake-sleep", "0.4"]
    p = sh("sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir, popen=True)
    deadline = time.time() + 20
    while not any(len(f.read_text().splitlines()) >= 2 for f in (tmp_path / "runs").glob("*/progress.csv")):
        assert time.time() < deadline, "no epoch written"
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    out, _ = p.communicate(timeout=20)
    assert p.returncode == 75, out
    assert "0 failed, 2 interrupted, 4 not started" in out
    interrupted = [d for d in (tmp_path / "runs").iterdir() if d.name[0] != "." and not (d / "final_model.pt").exists()]
    assert len(interrupted) == 2 and all((d / "checkpoint.pt").exists() for d in interrupted)
    r = sh("sweep.sh", *args[:-2], cwd=tmp_path, scripts_dir=fake_dir)
    assert r.returncode == 0 and "6 done" in r.stdout, r.stdout
    for d in interrupted:
        inv = invocations(d)
        assert inv[0] == "fresh" and inv[1].startswith("resume ") and len(inv) == 2


def test_sweep_leaves_a_run_another_sweep_is_running_alone(fake_dir, tmp_path):
    args = ["--algos", "sac", "--envs", "walker-stand", "--seeds", "0", "--", *FAKE_TINY, "--fake-sleep", "0.5"]
    first = sh("sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir, popen=True)
    log = tmp_path / "runs" / "walker-stand__sac__s0" / "sweep.log"
    deadline = time.time() + 20
    while not (log.exists() and "from step 0" in log.read_text()):
        assert time.time() < deadline
        time.sleep(0.05)
    second = sh("sweep.sh", *args, cwd=tmp_path, scripts_dir=fake_dir)
    assert second.returncode == 1 and "[another sweep is running it]" in second.stdout, second.stdout
    out, _ = first.communicate(timeout=20)
    assert first.returncode == 0 and "1 done" in out
    assert invocations(log.parent) == ["fresh"]


# ---- the sweep with the real algorithm scripts ---------------------------------------------
# Evaluation in the training process: the child evaluator costs each run a second interpreter start
# (a few seconds of torch import), and tests/test_eval_compile.py covers it.
REAL_TINY = ["--total-steps", "200", "--steps-per-epoch", "100", "--start-steps", "50", "--update-after", "50",
             "--update-every", "50", "--batch-size", "32", "--eval-episodes", "1", "--max-ep-len", "50",
             "--no-eval-process"]


@pytest.mark.skipif(not all((ROOT / f).exists() for f in ("sac.py", "sarc.py")), reason="sac.py / sarc.py not there yet")
def test_real_sweep_plot_and_table(tmp_path):
    base = ["--algos", "sarc sac", "--envs", "Pendulum-v1", "--jobs", "2", "--logdir", "runs"]
    keep = [*REAL_TINY, "--keep-checkpoint"]  # so that a run whose final model is gone can be resumed
    r = sh("sweep.sh", *base, "--seeds", "0 1", "--", *keep, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 runs: 4 done" in r.stdout
    r = sh("sweep.sh", *base, "--seeds", "0 1", "--", *keep, cwd=tmp_path)
    assert r.returncode == 0 and "0 done, 4 skipped (complete)" in r.stdout
    d = tmp_path / "runs" / "Pendulum-v1__sac__s1"
    (d / "final_model.pt").unlink()
    r = sh("sweep.sh", *base, "--seeds", "0 1", "--", *keep, cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and "1 done, 3 skipped (complete)" in r.stdout, r.stdout
    log = (d / "sweep.log").read_text()
    assert "sweep (resume)" in log and log.count("--resume") == 1 and (d / "final_model.pt").exists()
    # plot.py and table.py read what the scripts wrote
    r = subprocess.run([sys.executable, SCRIPTS / "table.py", tmp_path / "runs", "--stats"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert md_cells(md_row(r.stdout, "Pendulum-v1"))[1].endswith("(2)")
    r = subprocess.run([sys.executable, SCRIPTS / "plot.py", tmp_path / "runs", "--metric", "q_error"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and (tmp_path / "runs" / "q_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", r.stderr
    # a run with a bad flag (sac.py has no --kappa) fails and is reported; the other finishes
    r = sh("sweep.sh", *base[:-1], "bad", "--seeds", "0", "--", *REAL_TINY, "--kappa", "3", cwd=tmp_path, timeout=300)
    assert r.returncode == 1 and "2 runs: 1 done, 0 skipped (complete), 1 failed" in r.stdout, r.stdout
    assert "sac.py: error: unrecognized arguments: --kappa 3" in r.stdout
    assert (tmp_path / "bad" / "Pendulum-v1__sarc__s0" / "final_model.pt").exists()


# ---- runs.py -------------------------------------------------------------------------------
def test_find_load_group_align(tmp_path):
    write_run(tmp_path / "a", "walker-stand", "sarc", 0, [1, 2, 3])
    write_run(tmp_path / "a", "walker-stand", "sarc", 1, [10, 20], steps=[4000, 8000])
    write_run(tmp_path / "b" / "nested", "walker-stand", "sac_delayed", 0, [5, 6, 7])
    stale = write_run(tmp_path / "a", "walker-stand", "sarc", 2, [9, 9, 9])
    stale.rename(stale.parent / (stale.name + ".stale-20260101-000000"))
    write_run(tmp_path / "a" / ".sweep-locks", "walker-stand", "sarc", 3, [9])
    (tmp_path / "a" / "walker-stand__td3__s0").mkdir()  # no progress.csv yet
    runs = rundirs.load_runs([tmp_path / "a", tmp_path / "b"])
    assert sorted((r.env, r.exp, r.seed) for r in runs) == [
        ("walker-stand", "sac_delayed", 0), ("walker-stand", "sarc", 0), ("walker-stand", "sarc", 1)]
    groups = rundirs.group_runs(runs)
    assert list(groups) == [("walker-stand", "sac_delayed"), ("walker-stand", "sarc")]
    steps, values = rundirs.align(groups["walker-stand", "sarc"], "test_return")
    assert steps.tolist() == [4000, 8000] and values.tolist() == [[1, 2], [10, 20]]  # cut to the common steps
    mean, std = rundirs.mean_std(values)
    assert mean.tolist() == [5.5, 11.0] and np.allclose(std, [np.std([1, 10], ddof=1), np.std([2, 20], ddof=1)])
    assert rundirs.load_runs([tmp_path], exps=["sac*"])[0].exp == "sac_delayed"
    with pytest.raises(KeyError, match="no column 'nope'"):
        rundirs.align(groups["walker-stand", "sarc"], "nope")


def test_names_and_orders():
    assert [rundirs.family(e) for e in ("sarc", "sarc_alpha0.1", "sac_delayed", "sac_400x300", "td3", "ddpg", "ppo")] == [
        "sarc", "sarc", "sac_delayed", "sac", "td3", "ddpg", None]
    assert [rundirs.exp_label(e) for e in ("sarc", "sac_delayed", "sarc_alpha0.4", "sac_400x300", "mine", "sarc_kappa1",
                                           "sac_push2", "sarc_kink0", "sac_envseed1")] == [
        "SARC", "delayed SAC", "SARC α = 0.4", "SAC 400×300", "mine", "SARC κ = 1", "SAC push C = 2",
        "SARC kink derivative 0", "SAC env seed 1"]
    assert rundirs.env_label("ball_in_cup-catch") == "Ball_in_cup-Catch" and rundirs.env_label("Pendulum-v1") == "Pendulum-v1"
    assert sorted(["sarc", "sac", "ddpg", "td3", "sac_delayed"], key=rundirs.exp_key) == [
        "td3", "ddpg", "sac", "sac_delayed", "sarc"]
    assert sorted(["Pendulum-v1", "AntBulletEnv-v0", "cheetah-run", "walker-stand"], key=rundirs.env_key) == [
        "walker-stand", "cheetah-run", "AntBulletEnv-v0", "Pendulum-v1"]


# ---- table.py --------------------------------------------------------------------------------
SARC_FINAL = [900.0, 910.0, 920.0, 930.0, 945.0]
SAC_FINAL = [500.0, 520.0, 545.0]


@pytest.fixture
def synthetic(tmp_path):
    """walker-stand: SARC far above SAC; finger-spin: identical data for both; cheetah-run: uneven lengths."""
    logdir = tmp_path / "runs"
    for s, v in enumerate(SARC_FINAL):
        write_run(logdir, "walker-stand", "sarc", s, [100.0, v])
    for s, v in enumerate(SAC_FINAL):
        write_run(logdir, "walker-stand", "sac", s, [50.0, v])
    for algo in ("sarc", "sac"):
        for s, v in enumerate([300.0, 310.0, 290.0, 305.0, 295.0]):
            write_run(logdir, "finger-spin", algo, s, [10.0, v])
    write_run(logdir, "cheetah-run", "td3", 0, [1.0, 2.0, 3.0])
    write_run(logdir, "cheetah-run", "td3", 1, [1.0, 5.0])
    return logdir


def call(main, *args):
    """(exit code, stdout, stderr) of a script's main(argv), run in this process."""
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main([str(a) for a in args])
        except SystemExit as e:
            code = e.code
    return code, out.getvalue(), err.getvalue()


def run_table(*args):
    code, out, err = call(table.main, *args)
    assert code == 0, err
    return out


def test_table_means_stds_and_bold(synthetic):
    out = run_table(synthetic)
    header = md_cells(next(line for line in out.splitlines() if line.startswith("| Task")))
    assert header == ["Task", "TD3", "SAC", "SARC"]
    # by hand: SARC mean 4605 / 5 = 921, sample std sqrt((21² + 11² + 1² + 9² + 24²) / 4) = sqrt(305) = 17.46;
    # SAC mean 1565 / 3 = 521.67, std sqrt((21.67² + 1.67² + 23.33²) / 2) = sqrt(508.33) = 22.55
    assert (sum(SARC_FINAL) / 5, math.sqrt(305), sum(SAC_FINAL) / 3) == pytest.approx((921, 17.464, 521.667), abs=1e-3)
    assert md_cells(md_row(out, "Walker-Stand")) == ["Walker-Stand", "–", "521.7 ± 22.5 (3)", "**921.0 ± 17.5** (5)"]
    fs = md_cells(md_row(out, "Finger-Spin"))
    assert fs[2] == fs[3] == "**300.0 ± 7.9** (5)"  # sqrt(250 / 4) = 7.9; a tie: both bold
    assert md_cells(md_row(out, "Cheetah-Run"))[1] == "**4.0 ± 1.4** (2)†"  # last epochs 3 and 5 at different steps
    assert "† these seeds ended at different steps" in out
    latex = run_table(synthetic, "--format", "latex")
    assert r"\textbf{921.0 $\pm$ 17.5} (5)" in latex and r"\begin{tabular}{lrrr}" in latex


def test_table_paper_columns(synthetic):
    out = run_table(synthetic, "--paper")
    header = md_cells(next(line for line in out.splitlines() if line.startswith("| Task")))
    assert header == ["Task", "TD3", "TD3 (paper)", "SAC", "SAC (paper)", "SARC", "SARC (paper)"]
    ws = md_cells(md_row(out, "Walker-Stand"))
    assert ws[2] == "959.48" and ws[4] == "697.33" and ws[6] == "**970.80**"
    assert md_cells(md_row(out, "Cheetah-Run"))[2] == "**789.31**"
    (synthetic / "empty").mkdir()
    paper_only = run_table(synthetic / "empty", "--paper")  # no runs: the paper's tables alone
    assert "| Reacher-Easy | 799.62 | 913.92 | **978.52** | **978.32** |" in paper_only
    assert "| ReacherBulletEnv-v0 | **20.55** | **20.05** |" in paper_only


def test_welch_bootstrap_iqm():
    rng = np.random.default_rng(0)
    a, b = rng.normal(900, 20, 5), rng.normal(500, 20, 5)
    t, p = stats.welch(a, b)
    assert t > 0 and p < 0.01
    same = rng.normal(500, 50, 5)
    assert stats.welch(same, same.copy())[1] > 0.5
    lo, hi = stats.bootstrap_diff_ci(a, b)
    assert lo < a.mean() - b.mean() < hi and lo > 300
    assert stats.iqm([1, 2, 3, 4, 100, -50, 5, 6]) == pytest.approx(3.5)  # mean of the middle four
    point, lo, hi = stats.iqm_ci([np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([0.6, 0.7, 0.8, 0.9, 1.0])])
    assert point == pytest.approx(0.55) and lo < point < hi


def test_paired_t_by_hand():
    """Differences (1, 2, 3): mean 2, sd 1, t = 2 / (1 / sqrt 3) = 3.464 on 2 degrees of freedom."""
    d, p = stats.paired([11, 22, 33], [10, 20, 30])
    assert d == 2.0 and p == pytest.approx(2 * scipy_stats.t.sf(2 * math.sqrt(3), 2))
    assert np.isnan(stats.paired([1, 2], [0, 1])[1])  # every difference 1: no test


def test_holm_adjustment_by_hand():
    """p = (0.01, 0.04, 0.03, 0.005), m = 4: sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 is
    0.02, 0.03, 0.06, 0.04, made non-decreasing: 0.02, 0.03, 0.06, 0.06; a NaN is no test."""
    adj = stats.holm([0.01, 0.04, np.nan, 0.03, 0.005])
    np.testing.assert_allclose(adj, [0.03, 0.06, np.nan, 0.06, 0.02])
    np.testing.assert_allclose(stats.holm([0.5, 0.9]), [1.0, 1.0])  # capped at 1
    assert stats.holm([]).shape == (0,)


def test_probability_of_improvement_by_hand():
    """Task 1: X (3, 5) against Y (1, 4): pairs 3>1, 3<4, 5>1, 5>4 give 3/4. Task 2: X (2, 2)
    against Y (2, 1): 2=2 (half), 2>1, 2=2, 2>1 give 3/4 too; task 3: X (0) against Y (7): 0.
    P(X > Y) = (0.75 + 0.75 + 0) / 3 = 0.5."""
    point, lo, hi = stats.prob_improvement([[3, 5], [2, 2], [0]], [[1, 4], [2, 1], [7]], n_boot=2000)
    assert point == pytest.approx(0.5) and 0 <= lo <= point <= hi <= 1
    assert lo < hi  # resampling the seeds of tasks 1 and 2 moves it
    assert stats.prob_improvement([[1, 2]], [[1, 2]])[0] == pytest.approx(0.5)  # like against like


def test_table_stats(synthetic):
    out = run_table(synthetic, "--stats", "--bootstrap", "2000")
    ws = md_cells(md_row(out.split("SARC vs SAC")[1], "Walker-Stand"))
    assert ws[1] == f"{921.0 - 521.6666666666666:.1f}" and ws[6] == "5 / 3"
    assert float(ws[4]) < 0.01
    # Holm over the table's two tests: finger-spin's p is 1 (same data), so walker-stand's p is doubled
    p_ws = scipy_stats.ttest_ind(SARC_FINAL, SAC_FINAL, equal_var=False).pvalue
    assert ws[4] == table.fmt_p(p_ws) and ws[5] == table.fmt_p(2 * p_ws)
    assert "Holm: p adjusted for the table's 2 tests" in out
    lo, hi = map(float, ws[2].strip("[]").split(","))
    assert lo < 399.3 < hi
    fs = md_cells(md_row(out.split("SARC vs SAC")[1], "Finger-Spin"))
    assert fs[1] == "0.0" and fs[4] == fs[5] == "1.000"
    iqm = out.split("Interquartile mean")[1]
    assert "DMC tasks: return / 1000" in iqm
    # SARC's 10 scores / 1000, sorted: .290 .295 | .300 .305 .310 .900 .910 .920 | .930 .945: IQM 3.645 / 6
    assert float(md_cells(md_row(iqm, "SARC"))[1]) == pytest.approx(0.6075, abs=1e-3)
    # TD3 has runs on cheetah-run alone, SAC and SARC on the other two: the note names each row's tasks
    assert ("compare only rows with the same tasks: TD3: Cheetah-Run; SAC: Walker-Stand, Finger-Spin; "
            "SARC: Walker-Stand, Finger-Spin.") in iqm
    same = run_table(synthetic, "--stats", "--bootstrap", "200", "--algos", "sac", "sarc").split("Interquartile mean")[1]
    assert "compare only rows" not in same
    # walker-stand: every SARC seed beats every SAC seed (1); finger-spin: the same data (1/2)
    poi = md_cells(md_row(out.split("Probability of improvement")[1], "P(SARC > SAC)"))
    assert poi[1] == "0.750" and poi[3] == "2"


def test_table_stats_gives_no_interval_where_a_group_has_one_run(synthetic, tmp_path):
    assert "no interval where" not in run_table(synthetic, "--stats", "--bootstrap", "200", "--algos", "sac", "sarc")
    logdir = tmp_path / "partial"
    for s, v in enumerate([900.0, 920.0, 940.0]):
        write_run(logdir, "walker-stand", "sarc", s, [100.0, v])
        write_run(logdir, "finger-spin", "sarc", s, [10.0, v / 3])
        write_run(logdir, "finger-spin", "sac", s, [10.0, v / 4])
    write_run(logdir, "walker-stand", "sac", 0, [50.0, 500.0])
    out = run_table(logdir, "--stats", "--bootstrap", "200")
    diff = out.split("SARC vs SAC")[1].split("Probability of improvement")[0]
    ws, fs = (md_cells(md_row(diff, task)) for task in ("Walker-Stand", "Finger-Spin"))
    assert ws[1] == "420.0" and ws[2] == "–" and ws[4] == ws[5] == "–" and ws[6] == "3 / 1"
    assert fs[4] == fs[5] and "adjusted for the table's 1 test**" in diff  # no test on one run: Holm over one
    lo, hi = map(float, fs[2].strip("[]").split(","))
    assert lo <= 306.7 - 230.0 <= hi and lo < hi
    poi = out.split("Probability of improvement")[1].split("Interquartile mean")[0]
    assert md_cells(md_row(poi, "P(SARC > SAC)"))[1:] == ["1.000", "–", "2"]
    iqm = out.split("Interquartile mean")[1]
    assert md_cells(md_row(iqm, "SAC"))[2] == "–" and md_cells(md_row(iqm, "SARC"))[2].startswith("[")
    assert diff.count("no interval where a group it resamples has a single run") == 1
    assert diff.count("A seed-resampling interval from 2 to 4 runs a side is rough") == 1  # finger-spin: 3 / 3
    assert poi.count("no interval where") == 1 and iqm.count("no interval where") == 1


def test_table_stats_says_where_an_interval_rests_on_few_runs(tmp_path):
    """Walker-stand 5 / 5 and finger-spin 5 / 4: the difference table warns (4 runs a side); with
    finger-spin's fifth SAC run it does not, and the across-task tables never carry the note."""
    logdir = tmp_path / "few"
    for s in range(5):
        write_run(logdir, "walker-stand", "sarc", s, [100.0, 900.0 + s])
        write_run(logdir, "walker-stand", "sac", s, [50.0, 500.0 + 3 * s])
        write_run(logdir, "finger-spin", "sarc", s, [10.0, 300.0 + s])
    for s in range(4):
        write_run(logdir, "finger-spin", "sac", s, [10.0, 200.0 + 2 * s])
    note = "A seed-resampling interval from 2 to 4 runs a side is rough"
    out = run_table(logdir, "--stats", "--bootstrap", "200")
    diff, rest = out.split("Probability of improvement")
    assert diff.count(note) == 1 and note not in rest
    write_run(logdir, "finger-spin", "sac", 4, [10.0, 210.0])
    assert note not in run_table(logdir, "--stats", "--bootstrap", "200")


def test_q_gap_is_derived_from_q_s0a0_and_mc_return(tmp_path):
    d = tmp_path / "walker-stand__sac__s0"
    d.mkdir()
    (d / "progress.csv").write_text("epoch,step,test_return,q_s0a0,mc_return\n1,4000,10,50.5,20.25\n2,8000,12,60,,\n")
    data = rundirs.read_progress(d / "progress.csv")
    assert data["q_gap"][0] == 30.25 and np.isnan(data["q_gap"][1])
    assert "q_gap" not in rundirs.read_progress(write_run(tmp_path / "b", "walker-stand", "sac", 0, [1.0]) / "progress.csv")


def write_reference(path):
    """A reference file in the authors' format: walker-stand SARC, 3 seeds, steps 4000/8000/12000."""
    lines = ["algo,task,seed,epoch,step,test_return,test_return_std,mean_q1,loss_q,loss_retro,time_s"]
    for seed, final in zip((123, 4637, 637), REF_AT_8000):
        for epoch, ret in enumerate([90.0 + seed % 7, final, final + 50.0], 1):
            lines.append(f"sarc,walker-stand,{seed},{epoch},{4000 * epoch},{ret},3.0,{10.0 * epoch},0.5,1.5,{epoch}")
    lines.append("sac,cheetah-run,123,1,4000,5.0,1.0,1.0,0.1,,1.0")
    Path(path).write_text("\n".join(lines) + "\n")
    return path


REF_AT_8000 = [800.0, 850.0, 900.0]


def test_load_reference_maps_the_authors_columns(tmp_path):
    ref = write_reference(tmp_path / "ref.csv")
    runs = rundirs.load_reference(ref, envs=["walker-*"])
    assert [(r.env, r.exp, r.seed) for r in runs] == [("walker-stand", "sarc", s) for s in (123, 637, 4637)]
    r = next(r for r in runs if r.seed == 4637)
    assert list(r.steps) == [4000, 8000, 12000] and list(r.column("test_return")) == [93.0, 850.0, 900.0]
    assert list(r.column("qf_values")) == [10.0, 20.0, 30.0] and "retro_loss" in r.data
    values, have = rundirs.values_at(runs, "test_return", 8000)
    assert sorted(values) == REF_AT_8000 and len(have) == 3
    assert rundirs.values_at(runs, "test_return", 6000)[0].size == 0
    (tmp_path / "bad.csv").write_text("task,step\nx,1\n")
    with pytest.raises(KeyError, match="lacks the column"):
        rundirs.load_reference(tmp_path / "bad.csv")


def test_table_at_steps_against_a_reference(synthetic, tmp_path):
    ref = write_reference(tmp_path / "ref.csv")
    out = run_table(synthetic, "--step", "4000", "8000", "--reference", ref)
    at4, at8 = out.split("test_return at step 8,000: mean")
    assert "test_return at step 4,000: mean" in at4 and "Final" not in out
    assert md_cells(md_row(at4, "Walker-Stand"))[-1] == "**100.0 ± 0.0** (5)"
    assert md_cells(md_row(at8, "Cheetah-Run"))[1] == "**3.5 ± 2.1** (2)"  # td3: 2.0 and 5.0 at 8000, not the last epochs
    row = md_cells(md_row(at8.split("ours against the reference")[1], "Walker-Stand"))
    p = scipy_stats.ttest_ind(SARC_FINAL, REF_AT_8000, equal_var=False).pvalue
    assert row == ["Walker-Stand", "SARC", "921.0 ± 17.5 (5)", "850.0 ± 50.0 (3)", "71.0", f"{p:.3f}"]
    # --against: every exp name tested against the authors' SARC
    out = run_table(synthetic, "--step", "8000", "--reference", ref, "--against", "sarc", "--envs", "walker-stand")
    part = out.split("ours against the reference")[1]
    assert md_cells(next(line for line in part.splitlines() if line.startswith("| Task"))) == [
        "Task", "ours", "mean ± std (n)", "authors' SARC", "p vs SARC"]
    p = scipy_stats.ttest_ind(SAC_FINAL, REF_AT_8000, equal_var=False).pvalue
    assert md_cells(md_row(part, "Walker-Stand")) == ["Walker-Stand", "SAC", "521.7 ± 22.5 (3)", "850.0 ± 50.0 (3)",
                                                      f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"]
    code, _, err = call(table.main, synthetic, "--reference", tmp_path / "none.csv")
    assert code == 1 and "no reference file" in err


def test_a_legacyinertia_task_is_compared_with_the_authors_runs_of_the_task(tmp_path, drawn_lines):
    """walker-stand-legacyinertia (envs.py: MuJoCo < 2.1.2 inertia) is compared, in the table and
    the plot, with the reference runs of walker-stand, and labelled as the legacy variant."""
    ref = write_reference(tmp_path / "ref.csv")
    ours = [700.0, 760.0]
    for seed, v in enumerate(ours):
        write_run(tmp_path / "runs", "walker-stand-legacyinertia", "sarc", seed, [10.0, v])
    assert rundirs.env_label("walker-stand-legacyinertia") == "Walker-Stand (legacy inertia)"
    assert rundirs.reference_task("walker-stand-legacyinertia") == "walker-stand"
    assert rundirs.reference_task("HopperBulletEnv-v0") == "HopperBulletEnv-v0"
    import envs  # the suffix scripts/runs.py knows without importing gymnasium
    assert rundirs.LEGACY_SUFFIX == envs.LEGACY_INERTIA
    out = run_table(tmp_path / "runs", "--step", "8000", "--reference", ref,
                    "--envs", "walker-stand-legacyinertia")
    row = md_cells(md_row(out.split("ours against the reference")[1], "Walker-Stand (legacy inertia)"))
    p = scipy_stats.ttest_ind(ours, REF_AT_8000, equal_var=False).pvalue
    assert row == ["Walker-Stand (legacy inertia)", "SARC", "730.0 ± 42.4 (2)", "850.0 ± 50.0 (3)", "-120.0", f"{p:.3f}"]
    code, _, err = call(plot.main, tmp_path / "runs", "--reference", ref, "--out", tmp_path / "f.png")
    assert code == 0, err
    assert [(d[1], d[2]) for d in drawn_lines] == [("SARC (n=2)", "-"), ("SARC, authors (n=3)", "--")]
    # the paper's number is the task's; the legacy twin sorts right after the task itself
    out = run_table(tmp_path / "runs", "--paper")
    assert md_cells(md_row(out, "Walker-Stand (legacy inertia)"))[2] == "**970.80**"
    order = ["walker-stand", "walker-stand-legacyinertia", "walker-walk", "reacher-hard-legacyinertia", "Pendulum-v1"]
    assert sorted(order[::-1], key=rundirs.env_key) == order
    drawn_lines.clear()
    code, _, err = call(plot.main, tmp_path / "runs", "--reference", ref, "--max-step", "4000", "--out", tmp_path / "g.png")
    assert code == 0, err
    assert [d[3] for d in drawn_lines] == [[4000], [4000]]  # ours and theirs drawn to step 4000 only


def test_table_digits_for_small_metrics(tmp_path):
    """--digits: alpha-sized numbers (0.0063) are not printed as 0.0."""
    for seed, v in enumerate([0.0061, 0.0065]):
        write_run(tmp_path, "walker-stand", "sac_autotune", seed, [0.2, v])
    out = run_table(tmp_path, "--digits", "4")
    assert md_cells(md_row(out, "Walker-Stand"))[1] == "**0.0063 ± 0.0003** (2)"
    assert md_cells(md_row(run_table(tmp_path), "Walker-Stand"))[1] == "**0.0 ± 0.0** (2)"  # the default: 1 decimal
    code, _, err = call(table.main, tmp_path, "--digits", "-1")
    assert code == 2 and "--digits must be between 0 and 12" in err


def test_table_prints_one_seed_without_a_std(tmp_path):
    """A cell of one seed has no sample std: its mean and (1), not '± 0.0'."""
    write_run(tmp_path, "walker-stand", "sac", 0, [100.0, 412.5])
    for seed, v in enumerate([300.0, 310.0]):
        write_run(tmp_path, "walker-stand", "sarc", seed, [100.0, v])
    assert md_cells(md_row(run_table(tmp_path), "Walker-Stand"))[1:] == ["**412.5** (1)", "305.0 ± 7.1 (2)"]  # sqrt(50) = 7.1


@pytest.fixture
def drawn_lines(monkeypatch):
    """Every line plot.py draws, as (panel title, label, linestyle, x, y)."""
    drawn = []
    real = matplotlib.axes.Axes.plot

    def record(self, x, y, *a, **k):
        drawn.append((self.get_title(), k.get("label"), k.get("linestyle"), list(x), list(y)))
        return real(self, x, y, *a, **k)
    monkeypatch.setattr(matplotlib.axes.Axes, "plot", record)
    return drawn


def test_plot_overlays_the_reference_dashed_over_our_steps(synthetic, tmp_path, drawn_lines):
    drawn = drawn_lines
    code, _, err = call(plot.main, synthetic, "--envs", "walker-stand", "--reference", write_reference(tmp_path / "r.csv"),
                        "--out", tmp_path / "f.png")
    assert code == 0, err
    ours = [d for d in drawn if d[1] == "SARC (n=5)"]
    theirs = [d for d in drawn if d[1] == "SARC, authors (n=3)"]
    assert len(ours) == 1 and ours[0][2] == "-" and len(theirs) == 1
    assert theirs[0][2] == "--" and theirs[0][3] == [4000, 8000]  # cut at our last step
    assert theirs[0][4][1] == pytest.approx(850.0)
    assert not any(d[1] and "SAC, authors" in d[1] for d in drawn)  # no SAC reference for walker-stand


@pytest.mark.parametrize("page, folder, n_commands", [("results.md", "results", 31), ("reproduction.md", "reproduction", 18),
                                                     ("autotune6.md", "autotune6", 6), ("pybullet.md", "pybullet", 16),
                                                     ("claims.md", "claims", 7), ("long_horizon.md", "long_horizon", 9),
                                                     ("methods.md", "methods", 1), ("algorithms.md", "algorithms", 2)])
def test_results_page_shows_the_commands_that_make_its_figures_and_tables(page, folder, n_commands):
    """Each page (docs/results.md, docs/reproduction.md, docs/autotune6.md, docs/pybullet.md,
    docs/claims.md), with the appendix pages it links to, shows
    every command of scripts/study_figures.sh that writes into its folder (docs/results/, ...; the
    tables' commands without their output flags: --out, --per-actor, --per-agent, --plot, --csv, and pybullet_logs.py's
    --early and --streams), each table it fills in is written by one of them, and each figure it
    shows is drawn by one of them and committed (board.py's --plot picture too)."""
    script = (SCRIPTS / "study_figures.sh").read_text().replace("\\\n", " ")
    text = (ROOT / "docs" / page).read_text()
    # with the appendix pages it links to (docs/appendix/), which hold its investigations
    for linked in sorted(set(re.findall(r"\]\(appendix/([\w.-]+\.md)", text))):
        text += "\n" + (ROOT / "docs" / "appendix" / linked).read_text()
    flat = " ".join(text.split())
    variables = dict(re.findall(r"^(\w+)=(\S+)$", script, flags=re.M))
    commands_, outs, every_out = [], set(), set()
    for line in script.splitlines():
        line = " ".join(line.split())
        if not line.startswith("python scripts/"):
            continue
        for k, v in sorted(variables.items(), key=lambda kv: -len(kv[0])):  # $EW before $E
            line = line.replace(f"${k}", v)
        words = shlex.split(line)
        written = [flag(words, f) for f in ("--out", "--early", "--streams") if f in words]
        every_out.update(written)
        every_out.update(flag(words, f) for f in ("--per-actor", "--per-agent", "--plot", "--csv") if f in words)
        if not any(w.startswith(f"docs/{folder}/") for w in written):
            continue
        outs.update(written)
        for extra in ("--per-actor", "--per-agent", "--plot", "--csv"):  # a second file written beside the table
            if extra in words:
                outs.add(flag(words, extra))
        commands_.append(line if "plot.py" in line else
                         re.sub(r" --(out|per-actor|per-agent|plot|csv|early|streams) \S+", "", line))
    assert len(commands_) == n_commands  # each of its blocks was found
    missing = [c for c in commands_ if c not in flat]
    assert not missing, f"docs/{page} does not show: {missing}"
    tables = re.findall(r"<!-- table: (\S+) -->", text)  # an appendix page may show another folder's tables
    assert tables and not set(tables) - every_out, set(tables) - every_out
    figures = ["docs/" + f for f in re.findall(rf"!\[[^]]*\]\((?:\.\./)?({folder}/[^)]+\.png)\)", text)]
    assert figures and not set(figures) - every_out, set(figures) - every_out
    assert all((ROOT / f).is_file() for f in figures)


def test_ci_runs_the_readme_test_command():
    """.ci/run installs requirements-test.txt and runs the README's test command as written there."""
    readme = (ROOT / "README.md").read_text()
    command = re.search(r"^## Tests\n\n    (.+)$", readme, flags=re.M).group(1)
    install, test = command.split(" && ")
    ci = [" ".join(line.split()) for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert install == "pip install -r requirements-test.txt" and "pip install -q -r requirements-test.txt" in ci
    assert test.startswith("python -m pytest ") and test in ci
    assert ci.index(test) == len(ci) - 1  # the last step: CI's exit status is the tests'


# ---- plot.py ---------------------------------------------------------------------------------
def test_plot_writes_png_and_pdf(synthetic, tmp_path):
    for extra, base in (([], synthetic / "test_return"), (["--out", tmp_path / "fig" / "q.png", "--metric", "q_error", "--logy"],
                                                          tmp_path / "fig" / "q")):
        code, out, err = call(plot.main, synthetic, *extra)
        assert code == 0, err
        png, pdf = Path(f"{base}.png"), Path(f"{base}.pdf")
        assert out.split() == [str(png), str(pdf)]
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
        assert pdf.read_bytes()[:5] == b"%PDF-" and b"%%EOF" in pdf.read_bytes()[-32:]
    code, _, err = call(plot.main, synthetic, "--metric", "nope")
    assert code == 1 and "no column 'nope'" in err
    code, _, err = call(plot.main, synthetic, "--algos", "ppo")
    assert code == 1 and "no runs" in err


def test_plot_colours():
    s = plot.styles(["sarc", "sac", "td3", "ddpg", "sac_delayed", "sarc_alpha0.1", "sac_alpha0.1", "mine"])
    import matplotlib.colors as mc
    hue = lambda c: mc.rgb_to_hsv(mc.to_rgb(c))[0] * 360
    assert 20 < hue(s["sarc"][0]) < 30  # vermillion
    assert 160 < hue(s["sac"][0]) < 170  # bluish green
    assert 320 < hue(s["td3"][0]) < 340  # reddish purple
    assert 195 < hue(s["ddpg"][0]) < 210  # blue
    assert 35 < hue(s["sac_delayed"][0]) < 45  # orange
    assert s["sarc"][1] == "-" and s["sarc_alpha0.1"][1] == s["sac_alpha0.1"][1] != "-"
    assert "--" not in [st for _, st in s.values()]  # dashed is the authors' curves' alone
    assert abs(hue(s["sarc_alpha0.1"][0]) - hue(s["sarc"][0])) < 5  # a shade of the same red


def test_shell_scripts_parse_and_lint():
    scripts = sorted(SCRIPTS.glob("*.sh"))
    for f in scripts:
        assert subprocess.run(["bash", "-n", f]).returncode == 0, f
    if shutil.which("shellcheck"):
        r = subprocess.run(["shellcheck", "-x", *[f.relative_to(ROOT) for f in scripts]], cwd=ROOT, capture_output=True, text=True)
        assert r.returncode == 0, r.stdout



def test_table_iqm_normalises_a_pybullet_task_by_its_min_and_max(tmp_path):
    """A non-DMC task's scores are min-max normalised over all runs of the task in the table.
    SAC (100, 200, 300, 400) and SARC (500, 600, 800, 900) on HopperBulletEnv-v0: min 100, max
    900, so SAC's scores are (0, 0.125, 0.25, 0.375) and its IQM (one score cut from each end of
    four) (0.125 + 0.25) / 2 = 0.1875; SARC's (0.5, 0.625, 0.875, 1), IQM 0.75. (With (0, max)
    instead they would be 0.278 and 0.778.)"""
    sac_v, sarc_v = (100.0, 200.0, 300.0, 400.0), (500.0, 600.0, 800.0, 900.0)
    for s, (a, b) in enumerate(zip(sac_v, sarc_v)):
        write_run(tmp_path, "HopperBulletEnv-v0", "sac", s, [0.0, a])
        write_run(tmp_path, "HopperBulletEnv-v0", "sarc", s, [0.0, b])
    assert "Interquartile mean" not in run_table(tmp_path, "--stats", "--bootstrap", "200")  # one task: no aggregate
    for s, (a, b) in enumerate(zip(sac_v, sarc_v)):  # a second task the same: the IQM over both is each one's
        write_run(tmp_path, "Walker2DBulletEnv-v0", "sac", s, [0.0, a])
        write_run(tmp_path, "Walker2DBulletEnv-v0", "sarc", s, [0.0, b])
    iqm = run_table(tmp_path, "--stats", "--bootstrap", "200").split("Interquartile mean")[1]
    assert "Interquartile mean" not in run_table(tmp_path, "--stats", "--bootstrap", "200", "--metric", "q_error")
    assert "other tasks: min–max over all runs of the task in this table" in iqm
    assert md_cells(md_row(iqm, "SAC"))[1] == "0.188" and md_cells(md_row(iqm, "SARC"))[1] == "0.750"


def test_plot_marks_a_log_axis_in_its_label(synthetic, tmp_path, monkeypatch):
    labels = []
    real = matplotlib.axes.Axes.set_ylabel
    monkeypatch.setattr(matplotlib.axes.Axes, "set_ylabel", lambda self, s, *a, **k: (labels.append(s), real(self, s, *a, **k))[1])
    for extra in ([], ["--logy"]):
        code, _, err = call(plot.main, synthetic, "--metric", "q_error", "--envs", "walker-stand", *extra,
                            "--out", tmp_path / "q.png")
        assert code == 0, err
    assert labels == ["Q-error", "Q-error (log scale)"]


def test_plot_small_multiples_beyond_four_curves_a_panel(tmp_path, drawn_lines):
    """Five algorithms on one task would be five curves a panel: each gets its own panel, titled
    with the task and the algorithm, one curve each. Four stay together in one panel."""
    for exp in ("sac", "sarc", "td3", "ddpg", "sac_delayed"):
        for s in range(2):
            write_run(tmp_path / "r", "walker-stand", exp, s, [1.0 + s, 2.0])
    code, _, err = call(plot.main, tmp_path / "r", "--out", tmp_path / "f.png")
    assert code == 0, err
    titles = sorted(t for t, *_ in drawn_lines)
    assert titles == sorted(f"Walker-Stand: {lab}" for lab in ("SAC", "SARC", "TD3", "DDPG", "delayed SAC"))
    drawn_lines.clear()
    code, _, err = call(plot.main, tmp_path / "r", "--algos", "sac", "sarc", "td3", "ddpg", "--out", tmp_path / "g.png")
    assert code == 0 and {t for t, *_ in drawn_lines} == {"Walker-Stand"} and len(drawn_lines) == 4


def test_plot_band_iqr_draws_the_median(tmp_path, drawn_lines):
    """Five seeds ending at 1, 2, 3, 4 and 100 (a runaway): the median line is at 3, the mean's at 22."""
    for s, v in enumerate([1.0, 2.0, 3.0, 4.0, 100.0]):
        write_run(tmp_path / "r", "walker-stand", "sac", s, [0.0, v])
    for band, expected in (("iqr", 3.0), ("std", 22.0)):
        drawn_lines.clear()
        code, _, err = call(plot.main, tmp_path / "r", "--band", band, "--out", tmp_path / f"{band}.png")
        assert code == 0, err
        assert drawn_lines[0][4][-1] == pytest.approx(expected)


def test_table_prints_no_interval_where_no_resample_differs(tmp_path):
    """Every SARC run beats every SAC run on both tasks: P = 1 in every resample, an interval of
    width 0, which the table does not print as one."""
    for task in ("walker-stand", "cheetah-run"):
        for s in range(3):
            write_run(tmp_path, task, "sac", s, [0.0, 100.0 + s])
            write_run(tmp_path, task, "sarc", s, [0.0, 500.0 + s])
    poi = run_table(tmp_path, "--stats", "--bootstrap", "200").split("Probability of improvement")[1]
    assert md_cells(md_row(poi, "P(SARC > SAC)"))[1:] == ["1.000", "– (no resample differs)", "2"]
