"""Stand-in for sarc.py / sac.py / td3.py / ddpg.py that follows their run-directory contract
(docs/design.md section 4) without training, so the sweep tooling can be tested in seconds.

Link or copy it as sarc.py, sac.py, td3.py, ddpg.py in a folder and point SARC_SCRIPTS_DIR
there: the algorithm is the name it is run under, and each name accepts the flags of the real
script (--kappa only for sarc, --alpha only for sac and sarc, ...), so a flag another script
lacks fails with exit 2 as it would for real. Each epoch sleeps --fake-sleep seconds, appends a
progress.csv row and writes checkpoint.pt; SIGTERM/SIGINT stop it at the next epoch boundary with
a checkpoint and exit 75. Every start is appended to RUN_DIR/invocations.txt ("fresh" or
"resume STEP") so tests can see what the sweep did.
"""
import argparse
import json
import os
import signal
import sys
import time

ALGO = os.path.splitext(os.path.basename(sys.argv[0]))[0]


def parse_args():
    p = argparse.ArgumentParser(prog=f"{ALGO}.py")
    a = p.add_argument
    a("--env", default="walker-walk")
    a("--seed", type=int, default=0)
    a("--total-steps", type=int, default=2_000_000)
    a("--steps-per-epoch", type=int, default=4000)
    for flag in ("--eval-episodes", "--start-steps", "--update-after", "--update-every", "--batch-size",
                 "--max-ep-len", "--checkpoint-every"):
        a(flag, type=int)
    a("--hidden-sizes", type=int, nargs="+", default=[256, 256])
    a("--logdir", default="runs")
    a("--exp-name", default=ALGO)
    a("--resume", action="store_true")
    a("--fake-sleep", type=float, default=0.0, help="seconds per epoch")
    if ALGO in ("sac", "sarc"):
        a("--alpha", type=float, default=0.2)
        a("--autotune", action="store_true")
        a("--q-push", type=float, default=0.0)
    if ALGO in ("sac", "sarc", "td3"):
        a("--policy-delay", type=int, default=2 if ALGO == "td3" else 1)
    if ALGO == "sarc":
        a("--kappa", type=float, default=2.0)
        a("--kink-grad", type=float, default=1.0)
    return p.parse_args()


def main():
    args = parse_args()
    run_dir = os.path.join(args.logdir, f"{args.env}__{args.exp_name}__s{args.seed}")
    ckpt = os.path.join(run_dir, "checkpoint.pt")
    has_run = any(os.path.exists(os.path.join(run_dir, f)) for f in ("progress.csv", "config.json", "checkpoint.pt"))
    if args.resume and not os.path.exists(ckpt):
        sys.exit(print(f"{ALGO}.py: --resume: no checkpoint in {run_dir}", file=sys.stderr) or 2)
    if not args.resume and has_run:
        sys.exit(print(f"{ALGO}.py: {run_dir} already holds a run: pass --resume", file=sys.stderr) or 2)
    os.makedirs(run_dir, exist_ok=True)
    step = json.load(open(ckpt))["step"] if args.resume else 0
    with open(os.path.join(run_dir, "invocations.txt"), "a") as f:
        f.write(f"resume {step}\n" if args.resume else "fresh\n")
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump({"algo": ALGO, "args": vars(args)}, f)
    progress = os.path.join(run_dir, "progress.csv")
    if not args.resume:
        with open(progress, "w") as f:
            f.write("epoch,step,test_return,test_return_std,q_error,time\n")

    stop = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    print(f"{ALGO}.py: {run_dir} from step {step}", flush=True)
    while step < args.total_steps:
        deadline = time.time() + args.fake_sleep
        while time.time() < deadline and not stop:
            time.sleep(0.01)
        step = min(step + args.steps_per_epoch, args.total_steps)
        ret = args.seed + step / 100 + {"sarc": 300, "sac": 200, "td3": 100}.get(ALGO, 0)
        with open(progress, "a") as f:
            f.write(f"{step // args.steps_per_epoch},{step},{ret},1.0,{1000 / step},{step / 1000}\n")
        with open(ckpt + ".tmp", "w") as f:
            json.dump({"step": step}, f)
        os.replace(ckpt + ".tmp", ckpt)
        if stop and step < args.total_steps:
            print(f"{ALGO}.py: stopped at step {step}; checkpoint written", file=sys.stderr)
            sys.exit(75)
    open(os.path.join(run_dir, "final_model.pt"), "w").write("final\n")
    print(f"{ALGO}.py: done {run_dir}")


if __name__ == "__main__":
    main()
