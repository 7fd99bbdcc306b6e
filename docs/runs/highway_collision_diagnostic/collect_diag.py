"""Where does the graph's collection crash? one preset, method and seed, instrumented GraphBehaviourPolicy."""
import sys, json
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.experiments.highway import PRESETS, run_highway
from shiftrl import behaviour
from shiftrl.graph.transition_graph import TransitionGraph

preset, method, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
rows = []
orig_call = behaviour.GraphBehaviourPolicy.__call__
orig_obs = behaviour.GraphBehaviourPolicy.observe

def pair_stats(g, keys, actions):
    _, _, sa = g._lookup_pairs(keys, actions)
    out = []
    for p in sa.tolist():
        if p < 0:
            out.append((0, 0, np.nan, np.nan)); continue
        owner, edges = g._pair_edges.children(np.array([p]))
        prob = g._edge_probs(edges, np.full(len(edges), p))
        pterm = float(prob[g._e_term.data[edges]].sum())
        out.append((int(g._sa_count.data[p]), int(g._sa_tcount.data[p]), pterm, float(g._q.data[p])))
    return out

def call(self, obs):
    acts = orig_call(self, obs)
    fb = np.asarray(self.fallback_policy(np.asarray(obs)))  # extra draw: diag only
    self._diag = (self._last_keys.copy(), np.asarray(acts).copy(), fb.copy(), self._last_from_graph.copy())
    return acts

def observe(self, o, a, r, no, term, trunc):
    keys, acts, fb, fg = self._diag
    g = self.graph
    st = pair_stats(g, keys, acts.astype(np.int64))
    sf = pair_stats(g, keys, fb.astype(np.int64))
    nv = g._vertices.lookup(keys)
    vis = int(g._v_visits.data[nv[0]]) if nv[0] >= 0 else 0
    rows.append(dict(graph=bool(fg[0]), term=bool(term[0]), act=int(acts[0]), fb=int(fb[0]), same=bool(acts[0] == fb[0]),
                     n=st[0][0], nt=st[0][1], pterm=st[0][2], q=st[0][3], fn=sf[0][0], fpterm=sf[0][2], fq=sf[0][3], vis=vis,
                     stochastic=bool(g.looks_stochastic())))
    return orig_obs(self, o, a, r, no, term, trunc)

behaviour.GraphBehaviourPolicy.__call__ = call
behaviour.GraphBehaviourPolicy.observe = observe
cfg = PRESETS[preset].with_method(method)
rec = run_highway(cfg, seed)
print("record", rec["final_score"], rec["collisions"])
json.dump(rows, open(f"cdiag_{preset}_{method}_{seed}.json", "w"))
