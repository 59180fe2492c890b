"""rwhe.numeric.single_threaded_blas: OpenBLAS on one thread inside, the counts restored after (the
robot-error field's dense factors; docs/benchmarks.md, "The orientation in the kernel, the joint noise
before the kinematic choice, the field's BLAS threads")."""

import numpy as np
import pytest

from rwhe.numeric import _openblas_controls, single_threaded_blas


@pytest.fixture
def controls():
    """Every loaded OpenBLAS's (set, get), each at two threads for the test, its own count again after."""
    import scipy.linalg  # noqa: F401 - its OpenBLAS too

    found = _openblas_controls()
    if not found:
        pytest.skip("no OpenBLAS found in this process (not Linux, or numpy built against another BLAS)")
    original = [g() for _, g in found]
    for setter, _ in found:
        setter(2)
    yield found
    for (setter, _), n in zip(found, original):
        setter(n)


def _counts(controls):
    return [g() for _, g in controls]


def test_one_thread_inside_and_the_counts_restored_after(controls):
    with single_threaded_blas():
        assert _counts(controls) == [1] * len(controls)
        a = np.random.default_rng(0).normal(size=(200, 200))
        np.linalg.cholesky(a @ a.T + 200 * np.eye(200))
    assert _counts(controls) == [2] * len(controls)


def test_restored_after_an_exception(controls):
    with pytest.raises(RuntimeError, match="inside"):
        with single_threaded_blas():
            raise RuntimeError("inside")
    assert _counts(controls) == [2] * len(controls)


def test_blocks_of_two_threads_that_overlap_restore_the_counts_at_the_last_exit(controls):
    """A enters, B enters, A leaves (B still on one thread), B leaves (the counts as before A)."""
    a, b = single_threaded_blas(), single_threaded_blas()
    a.__enter__()
    b.__enter__()
    a.__exit__(None, None, None)
    assert _counts(controls) == [1] * len(controls)
    b.__exit__(None, None, None)
    assert _counts(controls) == [2] * len(controls)


def test_a_library_loaded_inside_a_block_is_taken_and_restored(controls):
    """scipy's OpenBLAS is loaded inside the block only where the field is taken
    (rwhe.estimation.robot_field): single_thread_new_blas puts it on one thread and the last exit restores
    it; a library the block had not seen is left alone until then."""
    import rwhe.numeric as nm

    first, rest = controls[:1], controls[1:]
    if not rest:
        pytest.skip("one OpenBLAS in this process: nothing loaded later to take")
    saved = nm._openblas_controls
    nm._openblas_controls = lambda: first          # the block is entered before the others are loaded
    try:
        with single_threaded_blas():
            assert _counts(first) == [1] and _counts(rest) == [2] * len(rest)
            nm._openblas_controls = saved           # now they are
            nm.single_thread_new_blas()
            assert _counts(controls) == [1] * len(controls)
        assert _counts(controls) == [2] * len(controls)
    finally:
        nm._openblas_controls = saved
    nm.single_thread_new_blas()                     # outside a block: nothing
    assert _counts(controls) == [2] * len(controls)
