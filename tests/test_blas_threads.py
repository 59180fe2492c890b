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
    for setter, _ in controls:
        setter(2)
    before = [g() for _, g in controls]
    with single_threaded_blas():
        assert [g() for _, g in controls] == [1] * len(controls)
        a = np.random.default_rng(0).normal(size=(200, 200))
        np.linalg.cholesky(a @ a.T + 200 * np.eye(200))
    assert [g() for _, g in controls] == before


def test_restored_after_an_exception():
    controls = _openblas_controls()
    if not controls:
        pytest.skip("no OpenBLAS found in this process")
    before = [g() for _, g in controls]
    with pytest.raises(RuntimeError, match="inside"):
        with single_threaded_blas():
            raise RuntimeError("inside")
    assert [g() for _, g in controls] == before
