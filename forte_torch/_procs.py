"""Helpers for the child processes forte_torch starts (planner workers, sweep pool workers)."""

from __future__ import annotations

import os
import threading
import time

__all__ = ["exit_with_parent"]


def exit_with_parent(name: str = "forte-parent-watch", period_s: float = 1.0,
                     parent: int | None = None) -> None:
    """In a child process: exit (``os._exit(1)``) within ``period_s`` of its parent's end.

    A parent killed outright (SIGKILL, or SIGTERM without a handler) closes nothing and
    tells its children nothing; a daemon thread of the child notices that its parent
    process changed and ends it, so that no child outlives the process that started it.
    ``parent``: the parent's pid as the parent saw it (pass it where the child may start
    this late, after a parent that died meanwhile: the child then exits at once); None:
    the child's parent now."""
    parent = os.getppid() if parent is None else int(parent)
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name=name, daemon=True).start()
