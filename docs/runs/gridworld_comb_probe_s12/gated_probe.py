"""In-run probe: `ours` on comb with eq. 14's Δr applied only where the target data hold (s, a); argv: seed learner."""
import sys, time
from dataclasses import replace
import numpy as np, torch
torch.set_num_threads(1)
import shiftrl.transfer as T
from shiftrl.data import TransitionDataset
from shiftrl.experiments.gridworld import PRESETS, make_source_data, make_target_data, layouts_of
from shiftrl.envs.gridworld import GridWorld

def keys(ds):
    return np.argmax(ds.observations, axis=1) * 4 + ds.actions.astype(np.int64)

orig = T._training_data
def gated(spec, source, target, classifier, target_ratio, correction):
    if spec.reward_mod and correction is None and classifier is not None and spec.use_source:
        delta = classifier.delta_reward(source.observations, source.actions, source.next_observations)
        sup = np.isin(keys(source), keys(target))
        src = source.with_rewards((source.rewards + np.where(sup, delta, 0.0)).astype(np.float32))
        spec2 = replace(spec, reward_mod=False)
        data, info = orig(spec2, src, target, None, target_ratio, None)
        return data, {"gated_support": float(sup.mean())}
    return orig(spec, source, target, classifier, target_ratio, correction)
T._training_data = gated

seed, preset = int(sys.argv[1]), sys.argv[2]
method = sys.argv[3] if len(sys.argv) > 3 else "ours"
cfg = replace(PRESETS[preset], layouts=sys.argv[4] if len(sys.argv) > 4 else "comb").with_method(method)
if len(sys.argv) > 5:
    cfg = replace(cfg, transfer=replace(cfg.transfer, awac=replace(cfg.transfer.awac, lam=float(sys.argv[5]))))
src_l, tgt_l = layouts_of(cfg)
source, target0 = make_source_data(cfg, seed), make_target_data(cfg, seed)
env = GridWorld(tgt_l, max_steps=cfg.max_steps)
t = time.time()
res = T.run_transfer(source, env, target0, cfg.transfer, seed)
print("evals", [round(it["eval_return"], 1) for it in res.record["iterations"]])
print("q", [round(it.get("learner_q_mean", 0), 1) for it in res.record["iterations"]])
print("final", res.record["final_score"], res.record["collisions"], "time", round(time.time() - t), flush=True)
