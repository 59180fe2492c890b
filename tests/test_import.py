"""`import rwhe` stays light: no OpenCV, no Rerun, no Dask; and the CLI parser builds without them."""

import subprocess
import sys

HEAVY = ("cv2", "rerun", "distributed", "dask", "matplotlib")


def _loaded_after(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", code + "; import sys; print(' '.join(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True).stdout.split()
    return [m for m in HEAVY if m in out]


def test_import_rwhe_is_light():
    assert _loaded_after("import rwhe, rwhe.datasets, rwhe.poses, rwhe.result, rwhe.validation") == []


def test_cli_parser_is_light():
    assert _loaded_after("from rwhe.cli import build_parser; build_parser()") == []
