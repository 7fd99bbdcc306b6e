"""The greedy path of the README example's saved policies in the target layout: (row, col) and the action taken."""
import sys

import gymnasium as gym
import numpy as np

import shiftrl.envs  # noqa: F401  (registers shiftrl/GridWorld-v0)
from shiftrl.policies import load_policy

for path in sys.argv[1:]:
    policy = load_policy(path)
    env = gym.make("shiftrl/GridWorld-v0", layout="paper:target")
    obs, _ = env.reset(seed=0)
    steps = []
    for _ in range(24):
        action = int(policy(np.asarray(obs)[None])[0])
        steps.append(f"{divmod(int(np.argmax(obs)), 10)}{action}")
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    print(path.rsplit("/", 1)[-1], " ".join(steps))
