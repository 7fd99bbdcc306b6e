"""Offline diagnostic of the AWAC critic divergence on filtered highway data (paper preset, seed 0)."""
import contextlib, sys, time, json
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.experiments.highway import PRESETS, source_data_config, source_data, _target_env, make_target_data
from shiftrl.transfer import _training_data, METHODS
from shiftrl.classifiers import DomainClassifier
from shiftrl.learners import make_learner
from shiftrl.data.dataset import TransitionDataset

cfg = PRESETS["paper"].with_method("ours-filtered")
seed = 0
variants = sys.argv[1].split(",")
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 40000
source = source_data(source_data_config(cfg, seed))
with contextlib.closing(_target_env(cfg, seed)) as env:
    target = make_target_data(cfg, seed, env)
    obs_space, act_space = env.single_observation_space, env.single_action_space
rng = np.random.default_rng(seed)
tc = cfg.transfer
clf = DomainClassifier(int(np.prod(source.obs_shape)), act_space, tc.classifier, seed=seed)
print("clf", clf.fit(source, target, rng), flush=True)
spec = METHODS["ours-filtered"]
corr = spec.correction_config(tc.correction)
filt, info = _training_data(spec, source, target, clf, tc.target_ratio, corr)
print("filtered", filt, info, flush=True)
delta = clf.delta_reward(source.observations, source.actions, source.next_observations)
order = np.argsort(-delta, kind="stable"); k = len(source) // 2
mask = np.zeros(len(source), bool); mask[order[:k]] = True
# successor closure: next index in the same episode
b = source.episode_boundaries()
ep_end = np.zeros(len(source), bool); ep_end[b[1:] - 1] = True
succ = np.zeros(len(source), bool); idx = np.flatnonzero(mask & ~ep_end); succ[idx + 1] = True
print("kept", mask.sum(), "succ already kept", (succ & mask).sum() / max(1, succ.sum()), "term kept", source.terminations[mask].mean(), "term all", source.terminations.mean(), "trunc kept", source.truncations[mask].mean(), "trunc all", source.truncations.mean(), flush=True)
print("reward kept", source.rewards[mask].mean(), "all", source.rewards.mean(), "target", target.rewards.mean(), flush=True)

def mix(src):
    n = max(len(target), len(src))
    return TransitionDataset.concat_all([src, target.subset(np.resize(np.arange(len(target)), n))])

rs = np.random.default_rng(123)
sets = {
    "all": lambda: mix(source),
    "filtered": lambda: mix(source.subset(np.flatnonzero(mask))),
    "random50": lambda: mix(source.subset(np.sort(rs.choice(len(source), k, replace=False)))),
    "closure": lambda: mix(source.subset(np.flatnonzero(mask | succ))),
    "filtered_only": lambda: source.subset(np.flatnonzero(mask)),
    "bottom50": lambda: mix(source.subset(np.flatnonzero(~mask))),
    "target_only": lambda: target,
}
out = {}
for v in variants:
    data = sets[v]()
    learner = make_learner("awac", obs_space, act_space, tc.awac, seed=seed)
    lrng = np.random.default_rng(seed)
    qs = []
    t0 = time.time()
    for chunk in range(steps // 4000):
        m = learner.fit(data, 4000, lrng)
        qs.append(round(m["q_mean"], 1))
    # Q on the states of target data (mean over actions of min-Q and max)
    qt = learner.q_values(target.observations[:2000])
    qsrc = learner.q_values(source.observations[np.flatnonzero(mask)[:2000]])
    out[v] = qs
    print(v, len(data), "q_mean per 4k:", qs, "Q(target s) mean/max", qt.mean().round(1), qt.max().round(1), "Q(kept src s)", qsrc.mean().round(1), qsrc.max().round(1), f"{time.time()-t0:.0f}s", flush=True)
