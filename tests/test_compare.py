"""rwhe compare: every method on the same data, scored the same way."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from rwhe import cli
from rwhe.checks.compare import compare, format_comparison
from rwhe.cli.compare import register
from rwhe.datasets.format import write_dataset
from rwhe.datasets.synthetic import simulate
from rwhe.errors import InputError
from rwhe.poses import rotation_angle
from support.shared_data import SHARED_DATASETS, SKIP_REASON

CLOSED = ("tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li")
GRAPH = ("linear", "nonlinear", "stochastic", "stochastic+noise", "stochastic+intrinsics",
         "stochastic+noise+intrinsics")
TOL_MM, TOL_DEG = 1e-6, 1e-6


def _pose_error(T, T_ref):
    return (np.linalg.norm(T[:3, 3] - T_ref[:3, 3]) * 1e3,
            math.degrees(float(rotation_angle(T_ref[:3, :3].T @ T[:3, :3]))))


def test_noise_free_rows_find_the_truth():
    ds, truth = simulate("eye_in_hand", n_captures=10, seed=1, noise_free=True)
    c = compare(ds)
    assert tuple(r.name for r in c.rows) == CLOSED + GRAPH
    # OpenCV's LI / ANDREFF fail on pure-rotation plans
    good = [r for r in c.rows if r.ok and r.name not in ("li", "andreff")]
    assert len(good) >= 11
    for r in good:
        for T, T_true in ((r.X, truth.X), (r.Z, truth.Z)):
            dt, dr = _pose_error(T, T_true)
            assert dt < 1e-3 and dr < 1e-4, (r.name, dt, dr)          # PnP on exact corners: ~1e-6 mm
        assert r.reprojection_rms_px < 1e-4 and r.chain_translation_rms_m < 1e-6, r.name
    assert c.row("stochastic").covariance is not None and c.row("tsai").covariance is None


def test_noisy_rows_are_scored_alike_and_distances_are_consistent():
    ds, truth = simulate("eye_to_hand", n_captures=12, seed=4)
    c = compare(ds)
    st = c.row("stochastic")
    # the stochastic solve's own reprojection (corrected robot poses) fits better than with the readings
    assert st.reprojection_rms_px_own < st.reprojection_rms_px
    # it is the reference: its distance is zero, the others' equal their pose differences
    assert c.to_reference(st)["camera_translation_norm"] == 0.0
    dt, dr = c.distance_matrix()
    ok = [i for i, r in enumerate(c.rows) if r.ok]
    sub = np.ix_(ok, ok)
    assert np.allclose(dt[sub], dt[sub].T) and np.allclose(np.diag(dt)[ok], 0)
    i, j = [r.name for r in c.rows].index("tsai"), [r.name for r in c.rows].index("stochastic")
    assert dt[i, j] == pytest.approx(np.linalg.norm(c.rows[i].X[:3, 3] - st.X[:3, 3]), abs=1e-15)
    # the graph methods land within a few sigma of the truth; their sigmas are those of their covariance
    for name in ("nonlinear", "stochastic"):
        r = c.row(name)
        err_mm, _ = _pose_error(r.X, truth.X)
        assert err_mm < 4 * r.sigma("X_trans") * 1e3, (name, err_mm)
        assert r.sigma("X_trans") == pytest.approx(math.sqrt(np.trace(r.covariance[3:6, 3:6])))
    text = format_comparison(c)
    assert text.count("\n") > 40 and "distance to the reference (stochastic)" in text


def test_cli_json_and_a_measured_reference(tmp_path, capsys):
    ds, truth = simulate("eye_in_hand", n_captures=8, seed=2)
    path = tmp_path / "ds.yaml"
    write_dataset(ds, path)
    ref = tmp_path / "measured.json"
    ref.write_text(json.dumps({"poses": {"T_tool_camera": truth.X.tolist()}}))   # camera pose only
    p = argparse.ArgumentParser()
    register(p.add_subparsers())
    args = p.parse_args(["compare", str(path), "--reference", str(ref), "--methods", "park,shah,stochastic",
                         "--json", str(tmp_path / "c.json")])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert f"distance to the reference ({ref})" in out
    d = json.loads((tmp_path / "c.json").read_text())
    assert d["format"] == "rwhe-compare/1" and [r["name"] for r in d["rows"]] == ["park", "shah", "stochastic"]
    st = d["rows"][2]
    dx = np.array(st["camera_translation_mm"]) - truth.X[:3, 3] * 1e3
    assert np.allclose(st["to_reference"]["camera_translation_mm"], dx, atol=1e-9)
    assert "board_rotation_deg" not in st["to_reference"]                      # no measured board pose
    assert len(d["distance"]["camera_translation_mm"]) == 3


def test_bad_input_names_the_field(tmp_path, monkeypatch, capsys):
    ds, _ = simulate("eye_in_hand", n_captures=5, seed=0)
    with pytest.raises(InputError, match="methods: unknown method 'bogus'"):
        compare(ds, methods=["bogus"])
    with pytest.raises(InputError, match="reference: reference 'shah' is not among the rows"):
        compare(ds, methods=["stochastic"], reference="shah")
    path = tmp_path / "ds.yaml"
    write_dataset(ds, path)
    bad = tmp_path / "ref.json"
    bad.write_text('{"poses": {"T_base_board": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}')
    assert cli.main(["compare", str(path), "--reference", str(bad)]) == 2
    assert capsys.readouterr().err.strip() == (f"rwhe: error: {bad}: poses: expected poses.T_tool_camera "
                                               "(4x4, metres)")


@pytest.mark.slow
@pytest.mark.skipif(SHARED_DATASETS is None, reason=SKIP_REASON)
def test_tabb_images_table_has_every_method(capsys):
    """Tabb's 88 images through `rwhe compare`: every method's row.  (Its time is bench/cli.py's, not a test's;
    this test had imported the command from the module it left in issue 13's CLI split, and failed since.)"""
    from rwhe.cli.compare import run

    args = argparse.Namespace(dataset=str(SHARED_DATASETS / "tabb_ds1"), reference="stochastic", methods=None,
                              json=None)
    assert run(args) == 0
    out = capsys.readouterr().out
    for name in CLOSED + GRAPH:
        assert f" {name} " in out
