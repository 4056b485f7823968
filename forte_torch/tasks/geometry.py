"""Contact geometry: which face a phase touches, its inward normal, the contact point and
the goal the cost tracks, and the eq. (3) cost numbers of a phase.

The face a phase names (``contact.face_axis``/``sign``) is rotated by the manipulated
object's orientation sensed at the start. The face point is the scene's declared contact
point for the press face, else the object centre moved out along the face normal by the
declared point's distance from the centre. The goal is the face point moved back by
``standoff_m`` along ``-n`` and by ``vertical_offset_m`` along world z. With the contact set
on, the contact point is the point of the face plane under the end effector, so that
sliding along a flat face is not read as penetration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from forte_torch.control.cost import CostParams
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
    """Where a phase's contact is: unit normal into the face, the face point and the goal [m]."""

    normal: torch.Tensor   # (3,) world, pointing into the body
    point: torch.Tensor    # (3,) [m]
    goal: torch.Tensor     # (3,) [m]


class FaceGeometry:
    """Face geometry from the declared contact point and the object pose sensed at start.

    Args:
        facts: the scene's facts (declared contact point and press axis).
        obj_pos, obj_rot: the manipulated object's sensed position (3,) and rotation (3, 3)
            at the start (None: no object pose; every face uses the declared point).
        contact_set: see :meth:`contact_point`.
    """

    def __init__(self, facts: SceneFacts, obj_pos: torch.Tensor | None,
                 obj_rot: torch.Tensor | None, *, contact_set: bool = True) -> None:
        self.facts = facts
        self.contact_set = contact_set
        self.rot = obj_rot if obj_rot is not None else torch.eye(3, dtype=torch.float64)
        self.point = torch.tensor(facts.contact_point, dtype=torch.float64)
        self.press = torch.tensor(facts.press_axis, dtype=torch.float64)
        self.center = obj_pos
        self.reach = float((self.point - obj_pos).norm()) if obj_pos is not None else 0.0
        self._cache: dict[tuple, Face] = {}

    def of(self, phase: Phase) -> Face:
        """The face the phase names (cached per contact strategy)."""
        c = phase.contact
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

    def contact_point(self, face: Face, x_ee: torch.Tensor) -> torch.Tensor:
        """The contact point x_c (3,) [m]: the face point, or with the contact set the point
        of the face plane under the EE (so delta = x_ee - x_c lies along the normal)."""
        if not self.contact_set:
            return face.point
        n = face.normal
        e = x_ee - face.point
        return face.point + (e - (n @ e) * n)

    def proximity_distance(self, plan: PhasePlan, idx: int, x_ee: torch.Tensor, face: Face) -> float:
        """EE distance to the target of the next phase's proximity trigger (inf if that
        target is not in the scene), else to the active face point [m]."""
        if idx + 1 < len(plan.phases):
            trig = plan.phases[idx + 1].trigger
            if isinstance(trig, ProximityTrigger) and trig.target not in self.facts.objects:
                return math.inf
        return float((x_ee - face.point).norm())


def phase_cost_params(phase: Phase, face: Face, margin: float, dtype: torch.dtype) -> CostParams:
    """The eq. (3) numbers of a phase: its weights, its band shrunk by ``margin`` of its width
    at each end, the face normal and the goal."""
    lo, hi = sorted((phase.f_min, phase.f_max))
    width = hi - lo
    return CostParams.create(
        q=[float(v) for v in phase.Q], lambda_e=float(phase.lambda_E), rho=float(phase.rho),
        gamma=float(phase.gamma), f_min=lo + margin * width, f_max=hi - margin * width,
        normal=face.normal, goal=face.goal, dtype=dtype)
