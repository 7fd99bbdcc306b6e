"""Replicate the run's learner schedule offline: 3000 steps on initial data, then 1000 per iteration as data grow."""
import sys
import numpy as np, torch
torch.set_num_threads(1)
from dataclasses import replace
from shiftrl.data import TransitionDataset
from shiftrl.envs.gridworld import GridWorld, builtin_layout, cell_of
from shiftrl.learners import make_learner, AWACConfig
tfile, sfile = sys.argv[1], sys.argv[2]
init, per = int(sys.argv[3]), int(sys.argv[4])
extra = dict(kv.split("=") for kv in sys.argv[5:])
src_l, tgt_l = builtin_layout("comb")
env = GridWorld(tgt_l, max_steps=500)
target = TransitionDataset.load(tfile, env.action_space)
source = TransitionDataset.load(sfile, env.action_space)
cfg = AWACConfig(hidden_sizes=(64, 64))
cfg = replace(cfg, **{k: float(v) for k, v in extra.items()})
def mix(t):
    return source.concat(t.subset(np.resize(np.arange(len(t)), len(source))))
learner = make_learner("awac", env.observation_space, env.action_space, cfg, seed=0)
rng = np.random.default_rng(0)
def ev():
    obs, _ = env.reset(seed=0); ret = 0.0; cells = []
    for t in range(500):
        obs, r, term, trunc, _ = env.step(int(learner.act(obs[None])[0])); ret += r
        cells.append(tuple(cell_of(obs[None], tgt_l.width)[0].tolist()))
        if term or trunc: break
    return round(ret, 2), cells[-1], max(c[1] for c in cells)
info = learner.fit(mix(target.subset(np.arange(10000))), init, rng)
print(0, ev(), round(info.get("q_mean", 0), 2), flush=True)
for k in range(1, 11):
    info = learner.fit(mix(target.subset(np.arange(10000 + 1000 * k))), per, rng)
    print(k, ev(), round(info.get("q_mean", 0), 2), flush=True)
