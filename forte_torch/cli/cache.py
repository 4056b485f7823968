"""``forte cache``: check that a plan cache tells the truth, and re-derive it after a rule change.

``forte cache verify DIR`` re-runs the schema and the current validator on every entry's raw
model text and compares what they derive with what the entry stores (its parsed plan,
validation, validated plan, ``.plan.json``, validator version, prompt and facts hashes); it
prints every disagreement and exits 1 on any. ``forte cache refresh DIR`` rewrites the
derived parts of stale entries (never the raw text, the prompt or the sampling metadata).
``forte cache rekey DIR`` gives entries written under an older key rule the current key (and
the file names that carry it); the raw text and everything else stay as written.
``forte cache list DIR`` prints one line per entry.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from forte_torch.exceptions import ConfigError

__all__ = ["HELP", "add_arguments", "run"]

HELP = ("verify a plan cache against the current validator and this machine (verify), re-derive "
        "it (refresh), give it the current keys (rekey), list it")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=("verify", "refresh", "rekey", "list"))
    p.add_argument("directory", help="the plan cache folder, e.g. experiments/plans")


def run(args: argparse.Namespace) -> int:
    from forte_torch.control.config import OSCConfig
    from forte_torch.planning.cache import (
        load_cache_entries,
        refresh_cache,
        rekey_cache,
        verify_cache,
    )

    directory = Path(args.directory)
    if not directory.is_dir():
        raise ConfigError(f"plan cache folder {str(directory)!r} does not exist")
    if args.action == "list":
        from forte_torch.planning.cache import CacheProblem, entry_record_problems

        unreadable: list[CacheProblem] = []
        entries = load_cache_entries(directory, unreadable)
        for p in unreadable:
            print(f"{p.file}  {p.what}")
        for e in entries:
            bad = entry_record_problems(e.data)
            if bad:
                print(f"{e.path.name}  malformed: {bad[0]}")
                continue
            print(f"{e.path.name}  model={e.model_id}  seed={e.seed}  prompt={e.prompt_hash[:8]}  "
                  f"validator=v{e.validator_version}/{e.validator_rules}  "
                  f"{'ok' if e.data.get('validated_plan') is not None else 'rejected'}")
        return 0  # a listing: what is wrong with a file is on its line (`verify` checks)
    if args.action == "rekey":
        moved = rekey_cache(directory)
        print(f"rekeyed {len(moved)} entr{'y' if len(moved) == 1 else 'ies'}")
        for old, new in moved:
            print(f"  {old} -> {new}")
    if args.action == "refresh":
        changed = refresh_cache(directory, osc=OSCConfig())
        print(f"refreshed {len(changed)} entr{'y' if len(changed) == 1 else 'ies'}")
        for name in changed:
            print(f"  {name}")
    n, problems = verify_cache(directory, osc=OSCConfig())  # the default plant's OSC gains
    if problems:
        print(f"plan cache {directory}: {len(problems)} problem(s) in {n} entries")
        for p in problems:
            print(f"  {p}")
        return 1
    print(f"plan cache {directory}: {n} entries, every one re-derives identically "
          "(prompt, facts, schema, validation, validated plan, validator version) and is found by a "
          "lookup on this machine")
    return 0
