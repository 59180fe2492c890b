"""rwhe.numeric.single_threaded_blas: OpenBLAS on one thread inside, the counts restored after (the
robot-error field's dense factors; docs/benchmarks.md, "The field's BLAS threads")."""

import numpy as np
import pytest

from rwhe.numeric import _openblas_controls, single_threaded_blas


def test_one_thread_inside_and_the_counts_restored_after():
    import scipy.linalg  # noqa: F401 - its OpenBLAS too

    controls = _openblas_controls()
    if not controls:
        pytest.skip("no OpenBLAS found in this process (not Linux, or numpy built against another BLAS)")
    original = [g() for _, g in controls]
    try:
        for setter, _ in controls:
            setter(2)
        before = [g() for _, g in controls]
        with single_threaded_blas():
            assert [g() for _, g in controls] == [1] * len(controls)
            a = np.random.default_rng(0).normal(size=(200, 200))
            np.linalg.cholesky(a @ a.T + 200 * np.eye(200))
        assert [g() for _, g in controls] == before
    finally:
        for (setter, _), n in zip(controls, original):
            setter(n)


def test_blocks_of_two_threads_that_overlap_restore_the_counts_at_the_last_exit():
    """A enters, B enters, A leaves (B still on one thread), B leaves (the counts as before A)."""
    controls = _openblas_controls()
    if not controls:
        pytest.skip("no OpenBLAS found in this process")
    original = [g() for _, g in controls]
    try:
        for setter, _ in controls:
            setter(2)
        a, b = single_threaded_blas(), single_threaded_blas()
        a.__enter__()
        b.__enter__()
        a.__exit__(None, None, None)
        assert [g() for _, g in controls] == [1] * len(controls)
        b.__exit__(None, None, None)
        assert [g() for _, g in controls] == [2] * len(controls)
    finally:
        for (setter, _), n in zip(controls, original):
            setter(n)


def test_restored_after_an_exception():
    controls = _openblas_controls()
    if not controls:
        pytest.skip("no OpenBLAS found in this process")
    before = [g() for _, g in controls]
    with pytest.raises(RuntimeError, match="inside"):
        with single_threaded_blas():
            raise RuntimeError("inside")
    assert [g() for _, g in controls] == before
