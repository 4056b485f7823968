"""Benchmark: one MPPI control step, ours against pytorch_mppi and the paper's scheme;
our MPPI with simulator rollouts against the paper's scheme; and the pendulum swing-up of
pytorch_mppi's own tests solved by both.

Everyone plans the same problem: the task-space contact model of
``forte_torch.control.rollout`` (Sigma_hat = 200 I N/m, K_c = 450 I N/m, alpha from the
OSC gains, EE 5 mm above the button) scored by the same eq. (3) cost. For pytorch_mppi the
model and the cost are written as the per-step torch functions its ``MPPI`` calls
(``shared_dynamics`` / ``shared_running_cost``); the script checks that they give the same
rollout costs as ours before timing anything.

The paper's scheme (argmin random shooting, N=128, H=12, 3 iterations, each rollout through
its own copy of a MuJoCo scene with ``mj_step`` per 2 ms physics substep, 25 substeps per
control step) runs on a minimal self-contained MJCF defined below: a point-mass end effector
on three slide joints, driven by position actuators of stiffness K_c, pressing a spring
button (slide joint, k = 200 N/m, damping 5 N s/m). forte_torch.sim is not used for it.

Run: ``python experiments/benchmarks/bench_mppi.py`` (``--quick`` for a smoke run).
One thread; median of >= 50 timed calls after warm-up; ratios against the named anchors.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from forte_torch.control import (
    ContactState,
    CostParams,
    EnergyAwareMPPI,
    MPPIConfig,
    contact_step_matrices,
    cost_terms,
    osc_settling_fraction,
    sample_cost,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds

K_ENV = 200.0
K_C = 450.0
DT = 0.05
NOISE_STD = 0.01
MAX_OFFSET = 0.05
TEMPERATURE = 0.05


def problem(dtype=torch.float32):
    state = ContactState.create(
        x_ee=torch.tensor([0.0, 0.0, 0.005], dtype=dtype), x_contact=torch.zeros(3, dtype=dtype),
        sigma_hat=K_ENV * torch.eye(3, dtype=dtype), k_c=K_C, alpha=osc_settling_fraction(DT))
    params = CostParams.create(q=[100.0, 100.0, 0.0], lambda_e=1.0, rho=10.0, gamma=10.0,
                               f_min=2.8, f_max=5.2, normal=[0.0, 0.0, -1.0],
                               goal=[0.0, 0.0, 0.0], dtype=dtype)
    return state, params


def make_shared(state: ContactState, params: CostParams):
    """The same model and cost as per-step torch functions (pytorch_mppi's interface)."""
    m, g = contact_step_matrices(state.sigma_hat, state.k_c, state.alpha)
    mt, gt = m[0].T.contiguous(), g[0].T.contiguous()
    alpha = state.alpha[0]
    xc = state.x_contact[0]
    n = params.normal[0]

    def shared_dynamics(x: torch.Tensor, u: torch.Tensor, t=None) -> torch.Tensor:
        e = x - xc                                                     # (K, 3)
        contact = ((e + u) @ n > 0).unsqueeze(-1)
        return xc + torch.where(contact, e @ mt + u @ gt, e + alpha * u)

    def shared_running_cost(x: torch.Tensor, u: torch.Tensor, t=None) -> torch.Tensor:
        return cost_terms(x.unsqueeze(0), params, state.x_contact, state.sigma_hat).total[0]

    return shared_dynamics, shared_running_cost


def check_shared(state, params, dyn, cost, n=64, h=24):
    g = torch.Generator().manual_seed(0)
    acts = (0.02 * torch.randn(1, n, h, 3, generator=g)).clamp(-MAX_OFFSET, MAX_OFFSET)
    ours = sample_cost(state, params, acts).total[0]
    x = state.x_ee.expand(n, 3)
    tot = torch.zeros(n)
    for t in range(h):
        x = dyn(x, acts[0, :, t])
        tot = tot + cost(x, acts[0, :, t])
    return float((ours - tot).abs().max() / tot.abs().max())


def ours_row(n, calls, **cfg):
    state, params = problem()
    mppi = EnergyAwareMPPI(MPPIConfig(num_samples=n, horizon=24, dt=DT, noise_std=NOISE_STD,
                                      max_offset=MAX_OFFSET, temperature=TEMPERATURE, **cfg))
    prior = torch.tensor([0.0, 0.0, -0.01])
    return 1e3 * median_seconds(lambda: mppi.step(state, params, prior), calls)


def pytorch_mppi_row(n, calls, compiled: bool):
    from pytorch_mppi import MPPI

    state, params = problem()
    dyn, cost = make_shared(state, params)
    ctrl = MPPI(dyn, cost, 3, noise_sigma=(NOISE_STD**2) * torch.eye(3), num_samples=n, horizon=24,
                lambda_=TEMPERATURE, u_min=torch.full((3,), -MAX_OFFSET), u_max=torch.full((3,), MAX_OFFSET),
                device="cpu")
    if compiled:
        ctrl.compile()
    x0 = state.x_ee[0]
    return 1e3 * median_seconds(lambda: ctrl.command(x0), calls, warmup=10 if not compiled else 15)


MJCF = f"""
<mujoco model="bench_point_mass_button">
  <option timestep="0.002" gravity="0 0 0"/>
  <worldbody>
    <body name="button" pos="0 0 0">
      <joint name="press" type="slide" axis="0 0 1" range="-0.06 0" limited="true"
             stiffness="{K_ENV}" damping="5" springref="0"/>
      <geom name="cap" type="cylinder" size="0.04 0.02" pos="0 0 -0.02" mass="0.04"/>
    </body>
    <body name="ee" pos="0 0 0">
      <joint name="ex" type="slide" axis="1 0 0" damping="0"/>
      <joint name="ey" type="slide" axis="0 1 0" damping="0"/>
      <joint name="ez" type="slide" axis="0 0 1" damping="0"/>
      <geom name="tip" type="sphere" size="0.01" pos="0 0 0.01" mass="3"/>
    </body>
  </worldbody>
  <actuator>
    <position joint="ex" kp="{K_C}" kv="{2 * np.sqrt(K_C * 3):.3f}"/>
    <position joint="ey" kp="{K_C}" kv="{2 * np.sqrt(K_C * 3):.3f}"/>
    <position joint="ez" kp="{K_C}" kv="{2 * np.sqrt(K_C * 3):.3f}"/>
  </actuator>
</mujoco>
"""


def paper_scheme_row(control_steps: int, n=128, h=12, iterations=3, substeps=25):
    """Argmin random shooting through per-sample MuJoCo copies (the authors' scheme)."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(MJCF)
    main = mujoco.MjData(model)
    main.qpos[3] = 0.005
    mujoco.mj_forward(model, main)
    copies = [mujoco.MjData(model) for _ in range(n)]
    rng = np.random.default_rng(0)
    best = np.zeros((h, 3))
    q = np.array([100.0, 100.0, 0.0])

    def cost_of(x, press):
        # eq. (3) with the simulator's button deflection as delta (the authors' shortcut)
        depth = max(-press, 0.0)
        f = K_ENV * depth
        return (float(q @ x**2) + 1.0 * K_ENV * depth**2
                + 10.0 * max(f - 5.2, 0.0) ** 2 + 10.0 * max(2.8 - f, 0.0) ** 2)

    def control_step():
        nonlocal best
        for _ in range(iterations):
            cand = np.clip(best[None] + NOISE_STD * rng.standard_normal((n, h, 3)), -MAX_OFFSET, MAX_OFFSET)
            costs = np.zeros(n)
            for i, d in enumerate(copies):
                mujoco.mj_copyData(d, model, main)
                for t in range(h):
                    d.ctrl[:] = d.qpos[1:4] + cand[i, t]
                    for _ in range(substeps):
                        mujoco.mj_step(model, d)
                    costs[i] += cost_of(d.qpos[1:4], d.qpos[0])
            best = cand[int(np.argmin(costs))]
        return best[0]

    return 1e3 * median_seconds(control_step, control_steps, warmup=1), model.nv


# ---------------------------------------------------------------- simulator rollouts
def sim_rollout_row(calls: int, timestep: float, n=128, h=24):
    """ms per MPPI step of ours with simulator rollouts (MujocoRollout, mujoco.rollout on all
    cores) of the reduced scene, N x H, on the same problem as the other rows (float64)."""
    from forte_torch.control import MujocoRollout, MujocoRolloutConfig

    state, params = problem(torch.float64)
    model = MujocoRollout(MujocoRolloutConfig(dt=DT, timestep=timestep))
    mppi = EnergyAwareMPPI(MPPIConfig(num_samples=n, horizon=h, dt=DT, noise_std=NOISE_STD,
                                      max_offset=MAX_OFFSET, temperature=TEMPERATURE), rollout=model)
    prior = torch.tensor([0.0, 0.0, -0.01], dtype=torch.float64)
    ms = 1e3 * median_seconds(lambda: mppi.step(state, params, prior), calls, warmup=2)
    return ms, model._nthread


def sim_accuracy(timestep: float, n=128, h=24) -> float:
    """Largest position difference [mm] of the reduced scene at ``timestep`` against 2 ms."""
    from forte_torch.control import MujocoRollout, MujocoRolloutConfig

    state, params = problem(torch.float64)
    g = torch.Generator().manual_seed(0)
    acts = (NOISE_STD * torch.randn(1, n, h, 3, generator=g, dtype=torch.float64) + torch.tensor([0, 0, -0.01])).clamp(
        -MAX_OFFSET, MAX_OFFSET)
    ref = MujocoRollout(MujocoRolloutConfig(dt=DT, timestep=0.002))(state, params, acts)
    got = MujocoRollout(MujocoRolloutConfig(dt=DT, timestep=timestep))(state, params, acts)
    return 1e3 * float((got.positions - ref.positions).abs().max())


# ---------------------------------------------------------------- pendulum swing-up
# Gym's Pendulum-v1 dynamics and the running cost of pytorch_mppi's own pendulum test
# (tests/pendulum.py there), written out here: g = 10, m = l = 1, dt = 0.05, |u| <= 2 N m,
# |thdot| <= 8 rad/s; cost = angle(th)^2 + 0.1 thdot^2; start hanging down, th = pi,
# thdot = 1; K = 100 samples, T = 15, lambda = 1, noise variance 10.
PEND_N, PEND_H, PEND_LAMBDA, PEND_VAR = 100, 15, 1.0, 10.0


def pend_dynamics(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """(K, 2) state [th, thdot], (K, 1) torque -> next state."""
    th, thdot = x[:, :1], x[:, 1:2]
    u = u.clamp(-2.0, 2.0)
    thdot = thdot + (-3.0 * 10.0 / 2.0 * torch.sin(th + math.pi) + 3.0 * u) * 0.05
    th = th + thdot * 0.05
    return torch.cat([th, thdot.clamp(-8.0, 8.0)], dim=1)


def pend_cost(x: torch.Tensor) -> torch.Tensor:
    ang = torch.remainder(x[:, 0] + math.pi, 2 * math.pi) - math.pi
    return ang.square() + 0.1 * x[:, 1].square()


def pend_ours(steps: int, seed: int):
    """Our functional MPPI core (mppi_step, action dim D = 1) with the pendulum as a user
    cost term (eq3=False); warm start on the shifted plan; returns (costs per step, ms/step)."""
    from forte_torch.control import CostSum, mppi_step

    dt = torch.float64
    gen = torch.Generator().manual_seed(seed)
    noise_l = torch.tensor([[math.sqrt(PEND_VAR)]], dtype=dt)
    bound = torch.tensor([2.0], dtype=dt)
    plan = torch.zeros(1, PEND_H, 1, dtype=dt)
    prior = torch.zeros(1, 1, dtype=dt)

    def cost_fn(x0, _params, actions):                      # actions (1, N, H, 1)
        x = x0.expand(actions.shape[1], 2)
        total = torch.zeros(actions.shape[1], dtype=dt)
        for t in range(actions.shape[2]):
            x = pend_dynamics(x, actions[0, :, t])
            total = total + pend_cost(x)
        z = torch.zeros(1, actions.shape[1], dtype=dt)
        return CostSum(z, z, z, z, z, extra={"pendulum": total.unsqueeze(0)}, eq3=False)

    x = torch.tensor([[math.pi, 1.0]], dtype=dt)
    costs, times = [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        r = mppi_step(plan, prior, x, None, noise_l=noise_l, max_offset=bound, num_samples=PEND_N,
                      num_warm=PEND_N, temperature=PEND_LAMBDA, generator=gen, cost_fn=cost_fn)
        u = r.action
        plan = torch.cat([r.plan[:, 1:], torch.zeros(1, 1, 1, dtype=dt)], dim=1)
        times.append(time.perf_counter() - t0)
        x = pend_dynamics(x, u)
        costs.append(float(pend_cost(x)[0]))
    return costs, 1e3 * statistics.median(times)


def pend_pytorch_mppi(steps: int, seed: int):
    from pytorch_mppi import MPPI

    torch.manual_seed(seed)  # pytorch_mppi samples from the global RNG
    dt = torch.float64
    ctrl = MPPI(lambda x, u: pend_dynamics(x, u), lambda x, u: pend_cost(x), 2,
                torch.tensor([[PEND_VAR]], dtype=dt), num_samples=PEND_N, horizon=PEND_H,
                lambda_=PEND_LAMBDA, device="cpu")
    x = torch.tensor([[math.pi, 1.0]], dtype=dt)
    costs, times = [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        u = ctrl.command(x[0])
        times.append(time.perf_counter() - t0)
        x = pend_dynamics(x, u.reshape(1, 1).to(dt))
        costs.append(float(pend_cost(x)[0]))
    return costs, 1e3 * statistics.median(times)


def pendulum_table(steps: int, seeds: int) -> list[tuple[str, float, float, float, float]]:
    """Per controller: (name, mean cost over the episode, cost of the last 20 steps,
    median ms per step, seeds that end upright (|angle| < 0.2 rad over the last 20 steps)),
    means over the seeds."""
    out = []
    both: dict[str, list] = {"ours (mppi_step, D = 1)": [], "pytorch_mppi 0.9.1": []}
    for seed in range(seeds):  # interleaved, so a change of machine load hits both alike
        both["ours (mppi_step, D = 1)"].append(pend_ours(steps, seed))
        both["pytorch_mppi 0.9.1"].append(pend_pytorch_mppi(steps, seed))
    for name, runs in both.items():
        mean_cost = statistics.mean(statistics.mean(c) for c, _ in runs)
        tail = statistics.mean(statistics.mean(c[-20:]) for c, _ in runs)
        ms = statistics.median(m for _, m in runs)
        upright = sum(max(c[-20:]) < 0.2**2 + 0.1 * 1.0 for c, _ in runs)
        out.append((name, mean_cost, tail, ms, upright))
    return out


def flop_floor(n, h):
    """Arithmetic floor [ms]: counted flops of one step / measured single-thread flop rate."""
    # per (sample, step): rollout baddbmm 3x7 (42) + u-products bmm 3x7 (42) + select (3);
    # cost: delta (3 sub + 5 dot + 3 mask), tracking (3 sub + 6 mul + 2 add),
    # Sigma delta (15), energy (6), force (6), two barriers (8); noise 3x3 (15) + clamp (6) + mean (3);
    # weighted plan (6).
    per = 42 + 42 + 3 + 11 + 11 + 15 + 6 + 6 + 8 + 15 + 6 + 3 + 6
    flops = per * n * h
    a = torch.randn(512, 512)
    b = torch.randn(512, 512)
    for _ in range(3):
        a @ b
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        a @ b
    rate = 2 * 512**3 * reps / (time.perf_counter() - t0)
    return flops, rate, flops / rate * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few calls, no compile rows (smoke test)")
    ap.add_argument("--calls", type=int, default=60)
    ap.add_argument("--no-compile", action="store_true", help="skip the torch.compile rows")
    ap.add_argument("--paper-steps", type=int, default=3, help="control steps timed for the paper's scheme")
    ap.add_argument("--sim-calls", type=int, default=5, help="MPPI steps timed with simulator rollouts")
    ap.add_argument("--pendulum-steps", type=int, default=150, help="control steps of each pendulum episode")
    ap.add_argument("--pendulum-seeds", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    calls = 5 if args.quick else max(args.calls, 50)
    do_compile = not (args.quick or args.no_compile)

    state, params = problem()
    dyn, cost = make_shared(state, params)
    rel = check_shared(state, params, dyn, cost)
    print(f"shared dynamics+cost vs ours: max relative cost difference {rel:.2e} over 64 random sequences")

    rows: list[tuple[str, float | None, str]] = []
    with torch.no_grad():
        for n in (128, 1024):
            rows.append((f"ours N={n} H=24 f32", ours_row(n, calls), ""))
        for n in (128, 1024):
            rows.append((f"pytorch_mppi N={n} H=24", pytorch_mppi_row(n, calls, False), ""))
            if do_compile:
                try:
                    rows.append((f"pytorch_mppi+compile N={n} H=24", pytorch_mppi_row(n, calls, True), ""))
                except Exception as exc:  # report why compile failed, keep benchmarking
                    rows.append((f"pytorch_mppi+compile N={n} H=24", None,
                                 f"compile failed: {type(exc).__name__}: {str(exc).splitlines()[0][:120]}"))
        if do_compile:
            for n in (128, 1024):
                try:
                    rows.append((f"ours+compile N={n} H=24 f32 (opt-in)", ours_row(n, calls, compile=True), ""))
                except Exception as exc:  # report why compile failed
                    rows.append((f"ours+compile N={n} H=24", None,
                                 f"compile failed: {type(exc).__name__}: {str(exc).splitlines()[0][:120]}"))
        rows.append(("ours N=128 H=24 + 3 refine steps", ours_row(128, calls, refine_steps=3), ""))
    sim_calls = 1 if args.quick else args.sim_calls
    sim_ms = {}
    for ts in (0.01, 0.002):
        ms, nthread = sim_rollout_row(sim_calls, ts, n=16 if args.quick else 128)
        sim_ms[ts] = ms
        label = (f"ours, simulator rollouts N=128 H=24 ({round(DT / ts)} x {ts * 1e3:g} ms physics)" if not args.quick
                 else f"ours, simulator rollouts, QUICK: N=16 ({ts * 1e3:g} ms physics)")
        rows.append((label, ms, f"MujocoRollout, mujoco.rollout on {nthread} threads, median of {sim_calls}"))
    steps = 1 if args.quick else args.paper_steps
    paper_ms, _ = paper_scheme_row(steps, n=16 if args.quick else 128)
    label = "paper's scheme (MuJoCo copies, argmin, N=128 H=12 x3 it)"
    if args.quick:
        label = "paper's scheme, QUICK: N=16 only"
    rows.append((label, paper_ms, f"median of {steps} control steps; minimal point-mass MJCF, not forte_torch.sim"))

    table = {name: ms for name, ms, _ in rows}
    a128 = table.get("pytorch_mppi N=128 H=24")
    a1024 = table.get("pytorch_mppi N=1024 H=24")
    o128 = table.get("ours N=128 H=24 f32")
    print(f"\none control step, ms (median of {calls} calls after warm-up; 1 thread)")
    print(f"{'row':<60} {'ms':>10} {'speed-up vs pytorch_mppi':>24} {'x ours N=128':>14}")
    for name, ms, note in rows:
        if ms is None:
            print(f"{name:<60} {'-':>10}  {note}")
            continue
        anchor = a1024 if "1024" in name else a128
        r_anchor = f"{anchor / ms:.2f}x (same N)" if anchor and "pytorch_mppi N" not in name else ""
        r_ours = f"{ms / o128:.1f}x" if o128 else ""
        print(f"{name:<60} {ms:>10.3f} {r_anchor:>24} {r_ours:>14}  {note}")
    for ts, ms in sim_ms.items():
        print(f"simulator-rollout MPPI step ({ts * 1e3:g} ms physics) vs the paper's scheme in this run: "
              f"{paper_ms / ms:.1f}x faster ({ms:.1f} ms against {paper_ms:.1f} ms)")
    print(f"reduced scene at 10 ms physics against 2 ms: largest position difference "
          f"{sim_accuracy(0.01, n=16 if args.quick else 128):.2f} mm over N x H")
    p_steps = 20 if args.quick else args.pendulum_steps
    p_seeds = 1 if args.quick else args.pendulum_seeds
    print(f"\npendulum swing-up (pytorch_mppi's tests/pendulum.py problem: K={PEND_N}, T={PEND_H}, "
          f"lambda={PEND_LAMBDA:g}, noise variance {PEND_VAR:g}; {p_steps} steps from th=pi, thdot=1; "
          f"means over {p_seeds} seeds)")
    print(f"{'controller':<28} {'mean cost/step':>15} {'last-20 cost':>13} {'ms/step':>9} {'upright seeds':>14}")
    ptab = pendulum_table(p_steps, p_seeds)
    for name, mean_cost, tail, ms, upright in ptab:
        print(f"{name:<28} {mean_cost:>15.3f} {tail:>13.4f} {ms:>9.3f} {upright:>10}/{p_seeds}")
    (_, c_ours, t_ours, ms_ours, _), (_, c_ref, t_ref, ms_ref, _) = ptab
    print(f"ours / pytorch_mppi: mean cost {c_ours / c_ref:.3f}, last-20 cost {t_ours / max(t_ref, 1e-12):.3f}, "
          f"time per step {ms_ours / ms_ref:.2f}")
    for n in (128, 1024):
        flops, rate, floor = flop_floor(n, 24)
        ours = table[f"ours N={n} H=24 f32"]
        print(f"arithmetic floor N={n}: {flops / 1e6:.2f} Mflop / {rate / 1e9:.1f} Gflop/s (512^2 matmul) "
              f"= {floor * 1e3:.1f} us; ours is {ours / floor:.0f}x the floor")


if __name__ == "__main__":
    main()
