"""Independent environment workers: each process collects or evaluates its own share with its own policy copy.

``AsyncVectorEnv`` steps its sub-environments in lock-step: every vector step waits for the slowest of them, and an
episode's reset (building a new highway scene) stalls the others. On 2 cores that caps the speed-up of highway-env
stepping at about 1.5×. :class:`EnvPool` instead ships the policy to ``n_workers`` persistent processes, each of
which runs :func:`shiftrl.data.collect` or :func:`shiftrl.evaluation.evaluate` on its own environment for its
quota; the parent only waits for the results and concatenates them, so nothing waits step by step.

What differs from stepping all copies from one process:

* Each worker acts with a **copy** of the policy, taken when the call starts. A policy that learns online (the
  graph behaviour policy of Algorithm 1 grows its graph in :meth:`observe`) learns from its own worker's
  transitions only during that call; the copies are discarded afterwards. In Algorithm 2 the graph is rebuilt from
  all collected data at every iteration, so nothing collected is lost — only the within-iteration sharing
  between workers.
* Random draws: worker ``i`` gets its own generator, seeded from the caller's ``rng``; a policy with a
  ``reseed(rng)`` method (:class:`~shiftrl.data.ReseedablePolicy`) is reseeded with a child of it, so copies never
  repeat each other's draws. Results are reproducible for a fixed ``n_workers`` and seed, and differ (like any
  change of parallelism) when ``n_workers`` changes.
* Counters a policy keeps (``counters()`` / ``add_counters()``, e.g. the graph hit rate) are summed back into the
  caller's policy.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import sys
import traceback
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np

from shiftrl._lifeline import Lifeline, exit_with_owner
from shiftrl.data.collect import Policy, ReseedablePolicy, collect
from shiftrl.data.dataset import TransitionDataset
from shiftrl.envs.vector import _check_copies_args, _make_seeded_env
from shiftrl.evaluation import EvalResult, evaluate

__all__ = ["EnvPool", "EnvPoolError"]


class EnvPoolError(RuntimeError):
    """A worker failed (its exception and traceback are in the message) or died."""


def _quotas(total: int, n: int) -> np.ndarray:
    """Split ``total`` into ``n`` shares differing by at most one, the larger ones first."""
    return np.full(n, total // n, dtype=np.int64) + (np.arange(n) < total % n)


def _worker(
    conn: Connection,
    lifeline: Connection,
    inherited_writer_fd: int | None,
    env_id: str,
    env_kwargs: dict[str, Any],
    seed: int,
) -> None:
    """Worker loop: build the environment once, then serve ``collect`` / ``evaluate`` requests until ``close``."""
    # A worker busy with a request would otherwise notice its owner's death only when it tries to answer, after
    # the whole quota. The lifeline follows the owner process; the parent-death signal would follow the parent
    # (a fork server, which lives as long as its children do, or one thread of the owner).
    exit_with_owner(lifeline, inherited_writer_fd)
    env = _make_seeded_env(env_id, env_kwargs, seed)
    try:
        while True:
            try:
                request = conn.recv_bytes()
            except EOFError:  # the parent went away
                return
            command, policy_blob, quota, worker_seed, options = pickle.loads(request)
            if command == "close":
                return
            try:
                policy = pickle.loads(policy_blob)
                if "torch" in sys.modules:  # one intra-op thread per worker: the workers already fill the cores
                    sys.modules["torch"].set_num_threads(1)
                env_seq, policy_seq = np.random.SeedSequence(worker_seed).spawn(2)
                if isinstance(policy, ReseedablePolicy):
                    policy.reseed(np.random.default_rng(policy_seq))
                rng = np.random.default_rng(env_seq)
                # Only this call's counts go back: the copy arrives with whatever the caller had counted already.
                before = policy.counters() if hasattr(policy, "counters") else None
                if command == "collect":
                    out: Any = collect(env, policy, quota, rng, info_keys=options["info_keys"])
                else:
                    out = evaluate(env, policy, quota, rng, options["collision_key"], options["max_steps"])
                counters = None
                if before is not None:
                    counters = {k: v - before.get(k, 0) for k, v in policy.counters().items()}
                conn.send_bytes(pickle.dumps(("ok", (out, counters))))
            except Exception as exc:  # report, keep serving: the parent decides what to do
                conn.send_bytes(pickle.dumps(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}")))
    finally:
        env.close()
        conn.close()


class EnvPool:
    """``n_workers`` processes, each holding one copy of ``env_id`` (worker ``i`` seeded with ``seed + i``).

    Pass it wherever :func:`~shiftrl.data.collect` or :func:`~shiftrl.evaluation.evaluate` take an environment:
    ``collect`` splits ``n_steps`` and ``evaluate`` splits ``n_episodes`` over the workers (shares differ by at most
    one), and each worker runs its share independently with a pickled copy of the policy (see the module
    docstring for what that changes). Use as a context manager, or call :meth:`close`, to stop the workers. If the
    process that made the pool dies without closing it (even by SIGKILL), the workers end too, busy or not.

    Args:
        env_id: a registered Gymnasium id (shiftrl's ids are registered in every worker).
        n_workers: processes; more than the cores only adds contention.
        seed: worker ``i``'s environment is seeded with ``seed + i`` at creation.
        env_kwargs: keyword arguments of ``gymnasium.make`` (e.g. ``{"config": {...}}``); must pickle.
        context: multiprocessing start method. ``forkserver`` (default) starts workers from a clean process, so
            they do not inherit the parent's torch thread pools or open files.
    """

    def __init__(
        self,
        env_id: str,
        n_workers: int,
        seed: int,
        env_kwargs: dict[str, Any] | None = None,
        *,
        context: str = "forkserver",
    ) -> None:
        _check_copies_args("EnvPool", "n_workers", n_workers, seed, env_kwargs)
        # Build one copy here: it checks the id and kwargs with a clear error before any process starts, and gives
        # the spaces.
        try:
            probe = _make_seeded_env(env_id, dict(env_kwargs or {}), seed)
        except gym.error.Error as exc:
            raise ValueError(f"EnvPool: cannot make environment {env_id!r}: {exc}") from exc
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        probe.close()
        self.env_id = env_id
        self.num_envs = n_workers
        ctx: Any = mp.get_context(context)  # typeshed: BaseContext lacks Process (the concrete contexts have it)
        self._conns: list[Connection] = []
        self._procs: list[Any] = []
        self._lifeline = Lifeline(ctx)
        # A forked child inherits the write end too and must close its copy; other start methods pass only the
        # read end.
        writer_fd = self._lifeline.writer_fd if ctx.get_start_method() == "fork" else None
        for i in range(n_workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(
                target=_worker,
                args=(child, self._lifeline.reader, writer_fd, env_id, dict(env_kwargs or {}), seed + i),
                daemon=True,
                name=f"EnvPool-{i}",
            )
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        self._closed = False

    @property
    def pids(self) -> list[int]:
        """Process ids of the workers (e.g. to read their CPU times)."""
        return [int(p.pid) for p in self._procs]

    def __repr__(self) -> str:
        return f"EnvPool({self.env_id!r}, n_workers={self.num_envs}{', closed' if self._closed else ''})"

    # ---------------------------------------------------------------- requests
    def _run(
        self, command: str, policy: Any, total: int, rng: np.random.Generator, options: dict[str, Any]
    ) -> list[Any]:
        if self._closed:
            raise EnvPoolError("EnvPool: the pool is closed")
        quotas = _quotas(total, self.num_envs)
        seeds = rng.integers(0, 2**63 - 1, size=self.num_envs)
        try:
            blob = pickle.dumps(policy)
        except Exception as exc:
            raise TypeError(
                f"EnvPool.{command}: the policy must pickle to reach the workers ({type(policy).__name__}: {exc})"
            ) from exc
        busy = [i for i in range(self.num_envs) if quotas[i] > 0]
        errors: list[str] = []
        sent = []
        for i in busy:  # send every request first, so the workers run at the same time
            try:
                self._conns[i].send_bytes(pickle.dumps((command, blob, int(quotas[i]), int(seeds[i]), options)))
                sent.append(i)
            except OSError:  # BrokenPipeError and friends: the worker is gone
                errors.append(self._died(i))
        results: list[Any] = []
        counters: list[dict[str, int]] = []
        for i in sent:
            try:
                status, payload = pickle.loads(self._conns[i].recv_bytes())
            except (EOFError, OSError):
                errors.append(self._died(i))
                continue
            if status == "ok":
                results.append(payload[0])
                if payload[1] is not None:
                    counters.append(payload[1])
            else:
                errors.append(f"worker {i}: {payload}")
        if errors:
            raise EnvPoolError(f"EnvPool.{command}: " + "\n".join(errors))
        if counters and hasattr(policy, "add_counters"):
            for c in counters:
                policy.add_counters(c)
        return results

    def _died(self, i: int) -> str:
        self._procs[i].join(timeout=1.0)
        return f"worker {i} died (exit code {self._procs[i].exitcode}); close this pool and make a new one"

    def collect(
        self, policy: Policy, n_steps: int, rng: np.random.Generator, info_keys: Sequence[str] | None = None
    ) -> TransitionDataset:
        """:func:`shiftrl.data.collect` over the workers: ``n_steps`` transitions, worker by worker in order.

        Each worker starts fresh episodes (its first reset is seeded from ``rng``); episode ids are renumbered so
        that episodes of different workers never share one.
        """
        if n_steps <= 0:
            raise ValueError(f"collect: n_steps must be positive, got {n_steps}")
        keys = None if info_keys is None else tuple(info_keys)
        parts = self._run("collect", policy, n_steps, rng, {"info_keys": keys})
        return TransitionDataset.concat_all(parts)

    def evaluate(
        self,
        policy: Policy,
        n_episodes: int,
        rng: np.random.Generator,
        collision_key: str = "collision",
        max_steps: int = 100_000,
    ) -> EvalResult:
        """:func:`shiftrl.evaluation.evaluate` over the workers: a fixed quota of episodes each, in worker order."""
        if n_episodes <= 0:
            raise ValueError(f"evaluate: n_episodes must be positive, got {n_episodes}")
        parts = self._run("evaluate", policy, n_episodes, rng, {"collision_key": collision_key, "max_steps": max_steps})
        return EvalResult(
            returns=np.concatenate([p.returns for p in parts]),
            lengths=np.concatenate([p.lengths for p in parts]),
            collisions=np.concatenate([p.collisions for p in parts]),
        )

    # ---------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Stop the workers (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for conn in self._conns:
            try:
                conn.send_bytes(pickle.dumps(("close", b"", 0, 0, {})))
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=1.0)
        for conn in self._conns:
            conn.close()
        self._lifeline.close()  # after the joins: it would kill a worker still shutting down

    def __enter__(self) -> EnvPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_closed", True) is False:
            self.close()
