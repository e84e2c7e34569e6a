"""kill -9 at any moment of a run, then follow the rule (rerun the same command with --resume,
README "Long runs and resuming") and, where that stops with a message, the step the message names,
until the run ends: every outcome must be the uninterrupted run's
progress.csv and final weights, bit for bit.

    python tests/kill_anywhere.py --n 20            # 20 moments over a run's life, then a summary
    python tests/kill_anywhere.py --n 20 --script td3.py

The moments: the targeted windows first (inside a checkpoint write, while the evaluation child
evaluates, inside the write of final_model.pt), then the rest spread evenly over the reference
run's wall time. The windows are made wide on purpose: the killed run starts through this file
(`--child`), which makes torch.save write its bytes in slow chunks and leaves a mark when a write
begins and when an evaluation is handed to the child, so the kill lands inside by construction,
not by luck. The resumed runs are plain runs of the script. tests/test_resume.py runs one moment
of each window.
"""
import argparse
import io
import os
import runpy
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = "Pendulum-v1"
# 3 epochs, a checkpoint each, 3 test episodes an epoch evaluated in the child process (the default)
ARGS = ["--env", ENV, "--total-steps", "600", "--steps-per-epoch", "200", "--start-steps", "100",
        "--update-after", "100", "--update-every", "50", "--eval-episodes", "3", "--batch-size", "16",
        "--hidden-sizes", "32", "32", "--checkpoint-every", "200"]
WALL_CLOCK = ("SPS", "time")
CHUNKS, CHUNK_DELAY = 20, 0.02  # a slow write: 20 chunks 20 ms apart (0.4 s inside the file)
MAX_RESUMES = 3  # following the rule more often than this is going in a circle


# ---- the killed run: the script with marks and a slow writer (--child) ------------------------
def mark(marks, what):
    n = len(os.listdir(marks))
    open(os.path.join(marks, f"{n:04d}-{what}"), "w").close()


def child(marks, script, argv):
    import torch
    sys.path.insert(0, ROOT)
    import runlib
    real_save = torch.save

    def slow_save(obj, f, *a, **k):
        buf = io.BytesIO()
        real_save(obj, buf, *a, **k)
        data = buf.getvalue()
        mark(marks, "write-" + os.path.basename(getattr(f, "name", "file")))
        step = max(1, len(data) // CHUNKS)
        for i in range(0, len(data), step):
            f.write(data[i:i + step])
            f.flush()
            time.sleep(CHUNK_DELAY)
    torch.save = slow_save
    real_submit = runlib.Evaluator.submit

    def submit(self, agent, row, *rest):
        done = real_submit(self, agent, row, *rest)
        mark(marks, f"eval-{row['step']}")  # the snapshot is with the child, which is evaluating it
        return done
    runlib.Evaluator.submit = submit
    sys.argv = [script, *argv]
    runpy.run_path(os.path.join(ROOT, script), run_name="__main__")


# ---- the harness --------------------------------------------------------------------------------
def command(script, logdir, *extra):
    return [sys.executable, os.path.join(ROOT, script), "--logdir", logdir, *ARGS, *extra]


def final_weights(run_dir):
    """{name: tensor} of the run's final_model.pt (actor and critics)."""
    sys.path.insert(0, ROOT)
    import runlib
    state = runlib.safe_load(os.path.join(run_dir, "final_model.pt"))
    return {f"{m}.{k}": v for m in ("actor", "qf") for k, v in state[m].items()}


def same_weights(a, b):
    import torch
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def outcome(run_dir):
    """(progress.csv rows without wall-clock columns, {name: final weight tensor})."""
    import csv
    with open(os.path.join(run_dir, "progress.csv"), newline="") as f:
        rows = [{k: v for k, v in r.items() if k not in WALL_CLOCK} for r in csv.DictReader(f)]
    return rows, final_weights(run_dir)


def same(a, b):
    return a[0] == b[0] and same_weights(a[1], b[1])


def reference(script, work):
    logdir = os.path.join(work, "reference")
    t0 = time.time()
    subprocess.run(command(script, logdir), cwd=ROOT, check=True, capture_output=True)
    return outcome(os.path.join(logdir, f"{ENV}__{script[:-3]}__s0")), time.time() - t0


def kill_and_recover(script, work, i, moment):
    """Start the run, kill -9 its trainer at the moment, then follow the rule. Returns a dict:
    where the kill landed, the commands that followed, the run directory."""
    logdir, marks = os.path.join(work, f"m{i:02d}"), os.path.join(work, f"marks{i:02d}")
    os.makedirs(marks)
    run_dir = os.path.join(logdir, f"{ENV}__{script[:-3]}__s0")
    cmd = [sys.executable, os.path.abspath(__file__), "--child", marks, script, "--logdir", logdir, *ARGS]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kind, arg = moment
    t0, landed = time.time(), None
    while proc.poll() is None:
        seen = sorted(os.listdir(marks))
        if kind == "time" and time.time() - t0 >= arg:
            landed = f"at {arg:.1f} s"
        elif kind != "time":
            hits = [m for m in seen if m.split("-", 1)[1].startswith(kind)]
            if len(hits) >= arg:
                landed = hits[arg - 1].split("-", 1)[1]
        if landed:
            rows_before = _rows(run_dir)
            proc.kill()
            break
        time.sleep(0.002)
    _, err = proc.communicate(timeout=120)  # EOF once the evaluation child has exited too
    if landed is None:
        landed = "after the run ended"
        rows_before = _rows(run_dir)
    if "Traceback" in err and proc.returncode != -9:
        raise AssertionError(err)
    if landed.startswith("eval-"):  # in the evaluation's window if that epoch's row was not yet written
        step = landed.split("-")[1]
        landed += f" (its row {'already' if step in rows_before.split() else 'not yet'} in progress.csv)"
    followed, extra = [], ["--resume"]  # the README's rule; then what each message says
    for _ in range(MAX_RESUMES):
        p = subprocess.run(command(script, logdir, *extra), cwd=ROOT, capture_output=True, text=True)
        message = next((line for line in p.stderr.splitlines() if line.startswith(f"{script}: ")), "")
        followed.append((" ".join(extra) or "no flag", p.returncode, message))
        if p.returncode == 0:
            break
        # the run's own message names the next step
        extra = [] if "without --resume" in message else ["--resume"] if "--resume" in message else None
        if extra is None or any(f[0] == (" ".join(extra) or "no flag") and f[2] == message for f in followed):
            break  # no next step, or one already taken that led back here: a circle
    return {"landed": landed, "followed": followed, "run_dir": run_dir}


def _rows(run_dir):
    path = os.path.join(run_dir, "progress.csv")
    if not os.path.exists(path):
        return ""
    with open(path) as f:
        return "".join(line.split(",")[1] + "\n" for line in f.readlines()[1:])


def moments(n, wall):
    """The targeted windows first (checkpoint writes 1 and 2, evaluations 1 and 2, the final
    model), then moments spread evenly over the run's wall time."""
    targeted = [("write-checkpoint", 1), ("eval", 1), ("write-final_model", 1), ("write-checkpoint", 2),
                ("eval", 2)][:n]
    rest = n - len(targeted)
    return targeted + [("time", wall * (k + 0.5) / rest) for k in range(rest)]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=20, help="moments to kill at")
    p.add_argument("--script", default="sac.py", choices=["sac.py", "sarc.py", "td3.py", "ddpg.py"])
    args = p.parse_args(argv)
    work = tempfile.mkdtemp(prefix="kill_anywhere.")
    try:
        ref, wall = reference(args.script, work)
        print(f"reference run: {wall:.1f} s; {args.n} moments")
        ok = 0
        for i, m in enumerate(moments(args.n, wall)):
            r = kill_and_recover(args.script, work, i, m)
            good = r["followed"][-1][1] == 0 and same(outcome(r["run_dir"]), ref)
            ok += good
            steps = "; ".join(f"{how} → exit {c}" + (f" ({msg})" if msg else "") for how, c, msg in r["followed"])
            print(f"{i + 1:2d}. killed {r['landed']}: {steps} → {'identical' if good else 'DIFFERENT'}", flush=True)
        print(f"{ok} of {args.n} identical to the uninterrupted run")
        return 0 if ok == args.n else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], sys.argv[3], sys.argv[4:])
    else:
        sys.exit(main())
