"""``forte report RUNS...``: tables of finished runs (run folders or sweep folders)."""

from __future__ import annotations

import argparse

__all__ = ["HELP", "add_arguments", "run"]

HELP = "print tables of finished runs (run or sweep folders)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", help="run folders, sweep folders or summary.json files")
    p.add_argument("--groups-only", action="store_true", help="only the aggregated table")
    p.add_argument("--format", choices=("md", "csv"), default="md",
                   help="md: Markdown tables (default); csv: one row per run with the columns "
                        "of a sweep's results.csv (with --groups-only: the aggregated table)")


def run(args: argparse.Namespace) -> int:
    import sys

    from forte_torch.exceptions import ConfigError
    from forte_torch.runner.report import group_csv, group_table, run_table
    from forte_torch.runner.sweep import summaries_in

    skipped: list[tuple[str, str]] = []
    summaries = summaries_in(args.runs, skipped=skipped)
    for path, why in skipped:
        print(f"forte report: warning: skipped {path} ({why})", file=sys.stderr)
    if not summaries:
        raise ConfigError(f"no summary.json under {', '.join(args.runs)}")
    if args.format == "csv":
        if args.groups_only:
            sys.stdout.write(group_csv(summaries))
        else:
            from forte_torch.runner.results import results_rows, write_csv

            write_csv(sys.stdout, results_rows(summaries))
        return 0
    if not args.groups_only:
        print(run_table(summaries))
        print()
    print(group_table(summaries))
    return 0
