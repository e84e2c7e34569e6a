"""A user's own environment, as the README's "Your own environment" describes it: importing this
module registers `Tiny-v0`, so `--env tests.tiny_env:Tiny-v0` trains on it.

Tiny-v0: a point on the plane, pushed by a 2-D action in [-1, 1]^2 (0.1 per step); the reward is
minus its distance from the origin; an episode ends (terminated) within 0.05 of the origin, or
after 50 steps (truncated, the time limit gymnasium's registration adds). TinyReach-v0: the same
within 0.3, so that random actions end some episodes by termination and others at the limit.
"""
import gymnasium as gym
import numpy as np


class TinyEnv(gym.Env):
    def __init__(self, radius=0.05):
        self.radius = radius
        self.observation_space = gym.spaces.Box(-2.0, 2.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return self.pos.copy(), {}

    def step(self, action):
        self.pos = np.clip(self.pos + 0.1 * np.clip(action, -1, 1), -2, 2).astype(np.float32)
        dist = float(np.linalg.norm(self.pos))
        return self.pos.copy(), -dist, dist < self.radius, False, {}


if "Tiny-v0" not in gym.registry:
    gym.register("Tiny-v0", entry_point=TinyEnv, max_episode_steps=50)
    gym.register("TinyReach-v0", entry_point=TinyEnv, max_episode_steps=50, kwargs={"radius": 0.3})
