"""Source-data variants for the offline probe (seed argv[1])."""
import sys
import numpy as np
from shiftrl.data import TransitionDataset
from shiftrl.envs.gridworld import cell_of
s = sys.argv[1]; W = 33
src = TransitionDataset.load(f"/tmp/sr12/comb_s{s}_source.npz")
rel = TransitionDataset.load(f"/tmp/sr12/comb_ours_s{s}_source_relab.npz")
tgt = TransitionDataset.load(f"/tmp/sr12/comb_ours_s{s}_target.npz")
d = rel.rewards.astype(np.float64) - src.rewards
def key(ds):
    c = cell_of(ds.observations, W); return (c[:, 0] * W + c[:, 1]) * 4 + ds.actions.astype(int)
tcnt = np.bincount(key(tgt), minlength=21 * W * 4)
sup = tcnt[key(src)] > 0
print("source rows with target (s,a) support:", sup.mean(), "mean Δr supported", d[sup].mean(), "unsupported", d[~sup].mean())
src.with_rewards((src.rewards + np.where(sup, d, 0.0)).astype(np.float32)).save(f"/tmp/sr12/comb_s{s}_src_gated.npz")
rel.subset(np.flatnonzero(sup)).save(f"/tmp/sr12/comb_s{s}_src_suponly.npz")
