"""Where a sweep's runs execute: in this process, in local worker processes, or as Ray tasks.

A sweep hands an engine *jobs*: each job is a list of resolved episode configs (one run, or
a batch of runs that :func:`~forte_torch.runner.batched.run_episodes` steps in lockstep),
and each job comes back as the list of its summaries. A job is a pure function of its
configs, so every engine gives the same summaries; only where and when they run differs.
The engine never decides what is finished: the sweep checks the run folders before it
submits anything, so resume works the same on every engine.

* ``local`` (default): ``workers == 1`` runs in this process; more uses a spawn process pool.
* ``ray``: each job is a Ray task (``num_cpus=1``). Without ``address`` Ray starts a local
  runtime with ``workers`` CPUs (default: all of them); with one (``"auto"``, ``"ray://head:10001"``, ``"HOST:6379"``)
  it joins that cluster, and ``workers`` caps the tasks in flight (default: the cluster's
  CPUs). On a cluster the run folders must be on a file system every node sees, and every
  node needs forte_torch installed (``pip install 'forte-torch[ray]'``).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from forte_torch.exceptions import ConfigError, did_you_mean

__all__ = ["ENGINES", "run_jobs"]

#: The sweep engines ``forte sweep --engine`` accepts.
ENGINES = ("local", "ray")

Job = list[dict[str, Any]]
JobFn = Callable[[Job], list[dict[str, Any]]]


def run_jobs(fn: JobFn, jobs: Sequence[Job], *, engine: str = "local", workers: int | None = None,
             address: str | None = None) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    """Run ``fn(job)`` for every job; yield ``(job index, fn(job))`` as each finishes.

    ``fn`` must be a module-level function (it is pickled by reference). Closing the
    iterator early (an exception, Ctrl-C) cancels the jobs not yet started.
    """
    if engine not in ENGINES:
        raise ConfigError(f"unknown sweep engine {engine!r}{did_you_mean(engine, ENGINES)}; "
                          f"available: {', '.join(ENGINES)}")
    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if address is not None and engine != "ray":
        raise ConfigError(f"--address joins a Ray cluster; it needs --engine ray (got engine {engine!r})")
    if engine == "ray":
        yield from _ray(fn, jobs, workers, address)
    elif (workers or 1) == 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            yield i, fn(job)
    else:
        yield from _pool(fn, jobs, workers or 1)


def _pool(fn: JobFn, jobs: Sequence[Job], workers: int) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending: dict[Future, int] = {}
        try:
            for i, job in enumerate(jobs):
                pending[pool.submit(fn, job)] = i
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    yield pending.pop(fut), fut.result()
        finally:
            for fut in pending:
                fut.cancel()


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigError("--engine ray needs Ray: pip install 'forte-torch[ray]'") from None
    return ray


def _ray(fn: JobFn, jobs: Sequence[Job], workers: int | None,
         address: str | None) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True,
                                  "logging_level": "warning"}
        if address is None:
            kwargs["num_cpus"] = workers or os.cpu_count() or 1
        else:
            kwargs["address"] = address
        try:
            ray.init(**kwargs)
        except ConnectionError as exc:
            raise ConfigError(f"cannot join the Ray cluster at {address!r}: {exc}") from None
        started = True
    try:
        limit = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        task = ray.remote(num_cpus=1, max_retries=0)(fn)
        pending: dict[Any, int] = {}
        queue = list(enumerate(jobs))[::-1]
        try:
            while queue or pending:
                while queue and len(pending) < limit:
                    i, job = queue.pop()
                    pending[task.remote(job)] = i
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    yield pending.pop(ref), ray.get(ref)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()
