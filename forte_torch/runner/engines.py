"""Where a sweep's runs execute: in this process, in local worker processes, or as Ray tasks.

A sweep hands an engine *jobs*: each job is a list of resolved episode configs (one run, or
a batch of runs that :func:`~forte_torch.runner.loop.run_episodes` steps in lockstep),
and each job comes back as the list of its summaries. A job is a pure function of its
configs, so every engine gives the same summaries; only where and when they run differs.
The engine never decides what is finished: the sweep checks the run folders before it
submits anything, so resume works the same on every engine.

* ``local`` (default): ``workers == 1`` runs in this process; more uses a spawn process pool.
  A worker process that dies (killed, or crashed outside Python) breaks the pool: every job
  it had not finished is retried once, each in a fresh process of its own, and a job whose
  process dies again is *lost*: its result is ``lost(job, why)`` (the sweep makes each of
  its runs an ``error`` run), so the other jobs still finish. One warning line is logged.
* Ctrl-C (local pool): the pool's worker processes ignore SIGINT (they are started with it
  ignored, so a terminal's Ctrl-C reaches only the sweep's own process, which prints no
  traceback from them); the interrupted sweep kills them at once and ends, so nothing keeps
  running. The runs they had finished are in their run folders, which the sweep reads back.
  A worker whose sweep process is killed outright (SIGTERM, SIGKILL) exits within a second.
* ``ray``: each job is a Ray task (``num_cpus=1``). Without ``address`` Ray starts a local
  runtime with ``workers`` CPUs (default: all of them); with one (``"auto"``, ``"ray://head:10001"``, ``"HOST:6379"``)
  it joins that cluster, and ``workers`` caps the tasks in flight (default: the cluster's
  CPUs). On a cluster the run folders must be on a file system every node sees, and every
  node needs forte_torch installed (``pip install 'forte-torch[ray]'``).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from forte_torch._procs import exit_with_parent
from forte_torch.exceptions import ConfigError, did_you_mean

__all__ = ["ENGINES", "run_jobs"]

#: The sweep engines ``forte sweep --engine`` accepts.
ENGINES = ("local", "ray")

Job = list[dict[str, Any]]
JobFn = Callable[[Job], list[dict[str, Any]]]
LostFn = Callable[[Job, str], list[dict[str, Any]]]

_log = logging.getLogger(__name__)

#: Why a lost job is lost (the ``why`` passed to ``lost``).
WORKER_DIED = ("its worker process died (killed, or crashed outside Python), "
               "and again when retried in a fresh process")


def run_jobs(fn: JobFn, jobs: Sequence[Job], *, engine: str = "local", workers: int | None = None,
             address: str | None = None,
             lost: LostFn | None = None) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    """Run ``fn(job)`` for every job; yield ``(job index, fn(job))`` as each finishes.

    ``fn`` must be a module-level function (it is pickled by reference). Closing the
    iterator early (an exception, Ctrl-C) cancels the jobs not yet started. ``lost``
    (local process pool): the result of a job whose worker process died on its try and on
    its retry, ``lost(job, why)``; None: such a job raises ``BrokenProcessPool``.
    """
    if engine not in ENGINES:
        raise ConfigError(f"unknown sweep engine {engine!r}{did_you_mean(engine, ENGINES)}; "
                          f"available: {', '.join(ENGINES)}")
    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if address is not None and engine != "ray":
        raise ConfigError(f"--address joins a Ray cluster; it needs --engine ray (got engine {engine!r})")
    if engine == "ray":
        yield from _ray(fn, jobs, workers, address, lost)
    elif (workers or 1) == 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            yield i, fn(job)
    else:
        yield from _pool(fn, jobs, workers or 1, lost)


@contextlib.contextmanager
def _children_ignore_sigint() -> Iterator[None]:
    """Processes started inside the block ignore SIGINT for their whole life (SIG_IGN is
    inherited through exec, and Python then installs no KeyboardInterrupt handler). A Ctrl-C
    that arrives meanwhile is held (the signal is blocked, so Linux keeps it pending) and
    delivered to this process when the block ends. Off the main thread, or where signals
    cannot be blocked, the block does nothing."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _exit_with_parent(sweep_pid: int) -> None:
    """A pool worker's initializer: exit when the sweep's process ``sweep_pid`` is gone
    (killed by SIGTERM or SIGKILL, which no handler of it sees; also before the worker got
    this far), so that no worker outlives its sweep."""
    exit_with_parent("forte-sweep-parent", parent=sweep_pid)


def _submit(pool: ProcessPoolExecutor, fn: JobFn, job: Job) -> Future:
    """``pool.submit(fn, job)``; a worker process it starts ignores SIGINT."""
    with _children_ignore_sigint():
        return pool.submit(fn, job)


def _abandon(pool: ProcessPoolExecutor, before: set[Any]) -> None:
    """Stop ``pool`` now: kill the worker processes it started (the processes this one
    started since ``before``), then let it go without waiting for its jobs. No future is
    cancelled: the pool marks every unfinished one broken itself (cancelling them as well
    trips CPython's pool manager, which then never finishes)."""
    for proc in set(mp.active_children()) - before:
        with contextlib.suppress(OSError, ValueError):
            proc.kill()
    pool.shutdown(wait=False)
    for proc in set(mp.active_children()) - before:
        proc.join(timeout=5.0)


def _pool(fn: JobFn, jobs: Sequence[Job], workers: int,
          lost: LostFn | None = None) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    """One shared pool; if a worker dies, the jobs it left unfinished are retried (below).
    Closed early (an exception, Ctrl-C, the consumer stops), its workers are killed."""
    ctx = mp.get_context("spawn")
    broken: list[int] = []
    before = set(mp.active_children())
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_exit_with_parent,
                               initargs=(os.getpid(),))
    pending: dict[Future, int] = {}
    try:
        for i, job in enumerate(jobs):
            pending[_submit(pool, fn, job)] = i
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                i = pending.pop(fut)
                try:
                    out = fut.result()
                except BrokenProcessPool:
                    broken.append(i)  # this job's worker, or a sibling's, died
                    continue
                yield i, out
    except BaseException:  # GeneratorExit, KeyboardInterrupt, an error of the consumer
        _abandon(pool, before)
        raise
    pool.shutdown(wait=True)
    if broken:
        _log.warning("sweep engine: a worker process died (killed, or crashed outside Python); "
                     "retrying the %d job(s) it left unfinished, each in a fresh process",
                     len(broken))
        yield from _alone(fn, jobs, sorted(broken), workers, ctx, lost)


def _alone(fn: JobFn, jobs: Sequence[Job], todo: list[int], workers: int, ctx: Any,
           lost: LostFn | None) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    """Each job in a one-process pool of its own (up to ``workers`` at a time), so a job
    whose process dies takes no other job with it: that job is ``lost``."""
    queue = todo[::-1]
    running: dict[Future, tuple[int, ProcessPoolExecutor]] = {}
    before = set(mp.active_children())
    try:
        while queue or running:
            while queue and len(running) < workers:
                i = queue.pop()
                solo = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_exit_with_parent,
                               initargs=(os.getpid(),))
                running[_submit(solo, fn, jobs[i])] = (i, solo)
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                i, solo = running.pop(fut)
                solo.shutdown(wait=True)
                try:
                    out = fut.result()
                except BrokenProcessPool:
                    if lost is None:
                        raise
                    out = lost(jobs[i], WORKER_DIED)
                yield i, out
    except BaseException:
        for _, solo in running.values():
            _abandon(solo, before)
        raise


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigError("--engine ray needs Ray: pip install 'forte-torch[ray]'") from None
    return ray


def _ray(fn: JobFn, jobs: Sequence[Job], workers: int | None, address: str | None,
         lost: LostFn | None = None) -> Iterator[tuple[int, list[dict[str, Any]]]]:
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
        # max_retries: a task whose worker process dies is run once more (a Python exception
        # is not retried: fn turns it into an error summary itself)
        task = ray.remote(num_cpus=1, max_retries=1)(fn)
        died = (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                ray.exceptions.ObjectLostError)
        pending: dict[Any, int] = {}
        queue = list(enumerate(jobs))[::-1]
        try:
            while queue or pending:
                while queue and len(pending) < limit:
                    i, job = queue.pop()
                    pending[task.remote(job)] = i
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    i = pending.pop(ref)
                    try:
                        out = ray.get(ref)
                    except died:
                        if lost is None:
                            raise
                        _log.warning("sweep engine: the Ray worker of job %d died, and again on its "
                                     "retry; it is a lost job", i)
                        out = lost(jobs[i], WORKER_DIED)
                    yield i, out
        finally:
            if pending and not started:  # a cluster's tasks outlive us: cancel those not done
                try:
                    _, still = ray.wait(list(pending), num_returns=len(pending), timeout=0)
                    for ref in still:
                        ray.cancel(ref, force=True)
                except Exception as exc:  # a task that ended meanwhile: nothing left to stop
                    _log.warning("sweep engine: cancelling Ray tasks: %s", exc)
            # a runtime this sweep started is shut down whole, its workers with it (cancelling
            # a task that ends at that moment can abort Ray's core worker)
    finally:
        if started:
            ray.shutdown()
