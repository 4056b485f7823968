"""B plants stepped together (:func:`forte_torch.sim.plant.control_steps`): each row is what
its plant computes alone, bit for bit, whatever shares the batch; a failing row leaves and
the others go on."""

from __future__ import annotations

import numpy as np
import pytest

from forte_torch.control.config import OSCConfig
from forte_torch.control.osc import osc_torque_numpy, osc_torques_numpy
from forte_torch.exceptions import PlantError
from forte_torch.sim.config import FaultConfig, PlantConfig
from forte_torch.sim.plant import Observation, Plant, control_steps
from forte_torch.sim.scenes import make_scene

ACTIONS = np.array([[0.0, 0.0, -0.02], [0.01, -0.005, -0.03], [-0.01, 0.01, 0.0], [0.02, 0.0, -0.04]])


def _plants() -> list[Plant]:
    """Rows that differ in every way a batch allows: scene, stiffness, OSC gains, physics
    step, backend, sensing faults."""
    return [
        Plant(make_scene("spring_button", k=50.0)),
        Plant(make_scene("spring_button", k=800.0), PlantConfig(faults=FaultConfig(force_noise_std=0.2), seed=3)),
        Plant(make_scene("spring_button", k=200.0), PlantConfig(osc=OSCConfig(kp=120.0))),
        Plant(make_scene("tilted_spring")),
        Plant(make_scene("spring_button", k=200.0), PlantConfig(timestep=0.001)),
        Plant(make_scene("foam_wall")),
        Plant(make_scene("spring_button", k=300.0), PlantConfig(backend="torch")),
    ]


def _state(p: Plant, obs: Observation) -> list[np.ndarray]:
    return [p.data.qpos.copy(), p.data.qvel.copy(), obs.force.numpy(), obs.ee_pos.numpy(),
            obs.tau_measured.numpy(), np.array([obs.time, float(obs.saturated)])]


def _assert_same(a: list[np.ndarray], b: list[np.ndarray], what: str) -> None:
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y, err_msg=what)


def test_rows_equal_each_plant_stepped_alone_bit_for_bit() -> None:
    alone, batch = _plants(), _plants()
    for t in range(6):
        u = ACTIONS[t % len(ACTIONS)]
        ref = [_state(p, p.control_step(u)) for p in alone]
        outs = control_steps(batch, np.stack([p.action_target(u) for p in batch]))
        for i, (p, out) in enumerate(zip(batch, outs, strict=True)):
            assert isinstance(out, Observation), out
            _assert_same(_state(p, out), ref[i], f"row {i} ({p.scene.name}) at control step {t}")


def _history(plants: list[Plant], batched: bool, steps: int = 3) -> list[list]:
    """Each plant's states per control step, or the PlantError that ended it."""
    hist: list[list] = [[] for _ in plants]
    live = list(range(len(plants)))
    u = ACTIONS[0]
    for _ in range(steps):
        if batched:
            outs = control_steps([plants[i] for i in live], np.stack([plants[i].action_target(u) for i in live]))
        else:
            outs = []
            for i in live:
                try:
                    outs.append(plants[i].control_step(u))
                except PlantError as exc:
                    outs.append(exc)
        for i, out in zip(list(live), outs, strict=True):
            hist[i].append(out if isinstance(out, PlantError) else _state(plants[i], out))
            if isinstance(out, PlantError):
                live.remove(i)
    return hist


@pytest.mark.parametrize("kind", ["huge_qvel", "nan_qpos"])
def test_a_row_that_blows_up_leaves_and_the_others_go_on(tmp_path, monkeypatch, kind: str) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    bad = PlantConfig(faults=FaultConfig(corrupt_state_at_step=1, corrupt_kind=kind))
    make = lambda: [Plant("spring_button"), Plant("spring_button", bad), Plant("foam_wall")]  # noqa: E731
    alone, batch = _history(make(), batched=False), _history(make(), batched=True)
    assert [len(h) for h in batch] == [3, 2, 3]
    for i, (a, b) in enumerate(zip(alone, batch, strict=True)):
        assert len(a) == len(b)
        for t, (x, y) in enumerate(zip(a, b, strict=True)):
            if isinstance(x, PlantError):
                assert isinstance(y, PlantError) and str(y) == str(x) and y.step == x.step
                assert y.state.keys() == x.state.keys()
            else:
                _assert_same(y, x, f"row {i} at control step {t}")


@pytest.mark.parametrize("max_rot_error", [0.5, 0.01])  # 0.01: the norm clip acts on most rows
@pytest.mark.parametrize("force_limit", [None, 2.0])
def test_batched_osc_law_is_the_law_row_by_row(max_rot_error: float, force_limit: float | None) -> None:
    rng = np.random.default_rng(5)
    cfg = OSCConfig(max_rot_error=max_rot_error, force_limit=force_limit)
    b = 24
    jac = rng.normal(size=(b, 6, 7))
    a = rng.normal(size=(b, 7, 7))
    minv_jt = np.linalg.solve(a @ a.swapaxes(-1, -2) + 7 * np.eye(7), jac.swapaxes(-1, -2))
    rot = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(b)])
    target_rot = rot @ np.stack([np.linalg.qr(np.eye(3) + 0.05 * rng.normal(size=(3, 3)))[0] for _ in range(b)])
    rows = dict(jacobian=jac, minv_jt=minv_jt, mass_posture=rng.normal(size=(b, 7)), bias=rng.normal(size=(b, 7)),
                pos=rng.normal(size=(b, 3)), rot=rot, target_pos=rng.normal(size=(b, 3)),
                target_rot=target_rot, dq=rng.normal(size=(b, 7)))
    tau, force, sat = osc_torques_numpy(config=cfg, **rows)
    for i in range(b):
        t1, f1, s1 = osc_torque_numpy(config=cfg, **{k: v[i] for k, v in rows.items()})
        np.testing.assert_array_equal(tau[i], t1)
        np.testing.assert_array_equal(force[i], f1)
        assert bool(sat[i]) == s1
    # and the same rows in another batch (order reversed, a subset)
    tau2, _, _ = osc_torques_numpy(config=cfg, **{k: v[::-2] for k, v in rows.items()})
    np.testing.assert_array_equal(tau2, tau[::-2])
