"""The demo's detections do not move: every corner of the 88 bundled Tabb images, bit for bit.

The fingerprint below is a SHA-256 over each image's file name, its corner ids (int64) and pixels
(float64).  It was first computed with main's detector at 8ae4cc8 (before the speed work of issue 16
on detection), and changed once on purpose: the half-resolution locator became the classic detector
(issue 16, fourth part; the region, and with it the accurate corners, moved by 0.008 px median, 0.41 px
at most, 8 of 88 images identical), with bench/detection.py accuracy showing corner accuracy on renders
and real data within 5 % of before (docs/benchmarks.md, "Detection, fourth part").  A change that makes
detection faster must leave it as it is; a change that means to move corners must say so and update it
with the evidence (bench/detection.py accuracy).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cv2")

from rwhe.datasets.demo import demo_dataset_path  # noqa: E402
from rwhe.datasets.format import read_dataset  # noqa: E402
from rwhe.vision.detection import detect_captures  # noqa: E402

DEMO_CORNERS_SHA256 = "dda60e912c410fd044b60a7076f82824c2364d026579567a4e335948cb0825e8"


def fingerprint(names, corners) -> str:
    h = hashlib.sha256()
    for name, c in zip(names, corners):
        h.update(name.encode())
        if c is not None:
            h.update(np.ascontiguousarray(c.ids, dtype=np.int64).tobytes())
            h.update(np.ascontiguousarray(c.uv, dtype=np.float64).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("workers", [1, 2])
def test_demo_corners_bit_identical(workers):
    ds = read_dataset(demo_dataset_path(), detect=False)
    _, reports = detect_captures(ds, cache=False, workers=workers, resolve=False)
    order = sorted(range(len(reports)), key=lambda i: Path(reports[i].image).name)
    assert len(order) == 88 and all(reports[i].found for i in order)
    names = [Path(reports[i].image).name for i in order]
    assert fingerprint(names, [reports[i].corners for i in order]) == DEMO_CORNERS_SHA256
