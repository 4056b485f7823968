"""The ``forte`` command: ``run``, ``sweep``, ``report``, ``plan``, ``show``, ``cache`` and ``tune``.

Each subcommand is one module of this package exposing ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``; adding one is a line in
:data:`SUBCOMMANDS`. Only the subcommand named on the command line is imported, and the
modules import torch, MuJoCo or transformers only inside ``run``, after the arguments and
the configuration are checked: ``forte --help`` and a config error print before any of them
loads.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
import threading
from collections.abc import Sequence

from forte_torch.exceptions import ForteError

__all__ = ["SUBCOMMANDS", "build_parser", "main"]

#: subcommand -> module path.
SUBCOMMANDS: dict[str, str] = {
    "run": "forte_torch.cli.run",
    "sweep": "forte_torch.cli.sweep",
    "report": "forte_torch.cli.report",
    "plan": "forte_torch.cli.plan",
    "show": "forte_torch.cli.show",
    "cache": "forte_torch.cli.cache",
    "tune": "forte_torch.cli.tune",
}

#: One line per subcommand for ``forte --help`` (no module import needed).
_SUMMARIES: dict[str, str] = {
    "run": "run one closed-loop episode (writes a run folder with --out)",
    "sweep": "run a grid of episodes from a sweep config (skips finished runs)",
    "report": "print tables of finished runs (run or sweep folders)",
    "plan": "write validated phase plans (and the raw model text) into a plan cache",
    "show": "render a scene to a PNG (and optionally an MP4)",
    "cache": "verify a plan cache against the current validator (verify), re-derive it (refresh), list it",
    "tune": "tune the controller by gradient through the surrogate episode, validate in MuJoCo",
}


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the subcommand named in ``argv`` (if any) has its module imported."""
    parser = argparse.ArgumentParser(
        prog="forte", description="FORTE: force-aware zero-shot contact-rich manipulation.")
    sub = parser.add_subparsers(dest="command", metavar="{" + ",".join(SUBCOMMANDS) + "}")
    wanted = next((a for a in (argv or ()) if a in SUBCOMMANDS), None)
    for name, module_path in SUBCOMMANDS.items():
        if wanted is not None and name != wanted:
            sub.add_parser(name, help=_SUMMARIES[name])
            continue
        module = importlib.import_module(module_path)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


#: Exit status of a command stopped by Ctrl-C (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130


def _interrupt_of(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt ``exc`` is, or was raised from (an extension module interrupted
    while it was imported raises ``ImportError: initialization failed`` from it)."""
    seen: set[int] = set()
    node: BaseException | None = exc
    while node is not None and id(node) not in seen:
        if isinstance(node, KeyboardInterrupt):
            return node
        seen.add(id(node))
        node = node.__cause__ or node.__context__
    return None


def _stop_at_once(signum: int, frame: object) -> None:  # pragma: no cover - a second Ctrl-C
    os._exit(EXIT_INTERRUPTED)


def _interrupted(command: str, interrupt: KeyboardInterrupt) -> int:
    """One line for an interrupted command; a second Ctrl-C from here on exits at once."""
    import signal

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _stop_at_once)
    text = getattr(interrupt, "message", "") or ""
    print(f"forte {command}: interrupted" + (f": {text}" if text else ""), file=sys.stderr,
          flush=True)
    return EXIT_INTERRUPTED


class _WarningLines(logging.Handler):
    """forte_torch's WARNING (and worse) log records as ``forte <command>: warning: ...``
    lines on the standard error of the moment (one line each, no traceback)."""

    command = "?"

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = " ".join(record.getMessage().split("\n"))
            print(f"forte {self.command}: {record.levelname.lower()}: {text}", file=sys.stderr)
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


def _warnings_as_lines(command: str) -> None:
    """Route the package's warnings to one line each on stderr (once per process)."""
    logger = logging.getLogger("forte_torch")
    handler = next((h for h in logger.handlers if isinstance(h, _WarningLines)), None)
    if handler is None:
        handler = _WarningLines(level=logging.WARNING)
        logger.addHandler(handler)
    handler.command = command


def main(argv: Sequence[str] | None = None) -> int:
    """The ``forte`` command. Exit status: 0 done, 1 a one-line error, 2 a usage error, 130
    interrupted (Ctrl-C: one line, no traceback; a second Ctrl-C stops at once)."""
    command = "?"
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        parser = build_parser(argv)
        args = parser.parse_args(argv)
        command = str(args.command)
        _warnings_as_lines(command)
        if getattr(args, "_run", None) is None:
            parser.print_help()
            return 2
        try:
            return int(args._run(args))
        except ForteError as exc:
            print(f"forte {args.command}: error: {exc}", file=sys.stderr)
            return 1
    except (KeyboardInterrupt, ImportError) as exc:
        interrupt = _interrupt_of(exc)
        if interrupt is None:
            raise
        return _interrupted(command, interrupt)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
