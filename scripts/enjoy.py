"""Watch a trained agent: run deterministic episodes of a run's actor, print each return, and with
--video write them as one MP4.

    python scripts/enjoy.py runs/walker-stand__sarc__s0                    # 1 episode, its return
    python scripts/enjoy.py runs/walker-stand__sarc__s0 --episodes 3 --video walker.mp4
    python scripts/enjoy.py runs/walker-stand__sarc__s0 --checkpoint       # a run still going
    python scripts/enjoy.py runs/reacher-hard__sarc__s0 --seed 777 --episodes 30   # actors on one set of episodes

The actor is rebuilt from the run's config.json (sarc.py, sac.py, td3.py or ddpg.py) and loaded
from final_model.pt, from the latest checkpoint (--checkpoint) or from --model FILE. Model files
are loaded with torch.load(weights_only=True), so a file from someone else cannot run code.
Rendering is slow on a CPU: a 1000-step walker-stand episode took 132 s with --video, 8.5 s without
(2-core CI machine, two training runs beside it).
Exit status: 0, or 2 with one line for bad input (no run there, a file that is not a model of
these scripts, an env that cannot render here).
"""
import argparse
import importlib
import json
import os
import statistics
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import envs  # noqa: E402
import runlib  # noqa: E402

ALGOS = ("sarc", "sac", "td3", "ddpg")


def load_weights(args):
    """(actor state dict, critic state dict, where they came from)."""
    if args.model:
        path = args.model
    elif args.checkpoint:
        state, name, problems = runlib.latest_checkpoint(args.run_dir)
        if state is None:
            raise runlib.RunError(f"no usable checkpoint in {args.run_dir}" + (f" ({'; '.join(problems)})" if problems
                                                                                else ""))
        return state["agent"]["actor"], state["agent"]["qf"], f"{name} (step {state['t']})"
    else:
        path = os.path.join(args.run_dir, "final_model.pt")
        if not os.path.exists(path):
            raise runlib.RunError(f"{args.run_dir} has no final_model.pt (still running? --checkpoint uses its "
                                  "latest checkpoint)")
    if not os.path.isfile(path):
        raise runlib.RunError(f"no file {path}")
    try:
        model = runlib.safe_load(path)
        nets = model.get("agent", model)  # a checkpoint keeps them under "agent"
        actor, qf = nets["actor"], nets["qf"]
    except Exception as e:
        raise runlib.RunError(f"{path} is not a model of these scripts ({type(e).__name__}: {str(e)[:120]})")
    return actor, qf, path


def make_agent(config, env):
    """The run's Agent (its algorithm file, its flags) on the CPU, for env's spaces."""
    if config.get("algo") not in ALGOS:
        raise runlib.RunError(f"config.json names algorithm {config.get('algo')!r}, not one of {', '.join(ALGOS)}")
    module = importlib.import_module(config["algo"])
    flags = vars(module.parse_args([]))
    flags.update({k: v for k, v in config["args"].items() if k in flags}, compile=False, cudagraphs=False)
    space = env.action_space
    import torch
    return module.Agent(env.observation_space.shape[0], space.shape[0], space.low, space.high,
                        argparse.Namespace(**flags), torch.device("cpu"))


def main(argv=None):
    p = runlib.Parser(__doc__)
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (holds config.json)")
    p.add_argument("--episodes", type=runlib.pos_int, default=1, help="deterministic episodes to run")
    p.add_argument("--video", metavar="OUT.mp4", help="write every episode's frames, one after another, to this MP4")
    p.add_argument("--checkpoint", action="store_true", help="the latest checkpoint.pt instead of final_model.pt")
    p.add_argument("--model", metavar="FILE", help="weights from this file (a final_model.pt or checkpoint.pt)")
    p.add_argument("--seed", type=runlib.nonneg_int, help="seed of the episodes (default: the run's test-env seed, "
                   "its --seed + 10000, or its --env-seed)")
    args = p.parse_args(argv)
    try:
        config_path = os.path.join(args.run_dir, "config.json")
        if not os.path.isfile(config_path):
            raise runlib.RunError(f"no run in {args.run_dir} (no config.json)")
        with open(config_path) as f:
            config = json.load(f)
        actor, qf, source = load_weights(args)
        run_args = config["args"]
        try:
            test_seed = runlib.env_seeds(run_args["seed"], run_args.get("env_seed"))[1]
            env = envs.make_env(run_args["env"], test_seed if args.seed is None else args.seed,
                                render_mode="rgb_array" if args.video else None)
        except (envs.UnknownEnvError, envs.RenderError) as e:
            raise runlib.RunError(str(e))
        agent = make_agent(config, env)
        try:
            agent.actor.load_state_dict(actor)
            agent.qf.load_state_dict(qf)
        except (RuntimeError, KeyError) as e:
            raise runlib.RunError(f"{source} does not fit the run's networks ({str(e).splitlines()[0][:160]})")
        print(f"{config['algo']}.py on {run_args['env']}, weights from {source}")
        frames = [] if args.video else None
        returns = []
        for i in range(args.episodes):
            o, _ = env.reset()
            ep_ret, ep_len, done = 0.0, 0, False
            while not done:
                o, r, term, trunc, _ = env.step(agent.act(o, deterministic=True))
                ep_ret, ep_len = ep_ret + float(r), ep_len + 1
                done = term or trunc or ep_len == run_args["max_ep_len"]
                if frames is not None:
                    frames.append(env.render())
            print(f"episode {i + 1}: return {ep_ret:.1f}, length {ep_len}", flush=True)
            returns.append(ep_ret)
        if len(returns) > 1:
            print(f"mean return over {len(returns)} episodes: {statistics.mean(returns):.1f} "
                  f"(std {statistics.stdev(returns):.1f})")
        if frames is not None:
            try:
                runlib.write_video(args.video, frames, envs.frames_per_second(env))
            except OSError as e:
                raise runlib.RunError(f"could not write {args.video} ({e.strerror or e})", 1)
            print(f"video: {args.video} ({len(frames)} frames)")
    except runlib.RunError as e:
        print(f"enjoy.py: {e}", file=sys.stderr)
        sys.exit(e.code)


if __name__ == "__main__":
    main()
