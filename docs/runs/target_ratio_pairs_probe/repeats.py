"""How often each target transition repeats under target_ratio "pair" and "contradicted" at iteration 0 of
Algorithm 2: the sweep's cached source data and each seed's initial (random-policy) target data, keyed by the
φ the runs use (transfer.py: the base GraphConfig's). Usage: repeats.py {mujoco,highway} SWEEP/config.json"""

import contextlib
import json
import sys

from shiftrl.config import from_dict
from shiftrl.correction import _TargetSupport  # the runs' own index of (φ(s), a) pairs
from shiftrl.experiments import highway, mujoco

experiment, path = sys.argv[1], sys.argv[2]
M, Config = {"mujoco": (mujoco, mujoco.MuJoCoConfig), "highway": (highway, highway.HighwayConfig)}[experiment]
cfg = from_dict(Config, json.load(open(path))["sweep"]["config"])
source = M.source_data(M.source_data_config(cfg, 0))
for seed in range(5):
    env_args = (cfg, seed) if experiment == "highway" else (cfg,)
    with contextlib.closing(M._target_env(*env_args)) as env:
        target = M.make_target_data(cfg, seed, env)
    pairs = _TargetSupport(source, target, cfg.transfer.graph)
    r_pair, r_con = pairs.repeats(target), pairs.contradicted_repeats(target)
    print(
        f"seed {seed}: {len(target)} target rows; source rows at a pair the target holds {pairs(target).mean():.4f}; "
        f"pair: mean repeat {r_pair.mean():.4f}, rows repeated {(r_pair > 1).sum()}; "
        f"contradicted: mean repeat {r_con.mean():.4f}, rows repeated {(r_con > 1).sum()}",
        flush=True,
    )
