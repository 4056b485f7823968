"""The registry of task families and their scenes.

This module sits below every package: :mod:`forte_torch.sim` looks scenes up here and
:mod:`forte_torch.planning` looks up a family's validator, template and prompt section here,
without importing :mod:`forte_torch.tasks`. The built-in families register themselves when
:mod:`forte_torch.tasks` is imported; the first lookup imports it (plugin discovery, as an
entry point would), so ``make_scene("spring_button")`` works from any import path.

Families defined outside the package register with
:func:`forte_torch.tasks.register_family` and are found the same way.
"""

from __future__ import annotations

import importlib
import threading
from typing import Any

from forte_torch.exceptions import ConfigError, SceneError, did_you_mean

__all__ = [
    "family_names",
    "get_family",
    "register_family",
    "scene_entry",
    "scene_names",
    "unregister_family",
]

#: Modules that register the built-in families when imported.
BUILTIN_MODULES: tuple[str, ...] = ("forte_torch.tasks",)

_families: dict[str, Any] = {}
_scenes: dict[str, tuple[str, Any]] = {}  # scene name -> (family name, scene spec)
_lock = threading.RLock()
_loaded = False


def _ensure_builtins() -> None:
    global _loaded
    if _loaded:
        return
    with _lock:
        if _loaded:
            return
        _loaded = True  # set first: the modules below register while importing
        for module in BUILTIN_MODULES:
            importlib.import_module(module)


def register_family(family: Any, *, replace: bool = False) -> Any:
    """Register a task family and every scene it declares (``family.scenes``).

    Args:
        family: an object following :class:`forte_torch.tasks.TaskFamily`.
        replace: allow replacing a family (and scenes) registered under the same names.

    Returns the family, so the call can decorate an instance.
    """
    name = getattr(family, "name", None)
    if not isinstance(name, str) or not name.isidentifier() or name != name.lower():
        raise ConfigError(f"a task family needs a lower-case identifier as its name, got {name!r}")
    scenes = dict(getattr(family, "scenes", {}) or {})
    if not scenes:
        raise ConfigError(f"task family {name!r} declares no scenes")
    with _lock:
        if name in _families and not replace:
            raise ConfigError(f"task family {name!r} is already registered; pass replace=True")
        for scene in scenes:
            owner = _scenes.get(scene, (None,))[0]
            if owner is not None and owner != name and not replace:
                raise ConfigError(f"scene {scene!r} is already registered by family {owner!r}")
        if name in _families:
            unregister_family(name)
        _families[name] = family
        for scene, spec in scenes.items():
            _scenes[scene] = (name, spec)
    return family


def unregister_family(name: str) -> None:
    """Remove a family and its scenes (tests use this to restore the registry)."""
    with _lock:
        if name not in _families:
            raise ConfigError(f"task family {name!r} is not registered; registered: "
                              f"{', '.join(_families)}")
        del _families[name]
        for scene in [s for s, (fam, _) in _scenes.items() if fam == name]:
            del _scenes[scene]


def family_names() -> tuple[str, ...]:
    """Registered family names, in registration order (the built-ins first)."""
    _ensure_builtins()
    return tuple(_families)


def get_family(name: str) -> Any:
    """The family registered as ``name``; the error lists the registered ones."""
    _ensure_builtins()
    try:
        return _families[name]
    except (KeyError, TypeError):
        names = list(_families)
        raise ConfigError(f"unknown task family {name!r}{did_you_mean(name, names)}; "
                          f"registered: {', '.join(names)}") from None


def scene_names() -> list[str]:
    """Registered scene names, sorted."""
    _ensure_builtins()
    return sorted(_scenes)


def scene_entry(name: str) -> tuple[Any, Any]:
    """``(family, scene spec)`` of a registered scene; the error lists the available ones."""
    _ensure_builtins()
    if not isinstance(name, str) or name not in _scenes:
        names = sorted(_scenes)
        raise SceneError(f"unknown scene {name!r}{did_you_mean(name, names)}; "
                         f"available: {', '.join(names)}")
    fam, spec = _scenes[name]
    return _families[fam], spec
