"""Build a pytorch-kinematics chain from an MJCF model, on any MuJoCo version we support.

Why this module exists (pytorch_kinematics 0.10 with MuJoCo >= 3.12, e.g. 4.0):

1. ``pytorch_kinematics.mjcf.JOINT_TYPE_MAP`` is keyed by ``mujoco.mjtJoint`` enum members,
   and looks them up with the numpy int that ``MjModel.joint(i).type[0]`` returns. Since
   MuJoCo 3.12 a numpy int no longer matches those enum keys in a dict lookup, so
   ``pytorch_kinematics.build_chain_from_mjcf`` raises ``KeyError: np.int32(3)`` on every
   hinge. We do not patch the library; :func:`build_serial_chain` walks the compiled
   ``MjModel`` itself and maps joint types by their integer value (:func:`pk_joint_type`).
2. ``build_chain_from_mjcf`` compiles an XML *string*, so meshes referenced by relative file
   names cannot be found. :func:`load_mjcf` reads the file together with every mesh, texture
   and height-field file its ``<asset>`` section references (resolving ``meshdir`` /
   ``texturedir`` / ``assetdir``), and returns both, ready for
   ``mujoco.MjModel.from_xml_string(xml, assets=assets)``.

Both MuJoCo (the plant) and pytorch-kinematics (the controller side) are built from the same
compiled ``MjModel`` of the same file: one source of truth.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import pytorch_kinematics as pk
import pytorch_kinematics.transforms as tf
import torch

from forte_torch.exceptions import ConfigError

__all__ = ["build_serial_chain", "load_mjcf", "pk_joint_type"]

_ASSET_TAGS = ("mesh", "texture", "hfield", "skin")


def pk_joint_type(mj_type: int) -> str:
    """pytorch-kinematics joint type for a MuJoCo joint type given as an int.

    Compares integer values (``int(mujoco.mjtJoint.mjJNT_HINGE)``), which works whether or
    not the MuJoCo enums compare equal to ints. Free and ball joints have no serial-chain
    equivalent and raise :class:`ConfigError`.
    """
    t = int(mj_type)
    if t == int(mujoco.mjtJoint.mjJNT_HINGE):
        return "revolute"
    if t == int(mujoco.mjtJoint.mjJNT_SLIDE):
        return "prismatic"
    name = mujoco.mjtJoint(t).name if t in {int(e) for e in mujoco.mjtJoint.__members__.values()} else str(t)
    raise ConfigError(f"joint type {name} is not supported in a kinematic chain; accepted: hinge, slide")


def load_mjcf(path: str | Path) -> tuple[str, dict[str, bytes]]:
    """Read an MJCF file and the asset files it references.

    Returns:
        ``(xml, assets)``: the XML text and a dict mapping each referenced file name, exactly
        as written in the XML, to its bytes, so that
        ``mujoco.MjModel.from_xml_string(xml, assets=assets)`` compiles from memory.

    Raises:
        ConfigError: a referenced asset file does not exist (the message names it).
    """
    from forte_torch._safe_io import LIMITS, read_bytes, read_text

    path = Path(path)
    xml = read_text(path, what="MJCF file", limit=LIMITS["model file"])
    root = ET.fromstring(xml)
    compiler = root.find("compiler")
    base = path.parent
    dirs = {"mesh": base, "texture": base, "hfield": base, "skin": base}
    if compiler is not None:
        assetdir = compiler.get("assetdir")
        if assetdir:
            dirs = dict.fromkeys(dirs, base / assetdir)
        if compiler.get("meshdir"):
            dirs["mesh"] = base / compiler.get("meshdir", "")
            dirs["skin"] = dirs["mesh"]
        if compiler.get("texturedir"):
            dirs["texture"] = base / compiler.get("texturedir", "")
    assets: dict[str, bytes] = {}
    for asset in root.iter("asset"):
        for el in asset:
            fname = el.get("file")
            if el.tag not in _ASSET_TAGS or not fname:
                continue
            fpath = dirs[el.tag] / fname
            if not fpath.exists():
                raise ConfigError(f"MJCF {path.name} references {el.tag} file {fname!r}, "
                                  f"which does not exist at {fpath}")
            assets[fname] = read_bytes(fpath, what=f"MJCF {el.tag} file", limit=LIMITS["model file"])
    return xml, assets


def _offset(pos, quat) -> tf.Transform3d:
    return tf.Transform3d(rot=torch.as_tensor(quat, dtype=torch.float64),
                          pos=torch.as_tensor(pos, dtype=torch.float64), dtype=torch.float64)


def _add_children(model: mujoco.MjModel, parent: pk.Frame, body_id: int) -> None:
    children = []
    for b in range(model.nbody):
        if b == body_id or int(model.body_parentid[b]) != body_id:
            continue
        body = model.body(b)
        njnt = int(model.body_jntnum[b])
        if njnt > 1:
            raise ConfigError(f"body {body.name!r} has {njnt} joints; a chain needs at most one per body")
        if njnt == 1:
            j = model.joint(int(model.body_jntadr[b]))
            joint = pk.Joint(
                j.name,
                offset=tf.Transform3d(pos=torch.as_tensor(j.pos, dtype=torch.float64),
                                      dtype=torch.float64),
                joint_type=pk_joint_type(int(j.type[0])),
                axis=torch.as_tensor(j.axis, dtype=torch.float64),
                dtype=torch.float64,
                limits=(float(j.range[0]), float(j.range[1])) if int(j.limited[0]) else None,
            )
        else:
            joint = pk.Joint(body.name + "_fixed_joint", dtype=torch.float64)
        frame = pk.Frame(body.name, link=pk.Link(body.name, offset=_offset(body.pos, body.quat)),
                         joint=joint)
        _add_children(model, frame, b)
        children.append(frame)
    for s in range(model.nsite):
        if int(model.site_bodyid[s]) == body_id:
            site = model.site(s)
            children.append(pk.Frame(site.name,
                                     link=pk.Link(site.name, offset=_offset(site.pos, site.quat)),
                                     joint=pk.Joint(site.name + "_fixed_joint", dtype=torch.float64)))
    parent.children = parent.children + children


def build_serial_chain(model: mujoco.MjModel, *, root_body: str, end_frame: str,
                       dtype: torch.dtype = torch.float64,
                       device: torch.device | str = "cpu") -> pk.SerialChain:
    """A :class:`pytorch_kinematics.SerialChain` from ``root_body`` to ``end_frame``.

    Args:
        model: a compiled MuJoCo model.
        root_body: name of the chain's root body; FK is expressed in its frame (for the
            Panda, ``link0`` coincides with the world frame).
        end_frame: name of a body or site at the end of the chain (e.g. ``"ee_site"``).
        dtype, device: of the chain's constant tensors.
    """
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root_body)
    if bid < 0:
        raise ConfigError(f"no body named {root_body!r} in the model")
    root = pk.Frame(root_body, link=pk.Link(root_body), joint=pk.Joint(dtype=torch.float64))
    _add_children(model, root, bid)
    full = pk.Chain(root, dtype=torch.float64)
    if full.find_frame(end_frame) is None:
        raise ConfigError(f"no body or site named {end_frame!r} below {root_body!r}")
    return pk.SerialChain(full, end_frame, root_body, dtype=torch.float64).to(dtype=dtype,
                                                                              device=device)
