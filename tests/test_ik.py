"""Joint readings from tool poses (rwhe.robot.ik): the closed form of Universal Robots' arms on each of its
eight branches, refined on the chain, against forward kinematics."""

import math

import numpy as np
import pytest

from rwhe.geometry import inverse, se3_log
from rwhe.robot import ik
from rwhe.robot.kinematics import MODELS, robot

UR = [m for m in MODELS if m.startswith("UR")]


def _wrapped(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def _pose_error(chain, Q, T):
    return max(np.linalg.norm(se3_log(inverse(F) @ Ti)) for F, Ti in zip(chain.forward(Q), T))


@pytest.mark.parametrize("model", UR)
def test_every_branch_reaches_the_pose_and_one_is_the_readings(model):
    """200 random joint vectors: every solution any branch gives reproduces the tool pose to 1e-9, and the
    readings themselves are among them (the branch of their signs) to 1e-8 rad."""
    chain = robot(model).chain
    rng = np.random.default_rng(1)
    Q = rng.uniform(-math.pi, math.pi, (200, 6))
    T = chain.forward(Q)
    found = np.zeros(len(Q), bool)
    for b in ik.BRANCHES:
        Qb = ik.joints_from_tool_poses(chain, T, b)
        ok = np.all(np.isfinite(Qb), axis=1)
        assert ok.sum() > 100
        assert _pose_error(chain, Qb[ok], T[ok]) < 1e-9
        found |= np.max(np.abs(_wrapped(Qb - Q)), axis=1) < 1e-8
    assert found.all()


def test_the_branch_of_a_reading_is_that_of_its_signs():
    """The wrist sign is joint 5's, the elbow sign joint 3's; the eight branches are eight different solutions."""
    chain = robot("UR5e").chain
    q = np.array([0.4, -1.2, 1.1, -1.5, 1.3, 0.2])
    T = chain.forward(q[None])
    sols = {b: ik.joints_from_tool_poses(chain, T, b)[0] for b in ik.BRANCHES}
    mine = [b for b, s in sols.items() if np.max(np.abs(_wrapped(s - q))) < 1e-9]
    assert len(mine) == 1 and mine[0][1:] == (1, 1)               # q5 > 0: wrist +; q3 > 0: elbow +
    distinct = {tuple(np.round(_wrapped(s), 6)) for s in sols.values()}
    assert len(distinct) == 8


def test_a_chain_near_the_table_and_a_tool_offset():
    """A chain off the published table by 0.5 mm / 0.05 deg per joint (a calibration file's), with a TCP:
    the closed form on the table, Newton on the chain, recovers the readings to 1e-9 rad."""
    from rwhe.datasets.synthetic_kinematics import true_parameters
    from rwhe.geometry import se3_exp

    tcp = se3_exp(np.array([0.1, -0.2, 0.3, 0.01, 0.02, 0.15]))
    nominal = robot("UR10e", T_flange_tool=tcp).chain
    chain = nominal.perturbed(true_parameters(nominal, np.random.default_rng(3)))
    rng = np.random.default_rng(4)
    Q = np.c_[rng.uniform(-2, 2, (50, 2)), rng.uniform(0.3, 2.5, 50), rng.uniform(-2, 2, 50),
              rng.uniform(0.3, 2.5, 50), rng.uniform(-2, 2, 50)]
    T = chain.forward(Q)
    got = np.full_like(Q, np.nan)
    for b in ik.BRANCHES:
        Qb = ik.joints_from_tool_poses(chain, T, b, table=MODELS["UR10e"])
        hit = np.max(np.abs(_wrapped(Qb - Q)), axis=1) < 1e-9
        got[hit] = Qb[hit]
    assert np.all(np.isfinite(got))


def test_no_solution_at_a_singularity_or_out_of_reach():
    chain = robot("UR5e").chain
    T = chain.forward(np.array([[0.3, -1.0, 1.0, -1.0, 0.0, 0.5]]))       # q5 = 0: the wrist singularity
    sols = [ik.joints_from_tool_poses(chain, T, b)[0] for b in ik.BRANCHES]
    assert sum(np.isnan(s).all() for s in sols) == 4                     # its shoulder's four: none
    assert all(abs(math.sin(s[4])) > 0.1 for s in sols if np.isfinite(s).all())    # the other shoulder's
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]                                          # 3 m from a 0.85 m arm
    assert all(np.isnan(ik.joints_from_tool_poses(chain, far[None], b)).all() for b in ik.BRANCHES)


def test_only_universal_robots_chains():
    assert ik.joints_from_tool_poses(robot("FR3").chain, np.eye(4)[None], ik.BRANCHES[0]) is None
    assert ik.ur_table(robot("UR5").chain) == MODELS["UR5"]
    assert ik.ur_table(robot("Panda").chain) is None
    assert ik.branch_name((1, -1, 1)) == "shoulder +, wrist -, elbow +"
