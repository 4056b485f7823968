"""The rollout model's one-step force prediction against the MuJoCo plant (smoke test).

k = 200 N/m, Sigma_hat = k n n^T (the model's own error, not the estimator's). The EE
approaches to 5 mm above the cap, presses with a 1 cm offset (ramp), then holds with the
offset that balances K_c u = k d* at 2 cm depth. Measured with this sequence: ramp
|F_pred - F_meas| <= 0.20 N, steady hold <= 0.134 N (of ~3.65 N), the plant above the
model. Since the cap's contact uses its own softness (solref 0.004, priority 1; issue 21)
the hand no longer sinks ~1 mm into the cap, and the EE site's depth then reads about 0.7 mm
less than the cap's travel (0.134 N / 200 N/m). Before, that sink hid it (hold <= 0.045 N).
The bounds below keep a margin of about 1.5-2x; an alpha off by half or a wrong K_c or
sign fails them.
"""

from __future__ import annotations

import pytest
import torch

from forte_torch.control import osc_settling_fraction
from forte_torch.control.cost import penetration, predicted_force
from forte_torch.control.rollout import ContactState, predict_step

sim = pytest.importorskip("forte_torch.sim")

F64 = torch.float64
K = 200.0
RAMP_BOUND_N = 0.3
HOLD_BOUND_N = 0.25


def _predict(obs, x_c, normal, k_c, alpha, u) -> float:
    st = ContactState.create(x_ee=obs.ee_pos, x_contact=x_c, sigma_hat=K * torch.outer(normal, normal),
                             k_c=k_c, alpha=alpha, dtype=F64)
    nrm = normal.reshape(1, 3)
    x1 = predict_step(st, nrm, u.reshape(1, 3))
    return float(predicted_force(penetration(x1, st.x_contact, nrm), st.sigma_hat, nrm)[0])


@pytest.fixture(scope="module")
def press_errors():
    plant = sim.Plant(sim.make_scene("spring_button", k=K))
    facts = plant.scene.facts
    x_c = torch.tensor(facts.contact_point, dtype=F64)
    normal = torch.tensor(facts.press_axis, dtype=F64)
    alpha = osc_settling_fraction(1.0 / plant.config.control_hz, kp=plant.config.osc.kp,
                                  damping_ratio=plant.config.osc.damping_ratio)
    obs = plant.observe()
    for _ in range(30):                                          # approach, free space
        obs = plant.control_step(((x_c - 0.005 * normal) - obs.ee_pos).clamp(-0.02, 0.02))
    rows = []
    for t in range(20):
        k_c = plant.controller_stiffness()
        u = 0.01 * normal if t < 10 else (K * 0.02 / float(normal @ k_c @ normal)) * normal
        f_pred = _predict(obs, x_c, normal, k_c, alpha, u)
        obs = plant.control_step(u)
        rows.append((t, f_pred, float(normal @ obs.force)))
    return rows


def test_ramp_one_step_error(press_errors):
    ramp = [(p, m) for t, p, m in press_errors if 3 <= t < 10]
    assert all(m > 0.5 for _, m in ramp)                        # really in contact
    err = torch.tensor([p - m for p, m in ramp], dtype=F64)
    assert float(err.abs().max()) < RAMP_BOUND_N, err


def test_steady_hold_one_step_error(press_errors):
    hold = [(p, m) for t, p, m in press_errors if t >= 12]
    pred = torch.tensor([p for p, _ in hold], dtype=F64)
    meas = torch.tensor([m for _, m in hold], dtype=F64)
    assert float(meas.min()) > 3.0                               # k d* = 4 N target, K_c u balance
    torch.testing.assert_close(pred, meas, atol=HOLD_BOUND_N, rtol=0.0)
