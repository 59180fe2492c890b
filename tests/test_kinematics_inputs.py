"""Kinematics forms where users give them: the dataset file's kinematics section (every form,
every bad input one error naming the file and the field), ``rwhe convert`` writing a result's
calibrated chain back as the original's form, and the readers of the two real sets with joints."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from test_kinematics_forms import UR5E_YAML, _panda_urdf, _ur_urdf

from rwhe.cli import main
from rwhe.datasets.format import parse_dataset
from rwhe.errors import InputError
from rwhe.io.formats.kinematics import read_kinematics_source
from rwhe.robot import poe, ur
from rwhe.robot.chain import Chain, from_dh
from rwhe.robot.kinematics import robot
from support.shared_data import dataset_path, needs


def _doc(kinematics, joints, **top):
    caps = [{"joints": list(map(float, q)), "board_pose": np.eye(4).tolist()} for q in joints]
    return {"format": "rwhe-dataset/1", "setup": "eye_in_hand", "units": {"length": "m", "angle": "rad"},
            "kinematics": kinematics, "captures": caps, **top}


def _q(dof, n=4, seed=2):
    return np.random.default_rng(seed).uniform(-2.5, 2.5, (n, dof))


def _tool(ds):
    return np.array([c.tool_pose for c in ds.captures])


def test_every_form_in_the_dataset_file(tmp_path):
    (tmp_path / "ur.yaml").write_text(yaml.safe_dump(UR5E_YAML))
    (tmp_path / "ur.urdf").write_text(_ur_urdf(UR5E_YAML))
    (tmp_path / "panda.urdf").write_text(_panda_urdf())
    (tmp_path / "calibration.conf").write_text("[mounting]\n" + "".join(
        f"{k} = [ 0, 0, 0, 0, 0, 0]\n" for k in ur.DELTA_KEYS))
    q6, q7 = _q(6), _q(7)
    tcp = np.eye(4)
    tcp[2, 3] = 0.2
    ur5e = robot("UR5e").forward(q6) @ tcp
    cases = [({"ur_calibration": "ur.yaml"}, q6, ur5e, 1e-9),
             ({"ur_calibration": "calibration.conf", "model": "UR5e"}, q6, ur5e, 1e-15),
             ({"urdf": "ur.urdf", "base": "base_link_inertia", "tool": "tool0"}, q6, ur5e, 1e-9),
             ({"model": "FR3"}, q7, robot("FR3").forward(q7) @ tcp, 1e-15),
             ({"urdf": "panda.urdf", "base": "panda_link0", "tool": "panda_link8"}, q7,
              robot("Panda").forward(q7) @ tcp, 1e-13)]
    S, M = poe.poe_of_chain(from_dh(robot("UR10e")))
    cases.append(({"poe": {"screws": S.tolist(), "home": M.tolist()}}, q6, robot("UR10e").forward(q6) @ tcp, 1e-13))
    chain = from_dh(robot("UR3"))
    (tmp_path / "result.json").write_text(json.dumps({"format": "rwhe-result/1", "kinematics": chain.to_dict()}))
    cases.append(({"chain": "result.json"}, q6, robot("UR3").forward(q6) @ tcp, 1e-13))
    cases.append(({"chain": chain.to_dict()}, q6, robot("UR3").forward(q6) @ tcp, 1e-13))
    for k, q, expect, tol in cases:
        ds = parse_dataset(_doc({**k, "flange_to_tool": tcp.tolist()}, q), source="d.yaml", base_dir=tmp_path)
        assert np.abs(_tool(ds) - expect).max() <= tol, k
        np.testing.assert_allclose(ds.kinematics.forward(np.array([c.joints for c in ds.captures])), _tool(ds),
                                   atol=1e-15)


def test_poe_lengths_follow_the_units(tmp_path):
    S, M = poe.poe_of_chain(from_dh(robot("UR5e")))
    Smm, Mmm = S.copy(), M.copy()
    Smm[:, 3:] *= 1e3
    Mmm[:3, 3] *= 1e3
    q = _q(6)
    ds = parse_dataset(_doc({"poe": {"screws": Smm.tolist(), "home": Mmm.tolist()}}, q,
                            units={"length": "mm", "angle": "rad"}), source="d.yaml", base_dir=tmp_path)
    np.testing.assert_allclose(_tool(ds), robot("UR5e").forward(q), atol=1e-12)


@pytest.mark.parametrize("kinematics, message", [
    ({"urdf": "none.urdf"}, r"^d.yaml: kinematics.urdf: no such file '.*none.urdf'$"),
    ({"urdf": "bad.urdf"}, r"^.*bad.urdf: urdf: a URDF with a DOCTYPE or entity declarations is refused"),
    ({"urdf": "panda.urdf", "base": "panda_link0", "tool": "hand"}, r"^.*panda.urdf: tool: no link 'hand' in the "
                                                                    r"URDF$"),
    ({"ur_calibration": "calibration.conf"}, r"^d.yaml: kinematics.model: calibration.conf holds deltas to a "
                                             r"model's nominal table: give model, one of UR3e, UR5e, UR10e, UR3, UR5, "
                                             r"UR10$"),
    ({"ur_calibration": "calibration.conf", "model": "FR3"}, r"^d.yaml: kinematics.model: calibration.conf holds "
                                                             r"deltas to a model's nominal table: give the model"),
    ({"ur_calibration": "short.conf", "model": "UR5"}, r"^.*short.conf: delta_d: line 3: expected six finite "
                                                       r"numbers, got 5$"),
    ({"ur_calibration": "bad_ur.yaml"}, r"^.*bad_ur.yaml: kinematics.wrist_3.yaw: missing key 'yaw'$"),
    ({"model": "UR5e", "base": "x"}, r"^d.yaml: kinematics.base: base names a URDF link: only with urdf$"),
    ({"model": "FR3", "convention": "standard"}, r"^d.yaml: kinematics.convention: built-in model FR3 uses the "
                                                 r"modified convention, got 'standard'$"),
    ({"urdf": "panda.urdf", "poe": {}}, r"^d.yaml: kinematics: give exactly one of model"),
    ({"poe": {"screws": [[0, 0, 1, 0, 0, 0]] * 5 + [[0, 0, 3, 0, 0, 0]], "home": np.eye(4).tolist()}},
     r"^d.yaml: kinematics.poe.screws.5: \|w\| = 3, \|v\| = 0: a revolute joint has \|w\| = 1"),
    ({"poe": {"screws": [[0, 0, 1, 0, 0, 0]] * 6}}, r"^d.yaml: kinematics.poe.home: missing key 'home'$"),
    ({"chain": {"chain": "x"}}, r"^d.yaml: kinematics.chain: expected a chain: \{chain: \[\{origin, axis, offset, "
                                r"type\}, ...\], flange_to_tool\}$"),
    ({"chain": {"chain": [{"origin": np.eye(4).tolist(), "axis": [0, 0, 0]}] * 6}},
     r"^d.yaml: kinematics.chain.axis: a joint axis must be a non-zero 3-vector"),
    ({"file": "kin.yaml"}, r"^.*kin.yaml: kinematics.file: a kinematics file may not name another one$"),
])
def test_bad_kinematics_is_one_clear_error(tmp_path, kinematics, message):
    (tmp_path / "bad.urdf").write_text('<!DOCTYPE r [<!ENTITY a "b">]><robot/>')
    (tmp_path / "panda.urdf").write_text(_panda_urdf())
    (tmp_path / "calibration.conf").write_text("[mounting]\n" + "".join(f"{k} = [0, 0, 0, 0, 0, 0]\n"
                                                                        for k in ur.DELTA_KEYS))
    (tmp_path / "short.conf").write_text("[mounting]\ndelta_theta = [0, 0, 0, 0, 0, 0]\ndelta_d = [1, 2, 3, 4, 5]\n")
    bad = json.loads(json.dumps(UR5E_YAML))
    del bad["kinematics"]["wrist_3"]["yaw"]
    (tmp_path / "bad_ur.yaml").write_text(yaml.safe_dump(bad))
    (tmp_path / "kin.yaml").write_text(yaml.safe_dump({"kinematics": {"file": "kin.yaml"}}))
    with pytest.raises(InputError, match=message):
        parse_dataset(_doc(kinematics, _q(6)), source="d.yaml", base_dir=tmp_path)


# --------------------------------------------------------------------------- rwhe convert

def _calibrated(chain: Chain, seed=3) -> Chain:
    p = np.random.default_rng(seed).normal(0, 5e-4, chain.n_params)
    p[:6] = 0
    return chain.perturbed(p)


def test_convert_writes_a_calibrated_chain_back_as_the_original_form(tmp_path, capsys):
    (tmp_path / "panda.urdf").write_text(_panda_urdf())
    (tmp_path / "ur.yaml").write_text(yaml.safe_dump(UR5E_YAML))
    (tmp_path / "ds.yaml").write_text(yaml.safe_dump({"kinematics": {"model": "FR3"}}))
    fr3 = _calibrated(read_kinematics_source(tmp_path / "panda.urdf", base="panda_link0", tool="panda_link8")[0])
    ur5e = _calibrated(read_kinematics_source(tmp_path / "ur.yaml")[0])
    for name, chain in (("fr3.json", fr3), ("ur.json", ur5e)):
        (tmp_path / name).write_text(json.dumps({"format": "rwhe-result/1", "kinematics": chain.to_dict()}))
    q7, q6 = _q(7, 30), _q(6, 30)
    cases = [("fr3.json", "out.urdf", ["--kinematics", "panda.urdf", "--base-link", "panda_link0",
                                       "--tool-link", "panda_link8"], fr3, q7),
             ("fr3.json", "mdh.yaml", ["--kinematics", "ds.yaml"], fr3, q7),
             ("fr3.json", "poe.yaml", ["--to", "poe"], fr3, q7),
             ("ur.json", "ur_out.yaml", ["--kinematics", "ur.yaml"], ur5e, q6),
             ("ur.json", "dh.yaml", ["--to", "dh"], ur5e, q6),
             ("ur.json", "calibration.conf", ["--model", "UR5e"], ur5e, q6)]
    for src, out, extra, chain, q in cases:
        extra = [str(tmp_path / e) if e.endswith((".urdf", ".yaml")) else e for e in extra]
        assert main(["convert", str(tmp_path / src), str(tmp_path / out), *extra]) == 0, out
        kw = {"base": "panda_link0", "tool": "panda_link8"} if out.endswith("urdf") else {}
        back, form = read_kinematics_source(tmp_path / out, model="UR5e", **kw)
        np.testing.assert_allclose(back.forward(q), chain.forward(q), atol=1e-12, err_msg=out)
    assert read_kinematics_source(tmp_path / "mdh.yaml")[1].table.convention == "modified"
    written = yaml.safe_load((tmp_path / "ur_out.yaml").read_text())["kinematics"]
    assert written["hash"].startswith("calib_") and written["hash"] != UR5E_YAML["kinematics"]["hash"]
    assert "panda_hand_tcp" in (tmp_path / "out.urdf").read_text()      # the rest of the URDF is kept
    capsys.readouterr()
    assert main(["convert", str(tmp_path / "fr3.json"), str(tmp_path / "x.yaml"), "--kinematics",
                 str(tmp_path / "ur.yaml")]) == 2
    err = capsys.readouterr().err
    assert "fr3.json: kinematics.chain: a Universal Robots kinematics file holds six revolute joints" in err


def test_convert_refuses_a_result_without_kinematics(tmp_path, capsys):
    (tmp_path / "r.json").write_text(json.dumps({"format": "rwhe-result/1"}))
    assert main(["convert", str(tmp_path / "r.json"), str(tmp_path / "o.urdf")]) == 2
    assert "r.json: kinematics.chain: the result holds no kinematics.chain" in capsys.readouterr().err


# --------------------------------------------------------------------------- the two real sets

@needs("franka_fr3_philnad")
def test_fr3_reader_joints_chain_and_board_poses():
    from rwhe.datasets.public import load_public
    from rwhe.setups import invert

    folder = dataset_path("franka_fr3_philnad")
    ds = load_public(folder)
    q = np.loadtxt(folder / "joint_positions.csv", delimiter=",", skiprows=1)[:, 1:]
    cam = np.loadtxt(folder / "camera_poses.csv", delimiter=",", skiprows=1)[:, 1:].reshape(-1, 3, 4)
    tcp = np.loadtxt(folder / "tcp_poses.csv", delimiter=",", skiprows=1)[:, 1:].reshape(-1, 3, 4)
    assert len(ds) == 114 and ds.setup.value == "eye_in_hand" and ds.kinematics.name == "FR3"
    J = np.array([c.joints for c in ds.captures])
    np.testing.assert_array_equal(J, q)
    T = ds.kinematics.forward(J)
    np.testing.assert_array_equal(T, _tool(ds))
    Rz45 = np.eye(4)
    c = math.sqrt(0.5)
    Rz45[:2, :2] = [[c, -c], [c, c]]
    # NOTES.md: the controller's TCP is FK(q) RotZ(+45 deg), to 0.06 mm / 0.006 deg
    assert np.abs((T @ Rz45)[:, :3, 3] - tcp[:, :, 3]).max() < 1e-4
    assert np.abs((T @ Rz45)[:, :3, :3] - tcp[:, :, :3]).max() < 2e-4
    B = np.tile(np.eye(4), (114, 1, 1))
    B[:, :3] = cam
    np.testing.assert_allclose(np.array([c.board_pose for c in ds.captures]), invert(B), atol=1e-12)


@needs("positioner_industrial_calibration")
def test_positioner_reader_chain_is_the_classical_dh_of_the_upstream_example():
    from rwhe.datasets.public import load_public
    from rwhe.poses import quat_to_matrix

    folder = dataset_path("positioner_industrial_calibration")
    ds = load_public(folder)
    assert len(ds) == 205 and ds.setup.value == "eye_to_hand" and ds.kinematics.dof == 2
    kin = yaml.safe_load((folder / "nominal_kinematics.yaml").read_text())["target_chain"]
    meas = yaml.safe_load((folder / "measurements.yaml").read_text())
    b = kin["base_transform"]
    base = np.eye(4)
    base[:3, :3] = quat_to_matrix([b["qw"], b["qx"], b["qy"], b["qz"]], "wxyz")
    base[:3, 3] = b["x"], b["y"], b["z"]

    def link(d, theta, r, alpha):      # dh_chain.h: TransZ(d) RotZ(theta) TransX(r) RotX(alpha)
        Tz, Rz, Tx, Rx = np.eye(4), np.eye(4), np.eye(4), np.eye(4)
        Tz[2, 3], Tx[0, 3] = d, r
        Rz[:2, :2] = [[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]]
        Rx[1:3, 1:3] = [[math.cos(alpha), -math.sin(alpha)], [math.sin(alpha), math.cos(alpha)]]
        return Tz @ Rz @ Tx @ Rx

    for cap, key in zip(ds.captures, sorted(meas)):
        m = meas[key]
        T = base.copy()
        for qi, j in zip(m["target_joints"], kin["dh_transforms"]):
            T = T @ link(j["d"], j["theta"] + qi, j["r"], j["alpha"])
        np.testing.assert_allclose(cap.tool_pose, T, atol=1e-14)
        np.testing.assert_array_equal(cap.joints, m["target_joints"])
        p = m["pose"]
        np.testing.assert_allclose(cap.board_pose[:3, 3], [p["x"], p["y"], p["z"]], atol=0)
    assert cap.name == sorted(meas)[-1]
