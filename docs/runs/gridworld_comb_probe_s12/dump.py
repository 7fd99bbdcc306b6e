"""comb `ours` (paper preset, AWAC) seed argv[1]: save target data, source, and source relabelled by the final classifier."""
import sys, time
from dataclasses import replace
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.experiments.gridworld import PRESETS, make_source_data, make_target_data, layouts_of
from shiftrl.envs.gridworld import GridWorld
from shiftrl.transfer import run_transfer, relabel_source
method = sys.argv[2] if len(sys.argv) > 2 else "ours"
cfg = replace(PRESETS["paper"], layouts="comb").with_method(method)
seed = int(sys.argv[1])
src_l, tgt_l = layouts_of(cfg)
source, target0 = make_source_data(cfg, seed), make_target_data(cfg, seed)
env = GridWorld(tgt_l, max_steps=cfg.max_steps)
t = time.time()
res = run_transfer(source, env, target0, cfg.transfer, seed)
res.target_data.save(f"/tmp/sr12/comb_{method}_s{seed}_target.npz")
relabel_source(source, res.classifier).save(f"/tmp/sr12/comb_{method}_s{seed}_source_relab.npz")
source.save(f"/tmp/sr12/comb_s{seed}_source.npz")
torch.save(res.classifier, f"/tmp/sr12/comb_{method}_s{seed}_clf.pt") if hasattr(res, "classifier") else None
print("final", res.record["final_score"], res.record["collisions"], "time", time.time() - t, flush=True)
