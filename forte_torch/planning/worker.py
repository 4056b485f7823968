"""Planner calls in a worker process: a call that hangs, spins or holds the GIL is stopped at
its deadline, and nothing it started keeps running.

A thread cannot be stopped, and a planner that holds the GIL (a long C call: a regular
expression that backtracks, a tokenizer, a native library) even keeps the caller's own
thread from noticing its deadline. :class:`PlannerWorker` runs one planner in a persistent
child process instead:

* the planner is built *in* the worker, from a :class:`~forte_torch.planning.PlannerConfig`
  (or a picklable planner object), and kept there between calls, so a model loads once per
  worker, not once per call;
* each call is sent to the worker and answered by a :class:`ProcessCall`; a watcher thread of
  the caller waits for the answer at most ``timeout_s``, then kills the worker's process
  group (SIGTERM, then SIGKILL after :data:`KILL_GRACE_S`) and the call is a failure that
  reads ``PlannerTimeoutError: ...``. The caller is never blocked past the deadline: the
  watcher waits in the kernel, so a worker that holds *its* GIL cannot stall it;
* the next call starts a fresh worker (logged at WARNING on ``forte_torch.planning.worker``);
  the model, if any, loads again in it, inside that call's deadline (as a first call's does);
* :meth:`PlannerWorker.close` (called by :meth:`PlanManager.close
  <forte_torch.planning.PlanManager.close>` at the end of every episode) shuts the worker
  down; a worker that is garbage collected, or still running at interpreter exit, is killed.

The worker is a fresh interpreter started with :mod:`subprocess` (``sys.executable``, the
caller's ``sys.path`` and working directory), in its own session: nothing is forked (safe
with torch, MuJoCo and GL threads), the caller's ``__main__`` is never re-imported (a script
without an ``if __name__ == "__main__"`` guard, or a notebook, works), and no helper process
outlives it. Start-up, measured on a 2-core machine: 0.3 s idle, 0.7-1.2 s under load, to a
ready worker (interpreter plus the planning imports); it is bounded by ``start_timeout_s``
(:data:`START_TIMEOUT_S`) and not counted in a call's ``timeout_s``. A model planner then
imports torch and transformers on its first call (3.4-4.2 s there) and loads its model, as
the first call in a thread does; a thread pays the imports once per process, a worker once
per worker. A 20-step scripted spring episode took 0.38 s in a thread and 0.75 s in a worker
(idle machine; 1.3 s and 2.8 s loaded): why ``isolation="auto"`` keeps the planners that
cannot hang in a thread. To keep one model warm across episodes, make one
:class:`PlannerWorker` and pass it as the planner of each.

Limits: POSIX only (``isolation="auto"`` uses a thread elsewhere); a planner object must be
picklable and importable by module (a class defined in ``__main__`` is not: put it in a
module, or name it ``py:<module>:<factory>``); processes the planner starts are killed with
the worker unless they leave its session; if the caller itself is killed with SIGKILL while
a call hangs, the worker exits within about a second unless it holds the GIL (then at the
end of that C call).
"""

from __future__ import annotations

import logging
import os
import pickle
import signal
import socket
import subprocess
import sys
import threading
import time
import weakref
from multiprocessing.connection import Connection
from typing import Any

from forte_torch._procs import exit_with_parent
from forte_torch.exceptions import ConfigError, ForteError, PlannerError
from forte_torch.planning.calls import _call_now
from forte_torch.planning.factory import PlannerConfig
from forte_torch.planning.outcome import PlanAttempt
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.validators import PlanChecks

__all__ = ["KILL_GRACE_S", "START_TIMEOUT_S", "PlannerWorker", "ProcessCall", "resolve_isolation"]

log = logging.getLogger(__name__)

#: Seconds a fresh worker may take to start and build its planner.
START_TIMEOUT_S = 60.0
#: Seconds between SIGTERM and SIGKILL when a worker is stopped.
KILL_GRACE_S = 0.2
#: Whether this platform can run a worker (process groups and fd passing).
SUPPORTED = os.name == "posix"

# The worker's entry: read sys.path first, so that the planner's modules import as here.
_BOOT = ("import sys, pickle\n"
         "from multiprocessing.connection import Connection\n"
         "conn = Connection(int(sys.argv[1]))\n"
         "sys.path[:] = pickle.loads(conn.recv_bytes())\n"
         "from forte_torch.planning.worker import _serve\n"
         "_serve(conn)\n")


def _cannot_hang(planner: Any) -> bool:
    """Whether ``planner`` is one of the built-in planners that cannot hang: the scripted,
    cache and file planners replay or template text, and the transformers planner stops its
    own generation at the call's deadline (exactly these classes: a subclass may do anything)."""
    from forte_torch.planning.cache import CachedPlanner, FilePlanner
    from forte_torch.planning.scripted import ScriptedPlanner
    from forte_torch.planning.transformers_backend import TransformersPlanner

    return type(planner) in (ScriptedPlanner, CachedPlanner, FilePlanner, TransformersPlanner)


def _worker_problem(planner: Any) -> str | None:
    """Why a worker process cannot hold ``planner`` (None: it can)."""
    if type(planner).__module__ == "__main__":
        return f"its class {type(planner).__name__} is defined in __main__"
    try:
        pickle.dumps(planner, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:
        return f"it cannot be pickled ({type(exc).__name__}: {exc})"
    return None


def resolve_isolation(planner: Any, isolation: str = "auto") -> str:
    """``thread`` or ``process``: where the calls of ``planner`` (a planner object, a
    :class:`PlannerConfig` or a :class:`PlannerWorker`) run under ``isolation``.

    ``auto`` is :meth:`PlannerConfig.resolved_isolation` for a config (a process for the
    planners that can hang) and ``process`` for a worker. For a planner object it is a
    thread for the built-in planners that cannot hang (an object of exactly the class
    ``ScriptedPlanner``, ``CachedPlanner``, ``FilePlanner`` or ``TransformersPlanner``: it is
    called where it is, with its state and loaded model) and a worker process for any other
    (pickled into it, so that a call past its deadline is killed); one that cannot be
    pickled, or whose class lives in ``__main__``, runs in a thread, with a WARNING that a
    call of it that spins in C or blocks cannot be stopped there
    (:class:`~forte_torch.planning.calls.PendingCall`). Off POSIX, ``auto`` is a thread.
    """
    from forte_torch.planning.factory import ISOLATION_MODES

    if isolation not in ISOLATION_MODES:
        raise ConfigError(f"isolation must be one of {', '.join(ISOLATION_MODES)}, got {isolation!r}")
    if isinstance(planner, PlannerWorker):
        if isolation == "thread":
            raise ConfigError("a PlannerWorker runs its calls in its process; isolation='thread' "
                              "needs a planner object or a PlannerConfig")
        return "process"
    if isolation == "auto":
        if isinstance(planner, PlannerConfig):
            mode = planner.resolved_isolation()
        elif _cannot_hang(planner) or not SUPPORTED:
            mode = "thread"
        else:
            why = _worker_problem(planner)
            mode = "process" if why is None else "thread"
            if why is not None:
                log.warning("planner %r runs in a thread, not a worker process (%s): a call of it "
                            "past its deadline is told to stop, which ends Python code but not a "
                            "long C call or a blocking wait; pass a picklable planner of a module, "
                            "or a PlannerConfig", _planner_name(planner), why)
        return mode if SUPPORTED else "thread"
    if isolation == "process" and not SUPPORTED:
        raise ConfigError(f"isolation='process' needs a POSIX system (this is {os.name!r}); "
                          "use isolation='thread'")
    return isolation


def _send(conn: Connection, obj: Any) -> None:
    # plain pickle (not multiprocessing's): tensors are copied, never shared through helpers
    conn.send_bytes(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def _recv(conn: Connection) -> Any:
    return pickle.loads(conn.recv_bytes())


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a :class:`PlannerError` naming it."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return PlannerError(f"{type(exc).__name__}: {exc}")


def _planner_name(planner: Any) -> str:
    if isinstance(planner, PlannerConfig):
        return planner.name
    return str(getattr(planner, "name", "unknown"))


class PlannerWorker:
    """A persistent worker process holding one planner; calls run there and are killed at
    their deadline (see the module docstring).

    Args:
        planner: a :class:`~forte_torch.planning.PlannerConfig` (the planner is built in the
            worker with :func:`~forte_torch.planning.make_planner`) or a picklable planner
            object (pickled into each fresh worker; a loaded model is copied with it).
        start_timeout_s: how long a fresh worker may take to start and build the planner [s].
        kill_grace_s: SIGTERM to SIGKILL [s].
        start: start the worker now (else on the first call), so that its start-up overlaps
            whatever the caller does next.

    One call runs at a time. ``with PlannerWorker(cfg) as worker:`` closes it at the end. A
    worker can be shared by several :class:`~forte_torch.planning.PlanManager` (pass it as
    the planner: the model stays warm across episodes); whoever made it closes it.
    """

    def __init__(self, planner: Any, *, start_timeout_s: float = START_TIMEOUT_S,
                 kill_grace_s: float = KILL_GRACE_S, start: bool = True) -> None:
        if not SUPPORTED:
            raise ConfigError(f"a planner worker process needs a POSIX system (this is {os.name!r}); "
                              "use isolation='thread'")
        if not isinstance(planner, PlannerConfig):
            if not callable(getattr(planner, "generate", None)):
                raise ConfigError(f"PlannerWorker needs a PlannerConfig or a planner (an object "
                                  f"with generate(context)), got {type(planner).__name__}")
            if type(planner).__module__ == "__main__":
                raise ConfigError(f"planner class {type(planner).__name__} is defined in __main__, "
                                  "which a worker process cannot import; move it to a module, or "
                                  "name it py:<module>:<factory> in a PlannerConfig")
        try:
            self._recipe = pickle.dumps(planner, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:
            raise ConfigError(f"planner {_planner_name(planner)!r} cannot be pickled into a worker "
                              f"process ({type(exc).__name__}: {exc}); pass a PlannerConfig, a "
                              "picklable planner, or use isolation='thread'") from None
        if not (0 < start_timeout_s <= 3600):
            raise ConfigError(f"start_timeout_s must lie in (0, 3600] s, got {start_timeout_s!r}")
        if not (0 <= kill_grace_s <= 60):
            raise ConfigError(f"kill_grace_s must lie in [0, 60] s, got {kill_grace_s!r}")
        self.name = _planner_name(planner)
        self.start_timeout_s = float(start_timeout_s)
        self.kill_grace_s = float(kill_grace_s)
        #: workers started so far, and workers stopped because a call ran past its deadline,
        #: the worker died or could not start (not counting :meth:`close`)
        self.starts = 0
        self.kills = 0
        self._lock = threading.RLock()  # the fields below
        self._io = threading.Lock()  # reading the connection: one reader at a time
        self._proc: subprocess.Popen[bytes] | None = None
        self._conn: Connection | None = None
        self._info: dict[str, Any] | None = None
        self._started_at = 0.0
        self._call: ProcessCall | None = None
        self._why_restart: str | None = None
        self._live: set[subprocess.Popen[bytes]] = set()
        self._finalizer = weakref.finalize(self, _stop_all, self._live, self.kill_grace_s)
        if start:
            self.start()

    # ---- lifecycle
    def start(self) -> None:
        """Start a worker if none is running (a call does this itself)."""
        with self._lock:
            if self._proc is not None:
                return
            if self._why_restart is not None:
                log.warning("planner %r: starting a fresh worker process (%s)", self.name,
                            self._why_restart)
            ours, theirs = socket.socketpair()
            try:
                proc = subprocess.Popen(
                    [sys.executable, "-c", _BOOT, str(theirs.fileno())],
                    pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL,
                    start_new_session=True)
            except OSError as exc:
                ours.close()
                raise PlannerError(f"cannot start a planner worker process: {exc}") from exc
            finally:
                theirs.close()
            conn = Connection(ours.detach())
            self._live.add(proc)
            self._proc, self._conn, self._info = proc, conn, None
            self._started_at = time.perf_counter()
            self.starts += 1
            try:
                _send(conn, list(sys.path))
                conn.send_bytes(self._recipe)
            except OSError:
                pass  # it died at once; the call that waits for it says so

    def close(self) -> None:
        """Shut the worker down (a call in flight is cancelled and reads as a failure). A
        later call starts a fresh one."""
        with self._lock:
            proc, conn, call = self._proc, self._conn, self._call
            self._proc = self._conn = self._info = None
            self._why_restart = None
            if call is not None and not call.done():
                call._cancelled = True
        if proc is None or conn is None:
            return
        busy = call is not None and not call.done()
        if not busy:
            try:
                _send(conn, None)  # an idle worker exits by itself
                proc.wait(timeout=max(self.kill_grace_s, 0.5))
            except (OSError, subprocess.TimeoutExpired):
                pass
        self._stop(proc)
        if busy and call is not None and call._thread.ident is not None:
            call._thread.join(timeout=10.0)  # it sees the worker gone and resolves
        if not busy or not call._thread.is_alive():  # type: ignore[union-attr]
            conn.close()

    def __enter__(self) -> PlannerWorker:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def alive(self) -> bool:
        """Whether a worker process is running."""
        with self._lock:
            return self._proc is not None and self._proc.poll() is None

    @property
    def busy(self) -> bool:
        """Whether a call is in flight (sent, and not yet answered, failed or killed)."""
        with self._lock:
            return self._call is not None and not self._call.done()

    @property
    def pid(self) -> int | None:
        """The running worker's process id (None when none runs)."""
        with self._lock:
            return self._proc.pid if self._proc is not None else None

    # ---- what the planner says about itself
    def info(self) -> dict[str, Any] | None:
        """The built planner's ``name``, ``model_id`` and ``needs_image``, once the worker is
        ready (waits for its start-up, at most ``start_timeout_s``); None if it did not start.
        A :class:`~forte_torch.exceptions.ForteError` raised while building the planner (a
        :class:`ConfigError`, a missing dependency) is raised here."""
        with self._lock:
            if self._info is not None:
                return self._info
            if self._proc is None:
                self.start()
        with self._io:
            self._ready(self._started_at + self.start_timeout_s)
        return self._info

    @property
    def needs_image(self) -> bool:
        """Whether the planner reads ``PlanContext.image`` (a vision-language model)."""
        info = self.info()
        return bool(info and info.get("needs_image"))

    # ---- calls
    def start_call(self, context: PlanContext, *, checks: PlanChecks, timeout_s: float,
                   config: PlannerConfig | None = None) -> ProcessCall:
        """Send one call to the worker (starting one if needed) and return at once; the
        :class:`ProcessCall` resolves by the deadline ``timeout_s`` after the worker got it.
        ``config``: answer with the planner of this :class:`PlannerConfig` instead of the
        worker's own (built in the worker on first use and kept: a model it loaded stays
        warm for it, see :class:`~forte_torch.planning.TransformersPlanner`)."""
        if not timeout_s > 0:
            raise ConfigError(f"timeout_s must be > 0 s, got {timeout_s!r}")
        with self._lock:
            if self._call is not None and not self._call.done():
                raise PlannerError(f"planner worker {self.name!r} runs one call at a time and one "
                                   "is in flight; wait for its result() or cancel() it first")
            call = ProcessCall(self, context, checks=checks, timeout_s=timeout_s, config=config)
            self._call = call
            try:
                self.start()
            except PlannerError as exc:  # the system refused a process: a failed call
                call._fail(f"PlannerError: {exc}", 0.0)
                call._finished.set()
                return call
        call._thread.start()
        return call

    # ---- internals (the watcher thread of a call, or info())
    def _ready(self, until: float) -> tuple[Any, str | None]:
        """``(process, connection)`` of a ready worker, or ``(None, why not)`` (that worker is
        then stopped). Caller holds ``_io``."""
        with self._lock:
            proc, conn = self._proc, self._conn
        if proc is None or conn is None:
            return None, "PlannerError: the planner worker was shut down"
        if self._info is not None:
            return (proc, conn), None
        try:
            if not conn.poll(max(until - time.perf_counter(), 0.0)):
                self._discard(proc, f"it did not start within {self.start_timeout_s:g} s")
                return None, (f"PlannerError: the planner worker did not start within "
                              f"{self.start_timeout_s:g} s; it was killed")
            kind, payload = _recv(conn)
        except (EOFError, OSError, pickle.UnpicklingError):
            code = self._discard(proc, "it exited while starting")
            return None, f"PlannerError: the planner worker exited while starting (exit code {code})"
        if kind == "error":
            self._discard(proc, "building the planner failed")
            raise payload
        self._info = payload
        log.info("planner %r: worker process %d ready in %.2f s", self.name, proc.pid,
                 time.perf_counter() - self._started_at)
        return (proc, conn), None

    def _discard(self, proc: subprocess.Popen[bytes], why: str, *, at_once: bool = False) -> int | None:
        """Detach ``proc`` (if it is still the worker: else :meth:`close` has it) and stop
        it (``at_once``: SIGKILL with no grace: a call past its deadline has nothing to
        finish); its exit code."""
        conn = None
        with self._lock:
            if self._proc is proc:
                conn = self._conn
                self._proc, self._conn, self._info = None, None, None
                self._why_restart = why
                self.kills += 1
        self._stop(proc, 0.0 if at_once else None)
        if conn is not None:  # only the caller, the call's watcher, still reads it: done now
            conn.close()
        return proc.returncode

    def _stop(self, proc: subprocess.Popen[bytes], grace: float | None = None) -> None:
        _stop_process(proc, self.kill_grace_s if grace is None else grace)
        self._live.discard(proc)


def _signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    """``sig`` to the worker's process group (it leads its own session), else to the worker."""
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
    except OSError:
        try:
            proc.send_signal(sig)
        except OSError:
            pass


def _stop_process(proc: subprocess.Popen[bytes], grace: float) -> None:
    """SIGTERM, then SIGKILL after ``grace`` s, to the worker and everything it started; reaped."""
    if proc.returncode is not None:  # reaped before: its pid may be another's now, signal nothing
        return
    if grace > 0:
        _signal_group(proc, signal.SIGTERM)
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            pass
    _signal_group(proc, signal.SIGKILL)  # the worker, if TERM was not enough, and what it started
    try:
        proc.wait(timeout=10.0)
    except subprocess.TimeoutExpired:  # pragma: no cover - a process stuck in the kernel
        log.error("planner worker %d did not exit after SIGKILL", proc.pid)


def _stop_all(live: set[subprocess.Popen[bytes]], grace: float) -> None:
    """Finalizer of a :class:`PlannerWorker`: kill what it left running."""
    for proc in list(live):
        _stop_process(proc, grace)
    live.clear()


class ProcessCall:
    """One call running in a :class:`PlannerWorker`, with a wall-clock deadline.

    The same interface as :class:`~forte_torch.planning.calls.PendingCall`: ``done()``
    polls; ``result(wait=True)`` waits for the answer; a call past its deadline (``timeout_s``
    after the worker got it) kills the worker and reads ``PlannerTimeoutError: ...``. A
    :class:`MissingDependencyError` (or a build error of the planner) is re-raised by
    ``result``. ``cancel()`` stops the call (and its worker) early.
    """

    def __init__(self, worker: PlannerWorker, context: PlanContext, *, checks: PlanChecks,
                 timeout_s: float, config: PlannerConfig | None = None) -> None:
        self.context = context
        self.timeout_s = float(timeout_s)
        self.started = time.perf_counter()
        self._worker = worker
        self._request = ("call", context, checks, float(timeout_s), config)
        self._answer: PlanAttempt | None = None
        self._raised: BaseException | None = None
        self._finished = threading.Event()
        self._cancelled = False
        self._thread = threading.Thread(target=self._watch, name="forte-planner-deadline",
                                        daemon=True)

    def done(self) -> bool:
        """Whether the call has resolved: ``result(wait=False)`` is final."""
        return self._finished.is_set()

    def cancel(self) -> None:
        """Stop the call now (its worker is shut down; the next call starts a fresh one)."""
        if not self.done():
            self._worker.close()

    def result(self, *, wait: bool = True) -> PlanAttempt | None:
        """The call's outcome; None when ``wait=False`` and it is still running in time."""
        if wait and not self._finished.is_set():
            bound = self._worker.start_timeout_s + self.timeout_s + 30.0
            if not self._finished.wait(bound):  # pragma: no cover - the watcher always resolves
                self._worker.close()
                self._finished.wait(15.0)
        if not self._finished.is_set():
            return None
        self._thread.join(timeout=5.0)
        if self._raised is not None:
            raise self._raised
        assert self._answer is not None
        return self._answer

    def _fail(self, failure: str, elapsed: float) -> None:
        if self._cancelled:
            failure = "PlannerError: the call was cancelled (its worker was shut down)"
        self._answer = PlanAttempt.failed(failure, elapsed_s=elapsed, model_id=self._worker.name)

    def _watch(self) -> None:
        worker = self._worker
        try:
            with worker._io:
                self._watch_call(worker)
        except BaseException as exc:  # a build error: re-raised by result()
            self._raised = _portable(exc) if not isinstance(exc, ForteError) else exc
        finally:
            self._finished.set()

    def _watch_call(self, worker: PlannerWorker) -> None:
        ready, why = worker._ready(self.started + worker.start_timeout_s)
        if ready is None:
            self._fail(why or "PlannerError: no planner worker", time.perf_counter() - self.started)
            return
        proc, conn = ready
        try:
            _send(conn, self._request)
        except OSError:
            pass  # it is gone: poll() below reads the end of the connection
        except Exception as exc:  # nothing was sent: the worker is fine
            self._fail(f"PlannerError: the call's context cannot be sent to the planner worker "
                       f"({type(exc).__name__}: {exc})", time.perf_counter() - self.started)
            return
        sent = time.perf_counter()
        try:
            answered = conn.poll(self.timeout_s)
            reply = _recv(conn) if answered else None
        except (EOFError, OSError, pickle.UnpicklingError):
            elapsed = time.perf_counter() - sent
            code = worker._discard(proc, "the last one died during a call")
            self._fail(f"PlannerError: the planner worker died during the call (exit code "
                       f"{code}); the next call starts a fresh one", elapsed)
            return
        if reply is None:
            elapsed = time.perf_counter() - sent
            worker._discard(proc, f"the last one was killed at a {self.timeout_s:g} s deadline",
                            at_once=True)
            log.warning("planner %r: no answer within the %g s deadline; worker process %d killed",
                        worker.name, self.timeout_s, proc.pid)
            self._fail(f"PlannerTimeoutError: no answer within the {self.timeout_s:g} s deadline "
                       f"({elapsed:.2f} s); the planner worker was killed and the next call "
                       "starts a fresh one", elapsed)
            return
        kind, payload = reply
        if kind == "raised":
            self._raised = payload
        else:
            self._answer = payload


# --------------------------------------------------------------------------- the worker side


#: Planners a worker keeps built for the per-call configs it was sent (oldest dropped).
_BUILT_MAX = 8


def _configured(built: dict[PlannerConfig, Any], config: PlannerConfig) -> Any:
    """The planner of ``config`` in this worker, built on first use."""
    from forte_torch.planning.factory import make_planner

    if config not in built:
        if len(built) >= _BUILT_MAX:
            built.pop(next(iter(built)))
        built[config] = make_planner(config)
    return built[config]


def _serve(conn: Connection) -> None:
    """The worker's loop: build the planner, then answer calls until told to stop."""
    exit_with_parent("forte-worker-parent")  # the caller was killed without closing us
    try:
        recipe = pickle.loads(conn.recv_bytes())
        if isinstance(recipe, PlannerConfig):
            from forte_torch.planning.factory import make_planner

            planner = make_planner(recipe)
        else:
            planner = recipe
        info: dict[str, Any] = {
            "name": _planner_name(planner),
            "model_id": str(getattr(planner, "model_id", _planner_name(planner))),
            "needs_image": bool(getattr(planner, "needs_image", False)), "pid": os.getpid()}
    except ForteError as exc:
        _send(conn, ("error", _portable(exc)))
        return
    except Exception as exc:
        _send(conn, ("error", PlannerError(f"the planner cannot be built in the worker process "
                                           f"({type(exc).__name__}: {exc})")))
        return
    _send(conn, ("ready", info))
    built: dict[PlannerConfig, Any] = {}
    while True:
        try:
            request = _recv(conn)
        except (EOFError, OSError):
            return  # the caller closed the connection
        if request is None:
            return
        _kind, context, checks, timeout_s, config = request
        try:
            callee = planner if config is None else _configured(built, config)
            reply: tuple[str, Any] = ("answer", _call_now(callee, context, checks=checks,
                                                          timeout_s=timeout_s))
        except BaseException as exc:  # MissingDependencyError: re-raised by the caller
            reply = ("raised", _portable(exc))
        try:
            _send(conn, reply)
        except (pickle.PicklingError, TypeError, AttributeError) as exc:
            _send(conn, ("answer", PlanAttempt.failed(f"PlannerError: the planner's answer cannot be sent "
                                                      f"back ({type(exc).__name__}: {exc})",
                                                      model_id=info["name"])))
