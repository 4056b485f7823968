"""Contact geometry: which face a phase touches, its inward normal, the contact point and
the goal the cost tracks, and the eq. (3) cost numbers of a phase.

Point targets (a phase without a contact set, the paper's scheme): the face a phase names
(``contact.face_axis``/``sign``) is rotated by the manipulated object's orientation sensed at
the start. The face point is the scene's declared contact point for the press face, else
the object centre moved out along the face normal by the declared point's distance from the
centre. The goal is the face point moved back by ``standoff_m`` along ``-n`` and by
``vertical_offset_m`` along world z. With ``contact_set`` on, the contact point is the
point of the face plane under the end effector, so that sliding along a flat face is not
read as penetration.

Contact sets (a phase whose contact carries a :class:`~forte_torch.planning.schema.ContactSet`,
with ``contact_set`` on): the face is placed every step by the object's *current* sensed
pose (:meth:`FaceGeometry.update`). Its rectangle spans ``range_u`` x ``range_v`` of the
half-extents along the face's in-plane axes; the tracking goal is the face centre moved
back by the standoff. The penetration of the pressed face is measured from the declared
reaction surface (``SceneFacts.contact_point``: for the box, where its near face is when it
touches the wall at rest), so Sigma_hat identifies what the hand feels through the body;
other faces measure it from the face itself. With ``contact_set`` off, a phase with a set
gets the paper's point target: the centre of its range on the face as placed at the start,
fixed there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from forte_torch.control.cost import BodyParams, CostParams
from forte_torch.planning.schema import Phase, PhasePlan, ProximityTrigger
from forte_torch.types import SceneFacts

__all__ = ["Face", "FaceGeometry", "phase_cost_params", "quat_to_rot"]

_AXES = {"x": 0, "y": 1, "z": 2}


def quat_to_rot(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrix (3, 3) float64 of a unit quaternion (w, x, y, z) (normalised here)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return torch.tensor([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ], dtype=torch.float64)


@dataclass(frozen=True)
class Face:
    """Where a phase's contact is.

    Attributes:
        normal: (3,) unit normal into the face (world).
        point: (3,) a point of the surface the penetration is measured from [m] (with a
            contact set on the pressed face: the declared reaction surface, e.g. where the
            box's face is when it touches the wall at rest).
        goal: (3,) the tracking goal [m]: the point target, or the reference centre of the
            contact set's rectangle.
        axes: (2, 3) the contact set's in-plane axes t_u, t_v (None: a point target).
        range_lo, range_hi: (2,) the rectangle's extent along t_u, t_v relative to ``goal`` [m].
        cone_tan: tangent of the push cone's half-angle (0: no cone).
        surface: (3,) the centre of the face as it is now [m] (proximity is measured to the
            rectangle on this plane); None for a point target (``point`` is used).
        mode: the contact set's mode (``press``, ``squeeze``, ``edge_push``), or None.
    """

    normal: torch.Tensor
    point: torch.Tensor
    goal: torch.Tensor
    axes: torch.Tensor | None = None
    range_lo: torch.Tensor | None = None
    range_hi: torch.Tensor | None = None
    cone_tan: float = 0.0
    surface: torch.Tensor | None = None
    mode: str | None = None

    @property
    def is_set(self) -> bool:
        return self.axes is not None


class FaceGeometry:
    """Face geometry from the declared contact point and the manipulated object's pose.

    Args:
        facts: the scene's facts (declared contact point and press axis; the object's
            half-extents in ``facts.extra["half_extents"]`` where a family declares them).
        obj_pos, obj_rot: the manipulated object's sensed position (3,) and rotation (3, 3)
            at the start (None: no object pose; every face uses the declared point).
        contact_set: honour the plans' contact sets (True) or use the paper's point
            target (False); see the module docstring.
        tool_offset: how far the hand's leading point is past the EE site along the press
            direction [m] (:func:`forte_torch.sim.reach.hand_support`); the goal and the
            surface are moved back by it, so that they are where the EE site must be.
        label: the manipulated object's label (its half-extents key).
        face_radius: how far [m] from the pressed face's centre, in the face's plane, the
            EE site may be and still be over the face (:meth:`on_face`); None: not judged
            (every position counts as over the face).
    """

    def __init__(self, facts: SceneFacts, obj_pos: torch.Tensor | None,
                 obj_rot: torch.Tensor | None, *, contact_set: bool = True,
                 tool_offset: float = 0.0, label: str | None = None,
                 face_radius: float | None = None) -> None:
        self.facts = facts
        self.face_radius = None if face_radius is None else float(face_radius)
        self.contact_set = contact_set
        self.rot = obj_rot if obj_rot is not None else torch.eye(3, dtype=torch.float64)
        self.point = torch.tensor(facts.contact_point, dtype=torch.float64)
        self.press = torch.tensor(facts.press_axis, dtype=torch.float64)
        self.center = obj_pos
        self.reach = float((self.point - obj_pos).norm()) if obj_pos is not None else 0.0
        self.tool_offset = float(tool_offset)
        half = (facts.extra or {}).get("half_extents", {}).get(label) if label else None
        self.half = torch.tensor(half, dtype=torch.float64) if half is not None else None
        self.now_pos, self.now_rot = obj_pos, self.rot
        self._cache: dict[tuple, Face] = {}

    def update(self, obj_pos: torch.Tensor | None, obj_rot: torch.Tensor | None) -> None:
        """The object's pose sensed this step (contact sets move with it)."""
        if obj_pos is not None and bool(torch.isfinite(obj_pos).all()):
            self.now_pos = obj_pos
        if obj_rot is not None and bool(torch.isfinite(obj_rot).all()):
            self.now_rot = obj_rot

    def of(self, phase: Phase) -> Face:
        """The face the phase names: its contact set at the current pose, or the point target
        (cached per contact strategy; placed by the pose at the start)."""
        c = phase.contact
        cs = c.contact_set
        if cs is not None and self.half is not None and self.center is not None:
            if self.contact_set:
                return self._set_face(phase)
            key = ("point", c.face_axis, c.sign, c.standoff_m, c.vertical_offset_m,
                   tuple(cs.range_u), tuple(cs.range_v))
            if key not in self._cache:
                self._cache[key] = self._point_of_set(phase)
            return self._cache[key]
        key = (c.face_axis, c.sign, c.standoff_m, c.vertical_offset_m)
        if key in self._cache:
            return self._cache[key]
        s = 1.0 if c.sign == "+" else -1.0
        outward = s * self.rot[:, _AXES[c.face_axis]]                     # (3,) world
        normal = -outward / outward.norm()
        if float(normal @ self.press) > 1.0 - 1e-6 or self.center is None:
            point = self.point
        else:
            point = self.center + self.reach * outward
        goal = point - c.standoff_m * normal
        goal = goal + torch.tensor([0.0, 0.0, c.vertical_offset_m], dtype=torch.float64)
        face = Face(normal=normal, point=point, goal=goal)
        self._cache[key] = face
        return face

    def _frame(self, phase: Phase, pos: torch.Tensor, rot: torch.Tensor):
        """(inward normal, face centre, in-plane axes (2, 3), in-plane half-extents (2,))."""
        c = phase.contact
        ax = _AXES[c.face_axis]
        s = 1.0 if c.sign == "+" else -1.0
        outward = s * rot[:, ax]
        normal = -outward / outward.norm()
        assert self.half is not None
        centre = pos + float(self.half[ax]) * outward
        others = [i for i in range(3) if i != ax]
        axes = torch.stack([rot[:, i] for i in others])
        return normal, centre, axes, self.half[others]

    def _point_of_set(self, phase: Phase) -> Face:
        """The paper's point target for a phase with a contact set: the centre of the set's
        range on the face as placed at the start, fixed there (and the penetration measured
        from it)."""
        c, cs = phase.contact, phase.contact.contact_set
        assert cs is not None and self.center is not None
        normal, centre, axes, half = self._frame(phase, self.center, self.rot)
        mid = torch.tensor([0.5 * (cs.range_u[0] + cs.range_u[1]),
                            0.5 * (cs.range_v[0] + cs.range_v[1])], dtype=torch.float64) * half
        point = centre + mid @ axes - self.tool_offset * normal
        goal = point - c.standoff_m * normal + torch.tensor([0.0, 0.0, c.vertical_offset_m],
                                                             dtype=torch.float64)
        return Face(normal=normal, point=point, goal=goal)

    def _set_face(self, phase: Phase) -> Face:
        """The contact set at the object's current sensed pose."""
        c, cs = phase.contact, phase.contact.contact_set
        assert cs is not None and self.now_pos is not None
        normal, centre, axes, half = self._frame(phase, self.now_pos, self.now_rot)
        shift = self.tool_offset * normal
        surface = centre - shift
        if float(normal @ self.press) > _PRESS_COS:
            point = self.point - shift   # the declared reaction surface of the pressed face
        else:
            point = surface
        goal = surface - c.standoff_m * normal + torch.tensor([0.0, 0.0, c.vertical_offset_m],
                                                              dtype=torch.float64)
        # an unvalidated plan may write a range backwards: the rectangle is the same
        ru, rv = sorted(cs.range_u), sorted(cs.range_v)
        lo = torch.tensor([ru[0], rv[0]], dtype=torch.float64) * half
        hi = torch.tensor([ru[1], rv[1]], dtype=torch.float64) * half
        return Face(normal=normal, point=point, goal=goal, axes=axes, range_lo=lo, range_hi=hi,
                    cone_tan=math.tan(math.radians(cs.cone_deg)), surface=surface, mode=cs.mode)

    def contact_point(self, face: Face, x_ee: torch.Tensor) -> torch.Tensor:
        """The contact point x_c (3,) [m]: the face point, or with the contact set on the
        point of the face plane under the EE (so delta = x_ee - x_c lies along the normal)."""
        if not self.contact_set:
            return face.point
        n = face.normal
        e = x_ee - face.point
        return face.point + (e - (n @ e) * n)

    def face_offset(self, face: Face, x_ee: torch.Tensor) -> float:
        """The EE site's distance [m] from the face's centre line: the part of
        ``x_ee - face.point`` in the face's plane."""
        e = x_ee.to(torch.float64) - face.point
        n = face.normal
        return float((e - (n @ e) * n).norm())

    def on_face(self, face: Face, x_ee: torch.Tensor) -> bool:
        """Whether the EE site is over the face: within ``face_radius`` of its centre line
        (True where the family declares no radius). Off the face, a reading along the
        face's normal is not the face's stiffness (the hand presses its rim, or the floor
        beside it), so the estimator's gate stays shut."""
        if self.face_radius is None:
            return True
        return self.face_offset(face, x_ee) <= self.face_radius

    def rectangle_distance(self, face: Face, x_ee: torch.Tensor) -> float:
        """Distance [m] from the EE to the contact set's rectangle on the face as it is now
        (to ``face.point`` for a point target)."""
        if not face.is_set or face.surface is None:
            return float((x_ee - face.point).norm())
        assert face.axes is not None and face.range_lo is not None and face.range_hi is not None
        e = x_ee - face.surface
        a = face.axes @ e
        inside = torch.minimum(torch.maximum(a, face.range_lo), face.range_hi)
        return float((e - inside @ face.axes).norm())

    def proximity_distance(self, plan: PhasePlan, idx: int, x_ee: torch.Tensor, face: Face) -> float:
        """EE distance to the target of the next phase's proximity trigger (inf if that
        target is not in the scene), else to the active face (its rectangle with a set) [m]."""
        if idx + 1 < len(plan.phases):
            trig = plan.phases[idx + 1].trigger
            if isinstance(trig, ProximityTrigger) and trig.target not in self.facts.objects:
                return math.inf
        return self.rectangle_distance(face, x_ee)


#: A face whose normal is within about 25 degrees of the press axis is the pressed face.
_PRESS_COS = math.cos(math.radians(25.0))


def phase_cost_params(phase: Phase, face: Face, margin: float, dtype: torch.dtype, *,
                      stick: float = 0.0, cone_mean: bool = False,
                      body: BodyParams | None = None) -> CostParams:
    """The eq. (3) numbers of a phase: its weights, its band shrunk by ``margin`` of its width
    at each end, the face normal and the goal; with a contact set, its rectangle, its push
    cone (weighted like the force-upper-bound term, ``rho``) and how the face holds the hand
    along its plane (``stick``, :attr:`CostParams.face_stick`) and whether the cone judges the
    push held over the horizon (``cone_mean``, :attr:`CostParams.cone_mean`); ``body``: the
    manipulated body and its motion goal for the object model (:attr:`CostParams.body`,
    only on a contact set)."""
    lo, hi = sorted((phase.f_min, phase.f_max))
    width = hi - lo
    extra = {}
    if face.is_set:
        extra = dict(face_axes=face.axes, range_lo=face.range_lo, range_hi=face.range_hi,
                     cone_tan=face.cone_tan,
                     cone_weight=float(phase.rho) if face.cone_tan > 0 else 0.0, face_stick=stick,
                     cone_mean=1.0 if cone_mean else 0.0, body=body)
    return CostParams.create(
        q=[float(v) for v in phase.Q], lambda_e=float(phase.lambda_E), rho=float(phase.rho),
        gamma=float(phase.gamma), f_min=lo + margin * width, f_max=hi - margin * width,
        normal=face.normal, goal=face.goal, dtype=dtype, **extra)
