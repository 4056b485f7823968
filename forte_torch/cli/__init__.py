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
import sys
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


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args._run(args))
    except ForteError as exc:
        print(f"forte {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
