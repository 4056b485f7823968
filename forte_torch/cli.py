"""The ``forte`` command: one argparse subcommand per module.

Each subcommand lives in its own module exposing ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Adding ``forte run``, ``forte sweep`` or
``forte report`` is one line in :data:`SUBCOMMANDS`. Modules are imported only when their
subcommand is used, so ``forte plan`` does not import MuJoCo and vice versa.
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
    "plan": "forte_torch.planning.cli_plan",
    "run": "forte_torch.cli_run",
    "sweep": "forte_torch.runner.cli_sweep",
    "report": "forte_torch.runner.cli_report",
}


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the subcommand named in ``argv`` (if any) has its module imported."""
    parser = argparse.ArgumentParser(
        prog="forte", description="FORTE: force-aware zero-shot contact-rich manipulation.")
    sub = parser.add_subparsers(dest="command", metavar="{" + ",".join(SUBCOMMANDS) + "}")
    wanted = next((a for a in (argv or ()) if a in SUBCOMMANDS), None)
    for name, module_path in SUBCOMMANDS.items():
        if wanted is not None and name != wanted:
            sub.add_parser(name, help=f"see `forte {name} --help`")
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
