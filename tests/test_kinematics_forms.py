"""The kinematics input forms (rwhe.robot.forms): each reads into the one Chain with the forward
kinematics of the others for the same robot, and each round-trips read -> chain -> write -> read.

What is compared:
- UR5e: Universal Robots' DH table, ur_description's default kinematics YAML of the same arm
  (xyz + rpy per joint, pi/2 to ten digits: 1e-9), a URDF in ur_macro.xacro's layout
  (base_link, base_link_inertia turned by pi, flange, tool0) read by our reader, and a
  calibration.conf of zero deltas; a calibration.conf with deltas against the DH table with
  the deltas added by hand.
- FR3: Franka's modified-DH table against a Panda-style URDF written here (the joint origins
  of franka_description listed in franka_fr3_philnad/kinematics.yaml, with the Franka Hand's
  TCP), and the product of exponentials against scipy's matrix exponential of its screws.
- Round trips to 1e-12 of every form, calibrated (perturbed) chains too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from rwhe.errors import InputError
from rwhe.robot import dh, poe, ur, urdf
from rwhe.robot.chain import Chain, ChainJoint, from_dh
from rwhe.robot.frames import matrix_to_rpy, rpy_to_matrix, with_axes, xyz_rpy_to_pose
from rwhe.robot.kinematics import Kinematics, robot

h, pi = math.pi / 2, math.pi
# ur_description config/ur5e/default_kinematics.yaml (Universal Robots' nominal UR5e), as published
UR5E_YAML = {"kinematics": {
    "shoulder": dict(x=0, y=0, z=0.1625, roll=0, pitch=0, yaw=0),
    "upper_arm": dict(x=0, y=0, z=0, roll=1.570796327, pitch=0, yaw=0),
    "forearm": dict(x=-0.425, y=0, z=0, roll=0, pitch=0, yaw=0),
    "wrist_1": dict(x=-0.3922, y=0, z=0.1333, roll=0, pitch=0, yaw=0),
    "wrist_2": dict(x=0, y=-0.0997, z=-2.044881182297852e-11, roll=1.570796327, pitch=0, yaw=0),
    "wrist_3": dict(x=0, y=0.09959999999999999, z=-2.042830148012698e-11, roll=1.570796326589793,
                    pitch=3.141592653589793, yaw=3.141592653589793),
    "hash": "calib_12788084448423163542"}}


def _q(dof, n=40, seed=0):
    return np.random.default_rng(seed).uniform(-3.0, 3.0, (n, dof))


def _same_fk(a: Chain, b: Chain, tol=1e-12, q=None):
    q = _q(a.dof) if q is None else q
    A, B = a.forward(q), b.forward(q)
    assert np.abs(A[:, :3, 3] - B[:, :3, 3]).max() <= tol
    assert np.abs(A[:, :3, :3] - B[:, :3, :3]).max() <= tol


def _ur_urdf(doc) -> str:
    """A URDF in ur_macro.xacro's layout with the YAML's joint origins."""
    k = doc["kinematics"]
    segs = [("shoulder_pan_joint", "base_link_inertia", "shoulder_link", "shoulder"),
            ("shoulder_lift_joint", "shoulder_link", "upper_arm_link", "upper_arm"),
            ("elbow_joint", "upper_arm_link", "forearm_link", "forearm"),
            ("wrist_1_joint", "forearm_link", "wrist_1_link", "wrist_1"),
            ("wrist_2_joint", "wrist_1_link", "wrist_2_link", "wrist_2"),
            ("wrist_3_joint", "wrist_2_link", "wrist_3_link", "wrist_3")]
    j = ['<joint name="base_link-base_link_inertia" type="fixed"><parent link="base_link"/>'
         '<child link="base_link_inertia"/><origin xyz="0 0 0" rpy="0 0 3.141592653589793"/></joint>']
    for name, parent, child, s in segs:
        v = k[s]
        j.append(f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                 f'<origin xyz="{v["x"]} {v["y"]} {v["z"]}" rpy="{v["roll"]} {v["pitch"]} {v["yaw"]}"/>'
                 '<axis xyz="0 0 1"/><limit lower="-6.28" upper="6.28" effort="1" velocity="1"/></joint>')
    j.append('<joint name="wrist_3-flange" type="fixed"><parent link="wrist_3_link"/><child link="flange"/>'
             '<origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/></joint>')
    j.append('<joint name="flange-tool0" type="fixed"><parent link="flange"/><child link="tool0"/>'
             '<origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/></joint>')
    j.append('<joint name="base_link-base_fixed_joint" type="fixed"><parent link="base_link"/>'
             '<child link="base"/><origin xyz="0 0 0" rpy="0 0 3.141592653589793"/></joint>')
    links = "".join(f'<link name="{n}"/>' for n in ["base_link", "base_link_inertia", "base", "flange", "tool0"]
                    + [s[2] for s in segs])
    return f'<?xml version="1.0"?>\n<robot name="ur5e"><!-- test -->{links}{"".join(j)}</robot>\n'


# Panda-style URDF (franka_description joint origins; kinematics.yaml of franka_fr3_philnad) + Franka Hand TCP
PANDA = [("0 0 0.333", "0 0 0"), ("0 0 0", "-1.5707963267948966 0 0"), ("0 -0.316 0", "1.5707963267948966 0 0"),
         ("0.0825 0 0", "1.5707963267948966 0 0"), ("-0.0825 0.384 0", "-1.5707963267948966 0 0"),
         ("0 0 0", "1.5707963267948966 0 0"), ("0.088 0 0", "1.5707963267948966 0 0")]


def _panda_urdf() -> str:
    j = [f'<joint name="panda_joint{i + 1}" type="revolute"><parent link="panda_link{i}"/>'
         f'<child link="panda_link{i + 1}"/><origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/></joint>'
         for i, (xyz, rpy) in enumerate(PANDA)]
    j.append('<joint name="panda_joint8" type="fixed"><parent link="panda_link7"/><child link="panda_link8"/>'
             '<origin xyz="0 0 0.107" rpy="0 0 0"/></joint>')
    j.append('<joint name="panda_hand_joint" type="fixed"><parent link="panda_link8"/><child link="panda_hand"/>'
             '<origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/></joint>')
    j.append('<joint name="panda_hand_tcp_joint" type="fixed"><parent link="panda_hand"/>'
             '<child link="panda_hand_tcp"/><origin xyz="0 0 0.1034" rpy="0 0 0"/></joint>')
    j.append('<joint name="panda_finger_joint1" type="prismatic"><parent link="panda_hand"/>'
             '<child link="panda_leftfinger"/><origin xyz="0 0 0.0584"/><axis xyz="0 1 0"/></joint>')
    links = "".join(f'<link name="panda_link{i}"/>' for i in range(9))
    return f'<robot name="panda">{links}<link name="panda_hand"/><link name="panda_hand_tcp"/>' \
           f'<link name="panda_leftfinger"/>{"".join(j)}</robot>'


def _hand_tcp():
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(0, 0, -math.pi / 4)
    T2 = np.eye(4)
    T2[2, 3] = 0.1034
    return T @ T2


# --------------------------------------------------------------------------- forms against each other

def test_ur5e_dh_yaml_urdf_and_conf_agree():
    dh_chain = from_dh(robot("UR5e"))
    yaml_chain = ur.ur_yaml_chain(UR5E_YAML)
    _same_fk(yaml_chain, dh_chain, tol=1e-9)
    text = _ur_urdf(UR5E_YAML)
    _same_fk(urdf.urdf_chain(text, "base_link_inertia", "tool0"), dh_chain, tol=1e-9)
    Rz = np.eye(4)
    Rz[:3, :3] = rpy_to_matrix(0, 0, pi)
    q = _q(6)
    via_base_link = urdf.urdf_chain(text, "base_link", "tool0").forward(q)
    np.testing.assert_allclose(via_base_link, Rz @ dh_chain.forward(q), atol=1e-9)
    zero = {k: [0.0] * 6 for k in ur.DELTA_KEYS}
    _same_fk(from_dh(ur.calibrated_dh("ur5e", zero)), dh_chain, tol=0)


def test_calibration_conf_adds_its_deltas_to_the_nominal_table(tmp_path):
    rng = np.random.default_rng(4)
    d = {k: rng.normal(0, 1e-3, 6).tolist() for k in ur.DELTA_KEYS}
    lines = ["# a controller file", "[mounting]"] + [f"{k} = [ {', '.join(repr(v) for v in d[k])}]"
                                                     for k in ur.DELTA_KEYS]
    lines += ["joint_checksum = [ 0xb3241580, 0xb10112f1]", "calibration_status = 2 # 2 == Linearised"]
    p = tmp_path / "calibration.conf"
    p.write_text("\n".join(lines) + "\n")
    kin = ur.read_calibration_conf(p, "UR10e")
    for r, n, i in zip(kin.joints, robot("UR10e").joints, range(6)):
        assert (r.a, r.alpha, r.d, r.theta) == (n.a + d["delta_a"][i], n.alpha + d["delta_alpha"][i],
                                                n.d + d["delta_d"][i], n.theta + d["delta_theta"][i])


def test_fr3_table_matches_a_panda_style_urdf_with_the_hand_tcp():
    table = from_dh(robot("FR3", _hand_tcp()))
    chain = urdf.urdf_chain(_panda_urdf(), "panda_link0", "panda_hand_tcp")
    assert [j.name for j in chain.joints] == [f"panda_joint{i}" for i in range(1, 8)]
    _same_fk(chain, table, tol=1e-13)
    _same_fk(urdf.urdf_chain(_panda_urdf(), "panda_link0", "panda_link8"), from_dh(robot("Panda")), tol=1e-13)


def test_poe_is_the_product_of_matrix_exponentials():
    chain = from_dh(robot("FR3"))
    S, M = poe.poe_of_chain(chain)
    for q in _q(7, n=10):
        T = np.eye(4)
        for s, qi in zip(S, q):
            X = np.zeros((4, 4))
            X[:3, :3] = [[0, -s[2], s[1]], [s[2], 0, -s[0]], [-s[1], s[0], 0]]
            X[:3, 3] = s[3:]
            T = T @ expm(X * qi)
        np.testing.assert_allclose(T @ M, chain.forward(q), atol=1e-12)
    _same_fk(poe.chain_from_poe(S, M), chain)


# --------------------------------------------------------------------------- round trips to 1e-12

def _perturbed(chain: Chain, seed=5, sigma=1e-3) -> Chain:
    p = np.random.default_rng(seed).normal(0, sigma, chain.n_params)
    return chain.perturbed(p)


def _origins_equal(a: Chain, b: Chain, tol=1e-12):
    assert a.dof == b.dof
    for x, y in zip(a.joints, b.joints):
        assert np.abs(x.origin - y.origin).max() <= tol and np.abs(x.axis - y.axis).max() <= tol
        assert abs(x.offset - y.offset) <= tol and x.type == y.type
    assert np.abs(a.T_flange_tool - b.T_flange_tool).max() <= tol


def test_ur_yaml_round_trip_and_a_new_hash():
    chain = ur.ur_yaml_chain(UR5E_YAML)
    doc, notes = ur.ur_yaml_document(chain)
    _origins_equal(ur.ur_yaml_chain(doc), chain)
    assert notes == [] and doc["kinematics"]["hash"].startswith("calib_")
    cal = _perturbed(chain)
    doc2, _ = ur.ur_yaml_document(cal)
    assert doc2["kinematics"]["hash"] != doc["kinematics"]["hash"]
    _same_fk(ur.ur_yaml_chain(doc2), cal)
    assert ur.ur_yaml_document(cal)[0]["kinematics"]["hash"] == doc2["kinematics"]["hash"]


def test_urdf_round_trip_rewrites_only_the_chains_origins():
    text = _panda_urdf()
    chain = urdf.urdf_chain(text, "panda_link0", "panda_hand_tcp")
    out, notes = urdf.urdf_text(chain, text, "panda_link0", "panda_hand_tcp")
    assert notes == []
    _origins_equal(urdf.urdf_chain(out, "panda_link0", "panda_hand_tcp"), chain)
    cal = _perturbed(chain)
    out2, _ = urdf.urdf_text(cal, text, "panda_link0", "panda_hand_tcp")
    back = urdf.urdf_chain(out2, "panda_link0", "panda_hand_tcp")
    _same_fk(back, cal)
    _origins_equal(back, with_axes(cal))
    # the fixed joints and the other branch are as they were
    root, by_child = urdf.parse_urdf(out2)
    assert by_child["panda_hand_tcp"].element.find("origin").get("xyz") == "0 0 0.1034"
    assert by_child["panda_leftfinger"].type == "prismatic"
    renamed = Chain(tuple(ChainJoint(j.origin, j.axis, j.offset, j.type, f"arm_{j.name}") for j in cal.joints),
                    cal.T_flange_tool)
    out3, notes = urdf.urdf_text(renamed, text, "panda_link0", "panda_hand_tcp")
    assert notes == ["the chain's joints " + ", ".join(f"arm_panda_joint{i}" for i in range(1, 8))
                     + " written in order into the URDF's " + ", ".join(f"panda_joint{i}" for i in range(1, 8))]
    _same_fk(urdf.urdf_chain(out3, "panda_link0", "panda_hand_tcp"), cal)
    ur_text = _ur_urdf(UR5E_YAML)
    assert "<!-- test -->" in urdf.urdf_text(urdf.urdf_chain(ur_text, "base_link", "tool0"), ur_text, "base_link",
                                             "tool0")[0]


def test_minimal_urdf_of_a_chain_with_a_prismatic_joint_and_offsets():
    chain = Chain((ChainJoint(np.eye(4), [0, 0, 1], 0.3), ChainJoint(_hand_tcp(), [0, 1, 0], 0.05, "prismatic"),
                   ChainJoint(np.linalg.inv(_hand_tcp()), [1, 0, 0], -0.2)), _hand_tcp())
    text, _ = urdf.urdf_text(chain)
    _same_fk(urdf.urdf_chain(text, "base", "tool"), chain)


@pytest.mark.parametrize("model", ["UR5e", "UR10", "FR3"])
def test_dh_round_trip_keeps_the_table(model):
    kin = robot(model)
    back = dh.dh_of_chain(from_dh(kin), kin.convention, like=kin)
    for a, b in zip(back.joints, kin.joints):
        assert max(abs(a.a - b.a), abs(a.alpha - b.alpha), abs(a.d - b.d), abs(a.theta - b.theta)) < 1e-12
    assert np.abs(back.T_flange_tool - kin.T_flange_tool).max() < 1e-12
    # without the table to follow: another table, the same forward kinematics
    for convention in ("standard", "modified"):
        _same_fk(from_dh(dh.dh_of_chain(from_dh(kin), convention)), from_dh(kin))


def test_calibrated_ur_chain_as_a_table_and_a_calibration_conf():
    # deltas of a real UR5 calibration.conf (ur_modern_driver issue 179): d2 = 278 m, as UR's tables have
    real = {"delta_theta": [2.0775e-05, 0.968215715555658, -1.856853850148777, 0.888647901450377, 5.661e-05,
                            -7.463e-05],
            "delta_a": [0.000393621, 0.184093300397452, 0.14493953300733, -6.433e-05, 7.767e-06, 0],
            "delta_d": [4.0026e-05, 278.244144925624, -183.695513914914, -94.5471513669751, 0.000304783,
                        0.000123738],
            "delta_alpha": [-0.000271625, 0.00125856505456, -0.00322052070697, 0.000651530165, -0.000587004657, 0]}
    chain = from_dh(ur.calibrated_dh("UR5", real))
    back = ur.parse_calibration_conf(ur.calibration_conf_text(chain, "UR5"))
    for k in ur.DELTA_KEYS:
        np.testing.assert_allclose(back[k], real[k], atol=1e-12, rtol=0)
    # joint 1's origin held (T_base_board or T_base_camera takes it up): its axis stays the base z
    nominal = from_dh(robot("UR5e"))
    p = np.random.default_rng(6).normal(0, 1e-4, nominal.n_params)
    p[:6] = 0
    cal = nominal.perturbed(p)
    _same_fk(from_dh(dh.dh_of_chain(cal, "standard", robot("UR5e"))), cal, tol=1e-9)


def test_poe_and_chain_round_trips():
    chain = _perturbed(from_dh(robot("UR10e")))
    S, M = poe.poe_of_chain(chain)
    S2, M2 = poe.poe_of_chain(poe.chain_from_poe(S, M))
    assert np.abs(S2 - S).max() < 1e-12 and np.abs(M2 - M).max() < 1e-12
    _origins_equal(Chain.from_dict(chain.to_dict()), chain, tol=0)


def test_rpy_inverse_including_gimbal_lock():
    for rpy in [(0.3, -1.2, 2.9), (1.570796326589793, pi, pi), (0.2, h, -0.4), (0.0, -h, 1.0)]:
        R = rpy_to_matrix(*rpy)
        assert np.abs(rpy_to_matrix(*matrix_to_rpy(R)) - R).max() < 1e-15


# --------------------------------------------------------------------------- what no form can hold

def test_forms_refuse_what_they_cannot_hold():
    tilted = Chain((ChainJoint(np.eye(4), [0, 1, 1]), ChainJoint(np.eye(4), [1, 0, 0])))
    with pytest.raises(InputError, match=r"^kinematics.chain: not expressible as a standard DH table: joint 1 must "
                                         r"turn about the base \+z axis \(its axis is 45 deg from \+z, 0 mm from "
                                         r"the origin\); write it as URDF, POE or a modified table$"):
        dh.dh_of_chain(tilted, "standard")
    off = Chain((ChainJoint(np.array([[1, 0, 0, 0], [0, 1, 0, 0.1], [0, 0, 1, 0], [0, 0, 0, 1.0]]), [0, 0, 1]),))
    with pytest.raises(InputError, match=r"^kinematics.chain: not expressible as a modified DH table: joint 1's axis "
                                         r"must be perpendicular to the base x axis and meet it"):
        dh.dh_of_chain(off, "modified")
    with pytest.raises(InputError, match=r"^kinematics.chain: a Universal Robots kinematics file holds six revolute "
                                         r"joints; this chain has 7"):
        ur.ur_yaml_document(from_dh(robot("FR3")))
    with pytest.raises(InputError, match=r"^kinematics.poe.screws.1: w . v = 0.5: a revolute joint's screw has no "
                                         r"pitch"):
        poe.chain_from_poe([[0, 0, 1, 0, 0, 0], [1, 0, 0, 0.5, 0, 0]], np.eye(4))
    with pytest.raises(InputError, match=r"^kinematics.poe.screws.0: \|w\| = 2, \|v\| = 0: a revolute joint"):
        poe.chain_from_poe([[0, 0, 2, 0, 0, 0]], np.eye(4))


@pytest.mark.parametrize("text, message", [
    ('<!DOCTYPE r [<!ENTITY a "b">]><robot/>', r"^r.urdf: urdf: a URDF with a DOCTYPE or entity declarations is "
                                               r"refused \(nothing is expanded\)$"),
    ('<robot xmlns:xacro="x"><link name="${a}"/></robot>', r"^r.urdf: urdf: a xacro file: run `xacro FILE > "
                                                           r"robot.urdf` first$"),
    ("<robot><joint", r"^r.urdf: urdf: not well-formed XML"),
    ("<sdf/>", r"^r.urdf: urdf: not a URDF: the root element is <sdf>, expected <robot>$"),
    ('<robot><joint name="j" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0"/></joint></robot>',
     r"^r.urdf: joint j origin xyz: expected three finite numbers, got '0 0'$"),
    ('<robot><joint name="j" type="floating"><parent link="a"/><child link="b"/></joint></robot>',
     r"^r.urdf: joint j: joint type 'floating' has no place in a serial chain"),
    ('<robot><joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>',
     r"^r.urdf: tool: no moving joint between 'a' and 'b'$"),
])
def test_bad_urdf_is_one_clear_error(text, message):
    with pytest.raises(InputError, match=message):
        urdf.urdf_chain(text, "a" if "joint" in text else None, "b" if "joint" in text else None, source="r.urdf")


def test_urdf_links_are_checked():
    text = _panda_urdf()
    with pytest.raises(InputError, match=r"^p: tool: link 'panda_link3' is not below link 'panda_link5'$"):
        urdf.urdf_chain(text, "panda_link5", "panda_link3", source="p")
    with pytest.raises(InputError, match=r"^p: base: no link 'world' in the URDF$"):
        urdf.urdf_chain(text, "world", "panda_link8", source="p")
    with pytest.raises(InputError, match=r"^p: tool: give the tool link \(the URDF has 2 leaf links: panda_hand_tcp, "
                                         r"panda_leftfinger\)$"):
        urdf.urdf_chain(text, source="p")


def test_kinematics_table_of_another_size_is_refused():
    with pytest.raises(InputError, match="the table to follow has 6 joints, the chain 7"):
        dh.dh_of_chain(from_dh(robot("FR3")), "modified", like=Kinematics(robot("UR5e").joints))


def test_a_dh_chain_goes_into_forms_that_end_at_the_flange():
    # from_dh leaves the last row's Tz(d6) in flange_to_tool: it turns with joint 6, so it folds into its origin
    chain = _perturbed(from_dh(robot("UR5e")))
    doc, _ = ur.ur_yaml_document(chain)
    _same_fk(ur.ur_yaml_chain(doc), chain)
    text = _ur_urdf(UR5E_YAML)
    out, notes = urdf.urdf_text(chain, text, "base_link_inertia", "tool0")
    assert notes == []
    _same_fk(urdf.urdf_chain(out, "base_link_inertia", "tool0"), chain)
    # a tool off the last axis: the URDF's first fixed joint after it carries it; a UR file cannot
    off = Chain(chain.joints, chain.T_flange_tool @ xyz_rpy_to_pose([0.01, 0, 0], [0, 0.1, 0]))
    out, notes = urdf.urdf_text(off, text, "base_link_inertia", "tool0")
    assert notes == ["fixed joint wrist_3-flange rewritten too: the chain's tool is not where the URDF's was"]
    _same_fk(urdf.urdf_chain(out, "base_link_inertia", "tool0"), off)
    with pytest.raises(InputError, match=r"^kinematics.flange_to_tool: a Universal Robots kinematics file ends at "
                                         r"the flange"):
        ur.ur_yaml_document(off)


def test_forward_takes_a_chain_with_joint_units():
    from rwhe.robot.kinematics import forward

    chain = Chain((ChainJoint(np.eye(4)), ChainJoint(np.eye(4), [1, 0, 0], 0.0, "prismatic")))
    T = forward(chain, [90.0, 0.25], "deg")
    np.testing.assert_allclose(T[:3, :3], rpy_to_matrix(0, 0, h), atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [0, 0.25, 0], atol=1e-15)
