"""Remedies for the AWAC critic divergence on the mixed (filtered source + target) highway data."""
import contextlib, sys, time, dataclasses
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.experiments.highway import PRESETS, source_data_config, source_data, _target_env, make_target_data
from shiftrl.transfer import _training_data, METHODS
from shiftrl.classifiers import DomainClassifier
from shiftrl.learners import make_learner
import shiftrl.learners.awac as awac_mod
from shiftrl.learners.losses import td_target as _td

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
clf.fit(source, target, rng)
spec = METHODS["ours-filtered"]
data, info = _training_data(spec, source, target, clf, tc.target_ratio, spec.correction_config(tc.correction))
ev = target.observations[:2000]
for v in variants:
    name, lcfg = "awac", tc.awac
    awac_mod.td_target = _td
    if v == "iql":
        name, lcfg = "iql", tc.iql
    elif v.startswith("lam"):
        lcfg = dataclasses.replace(tc.awac, lam=float(v[3:]))
    elif v == "clip":
        awac_mod.td_target = lambda r, t, nv, g: _td(r, t, nv, g).clamp(0.0, 1.0 / (1 - g))
    elif v.startswith("tau"):
        lcfg = dataclasses.replace(tc.awac, tau=float(v[3:]))
    elif v.startswith("gamma"):
        lcfg = dataclasses.replace(tc.awac, gamma=float(v[5:]))
    learner = make_learner(name, obs_space, act_space, lcfg, seed=seed)
    lrng = np.random.default_rng(seed)
    qs, t0 = [], time.time()
    for _ in range(steps // 4000):
        m = learner.fit(data, 4000, lrng)
        qs.append(round(m["q_mean"], 1))
    with torch.no_grad():
        qt = learner.critic(learner._obs_tensor(ev)).amin(dim=0).numpy()
    print(v, "q_mean per 4k:", qs, "Q(target s) mean/max", qt.mean().round(1), qt.max().round(1), f"{time.time()-t0:.0f}s", flush=True)
