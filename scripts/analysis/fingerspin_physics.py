"""fingerspin_physics.py: how often finger-spin pays a reward under uniform random actions, with
today's MuJoCo and with the capsule inertias that MuJoCo computed before release 2.1.2.

MuJoCo's changelog for 2.1.2: "Computed capsule inertias are now exact. Until this change,
capsule masses and inertias computed by the compiler's inertiafromgeom mechanism were
approximated by a cylinder, formed by the capsule's cylindrical middle section, extended on both
ends by half the capsule radius." finger.xml builds the finger and the spinner from capsules, so a
run made with an older MuJoCo (dm_control before 0.0.403778684 shipped MuJoCo 2.0) had lighter
bodies. This script measures, for today's bodies and for those rebuilt the old way (envs.py:
finger-spin and finger-spin-legacyinertia), the reward of episodes of uniform random actions:
what SAC and SARC see in their first 10,000 steps (--start-steps), the only reward signal they
start from on this sparse task (reward 1 per step while the spinner turns at 15 rad/s or faster).

    python scripts/analysis/fingerspin_physics.py --episodes 200       # prints one line per model
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))  # the repository
import numpy as np  # noqa: E402

import envs  # noqa: E402  (sets MUJOCO_GL before dm_control is imported)


def random_returns(env, episodes, seed):
    rng = np.random.default_rng(seed)
    spec = env.action_spec()
    out = []
    for _ in range(episodes):
        ts, ret = env.reset(), 0.0
        while not ts.last():
            ts = env.step(rng.uniform(spec.minimum, spec.maximum))
            ret += ts.reward
        out.append(ret)
    return np.array(out)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=200, help="random-action episodes per model (1000 steps each)")
    p.add_argument("--seed", type=int, default=0, help="seeds the task's initial states and the actions")
    args = p.parse_args(argv)
    if args.episodes < 1:
        sys.exit("fingerspin_physics.py: --episodes must be at least 1")
    import mujoco
    from dm_control import suite

    bodies = ["proximal", "distal", "spinner"]
    print(f"MuJoCo {mujoco.__version__}; {args.episodes} episodes of 1000 uniform random actions per model, seed {args.seed}")
    for label in ("finger-spin (today's capsule inertia)", "finger-spin-legacyinertia (MuJoCo < 2.1.2's)"):
        env = suite.load("finger", "spin", task_kwargs={"random": args.seed})
        if "legacy" in label:
            envs.set_legacy_capsule_inertia(env.physics, "finger")
        model = env.physics.model
        masses = ", ".join(f"{n} {model.body_mass[model.name2id(n, 'body')]:.3f} kg" for n in bodies)
        spin_i = model.body_inertia[model.name2id("spinner", "body")]
        r = random_returns(env, args.episodes, args.seed)
        print(f"{label}: {masses}; spinner inertia {np.array2string(spin_i, precision=5)}; "
              f"return per episode {r.mean():.3f} ± {r.std(ddof=1) / np.sqrt(len(r)):.3f} (s.e.), "
              f"episodes with any reward {np.mean(r > 0):.1%}")


if __name__ == "__main__":
    main()
