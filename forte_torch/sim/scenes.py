"""Scene registry: the task worlds around the Panda, by name, with validated parameters.

Two entry points:

* :func:`scene_facts` is cheap. It validates the parameters and returns the declared
  :class:`~forte_torch.types.SceneFacts` (what the validator may read). It builds no MuJoCo
  model, so the planning side can call it freely.
* :func:`make_scene` also writes the MJCF: the shipped Panda (``models/panda/panda.xml``)
  merged with the scene's bodies, as one XML string. Nothing is compiled here; the
  :class:`~forte_torch.sim.plant.Plant` compiles it.

World frame: robot base at the origin, +x in front of the robot, +z up. Lengths in m,
masses in kg, stiffness in N/m, damping in N·s/m, angles in degrees.

Scenes:

``spring_button(k=200, damping=5, d_target=0.02, cap_mass=0.02)``
    A push button on the floor 0.55 m in front of the base. The cap (cylinder, radius
    0.04 m, half-height 0.02 m) rides a slide joint along +z with range [-0.06, 0] m and
    stiffness ``k``. Its top is 0.12 m above the floor at rest. The cap's mass is explicit
    (``cap_mass``; the visual stem is massless) and the spring is preloaded by its weight
    (``springref = m g / k``), so the cap rests at q = 0 for every k and pressing it by d
    takes exactly k·d.
``tilted_spring(k=200, tilt_deg=20, damping=5, d_target=0.02, cap_mass=0.02)``
    The same button with its axis tilted by ``tilt_deg`` about the world y axis (positive
    tilts the axis towards +x). In the world-aligned task frame the stiffness is
    k n nᵀ, a coupled (non-diagonal) matrix: the anisotropic case.
``foam_wall(k_eff=200, box_mass=0.573, gap=0.155, mu=0.5, force_band=(3, 8))``
    A 16 cm cube box on the floor and, ``gap`` m beyond its +y face, a compliant wall
    (plate half-extents (0.45, 0.02, 0.5)). The foam is modelled as the plate riding a
    slide joint along the wall normal with stiffness ``k_eff`` (not through solref, so the
    declared stiffness is the one the box feels; a test measures it).
``wall_lift(box_mass=0.57, mu=0.5, gap=0.155)``
    The same box and a rigid wall; the box–wall friction is set explicitly to ``mu`` through
    an MJCF ``<pair>`` (and the default pair is excluded), instead of MuJoCo's max-of-geoms
    rule that gave the authors μ = 1.0.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from forte_torch._paths import models_path
from forte_torch.exceptions import SceneError
from forte_torch.types import SceneFacts

__all__ = [
    "BOX_HALF",
    "BUTTON_BASE",
    "CAP_TOP_HEIGHT",
    "HOME_QPOS",
    "Scene",
    "available_scenes",
    "make_scene",
    "scene_facts",
]

#: Home joint configuration [rad] (REFERENCE.md): gripper pointing down.
HOME_QPOS: tuple[float, ...] = (0.0, -0.161, 0.0, -2.4446, 0.0, 2.2268, math.pi / 4)

#: World position [m] of the spring button's base (on the floor).
BUTTON_BASE: tuple[float, float, float] = (0.55, 0.0, 0.0)
#: Height [m] of the cap top above the button base, at rest.
CAP_TOP_HEIGHT = 0.12
CAP_RADIUS = 0.04
CAP_HALF_HEIGHT = 0.02
BUTTON_TRAVEL = 0.06
#: Half edge [m] of the 16 cm box.
BOX_HALF = 0.08
#: Box centre (x, y) [m] in the box scenes; the wall lies beyond its +y face.
BOX_XY: tuple[float, float] = (0.5, -0.1)
WALL_HALF: tuple[float, float, float] = (0.45, 0.02, 0.5)
GRAVITY = 9.81

_FORCE_BUDGET = 7.5  # nominal per-axis force budget [N]: kp * max_offset = 150 * 0.05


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


# --------------------------------------------------------------------------- validation


def _num(name: str, value: Any, *, lo: float | None = None, hi: float | None = None,
         lo_open: bool = True, hi_open: bool = False, what: str = "") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SceneError(f"{name} must be a number{what}, got {value!r}") from None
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


def _band(name: str, value: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise SceneError(f"{name} must be a pair (lo, hi) of forces [N], got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise SceneError(f"{name} must satisfy 0 <= lo < hi [N], got ({lo:g}, {hi:g})")
    return lo, hi


def _resolve(name: str, defaults: Mapping[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        raise SceneError(
            f"unknown parameter(s) {', '.join(unknown)} for scene {name!r}; "
            f"accepted: {', '.join(f'{k}={v!r}' for k, v in defaults.items())}"
        )
    out = dict(defaults)
    out.update(params)
    return out


def _spring_params(name: str, defaults: dict[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    p = _resolve(name, defaults, params)
    p["k"] = _num("k", p["k"], lo=0.0, what=" [N/m]")
    p["damping"] = _num("damping", p["damping"], lo=0.0, lo_open=False, what=" [N*s/m]")
    p["d_target"] = _num("d_target", p["d_target"], lo=0.0, hi=BUTTON_TRAVEL, hi_open=True,
                         what=" [m] (the button travels 0.06 m)")
    p["cap_mass"] = _num("cap_mass", p["cap_mass"], lo=0.0, hi=1.0, what=" [kg]")
    if "tilt_deg" in p:
        p["tilt_deg"] = _num("tilt_deg", p["tilt_deg"], lo=-80.0, hi=80.0, lo_open=False,
                             what=" [deg]")
    # the gravity preload must stay inside the travel: springref = m g / k
    if p["cap_mass"] * GRAVITY / p["k"] > BUTTON_TRAVEL:
        raise SceneError(
            f"k={p['k']:g} N/m is too soft for cap_mass={p['cap_mass']:g} kg: the cap's weight "
            f"alone would need more than the {BUTTON_TRAVEL} m travel; use k > "
            f"{p['cap_mass'] * GRAVITY / BUTTON_TRAVEL:.3g} N/m"
        )
    return p


def _box_params(name: str, defaults: dict[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    p = _resolve(name, defaults, params)
    p["box_mass"] = _num("box_mass", p["box_mass"], lo=0.0, hi=20.0, what=" [kg]")
    p["mu"] = _num("mu", p["mu"], lo=0.0, hi=5.0, what=" (friction coefficient)")
    p["gap"] = _num("gap", p["gap"], lo=0.0, lo_open=False, hi=0.4, what=" [m]")
    if "k_eff" in p:
        p["k_eff"] = _num("k_eff", p["k_eff"], lo=0.0, what=" [N/m]")
    if "force_band" in p:
        p["force_band"] = _band("force_band", p["force_band"])
    return p


# --------------------------------------------------------------------------- facts


def _tilt_axis(tilt_deg: float) -> tuple[float, float, float]:
    """Unit button axis (world) after tilting +z by ``tilt_deg`` about world y."""
    t = math.radians(tilt_deg)
    return (math.sin(t), 0.0, math.cos(t))


def _spring_facts(name: str, p: dict[str, Any]) -> SceneFacts:
    tilt = p.get("tilt_deg", 0.0)
    ax = _tilt_axis(tilt)
    top = tuple(b + CAP_TOP_HEIGHT * a for b, a in zip(BUTTON_BASE, ax, strict=True))
    press = tuple(-a + 0.0 for a in ax)  # + 0.0 turns -0.0 into 0.0
    if tilt == 0.0:
        geometry = "It stands upright and travels straight down, up to 6 cm."
    else:
        geometry = (
            f"Its axis is tilted {abs(tilt):g} degrees from vertical, towards "
            f"{'+x (away from the robot)' if tilt > 0 else '-x (towards the robot)'}; the cap "
            "travels along that axis, up to 6 cm."
        )
    desc = (
        "A spring-loaded push button with a cylindrical cap (radius 4 cm) stands on the floor "
        f"{BUTTON_BASE[0]:.2f} m in front of the robot base. The cap top is "
        f"{CAP_TOP_HEIGHT:.2f} m from the button base at rest. {geometry} The task is to press "
        f"the cap {p['d_target'] * 100:g} cm deep along its axis with the open gripper's "
        "fingertips and hold it there."
    )
    return SceneFacts(
        scene=name,
        task_family="spring",
        objects=("button",),
        press_axis=press,  # type: ignore[arg-type]
        contact_point=top,  # type: ignore[arg-type]
        declared_stiffness=p["k"],
        target_depth=p["d_target"],
        force_budget=_FORCE_BUDGET,
        description=desc,
        extra={"cap_mass": p["cap_mass"], "damping": p["damping"], "tilt_deg": tilt},
    )


def _box_face_point() -> tuple[float, float, float]:
    return (BOX_XY[0], BOX_XY[1] - BOX_HALF, BOX_HALF)


def _foam_facts(name: str, p: dict[str, Any]) -> SceneFacts:
    desc = (
        f"A 16 cm cube box rests on the floor in front of the robot; {p['gap'] * 100:g} cm beyond "
        "its far face (along +y) stands a wall padded with compliant foam. Push the box against "
        f"the wall and hold a wall-normal force between {p['force_band'][0]:g} and "
        f"{p['force_band'][1]:g} N."
    )
    return SceneFacts(
        scene=name,
        task_family="force_hold",
        objects=("box", "wall"),
        press_axis=(0.0, 1.0, 0.0),
        contact_point=_box_face_point(),
        declared_stiffness=p["k_eff"],
        force_band=p["force_band"],
        force_budget=_FORCE_BUDGET,
        object_mass=p["box_mass"],
        friction=p["mu"],
        description=desc,
        extra={"gap": p["gap"], "wall_normal": (0.0, -1.0, 0.0)},
    )


def _lift_facts(name: str, p: dict[str, Any]) -> SceneFacts:
    desc = (
        f"A 16 cm cube box of {p['box_mass'] * 1000:g} g rests on the floor in front of the robot; "
        f"{p['gap'] * 100:g} cm beyond its far face (along +y) stands a rigid vertical wall. "
        "Push the box against the wall and slide it upwards along the wall using friction."
    )
    return SceneFacts(
        scene=name,
        task_family="wall_lift",
        objects=("box", "wall"),
        press_axis=(0.0, 1.0, 0.0),
        contact_point=_box_face_point(),
        force_budget=_FORCE_BUDGET,
        object_mass=p["box_mass"],
        friction=p["mu"],
        description=desc,
        extra={"gap": p["gap"], "wall_normal": (0.0, -1.0, 0.0)},
    )


# --------------------------------------------------------------------------- MJCF


def _fmt(*v: float) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def _floor_xml() -> str:
    return (
        '<geom name="floor" type="plane" size="2 2 0.05" material="grid" '
        'contype="2" conaffinity="1" friction="0.5 0.005 0.0001"/>'
        '<light name="key" pos="0.4 -1.2 2.0" dir="0 0.6 -1" diffuse="0.7 0.7 0.7" castshadow="true"/>'
        '<light name="fill" pos="-0.8 0.8 2.5" dir="0.3 -0.3 -1" diffuse="0.35 0.35 0.35" castshadow="false"/>'
        '<camera name="overview" pos="1.6 -1.3 1.0" xyaxes="0.63 0.78 0 -0.3 0.24 0.92"/>'
        '<camera name="side" pos="0.55 -1.2 0.35" xyaxes="1 0 0 0 0.25 0.97"/>'
    )


def _button_xml(p: dict[str, Any]) -> str:
    tilt = math.radians(p.get("tilt_deg", 0.0))
    quat = (math.cos(tilt / 2), 0.0, math.sin(tilt / 2), 0.0)  # about world y
    m, k = p["cap_mass"], p["k"]
    axis = _tilt_axis(p.get("tilt_deg", 0.0))
    # preload so the cap rests at q = 0: gravity along the axis is -g * axis_z
    springref = m * GRAVITY * axis[2] / k
    cap_z = CAP_TOP_HEIGHT - CAP_HALF_HEIGHT
    # cylinder inertia about its centre
    r, h = CAP_RADIUS, 2 * CAP_HALF_HEIGHT
    ixx = m * (3 * r * r + h * h) / 12
    izz = m * r * r / 2
    return (
        f'<body name="button_base" pos="{_fmt(*BUTTON_BASE)}" quat="{_fmt(*quat)}">'
        '<geom name="button_housing" type="cylinder" size="0.06 0.0075" pos="0 0 0.0075" '
        'rgba="0.25 0.25 0.28 1" contype="0" conaffinity="0" mass="0"/>'
        '<geom name="button_stem" type="cylinder" size="0.012 0.045" pos="0 0 0.05" '
        'rgba="0.6 0.6 0.6 1" contype="0" conaffinity="0" mass="0"/>'
        f'<body name="button" pos="0 0 {cap_z:.9g}">'
        f'<inertial pos="0 0 0" mass="{m:.9g}" diaginertia="{_fmt(ixx, ixx, izz)}"/>'
        f'<joint name="button_slide" type="slide" axis="0 0 1" range="{-BUTTON_TRAVEL:g} 0" '
        f'limited="true" stiffness="{k:.9g}" springref="{springref:.9g}" damping="{p["damping"]:.9g}"/>'
        f'<geom name="button_cap" type="cylinder" size="{CAP_RADIUS:g} {CAP_HALF_HEIGHT:g}" '
        'rgba="0.85 0.15 0.12 1" contype="0" conaffinity="1" mass="0" friction="1 0.005 0.0001" solref="0.004 1"/>'
        '<site name="button_top" pos="0 0 0.02" size="0.004" rgba="1 1 1 1"/>'
        "</body></body>"
    )


def _box_xml(p: dict[str, Any]) -> str:
    m = p["box_mass"]
    i = m * (2 * BOX_HALF) ** 2 / 6
    return (
        f'<body name="box" pos="{_fmt(BOX_XY[0], BOX_XY[1], BOX_HALF)}">'
        '<freejoint name="box_free"/>'
        f'<inertial pos="0 0 0" mass="{m:.9g}" diaginertia="{_fmt(i, i, i)}"/>'
        f'<geom name="box_geom" type="box" size="{_fmt(BOX_HALF, BOX_HALF, BOX_HALF)}" mass="0" '
        'rgba="0.8 0.6 0.3 1" contype="2" conaffinity="3" friction="0.5 0.005 0.0001"/>'
        "</body>"
    )


def _wall_y(p: dict[str, Any]) -> float:
    """Centre y [m] of the wall plate at rest."""
    return BOX_XY[1] + BOX_HALF + p["gap"] + WALL_HALF[1]


def _wall_xml(p: dict[str, Any], *, compliant: bool) -> str:
    y = _wall_y(p)
    size = _fmt(*WALL_HALF)
    z = WALL_HALF[2] + 0.001  # 1 mm off the floor: no floor contact under the plate
    if not compliant:
        return (
            f'<body name="wall" pos="{_fmt(BOX_XY[0], y, z)}">'
            f'<geom name="wall_geom" type="box" size="{size}" rgba="0.55 0.6 0.7 1" '
            'contype="0" conaffinity="3" friction="0.5 0.005 0.0001"/></body>'
        )
    back_y = y + WALL_HALF[1] + 0.06
    return (
        f'<body name="wall_back" pos="{_fmt(BOX_XY[0], back_y, z)}">'
        f'<geom name="wall_back_geom" type="box" size="{size}" rgba="0.5 0.5 0.55 1" '
        'contype="0" conaffinity="0"/></body>'
        f'<body name="wall" pos="{_fmt(BOX_XY[0], y, z)}">'
        '<inertial pos="0 0 0" mass="0.5" diaginertia="0.05 0.05 0.05"/>'
        f'<joint name="wall_slide" type="slide" axis="0 1 0" range="0 0.05" limited="true" '
        f'stiffness="{p["k_eff"]:.9g}" damping="{2.0 * math.sqrt(p["k_eff"] * 0.5):.9g}"/>'
        f'<geom name="wall_geom" type="box" size="{size}" mass="0" rgba="0.35 0.7 0.45 1" '
        'contype="0" conaffinity="3" friction="0.5 0.005 0.0001"/></body>'
    )


def _box_wall_contact_xml(p: dict[str, Any]) -> str:
    mu = p["mu"]
    return (
        '<contact><exclude body1="box" body2="wall"/>'
        f'<pair name="box_wall" geom1="box_geom" geom2="wall_geom" condim="3" '
        f'friction="{_fmt(mu, mu, 0.005, 0.0001, 0.0001)}"/></contact>'
    )


_SCENE_ASSETS = (
    '<asset><texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" '
    'rgb2="0.7 0.7 0.68" width="256" height="256"/>'
    '<material name="grid" texture="grid" texrepeat="6 6" reflectance="0.05"/>'
    '<texture name="sky" type="skybox" builtin="gradient" rgb1="0.9 0.92 0.95" '
    'rgb2="0.6 0.65 0.7" width="256" height="256"/></asset>'
)


def _merge(name: str, world: str, extra_sections: str = "") -> str:
    """The shipped Panda MJCF with ``world`` appended to its worldbody."""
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
        else:
            root.append(el)
    return ET.tostring(root, encoding="unicode")


def _spring_xml(name: str, p: dict[str, Any]) -> str:
    return _merge(name, _floor_xml() + _button_xml(p))


def _foam_xml(name: str, p: dict[str, Any]) -> str:
    return _merge(name, _floor_xml() + _box_xml(p) + _wall_xml(p, compliant=True),
                  _box_wall_contact_xml(p))


def _lift_xml(name: str, p: dict[str, Any]) -> str:
    return _merge(name, _floor_xml() + _box_xml(p) + _wall_xml(p, compliant=False),
                  _box_wall_contact_xml(p))


# --------------------------------------------------------------------------- registry

_HAND_BODIES = ("hand", "left_finger", "right_finger")


@dataclass(frozen=True)
class _Entry:
    defaults: dict[str, Any]
    validate: Callable[[str, dict[str, Any], Mapping[str, Any]], dict[str, Any]]
    facts: Callable[[str, dict[str, Any]], SceneFacts]
    xml: Callable[[str, dict[str, Any]], str]
    object_bodies: dict[str, str]
    contact_groups: dict[str, tuple[str, ...]]
    contact_pairs: tuple[tuple[str, str], ...]


def _spring_entry(**extra_defaults: float) -> _Entry:
    """The spring-button family; the tilted button only adds ``tilt_deg``."""
    return _Entry(
        defaults={"k": 200.0, **extra_defaults, "damping": 5.0, "d_target": 0.02,
                  "cap_mass": 0.02},
        validate=_spring_params, facts=_spring_facts, xml=_spring_xml,
        object_bodies={"button": "button"},
        contact_groups={"hand": _HAND_BODIES, "button": ("button",)},
        contact_pairs=(("hand", "button"),),
    )


_REGISTRY: dict[str, _Entry] = {
    "spring_button": _spring_entry(),
    "tilted_spring": _spring_entry(tilt_deg=20.0),
    "foam_wall": _Entry(
        defaults={"k_eff": 200.0, "box_mass": 0.573, "gap": 0.155, "mu": 0.5,
                  "force_band": (3.0, 8.0)},
        validate=_box_params, facts=_foam_facts, xml=_foam_xml,
        object_bodies={"box": "box", "wall": "wall"},
        contact_groups={"hand": _HAND_BODIES, "box": ("box",), "wall": ("wall",)},
        contact_pairs=(("hand", "box"), ("box", "wall")),
    ),
    "wall_lift": _Entry(
        defaults={"box_mass": 0.57, "mu": 0.5, "gap": 0.155},
        validate=_box_params, facts=_lift_facts, xml=_lift_xml,
        object_bodies={"box": "box", "wall": "wall"},
        contact_groups={"hand": _HAND_BODIES, "box": ("box",), "wall": ("wall",)},
        contact_pairs=(("hand", "box"), ("box", "wall")),
    ),
}


def available_scenes() -> list[str]:
    """Names accepted by :func:`scene_facts` and :func:`make_scene`."""
    return sorted(_REGISTRY)


def _entry(name: str) -> _Entry:
    if not isinstance(name, str) or name not in _REGISTRY:
        raise SceneError(f"unknown scene {name!r}; available: {', '.join(available_scenes())}")
    return _REGISTRY[name]


def scene_facts(name: str, **params: Any) -> SceneFacts:
    """Validate ``params`` for scene ``name`` and return its declared facts (no MuJoCo).

    Raises:
        SceneError: unknown scene (the message lists the available ones), unknown
            parameter, or a parameter out of range (the message names it and its range).
    """
    entry = _entry(name)
    p = entry.validate(name, entry.defaults, params)
    return entry.facts(name, p)


def make_scene(name: str, **params: Any) -> Scene:
    """Validate ``params`` and build the scene: facts plus the merged MJCF string."""
    entry = _entry(name)
    p = entry.validate(name, entry.defaults, params)
    return Scene(
        name=name,
        params=p,
        facts=entry.facts(name, p),
        xml=entry.xml(name, p),
        object_bodies=dict(entry.object_bodies),
        contact_groups=dict(entry.contact_groups),
        contact_pairs=entry.contact_pairs,
    )
