"""A memory of plans that worked (beyond the paper).

A :class:`PlanMemory` is a folder of validated plans that succeeded, each stored with the
scene facts a model may see (:func:`visible_facts`: the scene, its family, the contact
point, the press direction, the target depth, a declared force band, the force budget, the
object's mass and the wall's friction; never the declared stiffness, which prompts never
show). :meth:`PlanMemory.recall` returns the stored plan of the same task family whose
visible facts lie nearest the asking scene's, and a model planner with a memory
(``planner.memory=DIR``) shows that plan in its first-plan prompt as an example
(:attr:`~forte_torch.planning.prompts.PlanContext.example`).

What the example carries: a validated plan, so its numbers include what the validator
derived on the scene it ran on. On the spring family those are bands from that scene's
declared stiffness; the memory never indexes by stiffness, so a recalled plan may come from
a scene with another k, as the model's prompt would not tell them apart either. Measure what
the model adds beyond the recalled plan (``model_share(proposal, plan, template=recalled)``)
so that copying is not counted as planning.

Records are JSON files named by the hash of their content; :meth:`PlanMemory.add` never
overwrites one and writes nothing through a symlink. Each record also keeps the complete
facts its plan was validated on (``validated_on``; never shown to a model), so that a
record is recalled only while it is what it claims to be: a readable regular file of the
memory folder (:func:`~forte_torch._safe_io.read_json`: no link, FIFO, device or huge file),
with well-formed, finite visible facts, a schema-valid plan, and a plan that the current
validator leaves unchanged on the facts it was validated on. A file that fails any of these
is passed over, with its reason in :attr:`PlanMemory.skipped` and one WARNING line on the
``forte_torch.planning.memory`` logger: one bad file never stops a planner.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from forte_torch.exceptions import ConfigError, ForteError
from forte_torch.planning.schema import PhasePlan
from forte_torch.types import SceneFacts

__all__ = ["MEMORY_FORMAT", "MemoryRecord", "PlanMemory", "example_meta", "facts_problems", "visible_facts",
           "with_example"]

#: Version 2 records keep the facts their plan was validated on (``validated_on``).
MEMORY_FORMAT = 2

log = logging.getLogger(__name__)

#: Scale [unit of the fact] by which a difference in each numeric visible fact counts as
#: one unit of distance in :meth:`PlanMemory.recall`.
_SCALES: Mapping[str, float] = {
    "contact_point": 0.05, "press_axis": 0.2, "target_depth": 0.01, "force_band": 2.0,
    "force_budget": 5.0, "object_mass": 0.1, "friction": 0.2,
}


def visible_facts(facts: SceneFacts) -> dict[str, Any]:
    """The facts of ``facts`` that a model's prompt may show (never the declared stiffness),
    as plain JSON values rounded to 6 significant digits (the same key on any CPU)."""

    def r(x: float) -> float:
        return float(f"{float(x):.6g}")

    return {
        "scene": facts.scene,
        "task_family": facts.task_family,
        "contact_point": [r(x) for x in facts.contact_point],
        "press_axis": [r(x) for x in facts.press_axis],
        "target_depth": None if facts.target_depth is None else r(facts.target_depth),
        "force_band": None if facts.force_band is None else [r(x) for x in facts.force_band],
        "force_budget": r(facts.force_budget),
        "object_mass": None if facts.object_mass is None else r(facts.object_mass),
        "friction": None if facts.friction is None else r(facts.friction),
    }


#: The visible facts a record holds: name -> what the value must be (``text``; a vector of n
#: finite numbers; a finite ``number``; ``?``: or null).
_FACT_SHAPES: Mapping[str, str] = {
    "scene": "text", "task_family": "text", "contact_point": "3", "press_axis": "3",
    "target_depth": "number?", "force_band": "2?", "force_budget": "number",
    "object_mass": "number?", "friction": "number?",
}


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(float(v))


def _fact_problem(key: str, value: Any, shape: str) -> str | None:
    if shape.endswith("?"):
        if value is None:
            return None
        shape = shape[:-1]
    if shape == "text":
        return None if isinstance(value, str) else f"facts.{key} must be a string, got {value!r}"
    if shape == "number":
        return None if _is_number(value) else f"facts.{key} must be a finite number, got {value!r}"
    n = int(shape)
    if isinstance(value, list) and len(value) == n and all(_is_number(v) for v in value):
        return None
    return f"facts.{key} must be a list of {n} finite numbers, got {value!r}"


def facts_problems(facts: Any) -> list[str]:
    """Why ``facts`` is not a record's visible facts (:func:`visible_facts`' keys, each of
    its type and length, every number finite); ``[]`` when it is."""
    if not isinstance(facts, Mapping):
        return [f"facts must be a JSON object, got {type(facts).__name__}"]
    out = [f"facts lacks {k!r}" for k in _FACT_SHAPES if k not in facts]
    out += [f"facts has an unknown key {k!r}" for k in facts if k not in _FACT_SHAPES]
    out += [p for k, shape in _FACT_SHAPES.items() if k in facts
            for p in [_fact_problem(k, facts[k], shape)] if p is not None]
    return out


def _distance(a: Mapping[str, Any], b: Mapping[str, Any]) -> float:
    """Scaled Euclidean distance between two visible-fact records (another scene: +1; a
    fact one has and the other lacks: +1)."""
    total = 0.0 if a["scene"] == b["scene"] else 1.0
    for key, scale in _SCALES.items():
        x, y = a.get(key), b.get(key)
        if x is None and y is None:
            continue
        if x is None or y is None:
            total += 1.0
            continue
        xs, ys = (x, y) if isinstance(x, list) else ([x], [y])
        total += sum(((float(p) - float(q)) / scale) ** 2 for p, q in zip(xs, ys, strict=True))
    return math.sqrt(total)


@dataclass(frozen=True)
class MemoryRecord:
    """One remembered plan: the visible facts it succeeded on, the validated plan, where it
    came from (``source``: a run name or a cache entry) and what it reached (``outcome``)."""

    name: str
    facts: Mapping[str, Any]
    plan: PhasePlan
    source: str
    outcome: Mapping[str, Any]
    #: the complete facts the plan was validated on (what :meth:`PlanMemory.recall`
    #: re-validates it on; never shown to a model)
    validated_on: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"format": MEMORY_FORMAT, "facts": dict(self.facts),
                "plan": self.plan.model_dump(mode="json"), "source": self.source,
                "outcome": dict(self.outcome), "validated_on": dict(self.validated_on)}

    def validation_problem(self) -> str | None:
        """Why the current validator does not accept this record's plan as it stands on the
        facts it was validated on (None: it does: the plan comes back unchanged)."""
        from forte_torch.planning.validators import validate_plan

        try:
            facts = SceneFacts.from_dict(self.validated_on)
        except (ForteError, TypeError, ValueError) as exc:
            return f"validated_on does not rebuild the facts the plan was validated on ({exc})"
        if facts.task_family != self.facts.get("task_family") or facts.scene != self.facts.get("scene"):
            return "validated_on names another scene or family than its facts"
        try:
            result = validate_plan(self.plan, facts)
        except (ForteError, ValueError) as exc:
            return f"the validator rejects its plan ({exc})"
        if result.repairs:
            r = result.repairs[0]
            return (f"the validator changes its plan on the facts it was validated on "
                    f"({len(result.repairs)} repair(s), first {r.field}: {json.dumps(r.old)} -> "
                    f"{json.dumps(r.new)}): not a validated plan")
        return None


class PlanMemory:
    """Validated plans that succeeded, in a folder, recalled by the nearest visible facts.

    Args:
        directory: the memory folder (created by the first :meth:`add`).
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        if self.directory.exists() and not self.directory.is_dir():
            raise ConfigError(f"plan memory {str(self.directory)!r} is a file; a memory is a "
                              "folder of JSON records")
        #: ``(file name, why)`` of every file the last :meth:`records` or :meth:`recall`
        #: passed over
        self.skipped: list[tuple[str, str]] = []

    def _load(self, path: Path) -> MemoryRecord:
        """The record in ``path``; a :class:`ConfigError` (one line, naming the file and the
        field) for anything that is not one."""
        from forte_torch._safe_io import LIMITS, read_json

        data = read_json(path, what="plan memory record", limit=LIMITS["memory record"],
                         root=self.directory)
        bad: list[str] = []
        if data.get("format") != MEMORY_FORMAT:
            bad.append(f"format {data.get('format')!r} is not {MEMORY_FORMAT}")
        bad += facts_problems(data.get("facts"))
        if not isinstance(data.get("source"), str):
            bad.append(f"source must be a string, got {data.get('source')!r}")
        if not isinstance(data.get("outcome", {}), dict):
            bad.append("outcome must be a JSON object")
        if not isinstance(data.get("validated_on"), dict):
            bad.append("validated_on must be a JSON object (the facts the plan was validated on)")
        plan = None
        if not bad:
            try:
                plan = PhasePlan.model_validate(data.get("plan"))
            except ValueError as exc:
                first = str(exc).splitlines()
                bad.append(f"plan is not a phase plan ({' '.join(first[:3])})")
        if bad:
            raise ConfigError(f"plan memory record {path.name} is not a memory record (facts, plan, "
                              f"source, validated_on): {'; '.join(bad[:3])}")
        assert plan is not None
        return MemoryRecord(path.stem, data["facts"], plan, data["source"],
                            data.get("outcome", {}), data["validated_on"])

    def _skip(self, name: str, why: str) -> None:
        self.skipped.append((name, why))
        log.warning("plan memory %s: passed over %s: %s", self.directory, name, why)

    def records(self) -> list[MemoryRecord]:
        """Every record that reads and is well formed, sorted by name; every other ``*.json``
        file is passed over, its reason in :attr:`skipped` (a WARNING line each)."""
        from forte_torch._safe_io import list_files

        self.skipped = []
        if not self.directory.is_dir():
            return []
        out = []
        for path in list_files(self.directory, ".json"):
            try:
                out.append(self._load(path))
            except ConfigError as exc:
                self._skip(path.name, str(exc))
        return out

    def add(self, facts: SceneFacts, plan: PhasePlan, *, source: str,
            outcome: Mapping[str, Any] | None = None) -> MemoryRecord:
        """Remember ``plan`` (validated, and successful on the scene of ``facts``). Returns
        the record; adding the same plan for the same facts again returns the stored one."""
        from forte_torch._safe_io import make_output_dir, refuse_symlink, write_new_text

        rec = {"format": MEMORY_FORMAT, "facts": visible_facts(facts),
               "plan": plan.model_dump(mode="json"), "source": source,
               "outcome": dict(outcome or {}),
               "validated_on": json.loads(json.dumps(dataclasses.asdict(facts), default=repr))}
        key = json.dumps({"facts": rec["facts"], "plan": rec["plan"]}, sort_keys=True)
        name = f"{facts.scene}-{hashlib.sha256(key.encode()).hexdigest()[:12]}"
        path = self.directory / f"{name}.json"
        refuse_symlink(path, "plan memory record")
        if path.exists():
            return self._load(path)  # one that is not a record: a one-line ConfigError
        make_output_dir(self.directory, "plan memory folder", use="a plan memory")
        write_new_text(path, json.dumps(rec, indent=1) + "\n", what="plan memory record")
        return MemoryRecord(name, rec["facts"], plan, source, rec["outcome"], rec["validated_on"])

    def recall(self, facts: SceneFacts, *, exclude: Iterable[str] = ()) -> MemoryRecord | None:
        """The record of ``facts``' task family whose visible facts are nearest (ties: by
        name), skipping records whose ``source`` is in ``exclude``; None if there is none.
        Only a record whose plan the current validator accepts unchanged on the facts it was
        validated on is a candidate (:meth:`MemoryRecord.validation_problem`); the others
        are passed over, with their reasons in :attr:`skipped`."""
        want, skip = visible_facts(facts), set(exclude)
        ranked = []
        for r in self.records():
            if r.facts.get("task_family") != facts.task_family or r.source in skip:
                continue
            ranked.append(((_distance(want, r.facts), r.name), r))
        for _, r in sorted(ranked, key=lambda kr: kr[0]):
            why = r.validation_problem()
            if why is None:
                return r
            self._skip(f"{r.name}.json", why)
        return None


def with_example(context: Any, memory: str | Path | None) -> tuple[Any, MemoryRecord | None]:
    """``context`` with the nearest remembered plan of ``memory`` as its example (first plans
    without an example only; a revision, or no memory, or no record: ``context`` as is)."""
    import dataclasses

    if memory is None or context.is_revision or context.example is not None:
        return context, None
    rec = PlanMemory(memory).recall(context.facts)
    if rec is None:
        return context, None
    return dataclasses.replace(context, example=rec.plan), rec


def example_meta(context: Any, record: MemoryRecord | None) -> dict[str, Any]:
    """What a planner output's ``meta`` records of the example its prompt showed (the plan
    cache rebuilds the prompt from it): ``{}`` without one."""
    if context.example is None:
        return {}
    out: dict[str, Any] = {"example": context.example.model_dump(mode="json")}
    if record is not None:
        out["memory_record"] = record.name
    return out
