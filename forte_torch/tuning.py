"""Tuning the closed loop's parameters on the differentiable surrogate, and checking the
result in the MuJoCo loop.

Three searches over the same six parameters (:data:`~forte_torch.control.surrogate.PARAM_NAMES`:
eta0, lambda_E, rho, gamma, band margin, MPPI temperature) and the same training episodes
(k values x noise seeds of :func:`~forte_torch.control.surrogate.surrogate_episode`), each
counted in surrogate episodes:

* :func:`gradient_tune`: Adam on the unconstrained parameter vector, by backpropagation
  through the surrogate (one batched episode per k and seed per iteration); keeps the best
  parameters seen;
* :func:`grid_search`: a full-factorial grid over the :data:`SEARCH_BOX` (log-spaced; the
  margin linear), evaluated without gradients, at a given episode budget;
* :func:`optuna_search`: Optuna's TPE sampler over the same box at the same budget (the
  ``tune`` extra: ``pip install -e ".[tune]"``).

:func:`episode_overrides` turns parameters into the episode configuration fields they set
(``estimator.eta0``, ``control.cost_weights``, ``control.band_margin``, a fixed
``mppi.temperature``), and :func:`validate_in_mujoco` runs them on the MuJoCo plant.

Layering: this module sits above the runner (it runs episodes), beside the CLI; the
surrogate itself (:mod:`forte_torch.control.surrogate`) needs neither MuJoCo nor the runner.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch

from forte_torch.control.surrogate import (
    PARAM_NAMES,
    SurrogateConfig,
    SurrogateParams,
    surrogate_episode,
    surrogate_noise,
)
from forte_torch.exceptions import ConfigError, MissingDependencyError

__all__ = [
    "SEARCH_BOX",
    "TuneResult",
    "episode_overrides",
    "gradient_tune",
    "grid_search",
    "optuna_search",
    "plant_controller_stiffness",
    "validate_in_mujoco",
]

#: The box every search explores: (low, high) per parameter.
SEARCH_BOX: dict[str, tuple[float, float]] = {
    "eta0": (0.1, 1.0),
    "lambda_e": (0.3, 3.0),
    "rho": (10.0, 200.0),
    "gamma": (10.0, 200.0),
    "band_margin": (0.1, 0.4),
    "temperature": (1.0, 100.0),
}


@dataclass
class TuneResult:
    """What a search returns.

    Attributes:
        method: ``gradient``, ``grid`` or ``optuna``.
        params: the best parameters found (floats by name).
        loss: their surrogate loss on the training episodes.
        episodes: surrogate episodes run (each k x seed counts once per evaluation).
        wall_s: wall time of the search [s].
        history: the loss of each evaluation, in order.
        ess_fraction: mean ESS / N of the MPPI over the training episodes at ``params``.
    """

    method: str
    params: dict[str, float]
    loss: float
    episodes: int
    wall_s: float
    history: list[float] = field(default_factory=list)
    ess_fraction: float | None = None


def _episodes(train_k: Sequence[float], seeds: Sequence[int]) -> tuple[torch.Tensor, list[int]]:
    pairs = list(itertools.product([float(k) for k in train_k], [int(s) for s in seeds]))
    if not pairs:
        raise ConfigError("tuning needs at least one training k and one seed")
    return torch.tensor([k for k, _ in pairs], dtype=torch.float64), [1000 + s for _, s in pairs]


def _evaluate(params: SurrogateParams, k: torch.Tensor, noise: torch.Tensor, cfg: SurrogateConfig):
    return surrogate_episode(params, k, cfg, noise=noise)


def _finish(method, params, k, noise, cfg, episodes, t0, history) -> TuneResult:
    wall = time.perf_counter() - t0
    with torch.no_grad():
        out = _evaluate(SurrogateParams.from_values(**params), k, noise, cfg)
    return TuneResult(method=method, params=params, loss=float(out.loss), episodes=episodes, wall_s=wall,
                      history=history, ess_fraction=float(out.ess.mean()) / cfg.num_samples)


def gradient_tune(train_k: Sequence[float], seeds: Sequence[int], config: SurrogateConfig | None = None, *,
                  iterations: int = 20, lr: float = 0.3, init: dict[str, float] | None = None) -> TuneResult:
    """Adam on ``SurrogateParams.vector()`` by backpropagation through the surrogate; each
    iteration is one batched run of every (k, seed) training episode. Returns the best
    parameters seen (their loss was measured, not extrapolated)."""
    if not isinstance(iterations, int) or iterations < 1:
        raise ConfigError(f"iterations must be an int >= 1, got {iterations!r}")
    cfg = config or SurrogateConfig()
    k, sd = _episodes(train_k, seeds)
    noise = surrogate_noise(cfg, len(sd), sd)
    t0 = time.perf_counter()
    theta = SurrogateParams.from_values(**(init or {})).vector().clone().requires_grad_(True)
    opt = torch.optim.Adam([theta], lr=lr)
    best, best_loss, history = None, math.inf, []
    for _ in range(iterations):
        opt.zero_grad()
        out = _evaluate(SurrogateParams.from_vector(theta), k, noise, cfg)
        loss = float(out.loss.detach())
        history.append(loss)
        if loss < best_loss:
            best_loss, best = loss, SurrogateParams.from_vector(theta.detach()).as_dict()
        out.loss.backward()
        theta.grad = torch.nan_to_num(theta.grad, nan=0.0, posinf=0.0, neginf=0.0)
        opt.step()
        with torch.no_grad():  # stay inside the box every search explores
            for i, name in enumerate(PARAM_NAMES):
                lo, hi = SEARCH_BOX[name]
                if name == "band_margin":
                    lo_t = math.log(2 * lo / (1 - 2 * lo))
                    hi_t = math.log(2 * hi / (1 - 2 * hi))
                else:
                    lo_t, hi_t = math.log(lo), math.log(hi)
                theta[i].clamp_(lo_t, hi_t)
    assert best is not None
    return _finish("gradient", best, k, noise, cfg, iterations * len(sd), t0, history)


def _grid_axis(name: str, levels: int) -> list[float]:
    lo, hi = SEARCH_BOX[name]
    if levels == 1:
        return [math.sqrt(lo * hi) if name != "band_margin" else 0.5 * (lo + hi)]
    if name == "band_margin":
        return [lo + (hi - lo) * i / (levels - 1) for i in range(levels)]
    return [math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * i / (levels - 1)) for i in range(levels)]


def grid_search(train_k: Sequence[float], seeds: Sequence[int], config: SurrogateConfig | None = None, *,
                budget: int) -> TuneResult:
    """A full-factorial grid over :data:`SEARCH_BOX` with ``L`` levels per parameter, the
    largest ``L >= 2`` with ``L^6`` points within ``budget // (k x seeds)`` evaluations; when
    even ``2^6`` is more, the points are taken at evenly spaced indices of the 2-level grid."""
    cfg = config or SurrogateConfig()
    k, sd = _episodes(train_k, seeds)
    points = max(1, budget // len(sd))
    levels = 2
    while (levels + 1) ** len(PARAM_NAMES) <= points:
        levels += 1
    grid = list(itertools.product(*(_grid_axis(n, levels) for n in PARAM_NAMES)))
    if len(grid) > points:
        idx = sorted({round(i * (len(grid) - 1) / max(points - 1, 1)) for i in range(points)})
        grid = [grid[i] for i in idx]
    noise = surrogate_noise(cfg, len(sd), sd)
    t0 = time.perf_counter()
    best, best_loss, history = None, math.inf, []
    with torch.no_grad():
        for values in grid:
            params = dict(zip(PARAM_NAMES, values, strict=True))
            loss = float(_evaluate(SurrogateParams.from_values(**params), k, noise, cfg).loss)
            history.append(loss)
            if loss < best_loss:
                best_loss, best = loss, params
    assert best is not None
    return _finish("grid", best, k, noise, cfg, len(grid) * len(sd), t0, history)


def optuna_search(train_k: Sequence[float], seeds: Sequence[int], config: SurrogateConfig | None = None, *,
                  budget: int, seed: int = 0) -> TuneResult:
    """Optuna's TPE sampler (seeded) over :data:`SEARCH_BOX` (log scale but the margin),
    ``budget // (k x seeds)`` trials."""
    try:
        import optuna
    except ImportError as exc:
        raise MissingDependencyError('optuna_search needs Optuna: pip install -e ".[tune]"') from exc
    cfg = config or SurrogateConfig()
    k, sd = _episodes(train_k, seeds)
    trials = max(1, budget // len(sd))
    noise = surrogate_noise(cfg, len(sd), sd)
    history: list[float] = []
    t0 = time.perf_counter()

    def objective(trial) -> float:
        params = {n: trial.suggest_float(n, *SEARCH_BOX[n], log=n != "band_margin") for n in PARAM_NAMES}
        with torch.no_grad():
            loss = float(_evaluate(SurrogateParams.from_values(**params), k, noise, cfg).loss)
        history.append(loss)
        return loss

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=seed))
    study.optimize(objective, n_trials=trials)
    return _finish("optuna", dict(study.best_params), k, noise, cfg, trials * len(sd), t0, history)


def plant_controller_stiffness(scene: str = "spring_button", **scene_params) -> tuple[tuple[float, ...], ...]:
    """The MuJoCo plant's controller stiffness Lambda Kp (3x3) [N/m] at the scene's start
    pose, for :attr:`SurrogateConfig.k_c` (loads the scene once)."""
    from forte_torch.sim import Plant, make_scene

    kc = Plant(make_scene(scene, **scene_params)).controller_stiffness()
    return tuple(tuple(float(v) for v in row) for row in kc.tolist())


def episode_overrides(params: dict[str, float] | None) -> dict[str, Any]:
    """The episode configuration fields ``params`` set (None: {} = the hand-set defaults)."""
    if params is None:
        return {}
    return {
        "estimator": {"eta0": float(params["eta0"])},
        "control": {"cost_weights": [float(params["lambda_e"]), float(params["rho"]), float(params["gamma"])],
                    "band_margin": float(params["band_margin"])},
        "mppi": {"temperature_mode": "fixed", "temperature": float(params["temperature"])},
    }


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, val in over.items():
        out[key] = _merge(out[key], val) if isinstance(val, dict) and isinstance(out.get(key), dict) else val
    return out


def validate_in_mujoco(params: dict[str, float] | None, ks: Sequence[float], seeds: Sequence[int], *,
                       steps: int = 200, base: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Run the spring-button episode on the MuJoCo plant for every k x seed with ``params``
    (None: the defaults) and return one row per run: k, seed, success, steps, success_step,
    in_band_ratio, max_force_n, ess_mean (the MPPI's mean effective sample size over the
    steps it ran, from the step log), wall_s."""
    import tempfile

    from forte_torch.runner import read_step_records, run_episode

    rows = []
    with tempfile.TemporaryDirectory(prefix="forte_validate_") as tmp:
        for k, seed in itertools.product(ks, seeds):
            run_dir = f"{tmp}/k{float(k):g}_s{int(seed)}"
            cfg = _merge({"scene": "spring_button", "scene_params": {"k": float(k)}, "seed": int(seed),
                          "steps": int(steps), "plots": False, "out_dir": run_dir}, base or {})
            cfg = _merge(cfg, episode_overrides(params))
            t0 = time.perf_counter()
            s = run_episode(cfg)
            wall = time.perf_counter() - t0
            ess = [r["ess"] for r in read_step_records(run_dir) if r.get("ess") is not None]
            rows.append({"k": float(k), "seed": int(seed), "success": bool(s.success), "steps": int(s.steps),
                         "success_step": s.success_step, "in_band_ratio": float(s.in_band_ratio),
                         "max_force_n": float(s.max_force_n),
                         "ess_mean": sum(ess) / len(ess) if ess else None, "wall_s": wall})
    return rows
