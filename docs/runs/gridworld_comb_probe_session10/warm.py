"""Warm start: AWAC trained on the data as of iteration 7 (no route), then on the final data; eval every 1000."""
import sys, time
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.data import TransitionDataset
from shiftrl.envs.gridworld import GridWorld, builtin_layout, cell_of
from shiftrl.learners import make_learner, AWACConfig
tag = sys.argv[1]; n_pre = int(sys.argv[2]); pre_steps = int(sys.argv[3])
src_l, tgt_l = builtin_layout("comb")
env = GridWorld(tgt_l, max_steps=500)
target = TransitionDataset.load(f"/tmp/sr10/{tag}_target.npz", env.action_space)
source = TransitionDataset.load(f"/tmp/sr10/{tag}_source_relab.npz", env.action_space)
def mix(t):
    return source.concat(t.subset(np.resize(np.arange(len(t)), len(source))))
learner = make_learner("awac", env.observation_space, env.action_space, AWACConfig(hidden_sizes=(64, 64)), seed=0)
rng = np.random.default_rng(0)
def ev():
    obs, _ = env.reset(seed=0); ret = 0.0; cells = []
    for t in range(500):
        obs, r, term, trunc, _ = env.step(int(learner.act(obs[None])[0])); ret += r
        cells.append(tuple(cell_of(obs[None], tgt_l.width)[0].tolist()))
        if term or trunc: break
    return ret, cells[-1], max(c[1] for c in cells)
learner.fit(mix(target.subset(np.arange(n_pre))), pre_steps, rng)
print("pre", ev(), flush=True)
full = mix(target)
for k in range(12):
    learner.fit(full, 1000, rng); print((k+1)*1000, ev(), flush=True)
