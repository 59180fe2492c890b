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


def test_scipy_imported_inside_a_block_leaves_every_count_as_it_was():
    """In a fresh process (numpy's OpenBLAS loaded, scipy's not): scipy.linalg imported inside the block, as the
    field's solve does, rescans the libraries, which makes new ctypes objects for numpy's; it must not be saved
    again at one thread (it was: numpy stayed on one thread after every solve that took the field)."""
    import subprocess
    import sys

    code = """
import numpy
from rwhe.numeric import _openblas_controls, single_threaded_blas, single_thread_new_blas
before = [g() for _, g in _openblas_controls()]
for s, _ in _openblas_controls():
    s(2)
with single_threaded_blas():
    import scipy.linalg
    loaded = [g() for _, g in _openblas_controls()]
    single_thread_new_blas()
    inside = [g() for _, g in _openblas_controls()]
after = [g() for _, g in _openblas_controls()]
print(len(before), inside, after, [2] + loaded[1:])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split(" ", 1)
    if out[0] == "0":
        pytest.skip("no OpenBLAS found in this process")
    inside, after, expected = (eval(x) for x in out[1].replace("] [", "]|[").split("|"))
    if len(inside) < 2:
        pytest.skip("numpy and scipy share one OpenBLAS here: no library is loaded inside the block")
    assert inside == [1] * len(inside)
    assert after == expected                # numpy's as set before the block, scipy's as it was loaded
