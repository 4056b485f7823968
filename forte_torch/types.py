"""Small shared types: stiffness-prior levels and the scene facts a validator may read."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from forte_torch.exceptions import ConfigError

__all__ = ["DEFAULT_PRIOR_LEVELS", "OptionEnum", "SceneFacts", "StiffnessLevel"]


class OptionEnum(str, Enum):
    """A string Enum for configuration modes that also accepts its values as strings.

    ``Kind.parse("Numpy")`` returns the member whose value matches case-insensitively, or
    raises :class:`ConfigError` listing the accepted values. Subclasses override
    :meth:`option_name` to name the option in that message.
    """

    @classmethod
    def option_name(cls) -> str:
        return cls.__name__

    @classmethod
    def parse(cls, value):  # type: ignore[no-untyped-def]
        if isinstance(value, cls):
            return value
        wanted = str(value).lower()
        for member in cls:
            if member.value.lower() == wanted:
                return member
        accepted = ", ".join(m.value for m in cls)
        raise ConfigError(f"unknown {cls.option_name()} {value!r}; accepted: {accepted}")


class StiffnessLevel(OptionEnum):
    """Discrete per-axis stiffness prior emitted by the phase plan (paper §II-C)."""

    LOW = "LOW"
    MEDIUM = "MEDIUM"
    HIGH = "HIGH"

    @classmethod
    def option_name(cls) -> str:
        return "stiffness level"


#: Default stiffness [N/m] of each prior level. The paper starts every run at MEDIUM.
DEFAULT_PRIOR_LEVELS: dict[StiffnessLevel, float] = {
    StiffnessLevel.LOW: 50.0,
    StiffnessLevel.MEDIUM: 200.0,
    StiffnessLevel.HIGH: 800.0,
}


@dataclass(frozen=True, kw_only=True)
class SceneFacts:
    """What a scene declares about itself, in closed form.

    The validator may read these (the paper reads the declared slide-joint stiffness);
    language-model prompts must never see ``declared_stiffness``.

    Attributes:
        scene: registry name, e.g. ``"spring_button"``.
        task_family: the name of a registered task family (:mod:`forte_torch.tasks`).
        objects: names of the objects present (``"button"``, ``"box"``, ``"wall"``...).
        press_axis: unit vector (world frame) along which the end effector pushes into the
            contact, e.g. ``(0, 0, -1)`` for the button.
        contact_point: world position [m] of the contact surface at rest.
        declared_stiffness: the scene's declared stiffness along ``press_axis`` [N/m], if any.
        target_depth: the task's target penetration d* [m], if any.
        force_band: the task's declared force band [N], if any (e.g. (3, 8) for the wall).
        force_budget: nominal per-axis force the OSC can exert [N] (paper: 7.5).
        object_mass: mass of the manipulated object [kg], if any.
        friction: friction coefficient of the object-wall pair, if any.
        description: one-paragraph text description for prompts (no stiffness numbers).

    Construction checks the numbers; whether ``task_family`` is registered is checked by
    :meth:`check_family` where facts enter from elsewhere (see there).
    """

    scene: str
    task_family: str
    objects: tuple[str, ...] = ()
    press_axis: tuple[float, float, float] = (0.0, 0.0, -1.0)
    contact_point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    declared_stiffness: float | None = None
    target_depth: float | None = None
    force_band: tuple[float, float] | None = None
    force_budget: float = 7.5
    object_mass: float | None = None
    friction: float | None = None
    description: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        norm = sum(c * c for c in self.press_axis) ** 0.5
        if abs(norm - 1.0) > 1e-6:
            raise ConfigError(f"press_axis must be a unit vector, got norm {norm:.6g}")
        if self.declared_stiffness is not None and not self.declared_stiffness > 0:
            raise ConfigError(f"declared_stiffness must be > 0 N/m, got {self.declared_stiffness}")
        if self.force_budget <= 0:
            raise ConfigError(f"force_budget must be > 0 N, got {self.force_budget}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SceneFacts:
        """The facts a JSON record of them (``dataclasses.asdict`` through JSON: lists for
        the tuple fields) was written from, with its family checked (:meth:`check_family`).
        Raises ``TypeError`` / :class:`ConfigError` for a record that does not rebuild."""
        kw = dict(data)
        for key in ("objects", "press_axis", "contact_point", "force_band"):
            if kw.get(key) is not None:
                kw[key] = tuple(kw[key])
        return cls(**kw).check_family()

    def check_family(self) -> SceneFacts:
        """``self``, once ``task_family`` is found to name a registered task family.

        Not part of construction: the registry's first lookup imports every built-in family
        (:mod:`forte_torch.tasks`, with the planning and simulation modules they use), and a
        core type should not pull those in each time facts are made or copied (every
        ``dataclasses.replace`` constructs again). It runs where facts come in:
        :func:`~forte_torch.sim.scenes.scene_facts` and ``make_scene`` (what a family's facts
        function returned), the plan cache's stored records and
        :class:`~forte_torch.planning.prompts.PlanContext` (facts built by hand).

        Raises:
            ConfigError: the family is not registered (the message lists the registered ones).
        """
        from forte_torch import _registry

        families = _registry.family_names()
        if self.task_family not in families:
            raise ConfigError(
                f"unknown task_family {self.task_family!r}; registered: {', '.join(families)}"
            )
        return self

    @property
    def target_force(self) -> float | None:
        """F* = k d* [N] where both are declared."""
        if self.declared_stiffness is None or self.target_depth is None:
            return None
        return self.declared_stiffness * self.target_depth
