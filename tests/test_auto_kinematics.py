"""``robot_errors="auto"`` with joint readings (rwhe.estimation.auto_kinematics): the Savage-Dickey log
Bayes factor against the exact evidence of a linear-Gaussian model, the kinematics taken where the chain
is off nominal and refused where it is not, and what the record says."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from rwhe.datasets.synthetic_kinematics import simulate_kinematic
from rwhe.estimation.auto_kinematics import auto_kinematics_applies, log_bayes_factor
from rwhe.estimation.batch import SolveOptions, solve
from rwhe.estimation.robot_field import AUTO_LOG_BF
from rwhe.geometry import inverse, se3_log
from rwhe.problem import Noise
from support.shared_data import dataset_path, needs


def _log_normal(y, C):
    L = np.linalg.cholesky(C)
    z = np.linalg.solve(L, y)
    return -0.5 * z @ z - np.sum(np.log(np.diag(L))) - 0.5 * len(y) * math.log(2 * math.pi)


@pytest.mark.parametrize("true_scale", [0.0, 1.0, 3.0])
def test_log_bayes_factor_is_the_exact_evidence_ratio_of_nested_linear_models(true_scale):
    """y = J x + K p + e, x ~ N(0, 100^2) shared, p ~ N(0, P): the log marginal likelihood of y with p
    free minus that with p = 0, exactly (both Gaussian in y), equals log_bayes_factor of p's posterior."""
    rng = np.random.default_rng(int(true_scale * 10) + 1)
    m, nx, k = 40, 5, 4
    J, K = rng.normal(size=(m, nx)), rng.normal(size=(m, k))
    tol = np.array([0.5, 1.0, 2.0, 0.3])
    R = np.diag(rng.uniform(0.5, 2.0, size=m))
    Sx = 100.0 ** 2 * np.eye(nx)
    p_true = true_scale * tol * rng.normal(size=k)
    y = J @ rng.normal(size=nx) + K @ p_true + rng.multivariate_normal(np.zeros(m), R)
    exact = _log_normal(y, J @ Sx @ J.T + K @ np.diag(tol ** 2) @ K.T + R) - _log_normal(y, J @ Sx @ J.T + R)
    # p's posterior with x marginalised: information K^T W K + P^-1, W = (R + J Sx J^T)^-1
    W = np.linalg.inv(R + J @ Sx @ J.T)
    S = np.linalg.inv(K.T @ W @ K + np.diag(1 / tol ** 2))
    mu = S @ K.T @ W @ y
    kin = SimpleNamespace(params=np.r_[mu, 0.0], free=np.array([True] * k + [False]), covariance=S,
                          tolerance=np.r_[tol, 1.0])
    assert log_bayes_factor(kin) == pytest.approx(exact, abs=1e-6)


def test_log_bayes_factor_without_a_covariance_is_none():
    kin = SimpleNamespace(params=np.zeros(2), free=np.ones(2, bool), covariance=None, tolerance=np.ones(2))
    assert log_bayes_factor(kin) is None
    assert log_bayes_factor(None) is None


def test_auto_takes_the_kinematics_of_a_chain_off_nominal():
    """A UR5e whose every joint is off by 0.05 deg / 0.5 mm, tool poses from the nominal table: auto
    calibrates the kinematics (the chain carries the error to every pose), and X is nearer the truth than
    with the nominal chain's tool poses (the independent model)."""
    ds, tr = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    assert auto_kinematics_applies(ds, SolveOptions(robot_errors="auto"))
    r = solve(ds, robot_errors="auto")
    rec = r.extra["robot_errors"]
    assert rec["model"] == "kinematics" and rec["kinematics_mode"] == "geometric"
    assert rec["log_bayes_factor_kinematics"] > AUTO_LOG_BF
    assert r.kinematics is not None and r.kinematics.mode == "geometric"
    from rwhe.cli.report import format_result
    line = [ln for ln in format_result(r).splitlines() if ln.startswith("robot errors:")]
    assert line == [f"robot errors: kinematics; log Bayes factor of the calibrated kinematics against the nominal "
                    f"chain {rec['log_bayes_factor_kinematics']:+.1f} (above +3: calibrated)"]
    assert r.options["robot_errors"] == "auto" and r.options["calibrate_kinematics"] is None   # what was asked
    nominal = solve(ds, robot_errors="independent")

    def err(res):
        return np.linalg.norm(se3_log(inverse(tr.X) @ res.X)[3:])
    assert err(r) < 0.5 * err(nominal)


def test_auto_keeps_the_nominal_chain_where_it_is_right():
    """The same robot with its nominal table exact: the data do not ask for other kinematics (log Bayes
    factor below auto's bar: the parameters' prior volume against the fit they add); auto solves with the
    nominal chain's tool poses, and the record keeps the factor."""
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=12, rotation_deg=0.0, translation_m=0.0,
                               noise=Noise(pixel_px=0.3, joint_rad=math.radians(0.005)))
    r = solve(ds, robot_errors="auto")
    rec = r.extra["robot_errors"]
    assert rec["model"] in ("independent", "correlated")
    assert rec["log_bayes_factor_kinematics"] < AUTO_LOG_BF
    assert r.kinematics is None


def test_auto_with_kinematics_only_where_it_can():
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=8, seed=13)
    assert not auto_kinematics_applies(ds, SolveOptions(robot_errors="independent"))
    assert not auto_kinematics_applies(ds, SolveOptions(robot_errors="auto", method="nonlinear"))
    assert not auto_kinematics_applies(ds, SolveOptions(robot_errors="auto", calibrate_kinematics="offsets"))
    caps = list(ds.captures)
    from dataclasses import replace
    caps[2] = replace(caps[2], joints=None)
    assert not auto_kinematics_applies(ds.replace(captures=tuple(caps)), SolveOptions(robot_errors="auto"))
    assert not auto_kinematics_applies(ds.replace(kinematics=None), SolveOptions(robot_errors="auto"))


@pytest.mark.parametrize("off", [False, True])
def test_joint_noise_too_tight_is_raised_before_the_choice(off):
    """Joints read with 0.04 deg of noise, 0.005 deg given: under the given noise any chain fits the readings
    better than the nominal one.  auto first raises the joint noise to the kinematic fit's (never lowers
    it): an exact chain then keeps the nominal chain, a chain off nominal is calibrated, and X is as near the
    truth as with the nominal chain's tool poses or nearer."""
    ds, tr = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=12, joint_sigma_deg=0.04,
                                rotation_deg=0.05 if off else 0.0, translation_m=5e-4 if off else 0.0,
                                noise=Noise(pixel_px=0.3, joint_rad=math.radians(0.005)))
    r = solve(ds, robot_errors="auto")
    rec = r.extra["robot_errors"]
    nominal = solve(ds, robot_errors="independent")

    def err(res):
        return np.linalg.norm(se3_log(inverse(tr.X) @ res.X)[3:])
    if off:
        assert rec["model"] == "kinematics" and rec["joint_noise_scale"] > 3
        assert err(r) < 0.3 * err(nominal)
    else:
        assert rec["model"] == "independent" and rec["log_bayes_factor_kinematics"] < 0
        assert err(r) == err(nominal)


def test_auto_with_kinematics_without_covariance_is_a_kinematic_solve_without_it():
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    r = solve(ds, robot_errors="auto", covariance=False)
    assert r.extra["robot_errors"]["model"] == "kinematics"
    assert r.covariance is None and r.kinematics.covariance is None and r.kinematics.covariance_xzp is None
    assert r.options["covariance"] is False


def test_the_incremental_outlier_pass_judges_by_the_session_model():
    """--incremental solves the tool poses as read, whatever robot_errors says: its batch outlier pass must not
    judge the captures through calibrated kinematics (a capture whose joints, not its tool pose, are off would
    be dropped)."""
    from dataclasses import replace

    from rwhe.estimation.session import calibrate_incremental
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=20, seed=3)
    caps = list(ds.captures)
    q = caps[5].joints.copy()
    q[2] += math.radians(1.0)
    caps[5] = replace(caps[5], joints=q)
    bad = ds.replace(captures=tuple(caps))
    assert [o[0] for o in solve(bad, robot_errors="auto").outliers] == [caps[5].name]     # by the kinematics
    r = calibrate_incremental(bad, SolveOptions(robot_errors="auto"))
    assert [o[0] for o in r.outliers] == []


def test_captures_without_names_are_judged_capture_by_capture():
    """Captures built through the API may all be named "": the joint fit takes each capture's own readings
    (not the last of a name), so the choice is the named data's."""
    from dataclasses import replace

    from rwhe.estimation.auto_kinematics import joint_fit
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=20, seed=11)
    anon = ds.replace(captures=tuple(replace(c, name="") for c in ds.captures))
    named, unnamed = solve(ds, robot_errors="auto"), solve(anon, robot_errors="auto")
    assert unnamed.extra["robot_errors"]["model"] == named.extra["robot_errors"]["model"] == "kinematics"
    assert joint_fit(unnamed, anon) == pytest.approx(joint_fit(named, ds), rel=1e-9)


@needs("franka_fr3_philnad")
def test_fr3_folder_with_auto_takes_its_kinematics_and_predicts_from_joints(tmp_path, capsys):
    """The public FR3 folder (joints and Franka's nominal table): `rwhe calibrate --robot-errors auto` calibrates
    the kinematics (the chain is off nominal by far more than its prior volume costs), says so, and predicts
    the folder's own captures from their joint readings within the calibrated model's error (held out 1.0-1.1
    mm, docs/benchmarks.md; the nominal chain's tool poses: 8 mm)."""
    import json
    import re

    from rwhe.cli import main
    from rwhe.datasets.public_more import load_franka_fr3

    folder = dataset_path("franka_fr3_philnad")
    out, pred = tmp_path / "r.json", tmp_path / "p.json"
    assert main(["calibrate", str(folder), "--robot-errors", "auto", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    m = re.search(r"robot errors: kinematics; log Bayes factor of the calibrated kinematics against the nominal "
                  r"chain \+(\d+)\.\d \(above \+3: calibrated\)", text)
    assert m and int(m.group(1)) > 100
    assert main(["predict", str(out), str(folder), "--out", str(pred)]) == 0
    doc = json.loads(pred.read_text())
    ds = load_franka_fr3(folder)
    err = [1e3 * np.linalg.norm(np.asarray(c["T_camera_board"])[:3, 3] - d.board_pose[:3, 3])
           for c, d in zip(doc["captures"], ds.captures)]
    assert np.sqrt(np.mean(np.square(err))) < 3.0


def _tool_poses_only(ds):
    from dataclasses import replace
    return ds.replace(captures=tuple(replace(c, joints=None) for c in ds.captures))


def test_auto_recovers_the_readings_of_a_named_universal_robots_model():
    """The chain off nominal of the test above, its captures' joints left out (tool poses as the controller
    reports them, the model named): auto recovers the readings on each branch of the UR5e's inverse kinematics,
    calibrates the branch whose chain fits the corrected tool poses best, which is the readings' (its factor
    less log 4 for the four branches tried), and X is as near the truth as from the readings themselves (0.66
    mm from the nominal chain's tool poses).  The result predicts from tool poses: through the recovered
    readings on its branch."""
    from rwhe.estimation.validation import predict
    from rwhe.robot.ik import joints_from_tool_poses

    ds, tr = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    tools = _tool_poses_only(ds)
    assert auto_kinematics_applies(tools, SolveOptions(robot_errors="auto"))
    r = solve(tools, robot_errors="auto")
    rec = r.extra["robot_errors"]
    assert rec["model"] == "kinematics" and r.kinematics is not None
    ik = rec["joints_from_tool_poses"]
    misfit = ik["joint_chi2_per_dof_branches"]
    assert ik["branches"] == len(misfit) == len(ik["log_bayes_factor_branches"]) == 4
    assert misfit[ik["branch"]] == min(misfit.values())
    Q_true = np.stack([c.joints for c in ds.captures])
    T = np.stack([c.tool_pose for c in ds.captures])
    Q = joints_from_tool_poses(ds.kinematics, T, tuple(ik["signs"]))
    assert np.abs(np.angle(np.exp(1j * (Q - Q_true)))).max() < 1e-9          # the readings' own branch
    assert rec["log_bayes_factor_kinematics"] == pytest.approx(
        ik["log_bayes_factor_branches"][ik["branch"]] - math.log(4), abs=1e-6)
    assert rec["log_bayes_factor_kinematics"] > AUTO_LOG_BF

    def err(res):
        return np.linalg.norm(se3_log(inverse(tr.X) @ res.X)[3:])
    assert err(r) < 0.2 * err(solve(ds, robot_errors="independent"))
    assert err(r) == pytest.approx(err(solve(ds, robot_errors="auto")), rel=1e-6)     # as from the readings
    by_pose, by_joints = predict(r, T), predict(r, None, joints=Q)
    assert np.abs(by_pose.T_camera_board - by_joints.T_camera_board).max() < 1e-12
    assert np.abs(by_pose.covariance - by_joints.covariance).max() < 1e-15
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]
    with pytest.raises(ValueError, match=r"tool pose 1: no joint readings on the result's branch \(shoulder"):
        predict(r, np.stack([T[0], far]))


def test_auto_keeps_the_nominal_chain_of_tool_poses_where_it_is_right():
    """The exact chain, tool poses only: no branch's calibrated chain is worth its prior volume, the nominal
    chain's tool poses are solved as without a model (the same X), and the record says what was tried."""
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=12, rotation_deg=0.0, translation_m=0.0,
                               noise=Noise(pixel_px=0.3, joint_rad=math.radians(0.005)))
    tools = _tool_poses_only(ds)
    r = solve(tools, robot_errors="auto")
    rec = r.extra["robot_errors"]
    assert rec["model"] in ("independent", "correlated") and r.kinematics is None
    assert rec["log_bayes_factor_kinematics"] < AUTO_LOG_BF and rec["joints_from_tool_poses"]["branches"] == 4
    plain = solve(tools.replace(kinematics=None), robot_errors="auto")
    assert np.array_equal(r.X, plain.X)


def test_tool_poses_and_a_model_without_inverse_kinematics_keep_the_tool_poses():
    """An FR3 (seven joints: no readings from a tool pose) or some captures with joints: auto does not try."""
    ds, _ = simulate_kinematic("FR3", "eye_in_hand", n_captures=8, seed=13)
    assert not auto_kinematics_applies(_tool_poses_only(ds), SolveOptions(robot_errors="auto"))
    ur, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=8, seed=13)
    assert auto_kinematics_applies(_tool_poses_only(ur), SolveOptions(robot_errors="auto"))
    assert not auto_kinematics_applies(_tool_poses_only(ur), SolveOptions(robot_errors="independent"))
    from dataclasses import replace
    mixed = ur.replace(captures=(replace(ur.captures[0], joints=None),) + ur.captures[1:])
    assert not auto_kinematics_applies(mixed, SolveOptions(robot_errors="auto"))


def test_cli_calibrates_and_predicts_tool_poses_of_a_named_model(tmp_path, capsys):
    """`rwhe calibrate` of a file with tool poses and `kinematics: {model: UR5e}` says where the joints came
    from; `rwhe predict` of the same file predicts each capture from its tool pose through the calibrated
    chain, nearer the true board pose than the nominal chain's tool poses put it."""
    import json

    from rwhe.cli import main
    from rwhe.datasets.format import write_dataset

    ds, tr = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    path, out, pred = tmp_path / "tools.yaml", tmp_path / "r.json", tmp_path / "p.json"
    write_dataset(_tool_poses_only(ds), path)
    with open(path, "a") as f:
        f.write("kinematics: {model: UR5e}\n")
    assert main(["calibrate", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "; joint readings recovered from the tool poses by the model's inverse kinematics, branch shoulder " in text
    assert "(the data's best of 4 reaching every capture)" in text
    assert main(["predict", str(out), str(path), "--out", str(pred)]) == 0
    assert "; through the calibrated kinematics, tool poses through their joint readings on branch shoulder " \
        in capsys.readouterr().out
    got = np.stack([np.asarray(c["T_camera_board"]) for c in json.loads(pred.read_text())["captures"]])
    true = np.stack([inverse(tr.X) @ inverse(F) @ tr.Z for F in tr.nominal.forward(tr.joints, tr.params)])
    nominal = np.stack([inverse(tr.X) @ inverse(c.tool_pose) @ tr.Z for c in ds.captures])

    def rms_mm(T):
        return 1e3 * np.sqrt(np.mean(np.sum((T[:, :3, 3] - true[:, :3, 3]) ** 2, axis=1)))
    assert rms_mm(got) < 0.3 * rms_mm(nominal)


@pytest.mark.parametrize("mode", ["geometric", "offsets"])
def test_calibrate_kinematics_of_tool_poses_is_that_of_the_readings(mode):
    """calibrate_kinematics asked for on tool poses and a UR model: the readings recovered on the branch whose
    chain fits best (the readings' own) give the result of the readings themselves, to rounding."""
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    a, b = solve(ds, calibrate_kinematics=mode), solve(_tool_poses_only(ds), calibrate_kinematics=mode)
    assert np.abs(a.X - b.X).max() < 1e-12 and np.abs(a.kinematics.params - b.kinematics.params).max() < 1e-12
    rec = b.extra["robot_errors"]
    assert rec["model"] == "kinematics" and rec["kinematics_mode"] == mode
    assert rec["joints_from_tool_poses"]["branches"] == 4


def test_calibrate_kinematics_of_tool_poses_of_another_arm_needs_the_readings():
    from rwhe.errors import InputError

    ds, _ = simulate_kinematic("FR3", "eye_in_hand", n_captures=8, seed=13)
    with pytest.raises(InputError, match=r"^<synthetic kinematics>: capture 0: joints: calibrate_kinematics needs "
                                         r"joint readings on every capture and the robot's kinematics \(capture 000 "
                                         r"has no joints; 8 of 8 captures lack them\)$"):
        solve(_tool_poses_only(ds), calibrate_kinematics="geometric")


@pytest.mark.parametrize("names", ["unique", "empty"])
def test_branch_choice_with_an_outlier_dropped_is_the_readings(names):
    """One capture's tool pose 8 mm off, joints left out, the captures named or all "" (as built through the API):
    the outlier test drops captures, so every branch is scored on all captures (without the test) and the
    readings' branch is chosen; the chosen branch's fit is the one with the test (the bad capture dropped)."""
    from dataclasses import replace

    from rwhe.robot.ik import joints_from_tool_poses

    ds, tr = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    caps = list(_tool_poses_only(ds).captures)
    T = caps[7].tool_pose.copy()
    T[:3, 3] += [0.008, 0.0, 0.0]
    caps[7] = replace(caps[7], tool_pose=T)
    if names == "empty":
        caps = [replace(c, name="") for c in caps]
    bad = ds.replace(captures=tuple(caps))
    r = solve(bad, robot_errors="auto")
    ik = r.extra["robot_errors"]["joints_from_tool_poses"]
    Q_true = np.stack([c.joints for c in ds.captures])
    Q = joints_from_tool_poses(ds.kinematics, np.stack([c.tool_pose for c in ds.captures]), tuple(ik["signs"]))
    assert np.abs(np.angle(np.exp(1j * (Q - Q_true))))[np.arange(25) != 7].max() < 1e-9
    assert r.extra["robot_errors"]["model"] == "kinematics" and len(r.captures) < 25
    assert np.linalg.norm(se3_log(inverse(tr.X) @ r.X)[3:]) < 2e-4


def test_calibration_predicts_and_locates_tool_poses_through_the_recovered_readings():
    from rwhe.estimation.locate import Calibration
    from rwhe.estimation.validation import predict, recovered_readings

    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    r = solve(_tool_poses_only(ds), robot_errors="auto")
    cal = Calibration(r)
    T = np.stack([c.tool_pose for c in ds.captures[:3]])
    Tp, P = cal.predict(tool_pose=T)
    ref = predict(r, T)
    assert np.array_equal(Tp, ref.T_camera_board) and np.array_equal(P, ref.covariance)
    T1, P1 = cal.predict(tool_pose=T[0])
    assert np.array_equal(T1, Tp[0])
    q = recovered_readings(r, T[:1])[0]
    T_co = inverse(r.X) @ inverse(T[0]) @ r.Z
    by_pose = cal.locate(T[0], T_camera_object=T_co)
    by_joints = cal.locate(T_camera_object=T_co, joints=q)
    assert np.array_equal(by_pose[0], by_joints[0]) and np.array_equal(by_pose[1], by_joints[1])
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]
    from rwhe.errors import InputError
    with pytest.raises(InputError, match=r"^tool_pose: no joint readings on the result's branch \(shoulder .*\) "
                                         r"give this tool pose$"):
        cal.predict(tool_pose=far)


def test_a_held_out_capture_out_of_the_branch_fails_its_fold_by_name():
    """A capture whose tool pose the training solve's branch does not reach cannot be predicted through the
    chain: its fold fails, naming it, and the other folds are scored."""
    from rwhe.errors import InputError
    from rwhe.estimation.validation import held_out_errors

    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    tools = _tool_poses_only(ds)
    r = solve(tools, robot_errors="auto")
    caps = list(tools.captures)
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]
    from dataclasses import replace
    caps[1] = replace(caps[1], tool_pose=far)
    broken = tools.replace(captures=tuple(caps))
    with pytest.raises(InputError, match=r"capture 1: tool_pose: no joint readings on the training solve's branch"):
        held_out_errors(r, broken, [0, 1])
    from rwhe.estimation.validation import fold_rows
    parts = [np.array([0, 1]), np.array([2, 3])]
    rows, failed = fold_rows(broken, None, parts, lambda train, options: r, held_out_errors)
    assert [f for f, _ in failed] == [0] and "capture 1: tool_pose: no joint readings" in failed[0][1]
    assert sorted(row.name for row in rows) == sorted(c.name for c in tools.captures[2:4])


def test_no_branch_reaching_every_capture_names_the_capture():
    from dataclasses import replace

    from rwhe.errors import InputError

    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=12, seed=11)
    caps = list(_tool_poses_only(ds).captures)
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]
    caps[4] = replace(caps[4], tool_pose=far)
    bad = ds.replace(captures=tuple(caps))
    with pytest.raises(InputError) as e:
        solve(bad, calibrate_kinematics="geometric")
    assert e.value.capture == 4 and e.value.field == "tool_pose"
    assert e.value.reason.startswith("no branch of the chain's inverse kinematics reaches every capture's tool pose "
                                     "(the one reaching most, shoulder ")
    assert e.value.reason.endswith(", reaches 11 of 12; not this one): give the captures' joints, or the TCP the tool "
                                   "poses are of as flange_to_tool")
    from rwhe.estimation.auto_kinematics import readings_from_tool_poses
    assert readings_from_tool_poses(bad) == []


def test_calibrate_kinematics_offsets_of_a_file_takes_the_readings_branch(tmp_path):
    """A user's file (simulate_kinematic's tool poses written out, `kinematics: {model: UR5e}` added, the default
    joint prior): scored by the joint offsets alone the opposite elbow fitted better, so the branch is chosen by
    the geometric chain whatever mode is asked, and the offsets are then calibrated on the readings' branch."""
    from rwhe.datasets.format import read_dataset, write_dataset
    from rwhe.robot.ik import joints_from_tool_poses

    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    path = tmp_path / "ur5e.yaml"
    write_dataset(_tool_poses_only(ds), path)
    with open(path, "a") as f:
        f.write("kinematics: {model: UR5e}\n")
    r = solve(read_dataset(path), calibrate_kinematics="offsets")
    rec = r.extra["robot_errors"]
    assert rec["model"] == "kinematics" and rec["kinematics_mode"] == "offsets" and r.kinematics.mode == "offsets"
    Q = joints_from_tool_poses(ds.kinematics, np.stack([c.tool_pose for c in ds.captures]),
                               tuple(rec["joints_from_tool_poses"]["signs"]))
    assert np.abs(np.angle(np.exp(1j * (Q - np.stack([c.joints for c in ds.captures]))))).max() < 1e-9


def test_auto_says_when_the_kinematics_section_is_not_used():
    from dataclasses import replace

    from rwhe.estimation.auto_kinematics import KINEMATICS_UNUSED

    ur, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=12, seed=13)
    mixed = ur.replace(captures=tuple(replace(c, joints=None) if i in (2, 5) else c for i, c in enumerate(ur.captures)))
    notes = [n for n in solve(mixed).notes if n.code == KINEMATICS_UNUSED]
    assert [str(n) for n in notes] == [
        f"the kinematics are not calibrated (the captures with joints through the nominal chain, the others' tool "
        f"poses as read): 2 of 12 captures give tool poses, not joints "
        f"(capture {ur.captures[2].name} the first); the kinematics are calibrated where every capture gives joints"]
    fr3, _ = simulate_kinematic("FR3", "eye_in_hand", n_captures=12, seed=13)
    notes = [n for n in solve(_tool_poses_only(fr3)).notes if n.code == KINEMATICS_UNUSED]
    assert [str(n) for n in notes] == [
        "the kinematics are not calibrated (the tool poses as read): the captures give tool poses, and joint "
        "readings are recovered from tool poses for Universal Robots arms only; give the captures' joints"]
    assert not [n for n in solve(ur).notes if n.code == KINEMATICS_UNUSED]
    assert not [n for n in solve(mixed, robot_errors="independent").notes if n.code == KINEMATICS_UNUSED]


def test_auto_warns_where_the_readings_cannot_be_recovered():
    """Flange poses with a TCP 15 cm out given as flange_to_tool: no branch reaches every capture; auto solves the
    tool poses as read and says why in a warning (and the record), naming the capture."""
    from rwhe.estimation.auto_kinematics import KINEMATICS_UNUSED
    from rwhe.geometry import se3_exp
    from rwhe.robot.kinematics import robot

    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    TCP = se3_exp(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.15]))
    bad = _tool_poses_only(ds).replace(kinematics=robot("UR5e", T_flange_tool=TCP).chain)
    r = solve(bad)
    notes = [str(n) for n in r.notes if n.code == KINEMATICS_UNUSED]
    assert len(notes) == 1 and notes[0].startswith(
        "the kinematics are not calibrated (the tool poses as read): the joint readings could not be recovered "
        "from the tool poses: <synthetic kinematics>: capture ")
    assert "no branch of the chain's inverse kinematics reaches every capture's tool pose" in notes[0]
    assert r.extra["robot_errors"]["kinematics_refused"] in notes[0]


def test_the_kinematics_warning_only_where_auto_could_calibrate_and_in_the_words_of_the_case():
    """No warning where auto would not calibrate the kinematics anyway (another method, SCARA, motion pairs); the
    mixed file's reason is kept in the record too; a file of joints whose calibration fails says its captures were
    solved through the nominal chain, not "as read"."""
    from dataclasses import replace

    from rwhe.errors import DegenerateError
    from rwhe.estimation.auto_kinematics import KINEMATICS_UNUSED, auto_with_kinematics
    from rwhe.estimation.batch import solve_as_given

    ur, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=12, seed=13)
    fr3, _ = simulate_kinematic("FR3", "eye_in_hand", n_captures=12, seed=13)
    tools = _tool_poses_only(fr3)
    assert not [n for n in solve(tools, method="nonlinear").notes if n.code == KINEMATICS_UNUSED]
    mixed = ur.replace(captures=tuple(replace(c, joints=None) if i == 3 else c for i, c in enumerate(ur.captures)))
    r = solve(mixed)
    assert r.extra["robot_errors"]["kinematics_refused"].startswith("1 of 12 captures give tool poses, not joints")

    def failing(d, o):
        if o.calibrate_kinematics is not None:
            raise DegenerateError("simulated: too few captures")
        return solve_as_given(d, o)
    notes = [str(n) for n in auto_with_kinematics(ur, SolveOptions(), failing).notes if n.code == KINEMATICS_UNUSED]
    assert notes == ["the kinematics are not calibrated (the nominal chain's forward kinematics of the joints): the "
                     "kinematics could not be calibrated: simulated: too few captures"]


def test_the_report_says_where_the_next_branch_fits_nearly_as_well():
    from rwhe.cli.report import _robot_errors_line

    ik = {"branch": "shoulder -, wrist -, elbow -", "branches": 4, "next_branch": "shoulder -, wrist -, elbow +",
          "next_misfit_ratio": 1.0176}
    line = _robot_errors_line({"model": "kinematics", "joints_from_tool_poses": ik})
    assert line.endswith("branch shoulder -, wrist -, elbow - (the data's best of 4 reaching every capture; the next, "
                         "shoulder -, wrist -, elbow +, fits within 1.8 %: the data hardly tell them apart (more "
                         "captures, or the joints, decide))")
    clear = _robot_errors_line({"model": "kinematics", "joints_from_tool_poses": {**ik, "next_misfit_ratio": 1.9}})
    assert clear.endswith("(the data's best of 4 reaching every capture)")
