"""The episode configuration: one validated pydantic model, checked before anything runs.

Every field is bounded and unknown keys are refused, so a typo (``"setps": 200``) or an
out-of-range value (``"steps": -1``) fails at :meth:`EpisodeConfig.model_validate` with the
field named, before a scene is built or a model loaded. The resolved config (every default
filled in) is what a run folder's ``config.json`` holds; loading that file back gives the
same episode.

Units: forces [N], lengths [m], stiffness [N/m], times [s].
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from forte_torch.exceptions import ForteError

__all__ = [
    "ControlOptions",
    "EpisodeConfig",
    "EstimatorOptions",
    "MPPIOptions",
    "MonitorOptions",
    "PlannerOptions",
    "PlantOptions",
]

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

PositiveFloat = Annotated[float, Field(gt=0.0)]
Level = Literal["LOW", "MEDIUM", "HIGH"]


class PlannerOptions(BaseModel):
    """Which planner writes (and revises) the phase plan.

    Attributes:
        name: ``scripted`` (templates, default), ``smollm2`` (the local model), ``cache``
            (replay ``cache_dir``, keyed by model id + prompt + scene) or ``file`` (replay the
            one plan in ``plan_file`` at every call).
        cache_dir: plan cache folder (``cache``; also the store for ``smollm2`` when set).
        plan_file: a cache entry ``.json`` (its raw text is replayed) or a plan ``.plan.json``.
        model_id: cache only: which model's plans to replay (None: any).
        seed: sampling seed (smollm2) or which cached sample to replay (cache; None: first).
        timeout_s: a call that takes longer is discarded and counted as a failure.
        n_phases: phase count asked of the model.
        max_new_tokens, temperature: smollm2 decoding.
        revision_mode: ``monitor`` (the paper's policy: model revisions, then bounded rule
            edits), ``rule_only`` (every due revision is a rule edit) or ``off``.
    """

    model_config = _STRICT
    name: Literal["scripted", "smollm2", "cache", "file"] = "scripted"
    cache_dir: str | None = None
    plan_file: str | None = None
    model_id: str | None = None
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] | None = None
    timeout_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 180.0
    n_phases: Annotated[int, Field(ge=1, le=6)] = 3
    max_new_tokens: Annotated[int, Field(ge=16, le=8192)] = 1024
    temperature: Annotated[float, Field(gt=0.0, le=5.0)] = 0.7
    revision_mode: Literal["monitor", "rule_only", "off"] = "monitor"

    @model_validator(mode="after")
    def _sources(self) -> PlannerOptions:
        if self.name == "cache" and not self.cache_dir:
            raise ValueError("planner.name 'cache' needs planner.cache_dir (the plan cache folder)")
        if self.name == "file" and not self.plan_file:
            raise ValueError("planner.name 'file' needs planner.plan_file")
        return self


class EstimatorOptions(BaseModel):
    """The stiffness estimator (see :mod:`forte_torch.estimation`).

    Attributes:
        kind: ``riemannian`` (eq. 2), ``euclidean_clipped`` or ``diagonal``.
        eta: learning rate; None: the kind's default (riemannian 5e-3, the paper's; with
            ``normalized`` the gain eta0 of the normalised step).
        normalized: riemannian only: use the normalised step ``eta0 / |Sigma delta|^2``
            (:func:`forte_torch.estimation.normalized_eta`), which makes eq. (2)
            scale-invariant. None (default): on for riemannian. In this loop the paper's
            fixed eta = 5e-3 diverges at k = 800 (its log-step is eta Sigma^2 delta^2, above
            2 at 2.5 cm) and needs hundreds of contact steps at k = 50.
        floor: eigenvalue floor [N/m] (floating-point safety only).
        step_clip: riemannian only: the authors' per-step relative clip (e.g. 0.025).
        prior: initial per-axis prior levels; None: the first plan's ``stiffness_prior``.
        update_on_prediction: also update while the penetration is past ``contact_depth_m``
            and the *predicted* normal force ``n^T Sigma_hat delta`` exceeds
            ``contact_force_N`` even though the measured one does not: an over-estimated
            Sigma_hat otherwise holds the end effector where the measured force stays under
            the gate and never learns (seen with a HIGH prior at k = 50).
        contact_depth_m, contact_force_N: update only while depth > contact_depth_m and
            F_n > contact_force_N (REFERENCE: 1 mm, 0.5 N).
    """

    model_config = _STRICT
    kind: Literal["riemannian", "euclidean_clipped", "diagonal"] = "riemannian"
    eta: Annotated[float, Field(gt=0.0, le=1e6)] | None = None
    normalized: bool | None = None
    floor: Annotated[float, Field(gt=0.0, le=1e3)] = 0.1
    step_clip: Annotated[float, Field(gt=0.0, lt=1.0)] | None = None
    prior: tuple[Level, Level, Level] | None = None
    contact_depth_m: Annotated[float, Field(ge=0.0, le=0.05)] = 1e-3
    contact_force_N: Annotated[float, Field(ge=0.0, le=50.0)] = 0.5
    update_on_prediction: bool = True

    @model_validator(mode="after")
    def _kind_options(self) -> EstimatorOptions:
        if self.normalized is None:
            object.__setattr__(self, "normalized", self.kind == "riemannian")
        if self.normalized and self.kind != "riemannian":
            raise ValueError("estimator.normalized applies to kind 'riemannian' only")
        if self.step_clip is not None and self.kind != "riemannian":
            raise ValueError("estimator.step_clip applies to kind 'riemannian' only")
        return self


class MPPIOptions(BaseModel):
    """Energy-Aware MPPI settings (see :class:`forte_torch.control.MPPIConfig`).

    Attributes:
        temperature: lambda of the weights exp(-S/lambda); with ``temperature_mode``
            ``adaptive`` it is the floor of the adaptive value.
        temperature_mode: ``fixed`` or ``adaptive``: lambda_t is the value at which the
            previous step's sample costs would have had an effective sample size of
            ``target_ess`` * N (found by bisection on log lambda; floored at ``temperature``).
            eq. (3) costs range from ~0.1 (free-space tracking) to ~1e3 (a force
            error of a few N under rho = gamma = 50); a fixed lambda collapses the weights to
            one sample there (ESS = 1), and the warm-started plan then random-walks by the
            sampling noise (about 1 cm per step at H = 24).
    """

    model_config = _STRICT
    num_samples: Annotated[int, Field(ge=2, le=65536)] = 128
    horizon: Annotated[int, Field(ge=1, le=200)] = 24
    temperature: Annotated[float, Field(gt=0.0, le=1e4)] = 0.05
    temperature_mode: Literal["fixed", "adaptive"] = "adaptive"
    target_ess: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.1
    noise_std: Annotated[float, Field(gt=0.0, le=0.05)] = 0.01
    warm_start_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    iterations: Annotated[int, Field(ge=1, le=20)] = 1
    refine_steps: Annotated[int, Field(ge=0, le=50)] = 0
    dtype: Literal["float32", "float64"] = "float64"


class ControlOptions(BaseModel):
    """How a phase becomes the MPPI's cost and contact model.

    Attributes:
        alpha: settling fraction of the rollout model per control step; None: from the OSC
            gains (:func:`forte_torch.control.osc_settling_fraction`, 0.264 at 20 Hz).
        band_margin: the cost aims inside the phase band: it uses
            ``[lo + m (hi - lo), hi - m (hi - lo)]``. With m = 0 the energy term parks the
            force on the band's lower edge, where half the steps fall out of band.
        kc_every: recompute the controller stiffness Lambda*Kp every this many steps.
        contact_set: the contact point is the point of the face plane under the EE (the
            paper's "contact set" direction), so delta lies along the face normal; False
            uses the declared face point itself, and a lateral offset of the EE then reads
            as penetration and biases Sigma_hat along the press axis.
    """

    model_config = _STRICT
    alpha: Annotated[float, Field(gt=0.0, le=1.0)] | None = None
    band_margin: Annotated[float, Field(ge=0.0, lt=0.5)] = 0.25
    kc_every: Annotated[int, Field(ge=1, le=1000)] = 1
    contact_set: bool = True


class PlantOptions(BaseModel):
    """Plant and sensing settings (see :class:`forte_torch.sim.PlantConfig`)."""

    model_config = _STRICT
    timestep: Annotated[float, Field(gt=0.0, le=0.01)] = 0.002
    backend: Literal["numpy", "torch"] = "numpy"
    kp: Annotated[float, Field(gt=0.0, le=2000.0)] = 150.0
    force_noise_std: Annotated[float, Field(ge=0.0, le=10.0)] = 0.0
    force_latency: Annotated[int, Field(ge=0, le=20)] = 0
    pose_noise_std: Annotated[float, Field(ge=0.0, le=0.05)] = 0.0
    pose_latency: Annotated[int, Field(ge=0, le=20)] = 0


class MonitorOptions(BaseModel):
    """Semantic-monitor revision policy (see :class:`forte_torch.planning.MonitorConfig`)."""

    model_config = _STRICT
    revision_period: Annotated[int, Field(ge=1, le=10000)] = 20
    max_model_revisions: Annotated[int, Field(ge=0, le=100)] = 5
    max_failures: Annotated[int, Field(ge=0, le=100)] = 3
    over_force_steps: Annotated[int, Field(ge=1, le=100)] = 3


class EpisodeConfig(BaseModel):
    """Everything one episode depends on; :func:`~forte_torch.runner.run_episode` is a pure
    function of it (plus files it names, such as a plan cache).

    Attributes:
        name: run name (folder name under ``out_dir`` in sweeps); None: derived.
        scene: registry name (``spring_button``, ``tilted_spring``, ...).
        scene_params: scene parameters (``k``, ``damping``, ``d_target``, ``tilt_deg``...),
            checked against the scene's own validation.
        planner, estimator, mppi, control, plant, monitor: the components' options.
        keep_matrix: on a plan revision keep Sigma_hat and change only the prior topology
            (True, ours); False re-initialises it to the new prior (the paper's code).
        use_validator: run the typed validator on every plan (False: Table II ablation).
        validator_rules: ``full`` (ours: the paper's rules plus the contact-target contract)
            or ``paper`` (the paper's rules only); see
            :class:`forte_torch.planning.ValidatorConfig`.
        seed: seeds the MPPI noise and the sensing noise.
        steps: control-step budget (paper: 200).
        success_consecutive: consecutive in-band steps for success (paper: 20).
        in_band_min_force_N: least F_n of an in-band step (paper: 0.25 N).
        stop_on_success: end the episode at success (paper: yes).
        out_dir: run folder (config.json, steps.jsonl, summary.json, plots); None: no files.
        plots: write PNG plots when matplotlib is installed.
        video: write an MP4 (needs an offscreen GL backend and imageio-ffmpeg).
        video_camera, video_every: camera name and frame stride of the video.
        threads: torch threads inside the episode (None: leave as is).
    """

    model_config = _STRICT
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.=+-]{1,120}$")] | None = None
    scene: str = "spring_button"
    scene_params: dict[str, float | tuple[float, float]] = Field(default_factory=dict)
    planner: PlannerOptions = Field(default_factory=PlannerOptions)
    estimator: EstimatorOptions = Field(default_factory=EstimatorOptions)
    mppi: MPPIOptions = Field(default_factory=MPPIOptions)
    control: ControlOptions = Field(default_factory=ControlOptions)
    plant: PlantOptions = Field(default_factory=PlantOptions)
    monitor: MonitorOptions = Field(default_factory=MonitorOptions)
    keep_matrix: bool = True
    use_validator: bool = True
    validator_rules: Literal["full", "paper"] = "full"
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    steps: Annotated[int, Field(ge=1, le=5000)] = 200
    success_consecutive: Annotated[int, Field(ge=1, le=1000)] = 20
    in_band_min_force_N: Annotated[float, Field(ge=0.0, le=100.0)] = 0.25
    stop_on_success: bool = True
    out_dir: str | None = None
    plots: bool = True
    video: bool = False
    video_camera: str = "side"
    video_every: Annotated[int, Field(ge=1, le=100)] = 1
    threads: Annotated[int, Field(ge=1, le=256)] | None = None

    @field_validator("scene")
    @classmethod
    def _known_scene(cls, v: str) -> str:
        from forte_torch.sim.scenes import available_scenes

        names = available_scenes()
        if v not in names:
            raise ValueError(f"unknown scene {v!r}; available: {', '.join(names)}")
        return v

    @model_validator(mode="after")
    def _scene_params_valid(self) -> EpisodeConfig:
        from forte_torch.sim.scenes import scene_facts

        try:
            scene_facts(self.scene, **self.scene_params)
        except ForteError as exc:
            raise ValueError(f"scene_params: {exc}") from None
        return self

    @property
    def run_name(self) -> str:
        """``name`` or one derived from the scene, k, estimator and seed."""
        if self.name:
            return self.name
        parts = [self.scene]
        for key in sorted(self.scene_params):
            val = self.scene_params[key]
            if isinstance(val, float) and val.is_integer():
                val = int(val)
            parts.append(f"{key}={val}")
        parts += [self.planner.name, self.estimator.kind, f"seed={self.seed}"]
        return "_".join(str(p) for p in parts).replace(" ", "").replace("(", "").replace(")", "").replace(",", "-")

    def resolved(self) -> dict[str, Any]:
        """Every field with defaults filled in, as JSON-ready data."""
        return self.model_dump(mode="json")
