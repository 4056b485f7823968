"""The episode configuration: one validated model, checked before anything runs.

Its sections *are* the components' own configurations (one layer, one default each):
``planner`` is :class:`~forte_torch.planning.PlannerConfig`, ``estimator``
:class:`~forte_torch.estimation.EstimatorConfig`, ``mppi``
:class:`~forte_torch.control.MPPIConfig`, ``control``
:class:`~forte_torch.control.ControllerConfig`, ``plant``
:class:`~forte_torch.sim.PlantConfig` and ``monitor``
:class:`~forte_torch.planning.MonitorConfig`. So ``EstimatorConfig()`` is what an episode
runs, and a value out of range fails with the component's own message.

Every field is bounded and unknown keys are refused, so a typo (``"setps": 200``) or an
out-of-range value (``"steps": -1``) fails at :meth:`EpisodeConfig.model_validate` with a
:class:`~forte_torch.exceptions.ConfigError` that names the field, lists the accepted keys
and suggests the nearest one. The resolved config (every default filled in) is what a run
folder's ``config.json`` holds; loading that file back gives the same episode.

This module imports neither torch nor MuJoCo: a config error prints before either loads.

Units: forces [N], lengths [m], stiffness [N/m], times [s].
"""

from __future__ import annotations

import re
import typing
from collections.abc import Mapping
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from forte_torch.control.config import ControllerConfig, MPPIConfig
from forte_torch.estimation.config import EstimatorConfig
from forte_torch.exceptions import ConfigError, ForteError, SceneRefusal, did_you_mean
from forte_torch.planning.factory import PlannerConfig
from forte_torch.planning.monitor import MonitorConfig
from forte_torch.runner.inputs import field_types, number_problems
from forte_torch.sim.config import PlantConfig

__all__ = ["RUN_NAME_RULE", "EpisodeConfig", "check_run_name", "explain_validation_error", "set_path"]

_PREFIX = "invalid episode config: "
_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

#: Fields the episode sets itself: component field -> where its value comes from.
_DERIVED = {
    ("mppi", "dt"): "the plant's control period 1 / plant.control_hz",
    ("mppi", "max_offset"): "plant.osc.max_offset",
    ("mppi", "seed"): "the episode's seed",
    ("plant", "seed"): "the episode's seed",
}


class EpisodeConfig(BaseModel):
    """Everything one episode depends on; :func:`~forte_torch.runner.run_episode` is a pure
    function of it (plus files it names, such as a plan cache).

    Attributes:
        name: run name (folder name under ``out_dir`` in sweeps); None: derived.
        scene: a registered scene (``spring_button``, ``tilted_spring``, ...).
        scene_params: scene parameters (``k``, ``damping``, ``d_target``, ``tilt_deg``...),
            checked by the scene's family.
        planner, estimator, mppi, control, plant, monitor: the components' configurations.
            ``mppi.dt``, ``mppi.max_offset`` and the component seeds come from the episode
            (the plant's control rate, the OSC's action bound, ``seed``).
        keep_matrix: on a plan revision keep Sigma_hat and change only the prior topology
            (True, ours); False re-initialises it to the new prior (the paper's code).
        use_validator: run the typed validator on every plan (False: Table II ablation).
        check_feasibility: end the episode with ``status: "infeasible"`` when the first
            plan's contact mode needs more force than the robot can exert at the contact
            pose (False: run anyway; the forced runs that test the check).
        validator_rules: ``full`` (ours: the paper's rules plus the contact-target contract)
            or ``paper`` (the paper's rules only).
        seed: seeds the MPPI noise and the sensing noise.
        steps: control-step budget (paper: 200).
        success_consecutive: consecutive in-band steps for success (paper: 20).
        stop_on_success: end the episode at success (paper: yes).
        hold_after_success: with ``stop_on_success``, run this many more steps after the
            success step before ending (what the robustness sweep's hold column measures:
            the summary's ``hold_*`` fields); 0: end at success. The step budget still ends
            the episode.
        out_dir: run folder (config.json, steps.jsonl, summary.json, plots); None: no files.
        plots: write PNG plots when matplotlib is installed.
        video: write an MP4 (needs an offscreen GL backend and imageio-ffmpeg).
        video_camera, video_every: camera name and frame stride of the video.
        threads: torch threads inside the episode (None: leave as is).
    """

    model_config = _STRICT
    name: str | None = None
    scene: str = "spring_button"
    scene_params: dict[str, float | tuple[float, float]] = Field(default_factory=dict)
    planner: PlannerConfig = Field(default_factory=PlannerConfig)
    estimator: EstimatorConfig = Field(default_factory=EstimatorConfig)
    mppi: MPPIConfig = Field(default_factory=MPPIConfig)
    control: ControllerConfig = Field(default_factory=ControllerConfig)
    plant: PlantConfig = Field(default_factory=PlantConfig)
    monitor: MonitorConfig = Field(default_factory=MonitorConfig)
    keep_matrix: bool = True
    use_validator: bool = True
    validator_rules: Literal["full", "paper"] = "full"
    check_feasibility: bool = True
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    steps: Annotated[int, Field(ge=1, le=5000)] = 200
    success_consecutive: Annotated[int, Field(ge=1, le=1000)] = 20
    stop_on_success: bool = True
    hold_after_success: Annotated[int, Field(ge=0, le=5000)] = 0
    out_dir: str | None = None
    plots: bool = True
    video: bool = False
    video_camera: str = "side"
    video_every: Annotated[int, Field(ge=1, le=100)] = 1
    threads: Annotated[int, Field(ge=1, le=256)] | None = None

    def __init__(self, /, **data: Any) -> None:
        _check_numbers(data)
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise _config_error(exc, type(self)) from None

    @classmethod
    def model_validate(cls, obj: Any, *args: Any, **kwargs: Any) -> EpisodeConfig:  # type: ignore[override]
        """Validate ``obj`` (a mapping) into a config; raises :class:`ConfigError`."""
        if isinstance(obj, cls):
            return obj
        if not isinstance(obj, Mapping):
            raise ConfigError(f"an episode config is a JSON object (a mapping of fields), "
                              f"got {type(obj).__name__}")
        _check_numbers(obj)
        try:
            return super().model_validate(obj, *args, **kwargs)
        except ValidationError as exc:
            raise _config_error(exc, cls) from None

    @field_validator("name")
    @classmethod
    def _folder_name(cls, v: str | None) -> str | None:
        return None if v is None else check_run_name(v)

    @field_validator("scene")
    @classmethod
    def _known_scene(cls, v: str) -> str:
        from forte_torch import _registry

        _registry.scene_entry(v)  # a SceneError (a ValueError) names the nearest scene
        return v

    @model_validator(mode="after")
    def _consistent(self) -> EpisodeConfig:
        from forte_torch.sim.scenes import scene_facts
        from forte_torch.tasks import family_of_scene

        try:
            facts = scene_facts(self.scene, **self.scene_params)
        except SceneRefusal as exc:  # kept as the type: a sweep records it as a refused point
            raise _again(exc, "scene_params") from None
        except ForteError as exc:
            raise ValueError(f"scene_params: {exc}") from None
        try:
            family_of_scene(self.scene).check_plant(facts, self.plant)
        except SceneRefusal as exc:
            raise _again(exc, "scene_params with plant") from None
        except ForteError as exc:
            raise ValueError(f"scene_params with plant: {exc}") from None
        for (section, key), source in _DERIVED.items():
            comp = getattr(self, section)
            default = getattr(type(comp)(), key)
            if getattr(comp, key) != default:
                raise ValueError(f"{section}.{key} is set by the episode from {source}; "
                                 "leave it out of the config")
        return self

    @property
    def run_name(self) -> str:
        """``name`` or one derived from the scene, its parameters, planner, estimator and seed."""
        if self.name:
            return self.name
        parts = [self.scene]
        for key in sorted(self.scene_params):
            val = self.scene_params[key]
            if isinstance(val, float) and val.is_integer():
                val = int(val)
            parts.append(f"{key}={val}")
        # an hf:<folder or org/name> planner must not turn the run name into nested folders
        planner = self.planner.name.replace(":", "-").replace("/", "-").replace("\\", "-")  # type: ignore[union-attr]
        parts += [planner, self.estimator.kind.value, f"seed={self.seed}"]  # type: ignore[union-attr]
        return "_".join(str(p) for p in parts).replace(" ", "").replace("(", "").replace(")", "").replace(",", "-")

    def resolved(self) -> dict[str, Any]:
        """Every field with defaults filled in, as JSON-ready data."""
        return self.model_dump(mode="json")


# --------------------------------------------------------------------------- run names

_RUN_NAME = re.compile(r"[A-Za-z0-9_.=+-]{1,120}")
RUN_NAME_RULE = ("a run name is one folder name: 1-120 characters from A-Z a-z 0-9 _ . = + -, "
                 "and not '.' or '..'")


def check_run_name(name: object, what: str = "run name") -> str:
    """``name`` when it is a safe run-folder name (one path component that stays inside its
    parent: no separator, not ``.`` or ``..``); else a one-line :class:`ConfigError`."""
    if not isinstance(name, str) or not _RUN_NAME.fullmatch(name) or name in (".", ".."):
        raise ConfigError(f"{what} {name!r} is not accepted; {RUN_NAME_RULE}")
    return name


# --------------------------------------------------------------------------- error messages

#: Keys that moved to another section: old dotted path -> where it is now.
_MOVED = {
    "estimator.contact_depth_m": "control.contact_depth_m",
    "estimator.contact_force_N": "control.contact_force_N",
    "estimator.update_on_prediction": "control.update_on_prediction",
    "estimator.normalized": "estimator.step, 'normalized' or 'paper'",
    "plant.kp": "plant.osc.kp",
    "plant.force_noise_std": "plant.faults.force_noise_std",
    "plant.force_latency": "plant.faults.force_latency_steps",
    "plant.pose_noise_std": "plant.faults.pose_noise_m",
    "plant.pose_latency": "plant.faults.pose_latency_steps",
}


def _check_numbers(data: Mapping[str, Any]) -> None:
    """Booleans, strings and non-finite values where numbers belong, before pydantic
    coerces them (``true`` would become 1; see :mod:`forte_torch.runner.inputs`)."""
    problems = number_problems(data, EpisodeConfig)
    if problems:
        raise ConfigError(_PREFIX + "; ".join(problems))


def _container(tp: Any) -> Any:
    """The model or dataclass inside ``tp`` (``X | None`` and the like), else ``tp``."""
    if field_types(tp) is not None:
        return tp
    for arg in typing.get_args(tp):
        if field_types(arg) is not None:
            return arg
    return tp


def _walk(model: type, loc: tuple[Any, ...]) -> tuple[list[str], Any]:
    """The field path named by a pydantic ``loc`` (union tags dropped) and the type at it."""
    path: list[str] = []
    tp: Any = model
    for part in loc:
        fields = field_types(_container(tp))
        if fields is not None and part in fields:
            path.append(str(part))
            tp = fields[part]
        elif isinstance(part, int) or fields is None:
            if isinstance(part, int):
                path.append(str(part))
        # anything else is a union tag or a validator name: not part of the path
    return path, tp


def _again(exc: SceneRefusal, where: str) -> SceneRefusal:
    """``exc`` with ``where:`` before its message, its numbers kept."""
    return SceneRefusal(f"{where}: {exc}", required_n=exc.required_n, available_n=exc.available_n,
                        limit=exc.limit)


def _config_error(exc: ValidationError, model: type) -> ConfigError:
    """The one-line error of a failed validation: a :class:`SceneRefusal` where the scene
    refused its parameters (what a sweep records), else a :class:`ConfigError`."""
    refusal = next((err for e in exc.errors() for err in [(e.get("ctx") or {}).get("error")]
                    if isinstance(err, SceneRefusal)), None)
    text = explain_validation_error(exc, model)
    if refusal is None:
        return ConfigError(text)
    return SceneRefusal(text, required_n=refusal.required_n, available_n=refusal.available_n,
                        limit=refusal.limit)


def explain_validation_error(exc: ValidationError, model: type) -> str:
    """One line per problem: the field path, what was wrong and what is accepted.

    Unknown keys list the accepted keys of their section and the nearest one; values that
    a component rejected carry the component's own message. No pydantic boilerplate.
    """
    lines: list[str] = []
    for err in exc.errors(include_url=False):
        loc = tuple(err.get("loc", ()))
        kind = err.get("type", "")
        msg = str(err.get("msg", ""))
        if kind in ("extra_forbidden", "unexpected_keyword_argument"):
            parent, tp = _walk(model, loc[:-1])
            key = str(loc[-1])
            fields = field_types(_container(tp)) or {}
            accepted = sorted(k for k in fields if not k.startswith("_"))
            where = ".".join([*parent, key])
            hint = did_you_mean(key, accepted, prefix="".join(f"{p}." for p in parent))
            if where in _MOVED:
                hint = f" (it moved to {_MOVED[where]})"
            lines.append(f"unknown key {where!r}{hint}; accepted in "
                         f"{'.'.join(parent) or 'the episode config'}: {', '.join(accepted)}")
            continue
        path, _ = _walk(model, loc)
        where = ".".join(path) or "config"
        for prefix in ("Value error, ", "Assertion failed, "):
            if msg.startswith(prefix):
                msg = msg[len(prefix):]
        if kind in ("value_error", "assertion_error"):
            if msg.startswith(_PREFIX):  # raised by a nested explanation (custom __init__)
                lines.append(msg[len(_PREFIX):])
            else:
                # a model-level check (no field path) names its own field
                lines.append(msg if msg.startswith(where) or not path else f"{where}: {msg}")
        else:
            got = err.get("input")
            shown = repr(got) if not isinstance(got, Mapping) else "an object"
            lines.append(f"{where}: {msg[0].lower() + msg[1:] if msg else 'invalid'} (got {shown})")
    return _PREFIX + "; ".join(dict.fromkeys(lines))


def set_path(data: dict[str, Any], dotted: str, value: Any, *, what: str = "key") -> None:
    """Set ``data[a][b][c] = value`` for ``dotted = "a.b.c"``, creating sections."""
    keys = dotted.split(".")
    if not all(keys):
        raise ConfigError(f"{what} {dotted!r}: empty path segment")
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{what} {dotted!r}: {k!r} is not a section")
    node[keys[-1]] = value
