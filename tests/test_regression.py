"""Results equal to the stored ones (issue 13: a redesign changes no result).

Each case of ``tests/regression/cases.py`` is solved again and every leaf of its stored result
file compared: numbers within 1e-9 relative (the cases that take the robot-error field within
``regression.cases.FIELD_RTOL``, without the weights' arrays), strings exactly.  New fields may appear.
"""

import json
import warnings

import pytest

from regression.cases import CASES, RESULTS, RTOL, SHARED_CASES, compare, normalise
from support.shared_data import SHARED_DATASETS, SKIP_REASON


@pytest.mark.parametrize("name", sorted(CASES))
def test_result_unchanged(name):
    if name in SHARED_CASES and SHARED_DATASETS is None:
        pytest.skip(SKIP_REASON)
    stored = json.loads((RESULTS / f"{name}.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fresh = normalise(CASES[name]())
    diffs = compare(stored, fresh, rtol=RTOL.get(name, 1e-9))
    assert not diffs, f"{name}: {len(diffs)} leaves changed, first: " + "; ".join(diffs[:8])


def test_compare_finds_a_change():
    stored = {"a": [1.0, 2.0], "b": {"c": "x", "d": 3.0}}
    assert compare(stored, {"a": [1.0, 2.0], "b": {"c": "x", "d": 3.0}, "new": 1}) == []
    assert compare(stored, {"a": [1.0, 2.0 + 1e-6], "b": {"c": "x", "d": 3.0}})
    assert compare(stored, {"a": [1.0, 2.0], "b": {"c": "y", "d": 3.0}})
    assert compare(stored, {"a": [1.0, 2.0], "b": {"c": "x"}}) == [".b.d: missing"]
