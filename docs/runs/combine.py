"""One 5-seed table from the records of several sweeps (for tables whose seeds ran in different sessions).

Same statistics as `shiftrl report` (shiftrl.report.mean_ci: mean and 95% BCa bootstrap CI over seeds). A
(method, seed) found in several sweeps is taken from the first one listed.

    python docs/runs/combine.py --sweeps highway_paper_ablations highway_paper_ablations_s34 highway_paper \
        --methods ours-filtered ours-filtered-no-filter ours-filtered-eq14
"""

import argparse
from pathlib import Path
from typing import Any

from shiftrl.report import mean_ci, read_run_file

RUNS = Path(__file__).resolve().parent


def fmt(values: list[float], digits: int) -> str:
    m, lo, hi = mean_ci(values)
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweeps", nargs="+", required=True, help="sweep directories under docs/runs, in priority order")
    parser.add_argument("--methods", nargs="+", required=True, help="methods, in table order")
    args = parser.parse_args()
    records: dict[str, dict[int, tuple[str, dict[str, Any]]]] = {m: {} for m in args.methods}
    for sweep in args.sweeps:
        paths = sorted((RUNS / sweep / "runs").glob("*.json"))
        if not paths:
            raise SystemExit(f"--sweeps: no run records in {RUNS / sweep / 'runs'}")
        for path in paths:
            payload, problem = read_run_file(path)
            if payload is None:
                raise SystemExit(f"{path}: {problem}")
            record = payload["record"]
            if record["method"] in records:
                records[record["method"]].setdefault(record["seed"], (sweep, record))
    print("| method | seeds (sweep) | final return | final crash rate | collisions while collecting |")
    print("|---|---|---:|---:|---:|")
    for method, by_seed in records.items():
        if not by_seed:
            raise SystemExit(f"--methods: no records of {method} in {args.sweeps}")
        rows = [by_seed[s][1] for s in sorted(by_seed)]
        origin = "; ".join(
            f"{','.join(str(s) for s in sorted(by_seed) if by_seed[s][0] == sweep)} ({sweep})"
            for sweep in args.sweeps
            if any(by_seed[s][0] == sweep for s in by_seed)
        )
        print(
            f"| {method} | {origin} | {fmt([r['final_score'] for r in rows], 1)} | "
            f"{fmt([r['final_crash_rate'] for r in rows], 2)} | {fmt([r['collisions'] for r in rows], 1)} |"
        )


if __name__ == "__main__":
    main()
