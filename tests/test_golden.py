"""Golden outputs: each algorithm script, run as a user would on a tiny walker-stand run, writes
exactly the progress.csv (less its wall-clock columns) recorded in tests/golden/ before the run
infrastructure moved into runlib.py. Any change to what a script computes (a loss, the polyak
update, the schedule, the seeding, the evaluation) changes these numbers.

The numbers are exact on one kind of CPU only: torch's CPU kernels round differently with the
instruction set they dispatch to, and a test episode of walker-stand amplifies the last bits. So a
golden file is kept per kind (`ALGO.CAPABILITY.csv`, CAPABILITY as torch.backends.cpu reports it,
e.g. AVX2), and `ALGO.csv` (recorded 2026-12-15, on a machine other than the AVX2 AMD EPYC one) is
used where no file for this CPU's kind exists. A CPU with AVX2 or AVX-512 runs the scripts on AVX2
kernels and on MKL's COMPATIBLE branch (AS_AVX2), so the AVX2 files are meant for all of them, Intel
or AMD (checked on AMD EPYCs only).
The AVX2 files were re-recorded 2026-12-25 with MKL_CBWR added (on an AVX-512 AMD EPYC, by code that
reproduced the earlier AVX2 files, recorded on MKL's default branch, exactly on that machine).

Re-record only for a deliberate change of the arithmetic, on each kind of CPU (it writes this
CPU's file): SARC_RECORD_GOLDEN=1 pytest tests/test_golden.py
"""
import csv
import io
import os

import pytest
import torch

from helpers import ROOT, WALL_CLOCK, run_dir, run_script

GOLDEN_DIR = os.path.join(ROOT, "tests", "golden")
# 3 epochs of 1000 steps on one thread: random actions up to step 1000, gradient steps from 500 on
# (2500 of them at the default batch of 100), one 500-step test episode per epoch.
GOLDEN_ARGS = ["--env", "walker-stand", "--seed", "3", "--total-steps", "3000", "--steps-per-epoch", "1000",
               "--start-steps", "1000", "--update-after", "500", "--eval-episodes", "1", "--max-ep-len", "500",
               "--no-eval-process", "--threads", "1"]
# A task that terminates, with a flag off its default: tests/tiny_env.py's TinyReach-v0 ends some
# episodes by reaching the origin and others at its 50-step limit, stored as done with
# --time-limit-done; each script's own non-default flag beside it. 3 epochs of 200 steps, two
# test episodes each. Recorded 2026-12-24 (AVX2 kernels, on an AVX-512 AMD EPYC).
REACH_ARGS = ["--env", "tests.tiny_env:TinyReach-v0", "--seed", "1", "--total-steps", "600", "--steps-per-epoch", "200",
              "--start-steps", "200", "--update-after", "100", "--update-every", "50", "--eval-episodes", "2",
              "--max-ep-len", "100", "--batch-size", "32", "--no-eval-process", "--threads", "1", "--time-limit-done"]
REACH_FLAGS = {"sac": ["--autotune"], "sarc": ["--kappa", "1", "--prev-update-every", "2"], "td3": ["--policy-delay", "5"],
               "ddpg": ["--act-noise", "0.2"]}


# Columns added to progress.csv after the first golden files (ALGO.csv) were recorded (statistics
# only: they change no other number, which is what the comparison below checks); the later files
# hold every column.
_LENGTHS = {"test_ep_len", "ep_return", "ep_len"}
ADDED_SINCE = {"sac": {"log_pi"} | _LENGTHS, "sarc": {"log_pi"} | _LENGTHS, "td3": _LENGTHS, "ddpg": _LENGTHS}


def progress_without_clock(path, fields=None):
    """progress.csv as text, the wall-clock columns removed (and only `fields`, if given); every
    other value as written. Returns the text and the columns the file has."""
    with open(os.path.join(path, "progress.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    have = [k for k in rows[0] if k not in WALL_CLOCK]
    out = io.StringIO()
    w = csv.DictWriter(out, fields or have, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return out.getvalue(), have


# A CPU with AVX2 or more runs the scripts on AVX2 kernels here (torch's own, MKL's and oneDNN's):
# an AVX-512 AMD EPYC then wrote exactly the AVX2 files of an AVX2-only AMD EPYC, where its own
# kernels give other last bits from the first epoch on. MKL also picks its code by CPU vendor (its
# AVX2 branch is Intel's alone); its matrix products (the networks' Linear layers) decide the last
# bits, so MKL_CBWR pins its SSE2 branch, the one Intel does not limit to its own CPUs.
AS_AVX2 = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2", "ONEDNN_MAX_CPU_ISA": "AVX2",
           "MKL_CBWR": "COMPATIBLE,STRICT"}


def capability():
    """The kind the scripts run as: AVX2 where the CPU has it (AS_AVX2), else its own."""
    own = torch.backends.cpu.get_cpu_capability()
    return "AVX2" if own in ("AVX2", "AVX512") else own


def golden_file(algo, record=False):
    """This CPU kind's golden file of algo, else the first one recorded (record: this kind's)."""
    own = os.path.join(GOLDEN_DIR, f"{algo}.{capability()}.csv")
    return own if record or os.path.exists(own) else os.path.join(GOLDEN_DIR, f"{algo}.csv")


@pytest.mark.parametrize("case", ["walker", "reach"])
@pytest.mark.parametrize("algo", ["sac", "sarc", "td3", "ddpg"])
def test_script_reproduces_its_golden_progress(algo, case, tmp_path, monkeypatch):
    if capability() == "AVX2":
        for k, v in AS_AVX2.items():
            monkeypatch.setenv(k, v)
    if case == "walker":
        run_script(f"{algo}.py", tmp_path, *GOLDEN_ARGS)
        path, name = run_dir(tmp_path, "walker-stand", algo, 3), algo
    else:
        run_script(f"{algo}.py", tmp_path, *REACH_ARGS, *REACH_FLAGS[algo])
        path, name = run_dir(tmp_path, "tests.tiny_env:TinyReach-v0", algo, 1), f"{algo}.reach"
    record = os.environ.get("SARC_RECORD_GOLDEN") == "1"
    golden = golden_file(name, record)
    if record:
        with open(golden, "w") as f:
            f.write(progress_without_clock(path)[0])
    if not os.path.exists(golden):
        pytest.skip(f"no golden file {os.path.basename(golden)} for this kind of CPU ({capability()})")
    with open(golden) as f:
        expected = f.read()
    golden_fields = expected.splitlines()[0].split(",")
    got, have = progress_without_clock(path, golden_fields)
    first = os.path.basename(golden) == f"{algo}.csv"  # the columns added since apply to it alone
    added = ADDED_SINCE[algo] if first else set()
    assert set(have) - set(golden_fields) == added
    assert got.count("\n") == 4  # header and 3 epochs
    assert got == expected, f"{algo}.py no longer reproduces {golden}:\n--- golden\n{expected}--- now\n{got}"
