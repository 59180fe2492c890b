"""The field's linear start (rwhe.estimation.field_evidence.field_mean, back substitution through the evidence's
elimination) against the dense posterior mean of the same linearised model (field_check.posterior_mean)."""

from __future__ import annotations

import numpy as np
import pytest
from test_field_select import _drawn

from rwhe.estimation.field_check import posterior_mean
from rwhe.estimation.field_evidence import eliminate, field_features, field_mean


@pytest.mark.parametrize("scale, board, amplitude", [(1.0, 1.0, 2.0), (0.3, 1.0, 0.5), (3.0, 2.0, 10.0)])
def test_field_mean_is_the_posterior_mean(scale, board, amplitude):
    lin, phi, _ = _drawn()
    e = eliminate(lin, scale, board)
    got = field_mean(lin, e, field_features(phi), amplitude)
    ref = posterior_mean(lin, np.arange(lin.n), scale, board, phi, amplitude)
    assert got is not None and ref is not None
    x, db = got
    x_ref, db_ref = ref
    assert np.max(np.abs(x - x_ref)) <= 1e-10 * np.max(np.abs(x_ref))
    assert np.max(np.abs(db - db_ref)) <= 1e-10 * np.max(np.abs(db_ref))
    other = field_mean(lin, e, field_features(phi), 2 * amplitude)[0]   # another amplitude, another mean
    assert np.max(np.abs(other - x_ref)) > 1e-6 * np.max(np.abs(x_ref))
