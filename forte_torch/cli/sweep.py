"""``forte sweep CONFIG``: run a grid of episodes (resumable; see :mod:`forte_torch.runner.sweep`)."""

from __future__ import annotations

import argparse

__all__ = ["HELP", "add_arguments", "run"]

HELP = "run a grid of episodes from a sweep config (skips finished runs)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="sweep config (.json or .toml)")
    p.add_argument("--workers", type=int, default=None,
                   help="local: worker processes (default 1: this process); ray: CPUs of the "
                        "local Ray runtime, or tasks in flight on a cluster (default: all CPUs)")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local processes (default, no server) or Ray tasks "
                        "(pip install 'forte-torch[ray]')")
    p.add_argument("--address", default=None,
                   help="with --engine ray: join this Ray cluster ('auto', 'ray://HEAD:10001'); "
                        "default: start Ray locally")
    p.add_argument("--batch", type=int, default=1, metavar="B",
                   help="step up to B runs of one scene in lockstep per process (batched "
                        "estimator and MPPI calls; same summaries as one at a time)")
    p.add_argument("--out", default=None, help="override the sweep's out_dir")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--dry-run", action="store_true", help="list the runs, run nothing")


def run(args: argparse.Namespace) -> int:
    from forte_torch.exceptions import Interrupted

    again = f"forte sweep {args.config}" + (f" --out {args.out}" if args.out else "")
    stage = ["before any run of this invocation started"]
    try:
        return _run(args, stage)
    except Interrupted as exc:
        if exc.total is None:
            raise
        raise Interrupted(f"{exc.message}; `{again}` resumes", finished=exc.finished,
                          total=exc.total) from None
    except KeyboardInterrupt:  # outside the runs: while it started, wrote or printed
        raise Interrupted(f"{stage[0]}; `{again}` resumes") from None


def _run(args: argparse.Namespace, stage: list[str]) -> int:
    """The sweep; ``stage[0]`` says, for an interrupt outside the runs, where it was."""
    from pydantic import ValidationError

    from forte_torch.exceptions import ConfigError
    from forte_torch.runner.report import group_table, run_table
    from forte_torch.runner.sweep import expand_sweep, load_sweep_config, run_sweep

    if args.address is not None and args.engine != "ray":  # also under --dry-run
        raise ConfigError(f"--address joins a Ray cluster; it needs --engine ray (got engine {args.engine!r})")
    try:
        sweep = load_sweep_config(args.config)
        if args.out:
            sweep = sweep.model_copy(update={"out_dir": args.out})
        refused: list = []
        configs = expand_sweep(sweep, refused)
    except ValidationError as exc:
        raise ConfigError(f"invalid sweep config {args.config}: "
                          + "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}"
                                      for e in exc.errors(include_url=False))) from None
    except ConfigError as exc:
        text = str(exc)
        if args.config not in text:  # every error names the file it came from
            text = f"sweep config {args.config!r}: {text}"
        raise ConfigError(text) from None
    for name, _, msg in refused:  # the scene cannot serve these points: said, not run
        print(f"refused before the run: {name}: {msg}")
    if args.dry_run:
        for c in configs:
            print(c.out_dir)
        return 0
    stage[0] = "while the sweep started its runs or wrote its results.csv"
    result = run_sweep(configs, workers=args.workers, progress=not args.no_progress,
                       engine=args.engine, address=args.address, batch=args.batch)
    stage[0] = "after every run of this invocation finished (results.csv is written)"
    print(f"{len(result.ran)} run, {len(result.skipped)} skipped (already finished) "
          f"in {sweep.out_dir} (engine {args.engine}); results.csv written there")
    if result.damaged:  # each reason was logged as a warning line when the sweep started
        print(f"{len(result.damaged)} run(s) rerun because their folders did not verify: "
              + "; ".join(f"{n} ({result.reasons.get(n, '?')})" for n in result.damaged))
    for s in result.errors:
        print(f"run {s.name} raised: {s.error}")
    print(run_table(result.summaries))
    print()
    print(group_table(result.summaries))
    return 1 if result.errors else 0
