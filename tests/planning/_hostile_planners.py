"""Test-only planners that never answer: one spins, one sleeps, one holds the GIL.

They live in a module of their own (not in a test file) so that a planner worker process can
import them: an episode config names them as ``py:_hostile_planners:<factory>`` (``tests/``
and ``tests/planning/`` are on ``sys.path`` under pytest, and a spawned worker inherits it).
Each factory takes the :class:`~forte_torch.planning.PlannerConfig` and returns a planner;
``n_ok`` calls answer with the scripted template before the planner turns hostile.
"""

from __future__ import annotations

import re
import time

from forte_torch.planning import ScriptedPlanner

#: Catastrophic backtracking: ``re`` runs the whole match in C without releasing the GIL,
#: about 2**27 steps (some 10 s on a 2-core CI machine) per match.
_BACKTRACK = re.compile(r"(a+)+$")
_NO_MATCH = "a" * 27 + "b"


class _Hostile(ScriptedPlanner):
    def __init__(self, n_ok: int = 0) -> None:
        self.n_ok = n_ok
        self.calls = 0

    def generate(self, context):
        self.calls += 1
        if self.calls > self.n_ok:
            self.hang()
        return super().generate(context)

    def hang(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


class Spinning(_Hostile):
    """``while True: pass`` (drops the GIL at the interpreter's switch interval)."""

    name = "spinning"

    def hang(self) -> None:
        while True:
            pass


class Sleeping(_Hostile):
    """``time.sleep(1e6)`` (releases the GIL; never returns)."""

    name = "sleeping"

    def hang(self) -> None:
        time.sleep(1e6)


class HoldsGil(_Hostile):
    """A regular-expression match that backtracks for seconds inside one C call, over and
    over: the GIL is held the whole time, so no other thread of the process runs."""

    name = "holds_gil"

    def hang(self) -> None:
        while True:
            _BACKTRACK.match(_NO_MATCH)


def spinning(config=None) -> Spinning:
    return Spinning()


def sleeping(config=None) -> Sleeping:
    return Sleeping()


def holds_gil(config=None) -> HoldsGil:
    return HoldsGil()


def spinning_after_first(config=None) -> Spinning:
    """The scripted first plan, then revisions that spin."""
    return Spinning(n_ok=1)


def sleeping_after_first(config=None) -> Sleeping:
    """The scripted first plan, then revisions that sleep forever."""
    return Sleeping(n_ok=1)


def holds_gil_after_first(config=None) -> HoldsGil:
    """The scripted first plan, then revisions that hold the GIL."""
    return HoldsGil(n_ok=1)


class Exits(_Hostile):
    """Ends its process in the middle of a call (a crash of a native library, say)."""

    name = "exits"

    def hang(self) -> None:
        import os

        os._exit(3)


def exits(config=None) -> Exits:
    return Exits()


HOSTILE = {"spinning": spinning, "sleeping": sleeping, "holds_gil": holds_gil}
