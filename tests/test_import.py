"""`import rwhe` stays light: no OpenCV, no Rerun, no Dask, no scipy (rwhe.poses imports it inside the
functions that use it); and the CLI parser builds without them."""

import subprocess
import sys

HEAVY = ("cv2", "rerun", "distributed", "dask", "matplotlib", "scipy")


def _loaded_after(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", code + "; import sys; print(' '.join(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True).stdout.split()
    return [m for m in HEAVY if m in out]


def test_import_rwhe_is_light():
    assert _loaded_after("import rwhe, rwhe.datasets, rwhe.poses, rwhe.result, rwhe.estimation.validation") == []


def test_the_default_solve_imports_no_scipy():
    """The default solve, its covariance and outlier test included, runs on numpy alone: scipy's import costs
    about 0.2 s, more than the solve (a covariance through LAPACK's potri had brought it into every
    ``rwhe calibrate``).  ``robot_errors="auto"`` too where it keeps the independent model: the evidence's
    factors are numpy's; only a field that is taken brings scipy (its solve and covariance)."""
    code = ("import rwhe; from rwhe.datasets.synthetic import simulate; ds, _ = simulate('eye_in_hand', "
            "n_captures=12, seed=1); rwhe.solve(ds); rwhe.solve(ds, estimate_noise=True); "
            "r = rwhe.solve(ds, robot_errors='auto'); assert r.extra['robot_errors']['model'] == 'independent'")
    assert "scipy" not in _loaded_after(code)          # (cv2 is: the closed-form start's PnP)


def test_cli_parser_is_light():
    assert _loaded_after("from rwhe.cli import build_parser; build_parser()") == []


def test_old_import_paths_still_work():
    """The modules that moved into sub-packages (issue 13) import under their old names as the
    same module objects, and ``rwhe.solve`` stays the function."""
    import importlib

    import rwhe
    from rwhe._moved import MOVED
    for old, new in MOVED.items():
        assert importlib.import_module(old) is importlib.import_module(new), old
    assert callable(rwhe.solve) and rwhe.solve is importlib.import_module("rwhe.estimation.batch").solve
    from rwhe.solve import SolveOptions  # noqa: F401  (the path README users wrote)
    from rwhe.vision import detect, solve_pnp  # noqa: F401  (rwhe.vision was a module)
    assert callable(rwhe.solve)


def _run(code: str) -> str:
    return subprocess.run([sys.executable, "-c", "import sys; from rwhe.cli import build_parser, COMMANDS; " + code],
                          capture_output=True, text=True, check=True).stdout.strip()


def test_a_subcommand_builds_only_its_own_parser():
    """``rwhe calibrate`` imports only its own command module (issue 16: start-up time), and parses as
    the whole parser does."""
    loaded = "print(sorted(m for m in set(COMMANDS.values()) if 'rwhe.cli.' + m in sys.modules))"
    assert _run("build_parser(['--quiet', 'calibrate', 'd.yaml']); " + loaded) == "['calibrate']"
    from rwhe.cli import COMMANDS
    assert _run("build_parser(['--help']); " + loaded) == str(sorted(set(COMMANDS.values())))
    argv = "['--quiet', 'calibrate', 'd.yaml', '--outliers', 'flag', '--fix', 'board.rx', '--debug']"
    same = f"a = {argv}; print(vars(build_parser(a).parse_args(a)) == vars(build_parser().parse_args(a)))"
    assert _run(same) == "True"


def test_median_is_numpys_without_numpy_ma():
    """rwhe.numeric.median gives np.median's numbers (odd, even, NaN, an axis) and does not import
    numpy.ma, which np.median's first call does (about 8 ms of a command's start, issue 16)."""
    import subprocess
    import sys

    import numpy as np

    from rwhe.numeric import median

    rng = np.random.default_rng(3)
    for shape, axis in (((7,), None), ((8,), None), ((5, 4), 1), ((4, 6), 0), ((3, 4, 5), None)):
        a = rng.normal(size=shape)
        for x in (a, np.where(rng.random(shape) < 0.1, np.nan, a), (10 * a).astype(int)):
            m, ref = median(x, axis=axis), np.median(x, axis=axis)
            assert type(m) is type(ref) and np.array_equal(m, ref, equal_nan=True)
    code = ("import sys, numpy as np; from rwhe.numeric import median; median(np.arange(5.0)); "
            "print('numpy.ma' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "False"
