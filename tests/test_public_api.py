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
