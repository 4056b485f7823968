"""The wheel ships every subpackage and the models/ folder."""

from pathlib import Path

import tomllib
from setuptools import find_packages

ROOT = Path(__file__).resolve().parent.parent


def test_explicit_package_list_is_complete():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = set(find_packages(str(ROOT), include=["forte_torch*"]))
    assert found <= listed, f"add to [tool.setuptools] packages: {sorted(found - listed)}"
    assert "forte_torch.models" in listed
    assert cfg["package-dir"]["forte_torch.models"] == "models"
