"""Panda kinematics in torch (pytorch-kinematics), built from the shipped MJCF."""

from forte_torch.kinematics.mjcf_chain import build_serial_chain, load_mjcf, pk_joint_type
from forte_torch.kinematics.panda import PANDA_JOINTS, PandaKinematics

__all__ = ["PANDA_JOINTS", "PandaKinematics", "build_serial_chain", "load_mjcf", "pk_joint_type"]
