"""Why seed 0 of the README example at target_ratio="contradicted" ends at -50: rerun it in-process from its run
file's config, then read the learned Q and eq. 14's Δr near the goal, where the policy oscillates."""
import json, sys
import numpy as np
from shiftrl.config import from_dict
from shiftrl.experiments.custom import CustomConfig, load_data, make_env, _initial_target
from shiftrl.transfer import run_transfer

run = json.load(open(sys.argv[1]))  # a run file of docs/runs/readme_example_contradicted
cfg = from_dict(CustomConfig, run["config"])
env = make_env(cfg.env_id, cfg.env_kwargs)
source = load_data(cfg.source, env, "--source")
initial = _initial_target(cfg, env, run["seed"])
res = run_transfer(source, env, initial, cfg.transfer, run["seed"])
stored = run["record"]["final_score"]
print("final_score", res.record["final_score"], "stored", stored)
learner, clf, target = res.learner, res.classifier, res.target_data
def onehot(i):
    x = np.zeros((1, 100), np.float32); x[0, i] = 1; return x
cells = [(8, 3), (9, 3), (9, 2), (9, 1), (8, 2), (9, 0), (8, 0), (7, 3), (8, 4)]
for (r, c) in cells:
    q = learner.q_values(onehot(r * 10 + c))[0]
    print(f"Q{(r, c)} = {np.round(q, 3)}  argmax {int(np.argmax(q))}")
# Eq. 14's Δr on the source and target transitions that start in the bottom rows, by (s, a, s').
from shiftrl.correction import SourceCorrector
for name, data in (("source", source), ("target", target)):
    s = np.argmax(data.observations, 1); s2 = np.argmax(data.next_observations, 1)
    a = np.asarray(data.actions).reshape(-1)
    dr = clf.delta_reward(data.observations, data.actions, data.next_observations)
    for (r, c) in [(8, 3), (9, 3), (9, 2), (9, 1)]:
        m = s == r * 10 + c
        for act in range(4):
            mm = m & (a == act)
            if mm.any():
                succ = {divmod(int(x), 10): int((s2[mm] == x).sum()) for x in np.unique(s2[mm])}
                print(f"{name} {(r, c)} a{act}: n={int(mm.sum())} succ={succ} Δr mean {dr[mm].mean():+.3f} rewards {np.asarray(data.rewards)[mm].mean():+.3f}")
