"""The experiment runner: a grid of (config, seed) runs, in parallel, resumable, deterministic.

A *run* is a pure function ``run_fn(config, seed) -> record`` of a frozen config dataclass and a seed; the
record is a JSON-able dict (design.md: ``method, seed, final_score, collisions, target_interactions,
iterations``). :func:`run_sweep` executes a list of :class:`RunSpec` and keeps everything on disk::

    OUT/config.json          the resolved sweep: {"sweep": <sweep config>, "runs": [{run_id, seed, config}]}
    OUT/runs/<run_id>.json   one finished run (written atomically when it finishes): record + its config/seed
    OUT/runs/<run_id>.<name> files the run handed back (``artifacts``, e.g. ``policy.pt``), written just before
    OUT/errors/<run_id>.txt  traceback of a failed run (removed once the run succeeds)
    OUT/results.json         every finished record, in spec order (byte-identical for identical specs); a stopped
                             sweep leaves the ones finished so far
    OUT/timings.json         wall seconds per run — kept out of the records so those stay byte-identical

Resume: re-running skips every run whose file is valid for its spec. A file that is not valid JSON, is not
a run file, or was written for a different config/seed is reported by name (one line) and recomputed. Specs
outside ``compute`` are planned only: read when finished, never computed (a resume of a part of a sweep).

Provenance: each run file also says when the run finished (``finished``, UTC) and with which code (``code``:
shiftrl's version and, from a git checkout, the commit, ``+dirty`` with uncommitted changes under the package)
and on what (``platform``: Python, the CPU and the numerical packages' versions, which can round a record differently
at the same commit).
A run id names a config, not the code, so a resume also reuses runs made at other commits; it says how many.

Backends: ``local`` (default) — a process pool (``forkserver`` with torch preloaded, else ``spawn``; never
``fork``), one worker per core; ``ray`` — Ray tasks on ``ray.init(address=...)`` or on a local Ray with the
machine's cores; ``inline`` — sequentially in this process (debugging). Every backend runs a spec through the same :func:`execute_run`, which limits torch
to one thread, turns on deterministic torch algorithms and re-seeds the global RNGs (a safety net for
third-party code: results must not depend on which runs a worker executed before), so all backends give
byte-identical records.

Stopping: Ctrl-C (SIGINT, to this process or its whole process group) stops a ``local`` sweep at once — queued runs
are cancelled, running ones are ended and lost, finished ones are on disk — and KeyboardInterrupt propagates;
pool workers ignore SIGINT and leave that to this process. SIGTERM does the same when :func:`run_sweep` runs in
the main thread (a worker it reaches simply ends). If this process dies without a word (SIGKILL, the OOM
killer), its pool workers and fork server end with it (:mod:`shiftrl._lifeline`), and the resource tracker then
exits on its own: nothing of the sweep is left running.

Files beside the record: a ``run_fn`` may take an optional keyword argument ``artifacts``; it then receives a
dict to fill with ``{name: bytes}`` (e.g. ``{"policy.pt": ...}``, the trained policy). Each is written atomically
to ``OUT/runs/<run_id>.<name>`` *before* the run file, so a run file never points at a missing policy, and a run
killed in between is simply recomputed. The files are kept out of the record, which stays byte-identical.

Per-iteration progress: a ``run_fn`` may take an optional keyword argument ``progress``; it then receives
a callback ``progress(done, total)`` to call after each iteration, or ``None`` when nobody is watching
(plain-log mode, and Ray tasks). The callback only feeds the display; it never influences results::

    def run_transfer(config: TransferConfig, seed: int, progress: ProgressCallback | None = None) -> dict:
        for k in range(config.iterations):
            ...
            if progress is not None:
                progress(k + 1, config.iterations)
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import functools
import inspect
import json
import logging
import multiprocessing as mp
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import forkserver
from multiprocessing.connection import Connection
from pathlib import Path
from typing import IO, Any

from shiftrl._io import atomic_write_bytes, atomic_write_text
from shiftrl._lifeline import Lifeline, exit_with_owner, set_parent_death_signal
from shiftrl.config import config_id, to_dict

__all__ = [
    "PLATFORM_PACKAGES",
    "ProgressCallback",
    "RunFn",
    "RunSpec",
    "SweepError",
    "available_cores",
    "code_provenance",
    "execute_run",
    "grid",
    "load_run_file",
    "platform_provenance",
    "run_sweep",
]

ProgressCallback = Callable[[int, int], None]
"""``progress(done, total)``: called by a run function after each of its ``total`` iterations."""

RunFn = Callable[..., dict[str, Any]]
"""``run_fn(config, seed[, progress=callback][, artifacts=dict]) -> record``; a module-level (picklable) function."""

_ARTIFACT_NAME = re.compile(r"^[A-Za-z0-9_-]+(\.[A-Za-z0-9_-]+)*$")

_BACKENDS = ("local", "ray", "inline")
_ID_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


class SweepError(RuntimeError):
    """Some runs of a sweep failed; every other run finished and was saved."""


# --------------------------------------------------------------------------------------------------------
# Specs
# --------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: a frozen config dataclass and a seed."""

    config: Any
    """The run's frozen config dataclass (JSON-able; see :mod:`shiftrl.config`)."""
    seed: int
    """Seed of every random draw the run makes."""

    def __post_init__(self) -> None:
        cfg = self.config
        if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
            raise TypeError(f"RunSpec.config must be a dataclass instance, got {type(cfg).__name__}")
        if not type(cfg).__dataclass_params__.frozen:  # type: ignore[attr-defined]
            raise TypeError(f"RunSpec.config must be a frozen dataclass, {type(cfg).__name__} is not frozen")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"RunSpec.seed must be a non-negative int, got {self.seed!r}")

    @property
    def label(self) -> str:
        """Readable prefix of the run id: the config's ``method`` (or ``name``) field, else its class name."""
        for attr in ("method", "name"):
            value = getattr(self.config, attr, None)
            if isinstance(value, str) and value:
                return _ID_SAFE.sub("_", value)
        return type(self.config).__name__.lower()

    @functools.cached_property
    def run_id(self) -> str:
        """``<label>-s<seed>-<first 10 hex digits of config_id>``: derived from content only."""
        return f"{self.label}-s{self.seed}-{config_id(self.config)[:10]}"


def grid(configs: Sequence[Any], seeds: Sequence[int]) -> list[RunSpec]:
    """Every config × every seed, config-major (all seeds of the first config first)."""
    return [RunSpec(config=cfg, seed=seed) for cfg in configs for seed in seeds]


def available_cores() -> int:
    """Cores this process may use (CPU affinity where the OS exposes it)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


# --------------------------------------------------------------------------------------------------------
# Executing one run (in a worker, a Ray task, or inline)
# --------------------------------------------------------------------------------------------------------

_THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
_worker_queue: Any = None
"""Progress queue of a local-pool worker (set by its initializer); ``None`` elsewhere."""


def _init_pool_worker(progress_queue: Any, lifeline: Connection) -> None:
    """Local-pool worker initializer: end with the sweep, leave Ctrl-C to it, then :func:`_init_worker`."""
    # A terminal's Ctrl-C reaches every process of the group. The main process stops the pool itself; a worker
    # raising KeyboardInterrupt would print a traceback, or hand the exception back and start the next queued run.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Without these a SIGKILLed sweep leaves its workers blocked on the call queue forever (each holds a write end
    # of it), and they keep the fork server and the resource tracker alive. The parent-death signal covers the
    # fork server's death (which the main thread's end brings, see _pool_context); the lifeline covers the main
    # process directly, on any system and whichever thread started the fork server.
    set_parent_death_signal()
    exit_with_owner(lifeline)
    _init_worker(progress_queue)


def _init_worker(progress_queue: Any) -> None:
    """Worker set-up (local pool and Ray): single-threaded BLAS/torch before anything imports them."""
    global _worker_queue
    _worker_queue = progress_queue
    for name in _THREAD_ENV:
        os.environ[name] = "1"
    import torch

    torch.set_num_threads(1)
    with contextlib.suppress(RuntimeError):  # only settable before any inter-op work; fresh worker is fine
        torch.set_num_interop_threads(1)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        pass
    else:
        # numpy may have loaded its BLAS (with one thread per core) before the environment above was set.
        threadpool_limits(limits=1)
    # The first call imports torch._dynamo (~1 s): pay it here, not inside the first run's wall time.
    torch.use_deterministic_algorithms(True, warn_only=True)


def _accepts(run_fn: RunFn, name: str) -> bool:
    try:
        params = inspect.signature(run_fn).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(
        (p.name == name and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)) or p.kind is p.VAR_KEYWORD
        for p in params
    )


def _check_artifacts(files: Mapping[str, Any]) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    for name, data in files.items():
        if not isinstance(name, str) or not _ARTIFACT_NAME.match(name) or name == "json":
            raise ValueError(f"artifact name {name!r}: expected a file suffix such as 'policy.pt' (not 'json')")
        if not isinstance(data, bytes):
            raise TypeError(f"artifact {name!r}: expected bytes, got {type(data).__name__}")
        out[name] = data
    return out


@contextlib.contextmanager
def _deterministic(seed: int) -> Iterator[None]:
    """One torch thread, deterministic torch algorithms and re-seeded global RNGs; restored afterwards."""
    import random

    import numpy as np
    import torch

    threads = torch.get_num_threads()
    det = torch.are_deterministic_algorithms_enabled()
    det_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    py_state = random.getstate()
    np_state = np.random.get_state()  # noqa: NPY002 — saved only to be restored
    torch.set_num_threads(1)  # a different thread count can change float reduction order
    change_det = not (det and det_warn)
    if change_det:
        # warn_only: a missing deterministic kernel must not abort a long sweep (CPU kernels are deterministic).
        torch.use_deterministic_algorithms(True, warn_only=True)
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 — safety net for third-party code using the global RNG
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            yield
    finally:
        torch.set_num_threads(threads)
        if change_det:
            torch.use_deterministic_algorithms(det, warn_only=det_warn)
        random.setstate(py_state)
        np.random.set_state(np_state)  # noqa: NPY002


def execute_run(
    run_fn: RunFn, config: Any, seed: int, run_id: str, progress: ProgressCallback | None = None
) -> dict[str, Any]:
    """Run one spec under deterministic settings; never raises for a failing run.

    Returns ``{"ok": True, "record": <normalised record>, "files": {name: bytes}, "seconds": s}`` or
    ``{"ok": False, "error": "<Type: message>", "traceback": "...", "seconds": s}``.
    """
    start = time.perf_counter()
    files: dict[str, bytes] = {}
    try:
        kwargs: dict[str, Any] = {}
        if _accepts(run_fn, "progress"):
            kwargs["progress"] = progress
        if _accepts(run_fn, "artifacts"):
            kwargs["artifacts"] = files
        with _deterministic(seed):
            record = run_fn(config, seed, **kwargs)
        normalised = _normalise_record(record, run_id)
        files = _check_artifacts(files)
    except Exception as exc:
        return {
            "ok": False,
            "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
            "traceback": traceback.format_exc(),
            "seconds": time.perf_counter() - start,
        }
    return {"ok": True, "record": normalised, "files": files, "seconds": time.perf_counter() - start}


def _normalise_record(record: Any, run_id: str) -> dict[str, Any]:
    """A JSON round trip (tuples → lists, numpy scalars rejected) so fresh and resumed records are identical."""
    if not isinstance(record, Mapping):
        raise TypeError(f"run function must return a dict record, got {type(record).__name__}")
    if "run_id" in record and record["run_id"] != run_id:
        raise ValueError(f"record has run_id {record['run_id']!r}, expected {run_id!r}")
    try:
        text = json.dumps({"run_id": run_id, **record}, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"record is not JSON-able ({exc}); convert numpy values with float()/int()") from None
    out: dict[str, Any] = json.loads(text)
    return out


def _pool_task(run_fn: RunFn, config: Any, seed: int, run_id: str, with_progress: bool) -> dict[str, Any]:
    q = _worker_queue
    callback: ProgressCallback | None = None
    if with_progress and q is not None:
        q.put((run_id, 0, 0))  # "started": lets the display add a row before the first iteration ends

        def callback(done: int, total: int) -> None:
            q.put((run_id, int(done), int(total)))

    return execute_run(run_fn, config, seed, run_id, callback)


_ray_worker_ready = False


def _ray_task(run_fn: RunFn, config: Any, seed: int, run_id: str) -> dict[str, Any]:
    global _ray_worker_ready
    if not _ray_worker_ready:  # Ray reuses worker processes: set them up once, like the local pool does
        _init_worker(None)
        _ray_worker_ready = True
    return execute_run(run_fn, config, seed, run_id, None)


# --------------------------------------------------------------------------------------------------------
# Run files
# --------------------------------------------------------------------------------------------------------


def _dumps(obj: Any) -> str:
    return json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


@functools.cache
def code_provenance() -> dict[str, str]:
    """The code this process runs: ``{"shiftrl": version, "commit": ...}``. The commit is git's ``HEAD`` of the
    checkout the package is imported from, with ``+dirty`` if files under the package differ from it, and empty
    where there is no checkout (an installed wheel) or no git.

    Read once per process, and by :func:`run_sweep` before its first run, when the sweep's code has been imported:
    a commit made while the sweep runs is not what its runs ran, and does not reach their run files."""
    from shiftrl import __version__

    package = Path(__file__).resolve().parents[1]

    def git(*args: str) -> str:
        done = subprocess.run(["git", "-C", str(package), *args], capture_output=True, text=True, timeout=10)
        return done.stdout.strip() if done.returncode == 0 else ""

    try:
        commit = git("rev-parse", "HEAD")
        if commit and git("status", "--porcelain", "--", "."):
            commit += "+dirty"
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return {"shiftrl": __version__, "commit": commit}


PLATFORM_PACKAGES = ("numpy", "scipy", "torch", "gymnasium", "highway-env", "mujoco", "scikit-learn")
"""The installed packages whose versions :func:`platform_provenance` records: those that compute a record's
numbers, and that ``pyproject.toml`` bounds from below only."""


_VECTOR_EXTENSIONS = ("avx512f", "avx2", "avx", "sse4_2", "asimd")


@functools.cache
def platform_provenance() -> dict[str, str]:
    """What can change a record at the same commit (docs/results.md, "what reproduces where"): ``{"python": ...,
    "machine": ..., "cpu": ..., "cpu_vector": ..., <package>: version for each of PLATFORM_PACKAGES}``. The CPU is
    the first ``model name`` of ``/proc/cpuinfo`` (else ``platform.processor()``) and ``cpu_vector`` the widest of
    its vector extensions (``avx512f``, ``avx2``, ...; ``""`` where unknown); a package not installed is ``""``.
    Constant for a process, so computed once; nothing is imported."""
    import platform
    from importlib import metadata

    cpu, flags = platform.processor(), set[str]()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            first = info.read().split("\n\n")[0]  # the first processor's block
        pairs = (line.split(":", 1) for line in first.splitlines() if ":" in line)
        fields = {key.strip(): value.strip() for key, value in pairs}
        cpu, flags = fields.get("model name", cpu), set(fields.get("flags", "").split())
    except OSError:
        pass
    # torch's CPU kernels are chosen by the widest vector instructions the CPU has: the likeliest source of rounding
    # that differs between two machines at the same commit.
    vector = next((name for name in _VECTOR_EXTENSIONS if name in flags), "")
    versions = {}
    for name in PLATFORM_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = ""
    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpu": cpu,
        "cpu_vector": vector,
        **versions,
    }


def _run_file_payload(
    spec: RunSpec, record: dict[str, Any], seconds: float, code: dict[str, str], platform: dict[str, str]
) -> dict[str, Any]:
    from shiftrl.report import RUN_FILE_FORMAT

    return {
        "format": RUN_FILE_FORMAT,
        "run_id": spec.run_id,
        "seed": spec.seed,
        "config_id": config_id(spec.config),
        "config": to_dict(spec.config),
        "record": record,
        "wall_seconds": round(seconds, 3),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "code": code,
        "platform": platform,
    }


def _other_code(payloads: Sequence[Mapping[str, Any]], here: str) -> str:
    """`` (K of them made at other code: ...)`` for reused runs whose recorded commit is not ``here``, this
    process's; or '' (also where this process's commit is unknown)."""

    def commit(payload: Mapping[str, Any]) -> str:
        code = payload.get("code")
        return str(code.get("commit") or "unrecorded") if isinstance(code, dict) else "unrecorded"

    other = [c for c in map(commit, payloads) if c != here]
    if not here or not other:
        return ""
    short = sorted({c if c == "unrecorded" else c[:7] + ("+dirty" if c.endswith("+dirty") else "") for c in other})
    shown = ", ".join(short[:3]) + (", ..." if len(short) > 3 else "")
    return f" ({len(other)} of them made at other code: {shown})"


def load_run_file(path: Path, spec: RunSpec | None = None) -> tuple[dict[str, Any] | None, str | None]:
    """Read ``OUT/runs/<run_id>.json``: ``(payload, None)`` if valid (for ``spec``), else ``(None, reason)``."""
    from shiftrl.report import read_run_file  # lazy: numpy must not load in a worker before _init_worker

    if spec is None:
        return read_run_file(path)
    return read_run_file(path, seed=spec.seed, config=to_dict(spec.config))


# --------------------------------------------------------------------------------------------------------
# Display
# --------------------------------------------------------------------------------------------------------


class _Display:
    """Rich progress over runs (and iterations within runs) for a terminal; plain lines otherwise."""

    def __init__(
        self, total: int, resumed: int, *, rich_display: bool, stream: IO[str], to_compute: int | None = None
    ) -> None:
        self.total = total
        self.finished = resumed
        self.stream = stream
        # For the plain lines' time left: runs this call computes, how many are done, and since when.
        self._to_compute = total - resumed if to_compute is None else to_compute
        self._computed = 0
        self._start = time.perf_counter()
        self._progress: Any = None
        self._overall: Any = None
        self._rows: dict[str, Any] = {}
        self._lock = threading.Lock()
        if rich_display:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._progress = Progress(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=Console(file=stream),
            )
            # Runs planned but not this call's to compute never finish here: the bar ends at what this call can do.
            self._overall = self._progress.add_task("runs", total=resumed + self._to_compute, completed=resumed)

    def __enter__(self) -> _Display:
        if self._progress is not None:
            self._progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()

    @property
    def rich(self) -> bool:
        return self._progress is not None

    def message(self, text: str) -> None:
        if self._progress is not None:
            self._progress.console.print(text, markup=False, highlight=False)
        else:
            print(text, file=self.stream, flush=True)

    def iteration(self, run_id: str, done: int, total: int) -> None:
        if self._progress is None:
            return
        with self._lock:
            row = self._rows.get(run_id)
            if row is None:
                row = self._progress.add_task(f"  {run_id}", total=total or None)
                self._rows[run_id] = row
            self._progress.update(row, completed=done, total=total or None)

    def time_left(self) -> str:
        """``", about 2 h 5 min left"`` at the rate this call's runs have finished so far (wall time, so it counts
        the workers); empty before the first or after the last."""
        left = self._to_compute - self._computed
        if self._computed == 0 or left <= 0:
            return ""
        seconds = (time.perf_counter() - self._start) / self._computed * left
        minutes = round(seconds / 60)
        if minutes < 1:
            return ", under a minute left"
        hours, minutes = divmod(minutes, 60)
        return f", about {hours} h {minutes} min left" if hours else f", about {minutes} min left"

    def run_done(self, run_id: str, result: Mapping[str, Any]) -> None:
        self.finished += 1
        self._computed += 1
        with self._lock:
            row = self._rows.pop(run_id, None)
            if self._progress is not None:
                if row is not None:
                    self._progress.remove_task(row)
                self._progress.update(self._overall, completed=self.finished)
        if result["ok"]:
            score = result["record"].get("final_score")
            extra = f" final_score={score:.4g}" if isinstance(score, (int, float)) else ""
            text = f"[{self.finished}/{self.total}] {run_id} done in {result['seconds']:.1f}s{extra}{self.time_left()}"
        else:
            text = f"[{self.finished}/{self.total}] {run_id} FAILED: {result['error']}"
        if self._progress is None or not result["ok"]:
            self.message(text)


# --------------------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _sweep_lock(out_dir: Path) -> Iterator[None]:
    # flock is released by the kernel when the process dies (even by SIGKILL), so a resume never deadlocks.
    with (out_dir / ".lock").open("w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(f"another sweep is already running in {out_dir}") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _check_specs(specs: Sequence[RunSpec]) -> list[str]:
    ids: list[str] = []
    seen: dict[str, int] = {}
    for i, spec in enumerate(specs):
        if not isinstance(spec, RunSpec):
            raise TypeError(f"specs[{i}] must be a RunSpec, got {type(spec).__name__}")
        rid = spec.run_id
        if rid in seen:
            raise ValueError(f"specs[{i}] duplicates specs[{seen[rid]}] (run id {rid})")
        seen[rid] = i
        ids.append(rid)
    return ids


def _sweep_config_json(sweep_config: Any) -> Any:
    if sweep_config is None:
        return None
    if dataclasses.is_dataclass(sweep_config) and not isinstance(sweep_config, type):
        return to_dict(sweep_config)
    if isinstance(sweep_config, Mapping):
        return json.loads(json.dumps(dict(sweep_config), allow_nan=False))
    raise TypeError(f"sweep_config must be a dataclass, a mapping or None, got {type(sweep_config).__name__}")


def run_sweep(
    run_fn: RunFn,
    specs: Sequence[RunSpec],
    out_dir: str | Path,
    *,
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    sweep_config: Any = None,
    progress: bool | None = None,
    quiet: bool = False,
    on_record: Callable[[RunSpec, dict[str, Any]], None] | None = None,
    stream: IO[str] | None = None,
    compute: Collection[str] | None = None,
) -> list[dict[str, Any]]:
    """Run every spec not finished yet in ``out_dir`` and return all records, in spec order.

    Args:
        run_fn: module-level ``run_fn(config, seed[, progress=cb]) -> record`` (pickled to the workers).
        specs: the runs; run ids must be distinct.
        out_dir: output directory (layout in the module docstring); created if missing.
        backend: ``"local"`` (process pool), ``"ray"`` or ``"inline"``.
        address: Ray cluster address (``backend="ray"`` only); ``None`` starts a local Ray.
        workers: parallel runs; default one per available core (local Ray: its CPU count).
        sweep_config: the resolved sweep-level config, stored in ``OUT/config.json``.
        progress: rich display (``True``), plain lines (``False``) or auto (``None``: rich when ``stream``
            is a terminal and not ``quiet``).
        quiet: never use the rich display (plain lines only).
        on_record: called in this process as ``on_record(spec, record)`` for every newly finished run.
        stream: where progress goes (default ``sys.stdout``).
        compute: run ids of ``specs`` this call may compute (default: all). The other specs stay in the plan
            (``config.json``) and their finished records are read, but they are never computed here: a resume
            that names fewer runs than the directory plans keeps the rest of its sweep.

    Raises:
        SweepError: if any run failed (after all others finished and were saved) or a worker died.
    """
    if backend not in _BACKENDS:
        raise ValueError(f"unknown backend {backend!r} (valid: {', '.join(_BACKENDS)})")
    if address is not None and backend != "ray":
        raise ValueError(f"address is only used by the ray backend, got backend={backend!r}")
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise ValueError(f"workers must be a positive int, got {workers!r}")
    if not callable(run_fn):
        raise TypeError(f"run_fn must be callable, got {type(run_fn).__name__}")
    run_ids = _check_specs(specs)
    computable = set(run_ids) if compute is None else set(compute)
    if not computable <= set(run_ids):
        unknown = sorted(computable - set(run_ids))
        raise ValueError(f"compute: {len(unknown)} run id(s) are not among the specs, e.g. {unknown[0]!r}")
    stream = sys.stdout if stream is None else stream
    out = Path(out_dir)
    runs_dir = out / "runs"
    errors_dir = out / "errors"
    runs_dir.mkdir(parents=True, exist_ok=True)

    sweep_start = time.perf_counter()
    # Before any run: the code and packages this process imported, not what HEAD says when the first run ends.
    code, platform_info = code_provenance(), platform_provenance()
    with _sweep_lock(out), _sigterm_as_ctrl_c():
        # Temp files left by a process killed mid-write are never valid run files.
        for stale in runs_dir.glob(".*.tmp"):
            stale.unlink(missing_ok=True)
        plan = [
            {"run_id": rid, "seed": spec.seed, "config": to_dict(spec.config)}
            for rid, spec in zip(run_ids, specs, strict=True)
        ]
        atomic_write_text(out / "config.json", _dumps({"sweep": _sweep_config_json(sweep_config), "runs": plan}))

        payloads: dict[str, dict[str, Any]] = {}
        pending: list[RunSpec] = []
        for rid, spec in zip(run_ids, specs, strict=True):
            path = runs_dir / f"{rid}.json"
            if not path.exists():
                if rid in computable:
                    pending.append(spec)
                continue
            payload, reason = load_run_file(path, spec)
            if payload is None:
                action = "recomputing" if rid in computable else "left out (not this call's to compute)"
                print(f"{path}: {reason}; {action}", file=sys.stderr, flush=True)
                if rid in computable:
                    pending.append(spec)
            else:
                payloads[rid] = payload
        # Dispatch the runs of one seed one after another (stable: methods keep their order within a seed): the
        # runs of a seed share their data, and a worker keeps the last seed's data (e.g. the gridworld's source
        # set), so it builds them once per seed instead of once per run. Records come back in spec order anyway.
        pending.sort(key=lambda spec: spec.seed)

        use_rich = (stream.isatty() and not quiet) if progress is None else (progress and not quiet)
        failures: list[tuple[str, str]] = []

        def finish(spec: RunSpec, result: dict[str, Any], display: _Display) -> None:
            rid = spec.run_id
            if result["ok"]:
                # Artifacts first: a run file on disk always has its files beside it.
                for name, data in result.get("files", {}).items():
                    atomic_write_bytes(runs_dir / f"{rid}.{name}", data)
                payload = _run_file_payload(spec, result["record"], result["seconds"], code, platform_info)
                atomic_write_text(runs_dir / f"{rid}.json", _dumps(payload))
                (errors_dir / f"{rid}.txt").unlink(missing_ok=True)
                payloads[rid] = payload
            else:
                atomic_write_text(errors_dir / f"{rid}.txt", result["traceback"])
                failures.append((rid, result["error"]))
            display.run_done(rid, result)
            if result["ok"] and on_record is not None:
                on_record(spec, result["record"])

        with _Display(
            len(specs), len(payloads), rich_display=use_rich, stream=stream, to_compute=len(pending)
        ) as display:
            if payloads:
                reused = _other_code(list(payloads.values()), code["commit"])
                display.message(f"resuming: {len(payloads)} of {len(specs)} runs already finished in {out}{reused}")
            if len(computable) < len(run_ids):
                others = [rid for rid in run_ids if rid not in computable]
                done = sum(rid in payloads for rid in others)
                display.message(
                    f"planned but not computed by this call: {len(others)} of the {len(specs)} runs "
                    f"({done} of them finished)"
                )
            try:
                if pending:
                    if backend == "inline":
                        _run_inline(run_fn, pending, display, finish)
                    elif backend == "local":
                        _run_local(run_fn, pending, workers, display, finish)
                    else:
                        _run_ray(run_fn, pending, workers, address, display, finish)
            finally:
                # Also when stopped (Ctrl-C, SIGTERM): the summaries then hold the runs finished so far, and a
                # resume rewrites them whole.
                records = [payloads[rid]["record"] for rid in run_ids if rid in payloads]
                atomic_write_text(out / "results.json", _dumps(records))
                timings = {rid: payloads[rid]["wall_seconds"] for rid in run_ids if rid in payloads}
                atomic_write_text(out / "timings.json", _dumps(timings))
            computed = len(pending) - len(failures)
            display.message(
                f"{len(records)} of {len(specs)} runs finished ({computed} computed now, {len(failures)} failed) "
                f"in {time.perf_counter() - sweep_start:.1f}s -> {out / 'results.json'}"
            )

    if failures:
        lines = "\n".join(f"  {rid}: {err} (traceback: {errors_dir / (rid + '.txt')})" for rid, err in failures)
        raise SweepError(f"{len(failures)} of {len(specs)} runs failed:\n{lines}")
    return records


_Finish = Callable[[RunSpec, dict[str, Any], _Display], None]


def _run_inline(run_fn: RunFn, pending: Sequence[RunSpec], display: _Display, finish: _Finish) -> None:
    for spec in pending:
        rid = spec.run_id

        def callback(done: int, total: int, rid: str = rid) -> None:
            display.iteration(rid, done, total)

        result = execute_run(run_fn, spec.config, spec.seed, rid, callback if display.rich else None)
        finish(spec, result, display)


_PRELOAD = ["torch", "torch._inductor.config", "shiftrl.experiments.runner"]


def _pool_context() -> Any:
    """``forkserver`` (torch preloaded once, workers fork from that clean server) where available, else spawn.

    Never plain ``fork``: forking a parent that has started torch/OpenMP threads can deadlock the child.
    The fork server itself has only imported torch — no thread pool has run — so forking it is safe.

    Called from the main thread, this starts the fork server (unless one runs) with :mod:`shiftrl._tie_fork_server`
    preloaded, so that the kernel kills it when this process ends (and with it the workers, whose parent it is).
    Only then and only here: the parent-death signal follows the starting *thread*, and the main thread's end is
    the process's; a fork server started later, by another thread, is left untied and ends by the lifelines.
    """
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    if threading.current_thread() is threading.main_thread():
        ctx.set_forkserver_preload([*_PRELOAD, "shiftrl._tie_fork_server"])
        try:
            forkserver.ensure_running()
        finally:
            ctx.set_forkserver_preload(_PRELOAD)
    else:
        ctx.set_forkserver_preload(_PRELOAD)
    return ctx


def _run_local(
    run_fn: RunFn, pending: Sequence[RunSpec], workers: int | None, display: _Display, finish: _Finish
) -> None:
    n_workers = min(workers or available_cores(), len(pending))
    ctx = _pool_context()
    with_progress = display.rich and _accepts(run_fn, "progress")
    progress_queue = ctx.Queue() if with_progress else None
    lifeline = Lifeline(ctx)
    stop = threading.Event()

    def drain() -> None:
        assert progress_queue is not None
        while not stop.is_set():
            try:
                rid, done, total = progress_queue.get(timeout=0.1)
            except queue.Empty:
                continue
            display.iteration(rid, done, total)

    drainer = threading.Thread(target=drain, daemon=True) if with_progress else None
    if drainer is not None:
        drainer.start()
    pool: ProcessPoolExecutor | None = None
    try:
        pool = ProcessPoolExecutor(
            max_workers=n_workers,
            mp_context=ctx,
            initializer=_init_pool_worker,
            initargs=(progress_queue, lifeline.reader),
        )
        futures: dict[Future[dict[str, Any]], RunSpec] = {
            pool.submit(_pool_task, run_fn, spec.config, spec.seed, spec.run_id, with_progress): spec
            for spec in pending
        }
        not_done = set(futures)
        order = {spec.run_id: i for i, spec in enumerate(pending)}
        while not_done:
            done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
            # Finish in spec order within a batch so logs and callbacks are reproducible.
            for fut in sorted(done, key=lambda f: order[futures[f].run_id]):
                try:
                    result = fut.result()
                except BrokenProcessPool:
                    raise SweepError(
                        f"a worker process died while running {futures[fut].run_id} "
                        "(killed or out of memory); finished runs are saved, rerun to resume"
                    ) from None
                finish(futures[fut], result, display)
        pool.shutdown(wait=True)
    except BaseException:
        # Ctrl-C, a dead worker or a failing callback: what still runs would be lost anyway, so end it now
        # instead of waiting (the executor's own shutdown waits for every running and queued run).
        if pool is not None:
            with _stop_signals_ignored():
                _stop_now(pool)
        raise
    finally:
        stop.set()
        if drainer is not None:
            drainer.join()
        if progress_queue is not None:
            progress_queue.close()
            progress_queue.join_thread()
        lifeline.close()  # last: a worker still tied to it would be killed


@contextlib.contextmanager
def _signal_handlers(handlers: Mapping[signal.Signals, Any]) -> Iterator[None]:
    """``handlers`` in place for the block, the previous ones restored after it. Main thread only (signals are
    handled there, and only there can a handler be changed); elsewhere the block runs with the handlers as they are."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, handler) for sig, handler in handlers.items()}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _stop_signals_ignored() -> contextlib.AbstractContextManager[None]:
    """A second Ctrl-C or SIGTERM must not interrupt the clean-up the first one started."""
    return _signal_handlers({signal.SIGINT: signal.SIG_IGN, signal.SIGTERM: signal.SIG_IGN})


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _sigterm_as_ctrl_c() -> contextlib.AbstractContextManager[None]:
    """SIGTERM (``kill``, ``timeout``, a batch scheduler's stop) stops a sweep as Ctrl-C does: KeyboardInterrupt
    in this process, so that the running runs are ended and the summaries written."""
    return _signal_handlers({signal.SIGTERM: _raise_interrupt})


def _stop_now(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued runs, end the running ones (SIGTERM, then SIGKILL) and reap the pool's processes."""
    # Python 3.11's executor cannot stop running work (3.14 adds terminate_workers): take its processes and
    # manager thread before shutdown() forgets them.
    processes: list[Any] = list((getattr(pool, "_processes", None) or {}).values())
    manager: threading.Thread | None = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        with contextlib.suppress(OSError, ValueError):  # already gone, or already reaped and closed
            proc.terminate()
    deadline = time.monotonic() + 2.0
    for proc in processes:
        with contextlib.suppress(ValueError):
            proc.join(timeout=max(0.0, deadline - time.monotonic()))
            if proc.is_alive():  # SIGTERM handled or blocked by the run function
                proc.kill()
                proc.join(timeout=1.0)
    # Once its workers are gone the manager thread marks the running futures failed and exits; joining it here
    # keeps that from happening at interpreter exit.
    if manager is not None:
        manager.join(timeout=2.0)


def _run_ray(
    run_fn: RunFn,
    pending: Sequence[RunSpec],
    workers: int | None,
    address: str | None,
    display: _Display,
    finish: _Finish,
) -> None:
    try:
        import ray
    except ImportError:
        raise SweepError("backend 'ray' needs Ray: pip install 'shiftrl[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        if address is None:
            # Local Ray: workers must import the run function's module exactly like this process does.
            pythonpath = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
            ray.init(
                num_cpus=workers or available_cores(),
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.WARNING,
                runtime_env={"env_vars": {"PYTHONPATH": pythonpath}},
            )
        else:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        refs = {
            remote.remote(run_fn, spec.config, spec.seed, spec.run_id): spec  # one ObjectRef per spec
            for spec in pending
        }
        waiting = list(refs)
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            for ref in done:
                spec = refs[ref]
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    result = {
                        "ok": False,
                        "error": f"Ray task failed: {str(exc).splitlines()[0]}",
                        "traceback": str(exc),
                        "seconds": 0.0,
                    }
                finish(spec, result, display)
    finally:
        if started_here:
            ray.shutdown()
