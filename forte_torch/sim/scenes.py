"""Scenes: the task worlds around the Panda, built by name from validated parameters.

Which scenes exist is decided by the task families (:mod:`forte_torch.tasks`): each family
declares its scenes as :class:`SceneSpec` entries, and the registry
(:mod:`forte_torch._registry`) maps a scene name to its family and spec. This module holds
the family-agnostic part: the :class:`Scene` the plant compiles, the spec type, parameter
checks, and the MJCF merge of the shipped Panda with a scene's bodies.

Two entry points:

* :func:`scene_facts` is cheap. It validates the parameters and returns the declared
  :class:`~forte_torch.types.SceneFacts` (what the validator may read). It builds no MuJoCo
  model, so the planning side can call it freely.
* :func:`make_scene` also writes the MJCF: the shipped Panda (``models/panda/panda.xml``)
  merged with the scene's bodies, as one XML string. Nothing is compiled here; the
  :class:`~forte_torch.sim.plant.Plant` compiles it.

World frame: robot base at the origin, +x in front of the robot, +z up. Lengths in m,
masses in kg, stiffness in N/m, damping in N·s/m, angles in degrees. The built-in scenes are
documented in their family modules (:mod:`forte_torch.tasks.spring`,
:mod:`forte_torch.tasks.force_hold`, :mod:`forte_torch.tasks.wall_lift`).
"""

from __future__ import annotations

import math
import numbers
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from forte_torch import _registry
from forte_torch._paths import models_path
from forte_torch.control.config import PAPER_KP_ROT, OSCConfig
from forte_torch.exceptions import SceneError
from forte_torch.types import SceneFacts

__all__ = [
    "GRAVITY",
    "HAND_BODIES",
    "HOME_QPOS",
    "NOMINAL_FORCE_BUDGET",
    "ParamRange",
    "Region",
    "RegionAxis",
    "Scene",
    "SceneSpec",
    "available_scenes",
    "band_param",
    "check_params",
    "floor_xml",
    "fmt",
    "make_scene",
    "merge_robot_xml",
    "num_param",
    "resolve_params",
    "scene_facts",
    "scene_ranges",
    "scene_region",
]

#: Home joint configuration [rad] (REFERENCE.md): gripper pointing down.
HOME_QPOS: tuple[float, ...] = (0.0, -0.161, 0.0, -2.4446, 0.0, 2.2268, math.pi / 4)
GRAVITY = 9.81
#: The paper's nominal per-axis force budget [N]: kp * max_offset = 150 * 0.05.
NOMINAL_FORCE_BUDGET = OSCConfig().nominal_force_budget
#: Bodies of the hand (the contact group ``"hand"`` of every scene).
HAND_BODIES: tuple[str, ...] = ("hand", "left_finger", "right_finger")


@dataclass(frozen=True, kw_only=True)
class Scene:
    """A scene ready for the plant.

    Attributes:
        name: registry name.
        params: the resolved parameters (defaults filled in).
        facts: the declared :class:`SceneFacts`.
        xml: the full MJCF (robot + scene) as a string; compile with
            ``mujoco.MjModel.from_xml_string(scene.xml)``.
        ee_site: name of the end-effector site (fingertip centre).
        home_qpos: (7,) arm joint configuration [rad] the plant resets to.
        object_bodies: label -> MuJoCo body name of each object whose pose is sensed.
        contact_groups: label -> tuple of body names, used to report ground-truth
            contact forces between groups (``"hand"`` is always present).
        contact_pairs: (label_a, label_b) group pairs whose contact force is logged as
            ground truth, e.g. ``("hand", "button")``.
        kp_rot: the OSC's rotational gain [1/s^2] the scene runs with where the plant's
            ``osc.kp_rot`` is None (its default).
    """

    name: str
    params: Mapping[str, Any]
    facts: SceneFacts
    xml: str
    ee_site: str = "ee_site"
    home_qpos: tuple[float, ...] = HOME_QPOS
    object_bodies: Mapping[str, str] = field(default_factory=dict)
    contact_groups: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    contact_pairs: tuple[tuple[str, str], ...] = ()
    kp_rot: float = PAPER_KP_ROT


# --------------------------------------------------------------------------- validation


def num_param(name: str, value: Any, *, lo: float | None = None, hi: float | None = None,
         lo_open: bool = True, hi_open: bool = False, what: str = "") -> float:
    """``value`` as a float when it is a real number (not a boolean, not a string) in the
    range; else a :class:`SceneError` naming the parameter and the range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise SceneError(f"{name} must be a number{what}, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise SceneError(f"{name} must be finite{what}, got {v}")
    lo_ok = lo is None or (v > lo if lo_open else v >= lo)
    hi_ok = hi is None or (v < hi if hi_open else v <= hi)
    if not (lo_ok and hi_ok):
        left = "(" if lo_open else "["
        right = ")" if hi_open or hi is None else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        rng = f"{left}{lo_s}, {hi_s}{right}"
        raise SceneError(f"{name} must lie in {rng}{what}, got {v:g}")
    return v


def band_param(name: str, value: Any, *, top: float = 100.0) -> tuple[float, float]:
    """A force band ``(lo, hi)`` [N] with ``0 <= lo < hi <= top`` (default: the plan
    schema's 100 N force bound, which no plan's band can exceed)."""
    try:
        pair = list(value)
    except TypeError:
        pair = []
    if len(pair) != 2 or any(isinstance(v, bool) or not isinstance(v, numbers.Real) for v in pair):
        raise SceneError(f"{name} must be a pair (lo, hi) of forces [N], got {value!r}")
    lo, hi = (float(v) for v in pair)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi <= top):
        raise SceneError(f"{name} must satisfy 0 <= lo < hi <= {top:g} [N], got ({lo:g}, {hi:g})")
    return lo, hi


@dataclass(frozen=True)
class ParamRange:
    """The one range a scene parameter accepts: a number in ``[lo, hi]`` (either end open,
    or None: unbounded), or with ``band=True`` a force band ``(lo, hi)`` with
    ``0 <= lo < hi <= hi`` [N]. ``unit`` and ``note`` go into the error message.

    Every scene parameter a family declares has one (:attr:`SceneSpec.ranges`), and
    :func:`check_params` applies them before the family's own checks of how parameters fit
    together (a band the foam's travel reaches, a k the plant integrates stably)."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""
    note: str = ""
    band: bool = False

    def check(self, name: str, value: Any) -> Any:
        """``value`` as a float (a band: a pair of floats) when it is in range; else a
        one-line :class:`SceneError` naming the parameter and the range."""
        if self.band:
            return band_param(name, value, top=self.hi if self.hi is not None else 100.0)
        what = f" [{self.unit}]" if self.unit else ""
        if self.note:
            what += f" ({self.note})"
        return num_param(name, value, lo=self.lo, hi=self.hi, lo_open=self.lo_open,
                         hi_open=self.hi_open, what=what)

    def __str__(self) -> str:
        if self.band:
            return f"a band 0 <= lo < hi <= {self.hi if self.hi is not None else 100.0:g} N"
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{left}{lo}, {hi}{right}" + (f" {self.unit}" if self.unit else "")


@dataclass(frozen=True)
class RegionAxis:
    """One axis of a family's declared region: ``lo`` to ``hi``, drawn uniformly in the
    value (``log=False``) or in its logarithm (stiffnesses)."""

    lo: float
    hi: float
    log: bool = False
    unit: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo <= self.hi):
            raise SceneError(f"a region axis needs finite lo <= hi, got [{self.lo!r}, {self.hi!r}]")
        if self.log and self.lo <= 0:
            raise SceneError(f"a log-uniform region axis needs lo > 0, got {self.lo!r}")

    def draw(self, u: float) -> float:
        """The value at ``u`` in [0, 1] along the axis (log-uniform where ``log``)."""
        if self.log:
            return math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        return self.lo + u * (self.hi - self.lo)

    def __str__(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.lo:g}-{self.hi:g}{unit}" + (" (log-uniform)" if self.log else "")


@dataclass(frozen=True)
class Region:
    """The scene parameters a family claims to serve, zero-shot: a box of :class:`RegionAxis`
    (each axis a scene parameter, or a name ``params`` maps to scene parameters) from which
    points are drawn (``experiments/region_sweep.py``). Every point drawn is either served
    (the run succeeds, or its failure is the controller's) or refused before motion by the
    family's feasibility check, with the force needed and the force available.

    Attributes:
        axes: axis name -> :class:`RegionAxis`.
        params: ``(axis values) -> scene parameters`` (None: the axes are scene parameters),
            e.g. a band's lower edge and width -> ``force_band``.
        note: what the region says in words (the issue or source it comes from).
    """

    axes: Mapping[str, RegionAxis]
    params: Callable[[Mapping[str, float]], dict[str, Any]] | None = None
    note: str = ""

    def point(self, u: Mapping[str, float]) -> dict[str, Any]:
        """The scene parameters at ``u`` (axis name -> a number in [0, 1]), each axis value
        rounded to 4 significant digits (a point is then the same on any machine, and its
        run name short)."""
        values = {name: float(f"{axis.draw(float(u[name])):.4g}") for name, axis in self.axes.items()}
        return dict(self.params(values)) if self.params is not None else values

    def draw(self, rng: Any) -> dict[str, Any]:
        """One point drawn with ``rng`` (a :class:`random.Random`): each axis uniform in
        [0, 1], in the order of :attr:`axes`."""
        return self.point({name: rng.random() for name in self.axes})

    def __str__(self) -> str:
        return ", ".join(f"{name} {axis}" for name, axis in self.axes.items())


def resolve_params(name: str, defaults: Mapping[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        raise SceneError(
            f"unknown parameter(s) {', '.join(unknown)} for scene {name!r}; "
            f"accepted: {', '.join(f'{k}={v!r}' for k, v in defaults.items())}"
        )
    out = dict(defaults)
    out.update(params)
    return out


# --------------------------------------------------------------------------- MJCF


def fmt(*v: float) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def floor_xml() -> str:
    return (
        '<geom name="floor" type="plane" size="2 2 0.05" material="grid" '
        'contype="2" conaffinity="1" friction="0.5 0.005 0.0001"/>'
        '<light name="key" pos="0.4 -1.2 2.0" dir="0 0.6 -1" diffuse="0.7 0.7 0.7" castshadow="true"/>'
        '<light name="fill" pos="-0.8 0.8 2.5" dir="0.3 -0.3 -1" diffuse="0.35 0.35 0.35" castshadow="false"/>'
        '<camera name="overview" pos="1.6 -1.3 1.0" xyaxes="0.63 0.78 0 -0.3 0.24 0.92"/>'
        '<camera name="side" pos="0.55 -1.2 0.35" xyaxes="1 0 0 0 0.25 0.97"/>'
    )


_SCENE_ASSETS = (
    '<asset><texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" '
    'rgb2="0.7 0.7 0.68" width="256" height="256"/>'
    '<material name="grid" texture="grid" texrepeat="6 6" reflectance="0.05"/>'
    '<texture name="sky" type="skybox" builtin="gradient" rgb1="0.9 0.92 0.95" '
    'rgb2="0.6 0.65 0.7" width="256" height="256"/></asset>'
)


def merge_robot_xml(name: str, world: str, extra_sections: str = "") -> str:
    """The shipped Panda MJCF with ``world`` appended to its worldbody.

    ``extra_sections`` holds top-level MJCF elements: ``<asset>`` and ``<contact>`` children
    join the robot file's, an ``<option>`` sets attributes of the robot file's option, and
    anything else is appended.
    """
    root = ET.parse(models_path("panda", "panda.xml")).getroot()
    root.set("model", f"forte_{name}")
    worldbody = root.find("worldbody")
    if worldbody is None:  # pragma: no cover - guards a broken model file
        raise SceneError("models/panda/panda.xml has no <worldbody>")
    for el in ET.fromstring(f"<w>{world}</w>"):
        worldbody.append(el)
    for el in ET.fromstring(f"<w>{_SCENE_ASSETS}{extra_sections}</w>"):
        existing = root.find(el.tag)
        if existing is not None and el.tag in ("asset", "contact"):
            existing.extend(list(el))
        elif existing is not None and el.tag == "option":
            # a scene's solver settings refine the robot file's <option> (one per model)
            for key, value in el.attrib.items():
                existing.set(key, value)
        else:
            root.append(el)
    return ET.tostring(root, encoding="unicode")


# --------------------------------------------------------------------------- specs and lookup


@dataclass(frozen=True)
class SceneSpec:
    """How a family builds one scene.

    Attributes:
        defaults: parameter name -> default value (the accepted parameters).
        validate: ``(scene name, defaults, params) -> resolved params``; raises SceneError.
        facts: ``(scene name, resolved params) -> SceneFacts``.
        xml: ``(scene name, resolved params) -> MJCF string`` (see :func:`merge_robot_xml`).
        object_bodies: label -> MuJoCo body name of each object whose pose is sensed.
        contact_groups: label -> body names, for ground-truth contact forces.
        contact_pairs: group pairs whose contact force is logged as ground truth.
        home_qpos: (7,) arm configuration [rad] the plant resets to.
        kp_rot: the OSC's rotational gain [1/s^2] of the scene (:attr:`Scene.kp_rot`).
        ranges: parameter name -> the :class:`ParamRange` it accepts, checked by
            :func:`check_params` before ``validate`` runs (which then checks only how the
            parameters fit together). Every parameter in ``defaults`` should have one.
        region: the parameters the family claims to serve (:class:`Region`; None: none
            declared). It lies inside ``ranges``.
    """

    defaults: dict[str, Any]
    validate: Callable[[str, dict[str, Any], Mapping[str, Any]], dict[str, Any]]
    facts: Callable[[str, dict[str, Any]], SceneFacts]
    xml: Callable[[str, dict[str, Any]], str]
    object_bodies: dict[str, str] = field(default_factory=dict)
    contact_groups: dict[str, tuple[str, ...]] = field(default_factory=dict)
    contact_pairs: tuple[tuple[str, str], ...] = ()
    home_qpos: tuple[float, ...] = HOME_QPOS
    kp_rot: float = PAPER_KP_ROT
    ranges: Mapping[str, ParamRange] = field(default_factory=dict)
    region: Region | None = None


def check_params(name: str, spec: SceneSpec, params: Mapping[str, Any]) -> dict[str, Any]:
    """The one place scene parameters are checked: unknown names refused, defaults filled
    in, each parameter against its :class:`ParamRange`, then the family's ``validate`` (how
    they fit together). Raises a one-line :class:`SceneError` (or
    :class:`~forte_torch.exceptions.SceneRefusal`)."""
    p = resolve_params(name, spec.defaults, params)
    for key, rng in spec.ranges.items():
        if key in p:
            p[key] = rng.check(key, p[key])
    return spec.validate(name, spec.defaults, p)


def scene_region(name: str) -> Region | None:
    """The region scene ``name``'s family claims to serve (:attr:`SceneSpec.region`)."""
    _, spec = _registry.scene_entry(name)
    return spec.region


def scene_ranges(name: str) -> dict[str, ParamRange]:
    """Parameter name -> the range scene ``name`` accepts (:attr:`SceneSpec.ranges`)."""
    _, spec = _registry.scene_entry(name)
    return dict(spec.ranges)


def available_scenes() -> list[str]:
    """Names accepted by :func:`scene_facts` and :func:`make_scene` (every registered family's)."""
    return _registry.scene_names()


def scene_facts(name: str, **params: Any) -> SceneFacts:
    """Validate ``params`` for scene ``name`` and return its declared facts (no MuJoCo).

    Raises:
        SceneError: unknown scene (the message lists the available ones), unknown
            parameter, or a parameter out of range (the message names it and its range).
    """
    _, spec = _registry.scene_entry(name)
    p = check_params(name, spec, params)
    return spec.facts(name, p).check_family()


def make_scene(name: str, **params: Any) -> Scene:
    """Validate ``params`` and build the scene: facts plus the merged MJCF string."""
    _, spec = _registry.scene_entry(name)
    p = check_params(name, spec, params)
    return Scene(
        name=name,
        params=p,
        facts=spec.facts(name, p).check_family(),
        xml=spec.xml(name, p),
        object_bodies=dict(spec.object_bodies),
        contact_groups=dict(spec.contact_groups),
        contact_pairs=spec.contact_pairs,
        home_qpos=tuple(spec.home_qpos),
        kp_rot=float(spec.kp_rot),
    )
