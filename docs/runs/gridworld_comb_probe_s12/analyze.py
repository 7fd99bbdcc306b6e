"""Δr of the final classifiers on comb's source data: where is it positive, per (cell, action)."""
import sys
import numpy as np
from shiftrl.data.dataset import TransitionDataset
from shiftrl.envs.gridworld import cell_of
tag = sys.argv[1]
W = 33
src = TransitionDataset.load(f"/tmp/sr12/comb_s{tag.split('_s')[-1]}_source.npz")
rel = TransitionDataset.load(f"/tmp/sr12/comb_{tag}_source_relab.npz")
tgt = TransitionDataset.load(f"/tmp/sr12/comb_{tag}_target.npz")
d = rel.rewards.astype(np.float64) - src.rewards
_c = cell_of(src.observations, W); _n = cell_of(src.next_observations, W); c = _c[:,0]*W+_c[:,1]; n = _n[:,0]*W+_n[:,1]; a = src.actions.astype(int)
print("N", len(d), "mean", d.mean(), "std", d.std(), "frac>0", (d > 0).mean(), "frac>0.1", (d > 0.1).mean(), "max", d.max(), "min", d.min())
moved = c != n
print("moved: mean", d[moved].mean(), "frac>0", (d[moved] > 0).mean(), "| bumps: mean", d[~moved].mean(), "frac>0", (d[~moved] > 0).mean())
_t = cell_of(tgt.observations, W); tc = _t[:,0]*W+_t[:,1]
tcount = np.bincount(tc, minlength=21*W)
scount = np.bincount(c, minlength=21*W)
key = c * 4 + a
mean_sa = np.bincount(key, d, minlength=21*W*4) / np.maximum(np.bincount(key, minlength=21*W*4), 1)
cnt_sa = np.bincount(key, minlength=21*W*4)
print("(cell,action) pairs with mean Δr > 0.1:", int(((mean_sa > 0.1) & (cnt_sa > 0)).sum()), "of", int((cnt_sa > 0).sum()))
# top positive pairs
order = np.argsort(-mean_sa)[:25]
for k in order:
    cell, act = divmod(k, 4); r, col = divmod(cell, W)
    print(f"  ({r:2d},{col:2d}) a={act} meanΔr={mean_sa[k]:+.2f} n_src={cnt_sa[k]} target visits to cell={tcount[cell]}")
# map of max over actions of mean Δr per cell
m = np.full((21, W), np.nan)
for cell in range(21*W):
    ks = cell*4 + np.arange(4); ok = cnt_sa[ks] > 0
    if ok.any(): m[divmod(cell, W)] = mean_sa[ks][ok].min()
np.set_printoptions(linewidth=250)
print("min_a mean Δr per cell (x10, rounded; '.' no data):")
for r in range(21):
    print("".join("   ." if np.isnan(v) else f"{int(round(v*10)):4d}" for v in m[r]))
print("target visits per cell (log10):")
for r in range(21):
    print("".join(f"{int(np.log10(tcount[r*W+col])) if tcount[r*W+col] else -1:2d}" for col in range(W)))
print("per-action mean Δr (n_src) on row 10 and row 0:")
tkey = tc * 4 + tgt.actions.astype(int)
tcnt_sa = np.bincount(tkey, minlength=21*W*4)
for r in (0, 10, 5, 15):
    for col in range(0, 22):
        cell = r*W+col
        s = " ".join(f"a{k}:{mean_sa[cell*4+k]:+.1f}({cnt_sa[cell*4+k]}/{tcnt_sa[cell*4+k]})" for k in range(4))
        if cnt_sa[cell*4:cell*4+4].sum(): print(f"  ({r},{col}) {s}")
