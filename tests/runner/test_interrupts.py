"""Issue 33, item 3: Ctrl-C stops ``forte sweep`` (both engines, any number of workers),
``forte run`` and ``forte plan`` within 5 s, with one line, exit status 130, no traceback,
no process left, and a ``results.csv`` that holds every finished run; resume then finishes
the sweep with every run verified.

Each case starts the command in a session of its own, as a terminal starts a job, waits a
moment drawn from a fixed seed after the command's entry point is running, and sends
SIGINT to the whole process group, as a terminal's Ctrl-C does. A marker in the
environment finds every process the command started (workers inherit it).
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

#: The exit of an interrupted command, after SIGINT [s].
EXIT_WITHIN_S = 5.0
SWEEP = {
    "out_dir": "out",
    "base": {"scene": "spring_button", "planner": {"name": "scripted"}, "steps": 100,
             "stop_on_success": False, "plots": False,
             "mppi": {"num_samples": 16, "horizon": 8}},
    "grid": {"scene_params.k": [100, 200, 400, 800], "seed": [0, 1, 2, 3, 4]},
}
N_RUNS = 20
#: The moments [s after the entry point runs] of the 20 interrupts of the 2-worker sweep:
#: during the imports, while the workers start, and mid-sweep.
_RNG = random.Random(33)
MOMENTS = [round(_RNG.uniform(0.05, 15.0), 2) for _ in range(20)]

_LAUNCH = ("import sys, pathlib\n"
           "from forte_torch.cli import main\n"
           "pathlib.Path(sys.argv[1]).write_text('ready')\n"
           "sys.exit(main(sys.argv[2:]))\n")


def _marked() -> list[str]:
    """Live processes (not zombies) that carry this module's environment marker."""
    out = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            if _MARK.encode() not in Path(f"/proc/{pid}/environ").read_bytes():
                continue
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            if state != "Z":
                out.append(f"{pid}: {Path(f'/proc/{pid}/cmdline').read_bytes()[:100]!r}")
        except OSError:
            continue
    return out


_MARK = f"FORTE_INTERRUPT_TEST={uuid.uuid4().hex}"


def _interrupt(argv: list[str], cwd: Path, moment: float, *, twice: bool = False) -> dict:
    """Start ``forte ARGV`` in its own session, SIGINT its group ``moment`` s after its entry
    point runs; what came of it."""
    ready = cwd / f".ready-{uuid.uuid4().hex}"
    tests = Path(__file__).resolve().parents[1]
    path = os.pathsep.join([str(tests / "planning"), str(tests), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, _MARK.split("=")[0]: _MARK.split("=")[1], "PYTHONUNBUFFERED": "1",
           "FORTE_TORCH_ALLOW_PY_PLANNERS": "1", "PYTHONPATH": path}
    proc = subprocess.Popen([sys.executable, "-c", _LAUNCH, str(ready), *argv], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    t_start = time.perf_counter()
    while not ready.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.perf_counter() - t_start < 60, "the command did not start"
        time.sleep(0.005)
    time.sleep(moment)
    finished_before = proc.poll() is not None
    sent = time.perf_counter()
    if not finished_before:
        os.killpg(proc.pid, signal.SIGINT)
        if twice:
            time.sleep(0.05)
            os.killpg(proc.pid, signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"the command hung after SIGINT: {err.decode()[-2000:]}")
    exit_s = time.perf_counter() - sent
    if proc.returncode in (0, -signal.SIGINT) and not err and (
            b"results.csv written there" in out or (out.startswith(b"| run") and b"\nwall " in out)):
        # the command had finished and printed its result: the SIGINT met the interpreter's
        # own shutdown, after Python gave SIGINT its default action back (-2: a shell shows
        # 130), or a process that was already exiting (0)
        finished_before = True
    left: list[str] = []
    deadline = sent + EXIT_WITHIN_S
    while True:  # every process it started is gone by the deadline
        left = _marked()
        if not left or time.perf_counter() > deadline + 1.0:
            break
        time.sleep(0.1)
    return {"rc": proc.returncode, "exit_s": exit_s, "out": out.decode(), "err": err.decode(),
            "left": left, "finished_before": finished_before}


def _sweep_dir(tmp_path: Path) -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "sweep.json").write_text(json.dumps(SWEEP), encoding="utf-8")
    return tmp_path


def _finished_runs(out: Path) -> set[str]:
    from forte_torch.runner.sweep import verify_run

    if not out.is_dir():
        return set()
    return {d.name for d in out.iterdir() if d.is_dir() and verify_run(d)[0] is not None}


def _csv_runs(out: Path) -> list[str]:
    path = out / "results.csv"
    if not path.exists():
        return []
    with path.open(encoding="utf-8") as fh:
        return [row["name"] for row in csv.DictReader(fh)]


def _check_clean(r: dict, command: str) -> None:
    assert not r["left"], f"processes left: {r['left']}"
    if r["finished_before"]:
        return
    assert r["rc"] == 130, (r["rc"], r["err"][-3000:])
    assert r["exit_s"] <= EXIT_WITHIN_S, f"exit took {r['exit_s']:.2f} s"
    assert "Traceback" not in r["err"] and "Traceback" not in r["out"], r["err"][-3000:]
    ours = [ln for ln in r["err"].splitlines() if ln.startswith("forte ") or "Error" in ln]
    assert len(ours) == 1 and ours[0].startswith(f"forte {command}: interrupted"), r["err"][-3000:]


def _check_sweep(r: dict, out: Path) -> None:
    _check_clean(r, "sweep")
    finished = _finished_runs(out)
    rows = _csv_runs(out)
    assert len(rows) == len(set(rows)), "a run twice in results.csv"
    if r["finished_before"]:
        return
    assert set(rows) == finished, (sorted(finished - set(rows)), sorted(set(rows) - finished))
    line = next(ln for ln in r["err"].splitlines() if ln.startswith("forte sweep: interrupted"))
    assert "`forte sweep sweep.json` resumes" in line, line
    if "before any run" in line:  # it was still importing or checking the configs
        assert finished == set(), line
    elif "after every run" in line:  # it was printing its tables
        assert len(finished) == N_RUNS, line
    elif "while the sweep started" not in line:
        assert line.startswith(f"forte sweep: interrupted: {len(finished)} of {N_RUNS} runs finished"), line


def _resume_and_verify(base: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "forte_torch", "sweep", "sweep.json", "--workers", "2",
                        "--no-progress"], cwd=base, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    out = base / "out"
    assert _finished_runs(out) == {d.name for d in out.iterdir() if d.is_dir()}
    assert len(_finished_runs(out)) == N_RUNS
    assert sorted(_csv_runs(out)) == sorted(_finished_runs(out))
    leftovers = [p.name for p in out.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]
    assert leftovers == [], leftovers


def test_twenty_interrupts_of_a_two_worker_sweep(tmp_path):
    exits = []
    for i, moment in enumerate(MOMENTS):
        base = _sweep_dir(tmp_path / f"i{i}")
        r = _interrupt(["sweep", "sweep.json", "--workers", "2", "--no-progress"], base, moment)
        _check_sweep(r, base / "out")
        exits.append((moment, r["exit_s"], len(_finished_runs(base / "out"))))
    print("\n(moment s, exit s, runs finished):", [(m, round(e, 2), n) for m, e, n in exits])
    assert sum(1 for e in exits if 0 < e[2] < N_RUNS) >= 3  # several landed mid-sweep
    for i in (3, 17):  # resume a few of them to the end
        _resume_and_verify(tmp_path / f"i{i}")


@pytest.mark.parametrize("moment", [0.1, 3.0, 7.0])
def test_interrupts_of_an_in_process_sweep(tmp_path, moment):
    base = _sweep_dir(tmp_path)
    r = _interrupt(["sweep", "sweep.json", "--no-progress"], base, moment)
    _check_sweep(r, base / "out")


@pytest.mark.parametrize("moment", [1.0, 9.0])
def test_interrupts_of_a_ray_sweep(tmp_path, moment):
    pytest.importorskip("ray")
    base = _sweep_dir(tmp_path)
    r = _interrupt(["sweep", "sweep.json", "--engine", "ray", "--workers", "2", "--no-progress"],
                   base, moment)
    _check_sweep(r, base / "out")
    _resume_and_verify(base)


@pytest.mark.parametrize("moment", [0.2, 2.5, 5.0])
def test_interrupts_of_forte_run(tmp_path, moment):
    # 3000 steps (about 30 s and more): any moment here lands in the run, on any machine
    r = _interrupt(["run", "spring_button", "--steps", "3000", "--set", "stop_on_success=false",
                    "--set", "plots=false", "--out", "r"], tmp_path, moment)
    _check_clean(r, "run")
    if "stopped before it finished" in r["err"]:  # else: still importing, nothing written yet
        assert "its step log so far is in r" in r["err"]
    if moment >= 5.0:
        assert "stopped before it finished" in r["err"] and (tmp_path / "r" / "steps.jsonl").exists()


def test_interrupt_of_forte_plan_and_of_a_model_planner_worker(tmp_path):
    # a planner that sleeps for ever, in this process (forte plan) ...
    r = _interrupt(["plan", "--task", "spring_button", "--planner", "py:_hostile_planners:sleeping",
                    "--out", "plans"], tmp_path, 6.0)  # past the imports: in the planner's call
    _check_clean(r, "plan")
    assert "0 of 1 sample(s) written" in r["err"]
    # ... and in a worker process of an episode (the worker is in a session of its own)
    r = _interrupt(["run", "spring_button", "--set", "planner.name=py:_hostile_planners:sleeping",
                    "--set", "planner.timeout_s=60", "--no-out"], tmp_path, 3.0)
    _check_clean(r, "run")


def test_a_second_interrupt_stops_at_once(tmp_path):
    base = _sweep_dir(tmp_path)
    r = _interrupt(["sweep", "sweep.json", "--workers", "2", "--no-progress"], base, 4.0, twice=True)
    assert r["rc"] == 130 and r["exit_s"] <= EXIT_WITHIN_S and not r["left"], r
    assert "Traceback" not in r["err"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_a_sweep_killed_outright_leaves_no_worker(tmp_path, sig):
    """SIGTERM or SIGKILL to the sweep's own process (not its group: no handler runs): its
    pool workers see their parent gone and exit within a second or two."""
    base = _sweep_dir(tmp_path)
    ready = base / ".ready"
    tests = Path(__file__).resolve().parents[1]
    env = {**os.environ, _MARK.split("=")[0]: _MARK.split("=")[1],
           "PYTHONPATH": os.pathsep.join([str(tests), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", _LAUNCH, str(ready), "sweep", "sweep.json",
                             "--workers", "2", "--no-progress"], cwd=base, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    while not ready.exists():
        time.sleep(0.01)
    deadline = time.perf_counter() + 30
    while len(_marked()) < 3 and time.perf_counter() < deadline:  # the sweep and its 2 workers
        time.sleep(0.1)
    assert len(_marked()) >= 3, _marked()
    os.kill(proc.pid, sig)
    proc.wait(timeout=10)
    t0 = time.perf_counter()
    while _marked() and time.perf_counter() - t0 < 5.0:
        time.sleep(0.1)
    assert _marked() == [], f"workers outlived their sweep: {_marked()}"
