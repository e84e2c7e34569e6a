"""envs.make_env: shapes and dtypes, episode ends, seeding, the paper's tasks, clear errors."""
import os
import subprocess
import sys

import numpy as np
import pytest

import envs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_DMC = ["walker-stand", "walker-walk", "finger-spin", "cheetah-run", "reacher-easy", "reacher-hard"]
PAPER_BULLET = ["AntBulletEnv-v0", "HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0",
                "ReacherBulletEnv-v0", "Walker2DBulletEnv-v0"]


def rollout(env, seed, n, action_seed=0):
    """First observation and the observations and rewards of n steps under fixed random actions."""
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out, rews = [obs], []
    for _ in range(n):
        a = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        rews.append(r)
        if term or trunc:
            break
    return np.stack(out), np.array(rews)


def test_walker_walk_spaces_and_time_limit():
    env = envs.make_env("walker-walk", seed=0)
    assert env.observation_space.shape == (24,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (6,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (24,) and obs.dtype == np.float32
    steps, term, trunc = 0, False, False
    while not (term or trunc):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        steps += 1
        assert obs.dtype == np.float32
    assert (steps, term, trunc) == (1000, False, True)


def test_dmc_flatten_order_is_alphabetical_keys():
    """Documented order: height, orientations, velocity for walker."""
    env = envs.make_env("walker-stand", seed=3)
    obs, _ = env.reset(seed=3)
    physics = env.unwrapped._env.physics
    assert obs[0] == pytest.approx(physics.torso_height(), abs=1e-6)
    np.testing.assert_allclose(obs[1:15], physics.orientations(), atol=1e-6)
    np.testing.assert_allclose(obs[15:], physics.velocity(), atol=1e-5)


def test_bullet_hopper_terminates_under_random_actions():
    env = envs.make_env("HopperBulletEnv-v0", seed=0)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32
    for t in range(1, 1001):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            break
    assert term and not trunc and t < 1000


@pytest.mark.parametrize("env_id", PAPER_DMC + PAPER_BULLET + ["Pendulum-v1"])
def test_paper_tasks_construct_and_step(env_id):
    env = envs.make_env(env_id, seed=1)
    obs, _ = env.reset(seed=1)
    assert obs.ndim == 1 and obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    assert env.action_space.dtype == np.float32
    obs, r, term, trunc, _ = env.step(env.action_space.sample())
    assert obs.dtype == np.float32 and np.isfinite(obs).all() and np.isfinite(r)
    env.close()


@pytest.mark.parametrize("env_id", ["walker-walk", "HopperBulletEnv-v0", "Pendulum-v1"])
def test_reset_seed_reproducible(env_id):
    a_obs, a_rew = rollout(envs.make_env(env_id, seed=0), seed=7, n=50)
    b_obs, b_rew = rollout(envs.make_env(env_id, seed=5), seed=7, n=50)  # construction seed irrelevant
    np.testing.assert_array_equal(a_obs, b_obs)
    np.testing.assert_array_equal(a_rew, b_rew)
    c_obs, _ = rollout(envs.make_env(env_id, seed=0), seed=8, n=50)
    assert not np.array_equal(a_obs[0], c_obs[0])


def test_make_env_seed_seeds_next_reset_and_action_space():
    a, b = envs.make_env("walker-walk", seed=11), envs.make_env("walker-walk", seed=11)
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])
    np.testing.assert_array_equal(a.action_space.sample(), b.action_space.sample())
    c = envs.make_env("walker-walk", seed=12)
    assert not np.array_equal(a.reset()[0], c.reset()[0])


def test_unknown_id_message_lists_close_matches_and_families():
    with pytest.raises(envs.UnknownEnvError) as e:
        envs.make_env("walkr-walk", seed=0)
    msg = str(e.value)
    assert "'walkr-walk'" in msg and "walker-walk" in msg
    assert "DeepMind Control" in msg and "PyBullet" in msg and "gymnasium" in msg
    with pytest.raises(envs.UnknownEnvError, match="HopperBulletEnv-v0"):
        envs.make_env("HopperBullet-v0", seed=0)


def test_discrete_action_env_refused():
    with pytest.raises(envs.UnknownEnvError, match="Discrete action space"):
        envs.make_env("CartPole-v1", seed=0)


def run_envs_py(*args):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    return subprocess.run([sys.executable, "envs.py", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def test_cli_demo_headless_no_warnings():
    p = run_envs_py("walker-walk")
    assert p.returncode == 0, p.stderr
    assert "length 1000" in p.stdout and "truncated" in p.stdout and "(24,)" in p.stdout
    assert p.stderr == "", p.stderr  # no GLFW/X11 or dtype warnings
    p = run_envs_py("HopperBulletEnv-v0")
    assert p.returncode == 0 and "argv" not in p.stdout and "pybullet build" not in p.stdout
    assert p.stdout.startswith("HopperBulletEnv-v0:")


def test_cli_lists_names_and_rejects_unknown():
    p = run_envs_py()
    assert p.returncode == 0 and "walker-walk" in p.stdout and "ball_in_cup-catch" in p.stdout
    assert "AntBulletEnv-v0" in p.stdout
    p = run_envs_py("no-such-task")
    assert p.returncode == 1 and "Traceback" not in p.stderr and "unknown environment" in p.stderr


# --- domain-task-legacyinertia: MuJoCo < 2.1.2's capsule inertia ------------------------------
def test_legacy_capsule_model_gives_the_extended_cylinders():
    """Each capsule becomes the cylinder of its middle section extended by r/2 at both ends; MuJoCo
    then gives that cylinder's mass, rho * pi * r^2 * (2h + r), and its centre."""
    import math
    import mujoco
    xml = """<mujoco><worldbody>
      <body name="a"><joint type="hinge"/><geom type="capsule" size=".04 .09" pos=".02 0 0"/></body>
      <body name="b"><joint type="hinge"/><geom type="capsule" size=".03" fromto="0 0 0 0 0 -.17"/></body>
    </worldbody></mujoco>"""
    old = envs.legacy_capsule_model(xml)
    new = mujoco.MjModel.from_xml_string(xml)
    assert list(old.geom_type) == [mujoco.mjtGeom.mjGEOM_CYLINDER] * 2
    rho = 1000.0  # MuJoCo's default geom density
    assert old.body("a").mass[0] == pytest.approx(rho * math.pi * 0.04**2 * (2 * 0.09 + 0.04), rel=1e-9)
    assert old.body("b").mass[0] == pytest.approx(rho * math.pi * 0.03**2 * (0.17 + 0.03), rel=1e-9)
    np.testing.assert_allclose(old.body("b").ipos, [0, 0, -0.085], atol=1e-12)  # symmetric extension
    assert new.body("a").mass[0] == pytest.approx(rho * math.pi * (0.04**2 * 0.18 + 4 / 3 * 0.04**3), rel=1e-9)


def test_finger_spin_legacyinertia_is_finger_spin_with_lighter_capsules():
    import math
    import mujoco
    spinner_decoration = 1000 * math.pi * 0.02**2 * 0.09  # a cylinder either way
    expect = {"finger-spin": 2 * 1000 * math.pi * (0.04**2 * 0.18 + 4 / 3 * 0.04**3) + spinner_decoration,
              "finger-spin-legacyinertia": 2 * 1000 * math.pi * 0.04**2 * 0.22 + spinner_decoration}
    spaces = {}
    for env_id, mass in expect.items():
        env = envs.make_env(env_id, seed=0)
        physics = env.unwrapped._env.physics
        assert physics.model.body_mass[physics.model.name2id("spinner", "body")] == pytest.approx(mass, rel=1e-9)
        assert mujoco.mjtGeom.mjGEOM_CAPSULE in set(physics.model.geom_type)  # what collides is unchanged
        spaces[env_id] = (env.observation_space, env.action_space)
        o, r, *_ = env.step(env.action_space.sample())
        assert o.shape == (9,) and r in (0.0, 1.0)
        env.close()
    assert spaces["finger-spin"] == spaces["finger-spin-legacyinertia"]


def test_legacy_cheetah_keeps_its_total_mass_of_14():
    """cheetah.xml scales its masses to settotalmass="14" (deprecated in today's MuJoCo, which warns
    of it, but still applied): the old inertia moves mass between the bodies, not in or out."""
    bodies = {}
    for env_id in ("cheetah-run", "cheetah-run-legacyinertia"):
        env = envs.make_env(env_id, seed=0)
        model = env.unwrapped._env.physics.model
        assert model.body_mass.sum() == pytest.approx(14.0, rel=1e-9)
        bodies[env_id] = model.body_mass.copy()
        env.close()
    assert not np.allclose(bodies["cheetah-run"], bodies["cheetah-run-legacyinertia"], rtol=1e-3)


@pytest.mark.parametrize("task", ["walker-stand", "walker-walk", "finger-spin", "cheetah-run", "reacher-easy",
                                  "reacher-hard"])
def test_every_table1_task_builds_on_the_old_inertia(task):
    """Each of the paper's six DMC tasks has a -legacyinertia twin with the same spaces and other
    body inertias (every one of them has capsules), which steps."""
    made = {}
    for env_id in (task, task + envs.LEGACY_INERTIA):
        env = envs.make_env(env_id, seed=0)
        model = env.unwrapped._env.physics.model
        made[env_id] = (env.observation_space, env.action_space, model.body_inertia.copy())
        o, _ = env.reset(seed=0)
        o, r, *_ = env.step(env.action_space.sample())
        assert o.shape == env.observation_space.shape and np.isfinite(r)
        env.close()
    (obs, act, new), (obs_old, act_old, old) = made.values()
    assert (obs, act) == (obs_old, act_old)
    assert not np.allclose(new, old, rtol=1e-3)
