"""Checks on raw config input, before pydantic sees it: nesting depth and strict numbers.

Every way into an episode config (``forte run --set`` and ``--config``, a sweep file, the
Python API's :meth:`~forte_torch.runner.EpisodeConfig.model_validate`) passes through here:

* :func:`parse_json` and :func:`parse_toml` read config text with a nesting limit of
  :data:`MAX_DEPTH` levels (an episode config needs 5, a sweep file a few more). Input
  nested deeper, including input so deep that the parser itself would recurse out of the
  stack, is one :class:`~forte_torch.exceptions.ConfigError`, as is a syntax error (TOML
  errors name the line and column).
* :func:`number_problems` walks the input against the field types of the config (every
  nested section: plant, faults, osc, mppi, estimator, control, monitor, planner and
  ``scene_params``) and reports, by dotted path, a boolean or a string where a number is
  expected, a number or a string where a boolean is expected, and a NaN or an infinity
  in any number field, and a number with a decimal point or an exponent (``3.0``,
  ``1e3``) where an integer is expected, as ``--steps 3.0`` is refused on the command line.
  No config field accepts a non-finite number, so ``NaN`` can never switch a threshold off.
  Pydantic alone would read ``true`` as 1, ``"3"`` as 3 and ``3.0`` as 3.

This module imports neither torch nor MuJoCo.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import json
import math
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import BaseModel

from forte_torch._safe_io import JSON_MAX_DEPTH, nesting_depth
from forte_torch.exceptions import ConfigError

__all__ = ["MAX_DEPTH", "field_types", "nesting_depth", "number_problems", "parse_json", "parse_json_or_text",
           "parse_toml"]

#: Deepest nesting of objects and arrays accepted in JSON and TOML config input.
MAX_DEPTH = JSON_MAX_DEPTH


def _too_deep(what: str) -> ConfigError:
    return ConfigError(f"{what} nests objects or arrays deeper than {MAX_DEPTH} levels "
                       f"(config input accepts at most {MAX_DEPTH})")


def _bounded(data: Any, what: str) -> Any:
    if nesting_depth(data) > MAX_DEPTH:
        raise _too_deep(what)
    return data


def parse_json(text: str, *, what: str) -> Any:
    """``json.loads(text)`` with the depth limit; ``what`` names the input in the errors
    (``"config file 'x.json'"``, ``"--set scene_params"``)."""
    try:
        data = json.loads(text)
    except RecursionError:
        raise _too_deep(what) from None
    except ValueError as exc:
        raise ConfigError(f"{what} is not valid JSON: {exc}") from None
    return _bounded(data, what)


def parse_json_or_text(text: str, *, what: str) -> Any:
    """A command-line value: its JSON when it parses (``--set steps=3`` is the number 3),
    else the text itself (``--set scene=foam_wall``); too deep is an error either way."""
    try:
        data = json.loads(text)
    except RecursionError:
        raise _too_deep(what) from None
    except ValueError:
        return text
    return _bounded(data, what)


def parse_toml(text: str, *, what: str) -> Any:
    """``tomllib.loads(text)`` with the depth limit (Python >= 3.11)."""
    import tomllib

    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise _too_deep(what) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} is not valid TOML: {exc}") from None
    return _bounded(data, what)


# --------------------------------------------------------------------------- strict numbers


@functools.cache
def field_types(tp: Any) -> dict[str, Any] | None:
    """Field name -> type of a pydantic model or a dataclass (None for anything else)."""
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return {k: f.annotation for k, f in tp.model_fields.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(tp)}
    return None


def _options(tp: Any) -> list[Any]:
    """The alternatives of ``tp`` (a union flattened, ``Annotated`` stripped)."""
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [o for arg in typing.get_args(tp) for o in _options(arg)]
    return [tp]


def _takes_text(opt: Any) -> bool:
    if opt is str or (isinstance(opt, type) and issubclass(opt, enum.Enum)):
        return True
    return typing.get_origin(opt) is typing.Literal and any(
        isinstance(a, str) for a in typing.get_args(opt))


def _element_options(opts: list[Any], i: int) -> list[Any]:
    """What element ``i`` of a sequence may be, over every sequence alternative."""
    out: list[Any] = []
    for opt in opts:
        origin, args = typing.get_origin(opt), typing.get_args(opt)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            out += _options(args[0])
        elif origin is tuple and i < len(args):
            out += _options(args[i])
        elif origin in (list, Sequence) and args:
            out += _options(args[0])
    return out


def _value_options(opts: list[Any]) -> list[Any]:
    """What the values of a mapping may be, over every mapping alternative."""
    return [o for opt in opts if typing.get_origin(opt) in (dict, Mapping)
            and len(typing.get_args(opt)) == 2 for o in _options(typing.get_args(opt)[1])]


def _shown(v: Any) -> str:
    try:
        return json.dumps(v)
    except (TypeError, ValueError):
        return repr(v)


def _scalar_problem(v: Any, opts: list[Any], path: str) -> str | None:
    wants_number = int in opts or float in opts
    number = "a number" if float in opts else "an integer"
    wants_bool = bool in opts
    takes_text = any(_takes_text(o) for o in opts)
    if isinstance(v, bool):
        if wants_number and not wants_bool:
            return f"{path} must be {number}, got {_shown(v)} (a boolean)"
    elif isinstance(v, int | float):
        if wants_number and not math.isfinite(v):
            return f"{path} must be a finite number, got {_shown(v)}"
        if wants_bool and not wants_number:
            return f"{path} must be true or false, got {_shown(v)}"
        if isinstance(v, float) and int in opts and float not in opts:
            # as on the command line (--steps 3.0 is refused): 3.0 and 1e3 are not integers
            return f"{path} must be an integer, got {_shown(v)} (write it without a decimal point or exponent)"
    elif isinstance(v, str) and not takes_text:
        if wants_number:
            return f"{path} must be {number}, got {_shown(v)} (a string)"
        if wants_bool:
            return f"{path} must be true or false, got {_shown(v)} (a string)"
    return None


def _join(path: str, key: Any) -> str:
    key = key.value if isinstance(key, enum.Enum) else key  # LOW, not StiffnessLevel.LOW
    return f"{path}.{key}" if path else str(key)


def _walk(v: Any, opts: list[Any], path: str, out: list[str]) -> None:
    if Any in opts:
        return
    model = next((o for o in opts if field_types(o) is not None), None)
    if model is not None and (isinstance(v, Mapping) or isinstance(v, model)):
        fields = field_types(model) or {}
        items = v.items() if isinstance(v, Mapping) else ((k, getattr(v, k)) for k in fields)
        for key, child in items:
            if key in fields:  # an unknown key is pydantic's to report
                _walk(child, _options(fields[key]), _join(path, key), out)
    elif isinstance(v, Mapping):
        values = _value_options(opts)
        if values:
            for key, child in v.items():
                _walk(child, values, _join(path, key), out)
    elif isinstance(v, list | tuple):
        for i, child in enumerate(v):
            elems = _element_options(opts, i)
            if elems:
                _walk(child, elems, f"{path}[{i}]", out)
    else:
        problem = _scalar_problem(v, opts, path or "config")
        if problem is not None:
            out.append(problem)


def number_problems(data: Mapping[str, Any], model: type) -> list[str]:
    """One line per number problem in ``data`` (the input of ``model``, a pydantic model or
    a config dataclass; nested config instances are checked too), by dotted path."""
    out: list[str] = []
    _walk(data, [model], "", out)
    return out
