"""The compact prompt style: short keys, integer numbers, a short prompt, the same
:class:`PhasePlan`.

A small model on a CPU pays for every prompt token (prefill) and every output token it
samples. SmolLM2 writes one token per digit and likes ``0.000``, so the numbers, not the
keys, are most of a plan's sampled tokens. The compact style therefore

- renames every key to a short one (``"ph"`` for ``phases``, ``"F"`` for ``force_band``);
- writes every number as an integer in a stated unit: weights, newtons and degrees as
  they are, lengths in millimetres (``"so_mm"``, ``"dz_mm"``, ``"ap_mm"``, ``"d_mm"``) and
  the contact set's fractions in percent (``"u_pct"``, ``"v_pct"``), each with the full
  schema's bounds converted to that unit;
- caps phase names at 12 characters and the recovery hints at 2 of 60 characters;
- replaces the JSON schema text of the system prompt with a short key glossary (the
  constrained decoder enforces the compact schema itself).

:func:`expand_compact` maps a compact plan to the full plan's JSON exactly (keys renamed,
integers divided by their unit: 25 mm is 25 / 1000 = 0.025 m, the same float JSON reads
for ``0.025``), and :func:`process_raw_text` then parses it on the same
parse -> schema -> validator path as every other planner. Every compact plan is a full
plan; the converse holds for plans on the compact grid (whole newtons, millimetres,
percent), which :func:`compact_plan` maps back.

The compact style with the jump-forward decoder is the model planners' default: it keeps
the plans schema-valid at a fifth of the full prompt's time on a CPU
(``experiments/README.md`` gives the measured plan times). The ``full`` style (the JSON
schema text in the prompt, the paper's format) stays as an option:
``TransformersPlannerConfig(prompt_style="full")``. Each style has its own prompt hash, so
their plan-cache entries never mix.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping
from typing import Any

from forte_torch import _registry
from forte_torch.exceptions import ConfigError
from forte_torch.planning.prompts import (
    PlanContext,
    _revision_text,
    build_messages,
    describe_scene,
    example_text,
    schema_flags,
)
from forte_torch.planning.schema import NAME_PATTERN, TEXT_PATTERN, PhasePlan, plan_json_schema

__all__ = [
    "COMPACT_KEYS",
    "DEFAULT_PROMPT_STYLE",
    "FULL_KEYS",
    "PROMPT_STYLES",
    "UNITS",
    "build_compact_messages",
    "build_messages_for",
    "check_prompt_style",
    "compact_json_schema",
    "compact_plan",
    "expand_compact",
    "expand_compact_text",
]

#: Prompt styles a text planner accepts: ``compact`` (this module) and ``full`` (the JSON
#: schema text in the prompt, :func:`~forte_torch.planning.prompts.build_messages`).
PROMPT_STYLES = ("compact", "full")
#: The style a model planner uses unless told otherwise.
DEFAULT_PROMPT_STYLE = "compact"

#: Full key -> compact key, for every object key of :class:`PhasePlan` (injective).
COMPACT_KEYS: Mapping[str, str] = {
    "task_family": "fam",
    "stiffness_prior": "stiff",
    "task_frame": "frame",
    "reference": "ref",
    "yaw_deg": "yaw",
    "phases": "ph",
    "recovery_hints": "hints",
    "name": "n",
    "Q": "Q",
    "lambda_E": "lE",
    "rho": "rho",
    "gamma": "gam",
    "force_band": "F",
    "contact": "c",
    "action_prior": "ap_mm",
    "trigger": "tr",
    "face_axis": "ax",
    "sign": "sg",
    "standoff_m": "so_mm",
    "vertical_offset_m": "dz_mm",
    "gripper": "grip",
    "contact_set": "cs",
    "body": "body",
    "range_u": "u_pct",
    "range_v": "v_pct",
    "cone_deg": "cone",
    "mode": "mode",
    "motion": "mot",
    "lift_m": "lift_mm",
    "tilt_max_deg": "tilt",
    "kind": "k",
    "target_N": "fN",
    "distance_m": "d_mm",
    "target": "to",
}
#: Full keys whose compact numbers are integers, and the divisor that makes them the full
#: plan's value (1000: millimetres to metres, 100: percent to a fraction).
UNITS: Mapping[str, int] = {
    "yaw_deg": 1, "Q": 1, "lambda_E": 1, "rho": 1, "gamma": 1, "force_band": 1, "target_N": 1,
    "cone_deg": 1, "standoff_m": 1000, "vertical_offset_m": 1000, "action_prior": 1000,
    "distance_m": 1000, "range_u": 100, "range_v": 100, "lift_m": 1000, "tilt_max_deg": 1,
}
#: Longest phase name and most / longest recovery hints a compact plan may hold.
COMPACT_NAME_PATTERN = r"^[a-z][a-z0-9_]{0,11}$"
COMPACT_HINTS = 2
COMPACT_TEXT_PATTERN = TEXT_PATTERN.replace("{0,120}", "{0,60}")
#: Compact key -> full key.
FULL_KEYS: Mapping[str, str] = {short: full for full, short in COMPACT_KEYS.items()}
if len(FULL_KEYS) != len(COMPACT_KEYS):  # pragma: no cover - guards edits of the table
    raise ConfigError("COMPACT_KEYS must be injective")

_GLOSSARY = """Keys (every number is a whole number):
fam: task family, one of {families}.
stiff: expected stiffness per axis x, y, z: LOW, MEDIUM or HIGH.
frame: task frame, ref (world or object) and yaw (degrees about world z).
ph: the phases in order. Each phase:
 n: name, lower-case identifier (approach, press, hold).
 Q: tracking weight per axis x, y, z (0 to 1000).
 lE: interaction-energy weight; rho: weight against exceeding F_max; gam: weight against
 dropping below F_min (each 0 to 1000).
 F: force band [F_min, F_max] in newtons.
 c: contact: ax (x, y or z) and sg (+ or -) of the object face to touch, so_mm (standoff,
 millimetres), dz_mm (vertical offset, millimetres), grip (open or closed).
 ap_mm: end-effector motion per control step in millimetres (x, y, z), each -50 to 50.
 tr: when the phase starts: {{"k":"initial"}} for the first phase,
 {{"k":"force_threshold","fN":F}} once the contact force reaches F newtons, or
 {{"k":"proximity","d_mm":D,"to":NAME}} once the hand is within D millimetres of object NAME.
hints: short advice for recovering from failures."""

_SET_GLOSSARY = """
 c.cs: contact set, where on the face the hand may push: body (the object), u_pct and v_pct
 (intervals [lo, hi] along the face's two in-plane axes, percent of the half-size from -100
 to 100; lo = hi is one point), cone (degrees the push may lean from the normal, 0 to 80),
 mode (press, squeeze or edge_push)."""

_MOTION_GLOSSARY = """
 c.cs.mot: where the object should go in a phase that moves it: lift_mm (how far its
 centre should rise above where it started, millimetres) and tilt (the most it may tilt,
 degrees); 0 and 0 in a phase that moves nothing."""


def _integer_bounds(node: dict[str, Any], unit: int) -> dict[str, Any]:
    """A ``number`` schema (or an array of them) as whole multiples of ``1 / unit``."""
    if node.get("type") == "array":
        return {**node, "items": _integer_bounds(node["items"], unit)}
    if node.get("type") != "number":  # pragma: no cover - guards schema edits
        raise ConfigError(f"compact units apply to numbers, got a schema of type {node.get('type')!r}")
    out: dict[str, Any] = {"type": "integer"}
    if "minimum" in node:
        out["minimum"] = math.ceil(round(node["minimum"] * unit, 9))
    if "maximum" in node:
        out["maximum"] = math.floor(round(node["maximum"] * unit, 9))
    return out


def _compact_node(node: Any) -> Any:
    """The schema with every property name (and its ``required`` entry) made compact,
    numbers made integers in their compact unit, names and hints shortened."""
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for key, value in node.items():
            if key == "properties" and isinstance(value, dict):
                props = {}
                for k, v in value.items():
                    v = _integer_bounds(v, UNITS[k]) if k in UNITS else v
                    props[COMPACT_KEYS[k]] = _compact_node(v)
                out[key] = props
            elif key == "required" and isinstance(value, list):
                out[key] = [COMPACT_KEYS[k] for k in value]
            elif key == "pattern" and value == NAME_PATTERN:
                out[key] = COMPACT_NAME_PATTERN
            elif key == "pattern" and value == TEXT_PATTERN:
                out[key] = COMPACT_TEXT_PATTERN
            else:
                out[key] = _compact_node(value)
        return out
    if isinstance(node, list):
        return [_compact_node(v) for v in node]
    return copy.deepcopy(node)


def compact_json_schema(n_phases: int | None = None, *, contact_set: bool = False,
                        motion: bool = False) -> dict[str, Any]:
    """:func:`~forte_torch.planning.schema.plan_json_schema` in compact form, for
    constrained decoding: the same objects, enums and required keys, short keys, integer
    numbers within the full bounds, names of at most 12 characters, at most 2 hints."""
    schema = _compact_node(plan_json_schema(n_phases, contact_set=contact_set, motion=motion))
    schema["properties"]["hints"]["maxItems"] = COMPACT_HINTS
    return schema


def _scaled(value: Any, unit: int) -> Any:
    if isinstance(value, list):
        return [_scaled(v, unit) for v in value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return value  # the schema rejects it and says why
    return value / unit


def expand_compact(data: Any) -> Any:
    """A compact plan (parsed JSON) as the full plan's JSON: keys renamed, integers divided
    by their unit (:data:`UNITS`).

    Keys that are not compact keys are kept as they are, so the schema rejects them and
    names them (the plan's models forbid unknown keys).
    """
    if isinstance(data, dict):
        out = {}
        for key, value in data.items():
            full = FULL_KEYS.get(key, key)
            out[full] = _scaled(value, UNITS[full]) if full in UNITS else expand_compact(value)
        return out
    if isinstance(data, list):
        return [expand_compact(v) for v in data]
    return data


def _on_grid(value: Any, unit: int, key: str) -> Any:
    if isinstance(value, list):
        return [_on_grid(v, unit, key) for v in value]
    scaled = value * unit
    whole = round(scaled)
    if abs(scaled - whole) > 1e-9 * max(1.0, abs(scaled)) or whole / unit != value:
        raise ConfigError(f"{key}={value!r} is not on the compact grid (whole multiples of "
                          f"1/{unit}); the compact style cannot write it")
    return whole


def compact_plan(plan: PhasePlan) -> dict[str, Any]:
    """The inverse of :func:`expand_compact`: ``plan`` as a compact JSON object.

    Raises :class:`ConfigError` for a plan off the compact grid (a length that is not a
    whole millimetre, a fractional weight or force).
    """
    if not isinstance(plan, PhasePlan):
        raise ConfigError(f"compact_plan needs a PhasePlan, got {type(plan).__name__}")

    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            return {COMPACT_KEYS[k]: (_on_grid(v, UNITS[k], k) if k in UNITS else walk(v))
                    for k, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(plan.model_dump(mode="json", exclude_none=True))


def expand_compact_text(text: str) -> str | None:
    """The full JSON text of a compact model output, or None when it is no JSON object
    (the caller then parses the model's text as it is, so the parse stage reports why)."""
    from forte_torch.exceptions import PlanParseError
    from forte_torch.planning.outcome import extract_json

    try:
        data = json.loads(extract_json(text))
    except (PlanParseError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict):
        return None
    return json.dumps(expand_compact(data), separators=(",", ":"))


def _compact_revision_text(ctx: PlanContext) -> str:
    """The full style's revision text with the plan it shows (the planner's own proposal, or the
    validated plan in force when ``reveal_validated_plan``) written in compact keys."""
    assert ctx.current_plan is not None
    text = _revision_text(ctx)
    shown = ctx.current_plan if ctx.reveal_validated_plan else ctx.proposed_plan
    if shown is None:
        return text  # no plan JSON in the text: only the phase names
    short = json.dumps(_compact_view(shown), separators=(",", ":"))
    return text.replace(shown.model_dump_json(), short)


def _compact_view(plan: PhasePlan) -> Any:
    """``plan`` in compact keys and units for a prompt; a value off the compact grid (a
    validator repair such as a 2.8 N band edge) is shown rounded to 2 decimals."""

    def shown(value: Any, unit: int) -> Any:
        if isinstance(value, list):
            return [shown(v, unit) for v in value]
        scaled = round(value * unit, 2)
        return int(scaled) if scaled == int(scaled) else scaled

    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            return {COMPACT_KEYS[k]: (shown(v, UNITS[k]) if k in UNITS else walk(v))
                    for k, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(plan.model_dump(mode="json", exclude_none=True))


def build_compact_messages(ctx: PlanContext) -> list[dict[str, str]]:
    """Chat messages (system + user) in the compact style: the key glossary instead of the
    JSON schema text; the scene description is the full style's."""
    with_set, with_motion = schema_flags(ctx.facts)
    system = (
        "You are the phase planner of a robot arm with a force-aware controller. "
        "Reply with one compact JSON object using the keys below, and nothing else.\n"
        + _GLOSSARY.format(families=", ".join(_registry.family_names()))
        + (_SET_GLOSSARY if with_set else "")
        + (_MOTION_GLOSSARY if with_motion else "")
        + f"\nUse exactly {ctx.n_phases} phases."
    )
    user = describe_scene(ctx.facts)
    if ctx.is_revision:
        user += "\n\n" + _compact_revision_text(ctx)
    else:
        if ctx.example is not None:
            user += "\n\n" + example_text(json.dumps(_compact_view(ctx.example),
                                                      separators=(",", ":")))
        user += "\n\nWrite the phase plan."
    return [{"role": "system", "content": system}, {"role": "user", "content": user}]


def check_prompt_style(style: str) -> str:
    """``style`` if it is a known prompt style; a :class:`ConfigError` naming them if not."""
    if style not in PROMPT_STYLES:
        hint = (" (the style once called 'default' is now 'full'; the default style is "
                f"{DEFAULT_PROMPT_STYLE!r})" if style == "default" else "")
        raise ConfigError(f"unknown prompt_style {style!r}; accepted: "
                          f"{', '.join(PROMPT_STYLES)}{hint}")
    return style


def build_messages_for(ctx: PlanContext, style: str) -> list[dict[str, str]]:
    """The chat messages of one call in prompt ``style`` (one of :data:`PROMPT_STYLES`)."""
    check_prompt_style(style)
    return build_compact_messages(ctx) if style == "compact" else build_messages(ctx)
