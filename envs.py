"""Environments for the SARC experiments behind one function, `make_env(env_id, seed)`.

Three families, all returned as a `gymnasium.Env` with a flat float32 observation vector and a
float32 `Box` action space:

* DeepMind Control Suite tasks, named `domain-task` (`walker-walk`, `ball_in_cup-catch`, ...:
  every task in `dm_control.suite.ALL_TASKS`). They go through shimmy's maintained adapter
  (`DmControlCompatibilityV0`), which seeds the task's random state on `reset(seed=...)` and maps
  dm_env's last step to `truncated=True` (discount > 0, the 1000-step time limit) or
  `terminated=True` (discount 0). The observation dict is flattened by concatenating its entries
  in the order of the adapter's Dict space, i.e. alphabetical by key (walker: height,
  orientations, velocity).
  `domain-task-legacyinertia` (e.g. `finger-spin-legacyinertia`) is the same task with every
  body's mass, centre of mass and inertia as MuJoCo computed them before release 2.1.2, which
  approximated each capsule by a cylinder (its middle section extended by half the radius at both
  ends; exact since). dm_control shipped MuJoCo 2.0 until release 0.0.403778684, so older runs
  (such as, perhaps, the paper's) simulated these bodies; docs/results.md section 5.
* PyBullet tasks by gymnasium id (`AntBulletEnv-v0`, `HopperBulletEnv-v0`, ...), registered by
  the pybullet-envs-gymnasium package, terminations kept.
* Any other registered gymnasium id with a Box action space (`Pendulum-v1`, ...), or, as in
  `gymnasium.make`, `module:EnvName-v0`: the module is imported (it registers the id), then the id
  is made (your own task, without editing this file).

`python envs.py` lists the known names; `python envs.py walker-walk` runs one random episode.
"""
import contextlib
import ctypes
import ctypes.util
import difflib
import importlib
import os
import sys
import warnings

# dm_control picks an OpenGL backend when it is imported; without a display the default (GLFW)
# prints X11 warnings. Use EGL (headless; renders videos without a display) where it exists, else
# no renderer. A user's own MUJOCO_GL wins.
os.environ.setdefault("MUJOCO_GL", "egl" if ctypes.util.find_library("EGL") else "disable")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

FAMILIES = ("DeepMind Control Suite 'domain-task' (e.g. walker-walk; 'domain-task-legacyinertia': MuJoCo < 2.1.2's capsule inertia)",
            "PyBullet gymnasium ids (e.g. HopperBulletEnv-v0)",
            "other registered gymnasium ids with a Box action space (e.g. Pendulum-v1), or 'module:EnvName-v0' "
            "(the module imported first, as gymnasium.make does)")


class UnknownEnvError(ValueError):
    """Raised for an id no family knows, or for an env this code cannot train on."""


class RenderError(ValueError):
    """Raised when an env is asked for frames it cannot render here."""


# Video frames: DMC tasks from camera 0 at this size (height, width); PyBullet asked for the same.
FRAME_SIZE = (480, 640)


@contextlib.contextmanager
def _quiet_stdout():
    """Send C-level prints (PyBullet's build banner and 'argv[0]=') to /dev/null.

    They are written by printf straight to file descriptor 1, so redirecting sys.stdout is not
    enough; the descriptor itself is swapped for the duration of the block."""
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        libc.fflush(None)  # C stdio buffers a pipe's output: flush it while it still goes nowhere
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _register_pybullet():
    with _quiet_stdout():
        import pybullet_envs_gymnasium  # noqa: F401  (registers the *BulletEnv-v0 ids)


def dmc_tasks():
    """All DeepMind Control Suite tasks as 'domain-task' names."""
    from dm_control import suite
    return [f"{domain}-{task}" for domain, task in suite.ALL_TASKS]


# DMC tasks with MuJoCo < 2.1.2's capsule inertia: "<domain>-<task>" + LEGACY_INERTIA.
LEGACY_INERTIA = "-legacyinertia"


def legacy_capsule_model(xml, assets=None):
    """Compile an MJCF text with every capsule replaced by the cylinder MuJoCo < 2.1.2 used for its
    inertia: the middle section extended by half the radius at both ends (MuJoCo 2.1.2 changelog).
    Only the bodies' inertia of the result is meant to be used."""
    import mujoco
    spec = mujoco.MjSpec.from_string(xml.decode() if isinstance(xml, bytes) else xml, assets or {})
    for g in spec.geoms:  # with their default classes applied
        if g.type != mujoco.mjtGeom.mjGEOM_CAPSULE:
            continue
        r = g.size[0]
        if np.isnan(g.fromto[0]):  # centred at pos, half-length size[1]
            g.size = [r, g.size[1] + r / 2, 0]
        else:
            a, b = np.array(g.fromto[:3]), np.array(g.fromto[3:])
            u = (b - a) / np.linalg.norm(b - a)
            g.fromto = [*(a - u * r / 2), *(b + u * r / 2)]
        g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    with warnings.catch_warnings():  # cheetah's settotalmass: dm_control's own load has just warned of it
        warnings.filterwarnings("ignore", message=".*settotalmass.*is deprecated")
        return spec.compile()


def set_legacy_capsule_inertia(physics, domain):
    """Give every body of a loaded DMC `domain` the mass, centre and inertia of its MuJoCo < 2.1.2
    compilation; the geometry that collides is unchanged."""
    import mujoco
    from dm_control import suite
    try:
        xml, assets = getattr(suite, domain).get_model_and_assets()
    except (AttributeError, TypeError):  # e.g. swimmer, lqr, manipulator: built per task
        raise UnknownEnvError(f"{domain}{LEGACY_INERTIA}: {domain} has no single default model to compute "
                              "legacy inertia from") from None
    old = legacy_capsule_model(xml, assets)
    model = physics.model
    if old.nbody != model.nbody:
        raise UnknownEnvError(f"{domain}{LEGACY_INERTIA}: this task builds a model other than {domain}'s default "
                              "one, which legacy inertia is computed from")
    for field in ("body_mass", "body_ipos", "body_iquat", "body_inertia"):
        getattr(model, field)[:] = getattr(old, field)
    mujoco.mj_setConst(model.ptr, physics.data.ptr)  # the constants derived from the masses


def pybullet_tasks():
    _register_pybullet()
    return sorted(k for k in gym.registry if "Bullet" in k and "/" not in k)


def known_names():
    """Every id make_env accepts by name (the gymnasium registry includes its own ids)."""
    _register_pybullet()
    gym_ids = [k for k in gym.registry if not k.startswith("dm_control/")]
    return dmc_tasks() + sorted(gym_ids)


class _Float32Action(gym.ActionWrapper):
    """Expose a float32 action Box; hand the env actions in its own dtype."""

    def __init__(self, env):
        super().__init__(env)
        space = env.action_space
        self._dtype = space.dtype
        self.action_space = gym.spaces.Box(space.low.astype(np.float32),
                                           space.high.astype(np.float32), dtype=np.float32)

    def action(self, action):
        return np.asarray(action, dtype=self._dtype)


def _unknown(env_id):
    names = known_names()
    close = difflib.get_close_matches(env_id, names, n=5, cutoff=0.5)
    hint = f" Closest names: {', '.join(close)}." if close else ""
    return UnknownEnvError(f"unknown environment {env_id!r}.{hint} Accepted: {'; '.join(FAMILIES)}."
                           " `python envs.py` lists every name.")


def _import_registering_module(env_id):
    """'module:EnvName-v0' as gymnasium.make reads it: import the module (which registers the id),
    return the id. A module that cannot be imported, or registers no such id, is an UnknownEnvError
    naming which. Python looks for the module on sys.path: the folder of the script run, then PYTHONPATH."""
    module, name = env_id.split(":", 1)
    try:
        importlib.import_module(module)
    except Exception as e:  # ImportError, or whatever the module's own code raised: one line either way
        what = (str(e).strip().splitlines() or [""])[0]
        raise UnknownEnvError(f"--env {env_id}: cannot import module {module!r} ({type(e).__name__}: {what}); "
                              "Python must find it in the scripts' folder or on PYTHONPATH") from None
    if name not in gym.registry:
        close = difflib.get_close_matches(name, list(gym.registry), n=5, cutoff=0.5)
        hint = f" Closest registered ids: {', '.join(close)}." if close else ""
        raise UnknownEnvError(f"--env {env_id}: module {module!r} was imported, but no environment {name!r} is "
                              f"registered.{hint}")
    return name


def make_env(env_id, seed=None, render_mode=None):
    """Create `env_id` with float32 flat observations and a float32 action Box, seeded with `seed`.

    The env is reset once with `seed` (this also seeds its action space), so the next
    `reset()` without a seed continues that seeded stream; `reset(seed=s)` is reproducible.
    render_mode "rgb_array": `env.render()` returns the current frame, HxWx3 uint8 (DMC: camera 0,
    FRAME_SIZE; headless through EGL). Rendering does not change what the env computes."""
    if render_mode not in (None, "rgb_array"):
        raise RenderError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
    if ":" in env_id:
        env_id = _import_registering_module(env_id)
    if "Bullet" in env_id:
        _register_pybullet()
    if env_id in gym.registry:
        with _quiet_stdout():
            env = gym.make(env_id) if render_mode is None else _make_rendering(env_id)
    elif env_id.removesuffix(LEGACY_INERTIA) in dmc_tasks():
        from dm_control import suite
        from shimmy.dm_control_compatibility import DmControlCompatibilityV0
        if render_mode is not None and os.environ.get("MUJOCO_GL") in ("disable", "", None):
            raise RenderError(f"cannot render {env_id}: MuJoCo has no renderer here (MUJOCO_GL="
                              f"{os.environ.get('MUJOCO_GL')!r}; no EGL library was found). Install libEGL "
                              "(e.g. Debian's libegl1) or set MUJOCO_GL=osmesa")
        domain, task = env_id.removesuffix(LEGACY_INERTIA).split("-", 1)
        height, width = FRAME_SIZE
        dm_env = suite.load(domain, task)
        if env_id.endswith(LEGACY_INERTIA):
            set_legacy_capsule_inertia(dm_env.physics, domain)
        env = gym.wrappers.FlattenObservation(DmControlCompatibilityV0(
            dm_env, render_mode=render_mode,
            render_kwargs={"height": height, "width": width, "camera_id": 0}))
    else:
        raise _unknown(env_id)
    if not isinstance(env.action_space, gym.spaces.Box):
        env.close()
        raise UnknownEnvError(f"{env_id!r} has a {type(env.action_space).__name__} action space; "
                              "SARC, SAC, TD3 and DDPG need continuous (Box) actions.")
    if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        env = gym.wrappers.FlattenObservation(env)
    if env.observation_space.dtype != np.float32:
        space = env.observation_space
        env = gym.wrappers.TransformObservation(
            env, lambda obs: obs.astype(np.float32),
            gym.spaces.Box(space.low.astype(np.float32), space.high.astype(np.float32)))
    if env.action_space.dtype != np.float32:
        env = _Float32Action(env)
    with _quiet_stdout():  # PyBullet connects to its physics server on the first reset
        env.reset(seed=seed)
    env.action_space.seed(seed)
    return env


def _make_rendering(env_id):
    """gym.make with render_mode rgb_array, refused clearly where the env has no such mode."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame (classic control) renders off-screen
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    env = gym.make(env_id)
    modes = env.metadata.get("render_modes") or []
    env.close()
    if "rgb_array" not in modes:
        raise RenderError(f"{env_id} cannot render frames (its render modes: {', '.join(modes) or 'none'})")
    env = gym.make(env_id, render_mode="rgb_array")
    base = env.unwrapped
    if hasattr(base, "_render_width"):  # PyBullet: its camera's image size
        base._render_height, base._render_width = FRAME_SIZE
    return env


def frames_per_second(env):
    """The env's real-time frame rate: 1 / control timestep for DMC tasks, else its metadata's."""
    inner = getattr(env.unwrapped, "_env", None)
    if inner is not None and hasattr(inner, "control_timestep"):
        return 1.0 / inner.control_timestep()
    return float(env.metadata.get("render_fps") or 30)


def get_rng_state(env):
    """The random state an env draws its next reset from (for exact checkpoints).

    DeepMind Control tasks keep a numpy RandomState (shimmy exposes it as np_random); gymnasium
    and PyBullet envs a numpy Generator."""
    rng = env.unwrapped.np_random
    return rng.get_state() if isinstance(rng, np.random.RandomState) else rng.bit_generator.state


def set_rng_state(env, state):
    rng = env.unwrapped.np_random
    if isinstance(rng, np.random.RandomState):
        rng.set_state(state)
    else:
        rng.bit_generator.state = state


def _demo(env_id):
    env = make_env(env_id, seed=0)
    env.reset(seed=0)
    ep_ret, ep_len, terminated, truncated = 0.0, 0, False, False
    while not (terminated or truncated):
        _, r, terminated, truncated, _ = env.step(env.action_space.sample())
        ep_ret += float(r)
        ep_len += 1
    print(f"{env_id}: obs {env.observation_space.shape} {env.observation_space.dtype}, "
          f"action {env.action_space.shape} in [{env.action_space.low.min():g}, "
          f"{env.action_space.high.max():g}]")
    print(f"random episode: length {ep_len}, return {ep_ret:.2f}, "
          f"{'terminated' if terminated else 'truncated'}")


if __name__ == "__main__":
    if len(sys.argv) > 1:
        try:
            _demo(sys.argv[1])
        except UnknownEnvError as e:
            sys.exit(f"error: {e}")
    else:
        print("DeepMind Control Suite:\n  " + " ".join(dmc_tasks()))
        print("PyBullet:\n  " + " ".join(pybullet_tasks()))
        print("Other gymnasium ids with Box actions also work (e.g. Pendulum-v1, HalfCheetah-v5).")
