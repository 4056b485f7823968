"""Issue 19, item 6: every config input is a number when it must be, finite when it must be,
and bounded; deep or malformed config text is a one-line error, not a traceback."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from forte_torch.cli import main
from forte_torch.cli.run import add_arguments, build_config
from forte_torch.exceptions import ConfigError
from forte_torch.planning.monitor import MonitorConfig
from forte_torch.runner import EpisodeConfig, run_episode
from forte_torch.runner.config import set_path
from forte_torch.runner.sweep import load_sweep_config, run_sweep

NAN, INF = float("nan"), float("inf")
DEEP = 20_000  # far past Python's recursion limit: json.loads and tomllib recurse per level


def _forte(tmp_path: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "forte_torch", *argv], capture_output=True,
                          text=True, cwd=tmp_path, timeout=300)


def _one_line_error(res: subprocess.CompletedProcess[str], *needles: str) -> str:
    assert res.returncode == 1, res.stderr[-1500:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr[-1500:]  # no traceback
    for needle in needles:
        assert needle in lines[0], lines[0][:500]
    return lines[0]


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(list(argv))


def _config(path: str, value: Any, **base: Any) -> dict[str, Any]:
    data: dict[str, Any] = dict(base)
    set_path(data, path, value)
    return data


# --------------------------------------------------------------------------- depth, syntax


def test_deep_json_in_set_is_a_one_line_error(tmp_path):
    deep = "[" * DEEP + "]" * DEEP
    _one_line_error(_forte(tmp_path, "run", "--no-out", "--set", f"scene_params={deep}"),
                    "--set scene_params", "deeper than 32 levels")
    # shallow enough to parse, still past the limit
    with pytest.raises(ConfigError, match=r"--set scene_params nests .* deeper than 32 levels"):
        build_config(_args("--no-out", "--set", "scene_params=" + '{"a":' * 40 + "1" + "}" * 40))


def test_deep_json_config_file_is_a_one_line_error(tmp_path):
    (tmp_path / "deep.json").write_text('{"a":' * DEEP + "1" + "}" * DEEP, encoding="utf-8")
    _one_line_error(_forte(tmp_path, "run", "--no-out", "--config", "deep.json"),
                    "config file 'deep.json'", "deeper than 32 levels")


@pytest.mark.parametrize("depth", [40, DEEP])
@pytest.mark.parametrize("suffix", ["json", "toml"])
def test_deep_sweep_config_is_refused(tmp_path, suffix, depth):
    nest = "[" * depth + "]" * depth
    path = tmp_path / f"sweep.{suffix}"
    if suffix == "json":
        path.write_text('{"out_dir": "x", "base": {"scene_params": {"k": ' + nest + "}}}",
                        encoding="utf-8")
    else:
        path.write_text(f'out_dir = "x"\n[base.scene_params]\nk = {nest}\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=rf"sweep config '.*sweep\.{suffix}' nests .* deeper than 32"):
        load_sweep_config(path)


def test_a_toml_syntax_error_names_the_file_and_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('out_dir = "x"\n[base\nsteps = 3\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.toml' is not valid TOML: .*line 2"):
        load_sweep_config(bad)
    assert main(["sweep", str(bad), "--dry-run"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "line 2" in err[0]


# --------------------------------------------------------------------------- scene params


@pytest.mark.parametrize(("scene", "key", "bad", "edge", "pattern"), [
    ("spring_button", "cap_mass", 1e-300, 1e-3, r"cap_mass must lie in \[0\.001, 1\]"),
    ("tilted_spring", "cap_mass", 1e-12, 1e-3, r"cap_mass must lie in \[0\.001, 1\]"),
    ("spring_button", "damping", 1e300, 1e3, r"damping must lie in \[0, 1000\]"),
    ("foam_wall", "box_mass", 1e-300, 0.01, r"box_mass must lie in \[0\.01, 20\]"),
    ("wall_lift", "box_mass", 1e-300, 0.01, r"box_mass must lie in \[0\.01, 20\]"),
    ("foam_wall", "k_eff", 1e300, 1e6, r"k_eff must lie in \(0, 1e\+06\]"),
    ("foam_wall", "force_band", (3.0, 1e300), (3.0, 100.0), r"force_band must satisfy 0 <= lo < hi <= 100"),
])
def test_scene_params_have_physical_bounds(scene, key, bad, edge, pattern):
    with pytest.raises(ConfigError, match=pattern):
        EpisodeConfig.model_validate({"scene": scene, "scene_params": {key: bad}})
    # the bound itself (a 100 N band top needs a foam that reaches it within its 5 cm travel)
    extra = {"k_eff": 2000.0} if key == "force_band" else {}
    EpisodeConfig.model_validate({"scene": scene, "scene_params": {key: edge, **extra}})


@pytest.mark.parametrize(("scene", "params"), [
    ("spring_button", {"cap_mass": 1e-300}),
    ("foam_wall", {"box_mass": 1e-300}),
])
def test_a_tiny_mass_is_a_config_error_not_a_mujoco_error(tmp_path, scene, params):
    with pytest.raises(ConfigError, match="must lie in"):
        run_episode({"scene": scene, "scene_params": params, "steps": 2, "plots": False,
                     "out_dir": str(tmp_path / "r")})
    assert not (tmp_path / "r").exists()


def test_spring_k_is_bounded_by_itself_not_only_through_f_star():
    # F* = k d* = 10 N fits the plan schema; k itself is far past what the plant simulates
    with pytest.raises(ConfigError, match=r"k=1e\+06 N/m is stiffer .* use k <= 20000 N/m"):
        EpisodeConfig.model_validate({"scene_params": {"k": 1e6, "d_target": 1e-5}})
    from forte_torch.tasks.spring import max_stable_k

    assert max_stable_k(0.02, 5.0) == pytest.approx(20000.0)
    # the bound follows the cap's mass and damping: a light undamped cap allows 800 N/m
    with pytest.raises(ConfigError, match=r"use k <= 800 N/m"):
        EpisodeConfig.model_validate({"scene_params": {"k": 1000.0, "cap_mass": 1e-3, "damping": 0.0}})
    EpisodeConfig.model_validate({"scene_params": {"k": 1e5, "d_target": 1e-4, "cap_mass": 0.2}})


@pytest.mark.parametrize(("mass", "damping"), [(0.02, 5.0), (1e-3, 5.0)])
def test_the_k_bound_sits_below_where_the_plant_blows_up(mass, damping):
    dt = 0.002
    limit = (4 * mass + 2 * damping * dt) / dt**2  # measured: episodes blow up at 1.05 x this
    with pytest.raises(ConfigError, match="stiffer than the plant simulates stably"):
        EpisodeConfig.model_validate({"scene_params": {"k": 1.05 * limit, "d_target": 5.0 / limit,
                                                       "cap_mass": mass, "damping": damping}})
    from forte_torch.tasks.spring import max_stable_k

    k = max_stable_k(mass, damping)
    s = run_episode({"scene_params": {"k": k, "d_target": min(0.02, 5.0 / k), "cap_mass": mass,
                                      "damping": damping},
                     "steps": 30, "plots": False, "mppi": {"num_samples": 16, "horizon": 4}})
    assert s.status in ("success", "budget"), s.error


# --------------------------------------------------------------------------- strict numbers


@pytest.mark.parametrize(("path", "value", "shown", "message"), [
    ("plant.faults.nan_force_prob", True, "plant.faults.nan_force_prob", "must be a number, got true"),
    ("plant.faults.force_latency_steps", True, "plant.faults.force_latency_steps", "must be an integer, got true"),
    ("plant.timestep", True, "plant.timestep", "must be a number, got true"),
    ("plant.osc.kp", False, "plant.osc.kp", "must be a number, got false"),
    ("mppi.num_samples", True, "mppi.num_samples", "must be an integer, got true"),
    ("mppi.temperature", True, "mppi.temperature", "must be a number, got true"),
    ("mppi.noise_std", [0.01, True, 0.01], "mppi.noise_std[1]", "must be a number, got true"),
    ("estimator.eta0", True, "estimator.eta0", "must be a number, got true"),
    ("control.safety_factor", True, "control.safety_factor", "must be a number, got true"),
    ("control.kc_every", True, "control.kc_every", "must be an integer, got true"),
    ("monitor.over_force_steps", True, "monitor.over_force_steps", "must be an integer, got true"),
    ("monitor.in_band_min_force_N", True, "monitor.in_band_min_force_N", "must be a number, got true"),
    ("planner.temperature", True, "planner.temperature", "must be a number, got true"),
    ("planner.n_phases", True, "planner.n_phases", "must be an integer, got true"),
    ("scene_params.k", True, "scene_params.k", "must be a number, got true"),
    ("steps", True, "steps", "must be an integer, got true"),
    ("seed", False, "seed", "must be an integer, got false"),
    ("plant.timestep", "0.002", "plant.timestep", 'must be a number, got "0.002" (a string)'),
    ("use_validator", 1, "use_validator", "must be true or false, got 1"),
    ("control.safety", 0, "control.safety", "must be true or false, got 0"),
    ("mppi.compile", 1, "mppi.compile", "must be true or false, got 1"),
])
def test_booleans_are_not_numbers_and_numbers_are_not_booleans(path, value, shown, message):
    with pytest.raises(ConfigError, match="invalid episode config") as info:
        EpisodeConfig.model_validate(_config(path, value))
    assert f"{shown} {message}" in str(info.value)


def test_set_true_is_not_a_probability_or_a_latency():
    for key in ("plant.faults.nan_force_prob", "plant.faults.force_latency_steps"):
        with pytest.raises(ConfigError, match=rf"{key} must be .*, got true \(a boolean\)"):
            build_config(_args("--no-out", "--set", f"{key}=true"))


_FLOAT_FIELDS = [
    ("monitor.over_force_factor", None), ("monitor.in_band_min_force_N", None),
    ("monitor.drop_jump_N", None), ("monitor.stall_tol_m", None),
    ("plant.faults.force_noise_std", None), ("plant.max_qacc", None), ("plant.osc.kp", None),
    ("plant.osc.force_limit", None), ("mppi.temperature", None), ("mppi.target_ess", None),
    ("estimator.eta0", None), ("estimator.levels.values.LOW", "levels"),
    ("control.band_margin", None), ("control.contact_force_N", None),
    ("control.cost_weights", "triple"), ("planner.timeout_s", None),
    ("planner.sim_latency_s", None), ("scene_params.k", None),
]


@pytest.mark.parametrize("value", [NAN, INF, -INF], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize(("path", "shape"), _FLOAT_FIELDS)
def test_no_config_number_may_be_nan_or_infinite(path, shape, value):
    shown = path
    if shape == "triple":
        given: Any = [1.0, value, 1.0]
        shown = f"{path}[1]"
    elif shape == "levels":
        path, given = "estimator.levels.values", {"LOW": value, "MEDIUM": 200.0, "HIGH": 800.0}
    else:
        given = value
    with pytest.raises(ConfigError) as info:
        EpisodeConfig.model_validate(_config(path, given))
    assert f"{shown} must be a finite number, got {json.dumps(value)}" in str(info.value)


@pytest.mark.parametrize("name", ["over_force_factor", "in_band_min_force_N", "drop_jump_N",
                                  "contact_lost_frac", "stall_tol_m", "drop_height_m"])
def test_monitor_thresholds_reject_nan_when_built_directly(name):
    with pytest.raises(ConfigError, match=rf"monitor\.{name} must be a finite number"):
        MonitorConfig(**{name: math.nan})


# --------------------------------------------------------------------------- CLI, moved keys


def test_address_needs_engine_ray(tmp_path, capsys):
    spec = tmp_path / "sweep.json"
    spec.write_text(json.dumps({"out_dir": str(tmp_path / "s"), "base": {"steps": 2}}), encoding="utf-8")
    assert main(["sweep", str(spec), "--address", "auto", "--dry-run"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--address" in err[0] and "needs --engine ray" in err[0]
    with pytest.raises(ConfigError, match="needs --engine ray"):
        run_sweep([], address="auto", progress=False, write_table=False)


@pytest.mark.parametrize(("old", "new"), [
    ("estimator.contact_depth_m", "control.contact_depth_m"),
    ("estimator.contact_force_N", "control.contact_force_N"),
    ("estimator.update_on_prediction", "control.update_on_prediction"),
    ("estimator.normalized", "estimator.step"),
    ("plant.kp", "plant.osc.kp"),
    ("plant.force_latency", "plant.faults.force_latency_steps"),
    ("plant.pose_noise_std", "plant.faults.pose_noise_m"),
])
def test_an_unknown_key_that_moved_names_its_new_place(old, new):
    value = True if old.endswith(("update_on_prediction", "normalized")) else 1
    with pytest.raises(ConfigError, match=rf"unknown key '{old}' \(it moved to {new}"):
        EpisodeConfig.model_validate(_config(old, value))


def test_the_k_bound_follows_the_plants_timestep():
    """The scene check assumes the default 0.002 s; a coarser plant.timestep lowers the
    stable k as 1 / dt^2 and the episode config checks it."""
    from forte_torch.runner import EpisodeConfig
    from forte_torch.tasks.spring import max_stable_k

    top = max_stable_k(0.02, 5.0, 0.01)
    assert 1400 < top < 1500
    with pytest.raises(ConfigError, match=r"plant.timestep=0.01 s; use k <= 1439 N/m"):
        EpisodeConfig.model_validate({"scene_params": {"k": 3000, "d_target": 0.005},
                                      "plant": {"timestep": 0.01}})
    EpisodeConfig.model_validate({"scene_params": {"k": 1400, "d_target": 0.005}, "plant": {"timestep": 0.01}})
    EpisodeConfig.model_validate({"scene_params": {"k": 3000, "d_target": 0.005}, "plant": {"timestep": 0.001}})


# --------------------------------------------------------------------------- issue 33, item 5


@pytest.mark.parametrize("value", ["3.0", "1e3", "2.5"])
def test_an_integer_field_takes_integers_only_as_on_the_command_line(value, capsys):
    from forte_torch.cli import main

    assert main(["run", "--set", f"steps={value}", "--no-out"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "steps must be an integer" in err, err
    with pytest.raises(SystemExit) as info:  # --steps 3.0 is refused the same way, by argparse
        main(["run", "--steps", value, "--no-out"])
    assert info.value.code == 2
    with pytest.raises(ConfigError, match=r"seed must be an integer"):
        EpisodeConfig.model_validate({"seed": 1.0})


def test_every_scene_parameter_has_one_declared_range():
    from forte_torch import _registry
    from forte_torch.sim.scenes import available_scenes, scene_ranges

    for scene in available_scenes():
        _, spec = _registry.scene_entry(scene)
        assert set(scene_ranges(scene)) == set(spec.defaults), scene


@pytest.mark.parametrize(("scene", "params", "pattern"), [
    ("wall_lift", {"mu": 1e-9}, r"mu must lie in \[1e-05, 5\]"),
    ("foam_wall", {"mu_hand": 0.0}, r"mu_hand must lie in \[1e-05, 5\]"),
    ("foam_wall", {"mu_floor": 1e-7}, r"mu_floor must lie in \[1e-05, 5\]"),
    ("spring_button", {"k": 0.0}, r"k must lie in \(0, inf\)"),
])
def test_near_zero_scene_parameters_are_refused_by_their_one_range(scene, params, pattern):
    with pytest.raises(ConfigError, match=pattern):
        EpisodeConfig.model_validate({"scene": scene, "scene_params": params})
    key = next(iter(params))
    edge = {"mu": 1e-5, "mu_hand": 1e-5, "mu_floor": 1e-5}.get(key)
    if edge is not None:  # the range's end itself is served
        EpisodeConfig.model_validate({"scene": scene, "scene_params": {key: edge}})


@pytest.mark.parametrize("timestep", ["1e-300", "1e-6", "0"])
def test_a_physics_timestep_out_of_range_is_one_line(timestep, capsys):
    from forte_torch.cli import main

    assert main(["run", "spring_button", "--set", f"plant.timestep={timestep}", "--steps", "3",
                 "--no-out"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "timestep must lie in [1e-05, 0.01] s" in err, err


def test_an_import_interrupted_by_ctrl_c_is_an_interrupt_not_an_import_error(monkeypatch, capsys):
    """MuJoCo's extension, interrupted while it initialises, raises ``ImportError:
    initialization failed`` from the KeyboardInterrupt: the command is interrupted (130)."""
    import signal

    from forte_torch.cli import main

    def run(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr("forte_torch.cli.report.run", run)

    handler = signal.getsignal(signal.SIGINT)
    try:
        assert main(["report", "x"]) == 130
    finally:
        signal.signal(signal.SIGINT, handler)
    err = capsys.readouterr().err
    assert err.strip() == "forte report: interrupted"
    def broken(args):
        raise ImportError("no module named x")

    monkeypatch.setattr("forte_torch.cli.report.run", broken)
    with pytest.raises(ImportError, match="no module named x"):  # a real import error is not hidden
        main(["report", "x"])
