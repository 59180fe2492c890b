"""The result files the redesign must reproduce (issue 13): every estimator on seeded synthetic
data, and the default solve on public datasets when ``../shared`` is present.

``cd tests && python -m regression.cases --write`` (from ``tests/``, where ``support`` is) stores the current results in
``tests/regression/results/``; ``tests/test_regression.py`` solves again and compares every stored
leaf (numbers to 1e-9 relative, strings exactly). Write them again only when a change of results
is intended, and say why in the commit.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


def _synthetic(setup, seed, **kw):
    from rwhe.datasets.synthetic import simulate
    return simulate(setup, seed=seed, **kw)[0]


def _solve(ds, **options):
    import rwhe
    return rwhe.solve(ds, options=rwhe.SolveOptions(**options)).to_dict()


def case_eih_default():
    return _solve(_synthetic("eye_in_hand", 11, n_captures=14))


def case_eth_estimate_noise():
    return _solve(_synthetic("eye_to_hand", 12, n_captures=14), estimate_noise=True)


def case_eih_linear():
    return _solve(_synthetic("eye_in_hand", 13, n_captures=12), method="linear")


def case_eih_nonlinear_poses():
    return _solve(_synthetic("eye_in_hand", 14, n_captures=12, observe="board_pose"), method="nonlinear")


def case_eth_outliers_drop():
    return _solve(_synthetic("eye_to_hand", 15, n_captures=16, outlier_fraction=0.15))


def case_eih_intrinsics_robust():
    return _solve(_synthetic("eye_in_hand", 16, n_captures=12), refine_intrinsics=True, robust="huber",
                  outliers=None)


def case_scara_eih():
    return _solve(_synthetic("scara_eye_in_hand", 17, n_captures=12))


def case_eih_fixed():
    return _solve(_synthetic("eye_in_hand", 18, n_captures=12), fix={"T_tool_camera.tz": None})


def case_session():
    from rwhe.estimation.session import Session
    ds = _synthetic("eye_in_hand", 19, n_captures=10)
    s = Session(ds.setup, camera=ds.camera, board=ds.board, noise=ds.noise)
    for c in ds.captures:
        s.add_capture(c.tool_pose, corners=c.corners, name=c.name)
    return s.finish().to_dict()


def case_motion_pairs():
    from rwhe.estimation.motion_pairs import solve_motion_pairs
    ds = _synthetic("eye_in_hand", 20, n_captures=12, observe="board_pose")
    return solve_motion_pairs(ds).to_dict()


def _portable(d):
    """``d`` with its source (the dataset's folder, wherever ``../shared`` sits on this machine)
    written relative to the shared datasets' folder: ``<shared>/rwhe_calib_kuka_1``."""
    from support.shared_data import SHARED_DATASETS
    src = d.get("source")
    if isinstance(src, str) and SHARED_DATASETS is not None:
        p = Path(src).resolve()
        if p.is_relative_to(SHARED_DATASETS):
            d["source"] = "<shared>/" + p.relative_to(SHARED_DATASETS).as_posix()
    return d


def _shared(name, **kw):
    from support.shared_data import SHARED_DATASETS
    if SHARED_DATASETS is None:
        return None
    from rwhe.datasets import public
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return public.load_public(SHARED_DATASETS / name, **kw)


# The default (robot_errors="auto") takes the robot-error field on these three; the ``_independent`` cases are
# the results stored before that default, by the independent model (their files renamed, not written again).
# The field's results are compared to FIELD_RTOL without the weights' arrays (FIELD_ARRAYS): the weights'
# information has a condition of 1e9 and more, whose rounding differs with the CPU's BLAS kernels and threads
# (tests/test_field_reference.py: X moved 7.5e-9, the weights 7.7e-7), and the basis's eigenvectors have a sign
# each LAPACK may choose; tests/test_field_reference.py holds the field's own numbers.
FIELD_RTOL = 1e-6
FIELD_ARRAYS = ("covariance_xzw", "weights", "basis")


def _field_solve(ds, **options):
    d = _portable(_solve(ds, **options))
    rec = d.get("robot_errors")
    if isinstance(rec, dict):
        d["robot_errors"] = {k: v for k, v in rec.items() if k not in FIELD_ARRAYS}
    return d


def case_kuka1_corners():
    ds = _shared("rwhe_calib_kuka_1", source="corners")
    return None if ds is None else _field_solve(ds)


def case_kuka1_corners_independent():
    ds = _shared("rwhe_calib_kuka_1", source="corners")
    return None if ds is None else _solve(ds, robot_errors="independent")


def case_ethz_poses():
    ds = _shared("ethz_robot_arm_real")
    return None if ds is None else _field_solve(ds)


def case_ethz_poses_independent():
    ds = _shared("ethz_robot_arm_real")
    return None if ds is None else _solve(ds, robot_errors="independent")


def case_tabb_poses_estimate_noise():
    ds = _shared("tabb_ds1", source="poses")
    return None if ds is None else _field_solve(ds, estimate_noise=True)


def case_tabb_poses_estimate_noise_independent():
    ds = _shared("tabb_ds1", source="poses")
    return None if ds is None else _solve(ds, estimate_noise=True, robot_errors="independent")


CASES = {name[5:]: fn for name, fn in sorted(globals().items()) if name.startswith("case_")}
SHARED_CASES = {"kuka1_corners", "ethz_poses", "tabb_poses_estimate_noise", "kuka1_corners_independent",
                "ethz_poses_independent", "tabb_poses_estimate_noise_independent"}
#: the cases whose results take the field: compared to FIELD_RTOL
RTOL = {name: FIELD_RTOL for name in ("kuka1_corners", "ethz_poses", "tabb_poses_estimate_noise")}


def normalise(d):
    """JSON round trip, so stored and fresh results compare as the same types."""
    return json.loads(json.dumps(d, default=_default))


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(type(o))


def compare(stored, fresh, path="", rtol=1e-9, atol=1e-12):
    """Every leaf of ``stored`` must be in ``fresh`` and equal (numbers to rtol, scaled by the
    largest magnitude of the list they sit in); new keys in ``fresh`` are allowed."""
    out = []
    if isinstance(stored, dict):
        if not isinstance(fresh, dict):
            return [f"{path}: was a mapping, now {type(fresh).__name__}"]
        for k, v in stored.items():
            if k not in fresh:
                out.append(f"{path}.{k}: missing")
            else:
                out += compare(v, fresh[k], f"{path}.{k}", rtol, atol)
        return out
    if isinstance(stored, list):
        if not isinstance(fresh, list) or len(fresh) != len(stored):
            return [f"{path}: list changed length or type"]
        flat = [x for x in _flatten(stored) if isinstance(x, (int, float)) and not isinstance(x, bool)]
        scale = max([abs(x) for x in flat] + [0.0])
        for i, (a, b) in enumerate(zip(stored, fresh)):
            if isinstance(a, (int, float)) and not isinstance(a, bool) and isinstance(b, (int, float)):
                if abs(a - b) > rtol * max(scale, abs(a)) + atol:
                    out.append(f"{path}[{i}]: {a!r} -> {b!r}")
            else:
                out += compare(a, b, f"{path}[{i}]", rtol, atol)
        return out
    if isinstance(stored, float) and isinstance(fresh, (int, float)):
        if abs(stored - fresh) > rtol * abs(stored) + atol:
            return [f"{path}: {stored!r} -> {fresh!r}"]
        return []
    if stored != fresh:
        return [f"{path}: {stored!r} -> {fresh!r}"]
    return []


def _flatten(x):
    if isinstance(x, list):
        for y in x:
            yield from _flatten(y)
    else:
        yield x


def main(argv):
    """``--write`` [NAME ...]: every case, or those named."""
    if "--write" not in argv:
        print(__doc__)
        return 2
    RESULTS.mkdir(exist_ok=True)
    names = [a for a in argv if a != "--write"]
    for name, fn in CASES.items():
        if names and name not in names:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            d = fn()
        if d is None:
            print(f"{name}: skipped (no ../shared)")
            continue
        (RESULTS / f"{name}.json").write_text(json.dumps(normalise(d), indent=1, sort_keys=True) + "\n")
        print(f"{name}: written")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
