"""Results a notebook can load: results.csv / .parquet per sweep, report --format csv,
read_steps as a DataFrame, and the step-log field table against what the loop writes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from forte_torch.cli import main
from forte_torch.runner import read_step_records, read_steps, run_episode
from forte_torch.runner.fields import STEP_FIELDS, step_fields_markdown
from forte_torch.runner.results import RESULTS_CSV, RESULTS_PARQUET, summary_row
from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep

TINY = {"steps": 6, "mppi": {"num_samples": 16, "horizon": 4}, "plots": False}
README = Path(__file__).resolve().parents[2] / "experiments" / "README.md"


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("results") / "sweep"
    sweep = SweepConfig(out_dir=str(out), base=TINY,
                        grid={"scene_params.k": [50, 200], "seed": [0, 1]})
    res = run_sweep(expand_sweep(sweep), progress=False)
    assert len(res.ran) == 4
    return out


def test_sweep_writes_one_numeric_row_per_run(sweep_dir):
    with (sweep_dir / RESULTS_CSV).open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4
    assert [r["name"] for r in rows] == ["k=50_seed=0", "k=50_seed=1", "k=200_seed=0", "k=200_seed=1"]
    cols = set(rows[0])
    for col in ("success", "steps", "in_band_ratio", "max_force_n", "sigma_press", "band_lo",
                "band_hi", "sigma_hat_22", "sigma_eig_2", "config.scene_params.k", "config.seed",
                "config.mppi.num_samples", "config.estimator.kind", "timing.wall_s"):
        assert col in cols, col
    assert not any(c.startswith("scene_params") for c in cols), "k lives in config.scene_params.k"
    assert [float(r["config.scene_params.k"]) for r in rows] == [50.0, 50.0, 200.0, 200.0]
    assert all(int(r["config.mppi.num_samples"]) == 16 for r in rows)
    assert all(r["success"] in ("True", "False") for r in rows)
    float(rows[0]["sigma_press"]), int(rows[0]["steps"])  # numbers, not display strings


def test_results_load_in_pandas_with_numbers_as_numbers(sweep_dir):
    pd = pytest.importorskip("pandas")
    df = pd.read_csv(sweep_dir / RESULTS_CSV)
    assert len(df) == 4
    assert pd.api.types.is_numeric_dtype(df["config.scene_params.k"])
    assert pd.api.types.is_numeric_dtype(df["sigma_press"])
    assert pd.api.types.is_bool_dtype(df["success"])
    assert sorted(df.groupby("config.scene_params.k").size().index) == [50, 200]
    pytest.importorskip("pyarrow")
    pq = pd.read_parquet(sweep_dir / RESULTS_PARQUET)
    assert list(pq.columns) == list(df.columns)
    pd.testing.assert_series_equal(pq["sigma_press"], df["sigma_press"])


def test_resumed_sweep_rewrites_the_table_with_every_run(sweep_dir):
    sweep = SweepConfig(out_dir=str(sweep_dir), base=TINY,
                        grid={"scene_params.k": [50, 200], "seed": [0, 1]})
    (sweep_dir / RESULTS_CSV).unlink()
    res = run_sweep(expand_sweep(sweep), progress=False)
    assert res.ran == [] and len(res.skipped) == 4
    with (sweep_dir / RESULTS_CSV).open(encoding="utf-8") as fh:
        assert len(list(csv.DictReader(fh))) == 4


def test_report_csv_and_md(sweep_dir, capsys):
    assert main(["report", str(sweep_dir), "--format", "csv"]) == 0
    out = capsys.readouterr().out
    rows = list(csv.DictReader(out.splitlines()))
    assert len(rows) == 4 and "config.scene_params.k" in rows[0]
    assert main(["report", str(sweep_dir), "--format", "csv", "--groups-only"]) == 0
    groups = list(csv.DictReader(capsys.readouterr().out.splitlines()))
    assert [float(g["k"]) for g in groups] == [50.0, 200.0]  # numeric order
    assert all(g["runs"] == "2" for g in groups)
    assert main(["report", str(sweep_dir), "--format", "md"]) == 0
    assert "| run" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["report", str(sweep_dir), "--format", "xlsx"])
    assert "invalid choice" in capsys.readouterr().err


def test_summary_row_flattens_matrix_band_and_events(sweep_dir):
    from forte_torch.runner.sweep import summaries_in

    s = summaries_in([sweep_dir / "k=50_seed=0"])[0]
    row = summary_row(s, {"scene_params": {"k": 50.0}, "mppi": {"noise_std": [0.01, 0.01, 0.02]}})
    assert row["sigma_hat_00"] == s.sigma_hat[0][0] and row["sigma_eig_1"] == s.sigma_eig[1]
    assert (row["band_lo"], row["band_hi"]) == tuple(s.band)
    assert row["config.scene_params.k"] == 50.0
    assert json.loads(row["config.mppi.noise_std"]) == [0.01, 0.01, 0.02]
    assert all(row[f"events.{k}"] == v for k, v in s.events.items())


def test_read_steps_dataframe_and_records(sweep_dir):
    run = sweep_dir / "k=200_seed=0"
    records = read_step_records(run)
    assert read_steps(run, frame=False) == records
    pd = pytest.importorskip("pandas")
    df = read_steps(run)
    assert isinstance(df, pd.DataFrame) and len(df) == len(records)
    assert list(df["step"]) == [r["step"] for r in records]
    assert "gt.f_n" in df.columns and "cost_terms.energy" in df.columns
    assert df["sigma_press"].tolist() == [r["sigma_press"] for r in records]
    with pytest.raises(FileNotFoundError, match="run folder"):
        read_steps(sweep_dir)


def _keys(record, prefix=""):
    """The documented-path keys of one record: nested mappings descend unless the table
    marks the path as open."""
    out = set()
    for k, v in record.items():
        path = prefix + k
        field = STEP_FIELDS.get(path)
        if isinstance(v, dict) and (field is None or field.keys == "fixed") and path not in STEP_FIELDS:
            out |= _keys(v, path + ".")
        else:
            out.add(path)
    return out


@pytest.fixture(scope="module")
def written_keys(tmp_path_factory):
    """Every key written by short runs that reach contact, the safety layer's back-off and
    cap, a family's extras, pushes on a contact set, the force filter, a motion goal with the
    friction estimated, and a plan error: spring_button at k = 50 with 1 N force noise, the
    cap on and the filter off, at k = 200 with 0.5 N noise and the filter on, foam_wall into
    contact, wall_lift into its lift, and a plan that does not parse."""
    base = tmp_path_factory.mktemp("fields")
    keys: set[str] = set()
    runs = [
        {"scene": "spring_button", "scene_params": {"k": 50}, "steps": 40, "seed": 1,
         "control": {"safety_cap": True, "safety_factor": 1.0, "force_filter": False},
         "plant": {"faults": {"force_noise_std": 1.0}}},
        {"scene": "spring_button", "scene_params": {"k": 200}, "steps": 30, "seed": 1,
         "plant": {"faults": {"force_noise_std": 0.5}}},  # the force filter at work (f_n_raw)
        {"scene": "foam_wall", "steps": 84, "mppi": {}},  # in contact (pushes) from step 82
        # the lift phase's motion term from step 92, the friction estimator's readings throughout
        {"scene": "wall_lift", "scene_params": {"box_mass": 0.09}, "steps": 96,
         "control": {"friction": "estimated"}},
        {"scene": "spring_button", "steps": 4,
         "planner": {"name": "file", "plan_file": str(base / "bad.plan.json")}},
    ]
    (base / "bad.plan.json").write_text("this is not a plan")
    for i, extra in enumerate(runs):
        cfg = {"plots": False, "mppi": {"num_samples": 16, "horizon": 4}, **extra,
               "out_dir": str(base / f"r{i}")}
        try:
            run_episode(cfg)
        except Exception as exc:  # a config this test relies on no longer applies: say so
            pytest.fail(f"field-coverage run {i} raised {type(exc).__name__}: {exc}")
        for rec in read_step_records(base / f"r{i}"):
            keys |= _keys(rec)
    return keys


def test_every_written_step_key_is_documented(written_keys):
    undocumented = sorted(written_keys - set(STEP_FIELDS))
    assert not undocumented, f"document these steps.jsonl keys in runner/fields.py: {undocumented}"


def test_every_documented_step_key_is_written(written_keys):
    unwritten = sorted(set(STEP_FIELDS) - written_keys)
    assert not unwritten, f"STEP_FIELDS documents keys the loop never wrote here: {unwritten}"


def test_experiments_readme_shows_the_field_table():
    assert step_fields_markdown() in README.read_text(encoding="utf-8"), \
        "paste forte_torch.runner.fields.step_fields_markdown() into experiments/README.md"


def test_an_unbounded_need_is_written_inf_in_the_summary_and_the_results(tmp_path):
    """A box the hand slips on at any normal force (mu_hand < mu_wall) needs an unbounded
    force: the summary says "inf" (not null, which reads as 'not computed'), results.csv
    writes inf, and results.parquet holds an IEEE infinity."""
    import math

    from forte_torch.runner.summary import load_summary
    from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep

    sweep = SweepConfig(out_dir=str(tmp_path / "out"), base={"scene": "wall_lift", "plots": False},
                        runs=[{"name": "slips", "scene_params": {"box_mass": 0.1, "mu": 0.8,
                                                                  "mu_hand": 0.7}}])
    res = run_sweep([c for c in expand_sweep(sweep) if c.run_name == "slips"], progress=False)
    s = res.summaries[0]
    assert s.status == "infeasible" and s.steps == 0 and s.required_force_n == "inf"
    assert s.available_force_n is not None and math.isfinite(s.available_force_n)
    raw = load_summary(tmp_path / "out" / "slips" / "summary.json")[1]
    assert raw["required_force_n"] == "inf"
    import csv

    with (tmp_path / "out" / "results.csv").open(encoding="utf-8") as fh:
        row = next(csv.DictReader(fh))
    assert row["required_force_n"] == "inf"
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    frame = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert frame["required_force_n"].iloc[0] == math.inf
