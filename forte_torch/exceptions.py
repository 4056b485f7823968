"""One exception hierarchy for forte_torch.

Every error that forte_torch raises on purpose derives from :class:`ForteError`, so a sweep
can catch exactly the failures the toolkit knows about and let real bugs surface.
Subclasses that describe bad input also derive from :class:`ValueError` (or
:class:`ImportError` for a missing optional dependency), so generic handlers keep working.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "EstimatorError",
    "ForteError",
    "Interrupted",
    "MissingDependencyError",
    "NotSPDError",
    "PlanError",
    "PlanParseError",
    "PlannerError",
    "PlannerTimeoutError",
    "PlantError",
    "SceneError",
    "SceneRefusal",
    "ShapeError",
    "SummaryError",
]


def did_you_mean(value: object, choices: list[str] | tuple[str, ...], *, prefix: str = "") -> str:
    """`` (did you mean 'x'?)`` for the choice nearest to ``value`` (``prefix`` is put
    before it, e.g. a section path), or ``""`` when none is close."""
    import difflib

    close = difflib.get_close_matches(str(value), list(choices), n=1)
    return f" (did you mean {prefix + close[0]!r}?)" if close else ""


class ForteError(Exception):
    """Base class of every error raised by forte_torch."""


class ConfigError(ForteError, ValueError):
    """A configuration value is out of range or of the wrong kind."""


class SummaryError(ForteError, ValueError):
    """A run's ``summary.json`` does not hold a valid summary (unreadable, not JSON, or a
    field of the wrong type); the message names the field and what it accepts."""


class ShapeError(ForteError, ValueError):
    """A tensor has the wrong shape; the message names the expected one."""


class NotSPDError(ForteError, ValueError):
    """A matrix that must be symmetric positive definite is not."""


class EstimatorError(ForteError):
    """A stiffness estimator was misused (e.g. wrong batch, wrong dtype)."""


class SceneError(ForteError, ValueError):
    """Unknown scene, or scene parameters out of range."""


class SceneRefusal(SceneError, ConfigError):
    """Well-formed scene parameters that the scene, or the robot at its pose, cannot serve
    (a foam too soft to reach its band, a spring too stiff for the arm's push): a limit of
    the task, which a sweep records as a refused grid point rather than a crash.

    Attributes:
        required_n, available_n: the force the point needs and the force the limit allows
            [N] (``inf`` for a need no force meets; None where the refusal is not about a
            force).
        limit: which limit refuses it, in a few words (``"the foam's travel"``).
    """

    def __init__(self, message: str, *, required_n: float | None = None,
                 available_n: float | None = None, limit: str | None = None) -> None:
        super().__init__(message)
        self.required_n = required_n
        self.available_n = available_n
        self.limit = limit


class PlantError(ForteError):
    """The physics simulation blew up (NaN state, huge accelerations, MuJoCo warnings).

    Attributes:
        step: the physics step index at which the failure was detected, if known.
        state: a small dict describing the state at failure (q, dq, warnings), if known.
    """

    def __init__(self, message: str, *, step: int | None = None, state: dict | None = None):
        super().__init__(message)
        self.step = step
        self.state = state or {}


class PlanError(ForteError, ValueError):
    """A phase plan is invalid and could not be repaired."""


class PlanParseError(PlanError):
    """Raw model text could not be parsed into a phase plan."""


class PlannerError(ForteError):
    """A planner failed (model raised, unknown planner name, ...)."""


class PlannerTimeoutError(PlannerError):
    """A planner ran past its time limit."""


class MissingDependencyError(ForteError, ImportError):
    """An optional dependency is not installed; the message gives the install command."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped a command of forte_torch; the message says what had finished and how
    to go on (``forte sweep CONFIG`` resumes a sweep). It is a :class:`KeyboardInterrupt`,
    not a :class:`ForteError`, so that no handler of errors catches it by accident.

    Attributes:
        finished, total: runs (or plans) finished out of those asked for, where counted.
    """

    def __init__(self, message: str = "", *, finished: int | None = None,
                 total: int | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.finished = finished
        self.total = total
