"""Probe: torch.compile of AWAC's loss function at MuJoCo sizes, against eager, interleaved blocks, one thread."""
import time, statistics
import numpy as np, torch, gymnasium as gym
torch.set_num_threads(1)
from shiftrl.learners import AWACConfig
from shiftrl.learners.awac import AWACLearner
from shiftrl.data import TransitionDataset

obs_space = gym.spaces.Box(-np.inf, np.inf, (17,), np.float32)
act_space = gym.spaces.Box(-1, 1, (6,), np.float32)
rng = np.random.default_rng(0)
n = 20000
obs = rng.standard_normal((n, 17)).astype(np.float32)
data = TransitionDataset(observations=obs, actions=rng.uniform(-1, 1, (n, 6)).astype(np.float32),
    rewards=rng.standard_normal(n).astype(np.float32), next_observations=rng.standard_normal((n, 17)).astype(np.float32),
    terminations=np.zeros(n, bool), truncations=np.zeros(n, bool))
cfg = AWACConfig(hidden_sizes=(256, 256))
eager = AWACLearner(obs_space, act_space, cfg, seed=0)
comp = AWACLearner(obs_space, act_space, cfg, seed=0)
comp._losses = torch.compile(comp._losses, dynamic=False)
t = time.perf_counter(); comp.fit(data, 20, np.random.default_rng(1)); print("compile+20 updates", time.perf_counter() - t, flush=True)
eager.fit(data, 20, np.random.default_rng(1))
res = {"eager": [], "compiled": []}
for r in range(6):
    for name, l in (("eager", eager), ("compiled", comp)) if r % 2 == 0 else (("compiled", comp), ("eager", eager)):
        t = time.process_time(); l.fit(data, 100, np.random.default_rng(r)); res[name].append(100 / (time.process_time() - t))
print({k: round(statistics.median(v), 1) for k, v in res.items()}, "ratio", round(statistics.median(c / e for c, e in zip(res["compiled"], res["eager"])), 3))
