"""Results that carry the noise they used; rwhe predict and Calibration.predict."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import rwhe
from rwhe.datasets.synthetic import simulate
from rwhe.result import load_result
from rwhe.validation import predict, robot_sigmas


def test_result_file_carries_the_noise_and_options_it_used(tmp_path):
    ds, _ = simulate("eye_in_hand", n_captures=20, seed=3)
    res = rwhe.solve(ds, estimate_noise=True)
    assert res.noise.robot_translation_m == pytest.approx(res.noise_estimated["robot_translation_m"])
    assert res.noise.pixel_px == pytest.approx(res.noise_estimated["pixel_px"])
    assert res.options["estimate_noise"] is True and res.options["method"] == "stochastic"
    res.write(tmp_path / "r.json")
    back = load_result(tmp_path / "r.json")
    for k in ("robot_rotation_rad", "robot_translation_m", "pixel_px", "board_rotation_rad", "board_translation_m"):
        assert getattr(back.noise, k) == pytest.approx(getattr(res.noise, k), rel=1e-12)
    assert back.options == json.loads(json.dumps(res.options))
    np.testing.assert_allclose(robot_sigmas(back), robot_sigmas(res), rtol=1e-12)
    # predicting from the file needs no noise= and equals predicting from the result in memory
    a, b = predict(res, ds.tool_poses[:3]), predict(back, ds.tool_poses[:3])
    np.testing.assert_allclose(b.covariance, a.covariance, rtol=1e-9, atol=1e-18)


def test_old_result_file_without_noise_still_loads(tmp_path):
    ds, _ = simulate("eye_in_hand", n_captures=12, seed=1)
    d = rwhe.solve(ds).to_dict()
    del d["noise"], d["options"]
    (tmp_path / "old.json").write_text(json.dumps(d))
    back = load_result(tmp_path / "old.json")
    assert back.noise is None and back.options is None
    np.testing.assert_array_equal(robot_sigmas(back, ds.noise), ds.noise.robot_sigmas())


def test_bad_noise_in_a_result_file_names_the_field(tmp_path):
    ds, _ = simulate("eye_in_hand", n_captures=12, seed=1)
    d = rwhe.solve(ds).to_dict()
    d["noise"]["pixel_px"] = -1
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(rwhe.InputError) as e:
        load_result(tmp_path / "bad.json")
    assert str(e.value) == f"{tmp_path / 'bad.json'}: noise.pixel_px: must be a positive number, got -1"


def test_session_finish_result_carries_the_noise():
    ds, _ = simulate("eye_in_hand", n_captures=12, seed=1)
    s = rwhe.Session(ds.setup, camera=ds.camera, board=ds.board, noise=ds.noise)
    for c in ds.captures:
        s.add_capture(c.tool_pose, corners=c.corners, name=c.name)
    res = s.finish()
    np.testing.assert_array_equal(res.noise.robot_sigmas(), ds.noise.robot_sigmas())
    assert res.options is not None
