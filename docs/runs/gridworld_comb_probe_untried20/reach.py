"""comb, seed 0: did the graph's collection reach G? ours at the paper preset; argv[1] = an untried_value, or "default".

Prints what the 10k collected target transitions of the run contain (goal arrivals per iteration, cells, the
furthest column and row) and the final record's score and collisions. Session 9; see README.md.
"""
import sys, json
from dataclasses import replace
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.experiments.gridworld import PRESETS, make_source_data, make_target_data, layouts_of
from shiftrl.envs.gridworld import GridWorld
from shiftrl.transfer import run_transfer
cfg = replace(PRESETS["paper"], layouts="comb").with_method("ours")
if sys.argv[1] != "default":
    cfg = replace(cfg, transfer=replace(cfg.transfer, graph=replace(cfg.transfer.graph, untried_value=float(sys.argv[1]))))
seed = 0
src_l, tgt_l = layouts_of(cfg)
source, target0 = make_source_data(cfg, seed), make_target_data(cfg, seed)
env = GridWorld(tgt_l, max_steps=cfg.max_steps)
res = run_transfer(source, env, target0, cfg.transfer, seed)
t = res.target_data
n0 = len(target0)
new_obs = np.asarray(t.observations[n0:]); new_next = np.asarray(t.next_observations[n0:])
term = np.asarray(t.terminations[n0:]); rew = np.asarray(t.rewards[n0:])
W = tgt_l.width if hasattr(tgt_l, "width") else None
cells = new_next.reshape(len(new_next), -1).argmax(1)
print("collected", len(term), "goal reached (terminations)", int(term.sum()), "reward>0 steps", int((rew > 0).sum()))
print("per iteration goal reached", [int(term[i*1000:(i+1)*1000].sum()) for i in range(10)])
print("distinct cells visited (next obs)", len(np.unique(cells)))
if W: print("max column visited", int((cells % W).max()), "min row", int((cells // W).min()))
print("final score", res.record["final_score"], "collisions", res.record["collisions"])
