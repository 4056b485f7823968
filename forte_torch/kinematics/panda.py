"""Batched forward kinematics and Jacobian of the Panda at the end-effector site, in torch.

Built from ``models/panda/panda.xml`` (the same file the plant loads) through
:func:`~forte_torch.kinematics.mjcf_chain.build_serial_chain`. Frames: the base ``link0``
coincides with the world frame (the robot stands at the origin with no mount).

Shapes: ``q`` is ``(..., 7)`` [rad]; any leading batch dims, including none.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import pytorch_kinematics as pk
import torch

from forte_torch._paths import models_path
from forte_torch._tensor import check_trailing_shape
from forte_torch.kinematics.mjcf_chain import build_serial_chain, load_mjcf

__all__ = ["PANDA_JOINTS", "PandaKinematics"]

PANDA_JOINTS: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 8))


class PandaKinematics:
    """FK and geometric Jacobian at ``ee_site``; device and dtype follow the input ``q``.

    The underlying chain is copied once per (dtype, device) seen and kept in this object.
    """

    def __init__(self, *, model_path: str | Path | None = None, ee_site: str = "ee_site",
                 root_body: str = "link0") -> None:
        path = Path(model_path) if model_path is not None else models_path("panda", "panda.xml")
        xml, assets = load_mjcf(path)
        self.model = mujoco.MjModel.from_xml_string(xml, assets=assets)
        self.ee_site = ee_site
        self._base = build_serial_chain(self.model, root_body=root_body, end_frame=ee_site)
        names = tuple(self._base.get_joint_parameter_names())
        if names != PANDA_JOINTS:
            raise ValueError(f"expected chain joints {PANDA_JOINTS}, got {names}")
        self.joint_names = names
        self._chains: dict[tuple[torch.dtype, str], pk.SerialChain] = {
            (torch.float64, "cpu"): self._base
        }

    def chain(self, dtype: torch.dtype, device: torch.device) -> pk.SerialChain:
        key = (dtype, str(device))
        if key not in self._chains:
            # build afresh: SerialChain.to() moves in place, so keep one object per key
            self._chains[key] = build_serial_chain(self.model, root_body=self._base._root.name,
                                                   end_frame=self.ee_site, dtype=dtype,
                                                   device=device)
        return self._chains[key]

    def jacobian_and_pose(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One FK pass: ``(J, pos, rot)``.

        Returns:
            J: (..., 6, 7) geometric Jacobian at the EE site, world frame; rows
                [linear velocity (m/s); angular velocity (rad/s)] per joint rate.
            pos: (..., 3) EE site position [m], world.
            rot: (..., 3, 3) EE site orientation (columns = site axes in world).
        """
        check_trailing_shape(q, (7,), "q")
        lead = q.shape[:-1]
        ch = self.chain(q.dtype, q.device)
        J, T = ch.jacobian(q.reshape(-1, 7), ret_eef_pose=True)
        return (J.reshape(*lead, 6, 7), T[:, :3, 3].reshape(*lead, 3),
                T[:, :3, :3].reshape(*lead, 3, 3))

    def fk(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """EE site pose: ``(pos (..., 3) [m], rot (..., 3, 3))`` in the world frame."""
        check_trailing_shape(q, (7,), "q")
        lead = q.shape[:-1]
        T = self.chain(q.dtype, q.device).forward_kinematics(q.reshape(-1, 7)).get_matrix()
        return T[:, :3, 3].reshape(*lead, 3), T[:, :3, :3].reshape(*lead, 3, 3)

    def jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """(..., 6, 7) geometric Jacobian at the EE site (world frame, [linear; angular])."""
        return self.jacobian_and_pose(q)[0]
