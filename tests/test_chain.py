"""The internal kinematic chain: forward kinematics equal to the DH tables it comes from,
error parameters applied two ways alike, and its Jacobians against numerical ones."""

import math

import numpy as np
import pytest

from rwhe.errors import InputError
from rwhe.robot.chain import Chain, ChainJoint, from_dh
from rwhe.robot.kinematics import Joint, Kinematics, robot
from support.shared_data import dataset_path, needs

# Franka's published modified-DH table (a, alpha, d), flange d = 0.107 (franka_fr3_philnad/NOTES.md)
FR3 = [(0, 0, 0.333), (0, -math.pi / 2, 0), (0, math.pi / 2, 0.316), (0.0825, math.pi / 2, 0),
       (-0.0825, -math.pi / 2, 0.384), (0, math.pi / 2, 0), (0.088, math.pi / 2, 0)]


def _fr3() -> Kinematics:
    F = np.eye(4)
    F[2, 3] = 0.107
    return Kinematics(tuple(Joint(a, al, d) for a, al, d in FR3), "modified", F)


def _mixed(convention) -> Kinematics:
    """A chain with offsets, a prismatic joint and a tool offset, to exercise every branch."""
    F = np.eye(4)
    F[:3, 3] = [0.01, -0.02, 0.15]
    F[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    rows = (Joint(0.1, 0.3, 0.2, 0.1), Joint(0.05, -0.4, 0.3, -0.2, "prismatic"), Joint(0.2, 0.0, 0.0, 0.5),
            Joint(0.0, 1.2, 0.1, 0.0))
    return Kinematics(rows, convention, F)


def _q(dof, n=20, seed=0):
    return np.random.default_rng(seed).uniform(-2.5, 2.5, (n, dof))


@pytest.mark.parametrize("kin", [robot("UR5e"), robot("UR10"), _fr3(), _mixed("standard"), _mixed("modified")],
                         ids=["UR5e", "UR10", "FR3", "mixed-standard", "mixed-modified"])
def test_chain_of_a_dh_table_has_its_forward_kinematics(kin):
    # Kinematics.forward goes through the chain too, so both are checked against the DH rows'
    # own product, written out here: standard Rz(theta) Tz(d) Tx(a) Rx(alpha), modified
    # Rx(alpha) Tx(a) Rz(theta) Tz(d); a prismatic joint's value adds to d, a revolute one's to theta.
    q = _q(kin.dof)
    expect = np.empty((len(q), 4, 4))
    for n, qn in enumerate(q):
        T = np.eye(4)
        for j, qi in zip(kin.joints, qn):
            theta, d = (j.theta + qi, j.d) if j.type == "revolute" else (j.theta, j.d + qi)
            rows = ([_Rz(theta), _Tz(d), _Tx(j.a), _Rx(j.alpha)] if kin.convention == "standard"
                    else [_Rx(j.alpha), _Tx(j.a), _Rz(theta), _Tz(d)])
            for M in rows:
                T = T @ M
        expect[n] = T @ kin.T_flange_tool
    np.testing.assert_allclose(from_dh(kin).forward(q), expect, atol=1e-13)
    np.testing.assert_allclose(kin.forward(q), expect, atol=1e-13)
    np.testing.assert_allclose(kin.forward(np.degrees(q) * [1.0 if j.type == "revolute" else math.pi / 180
                                                           for j in kin.joints], unit="deg"), expect, atol=1e-13)


def _Rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _Rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _Tz(d):
    T = np.eye(4)
    T[2, 3] = d
    return T


def _Tx(a):
    T = np.eye(4)
    T[0, 3] = a
    return T


@needs("franka_fr3_philnad")
def test_fr3_nominal_matches_the_controller_tcp_of_the_real_set():
    folder = dataset_path("franka_fr3_philnad")
    q = np.loadtxt(folder / "joint_positions.csv", delimiter=",", skiprows=1)[:, 1:]
    tcp = np.loadtxt(folder / "tcp_poses.csv", delimiter=",", skiprows=1)[:, 1:].reshape(-1, 3, 4)
    T = from_dh(_fr3()).forward(q)
    Rz45 = np.eye(4)
    c = math.sqrt(0.5)
    Rz45[:2, :2] = [[c, -c], [c, c]]
    T = T @ Rz45
    # NOTES.md: FK(q) RotZ(+45 deg) matches the controller's TCP to 0.06 mm max
    assert np.abs(T[:, :3, 3] - tcp[:, :, 3]).max() < 1e-4
    assert np.abs(T[:, :3, :3] - tcp[:, :, :3]).max() < 2e-4


def test_perturbed_chain_equals_forward_with_params():
    chain = from_dh(_mixed("modified"))
    p = np.random.default_rng(1).normal(0, 0.01, chain.n_params)
    q = _q(chain.dof)
    np.testing.assert_allclose(chain.perturbed(p).forward(q), chain.forward(q, p), atol=1e-14)
    assert not np.allclose(chain.forward(q, p), chain.forward(q), atol=1e-4)


def _numerical(f, x, eps=1e-7):
    import gtsam

    T0 = f(x)
    cols = []
    for k in range(len(x)):
        dx = np.zeros(len(x))
        dx[k] = eps
        Tp, Tm = f(x + dx), f(x - dx)
        cols.append((gtsam.Pose3.Logmap(gtsam.Pose3(np.linalg.inv(T0) @ Tp))
                     - gtsam.Pose3.Logmap(gtsam.Pose3(np.linalg.inv(T0) @ Tm))) / (2 * eps))
    return np.array(cols).T


@pytest.mark.parametrize("kin", [robot("UR5e"), _mixed("standard")], ids=["UR5e", "mixed"])
def test_jacobians_match_numerical_ones(kin):
    chain = from_dh(kin)
    p = np.random.default_rng(2).normal(0, 0.02, chain.n_params)
    q = _q(chain.dof, n=3, seed=3)
    T, J_p, J_q = chain.forward(q, p, jacobians=True)
    np.testing.assert_allclose(T, chain.forward(q, p), atol=1e-15)
    for k in range(len(q)):
        np.testing.assert_allclose(J_p[k], _numerical(lambda x: chain.forward(q[k], x), p), atol=1e-6)
        np.testing.assert_allclose(J_q[k], _numerical(lambda x: chain.forward(x, p), q[k]), atol=1e-6)


def test_dict_round_trip_is_exact():
    chain = from_dh(_mixed("standard")).perturbed(np.full(28, 1e-3))
    back = Chain.from_dict(chain.to_dict())
    q = _q(chain.dof)
    np.testing.assert_array_equal(back.forward(q), chain.forward(q))


def test_bad_joint_is_refused_with_the_field():
    with pytest.raises(InputError, match="a joint axis must be a non-zero 3-vector") as e:
        ChainJoint(np.eye(4), [0, 0, 0])
    assert e.value.field == "kinematics.chain.axis"
    bad = np.eye(4)
    bad[0, 0] = 2
    with pytest.raises(InputError, match="is not a rigid transform"):
        ChainJoint(bad)
    with pytest.raises(InputError, match="expected 6 joint values, got shape"):
        from_dh(robot("UR5e")).forward(np.zeros(5))


def test_dataset_keeps_the_joint_readings_in_si_and_the_nominal_chain(tmp_path):
    import yaml

    from rwhe.datasets.format import read_dataset

    caps = [{"joints": [10 + i, 20, 30 * i, 40, 50, 60], "board_pose": np.eye(4).tolist()} for i in range(3)]
    p = tmp_path / "j.yaml"
    p.write_text(yaml.safe_dump({"format": "rwhe-dataset/1", "setup": "eye_in_hand",
                                 "kinematics": {"model": "UR5e", "joint_unit": "deg"}, "captures": caps}))
    ds = read_dataset(p)
    np.testing.assert_allclose(ds.captures[2].joints, np.radians([12, 20, 60, 40, 50, 60]), rtol=1e-15)
    for c in ds.captures:
        np.testing.assert_allclose(ds.kinematics.forward(c.joints), c.tool_pose, atol=1e-15)
