"""What each development task's run knows at its first collection: eq. 14's Δr over the source against the
per-step reward, and the transition graph's outcome statistics (docs/results.md, "What a run's evidence shows at
its first collection").

A probe, not a run record: for each committed ``ours-evidence`` run file named on the command line it rebuilds
the run's config and seed from the file (as ``shiftrl rerun`` does), skips the learner's training and the
evaluations, and stops at the first collection (iteration 1). The Δr is the one of the run's first correction
(the classifiers trained on the initial data, before the initial learner training); the graph is iteration 1's,
built from those classifiers. One JSON line per run file on stdout.

    PYTHONPATH=src python docs/runs/first_collection_evidence/probe.py docs/runs/<sweep>/runs/ours-evidence-s0-*.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

import shiftrl.correction as correction
import shiftrl.transfer as transfer
from shiftrl.config import from_dict
from shiftrl.experiments.sweeps import _experiment
from shiftrl.graph import dirichlet_coverage, good_turing_coverage, outcome_concentration, pair_evidence
from shiftrl.learners.common import LearnerBase
from shiftrl.report import read_run_file


class _Stop(Exception):
    pass


def _r(x: float) -> float:
    return float(f"{x:.4g}")


def probe(run_file: Path) -> dict[str, Any]:
    out: dict[str, Any] = {"run_file": str(run_file)}
    within = correction.delta_within_reward_scale

    def spy(delta: np.ndarray, rewards: np.ndarray) -> Any:
        if "delta" not in out:
            scale = float(np.mean(np.abs(rewards)))
            q = np.quantile(delta, [0.1, 0.25, 0.5, 0.75, 0.9])
            out["delta"] = {
                "quantiles_10_25_50_75_90": [_r(v) for v in q],
                "reward_abs_mean": _r(scale),
                "share_within_reward_scale": _r(float(np.mean(np.abs(delta) <= scale))),
            }
        return within(delta, rewards)

    def first_collection(env: Any, policy: Any, n: int, rng: Any, info_keys: Any = ()) -> Any:
        g = policy.graph
        p = g.n_pairs
        owner, edges = g._pair_edges.children(np.arange(p, dtype=np.int64))
        counts = g._sa_count.data[:p].astype(np.int64)
        singles = np.bincount(owner, weights=g._e_count.data[edges] == 1, minlength=p).astype(np.int64)
        pooled_outcomes = np.bincount(owner, weights=g._e_count.data[edges] > 0, minlength=p).astype(np.int64)
        alpha = g.outcome_concentration()
        evidence = pair_evidence(counts, g._sa_tcount.data[:p], g.config.target_overrides_source)
        out["graph"] = {
            "pairs": p,
            "share_seen_once": _r(float(np.mean(evidence == 1))),
            "good_turing_coverage_mean": _r(float(np.mean(good_turing_coverage(counts, singles)))),
            "concentration": _r(alpha),
            "concentration_pooled_counts": _r(outcome_concentration(counts, pooled_outcomes)),
            "dirichlet_coverage_mean": _r(float(np.mean(dirichlet_coverage(evidence, alpha)))),
            "dirichlet_coverage_once": _r(float(dirichlet_coverage(np.ones(1, np.int64), alpha)[0])),
        }
        raise _Stop

    payload, reason = read_run_file(run_file)
    if payload is None:
        raise SystemExit(f"{run_file}: {reason}")
    exp = _experiment(json.loads((run_file.parent.parent / "config.json").read_text())["sweep"]["experiment"])
    config = from_dict(type(next(iter(exp.presets.values()))), payload["config"])
    patches = [
        (correction, "delta_within_reward_scale", spy),
        (transfer, "collect", first_collection),
        (LearnerBase, "fit", lambda self, data, steps, rng: {}),
        (transfer._RunLog, "evaluation", lambda *a, **k: None),
    ]
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in patches]
    for obj, name, value in patches:
        setattr(obj, name, value)
    try:
        exp.run_fn(config, int(payload["seed"]))
    except _Stop:
        pass
    finally:
        for obj, name, value in saved:
            setattr(obj, name, value)
    return out


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(json.dumps(probe(Path(arg))), flush=True)
