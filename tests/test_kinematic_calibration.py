"""Kinematic calibration in the graph (issue 15, item 2): the factor's Jacobians, the parameters
the data cannot determine held and named, the truth from noise-free data, the refusals, the result
file and the prediction through the calibrated chain."""

import json
import math

import numpy as np
import pytest
import yaml

from rwhe.datasets.synthetic_kinematics import equivalent_parameters, simulate_kinematic
from rwhe.errors import InputError
from rwhe.estimation.batch import SolveOptions, solve
from rwhe.estimation.kinematic import identify, kinematic_model, params_key
from rwhe.estimation.kinematic_predict import predict_kinematic
from rwhe.factors.kinematic import kinematic_residual
from rwhe.geometry import inverse, se3_exp, se3_log
from rwhe.problem import Noise
from rwhe.result import load_result
from support.shared_data import dataset_path, needs


def _numerical(f, x, eps=1e-7):
    f0 = f(x)
    return np.stack([(f(x + eps * e) - f0) / eps for e in np.eye(len(x))], axis=1)


@pytest.fixture(scope="module")
def ur5e():
    return simulate_kinematic("UR5e", "eye_in_hand", n_captures=20, seed=3)


def test_residual_jacobians_match_numerical_ones():
    rng = np.random.default_rng(0)
    for _ in range(5):
        F = se3_exp(rng.normal(size=6))
        T = F @ se3_exp(rng.normal(size=6) * 0.05)
        J_p = rng.normal(size=(6, 4))
        _, (J_T, J_P) = kinematic_residual(T, F, J_p, jacobians=True)
        num_T = _numerical(lambda x: kinematic_residual(T @ se3_exp(x), F, J_p), np.zeros(6))
        num_P = _numerical(lambda x: kinematic_residual(T, F @ se3_exp(J_p @ x), J_p), np.zeros(4))
        assert np.abs(J_T - num_T).max() < 1e-5
        assert np.abs(J_P - num_P).max() < 1e-5


def test_factor_linearises_to_the_numerical_jacobian_of_the_chain(ur5e):
    """Through GTSAM and the batch forward kinematics: the whitened Jacobian on (b_i, p) equals the
    numerical derivative of the whitened error, and the error is zero at the chain's own pose."""
    import gtsam

    ds, _ = ur5e
    kin = kinematic_model(ds, SolveOptions(calibrate_kinematics="geometric"))
    rng = np.random.default_rng(1)
    p = rng.normal(size=kin.n_free) * 1e-3
    F = ds.kinematics.forward(ds.captures[4].joints, kin.forward.full(p))
    f, groups = kin.capture_factor(7, 4, ds.noise)
    assert groups == ("joints",) * 6
    v = gtsam.Values()
    v.insert(7, gtsam.Pose3(F))
    v.insert(params_key(), p)
    assert f.error(v) < 1e-16
    T = F @ se3_exp(rng.normal(size=6) * 1e-4)
    v.update(7, gtsam.Pose3(T))
    A, _ = f.linearize(v).jacobian()

    def whitened(pose, pv):
        w = gtsam.Values()
        w.insert(7, gtsam.Pose3(pose))
        w.insert(params_key(), pv)
        return f.whitenedError(w)

    num_T = _numerical(lambda x: whitened(T @ se3_exp(x), p), np.zeros(6), 1e-8)
    num_P = _numerical(lambda x: whitened(T, p + x), np.zeros(kin.n_free), 1e-8)
    scale = np.abs(A).max()
    assert np.abs(A[:, :6] - num_T).max() < 1e-5 * scale
    assert np.abs(A[:, 6:] - num_P).max() < 1e-5 * scale


@pytest.mark.parametrize("setup, base, tool", [("eye_in_hand", "T_base_board", "T_tool_camera"),
                                               ("eye_to_hand", "T_base_camera", "T_tool_board")])
def test_the_first_and_last_joints_are_named_absorbed_by_the_unknowns(setup, base, tool):
    ds, _ = simulate_kinematic("UR5e", setup, n_captures=20, seed=4)
    Q = np.stack([c.joints for c in ds.captures])
    geo = identify(ds.kinematics, Q, setup, "geometric")
    held = dict(geo.held)
    assert geo.free.sum() == 18            # 4 per revolute joint + 6, less the 12 that X and Z take up
    assert held["joint 1 offset"] == f"absorbed by {base}"
    assert held["joint 6 offset"] == f"absorbed by {tool}"
    assert held["joint 3 origin rotation z"] == "indistinguishable from joint 3 offset"
    off = identify(ds.kinematics, Q, setup, "offsets")
    assert [n for n, _ in off.held] == ["joint 1 offset", "joint 6 offset"]
    assert off.free.sum() == 4


def test_a_joint_that_never_moved_is_named():
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=20, seed=5, freeze=(3,))
    Q = np.stack([c.joints for c in ds.captures])
    sig = np.full(6, ds.noise.joint_rad)
    assert 0 < np.ptp(Q[:, 3]) < 20 * sig[3]          # still, up to the readings' noise
    geo = identify(ds.kinematics, Q, "eye_in_hand", "geometric", sig)
    held = dict(geo.held)
    for lab in ("offset", "origin rotation x", "origin translation z"):
        assert held[f"joint 4 {lab}"].startswith("joint 4 never moved in these captures (its readings within "
                                                 "their noise); ")
    assert not geo.free[21:28].any()
    off = dict(identify(ds.kinematics, Q, "eye_in_hand", "offsets", sig).held)
    assert off["joint 4 offset"].startswith("joint 4 never moved")
    r = solve(ds, calibrate_kinematics="geometric", outliers=None)
    assert dict(r.kinematics.held)["joint 4 offset"] == held["joint 4 offset"]


def test_one_wrist_orientation_names_the_wrist():
    """All captures with the wrist (joints 4-6) at one orientation: their offsets and origins are
    held as never moved; the arm's joints 2 and 3 stay free."""
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=20, seed=6, freeze=(3, 4, 5), max_tilt_deg=15.0,
                               min_corners=20)
    Q = np.stack([c.joints for c in ds.captures])
    ident = identify(ds.kinematics, Q, "eye_in_hand", "geometric", np.full(6, ds.noise.joint_rad))
    held = dict(ident.held)
    for j in (4, 5, 6):
        assert held[f"joint {j} offset"].startswith(f"joint {j} never moved")
    names = ds.kinematics.param_names()
    assert {names[i] for i in np.flatnonzero(ident.free)} >= {"joint 2 offset", "joint 3 offset"}


def test_calibrated_kinematics_take_auto_as_the_independent_model_and_refuse_the_field(ur5e):
    """The kinematic factors model the robot's systematic error: with calibrate_kinematics, ``auto`` is the
    independent model (the same result), ``correlated`` is refused by name."""
    ds, _ = ur5e
    auto = solve(ds, calibrate_kinematics="offsets", robot_errors="auto")
    ind = solve(ds, calibrate_kinematics="offsets", robot_errors="independent")
    assert "robot_errors" not in auto.extra and np.allclose(auto.X, ind.X, atol=1e-12)
    with pytest.raises(InputError) as e:
        solve(ds, calibrate_kinematics="offsets", robot_errors="correlated")
    assert e.value.field == "robot_errors" and "give it with robot_errors='independent'" in str(e.value)


def test_calibrate_kinematics_needs_joints_on_every_capture(ur5e):
    ds, _ = ur5e
    caps = list(ds.captures)
    from dataclasses import replace
    caps[2] = replace(caps[2], joints=None)
    with pytest.raises(InputError) as e:
        solve(ds.replace(captures=tuple(caps)), calibrate_kinematics="geometric")
    assert e.value.field == "joints" and e.value.capture == 2
    assert "calibrate_kinematics needs joint readings on every capture" in str(e.value)
    with pytest.raises(InputError, match="needs the stochastic method") as e:
        solve(ds, "nonlinear", calibrate_kinematics="offsets")
    with pytest.raises(InputError, match="unknown kinematic calibration 'all'"):
        SolveOptions(calibrate_kinematics="all")
    from rwhe.estimation.motion_data import as_motion_pairs
    with pytest.raises(InputError, match="needs the fixed-target formulation"):
        solve(as_motion_pairs(ds), calibrate_kinematics="geometric")
    from rwhe.estimation.session import calibrate_incremental
    with pytest.raises(InputError, match="--incremental does not calibrate the kinematics") as e:
        calibrate_incremental(ds, SolveOptions(calibrate_kinematics="geometric"))
    assert e.value.field == "calibrate_kinematics"


def test_noise_free_data_give_the_truth():
    """Readings and corners without noise (the priors as usual): the free parameters are the
    truth in the calibration's terms (:func:`equivalent_parameters`) to a small fraction of their
    sigma (the prior's pull is the rest), and X, Z the matching ones."""
    ds, tr = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=7, joint_sigma_deg=0.0, pixel_px=0.0,
                                noise=Noise(pixel_px=0.3, joint_rad=math.radians(0.005)))
    r = solve(ds, calibrate_kinematics="geometric", outliers=None)
    k = r.kinematics
    p_eq, X_eq, Z_eq = equivalent_parameters(tr, k.free)
    z = (k.params - p_eq)[k.free] / k.sigmas[k.free]
    assert np.abs(z).max() < 0.3
    e = np.r_[se3_log(inverse(X_eq) @ r.X), se3_log(inverse(Z_eq) @ r.Z)]
    assert np.abs(e / np.sqrt(np.diag(r.covariance))).max() < 0.3
    assert r.errors.reprojection_rms_px < 0.01         # the prior's pull, far below the 0.3 px model


def test_result_file_round_trip_and_prediction(ur5e, tmp_path):
    ds, tr = ur5e
    r = solve(ds, calibrate_kinematics="geometric")
    k = r.kinematics
    assert k.covariance_xzp.shape == (12 + k.free.sum(),) * 2
    path = tmp_path / "r.json"
    r.write(path)
    d = json.loads(path.read_text())["kinematics"]
    assert len(d["chain"]) == 6 and len(d["parameters"]) == 42
    assert {p["name"] for p in d["parameters"] if p["held"]} == {n for n, _ in k.held}
    back = load_result(path).kinematics
    np.testing.assert_allclose(back.params, k.params, rtol=0, atol=1e-15)
    np.testing.assert_allclose(back.covariance_xzp, k.covariance_xzp, rtol=1e-12)
    assert back.held == k.held and back.mode == "geometric"
    q = tr.joints[:3]
    T = back.chain.forward(q)
    np.testing.assert_allclose(T, ds.kinematics.forward(q, k.params), atol=1e-12)
    from rwhe.estimation.locate import Calibration
    cal = Calibration.load(path)
    T1, P1 = cal.predict(joints=np.degrees(q[0]), joint_unit="deg")
    T2, P2 = predict_kinematic(k, r.setup, r.X, r.Z, q[:1])
    np.testing.assert_allclose(T1, T2[0], atol=1e-12)
    np.testing.assert_allclose(P1, P2[0], rtol=1e-9, atol=1e-20)
    with pytest.raises(InputError, match="give joints, not tool poses"):
        cal.predict(np.eye(4))


def test_prediction_covariance_is_the_first_order_propagation(ur5e):
    """The predicted covariance equals a numerical Jacobian of T_camera_board on [X, Z, p, q]
    applied to the joint covariance of [X, Z, p] and the readings' noise."""
    ds, _ = ur5e
    r = solve(ds, calibrate_kinematics="offsets", outliers=None)
    k = r.kinematics
    q = ds.captures[0].joints + 0.1
    T0, P = predict_kinematic(k, r.setup, r.X, r.Z, q[None])
    idx = np.flatnonzero(k.free)

    def tcb(x):
        X = r.X @ se3_exp(x[:6])
        Z = r.Z @ se3_exp(x[6:12])
        p = k.params.copy()
        p[idx] += x[12:12 + len(idx)]
        B = k.nominal.forward(q + x[12 + len(idx):], p)
        return se3_log(inverse(T0[0]) @ inverse(X) @ inverse(B) @ Z)

    J = _numerical(tcb, np.zeros(12 + len(idx) + 6), 1e-7)
    from rwhe.estimation.kinematic import FLOOR_ROTATION_RAD, FLOOR_TRANSLATION_M
    from rwhe.estimation.model import chain_jacobians
    S_q = np.diag(np.full(6, k.joint_rad ** 2))
    floor = np.diag(np.r_[np.full(3, FLOOR_ROTATION_RAD), np.full(3, FLOOR_TRANSLATION_M)] ** 2)
    J_B = chain_jacobians(r.setup, r.X, k.nominal.forward(q, k.params), r.Z)[3]
    expected = J[:, :-6] @ k.covariance_xzp @ J[:, :-6].T + J[:, -6:] @ S_q @ J[:, -6:].T + J_B @ floor @ J_B.T
    assert np.abs(P[0] - expected).max() < 1e-4 * np.abs(expected).max()


def test_a_gross_joint_reading_is_an_outlier_against_the_calibrated_kinematics():
    """One capture's joint 2 read 1 deg off: named and dropped by its robot pose, measured against
    the calibrated forward kinematics (not the nominal, which every capture misses by millimetres)."""
    from dataclasses import replace

    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=25, seed=11)
    assert solve(ds, calibrate_kinematics="geometric").outliers == ()
    caps = list(ds.captures)
    q = caps[7].joints.copy()
    q[1] += math.radians(1.0)
    caps[7] = replace(caps[7], joints=q, tool_pose=ds.kinematics.forward(q))
    r = solve(ds.replace(captures=tuple(caps)), calibrate_kinematics="geometric")
    assert [(o.name, o.codes, o.dropped) for o in r.outliers] == [("007", ("robot_pose",), True)]
    assert "1.02 deg" in r.outliers[0].reason


def test_joint_noise_is_estimated_as_a_variance_component():
    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=30, seed=8, joint_sigma_deg=0.02, pixel_px=0.1,
                               noise=Noise(pixel_px=0.1, joint_rad=math.radians(0.005)))
    r = solve(ds, calibrate_kinematics="geometric", estimate_noise=True)      # the outlier test's fits too
    assert 0.014 < r.noise_estimated["joints_deg"] < 0.028
    assert math.isclose(r.kinematics.joint_rad, math.radians(r.noise_estimated["joints_deg"]))


def _dataset_file(ds, path):
    cam = ds.camera
    doc = {"format": "rwhe-dataset/1", "setup": ds.setup.value, "units": {"length": "m", "angle": "rad"},
           "camera": {"K": cam.K.tolist(), "dist": cam.dist.tolist(), "image_size": list(cam.image_size)},
           "board": {"type": "chessboard", "cols": 11, "rows": 8, "square": 0.02},
           "kinematics": {"model": "UR5e"},
           "noise": {"pixel": 0.3, "joints": float(ds.noise.joint_rad)},
           "captures": [{"joints": c.joints.tolist(), "corners": {"ids": c.corners.ids.tolist(),
                                                                  "uv": c.corners.uv.tolist()}}
                        for c in ds.captures]}
    path.write_text(yaml.safe_dump(doc))


def test_command_line_calibrates_the_kinematics(ur5e, tmp_path, capsys):
    from rwhe.cli import main

    ds, _ = ur5e
    f = tmp_path / "d.yaml"
    _dataset_file(ds, f)
    out = tmp_path / "r.json"
    assert main(["calibrate", str(f), "--calibrate-kinematics", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "kinematics (geometric): 18 parameter(s) calibrated, 24 held at nominal" in text
    assert ("\n  held, absorbed by T_base_board: joint 1 origin rotation x, y, z, origin translation x, y, z, "
            "offset") in text
    assert json.loads(out.read_text())["kinematics"]["mode"] == "geometric"
    assert main(["calibrate", str(f), "--calibrate-kinematics", "offsets", "--out", str(tmp_path / "o.json")]) == 0
    assert "kinematics (offsets): 4 parameter(s) calibrated, 2 held at nominal" in capsys.readouterr().out
    pred = tmp_path / "p.json"
    assert main(["predict", str(out), str(f), "--out", str(pred)]) == 0
    doc = json.loads(pred.read_text())
    r = load_result(out)
    T, _ = predict_kinematic(r.kinematics, r.setup, r.X, r.Z, ds.captures[0].joints[None])
    np.testing.assert_allclose(doc["captures"][0]["T_camera_board"], T[0], atol=1e-12)


def test_monte_carlo_acceptance_quick():
    """Four trials of the acceptance run (UR5e, eye-in-hand, 30 captures): the parameters near the
    truth, the held-out prediction near the floor and far better than the nominal kinematics'."""
    from support.kinematic_trials import summary, trial

    s = summary([trial("UR5e", "eye_in_hand", seed) for seed in range(4)])
    assert s["worst_within_3_sigma"] >= 0.75
    assert 0.4 <= s["mean_nees_dof"] <= 2.0
    assert s["calibrated_over_floor"] <= 1.5
    assert s["calibrated_over_nominal"] <= 0.5


@pytest.mark.slow
@pytest.mark.parametrize("robot, setup", [("UR5e", "eye_in_hand"), ("UR5e", "eye_to_hand"), ("FR3", "eye_in_hand"),
                                          ("FR3", "eye_to_hand")])
def test_monte_carlo_acceptance(robot, setup):
    """Issue 15's acceptance: 100 trials (bench/kinematic_calibration.py, docs/benchmarks.md)."""
    from support.kinematic_trials import passes, summary, trial

    s = summary([trial(robot, setup, seed) for seed in range(100)])
    assert all(passes(s).values()), (passes(s), s)


def test_locate_from_joints_carries_the_kinematics_and_its_correlation_with_x(ur5e, tmp_path, capsys):
    ds, _ = ur5e
    r = solve(ds, calibrate_kinematics="offsets", outliers=None)
    k = r.kinematics
    from rwhe.estimation.kinematic import FLOOR_ROTATION_RAD, FLOOR_TRANSLATION_M
    from rwhe.estimation.locate import Calibration

    cal = Calibration(r)
    q = ds.captures[2].joints
    T_co = se3_exp(np.r_[0.1, -0.2, 0.3, 0.02, 0.01, 0.4])
    T, P = cal.locate(joints=q, T_camera_object=T_co)
    idx = np.flatnonzero(k.free)

    def tbo(x):
        p = k.params.copy()
        p[idx] += x[6:6 + len(idx)]
        B = k.nominal.forward(q + x[6 + len(idx):], p)
        return se3_log(inverse(T) @ B @ r.X @ se3_exp(x[:6]) @ T_co)

    J = _numerical(tbo, np.zeros(6 + len(idx) + 6), 1e-7)
    C = k.covariance_xzp[np.ix_(np.r_[0:6, 12:12 + len(idx)], np.r_[0:6, 12:12 + len(idx)])]
    floor = np.diag(np.r_[np.full(3, FLOOR_ROTATION_RAD), np.full(3, FLOOR_TRANSLATION_M)] ** 2)
    from rwhe.geometry import adjoint
    J_B = adjoint(inverse(r.X @ T_co))
    expected = J[:, :-6] @ C @ J[:, :-6].T + J[:, -6:] @ np.diag(np.full(6, k.joint_rad ** 2)) @ J[:, -6:].T \
        + J_B @ floor @ J_B.T
    assert np.abs(P - expected).max() < 1e-4 * np.abs(expected).max()
    np.testing.assert_allclose(T, k.chain.forward(q) @ r.X @ T_co, atol=1e-12)
    path = tmp_path / "r.json"
    r.write(path)
    from rwhe.cli import main
    qs = " ".join(f"{v:.12f}" for v in np.degrees(q))
    Ts = " ".join(f"{v:.15g}" for v in T_co.reshape(-1))
    assert main(["locate-object", str(path), "--joints", qs, "--object-pose", Ts, "--object-noise",
                 "1e-6deg,1e-6mm"]) == 0
    assert "T_base_object from the given object pose" in capsys.readouterr().out


def test_weak_parameters_are_those_the_data_alone_determine_worse_than_their_tolerance(monkeypatch):
    """Ten captures within 15 deg of the board normal: the weak ones are exactly those whose sigma,
    solved again with a prior a thousand times wider (the data alone), exceeds their tolerance (the
    two solves linearise at slightly different estimates: those within 5 % of the line not compared)."""
    from rwhe.estimation import kinematic

    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=10, seed=2, max_tilt_deg=15.0)
    r = solve(ds, calibrate_kinematics="geometric", outliers=None)
    k = r.kinematics
    assert k.weak and set(k.weak) <= set(k.free_names)
    tol = kinematic.tolerances(ds.kinematics)
    monkeypatch.setattr(kinematic, "TOLERANCE", {key: 1e3 * v for key, v in kinematic.TOLERANCE.items()})
    wide = solve(ds, calibrate_kinematics="geometric", outliers=None).kinematics
    assert np.array_equal(wide.free, k.free)
    names = ds.kinematics.param_names()
    clear = [i for i in np.flatnonzero(k.free) if abs(wide.sigmas[i] / tol[i] - 1) > 0.05]   # not on the line
    assert len(clear) >= 12
    assert {names[i] for i in clear if names[i] in k.weak} == {names[i] for i in clear if wide.sigmas[i] > tol[i]}


def test_cross_validation_predicts_held_out_captures_from_their_joints():
    """Spatially blocked folds: each held-out capture predicted from its joint readings through the
    kinematics its training folds calibrated; far closer than the nominal kinematics' prediction."""
    from rwhe.estimation.validation import cross_validate

    ds, _ = simulate_kinematic("UR5e", "eye_in_hand", n_captures=30, seed=3)
    nominal = cross_validate(ds, SolveOptions(outliers=None, robot_errors="independent"), k=3, folds="blocked")
    cal = cross_validate(ds, SolveOptions(outliers=None, calibrate_kinematics="geometric"), k=3, folds="blocked")
    assert not cal.failed and len(cal.rows) == 30
    assert cal.rms_mm < 0.5 * nominal.rms_mm
    assert 0.3 < cal.mean_nees_dof < 2.0


@needs("franka_fr3_philnad")
def test_fr3_folder_through_calibrate_and_predict(tmp_path, capsys):
    """The public FR3 folder as a user gives it: calibrate with the kinematics, then predict at the
    folder's own joint readings; the prediction at each reading lies near the camera's board pose
    (within the calibrated model's ~1.3 mm pose-chain error, far below the nominal 6-9 mm)."""
    from rwhe.cli import main
    from rwhe.datasets.public_more import load_franka_fr3

    folder = dataset_path("franka_fr3_philnad")
    out, pred = tmp_path / "r.json", tmp_path / "p.json"
    assert main(["calibrate", str(folder), "--calibrate-kinematics", "--out", str(out)]) == 0
    assert "kinematics (geometric): 22 parameter(s) calibrated, 27 held at nominal" in capsys.readouterr().out
    assert main(["predict", str(out), str(folder), "--out", str(pred)]) == 0
    doc = json.loads(pred.read_text())
    ds = load_franka_fr3(folder)
    assert [c["name"] for c in doc["captures"]] == [c.name for c in ds.captures]
    err = [1e3 * np.linalg.norm(np.asarray(c["T_camera_board"])[:3, 3] - d.board_pose[:3, 3])
           for c, d in zip(doc["captures"], ds.captures)]
    assert np.sqrt(np.mean(np.square(err))) < 3.0


def test_kinematic_tolerance_option_is_the_prior(ur5e, monkeypatch):
    """``kinematic_tolerance`` (text with units or SI numbers) sets the prior sigmas, the offsets'
    from the third value or the rotation's; the same solve as the module's TOLERANCE set to it."""
    from rwhe.estimation import kinematic

    ds, _ = ur5e
    o = SolveOptions(calibrate_kinematics="geometric", kinematic_tolerance="2mm,0.3deg,1deg")
    assert o.kinematic_tolerance == pytest.approx((math.radians(0.3), 2e-3, math.radians(1.0)))
    assert SolveOptions(calibrate_kinematics="offsets", kinematic_tolerance="0.3deg,2mm").kinematic_tolerance == \
        pytest.approx((math.radians(0.3), 2e-3, math.radians(0.3)))
    kin = kinematic_model(ds, o)
    t = kin.tolerance.reshape(-1, 7)
    assert np.allclose(t[:, :3], math.radians(0.3)) and np.allclose(t[:, 3:6], 2e-3)
    assert np.allclose(t[:, 6], math.radians(1.0))
    r = solve(ds, options=o, outliers=None)
    np.testing.assert_array_equal(r.kinematics.tolerance, kin.tolerance)           # recorded, and read back
    from rwhe.result.kinematics import KinematicsResult
    back = KinematicsResult.from_dict(json.loads(json.dumps(r.kinematics.to_dict())))
    np.testing.assert_array_equal(back.tolerance, kin.tolerance)
    monkeypatch.setattr(kinematic, "TOLERANCE", {"rotation": math.radians(0.3), "translation": 2e-3,
                                                 "offset_revolute": math.radians(1.0), "offset_prismatic": 2e-3})
    ref = solve(ds, calibrate_kinematics="geometric", outliers=None)
    assert np.array_equal(r.kinematics.free, ref.kinematics.free)
    np.testing.assert_allclose(r.kinematics.params, ref.kinematics.params, atol=1e-12)
    np.testing.assert_allclose(r.kinematics.sigmas, ref.kinematics.sigmas, rtol=1e-9)
    assert not np.allclose(r.kinematics.sigmas, solve(ds, calibrate_kinematics="geometric",
                                                      kinematic_tolerance=(1e-3, 1e-3, 1e-3),
                                                      outliers=None).kinematics.sigmas)


def test_kinematic_tolerance_refusals():
    with pytest.raises(InputError, match="kinematic_tolerance is the prior of calibrate_kinematics") as e:
        SolveOptions(kinematic_tolerance="1mm,0.1deg")
    assert e.value.field == "kinematic_tolerance"
    with pytest.raises(InputError, match=r"expected LENGTH,ANGLE\[,OFFSET_ANGLE\] such as 1mm,0.1deg"):
        SolveOptions(calibrate_kinematics="geometric", kinematic_tolerance="1mm")
    with pytest.raises(InputError, match="each > 0"):
        SolveOptions(calibrate_kinematics="geometric", kinematic_tolerance=(1e-3, -1e-3))


def test_kinematic_tolerance_on_the_command_line(capsys):
    from rwhe.cli.args import Parser, add_solve_options, solve_options

    p = Parser(prog="rwhe calibrate")
    add_solve_options(p)
    o = solve_options(p.parse_args(["--calibrate-kinematics", "--kinematic-tolerance", "1mm,0.5deg,2deg"]))
    assert o.kinematic_tolerance == pytest.approx((math.radians(0.5), 1e-3, math.radians(2.0)))
    with pytest.raises(SystemExit) as e:
        p.parse_args(["--calibrate-kinematics", "--kinematic-tolerance", "1,0.5"])
    assert e.value.code == 2
    assert "argument --kinematic-tolerance: expected LENGTH,ANGLE[,OFFSET_ANGLE] with their units" in \
        capsys.readouterr().err
