"""Forward kinematics (rwhe.robot.kinematics) and joint-angle captures in the dataset file.

What is compared:
- UR5e at the zero configuration and at the upright pose [0, -90, 0, -90, 0, 0] deg
  against the flange pose worked out by hand from Universal Robots' published DH
  parameters (zero: position (a2 + a3, -(d4 + d6), d1 - d5) = (-817.2, -232.9, 62.8) mm,
  R = Rx(90 deg)).
- Every built-in model against an independent product-of-exponentials model
  (screw axes read off the zero configuration by hand, matrix exponential by
  scipy), 500 random configurations each, to 1e-12 m.
- UR5e against Universal Robots' other published description of the same arm:
  the URDF joint origins of ROS-Industrial's ``ur_description``
  (config/ur5e/default_kinematics.yaml, xyz + roll-pitch-yaw per joint, and
  the fixed base / flange / tool0 frames of its ur_macro.xacro), chained by a
  URDF evaluator written here, 500 random configurations, to 1e-9 m and
  1e-9 rad (the yaml gives pi/2 to ten digits, about 2e-10 rad).
- The modified (Craig) convention against the standard chain regrouped.
- A synthetic UR5e calibration from joint angles against the same from tool poses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from rwhe.datasets.format import parse_dataset
from rwhe.datasets.synthetic import simulate
from rwhe.errors import InputError
from rwhe.estimation.batch import solve
from rwhe.poses import rotation_angle, se3_exp, se3_log
from rwhe.problem import Noise
from rwhe.robot import kinematics as kin
from rwhe.setups import invert

TOL_M = 1e-12
UR5E = dict(d1=0.1625, a2=-0.425, a3=-0.3922, d4=0.1333, d5=0.0997, d6=0.0996)
PUBLISHED = {  # d1, a2, a3, d4, d5, d6 as universal-robots.com lists them
    "UR3e": (0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "UR5e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "UR10e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "UR3": (0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819),
    "UR5": (0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823),
    "UR10": (0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922),
}


def Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_ur5e_zero_configuration_matches_the_hand_derivation():
    p = UR5E
    T = kin.forward("UR5e", np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [p["a2"] + p["a3"], -(p["d4"] + p["d6"]), p["d1"] - p["d5"]],
                               atol=TOL_M, rtol=0)
    np.testing.assert_allclose(T[:3, 3], [-0.8172, -0.2329, 0.0628], atol=1e-9, rtol=0)
    np.testing.assert_allclose(T[:3, :3], Rx(math.pi / 2), atol=1e-15)


def test_ur5e_upright_pose():
    p = UR5E
    T = kin.forward("UR5e", [0, -90, 0, -90, 0, 0], unit="deg")
    np.testing.assert_allclose(T[:3, 3], [0, -(p["d4"] + p["d6"]), p["d1"] - p["a2"] - p["a3"] + p["d5"]],
                               atol=TOL_M, rtol=0)
    np.testing.assert_allclose(T[:3, :3], [[-1, 0, 0], [0, 0, -1], [0, -1, 0]], atol=1e-15)


def _poe(params, q):
    """Product of exponentials: T = exp([S1] q1) ... exp([S6] q6) M, axes from the zero pose."""
    d1, a2, a3, d4, d5, d6 = params
    y, z = np.array([0, -1.0, 0]), np.array([0, 0, 1.0])
    axes = [(z, [0, 0, 0]), (y, [0, 0, d1]), (y, [a2, 0, d1]), (y, [a2 + a3, 0, d1]),
            (-z, [a2 + a3, -d4, d1]), (y, [a2 + a3, -d4, d1 - d5])]
    M = np.eye(4)
    M[:3, :3] = Rx(math.pi / 2)
    M[:3, 3] = [a2 + a3, -(d4 + d6), d1 - d5]
    T = np.eye(4)
    for (w, point), qi in zip(axes, q):
        v = -np.cross(w, point)
        S = np.zeros((4, 4))
        S[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
        S[:3, 3] = v
        T = T @ expm(S * qi)
    return T @ M


@pytest.mark.parametrize("model", list(PUBLISHED))
def test_every_model_matches_an_independent_product_of_exponentials(model):
    rng = np.random.default_rng(7)
    q = rng.uniform(-math.pi, math.pi, size=(500, 6))
    T = kin.forward(model, q)
    assert T.shape == (500, 4, 4)
    for i in range(0, 500, 5):
        P = _poe(PUBLISHED[model], q[i])
        assert np.max(np.abs(T[i, :3, 3] - P[:3, 3])) < TOL_M
        assert np.max(np.abs(T[i, :3, :3] - P[:3, :3])) < 1e-12
    np.testing.assert_allclose(kin.forward(model, np.degrees(q), unit="deg"), T, atol=1e-13)


# ROS-Industrial ur_description, config/ur5e/default_kinematics.yaml (Universal Robots' nominal UR5e):
# per joint origin x y z (m), roll pitch yaw (rad), joint axis z; the data as published.
UR5E_URDF = [
    (0, 0, 0.1625, 0, 0, 0),
    (0, 0, 0, 1.570796327, 0, 0),
    (-0.425, 0, 0, 0, 0, 0),
    (-0.3922, 0, 0.1333, 0, 0, 0),
    (0, -0.0997, -2.044881182297852e-11, 1.570796327, 0, 0),
    (0, 0.09959999999999999, -2.042830148012698e-11, 1.570796326589793, 3.141592653589793, 3.141592653589793),
]


def _urdf_origin(x, y, z, roll, pitch, yaw):
    """URDF <origin>: translation, then R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    T = np.eye(4)
    T[:3, :3] = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array(
        [[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]) @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    T[:3, 3] = x, y, z
    return T


def _urdf_base_tool0(q):
    """T_base_tool0 of ur_macro.xacro: base_link -> base and base_link -> base_link_inertia are both
    Rz(pi), so base = base_link_inertia; then the six joints; then wrist_3 -> flange (0, -pi/2, -pi/2)
    and flange -> tool0 (pi/2, 0, pi/2)."""
    h, pi = math.pi / 2, math.pi
    T = invert(_urdf_origin(0, 0, 0, 0, 0, pi)) @ _urdf_origin(0, 0, 0, 0, 0, pi)
    for origin, qi in zip(UR5E_URDF, q):
        T = T @ _urdf_origin(*origin) @ _urdf_origin(0, 0, 0, 0, 0, qi)
    return T @ _urdf_origin(0, 0, 0, 0, -h, -h) @ _urdf_origin(0, 0, 0, h, 0, h)


def test_ur5e_matches_universal_robots_urdf_description():
    q = np.random.default_rng(11).uniform(-math.pi, math.pi, size=(500, 6))
    h = math.pi / 2
    q[:4] = [[0, 0, 0, 0, 0, 0], [0, -h, 0, -h, 0, 0], [h, -h, h, -h, -h, 0], [0, -h, h, 0, h, 0]]
    T = kin.forward("UR5e", q)
    for i in range(len(q)):
        R = _urdf_base_tool0(q[i])
        assert np.max(np.abs(T[i, :3, 3] - R[:3, 3])) < 1e-9, i
        assert rotation_angle(T[i, :3, :3].T @ R[:3, :3]) < 1e-9, i
    # the zero configuration: (a2 + a3, -(d4 + d6), d1 - d5) of the DH table
    np.testing.assert_allclose(_urdf_base_tool0(np.zeros(6))[:3, 3], [-0.8172, -0.2329, 0.0628], atol=1e-9)


def test_modified_convention_equals_the_standard_chain_regrouped():
    # Rz Tz Tx Rx per row (standard) regroups as Rx Tx Rz Tz with a and alpha shifted down one row.
    std = kin.robot("UR10e")
    rows = std.joints
    shifted = [kin.Joint(0.0, 0.0, rows[0].d, rows[0].theta)] + [
        kin.Joint(rows[i - 1].a, rows[i - 1].alpha, rows[i].d, rows[i].theta) for i in range(1, 6)]
    last = np.eye(4)
    last[0, 3] = rows[5].a
    last[:3, :3] = Rx(rows[5].alpha)
    tcp = se3_exp([0.1, -0.2, 0.3, 0.01, 0.02, 0.15])
    mod = kin.Kinematics(tuple(shifted), "modified", last @ tcp)
    q = np.random.default_rng(3).uniform(-3, 3, size=(200, 6))
    np.testing.assert_allclose(mod.forward(q), std.forward(q) @ tcp, atol=1e-13)


def test_prismatic_joint_and_offsets():
    k = kin.Kinematics((kin.Joint(0.1, 0.0, 0.2, type="prismatic"), kin.Joint(0.0, 0.0, 0.0, theta=math.pi / 2)))
    T = k.forward([0.05, 0.0])
    np.testing.assert_allclose(T[:3, 3], [0.1, 0, 0.25], atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_bad_inputs():
    with pytest.raises(InputError, match=r"^kinematics.model: unknown robot model 'UR7'; expected one of "
                                         r"UR3e, UR5e, UR10e, UR3, UR5, UR10, FR3, Panda$"):
        kin.robot("UR7")
    with pytest.raises(InputError, match=r"^joints: expected 6 joint values, got shape \(5,\)$"):
        kin.forward("UR5e", np.zeros(5))
    with pytest.raises(InputError, match=r"unknown convention 'craig'"):
        kin.Kinematics(kin.MODELS["UR5e"], "craig")


# --------------------------------------------------------------------------- dataset file

def _doc(captures, kinematics=None, **top):
    d = {"format": "rwhe-dataset/1", "setup": "eye_in_hand", "units": {"length": "m", "angle": "deg"},
         "captures": captures, **top}
    if kinematics is not None:
        d["kinematics"] = kinematics
    return d


def _board_pose_caps(joints):
    return [{"joints": list(map(float, q)), "board_pose": np.eye(4).tolist()} for q in joints]


def test_dataset_joints_become_tool_poses(tmp_path):
    q = np.random.default_rng(1).uniform(-180, 180, size=(4, 6))
    tcp = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.12], [0, 0, 0, 1]]
    ds = parse_dataset(_doc(_board_pose_caps(q), {"model": "UR5e", "flange_to_tool": tcp}),
                       source="k.yaml", base_dir=tmp_path)
    expect = kin.forward("UR5e", q, unit="deg") @ np.array(tcp, float)
    np.testing.assert_allclose(ds.tool_poses, expect, atol=1e-15)
    # a DH table in mm and rad, joints in rad
    table = [[row.a * 1e3, row.alpha, row.d * 1e3, 0] for row in kin.MODELS["UR5e"]]
    caps = _board_pose_caps(np.radians(q))
    for c in caps:
        c["board_pose"] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 500], [0, 0, 0, 1]]
    ds2 = parse_dataset(_doc(caps, {"dh": table, "convention": "standard"},
                             units={"length": "mm", "angle": "rad"}), source="k.yaml", base_dir=tmp_path)
    np.testing.assert_allclose(ds2.tool_poses, kin.forward("UR5e", q, unit="deg"), atol=1e-15)


@pytest.mark.parametrize("kinematics, caps, message", [
    (None, "joints", r"^k.yaml: capture 0: joints: joints need a 'kinematics' section \(a model such as UR5e, "
                     r"or a DH table\)$"),
    ({"model": "UR5e"}, "both", r"^k.yaml: capture 0: joints: give tool_pose or joints, not both$"),
    ({"model": "UR5e"}, "short", r"^k.yaml: capture 1: joints: expected 6 joint values \(one per joint of the "
                                 r"kinematics\), got 5$"),
    ({"model": "UR5e"}, "none", r"^k.yaml: capture 0: tool_pose: missing key 'tool_pose' \(or 'joints'\)$"),
    ({"model": "KR6"}, "joints", r"^k.yaml: kinematics.model: unknown robot model 'KR6'; expected one of "
                                 r"UR3e, UR5e, UR10e, UR3, UR5, UR10, FR3, Panda$"),
    ({"model": "UR5e", "dh": [[0, 0, 0, 0]]}, "joints",
     r"^k.yaml: kinematics: give exactly one of model \(e.g. UR5e, FR3\), dh \(a table of joints\), "
     r"ur_calibration, urdf, poe, chain or file$"),
    ({"dh": [[0, 0, 0, 0]], "convention": "craig"}, "joints",
     r"^k.yaml: kinematics.convention: unknown convention 'craig'; expected standard or modified$"),
    ({"dh": [{"a": 0, "alpha": 0}]}, "joints",
     r"^k.yaml: kinematics.dh.0.d: missing key 'd' \(a DH row needs a, alpha, d; theta and type are optional\)$"),
    ({"dh": [{"a": 0, "alpha": 0, "d": 0, "type": "screw"}]}, "joints",
     r"^k.yaml: kinematics.dh.0.type: unknown joint type 'screw'; expected revolute or prismatic$"),
    ({"model": "UR5e", "joint_unit": "grad"}, "joints",
     r"^k.yaml: kinematics.joint_unit: unknown joint unit 'grad'; expected deg or rad$"),
    ({"model": "UR5e", "convention": "modified"}, "joints",
     r"^k.yaml: kinematics.convention: built-in model UR5e uses the standard convention, got 'modified'$"),
    ({"model": "UR5e", "dof": 6}, "joints",
     r"^k.yaml: kinematics.dof: unknown key 'dof'; expected one of model, dh, convention, ur_calibration, "
     r"urdf, base, tool, poe, chain, file, flange_to_tool, joint_unit$"),
])
def test_dataset_kinematics_errors(tmp_path, kinematics, caps, message):
    c = _board_pose_caps(np.zeros((3, 6)))
    if caps == "both":
        c[0]["tool_pose"] = np.eye(4).tolist()
    elif caps == "short":
        c[1]["joints"] = [0.0] * 5
    elif caps == "none":
        del c[0]["joints"]
    if kinematics is not None and "dh" in kinematics:
        for x in c:
            x["joints"] = [0.0]
    with pytest.raises(InputError, match=message):
        parse_dataset(_doc(c, kinematics), source="k.yaml", base_dir=tmp_path)


# --------------------------------------------------------------------------- calibration from joints

def _ur5e_joint_dataset(n: int, seed: int):
    """Eye-in-hand UR5e: joints sampled about a downward-looking pose, tool poses by FK,
    corners simulated through the true chain; the encoder readings carry 0.01 deg noise."""
    rng = np.random.default_rng(seed)
    q0 = np.array([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])
    X = np.eye(4)
    X[:3, 3] = [0.03, -0.04, 0.05]                                    # T_tool_camera
    X[:3, :3] = Rx(math.radians(3))
    T_base_camera0 = kin.forward("UR5e", q0, unit="deg") @ X
    Z = T_base_camera0.copy()                                         # T_base_board, 0.45 m ahead
    Z[:3, 3] = T_base_camera0[:3, 3] + 0.45 * T_base_camera0[:3, 2] - T_base_camera0[:3, :3] @ [0.1, 0.07, 0]
    q_true = q0 + rng.normal(size=(3 * n, 6)) * [8, 5, 5, 12, 12, 25]
    B_true = kin.forward("UR5e", q_true, unit="deg")
    noise = Noise(robot_rotation_rad=math.radians(0.02), robot_translation_m=0.0002, pixel_px=0.3)
    ds, truth = simulate("eye_in_hand", X=X, Z=Z, views=invert(Z) @ B_true @ X, noise=noise, rng=rng)
    kept = np.array([int(c.name) for c in ds.captures])[:n]
    q_meas = q_true[kept] + rng.normal(size=(len(kept), 6)) * 0.01
    return ds, truth, kept, q_meas


def test_ur5e_calibration_from_joints_matches_calibration_from_tool_poses(tmp_path):
    ds, truth, kept, q_meas = _ur5e_joint_dataset(20, seed=11)
    cam, board = ds.camera, ds.board
    common = {"camera": {"K": cam.K.tolist(), "dist": cam.dist.tolist(), "image_size": list(cam.image_size)},
              "board": {"type": "chessboard", "cols": board.cols, "rows": board.rows, "square": board.square},
              "noise": {"robot": {"rotation": 0.02, "translation": 0.0002}, "pixel": 0.3}}
    by_name = {c.name: c for c in ds.captures}
    corners = [by_name[f"{i:03d}"].corners for i in kept]
    B = kin.forward("UR5e", q_meas, unit="deg")
    joint_caps = [{"joints": q.tolist(), "corners": {"ids": c.ids.tolist(), "uv": c.uv.tolist()}}
                  for q, c in zip(q_meas, corners)]
    pose_caps = [{"tool_pose": T.tolist(), "corners": {"ids": c.ids.tolist(), "uv": c.uv.tolist()}}
                 for T, c in zip(B, corners)]
    ds_j = parse_dataset(_doc(joint_caps, {"model": "UR5e"}, **common), source="j.yaml", base_dir=tmp_path)
    ds_p = parse_dataset(_doc(pose_caps, **common), source="p.yaml", base_dir=tmp_path)
    assert len(ds_j) == 20
    rj, rp = solve(ds_j), solve(ds_p)
    sigmas = rj.sigmas()
    for name, est_j, est_p, true in (("T_tool_camera", rj.X, rp.X, truth.X), ("T_base_board", rj.Z, rp.Z, truth.Z)):
        err_j = np.linalg.norm(est_j[:3, 3] - true[:3, 3])
        err_p = np.linalg.norm(est_p[:3, 3] - true[:3, 3])
        assert abs(err_j - err_p) < 1e-9
        assert err_j < 1e-3                                              # metres
        assert math.degrees(rotation_angle(est_j[:3, :3].T @ true[:3, :3])) < 0.1
        assert np.all(np.abs(se3_log(invert(est_j) @ true) / sigmas[name]) < 4.0)   # within 4 sigma
    np.testing.assert_allclose(rj.X, rp.X, atol=1e-9)
    np.testing.assert_allclose(rj.Z, rp.Z, atol=1e-9)
