"""Benchmark: one batched eq. (2) update, ours against geoopt's affine-invariant expmap.

geoopt is also the correctness oracle: our update must agree with
``SymmetricPositiveDefinite().expmap(Σ, -η Σ G Σ)`` to 1e-9 (relative to the matrix scale)
in float64, or the script exits non-zero.

Rows (median of --runs calls after warm-up, one thread):
  geoopt           e, G, then geoopt's expmap (the anchor);
  ours core        forte_torch.spd.spd_exp_rank2: the closed-form eq. (2) alone;
  ours update      forte_torch.estimation.riemannian_update: eq. (2) plus the contact mask,
                   the NaN guard and the eigenvalue floor (what the estimator runs);
  ours compiled    riemannian_update under torch.compile (opt-in; skip with --no-compile).

    python experiments/benchmarks/bench_estimator.py [--runs 100] [--no-compile]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import torch

from forte_torch.estimation import riemannian_update
from forte_torch.spd import spd_exp_rank2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds

ETA = 5e-3


def problem(batch: int, dtype: torch.dtype, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(batch, 3, 3, dtype=torch.float64, generator=g))
    w = 200.0 * torch.exp(torch.empty(batch, 3, dtype=torch.float64).uniform_(-1.5, 1.5, generator=g))
    s = (q * w.unsqueeze(-2)) @ q.transpose(-1, -2)
    d = 0.02 * torch.randn(batch, 3, dtype=torch.float64, generator=g)
    f = (s @ d.unsqueeze(-1)).squeeze(-1) * 1.5 + 0.5 * torch.randn(batch, 3, dtype=torch.float64, generator=g)
    return s.to(dtype), f.to(dtype), d.to(dtype)


def geoopt_update(man, s, f, d):
    e = f - (s @ d.unsqueeze(-1)).squeeze(-1)
    g = -0.5 * (e.unsqueeze(-1) * d.unsqueeze(-2) + d.unsqueeze(-1) * e.unsqueeze(-2))
    return man.expmap(s, -ETA * s @ g @ s)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="eq. (2) update: forte_torch vs geoopt")
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile row")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 4096])
    args = parser.parse_args(argv)
    try:
        import geoopt
    except ImportError:
        print("geoopt is the anchor and oracle: pip install 'forte-torch[bench]'", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    man = geoopt.SymmetricPositiveDefinite()
    ok = True
    print(f"torch {torch.__version__}, geoopt {geoopt.__version__}, threads={torch.get_num_threads()}, runs={args.runs}")
    print(f"{'B':>5} {'dtype':>8} {'geoopt µs':>10} {'core µs':>9} {'update µs':>10} {'compiled µs':>12} "
          f"{'core ×':>7} {'update ×':>9} {'compiled ×':>11} {'max rel err':>12}")
    for batch in args.batches:
        for dtype in (torch.float32, torch.float64):
            s, f, d = problem(batch, dtype)
            ref = geoopt_update(man, s.double(), f.double(), d.double())
            ours = riemannian_update(s, f, d, eta=ETA).stiffness
            err = float(((ours.double() - ref).abs().amax(dim=(-1, -2)) / ref.abs().amax(dim=(-1, -2))).max())
            if dtype == torch.float64 and not err <= 1e-9:
                ok = False
            t_geo = 1e6 * median_seconds(lambda: geoopt_update(man, s, f, d), args.runs)
            t_core = 1e6 * median_seconds(lambda: spd_exp_rank2(s, f - (s @ d.unsqueeze(-1)).squeeze(-1), d, 0.5 * ETA), args.runs)
            t_upd = 1e6 * median_seconds(lambda: riemannian_update(s, f, d, eta=ETA), args.runs)
            t_cmp = float("nan")
            if not args.no_compile:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    compiled = torch.compile(riemannian_update, dynamic=False)
                    try:
                        compiled(s, f, d, eta=ETA)
                        # fused kernels round differently: compare at the dtype's scale
                        tol = 1e-9 if dtype == torch.float64 else 1e-5
                        torch.testing.assert_close(compiled(s, f, d, eta=ETA).stiffness, ours,
                                                   rtol=tol, atol=tol * float(ours.abs().max()))
                        t_cmp = 1e6 * median_seconds(lambda: compiled(s, f, d, eta=ETA), args.runs)
                    except Exception as exc:  # report, don't hide: the row says why
                        print(f"  torch.compile failed at B={batch} {dtype}: {type(exc).__name__}: {exc}")
            name = str(dtype).replace("torch.", "")
            print(f"{batch:>5} {name:>8} {t_geo:>10.1f} {t_core:>9.1f} {t_upd:>10.1f} {t_cmp:>12.1f} "
                  f"{t_geo / t_core:>7.2f} {t_geo / t_upd:>9.2f} {t_geo / t_cmp:>11.2f} {err:>12.2e}")
    print("agreement with geoopt (float64, 1e-9):", "PASS" if ok else "FAIL")
    print("goals: update 4x faster than geoopt at B=1, 15x at B=4096")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
