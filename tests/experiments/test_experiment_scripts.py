"""Smoke tests: every experiment script runs on its tiny config and writes its outputs.

Each script runs in a subprocess (as a user would run it) with its output folder in a
temporary directory; the test checks the exit status and that the files it promises exist
and are non-empty.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
EXPERIMENTS = REPO / "experiments"


def run_script(name: str, *args: str, cwd: Path, timeout: float = 240.0) -> str:
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(EXPERIMENTS / name), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout, check=False)
    assert proc.returncode == 0, f"{name} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def assert_files(folder: Path, *names: str) -> None:
    for n in names:
        p = folder / n
        assert p.is_file(), f"missing {p}"
        assert p.stat().st_size > 0, f"empty {p}"


def test_table1_spring_sweep_tiny(tmp_path):
    out = tmp_path / "t1"
    text = run_script("table1_spring_sweep.py", "--tiny", "--out", str(out), cwd=tmp_path)
    assert "k [N/m]" in text, "the table is printed"
    assert_files(out, "table1.csv", "table1.md", "table1_seeds.csv", "table1.json",
                 "fig1_stiffness_tracking.png", "fig2_force_band.png")
    md = (out / "table1.md").read_text(encoding="utf-8")
    assert "paper / ours" in md and "43 / " in md, "the paper's k=200 row sits beside ours"
    data = json.loads((out / "table1.json").read_text(encoding="utf-8"))
    assert set(data["runs"]) == {"k=200_kept_seed=0", "k=200_reset_seed=0"}
    assert all(r["steps"] <= 30 for r in data["runs"].values()), "tiny budget"
    # a second call reuses the finished runs
    again = run_script("table1_spring_sweep.py", "--tiny", "--out", str(out), cwd=tmp_path)
    assert "0 run, 2 reused" in again


@pytest.mark.slow
def test_fig1_and_fig2_tiny(tmp_path):
    run_script("fig1_stiffness_tracking.py", "--tiny", "--out", str(tmp_path / "f1"), cwd=tmp_path)
    assert_files(tmp_path / "f1", "fig1_stiffness_tracking.png", "fig1.csv", "fig1.json")
    run_script("fig2_force_band.py", "--tiny", "--out", str(tmp_path / "f2"), cwd=tmp_path)
    assert_files(tmp_path / "f2", "fig2_force_band.png", "fig2.csv")


def test_table2_validator_ablation_tiny(tmp_path):
    out = tmp_path / "t2"
    run_script("table2_validator_ablation.py", "--tiny", "--out", str(out), cwd=tmp_path)
    assert_files(out, "table2.csv", "table2.md", "runs.csv", "repairs.csv", "table2.json",
                 "table2.png")
    data = json.loads((out / "table2.json").read_text(encoding="utf-8"))
    runs = data["runs"]
    assert sorted(r["arm"] for r in runs.values()) == sorted(
        ["template", "none", "paper_rules", "full_rules", "verified"])
    by_arm = {r["arm"]: r for r in runs.values()}
    full, paper, without = by_arm["full_rules"], by_arm["paper_rules"], by_arm["none"]
    assert full["repairs"], "the validator repaired the real model's plan"
    assert len(full["repairs"]) > len(paper["repairs"]) > 0  # the contract adds repairs
    assert not without["repairs"]
    # the model share: all of it without a validator, less with each rule set, none for the template
    assert without["model_share"]["share"] == 1.0
    assert full["model_share"]["share"] < paper["model_share"]["share"] < 1.0
    assert by_arm["template"]["model_share"]["share"] == 0.0
    assert by_arm["verified"]["candidates"] and by_arm["verified"]["candidates"][0]["score"] is not None
    md = (out / "table2.md").read_text(encoding="utf-8")
    assert "model share" in md and "distinct raw plans" in md
    assert "3/3" in (out / "table2.md").read_text(encoding="utf-8"), "paper's Table II beside ours"


@pytest.mark.slow
def test_loop_estimator_ablation_tiny(tmp_path):
    out = tmp_path / "le"
    run_script("loop_estimator_ablation.py", "--tiny", "--out", str(out), cwd=tmp_path)
    assert_files(out, "table.csv", "table.md", "runs.csv", "table.json", "sigma_press.png")


@pytest.mark.slow
def test_estimator_ablation_small(tmp_path):
    out = tmp_path / "ea"
    run_script("estimator_ablation.py", "--steps", "20", "--seeds", "1", "--out", str(out),
               cwd=tmp_path)
    assert_files(out, "table.csv", "table.json")
    assert list(out.glob("*.png")), "the estimator ablation writes its figures"


def test_cost_ablation_quick(tmp_path):
    out = tmp_path / "cost.json"
    run_script("cost_ablation.py", "--quick", "--out", str(out), cwd=tmp_path)
    assert out.is_file() and out.stat().st_size > 0
    json.loads(out.read_text(encoding="utf-8"))


@pytest.mark.slow
def test_bench_import_runs(tmp_path):
    out = run_script("benchmarks/bench_import.py", "--runs", "1", cwd=tmp_path, timeout=120.0)
    assert "import torch (anchor)" in out and "target: estimator import" in out


@pytest.mark.slow
def test_robustness_sweep_tiny(tmp_path):
    out = run_script("robustness_sweep.py", "--tiny", "--out", str(tmp_path / "rob"), cwd=tmp_path)
    assert "| fault" in out and "crashes" in out
    assert "| tilt_deg" in out and "| k_eff" in out, "the tilted and foam tables are printed"
    assert_files(tmp_path / "rob", "sweep.json", "robustness.md", "robustness.csv", "robustness_by_n.md",
                 "tilted.md", "foam.md", "faults.md", "robustness_heatmap.png")
    md = (tmp_path / "rob" / "robustness.md").read_text(encoding="utf-8")
    assert "hold in band (min, mean)" in md and "| 100%, 100%" in md, "the hold column: k = 200 holds"
    sweep = json.loads((tmp_path / "rob" / "sweep.json").read_text())
    assert set(sweep["grid"]) == {"scene_params.k", "mppi.num_samples", "estimator.kind", "seed"}


@pytest.mark.slow
def test_force_loop_ablation_tiny(tmp_path):
    out = run_script("force_loop_ablation.py", "--tiny", "--out", str(tmp_path / "abl"), cwd=tmp_path)
    assert_files(tmp_path / "abl", "ablation.md", "ablation.csv")
    md = (tmp_path / "abl" / "ablation.md").read_text(encoding="utf-8")
    for variant in ("default", "no pushes in contact", "per-axis clip", "no tangent hold", "no tangent ramp",
                    "hold toward the goal line", "constant estimator gain", "no face gate", "sliding face",
                    "fixed exploration noise", "1 mm contact gate", "cone step by step", "before issue 21"):
        assert f"| {variant} " in md, variant
    assert "| rigid wall " in md
    assert "52 run" in out


@pytest.mark.slow
def test_table3_box_wall_tiny(tmp_path):
    out = tmp_path / "t3"
    text = run_script("table3_box_wall.py", "--tiny", "--planners", "scripted", "--out", str(out),
                      cwd=tmp_path)
    assert "Table III" in text
    assert_files(out, "table3.md", "table3.csv", "table3.json", "fig3_box_wall.png")
    md = (out / "table3.md").read_text(encoding="utf-8")
    for label in ("force-hold", "wall-lift 90 g", "wall-lift 573 g", "tilted spring"):
        assert label in md
    assert "2 of 200 steps in band" in md, "the paper's numbers sit beside ours"
    assert "required" in md and "available" in md, "the 573 g verdict states both forces"
    for label in ("contact model only", "MuJoCo (no box)", "friction estimated from mu_wall 0.25"):
        assert label in md, "the rollout-model and friction arms of the lift"
    data = json.loads((out / "table3.json").read_text(encoding="utf-8"))
    assert len(data) == 13  # 4 rows x {set, point} and 5 lift variants x {set}, scripted, one seed
    est = data["lift_90g_est_set_scripted_seed=0"]["friction"]
    assert est["mode"] == "estimated" and est["prior"] == [0.25, 1.0] and "mu_wall_est" in est
    lifts = [r for n, r in data.items() if n.startswith("lift_")]
    assert lifts and all(r["required_force_n"] is not None and r["available_force_n"] is not None
                         for r in lifts), "every wall-lift summary carries both forces"
    assert all(r["lift_m"] is not None and r["max_tilt_deg"] is not None for r in lifts)


@pytest.mark.slow
@pytest.mark.render
def test_table3_box_wall_video(tmp_path):
    out = tmp_path / "t3v"
    run_script("table3_box_wall.py", "--tiny", "--planners", "scripted", "--video", "--out", str(out),
               cwd=tmp_path, timeout=480.0)
    for row in ("force_hold", "lift_90g", "lift_573g", "tilted_spring"):
        assert_files(out / "videos", f"{row}.mp4")


@pytest.mark.slow
def test_feasibility_grid_tiny(tmp_path):
    out = tmp_path / "fg"
    text = run_script("feasibility_grid.py", "--tiny", "--out", str(out), cwd=tmp_path)
    assert "agreement:" in text
    assert_files(out, "feasibility_grid.md", "feasibility_grid.csv")


def test_object_model_check_tiny(tmp_path):
    out = tmp_path / "omc"
    text = run_script("object_model_check.py", "--tiny", "--out", str(out), cwd=tmp_path)
    assert "lift within 20 % or 0.5 cm" in text
    assert_files(out, "object_model_check.md", "object_model_check.csv")
    rows = (out / "object_model_check.csv").read_text(encoding="utf-8").splitlines()
    assert len(rows) == 3  # the header and two push angles


def test_latency_sweep_tiny(tmp_path):
    out = tmp_path / "lat"
    run_script("latency_sweep.py", "--tiny", "--planners", "scripted", "--latencies", "0", "5",
               "--out", str(out), cwd=tmp_path)
    assert_files(out, "latency.csv", "latency.md", "latency.json")
    runs = json.loads((out / "latency.json").read_text(encoding="utf-8"))["runs"]
    by_lat = {r["latency_s"]: r for r in runs.values()}
    # synchronous: the revision asked lands in the same step; 5 s late: it is still in flight
    assert by_lat[0.0]["summary"]["revisions_model"] >= 1
    assert by_lat[5.0]["summary"]["revisions_model"] == 0
    assert by_lat[5.0]["summary"]["events"].get("revision_not_landed", 0) == 1


def test_table2_tasks_tiny(tmp_path):
    """Table II per task on two plans of two tasks, 30 steps: every arm but the memory
    (no run succeeds in 30 steps, so the memory stays empty and no model is asked)."""
    out = tmp_path / "t2t"
    run_script("table2_tasks.py", "--tiny", "--tasks", "foam_wall", "tilted_spring",
               "--out", str(out), cwd=tmp_path)
    assert_files(out, "table2_tasks.csv", "table2_tasks.md", "runs.csv", "table2_tasks.json")
    data = json.loads((out / "table2_tasks.json").read_text(encoding="utf-8"))
    assert set(data["pools"]) == {"foam_wall", "tilted_spring"}
    arms = {(r["arm"], name.split("_")[0]) for name, r in data["runs"].items()}
    want = {"template", "none", "paper_rules", "full_rules", "K2", "K4", "verified"}
    assert {a for a, _ in arms} == want
    assert len(data["runs"]) == 2 * 2 * len(want)
    for r in data["runs"].values():
        if r["arm"] != "template":
            assert r["share"] is None or 0 <= r["share"]["share"] <= 1


def test_plan_verification_box_tiny(tmp_path):
    out = tmp_path / "vbox"
    run_script("plan_verification_box.py", "--tiny", "--out", str(out), cwd=tmp_path)
    assert_files(out, "verify_box.csv", "verify_box.md", "runs.csv", "verify_box.json")
    runs = json.loads((out / "verify_box.json").read_text(encoding="utf-8"))["runs"]
    arms = {name.split("_seed=")[0] for name in runs}
    assert {"force_hold_template", "force_hold_K1", "force_hold_K2"} <= arms
    for name, r in runs.items():
        if "_K" in name:  # every model run names its candidates, each scored (or invalid)
            k = int(name.split("_K")[1].split("_")[0])
            assert 1 <= len(r["candidates"]) <= k
            assert r["candidates"][0]["seed"] == int(name.split("seed=")[1])
            assert r["share"] is not None and 0 <= r["share"]["share"] <= 1


@pytest.mark.slow
def test_tuning_ablation_tiny(tmp_path):
    out = tmp_path / "tune"
    text = run_script("tuning_ablation.py", "--tiny", "--out", str(out), cwd=tmp_path)
    assert_files(out, "tuning_ablation.json", "tuning_ablation.csv", "tuning_ablation.md")
    data = json.loads((out / "tuning_ablation.json").read_text())
    arms = [r["arm"] for r in data["rows"]]
    assert arms[:3] == ["hand-set defaults (forte run)", "gradient", "grid"]
    budgets = {r["arm"]: r["surrogate_episodes"] for r in data["rows"]}
    assert budgets["grid"] == budgets["gradient"] > 0       # the same surrogate budget
    assert "| gradient |" in text


@pytest.mark.slow
def test_rollout_ablation_tiny(tmp_path):
    out = tmp_path / "ra"
    text = run_script("rollout_ablation.py", "--tiny", "--out", str(out), cwd=tmp_path)
    assert_files(out, "rollout_ablation.json", "rollout_ablation.md")
    runs = json.loads((out / "rollout_ablation.json").read_text())["runs"]
    assert {r["rollout"] for r in runs} == {"contact", "mujoco"}
    assert all(r["steps"] == 15 and r["mppi_ms_per_step"] > 0 for r in runs)
    assert "| mujoco |" in text


def test_region_sweep_tiny(tmp_path):
    out = tmp_path / "region"
    text = run_script("region_sweep.py", "--tiny", "--draw-seed", "3", "--out", str(out), cwd=tmp_path)
    assert_files(out, "region.md", "points.json", "results.csv", *(f"{s}.md" for s in (
        "spring_button", "tilted_spring", "foam_wall", "wall_lift")))
    points = json.loads((out / "points.json").read_text(encoding="utf-8"))
    assert set(points) == {"spring_button", "tilted_spring", "foam_wall", "wall_lift"}
    for rows in points.values():
        assert len(rows) == 2 and all(r["verdict"] in ("success", "failed", "refused") for r in rows)
        for r in rows:  # a refused point names both forces and the limit
            if r["verdict"] == "refused":
                assert r["required_n"] is not None and r["available_n"] is not None and r["limit"], r
    assert "served" in text and "refused before motion" in text
    # the same draw seed draws the same points, whichever process draws them
    import random

    from forte_torch.sim.scenes import scene_region

    rng = random.Random("region:3:wall_lift")
    region = scene_region("wall_lift")
    assert [r["params"] for r in points["wall_lift"]] == [region.draw(rng) for _ in range(2)]


def test_region_sweep_ablation_on_a_subset(tmp_path):
    """--only runs the named points of the same draw, --set changes a field on each."""
    out = tmp_path / "region_set"
    run_script("region_sweep.py", "--tiny", "--draw-seed", "3", "--scenes", "spring_button", "--only", "0",
               "--set", "control.motion_weight=1000", "--out", str(out), cwd=tmp_path)
    points = json.loads((out / "points.json").read_text(encoding="utf-8"))
    assert [r["index"] for r in points["spring_button"]] == [0]
    runs = [p for p in (out / "spring_button").iterdir() if p.is_dir()]
    assert len(runs) == 1 and runs[0].name.endswith("p00")
    cfg = json.loads((runs[0] / "config.json").read_text(encoding="utf-8"))
    assert cfg["control"]["motion_weight"] == 1000
