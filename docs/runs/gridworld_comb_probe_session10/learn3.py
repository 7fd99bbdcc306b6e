"""Offline: train a learner on dumped comb data; evaluate the deterministic policy every `every` steps."""
import sys, json, time
from dataclasses import replace
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.data import TransitionDataset
from shiftrl.envs.gridworld import GridWorld, builtin_layout, cell_of
from shiftrl.learners import make_learner, AWACConfig, IQLConfig
import gymnasium as gym

tag, variant, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
src_l, tgt_l = builtin_layout("comb")
env = GridWorld(tgt_l, max_steps=500)
target = TransitionDataset.load(tag.split(",")[0], env.action_space)
source = TransitionDataset.load(tag.split(",")[1], env.action_space)
use_source = "tonly" not in variant
if use_source:
    n = max(len(target), round(0.5 / 0.5 * len(source)))
    data = source.concat(target.subset(np.resize(np.arange(len(target)), n)))
else:
    data = target
name, cfg = "awac", AWACConfig(hidden_sizes=(64, 64))
if variant.startswith("iql"):
    name, cfg = "iql", IQLConfig(hidden_sizes=(64, 64), expectile=float(variant.split("_")[1].replace("tonly","")))
elif "lam" in variant:
    cfg = replace(cfg, lam=float(variant.split("lam")[1].split("_")[0]))
if "tau" in variant:
    cfg = replace(cfg, tau=float(variant.split("tau")[1].split("_")[0]))
learner = make_learner(name, env.observation_space, env.action_space, cfg, seed=0)
rng = np.random.default_rng(0)
every = int(sys.argv[4]) if len(sys.argv) > 4 else 2000
t0 = time.time()
for k in range(steps // every):
    info = learner.fit(data, every, rng)
    obs, _ = env.reset(seed=0); ret = 0.0; cells = []
    for t in range(500):
        obs, r, term, trunc, _ = env.step(int(learner.act(obs[None])[0])); ret += r
        cells.append(tuple(cell_of(obs[None], tgt_l.width)[0].tolist()))
        if term or trunc: break
    print(f"{(k+1)*every:6d} ret {ret:7.2f} last {cells[-1]} maxcol {max(c[1] for c in cells)} "
          f"{ {k2: round(v, 3) for k2, v in info.items() if 'q' in k2.lower() or 'loss' in k2.lower()} } {time.time()-t0:.0f}s", flush=True)
