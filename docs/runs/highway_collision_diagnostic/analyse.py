import json, sys, numpy as np
rows = json.load(open(sys.argv[1]))
def arr(k): return np.array([r[k] for r in rows], dtype=float)
g, t, same = arr("graph").astype(bool), arr("term").astype(bool), arr("same").astype(bool)
n, pt, fpt, fn, vis = arr("n"), arr("pterm"), arr("fpterm"), arr("fn"), arr("vis")
print("steps", len(rows), "graph steps", g.sum(), "crashes", t.sum(), "on graph steps", (t & g).sum(), "on policy steps", (t & ~g).sum())
print("crash rate per step: graph", (t & g).sum() / max(g.sum(), 1), "policy", (t & ~g).sum() / max((~g).sum(), 1))
print("graph steps where graph action == policy's sample", (g & same).sum() / g.sum(), "crashes among those", (t & g & same).sum(), "among differing", (t & g & ~same).sum())
cg = t & g
print("crashed graph steps: chosen pair N median", np.median(n[cg]) if cg.any() else None, "p_term chosen mean", np.nanmean(pt[cg]) if cg.any() else None, "p_term policy action mean", np.nanmean(fpt[cg]) if cg.any() else None, "policy pair recorded", np.mean(fn[cg] > 0) if cg.any() else None)
print("all graph steps: p_term chosen mean", np.nanmean(pt[g]), "policy action p_term mean (recorded)", np.nanmean(fpt[g]), "policy pair recorded frac", np.mean(fn[g] > 0))
for thr in (0.0, 0.05, 0.1, 0.2, 0.3, 0.5):
    m = g & (pt > thr)
    print(f"graph steps with chosen p_term>{thr}: {m.sum()} crashes {(t & m).sum()}")
print("vertex visits at graph steps: median", np.median(vis[g]), "at crashed", np.median(vis[cg]) if cg.any() else None)
# by N bucket
for lo, hi in ((1, 2), (2, 5), (5, 20), (20, 1e9)):
    m = g & (n >= lo) & (n < hi)
    print(f"chosen pair N in [{lo},{hi}): steps {m.sum()} crash rate {(t & m).sum() / max(m.sum(), 1):.3f}")
# per block of 1,000 collection steps (one iteration of the paper preset): who acted and how often it crashed
if "stochastic" in rows[0]:
    print("graph looked stochastic at every step:", bool(arr("stochastic").all()))
for start in range(0, len(rows), 1000):
    b = slice(start, start + 1000)
    gb, tb = g[b], t[b]
    print(f"steps {start}-{start + len(gb) - 1}: graph share {gb.mean():.2f} crashes graph {(tb & gb).sum()} policy {(tb & ~gb).sum()}")
