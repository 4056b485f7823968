"""Panda FK and Jacobian from our pytorch-kinematics chain against MuJoCo, and the MJCF loader."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from forte_torch.exceptions import ConfigError, ShapeError
from forte_torch.kinematics import PandaKinematics, build_serial_chain, load_mjcf, pk_joint_type


@pytest.fixture(scope="module")
def kin() -> PandaKinematics:
    return PandaKinematics()


def _random_q(model: mujoco.MjModel, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = model.jnt_range[:7, 0], model.jnt_range[:7, 1]
    return rng.uniform(lo, hi, size=(n, 7))


def test_fk_and_jacobian_match_mujoco_at_100_configs(kin: PandaKinematics) -> None:
    m = kin.model
    d = mujoco.MjData(m)
    q = _random_q(m, 100, seed=0)
    J, pos, rot = kin.jacobian_and_pose(torch.from_numpy(q))
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee_site")
    ref_p, ref_R, ref_J = [], [], []
    for qi in q:
        d.qpos[:] = qi
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        ref_p.append(d.site_xpos[sid].copy())
        ref_R.append(d.site_xmat[sid].reshape(3, 3).copy())
        ref_J.append(np.vstack([jp, jr]))
    torch.testing.assert_close(pos, torch.tensor(np.array(ref_p)), atol=1e-6, rtol=0)
    torch.testing.assert_close(rot, torch.tensor(np.array(ref_R)), atol=1e-6, rtol=0)
    torch.testing.assert_close(J, torch.tensor(np.array(ref_J)), atol=1e-6, rtol=0)
    # fk() is the same pose
    p2, R2 = kin.fk(torch.from_numpy(q))
    torch.testing.assert_close(p2, pos)
    torch.testing.assert_close(R2, rot)


def test_jacobian_matches_finite_differences(kin: PandaKinematics) -> None:
    q = torch.from_numpy(_random_q(kin.model, 1, seed=3)[0])
    J = kin.jacobian(q)
    eps = 1e-6
    cols = []
    for i in range(7):
        dq = torch.zeros(7, dtype=q.dtype)
        dq[i] = eps
        cols.append((kin.fk(q + dq)[0] - kin.fk(q - dq)[0]) / (2 * eps))
    torch.testing.assert_close(J[:3], torch.stack(cols, dim=-1), atol=1e-7, rtol=0)


@pytest.mark.parametrize("lead", [(), (1,), (3, 4, 5)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_batch_shapes_and_dtype_follow_input(kin: PandaKinematics, lead, dtype) -> None:
    q = torch.from_numpy(_random_q(kin.model, math.prod(lead) or 1, seed=1)).to(dtype)
    q = q.reshape(*lead, 7)
    J, pos, rot = kin.jacobian_and_pose(q)
    assert J.shape == (*lead, 6, 7) and pos.shape == (*lead, 3) and rot.shape == (*lead, 3, 3)
    assert J.dtype == dtype and pos.dtype == dtype
    # batched equals a loop of single calls
    flat = q.reshape(-1, 7)
    single = torch.stack([kin.jacobian(flat[i]) for i in range(flat.shape[0])])
    atol, rtol = (1e-5, 1e-4) if dtype == torch.float32 else (1e-12, 1e-10)
    torch.testing.assert_close(J.reshape(-1, 6, 7), single, atol=atol, rtol=rtol)


def test_bad_q_shape_raises(kin: PandaKinematics) -> None:
    with pytest.raises(ShapeError, match=r"\(\.\.\., 7\)"):
        kin.fk(torch.zeros(6))


def test_mjcf_offsets_follow_franka_dh(kin: PandaKinematics) -> None:
    """Body i sits in body i-1 at (a, -sin(alpha) d, cos(alpha) d), rotated alpha about x."""
    dh = [  # (a, d, alpha) of joints 1..7 (modified DH, Franka docs), then the flange
        (0.0, 0.333, 0.0), (0.0, 0.0, -math.pi / 2), (0.0, 0.316, math.pi / 2),
        (0.0825, 0.0, math.pi / 2), (-0.0825, 0.384, -math.pi / 2), (0.0, 0.0, math.pi / 2),
        (0.088, 0.0, math.pi / 2),
    ]
    m = kin.model
    for i, (a, d, alpha) in enumerate(dh, start=1):
        body = m.body(f"link{i}")
        want_pos = np.array([a, -math.sin(alpha) * d, math.cos(alpha) * d])
        want_quat = np.array([math.cos(alpha / 2), math.sin(alpha / 2), 0.0, 0.0])
        np.testing.assert_allclose(body.pos, want_pos, atol=1e-9)
        np.testing.assert_allclose(body.quat, want_quat, atol=1e-7)
    np.testing.assert_allclose(m.body("hand").pos, [0, 0, 0.107], atol=1e-12)


def test_link_masses_are_gaz_2019(kin: PandaKinematics) -> None:
    gaz = [4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522]
    m = kin.model
    got = [float(m.body(f"link{i}").mass[0]) for i in range(1, 8)]
    np.testing.assert_allclose(got, gaz, rtol=1e-9)


def test_pk_joint_type_uses_integer_values() -> None:
    assert pk_joint_type(int(mujoco.mjtJoint.mjJNT_HINGE)) == "revolute"
    assert pk_joint_type(int(mujoco.mjtJoint.mjJNT_SLIDE)) == "prismatic"
    with pytest.raises(ConfigError, match="mjJNT_FREE"):
        pk_joint_type(int(mujoco.mjtJoint.mjJNT_FREE))


def test_upstream_builder_breakage_is_what_we_work_around() -> None:
    """pytorch_kinematics' own MJCF builder keys its joint map by enum members."""
    import pytorch_kinematics as pk

    xml = ('<mujoco><worldbody><body name="a"><joint name="j" type="hinge"/>'
           '<geom size=".1"/></body></worldbody></mujoco>')
    from pytorch_kinematics.mjcf import JOINT_TYPE_MAP

    model_type = mujoco.MjModel.from_xml_string(xml).joint(0).type[0]  # a numpy int
    if model_type in JOINT_TYPE_MAP:
        pk.build_chain_from_mjcf(xml)  # older MuJoCo: upstream works
    else:
        with pytest.raises(KeyError):
            pk.build_chain_from_mjcf(xml)
    chain = build_serial_chain(mujoco.MjModel.from_xml_string(xml), root_body="world", end_frame="a")
    assert chain.get_joint_parameter_names() == ["j"]


_CUBE_OBJ = """v -0.5 -0.5 -0.5
v 0.5 -0.5 -0.5
v 0.5 0.5 -0.5
v -0.5 0.5 -0.5
v -0.5 -0.5 0.5
v 0.5 -0.5 0.5
v 0.5 0.5 0.5
v -0.5 0.5 0.5
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
"""


def test_load_mjcf_passes_mesh_assets(tmp_path) -> None:
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "cube.obj").write_text(_CUBE_OBJ)
    xml = """<mujoco><compiler meshdir="meshes"/>
      <asset><mesh name="cube" file="cube.obj" scale="0.1 0.1 0.1"/></asset>
      <worldbody><body name="base"><body name="l1" pos="0 0 0.2">
        <joint name="j1" type="hinge" axis="0 1 0"/><geom type="mesh" mesh="cube"/>
        <site name="tip" pos="0.3 0 0"/></body></body></worldbody></mujoco>"""
    path = tmp_path / "arm.xml"
    path.write_text(xml)
    text, assets = load_mjcf(path)
    assert set(assets) == {"cube.obj"}
    with pytest.raises(ValueError):  # without the assets, compiling from a string fails
        mujoco.MjModel.from_xml_string(text)
    model = mujoco.MjModel.from_xml_string(text, assets=assets)
    chain = build_serial_chain(model, root_body="base", end_frame="tip")
    T = chain.forward_kinematics(torch.tensor([[math.pi / 2]], dtype=torch.float64)).get_matrix()
    # rotating +90 deg about y takes the tip from +x to -z
    torch.testing.assert_close(T[0, :3, 3], torch.tensor([0.0, 0.0, -0.1], dtype=torch.float64),
                               atol=1e-12, rtol=0)


def test_load_mjcf_missing_asset_names_the_file(tmp_path) -> None:
    path = tmp_path / "arm.xml"
    path.write_text('<mujoco><asset><mesh name="c" file="nope.stl"/></asset><worldbody/></mujoco>')
    with pytest.raises(ConfigError, match=r"nope\.stl"):
        load_mjcf(path)
