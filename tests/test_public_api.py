import importlib

import forte_torch


def test_every_name_in_all_imports():
    for name in forte_torch.__all__:
        assert hasattr(forte_torch, name), name
    ns: dict = {}
    exec("from forte_torch import *", ns)
    missing = set(forte_torch.__all__) - set(ns)
    assert not missing


def test_subpackage_all_names_import():
    for mod in (
        "forte_torch.spd",
        "forte_torch.estimation",
        "forte_torch.control",
        "forte_torch.kinematics",
        "forte_torch.sim",
        "forte_torch.planning",
        "forte_torch.runner",
    ):
        m = importlib.import_module(mod)
        for name in m.__all__:
            assert hasattr(m, name), f"{mod}.{name}"


def test_models_path_finds_shipped_models():
    root = forte_torch.models_path()
    assert root.is_dir()
    assert (root / "README.md").exists()


def test_each_subpackage_spells_its_exports_once():
    """__all__ is the TYPE_CHECKING block's names, each resolving to the object its module
    defines; the kernels left out stay importable from their modules."""
    from forte_torch._lazy import type_checking_exports

    for mod in ("forte_torch.estimation", "forte_torch.control", "forte_torch.sim", "forte_torch.planning",
                "forte_torch.runner"):
        m = importlib.import_module(mod)
        table = type_checking_exports(m.__file__)
        assert sorted(table) == m.__all__, mod
        for name, where in table.items():
            assert getattr(m, name) is getattr(importlib.import_module(where), name), f"{mod}.{name}"
        assert "_EXPORTS" not in vars(m), f"{mod} spells its exports a second time"
    from forte_torch.planning.validators import GRAVITY, round6  # kernels: from their modules

    assert "round6" not in importlib.import_module("forte_torch.planning").__all__
    assert round6(0.1234567) == 0.123457 and GRAVITY == 9.81


def test_a_type_checking_block_with_other_statements_is_refused(tmp_path):
    import pytest

    from forte_torch._lazy import type_checking_exports

    f = tmp_path / "__init__.py"
    f.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import os\n")
    with pytest.raises(ImportError, match="only absolute 'from module import name'"):
        type_checking_exports(f)
