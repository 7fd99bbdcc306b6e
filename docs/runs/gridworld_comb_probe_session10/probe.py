"""probe.py LAYOUT METHOD SEED [graph.field=value ...]: one paper-preset run; reach stats; saves data."""
import sys, json
from dataclasses import replace
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.experiments.gridworld import PRESETS, make_source_data, make_target_data, layouts_of
from shiftrl.envs.gridworld import GridWorld
from shiftrl.transfer import run_transfer
layout, method, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
cfg = replace(PRESETS["paper"], layouts=layout).with_method(method)
over = {}
for kv in sys.argv[4:]:
    k, v = kv.split("=")
    over[k] = None if v == "None" else (v == "True") if v in ("True", "False") else float(v)
g = replace(cfg.transfer.graph, **over)
cfg = replace(cfg, transfer=replace(cfg.transfer, graph=g))
src_l, tgt_l = layouts_of(cfg)
source, target0 = make_source_data(cfg, seed), make_target_data(cfg, seed)
env = GridWorld(tgt_l, max_steps=cfg.max_steps)
res = run_transfer(source, env, target0, cfg.transfer, seed)
tag = f"{layout}_{method}_{'_'.join(sys.argv[4:])}_s{seed}".replace("=", "")
res.target_data.save(f"/tmp/sr10/data_{tag}_target.npz")
t = res.target_data; n0 = len(target0)
term = np.asarray(t.terminations[n0:]); nxt = np.asarray(t.next_observations[n0:]).reshape(len(term), -1).argmax(1)
r = res.record
print(tag)
print("goal per iteration", [int(term[i*1000:(i+1)*1000].sum()) for i in range(10)])
print("max col", int((nxt % tgt_l.width).max()), "cells", len(np.unique(nxt)))
print("final", r["final_score"], "collisions", r["collisions"], "longest", r.get("longest_collision_run"))
its = r.get("iterations") or []
print("scores", [it.get("score") for it in its] if its and isinstance(its[0], dict) else list(r.keys()))
json.dump(r, open(f"/tmp/sr10/rec_{tag}.json", "w"))
