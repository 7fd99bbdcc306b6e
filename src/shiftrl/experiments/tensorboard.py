"""Run records as TensorBoard scalars (``--tensorboard DIR``): one TensorBoard run per (method, seed).

The records stay the source of truth; this only mirrors their per-iteration metrics — evaluation return and crash
rate, collisions, graph statistics, ``classifier/*`` and ``learner/*`` diagnostics — against the iteration, in
``DIR/<method>/seed<seed>/``. Rewriting a run (a rerun or a resumed sweep) replaces its event file instead of
appending a second copy of every curve, and the new file is moved into place only once complete.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["check_tensorboard", "run_log_dir", "scalar_tag", "write_run"]

_EVENTS = "events.out.tfevents."


def check_tensorboard() -> None:
    """Raise ``ValueError`` (one line) if ``torch.utils.tensorboard`` cannot work (no ``tensorboard`` package)."""
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError:
        raise ValueError("--tensorboard: needs the tensorboard package: pip install 'shiftrl[tensorboard]'") from None


def scalar_tag(key: str) -> str:
    """TensorBoard tag of a record key: ``classifier_acc`` → ``classifier/acc``, ``eval_return`` → ``run/eval_return``."""
    for prefix in ("classifier", "learner"):
        if key.startswith(prefix + "_"):
            return f"{prefix}/{key[len(prefix) + 1 :]}"
    return f"run/{key}"


def run_log_dir(root: Path, record: Mapping[str, Any]) -> Path:
    """``root/<method>/seed<seed>``: the TensorBoard run of one record."""
    return Path(root) / str(record["method"]) / f"seed{int(record['seed'])}"


def write_run(root: str | os.PathLike[str], record: Mapping[str, Any]) -> Path:
    """Write the per-iteration scalars of one run record; returns the run's log directory."""
    from torch.utils.tensorboard import SummaryWriter

    target = run_log_dir(Path(root), record)
    target.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tb-", dir=target))
    try:
        writer = SummaryWriter(log_dir=str(tmp))
        try:
            for row in record.get("iterations", []):
                step = int(row["iteration"])
                for key, value in row.items():
                    if key == "iteration" or isinstance(value, bool) or not isinstance(value, int | float):
                        continue
                    writer.add_scalar(scalar_tag(key), float(value), global_step=step)
        finally:
            writer.close()
        for old in target.glob(_EVENTS + "*"):
            old.unlink()
        for new in tmp.glob(_EVENTS + "*"):
            os.replace(new, target / new.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return target
