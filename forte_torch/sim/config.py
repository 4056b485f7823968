"""Plant configuration (no MuJoCo import): the physics step, the control rate, the OSC gains,
sensing noise and latency. The closed loop nests :class:`PlantConfig` itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from forte_torch.control.config import OSCConfig
from forte_torch.exceptions import ConfigError
from forte_torch.types import OptionEnum

__all__ = ["CorruptionKind", "FaultConfig", "OSCBackend", "PlantConfig"]


class OSCBackend(OptionEnum):
    """Which implementation runs the 500 Hz OSC inner loop.

    ``numpy``: MuJoCo's Jacobian and sparse M products with the NumPy twin of the law (fast).
    ``torch``: the torch reference, J from our pytorch-kinematics chain, dense M (slow).
    """

    NUMPY = "numpy"
    TORCH = "torch"

    @classmethod
    def option_name(cls) -> str:
        return "OSC backend"


class CorruptionKind(OptionEnum):
    """How ``corrupt_state_at_step`` breaks the state: a NaN joint position or an absurd velocity."""

    NAN_QPOS = "nan_qpos"
    HUGE_QVEL = "huge_qvel"

    @classmethod
    def option_name(cls) -> str:
        return "corrupt_kind"


@dataclass(frozen=True, kw_only=True)
class FaultConfig:
    """Sensing and physics faults for robustness studies (``plant.faults``); all off by default.

    Every random draw comes from the plant's seeded generator (the episode's seed), so a
    faulty run is as reproducible as a clean one; the resolved faults are in ``config.json``.

    Attributes:
        force_noise_std: std of Gaussian noise on the sensed EE wrench [N], in [0, 10].
        nan_force_prob: probability that a control step's force reading is NaN, in [0, 1].
        force_latency_steps: control steps of latency of the sensed force, in [0, 20].
        pose_latency_steps: control steps of latency of the sensed object poses, in [0, 20].
        pose_noise_m: std of Gaussian noise on sensed object positions [m], in [0, 0.05].
        pose_noise_deg: std of the angle of a random rotation applied to sensed object
            orientations [deg] (about a uniformly random axis), in [0, 30].
        corrupt_state_at_step: at this control step the physics state is corrupted
            (``corrupt_kind``: ``nan_qpos`` or ``huge_qvel``); None: never.
        torque_spike_at_step: at this control step every arm joint gets an extra
            ``torque_spike_Nm`` for the whole step (a collision-like disturbance); None: never.
        torque_spike_Nm: size of the spike [N m], in [0, 1000].
    """

    __pydantic_config__: ClassVar[dict[str, Any]] = {"extra": "forbid"}

    force_noise_std: float = 0.0
    nan_force_prob: float = 0.0
    force_latency_steps: int = 0
    pose_latency_steps: int = 0
    pose_noise_m: float = 0.0
    pose_noise_deg: float = 0.0
    corrupt_state_at_step: int | None = None
    corrupt_kind: CorruptionKind | str = CorruptionKind.NAN_QPOS
    torque_spike_at_step: int | None = None
    torque_spike_Nm: float = 10.0

    def __post_init__(self) -> None:
        own = "plant.faults."
        for name, top in (("force_noise_std", 10.0), ("nan_force_prob", 1.0), ("pose_noise_m", 0.05),
                          ("pose_noise_deg", 30.0),
                          ("torque_spike_Nm", 1000.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int | float) and math.isfinite(v) and 0 <= v <= top):
                raise ConfigError(f"{own}{name} must lie in [0, {top:g}], got {v!r}")
        for name in ("force_latency_steps", "pose_latency_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int) and 0 <= v <= 20):
                raise ConfigError(f"{own}{name} must be an int in [0, 20] (control steps), got {v!r}")
        for name in ("corrupt_state_at_step", "torque_spike_at_step"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not (isinstance(v, int) and v >= 0)):
                raise ConfigError(f"{own}{name} must be a control step >= 0 or None, got {v!r}")
        try:
            object.__setattr__(self, "corrupt_kind", CorruptionKind.parse(self.corrupt_kind))
        except ConfigError as exc:
            raise ConfigError(f"{own}corrupt_kind: {exc}") from None

    @property
    def active(self) -> bool:
        """Whether any fault is on."""
        return self != FaultConfig()


#: Finest physics step [s] a plant accepts (a 20 Hz control step is then 5000 physics steps).
TIMESTEP_MIN = 1e-5
#: Fastest control rate [Hz] a plant accepts.
CONTROL_HZ_MAX = 1000.0
#: Most physics steps one control step may take.
SUBSTEPS_MAX = 5000


@dataclass(frozen=True, kw_only=True)
class PlantConfig:
    """Plant settings.

    Attributes:
        timestep: physics step [s] (paper: 0.002), in [1e-5, 0.01].
        control_hz: control rate [Hz] (paper: 20), at most 1000; ``1 / (control_hz *
            timestep)`` must be an integer from 1 to 5000 (the number of substeps).
        osc: OSC gains and limits.
        backend: ``"numpy"`` (default, fast) or ``"torch"`` (reference) inner loop.
        faults: sensing noise, NaN readings, latency, state corruption and torque spikes
            (:class:`FaultConfig`; all off by default).
        seed: seed of the sensing-noise generator.
        max_qacc: |qacc| above this [rad/s^2 or m/s^2] counts as a blow-up.

    In an episode the sensing-noise ``seed`` is the episode's ``seed``.
    """

    __pydantic_config__: ClassVar[dict[str, Any]] = {"extra": "forbid"}

    timestep: float = 0.002
    control_hz: float = 20.0
    osc: OSCConfig = field(default_factory=OSCConfig)
    backend: OSCBackend | str = OSCBackend.NUMPY
    faults: FaultConfig = field(default_factory=FaultConfig)
    seed: int = 0
    max_qacc: float = 1e6

    def __post_init__(self) -> None:
        object.__setattr__(self, "backend", OSCBackend.parse(self.backend))
        if not (math.isfinite(self.timestep) and TIMESTEP_MIN <= self.timestep <= 0.01):
            raise ConfigError(f"PlantConfig.timestep must lie in [{TIMESTEP_MIN:g}, 0.01] s, got "
                              f"{self.timestep!r}")
        if not (math.isfinite(self.control_hz) and 0 < self.control_hz <= CONTROL_HZ_MAX):
            raise ConfigError(f"PlantConfig.control_hz must lie in (0, {CONTROL_HZ_MAX:g}] Hz, got "
                              f"{self.control_hz!r}")
        n = 1.0 / (self.control_hz * self.timestep)
        if abs(n - round(n)) > 1e-6 or not 1 <= round(n) <= SUBSTEPS_MAX:
            raise ConfigError(
                f"1 / (control_hz * timestep) must be an integer from 1 to {SUBSTEPS_MAX} (the "
                f"physics steps of one control step), got {n:.6g} "
                f"(control_hz={self.control_hz}, timestep={self.timestep})"
            )
        if not self.max_qacc > 0:
            raise ConfigError(f"PlantConfig.max_qacc must be > 0, got {self.max_qacc!r}")

    @property
    def substeps(self) -> int:
        """Physics steps per control step (25 with the defaults)."""
        return round(1.0 / (self.control_hz * self.timestep))
