"""The plan cache: planner outputs stored as JSON, and the planners that replay them offline
(:class:`CachedPlanner`, :class:`FilePlanner`).

An entry's key is the prompt hash, the model id, the decoding configuration (sampling
settings, constraint; the seed names the sample), the scene-facts hash and the validator
version. The raw model text is the model's and is never rewritten; the derived parts
(schema-parsed plan, validation, ``.plan.json``) must be what the current validator makes of
that text, which :func:`verify_cache` (``forte cache verify DIR``) checks entry by entry.
Entries are never overwritten: :func:`write_cache_entry` refuses an existing file, and
``forte cache refresh DIR`` is the one explicit command that re-derives the validated parts
of existing entries after a rule change.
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

from forte_torch import _registry
from forte_torch.exceptions import ConfigError, PlannerError
from forte_torch.planning.compact import (
    DEFAULT_PROMPT_STYLE,
    PROMPT_STYLES,
    build_messages_for,
    check_prompt_style,
)
from forte_torch.planning.outcome import process_raw_text
from forte_torch.planning.prompts import PlanContext, build_messages, prompt_hash, render_messages
from forte_torch.planning.results import Planner, PlannerOutput, TextPlanner
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import VALIDATOR_VERSION
from forte_torch.types import SceneFacts

__all__ = [
    "CACHE_FORMAT",
    "DECODING_KEYS",
    "DERIVED_FACTS",
    "CacheEntry",
    "CacheEntryExistsError",
    "CacheMissError",
    "CacheProblem",
    "CachedPlanner",
    "FilePlanner",
    "cache_root",
    "declared_facts",
    "decoding_config",
    "entry_record_problems",
    "facts_distance",
    "facts_from_dict",
    "facts_hash",
    "load_cache_entries",
    "machine_facts",
    "prompt_style_of",
    "refresh_cache",
    "rekey_cache",
    "verify_cache",
    "write_cache_entry",
]

CACHE_FORMAT = 1

#: The planner-output ``meta`` keys that make up the decoding configuration of the key (plus
#: any key starting with ``decode_``); the seed is the sample's name, not part of it.
DECODING_KEYS = ("do_sample", "temperature", "top_p", "max_new_tokens", "constrained", "decoder")
#: What an entry written before a field was recorded used: the decoder and prompt style of
#: the model planner then (the two differ in what one seed samples, so they are keyed).
LEGACY_META = {"decoder": "generate", "prompt_style": "full"}


class CacheEntryExistsError(PlannerError):
    """A cache entry with this key and seed is already stored; it is never overwritten."""


class CacheMissError(PlannerError):
    """A cache planner has no plan for the call: a revision (revision prompts carry the
    run's own measurements, so none is ever cached), or a scene without any entry. The
    plan manager answers a revision's miss with the rule edit."""


#: Declared facts that do not place a scene (text, names) and so do not enter the distance
#: of :func:`facts_distance`.
_NOT_MEASURED = ("scene", "task_family", "objects", "description")


def _leaves(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, Mapping):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_leaves(v, f"{prefix}{k}."))
        return out
    if isinstance(data, (list, tuple)):
        out = {}
        for i, v in enumerate(data):
            out.update(_leaves(v, f"{prefix}{i}."))
        return out
    return {prefix[:-1]: data}


def facts_distance(a: SceneFacts | Mapping[str, Any], b: SceneFacts | Mapping[str, Any]) -> float:
    """How far two scenes' declared facts (:func:`declared_facts`) lie apart: the root of the
    summed squared relative differences of their numbers (``|x - y| / max(|x|, |y|)``, so a
    stiffness 2x off counts 0.5 and a friction 0.5 against 0.6 counts 0.17), plus 1 for each
    number one has and the other lacks or that differs in kind. The text facts (scene name,
    objects, description) do not count."""
    da = {k: v for k, v in _leaves(declared_facts(a)).items() if k.split(".")[0] not in _NOT_MEASURED}
    db = {k: v for k, v in _leaves(declared_facts(b)).items() if k.split(".")[0] not in _NOT_MEASURED}
    total = 0.0
    for key in sorted(set(da) | set(db)):
        x, y = da.get(key), db.get(key)
        if x == y:
            continue
        num = (int, float)
        if isinstance(x, num) and isinstance(y, num) and not isinstance(x, bool) and not isinstance(y, bool):
            scale = max(abs(float(x)), abs(float(y)))
            total += ((float(x) - float(y)) / scale) ** 2 if scale > 0 else 0.0
        else:
            total += 1.0
    return total ** 0.5


def decoding_config(meta: Mapping[str, Any]) -> dict[str, Any]:
    """The decoding part of a cache key, from a planner output's ``meta`` (a model output
    that does not record its decoder used ``generate``)."""
    out = {k: meta[k] for k in sorted(meta) if k in DECODING_KEYS or k.startswith("decode_")}
    if "constrained" in out and "decoder" not in out:
        out["decoder"] = LEGACY_META["decoder"]
    return dict(sorted(out.items()))


def prompt_style_of(meta: Mapping[str, Any]) -> str:
    """The prompt style an entry's planner wrote with (``full`` where it was not recorded)."""
    return str(meta.get("prompt_style", LEGACY_META["prompt_style"]))


def facts_from_dict(data: Mapping[str, Any]) -> SceneFacts:
    """The :class:`SceneFacts` an entry's ``facts`` record was written from (its family
    registered on this machine): :meth:`SceneFacts.from_dict`."""
    return SceneFacts.from_dict(data)


def cache_root() -> Path:
    """User cache dir: ``$FORTE_TORCH_CACHE`` or ``~/.cache/forte_torch``."""
    env = os.environ.get("FORTE_TORCH_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "forte_torch"


#: Facts fields that a task family computes from the robot model on the machine that runs
#: it (:meth:`~forte_torch.tasks.TaskFamily.robot_facts`: IK solutions, Jacobians, K_c, the
#: force capacity). They are left out of the cache key; see :func:`facts_hash`.
DERIVED_FACTS = ("force_budget", "extra.robot")

#: Significant digits the declared floats are rounded to before hashing, and the magnitude
#: below which a declared float hashes as zero (SI units: m, N, kg; see :func:`facts_hash`).
KEY_DIGITS, KEY_ZERO = 9, 1e-12

#: How far this machine's derived facts may sit from an entry's stored ones before
#: ``forte cache verify`` reports that the robot model changed (relative, absolute).
DERIVED_RTOL, DERIVED_ATOL = 1e-4, 1e-5


def declared_facts(facts: SceneFacts | Mapping[str, Any]) -> dict[str, Any]:
    """The declared part of scene facts as a JSON-ready dict: every field but the derived
    ones (:data:`DERIVED_FACTS`)."""
    data = dataclasses.asdict(facts) if isinstance(facts, SceneFacts) else dict(facts)
    data = json.loads(json.dumps(data, default=repr))
    data.pop("force_budget", None)
    if isinstance(data.get("extra"), dict):
        data["extra"] = {k: v for k, v in data["extra"].items() if k != "robot"}
    return data


def _canonical(value: Any) -> Any:
    """Floats rounded to :data:`KEY_DIGITS` significant digits, recursively (ints, strings,
    booleans and None as they are)."""
    if isinstance(value, float):
        if abs(value) < KEY_ZERO:  # a computed zero (cos 90 degrees) is a zero
            return 0.0
        return float(f"{value:.{KEY_DIGITS}g}") + 0.0  # + 0.0: -0.0 hashes as 0.0
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    return value


def facts_hash(facts: SceneFacts | Mapping[str, Any]) -> str:
    """The scene-facts part of a cache key: sha256 (hex) of the *declared* facts.

    Two rules make the key the same on every machine:

    * the derived facts (:data:`DERIVED_FACTS`: what a family computes from the robot model,
      e.g. the box scenes' IK pose, Jacobian, K_c and force capacity) are left out. They
      come out of an iterative IK and BLAS arithmetic, so another CPU computes other last
      bits. Leaving them out loses nothing: the prompt hash covers what the model was shown
      of them (the prompt prints the force budget to 0.1 N), a replayed plan is validated
      against the facts of the machine that replays it, and ``forte cache verify`` checks
      them against this machine's to :data:`DERIVED_RTOL` / :data:`DERIVED_ATOL`.
    * the declared floats are rounded to :data:`KEY_DIGITS` (9) significant digits, and a
      magnitude below 1e-12 (a computed zero) hashes as 0. Declared floats are a scene's
      parameters through a few additions or a sine and cosine (a tilted axis): exact on
      every CPU, or within an ulp or two (2e-16 relative) where a libm differs. Nine digits
      keep every digit a scene declares (millimetres, grams, 0.1 N) and absorb such
      differences: a value flips its rounding only if it lies within 2e-16 of a rounding
      boundary, about one chance in 10^6 per computed float. Perturbations of 1e-15
      relative leave the keys of every shipped entry as they are (tested).
    """
    payload = json.dumps(_canonical(declared_facts(facts)), sort_keys=True)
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
        meta = self.data.get("meta", {})
        return meta.get("seed") if isinstance(meta, Mapping) else None

    @property
    def raw_text(self) -> str | None:
        return self.data.get("raw_text")

    @property
    def decoding(self) -> dict[str, Any]:
        return decoding_config(self.data.get("meta", {}))

    @property
    def validator_version(self) -> int:
        """The validator version of the stored validation (1: written before versions)."""
        return int(self.data.get("validator_version", 1))

    @property
    def validator_rules(self) -> str:
        return str(self.data.get("validator_rules", "full"))

    def facts(self) -> SceneFacts:
        return facts_from_dict(self.data["facts"])


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text).strip("-").lower()[:40]


def _derived(raw_text: str | None, facts: SceneFacts, rules: str) -> dict[str, Any]:
    """The parts of an entry that the current schema and validator derive from its raw text."""
    schema_only = process_raw_text(raw_text, facts, checks=False) if raw_text is not None else None
    validated = process_raw_text(raw_text, facts, checks=rules) if raw_text is not None else None
    return {
        "validator_version": VALIDATOR_VERSION,
        "validator_rules": rules,
        "schema": None if schema_only is None else schema_only.summary(),
        "parsed_plan": None if schema_only is None or schema_only.plan is None
        else schema_only.plan.model_dump(mode="json"),
        "validation": None if validated is None else validated.summary(),
        "validated_plan": None if validated is None or validated.plan is None
        else validated.plan.model_dump(mode="json"),
    }


def _plan_text(plan: Mapping[str, Any]) -> str:
    return json.dumps(plan, indent=1) + "\n"


def entry_name(facts: SceneFacts, output: PlannerOutput) -> str:
    """The file name of an output's entry: scene, facts hash, model, prompt hash, seed."""
    return (f"{_slug(facts.scene)}-{facts_hash(facts)[:8]}-{_slug(output.model_id)}-"
            f"{output.prompt_hash[:8]}-s{output.meta.get('seed')}.json")


def write_cache_entry(directory: str | Path, output: PlannerOutput, facts: SceneFacts,
                      *, rules: str = "full", write_plan: bool = True) -> Path:
    """Store one planner output as a new entry (with its ``.raw.txt`` and, when the full
    validator accepts it, its ``.plan.json``); returns the entry's path.

    The validation is derived here, with the current validator and ``rules``, so an entry
    never holds another rule set's output under the default key. Raises
    :class:`CacheEntryExistsError` when the entry (same key, same seed) exists: entries are
    never overwritten. Nothing is written through a symlink: one at the entry's path or at
    its ``.raw.txt`` / ``.plan.json`` (or a plans folder that is one) raises
    :class:`~forte_torch._safe_io.UnsafePathError` before anything is written.
    """
    from forte_torch._safe_io import (
        make_output_dir,
        refuse_symlink,
        write_new_text,
        write_text_nofollow,
    )

    directory = Path(directory)
    path = directory / entry_name(facts, output)
    raw_file, plan_file = path.with_suffix(".raw.txt"), path.with_suffix(".plan.json")
    for p in (path, raw_file, plan_file):
        refuse_symlink(p, "plan cache file")
    exists = CacheEntryExistsError(
        f"plan cache entry {path.name} already exists in {directory}; entries are never "
        "overwritten: sample another seed, or write into another folder")
    if path.exists():
        raise exists
    make_output_dir(directory, "plans folder", use="a plan cache")
    fh = facts_hash(facts)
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
        "decoding": decoding_config(output.meta),
        "raw_text": output.raw_text,
        **_derived(output.raw_text, facts, rules),
    }
    try:  # O_EXCL | O_NOFOLLOW: fail rather than overwrite, never write through a link
        write_new_text(path, json.dumps(data, indent=1) + "\n", what="plan cache entry")
    except FileExistsError:
        raise exists from None
    if output.raw_text is not None:
        write_text_nofollow(raw_file, output.raw_text, what="plan cache file")
    if write_plan and data["validated_plan"] is not None:
        write_text_nofollow(plan_file, _plan_text(data["validated_plan"]), what="plan cache file")
    return path


@dataclass(frozen=True)
class CacheProblem:
    """One way an entry disagrees with what the current code derives from it."""

    file: str
    what: str

    def __str__(self) -> str:
        return f"{self.file}: {self.what}"


def machine_facts(facts: SceneFacts, osc: Any) -> SceneFacts:
    """The facts this machine derives from an entry's declared facts: the stored derived
    part dropped and computed again by the scene's family (with the OSC gains the entry
    was written with), as an episode on this machine would before it looks the plan up.

    ``osc`` is the OSC configuration that episode runs with (a dataclass: the
    :class:`~forte_torch.control.OSCConfig` the caller builds, e.g. ``OSCConfig()``); the
    entry's stored gains (``kp``, ``max_offset``) replace its own. The caller passes it
    because planning sits below control and imports nothing from it; the family comes from
    the registry, not from :mod:`forte_torch.tasks`, for the same reason."""
    import dataclasses as dc

    robot = facts.extra.get("robot") if isinstance(facts.extra, Mapping) else None
    gains = {k: float(robot[k]) for k in ("kp", "max_offset")
             if isinstance(robot, Mapping) and isinstance(robot.get(k), (int, float))}
    extra = {k: v for k, v in facts.extra.items() if k != "robot"}
    declared = dc.replace(facts, extra=extra)
    family, _ = _registry.scene_entry(facts.scene)
    return family.robot_facts(declared, dc.replace(osc, **gains))


def _numbers_differ(stored: Any, live: Any, path: str = "") -> str | None:
    """The first place where two JSON-like records differ beyond the derived tolerance
    (structure exactly, numbers to :data:`DERIVED_RTOL` / :data:`DERIVED_ATOL`)."""
    if isinstance(stored, bool) or isinstance(live, bool) or not (
            isinstance(stored, (int, float)) and isinstance(live, (int, float))):
        if isinstance(stored, Mapping) and isinstance(live, Mapping):
            if set(stored) != set(live):
                return f"{path or 'record'}: keys {sorted(set(stored) ^ set(live))} differ"
            for k in sorted(stored):
                found = _numbers_differ(stored[k], live[k], f"{path}.{k}" if path else str(k))
                if found:
                    return found
            return None
        if isinstance(stored, (list, tuple)) and isinstance(live, (list, tuple)):
            if len(stored) != len(live):
                return f"{path}: {len(stored)} values stored, {len(live)} computed here"
            for i, (a, b) in enumerate(zip(stored, live, strict=True)):
                found = _numbers_differ(a, b, f"{path}[{i}]")
                if found:
                    return found
            return None
        return None if stored == live else f"{path}: stored {stored!r}, computed here {live!r}"
    if abs(float(stored) - float(live)) <= DERIVED_ATOL + DERIVED_RTOL * abs(float(live)):
        return None
    return f"{path}: stored {stored!r}, computed here {live!r}"


def entry_record_problems(d: Mapping[str, Any]) -> list[str]:
    """What is missing or of the wrong type in an entry's record (one line each)."""
    out = []
    for key in ("model_id", "prompt_hash", "facts_hash"):
        if not isinstance(d.get(key), str):
            out.append(f"{key} must be a string, got {type(d.get(key)).__name__}")
    if not isinstance(d.get("facts"), Mapping):
        out.append(f"facts must be an object, got {type(d.get('facts')).__name__}")
    meta = d.get("meta", {})
    if not isinstance(meta, Mapping):
        out.append(f"meta must be an object, got {type(meta).__name__}")
    else:
        n = meta.get("n_phases", 3)
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 8:
            out.append(f"meta.n_phases must be an integer in [1, 8], got {n!r}")
        if meta.get("seed") is not None and (isinstance(meta["seed"], bool) or not isinstance(meta["seed"], int)):
            out.append(f"meta.seed must be an integer or null, got {meta['seed']!r}")
    for key in ("raw_text", "prompt_text"):
        if d.get(key) is not None and not isinstance(d[key], str):
            out.append(f"{key} must be a string or null, got {type(d[key]).__name__}")
    version = d.get("validator_version", 1)
    if isinstance(version, bool) or not isinstance(version, int):
        out.append(f"validator_version must be an integer, got {version!r}")
    if d.get("validator_rules", "full") not in ("full", "paper"):
        out.append(f"validator_rules must be 'full' or 'paper', got {d.get('validator_rules')!r}")
    return out


def _entry_problems(entry: CacheEntry, osc: Any) -> list[CacheProblem]:
    d, name, out = entry.data, entry.path.name, []
    malformed = entry_record_problems(d)
    if malformed:  # a malformed entry is a problem, not a crash
        return [CacheProblem(name, f"malformed entry: {m}") for m in malformed]
    try:
        facts = entry.facts()
    except Exception as exc:  # a malformed facts record is a problem, not a crash
        return [CacheProblem(name, f"facts do not rebuild a SceneFacts: {exc}")]
    if facts_hash(facts) != entry.facts_hash:
        out.append(CacheProblem(name, "facts_hash does not match its facts record"))
    try:
        live = machine_facts(facts, osc)
    except Exception as exc:  # the scene or its family is gone: every lookup misses
        return [*out, CacheProblem(name, f"this machine cannot derive the scene's facts: {exc}")]
    if facts_hash(live) != entry.facts_hash:
        out.append(CacheProblem(
            name, f"a lookup on this machine misses: its facts key here is {facts_hash(live)[:8]}, "
            f"the entry's {entry.facts_hash[:8]}"))
    stored_derived = {"force_budget": facts.force_budget, "robot": facts.extra.get("robot")}
    # an entry written before its family derived robot facts (the spring family's press
    # capacity) is compared on its force budget only
    live_derived = {"force_budget": live.force_budget,
                    "robot": live.extra.get("robot") if stored_derived["robot"] is not None else None}
    drift = _numbers_differ(json.loads(json.dumps(stored_derived, default=repr)),
                            json.loads(json.dumps(live_derived, default=repr)))
    if drift:
        out.append(CacheProblem(name, "the robot model changed: its derived facts differ from this "
                                f"machine's beyond rtol {DERIVED_RTOL:g} / atol {DERIVED_ATOL:g} ({drift})"))
    text = d.get("prompt_text")
    n_phases = int(d.get("meta", {}).get("n_phases", 3))
    style = prompt_style_of(d.get("meta", {}))
    if style not in PROMPT_STYLES:
        return [*out, CacheProblem(name, f"meta.prompt_style {style!r} is not one of "
                                   f"{', '.join(PROMPT_STYLES)}")]
    example = d.get("meta", {}).get("example")
    try:
        shown = None if example is None else PhasePlan.model_validate(example)
    except ValueError as exc:
        return [*out, CacheProblem(name, f"meta.example is not a phase plan: {exc}")]
    messages = build_messages_for(PlanContext(facts=live, n_phases=n_phases, example=shown), style)
    if isinstance(text, str) and text != render_messages(messages):
        out.append(CacheProblem(name, "prompt_text is not the prompt the current code builds from "
                                "its facts (the prompt changed: the entry is another prompt's)"))
    elif prompt_hash(messages) != entry.prompt_hash:
        out.append(CacheProblem(name, "prompt_hash does not match the prompt"))
    if entry.validator_version != VALIDATOR_VERSION:
        out.append(CacheProblem(name, f"validator_version {entry.validator_version} != current "
                                f"{VALIDATOR_VERSION}"))
    derived = _derived(entry.raw_text, facts, entry.validator_rules)
    for key in ("schema", "parsed_plan", "validation", "validated_plan"):
        if d.get(key) != json.loads(json.dumps(derived[key])):
            out.append(CacheProblem(name, f"stale {key}: the current validator ({entry.validator_rules} "
                                    f"rules) derives something else from the raw text"))
    from forte_torch._safe_io import LIMITS, UnreadableFileError, read_json, read_text

    root = entry.path.parent
    raw = entry.path.with_suffix(".raw.txt")
    if os.path.lexists(raw) and entry.raw_text is not None:
        try:
            stored_raw: str | None = read_text(raw, what="plan cache file", limit=LIMITS["plan"],
                                               root=root)
        except UnreadableFileError as exc:
            stored_raw = None
            out.append(CacheProblem(raw.name, _reason(exc, raw)))
        if stored_raw is not None and stored_raw != entry.raw_text:
            out.append(CacheProblem(raw.name, "differs from the entry's raw_text"))
    plan_file = entry.path.with_suffix(".plan.json")
    if os.path.lexists(plan_file):
        try:
            stored_plan: Any = read_json(plan_file, what="plan cache file", limit=LIMITS["plan"],
                                         root=root, expect=None)
        except UnreadableFileError as exc:
            stored_plan = exc
        if derived["validated_plan"] is None:
            out.append(CacheProblem(plan_file.name, "exists, but the validator rejects the plan"))
        elif isinstance(stored_plan, Exception):
            out.append(CacheProblem(plan_file.name, _reason(stored_plan, plan_file)))
        elif stored_plan != json.loads(json.dumps(derived["validated_plan"])):
            out.append(CacheProblem(plan_file.name, "is not the validated plan"))
    return out


def verify_cache(directory: str | Path, *, osc: Any) -> tuple[int, list[CacheProblem]]:
    """Re-derive every entry of ``directory`` from its raw text and facts; returns the number
    of entries and every disagreement (none: the cache tells the truth). ``osc``: the OSC
    configuration this machine's episodes run with (see :func:`machine_facts`)."""
    problems: list[CacheProblem] = []
    entries = load_cache_entries(directory, problems)
    for e in entries:
        problems += _entry_problems(e, osc)
    return len(entries), problems


def refresh_cache(directory: str | Path, *, osc: Any) -> list[str]:
    """Re-derive the validated parts (and ``.plan.json``) of every stale entry with the
    current validator; the raw text, prompt and metadata are kept. Returns the files
    rewritten. Entries whose prompt no longer matches are left alone (they are another
    prompt's, and ``verify`` keeps reporting them). ``osc`` as in :func:`verify_cache`."""
    changed = []
    for e in load_cache_entries(directory, []):  # unreadable files: `verify` reports them
        problems = _entry_problems(e, osc)
        if not problems or any("prompt" in p.what or "facts" in p.what or "malformed" in p.what
                               or "lookup" in p.what or "robot model" in p.what for p in problems):
            continue
        data = dict(e.data)
        data.update(_derived(e.raw_text, e.facts(), e.validator_rules))
        from forte_torch._safe_io import write_text_nofollow

        write_text_nofollow(e.path, json.dumps(data, indent=1) + "\n", what="plan cache entry")
        plan_file = e.path.with_suffix(".plan.json")
        if data["validated_plan"] is not None:
            write_text_nofollow(plan_file, _plan_text(data["validated_plan"]), what="plan cache file")
        elif plan_file.exists():
            plan_file.unlink()
        changed.append(e.path.name)
    return changed


def rekey_cache(directory: str | Path) -> list[tuple[str, str]]:
    """Give every entry whose stored ``facts_hash`` is not the current key of its own facts
    record (written under an older key rule) the current key, and the file names that go
    with it (the entry, its ``.raw.txt`` and ``.plan.json``). Nothing else changes: the raw
    model text, the prompt, the facts record and the sampling metadata stay as written.
    Returns ``(old name, new name)`` pairs; a name already taken is refused.
    """
    moved = []
    for e in load_cache_entries(directory, []):  # unreadable files: `verify` reports them
        if entry_record_problems(e.data):
            continue
        try:
            key = facts_hash(e.facts())
        except Exception:  # verify reports a facts record that does not rebuild
            continue
        if key == e.facts_hash:
            continue
        old_prefix = f"-{e.facts_hash[:8]}-"
        if old_prefix not in e.path.name:
            raise PlannerError(f"cache entry {e.path.name} does not carry its key {e.facts_hash[:8]} "
                               "in its name; rename it by hand")
        new_path = e.path.with_name(e.path.name.replace(old_prefix, f"-{key[:8]}-", 1))
        if new_path.exists():
            raise CacheEntryExistsError(f"cannot rekey {e.path.name}: {new_path.name} already exists")
        data = dict(e.data)
        data["facts_hash"] = key
        from forte_torch._safe_io import refuse_symlink, write_new_text

        for suffix in (".raw.txt", ".plan.json"):
            refuse_symlink(e.path.with_suffix(suffix), "plan cache file")
            if new_path.with_suffix(suffix).exists() or new_path.with_suffix(suffix).is_symlink():
                raise CacheEntryExistsError(f"cannot rekey {e.path.name}: "
                                            f"{new_path.with_suffix(suffix).name} already exists")
        write_new_text(new_path, json.dumps(data, indent=1) + "\n", what="plan cache entry")
        for suffix in (".raw.txt", ".plan.json"):
            companion = e.path.with_suffix(suffix)
            if companion.is_file():
                companion.rename(new_path.with_suffix(suffix))
        e.path.unlink()
        moved.append((e.path.name, new_path.name))
    return moved


def load_cache_entries(directory: str | Path,
                       problems: list[CacheProblem] | None = None) -> list[CacheEntry]:
    """Every cache entry in ``directory`` (sorted by file name).

    Every ``*.json`` file is read with :func:`~forte_torch._safe_io.read_json` (a regular
    file of at most 4 MiB, never through a link, no NaN): one that cannot be read (a link, a
    FIFO, a folder, an unreadable, huge or non-JSON file) is no entry, and with ``problems``
    given its one-line reason is appended there (``forte cache verify`` reports it); without
    it, such a file is an :class:`~forte_torch._safe_io.UnreadableFileError`. A JSON value
    without the cache format is not an entry and is passed over (a ``.plan.json``
    companion silently; any other file with a ``problems`` line)."""
    from forte_torch._safe_io import LIMITS, UnreadableFileError, list_files, read_json

    directory = Path(directory)
    if not directory.is_dir():
        return []
    entries = []
    for p in list_files(directory, ".json"):
        try:
            data = read_json(p, what="plan cache file", limit=LIMITS["cache entry"], root=directory,
                             expect=None)
        except UnreadableFileError as exc:
            if problems is None:
                raise
            problems.append(CacheProblem(p.name, _reason(exc, p)))
            continue
        if isinstance(data, dict) and data.get("format") == CACHE_FORMAT:
            entries.append(CacheEntry(p, data))
        elif problems is not None and not p.name.endswith(".plan.json"):
            what = f"a JSON object with format {data.get('format')!r}" if isinstance(data, dict) \
                else f"a JSON {type(data).__name__}"
            problems.append(CacheProblem(p.name, f"not a cache entry ({what}; an entry is a JSON "
                                         f"object with \"format\": {CACHE_FORMAT}); no lookup reads it"))
    return entries


def _reason(exc: Exception, path: Path) -> str:
    """The part of a reader's one-line error after the file's name."""
    text = str(exc)
    head = f"{str(path)!r} "
    return text.split(head, 1)[1] if head in text else text


class CachedPlanner(TextPlanner):
    """Replays stored plans offline, keyed by model id + prompt hash + scene-facts hash.

    The key is the prompt hash, the scene-facts hash, the model id, the decoding
    configuration and the validator version: an entry written by another validator version
    does not hit (``forte cache refresh DIR`` re-derives it).

    Args:
        directory: the cache folder (e.g. ``experiments/plans``).
        model_id: which model's plans to replay (None: any).
        seed: which sample to replay (None: the first match by file name).
        decoding: the decoding configuration to match (None: any; a fallback model's own
            when it has one).
        fallback: a planner to call, and store, on a miss; without one a miss is a failed
            call (a :class:`PlannerError` with the command that fills the cache).
        prompt_style: whose prompt the key is: ``compact`` (the model planners' default) or
            ``full`` (:data:`~forte_torch.planning.compact.PROMPT_STYLES`); a fallback
            model's own when it has one; None: an entry of either style, each matched
            against the prompt of its own style.
        memory: a plan-memory folder: a first plan's prompt (and so its key) shows the
            nearest remembered plan (:mod:`~forte_torch.planning.memory`); a fallback
            model's own when it has one.
    """

    name = "cache"

    def __init__(self, directory: str | Path, *, model_id: str | None = None,
                 seed: int | None = None, fallback: Planner | None = None,
                 decoding: Mapping[str, Any] | None = None, prompt_style: str | None = None,
                 memory: str | Path | None = None):
        self.directory = Path(directory)
        fallback_config = getattr(fallback, "config", None)
        if prompt_style is None:
            prompt_style = getattr(fallback_config, "prompt_style", None)
        self.memory = memory if memory is not None else getattr(fallback_config, "memory", None)
        self.prompt_style = None if prompt_style is None else check_prompt_style(str(prompt_style))
        self.model_id = model_id
        self.seed = seed
        self.fallback = fallback
        if decoding is None and fallback is not None and hasattr(fallback, "decoding"):
            decoding = fallback.decoding
        self.decoding = None if decoding is None else decoding_config(decoding)

    def messages(self, context: PlanContext, style: str | None = None) -> list[dict[str, str]]:
        """The prompt in ``style`` (default: this cache's, else the default style) whose hash
        is the key for ``context`` (with the memory's example, where this cache has one)."""
        from forte_torch.planning.memory import with_example

        return build_messages_for(with_example(context, self.memory)[0],
                                  style or self.prompt_style or DEFAULT_PROMPT_STYLE)

    def lookup(self, context: PlanContext) -> CacheEntry | None:
        styles = PROMPT_STYLES if self.prompt_style is None else (self.prompt_style,)
        hashes = {st: prompt_hash(self.messages(context, st)) for st in styles}
        fh = facts_hash(context.facts)
        unreadable: list[CacheProblem] = []  # no entry; `forte cache verify` names each one
        for e in load_cache_entries(self.directory, unreadable):
            if entry_record_problems(e.data):
                continue  # malformed: `forte cache verify` names what is wrong with it
            style = prompt_style_of(e.data.get("meta", {}))
            if hashes.get(style) != e.prompt_hash or e.facts_hash != fh:
                continue
            if self.model_id is not None and e.model_id != self.model_id:
                continue
            if self.seed is not None and e.seed != self.seed:
                continue
            if self.decoding is not None and e.decoding != self.decoding:
                continue
            if e.validator_version != VALIDATOR_VERSION:
                continue
            return e
        return None

    def _replayable(self, e: CacheEntry) -> bool:
        """Whether ``e`` is an entry this planner may replay at all (its filters, the
        current validator version, a raw text)."""
        if entry_record_problems(e.data) or e.raw_text is None:
            return False
        meta = e.data.get("meta", {})
        if self.prompt_style is not None and prompt_style_of(meta) != self.prompt_style:
            return False
        if (meta.get("example") is not None) != (self.memory is not None):
            return False  # a prompt with a recalled plan only for a cache with a memory
        return ((self.model_id is None or e.model_id == self.model_id)
                and (self.decoding is None or e.decoding == self.decoding)
                and e.validator_version == VALIDATOR_VERSION)

    def nearest(self, context: PlanContext) -> tuple[CacheEntry, float] | None:
        """The entry an episode replays where no entry holds its exact key, and the facts
        distance to it (:func:`facts_distance`); None when the cache has no entry of the
        scene.

        The rule (the same wherever a cache planner runs: the CLI, sweeps, the experiment
        scripts): among the replayable entries of the same scene, those whose declared
        facts lie nearest (within 1e-9 of the least distance); of them, the one whose
        sample seed is :attr:`seed`, else the one at ``seed mod n`` in seed order (n of
        them), else (``seed`` None) the lowest seed. Its raw text is validated against the
        asking scene's facts, as any planner's is."""
        scene = context.facts.scene
        scored = []
        for e in load_cache_entries(self.directory, []):
            if e.data.get("scene") != scene or not self._replayable(e):
                continue
            try:
                d = facts_distance(context.facts, e.data.get("facts", {}))
            except (TypeError, ValueError):
                continue  # a facts record that does not compare: `forte cache verify` names it
            scored.append((d, e))
        if not scored:
            return None
        best = min(d for d, _ in scored)
        near = sorted((e for d, e in scored if d <= best + 1e-9),
                      key=lambda e: (e.seed if isinstance(e.seed, int) else -1, e.path.name))
        if self.seed is None:
            return near[0], best
        same = [e for e in near if e.seed == self.seed]
        return (same[0] if same else near[self.seed % len(near)]), best

    def scenes(self) -> dict[str, int]:
        """Scene name -> how many replayable entries this planner has for it."""
        out: dict[str, int] = {}
        for e in load_cache_entries(self.directory, []):
            if self._replayable(e):
                out[str(e.data.get("scene"))] = out.get(str(e.data.get("scene")), 0) + 1
        return dict(sorted(out.items()))

    def generate(self, context: PlanContext) -> PlannerOutput:
        t0 = time.perf_counter()
        entry = self.lookup(context)
        match, distance = "exact", 0.0
        if entry is None and self.fallback is None and not context.is_revision:
            found = self.nearest(context)
            if found is not None:
                (entry, distance), match = found, "nearest"
        if entry is None:
            if self.fallback is not None:
                out = self.fallback.generate(context)
                # first plans only: a revision prompt carries this run's measurements
                if out.raw_text is not None and not context.is_revision:
                    try:
                        write_cache_entry(self.directory, out, context.facts)
                    except CacheEntryExistsError:
                        pass  # a stale entry of the same name stays as it is; verify reports it
                return out
            messages = self.messages(context)
            if context.is_revision:
                err: PlannerError = CacheMissError(
                    "a plan cache holds first plans only (a revision prompt carries the run's own "
                    "measurements); the revision falls to the rule edit")
            else:
                have = ", ".join(f"{k} ({n})" for k, n in self.scenes().items()) or "none"
                err = CacheMissError(
                    f"no cached plan in {self.directory} for scene {context.facts.scene!r} "
                    f"(model {self.model_id or 'any'}, {self.prompt_style or 'any'} prompt style); "
                    f"scenes with plans: {have}; fill it with `forte plan --task "
                    f"{context.facts.scene} --planner smollm2 --prompt-style "
                    f"{self.prompt_style or DEFAULT_PROMPT_STYLE} --out {self.directory}`")
            return PlannerOutput(self.name, self.model_id or "unknown", None,
                                 render_messages(messages), prompt_hash(messages),
                                 time.perf_counter() - t0, err, {})
        d = entry.data
        return PlannerOutput(self.name, entry.model_id, entry.raw_text, str(d["prompt_text"]),
                             entry.prompt_hash, time.perf_counter() - t0, None,
                             {**dict(d.get("meta", {})), "cache_file": entry.path.name,
                              "cache_match": match, "cache_distance": round(distance, 6)})


class FilePlanner:
    """Replays one stored plan at every call: a cache entry (its ``raw_text``), a plan JSON
    or a raw model-output text file.

    The raw text goes through the same parse -> schema -> (validator) path as a live model's,
    so ``use_validator=False`` replays the unrepaired plan.
    """

    name = "file"

    def __init__(self, path: str | Path) -> None:
        from forte_torch._safe_io import LIMITS, UnreadableFileError, loads_json, read_text

        self.path = Path(path)
        text = read_text(self.path, what="plan file", limit=LIMITS["cache entry"])
        try:
            data = loads_json(text, what="plan file")
        except UnreadableFileError:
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
