"""The plan cache: planner outputs stored as JSON, keyed by model id, prompt and scene, and
the planners that replay them offline (:class:`CachedPlanner`, :class:`FilePlanner`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from forte_torch.exceptions import ConfigError, PlannerError
from forte_torch.planning.outcome import PlanOutcome, process_raw_text
from forte_torch.planning.prompts import PlanContext, build_messages, prompt_hash, render_messages
from forte_torch.planning.results import Planner, PlannerOutput, TextPlanner
from forte_torch.types import SceneFacts

__all__ = [
    "CACHE_FORMAT",
    "CacheEntry",
    "CachedPlanner",
    "FilePlanner",
    "cache_root",
    "facts_hash",
    "load_cache_entries",
    "write_cache_entry",
]

CACHE_FORMAT = 1


def cache_root() -> Path:
    """User cache dir: ``$FORTE_TORCH_CACHE`` or ``~/.cache/forte_torch``."""
    env = os.environ.get("FORTE_TORCH_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "forte_torch"


def facts_hash(facts: SceneFacts) -> str:
    """sha256 (hex) of every field of the scene facts (the validator reads them)."""
    payload = json.dumps(dataclasses.asdict(facts), sort_keys=True, default=repr)
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class CacheEntry:
    """One stored plan: everything needed to replay it and to audit it."""

    path: Path
    data: Mapping[str, Any]

    @property
    def model_id(self) -> str:
        return str(self.data["model_id"])

    @property
    def prompt_hash(self) -> str:
        return str(self.data["prompt_hash"])

    @property
    def facts_hash(self) -> str:
        return str(self.data["facts_hash"])

    @property
    def seed(self) -> int | None:
        return self.data.get("meta", {}).get("seed")

    @property
    def raw_text(self) -> str | None:
        return self.data.get("raw_text")


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text).strip("-").lower()[:40]


def write_cache_entry(directory: str | Path, output: PlannerOutput, facts: SceneFacts,
                      *, validated: PlanOutcome | None = None) -> Path:
    """Store one planner output (and its validation) as JSON; returns the file path."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    fh = facts_hash(facts)
    schema_only = process_raw_text(output.raw_text, facts, validate=False) \
        if output.raw_text is not None else None
    if validated is None and output.raw_text is not None:
        validated = process_raw_text(output.raw_text, facts, validate=True)
    seed = output.meta.get("seed")
    data = {
        "format": CACHE_FORMAT,
        "planner": output.planner,
        "model_id": output.model_id,
        "scene": facts.scene,
        "task_family": facts.task_family,
        "facts_hash": fh,
        "facts": json.loads(json.dumps(dataclasses.asdict(facts), default=repr)),
        "prompt_hash": output.prompt_hash,
        "prompt_text": output.prompt_text,
        "meta": dict(output.meta),
        "elapsed_s": round(output.elapsed_s, 3),
        "error": None if output.error is None else f"{type(output.error).__name__}: {output.error}",
        "raw_text": output.raw_text,
        "schema": None if schema_only is None else schema_only.summary(),
        "parsed_plan": None if schema_only is None or schema_only.plan is None
        else schema_only.plan.model_dump(mode="json"),
        "validation": None if validated is None else validated.summary(),
        "validated_plan": None if validated is None or validated.plan is None
        else validated.plan.model_dump(mode="json"),
    }
    name = (f"{_slug(facts.scene)}-{fh[:8]}-{_slug(output.model_id)}-{output.prompt_hash[:8]}"
            f"-s{seed}.json")
    path = directory / name
    path.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    return path


def load_cache_entries(directory: str | Path) -> list[CacheEntry]:
    """Every cache entry in ``directory`` (sorted by file name)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    entries = []
    for p in sorted(directory.glob("*.json")):
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise PlannerError(f"plan cache file {p.name} is not valid JSON: {exc}") from exc
        if isinstance(data, dict) and data.get("format") == CACHE_FORMAT:
            entries.append(CacheEntry(p, data))
    return entries


class CachedPlanner(TextPlanner):
    """Replays stored plans offline, keyed by model id + prompt hash + scene-facts hash.

    Args:
        directory: the cache folder (e.g. ``experiments/plans``).
        model_id: which model's plans to replay (None: any).
        seed: which sample to replay (None: the first match by file name).
        fallback: a planner to call, and store, on a miss; without one a miss raises
            :class:`PlannerError` with the command that fills the cache.
    """

    name = "cache"

    def __init__(self, directory: str | Path, *, model_id: str | None = None,
                 seed: int | None = None, fallback: Planner | None = None):
        self.directory = Path(directory)
        self.model_id = model_id
        self.seed = seed
        self.fallback = fallback

    def lookup(self, context: PlanContext) -> CacheEntry | None:
        ph = prompt_hash(build_messages(context))
        fh = facts_hash(context.facts)
        for e in load_cache_entries(self.directory):
            if e.prompt_hash != ph or e.facts_hash != fh:
                continue
            if self.model_id is not None and e.model_id != self.model_id:
                continue
            if self.seed is not None and e.seed != self.seed:
                continue
            return e
        return None

    def generate(self, context: PlanContext) -> PlannerOutput:
        t0 = time.perf_counter()
        entry = self.lookup(context)
        if entry is None:
            if self.fallback is not None:
                out = self.fallback.generate(context)
                if out.raw_text is not None:
                    write_cache_entry(self.directory, out, context.facts)
                return out
            messages = build_messages(context)
            err = PlannerError(
                f"no cached plan in {self.directory} for scene {context.facts.scene!r} "
                f"(model {self.model_id or 'any'}, seed {self.seed}, prompt "
                f"{prompt_hash(messages)[:8]}); fill it with "
                f"`forte plan --task {context.facts.scene} --planner smollm2 --out {self.directory}`"
            )
            return PlannerOutput(self.name, self.model_id or "unknown", None,
                                 render_messages(messages), prompt_hash(messages),
                                 time.perf_counter() - t0, err, {})
        d = entry.data
        return PlannerOutput(self.name, entry.model_id, entry.raw_text, str(d["prompt_text"]),
                             entry.prompt_hash, time.perf_counter() - t0, None,
                             {**dict(d.get("meta", {})), "cache_file": entry.path.name})


class FilePlanner:
    """Replays one stored plan at every call: a cache entry (its ``raw_text``), a plan JSON
    or a raw model-output text file.

    The raw text goes through the same parse -> schema -> (validator) path as a live model's,
    so ``use_validator=False`` replays the unrepaired plan.
    """

    name = "file"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ConfigError(f"plan file {str(self.path)!r} does not exist")
        text = self.path.read_text(encoding="utf-8")
        try:
            data = json.loads(text)
        except ValueError:
            data = None  # raw model text: replayed as is (and fails to parse if it is not a plan)
        if isinstance(data, dict) and "raw_text" in data and "format" in data:
            if data["raw_text"] is None:
                raise ConfigError(f"cache entry {self.path.name} holds no raw text (its call failed)")
            self.raw_text = str(data["raw_text"])
            self.model_id = str(data.get("model_id", "file"))
        else:
            self.raw_text = text
            self.model_id = "file"

    def generate(self, context: PlanContext) -> PlannerOutput:
        messages = build_messages(context)
        return PlannerOutput(planner=self.name, model_id=self.model_id, raw_text=self.raw_text,
                             prompt_text=render_messages(messages),
                             prompt_hash=prompt_hash(messages), elapsed_s=0.0,
                             meta={"plan_file": self.path.name})
