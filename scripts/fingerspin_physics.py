"""fingerspin_physics.py: how often finger-spin pays a reward under uniform random actions, with
today's MuJoCo and with the capsule inertias that MuJoCo computed before release 2.1.2.

MuJoCo's changelog for 2.1.2: "Computed capsule inertias are now exact. Until this change,
capsule masses and inertias computed by the compiler's inertiafromgeom mechanism were
approximated by a cylinder, formed by the capsule's cylindrical middle section, extended on both
ends by half the capsule radius." finger.xml builds the finger and the spinner from capsules, so a
run made with an older MuJoCo (dm_control before 0.0.403778684 shipped MuJoCo 2.0) had lighter
bodies. This script rebuilds those bodies' mass, centre of mass and inertia the old way and
measures, for both, the reward of episodes of uniform random actions: what SAC and SARC see in
their first 10,000 steps (--start-steps), the only reward signal they start from on this sparse
task (reward 1 per step while the spinner turns at 15 rad/s or faster).

    python scripts/fingerspin_physics.py --episodes 200       # prints one line per model
"""
import argparse
import os
import re
import sys

os.environ.setdefault("MUJOCO_GL", "disable")  # no rendering here
import numpy as np  # noqa: E402


def old_capsule_xml(xml):
    """finger.xml with every capsule replaced by the cylinder MuJoCo < 2.1.2 used for its inertia:
    the middle section extended by half the radius at both ends."""
    def cylinder(m):
        tag = m.group(0)
        r = float(re.search(r'size="([\d.]+)', tag).group(1))
        ft = re.search(r'fromto="([^"]+)"', tag)
        if ft:
            a, b = np.array(ft.group(1).split(), float).reshape(2, 3)
            u = (b - a) / np.linalg.norm(b - a)
            a, b = a - u * r / 2, b + u * r / 2
            tag = tag.replace(ft.group(0), 'fromto="%s"' % " ".join(f"{x:.6g}" for x in (*a, *b)))
        else:
            h = float(re.search(r'size="[\d.]+ ([\d.]+)"', tag).group(1))
            tag = re.sub(r'size="[^"]+"', f'size="{r} {h + r / 2:.6g}"', tag)
        return tag.replace('type="capsule"', 'type="cylinder"')
    return re.sub(r"<geom [^>]*type=\"capsule\"[^>]*/>", cylinder, xml)


def body_inertias(model, names):
    return {n: (float(model.body(n).mass[0]), model.body(n).ipos.copy(), model.body(n).iquat.copy(),
                model.body(n).inertia.copy()) for n in names}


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
    from dm_control.suite import finger

    bodies = ["proximal", "distal", "spinner"]
    xml, assets = finger.get_model_and_assets()
    old = mujoco.MjModel.from_xml_string(old_capsule_xml(xml.decode() if isinstance(xml, bytes) else xml), assets)
    old_inertia = body_inertias(old, bodies)
    print(f"MuJoCo {mujoco.__version__}; {args.episodes} episodes of 1000 uniform random actions per model, seed {args.seed}")
    for label in ("today's capsule inertia", "MuJoCo < 2.1.2 capsule inertia"):
        env = suite.load("finger", "spin", task_kwargs={"random": args.seed})
        model = env.physics.model
        if label.startswith("MuJoCo"):
            for n, (mass, ipos, iquat, inertia) in old_inertia.items():
                i = model.name2id(n, "body")
                model.body_mass[i], model.body_ipos[i], model.body_iquat[i], model.body_inertia[i] = mass, ipos, iquat, inertia
            mujoco.mj_setConst(model.ptr, env.physics.data.ptr)  # the constants derived from the masses
        masses = ", ".join(f"{n} {model.body_mass[model.name2id(n, 'body')]:.3f} kg" for n in bodies)
        spin_i = model.body_inertia[model.name2id("spinner", "body")]
        r = random_returns(env, args.episodes, args.seed)
        print(f"{label}: {masses}; spinner inertia {np.array2string(spin_i, precision=5)}; "
              f"return per episode {r.mean():.3f} ± {r.std(ddof=1) / np.sqrt(len(r)):.3f} (s.e.), "
              f"episodes with any reward {np.mean(r > 0):.1%}")


if __name__ == "__main__":
    main()
