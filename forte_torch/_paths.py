"""Where forte_torch's shipped files live."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from forte_torch.exceptions import ForteError

__all__ = ["models_path", "shipped_plans_path"]


def _models_root() -> Path:
    # Installed wheel (or editable install): the top-level models/ folder is the
    # package forte_torch.models (see [tool.setuptools.package-dir] in pyproject.toml).
    # models/ has no __init__.py: it is a namespace package, found through its spec.
    try:
        spec = importlib.util.find_spec("forte_torch.models")
    except ModuleNotFoundError:
        spec = None
    if spec is not None and spec.submodule_search_locations:
        for location in spec.submodule_search_locations:
            root = Path(location)
            if root.is_dir():
                return root
    # A plain source checkout on sys.path, never installed.
    root = Path(__file__).resolve().parent.parent / "models"
    if root.is_dir():
        return root
    raise ForteError(
        "forte_torch cannot find its models/ folder; reinstall with `pip install -e .` "
        "from the repository root"
    )


def models_path(*parts: str) -> Path:
    """Path of a file or folder under the shipped ``models/`` tree.

    ``models_path("panda", "panda.xml")`` is the Panda MJCF. Raises :class:`ForteError`
    naming the missing file and what exists beside it.
    """
    path = _models_root().joinpath(*parts)
    if not path.exists():
        parent = path.parent
        available = sorted(p.name for p in parent.iterdir()) if parent.is_dir() else []
        raise ForteError(
            f"no shipped model file {'/'.join(parts)!r}; available in {parent.name}/: "
            f"{', '.join(available) or '(none)'}"
        )
    return path


def shipped_plans_path() -> Path | None:
    """The plan cache the repository ships (``experiments/plans``: real SmolLM2 plans), or
    None where it is not there (an installed wheel carries no experiments)."""
    root = Path(__file__).resolve().parent.parent / "experiments" / "plans"
    return root if root.is_dir() and any(root.glob("*.json")) else None
