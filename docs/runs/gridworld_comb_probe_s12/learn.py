"""learn.py TARGET_NPZ SOURCE_NPZ VARIANT STEPS [EVERY]: train a learner offline on saved comb data (written at f3cfb6b, 2026-12-15).

VARIANT: ``awac`` (the preset's AWAC, 2×64; ``awac_none`` and ``awac_lam<λ>_`` change its weights or λ) or ``iql_<expectile>`` (the package's IQL, 2×64); a ``_tonly`` suffix
trains on the target data alone, otherwise on source + target with the target cycled to half of the data (the
preset's target_ratio 0.5). Every EVERY (default 2000) updates the deterministic policy is rolled out from S and
its return, last cell and furthest column are printed. Seeds are fixed (networks 0, batches 0).
"""
import sys, time
import numpy as np, torch
torch.set_num_threads(1)
from shiftrl.data import TransitionDataset
from shiftrl.envs.gridworld import GridWorld, builtin_layout, cell_of
from shiftrl.learners import make_learner, AWACConfig, IQLConfig

target_file, source_file, variant, steps = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
every = int(sys.argv[5]) if len(sys.argv) > 5 else 2000
src_l, tgt_l = builtin_layout("comb")
env = GridWorld(tgt_l, max_steps=500)
target = TransitionDataset.load(target_file, env.action_space)
if variant.endswith("_tonly"):
    data = target
else:
    source = TransitionDataset.load(source_file, env.action_space)
    n = max(len(target), len(source))  # target_ratio 0.5: as many target rows as source rows
    data = source.concat(target.subset(np.resize(np.arange(len(target)), n)))
if variant.startswith("iql"):
    name, cfg = "iql", IQLConfig(hidden_sizes=(64, 64), expectile=float(variant.split("_")[1]))
else:
    # Variants added at 36e729b: ``awac_none`` (raw exp(A/λ) weights), ``awac_lam<λ>_`` (another temperature);
    # plain ``awac`` is the preset's AWACConfig(hidden_sizes=(64, 64)) exactly, as before.
    norm = "none" if "none" in variant else "batch"
    lam = float(variant.split("lam")[1].split("_")[0]) if "lam" in variant else 0.1
    name, cfg = "awac", AWACConfig(hidden_sizes=(64, 64), weight_normalisation=norm, lam=lam)
learner = make_learner(name, env.observation_space, env.action_space, cfg, seed=0)
rng = np.random.default_rng(0)
t0 = time.time()
for k in range(steps // every):
    info = learner.fit(data, every, rng)
    obs, _ = env.reset(seed=0); ret = 0.0; cells = []
    for t in range(500):
        obs, r, term, trunc, _ = env.step(int(learner.act(obs[None])[0])); ret += r
        cells.append(tuple(cell_of(obs[None], tgt_l.width)[0].tolist()))
        if term or trunc: break
    print(f"{(k+1)*every:6d} ret {ret:7.2f} last {cells[-1]} maxcol {max(c[1] for c in cells)} "
          f"{ {k2: round(v, 3) for k2, v in info.items() if 'q' in k2.lower() or 'loss' in k2.lower()} } {time.time()-t0:.0f}s", flush=True)
