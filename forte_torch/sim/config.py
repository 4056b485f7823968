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

__all__ = ["OSCBackend", "PlantConfig"]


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


@dataclass(frozen=True, kw_only=True)
class PlantConfig:
    """Plant settings.

    Attributes:
        timestep: physics step [s] (paper: 0.002).
        control_hz: control rate [Hz] (paper: 20); ``1 / (control_hz * timestep)`` must be an
            integer (the number of substeps).
        osc: OSC gains and limits.
        backend: ``"numpy"`` (default, fast) or ``"torch"`` (reference) inner loop.
        force_noise_std: std of Gaussian noise on the sensed EE force [N]; 0 = off.
        force_latency: control steps of latency of the sensed force (0 or more; 0 = off).
        pose_noise_std: std of Gaussian noise on sensed object positions [m]; 0 = off.
        pose_latency: control steps of latency of the sensed object poses.
        seed: seed of the sensing-noise generator.
        max_qacc: |qacc| above this [rad/s^2 or m/s^2] counts as a blow-up.

    In an episode the sensing-noise ``seed`` is the episode's ``seed``.
    """

    __pydantic_config__: ClassVar[dict[str, Any]] = {"extra": "forbid"}

    timestep: float = 0.002
    control_hz: float = 20.0
    osc: OSCConfig = field(default_factory=OSCConfig)
    backend: OSCBackend | str = OSCBackend.NUMPY
    force_noise_std: float = 0.0
    force_latency: int = 0
    pose_noise_std: float = 0.0
    pose_latency: int = 0
    seed: int = 0
    max_qacc: float = 1e6

    def __post_init__(self) -> None:
        object.__setattr__(self, "backend", OSCBackend.parse(self.backend))
        if not (math.isfinite(self.timestep) and 0 < self.timestep <= 0.01):
            raise ConfigError(f"PlantConfig.timestep must lie in (0, 0.01] s, got {self.timestep!r}")
        if not (math.isfinite(self.control_hz) and self.control_hz > 0):
            raise ConfigError(f"PlantConfig.control_hz must be > 0 Hz, got {self.control_hz!r}")
        n = 1.0 / (self.control_hz * self.timestep)
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ConfigError(
                f"1 / (control_hz * timestep) must be a positive integer, got {n:.6g} "
                f"(control_hz={self.control_hz}, timestep={self.timestep})"
            )
        for name in ("force_noise_std", "pose_noise_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"PlantConfig.{name} must be >= 0, got {v!r}")
        for name, top in (("force_noise_std", 10.0), ("pose_noise_std", 0.05)):
            if getattr(self, name) > top:
                raise ConfigError(f"PlantConfig.{name} must be <= {top:g}, got {getattr(self, name)!r}")
        for name in ("force_latency", "pose_latency"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 0 <= v <= 20):
                raise ConfigError(f"PlantConfig.{name} must be an int in [0, 20] (control steps), got {v!r}")
        if not self.max_qacc > 0:
            raise ConfigError(f"PlantConfig.max_qacc must be > 0, got {self.max_qacc!r}")

    @property
    def substeps(self) -> int:
        """Physics steps per control step (25 with the defaults)."""
        return round(1.0 / (self.control_hz * self.timestep))
