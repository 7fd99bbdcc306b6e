"""comb seed 0 ours with untried_value=argv[1]; save source (relabelled by the final classifier), target data."""
import sys
from dataclasses import replace
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.experiments.gridworld import PRESETS, make_source_data, make_target_data, layouts_of
from shiftrl.envs.gridworld import GridWorld
from shiftrl.transfer import run_transfer, relabel_source
cfg = replace(PRESETS["paper"], layouts="comb").with_method("ours")
u = float(sys.argv[1])
cfg = replace(cfg, transfer=replace(cfg.transfer, graph=replace(cfg.transfer.graph, untried_value=u)))
seed = int(sys.argv[2]) if len(sys.argv) > 2 else 0
src_l, tgt_l = layouts_of(cfg)
source, target0 = make_source_data(cfg, seed), make_target_data(cfg, seed)
env = GridWorld(tgt_l, max_steps=cfg.max_steps)
res = run_transfer(source, env, target0, cfg.transfer, seed)
res.target_data.save(f"/tmp/sr10/comb_u{u:g}_s{seed}_target.npz")
relabel_source(source, res.classifier).save(f"/tmp/sr10/comb_u{u:g}_s{seed}_source_relab.npz")
source.save(f"/tmp/sr10/comb_s{seed}_source.npz")
print("final", res.record["final_score"], res.record["collisions"], flush=True)
