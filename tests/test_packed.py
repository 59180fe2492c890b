"""The packed form of large symmetric matrices in result files (rwhe.result.packed): every number kept to the bit,
the lists of older files still read, bad forms refused naming the file and the field."""

import json

import numpy as np
import pytest

from rwhe.errors import InputError
from rwhe.result.packed import PACKED, pack_symmetric, unpack_symmetric


def _spd(n, seed=0):
    A = np.random.default_rng(seed).normal(size=(n, n))
    C = A @ A.T * 1e-7
    return np.tril(C) + np.tril(C, -1).T                       # exactly symmetric


def test_round_trip_is_bit_exact_and_smaller():
    C = _spd(366)
    p = json.loads(json.dumps(pack_symmetric(C)))
    assert p["packed"] == PACKED and p["n"] == 366
    assert np.array_equal(unpack_symmetric(p), C)
    assert len(json.dumps(p)) < 0.3 * len(json.dumps(C.tolist()))


def test_lists_and_none_still_read():
    C = _spd(5)
    assert np.array_equal(unpack_symmetric(C.tolist()), C)
    assert unpack_symmetric(None) is None
    assert unpack_symmetric(pack_symmetric(np.zeros((0, 0)))).shape == (0, 0)


@pytest.mark.parametrize("value, message", [
    ({"packed": "upper float32", "n": 2, "data": ""},
     "expected a packed matrix {packed: 'lower float64 base64', n, data}, got keys ['data', 'n', 'packed']"),
    ({"packed": PACKED, "n": 2, "data": "not base64!"}, "the packed matrix's data is not base64"),
    ({"packed": PACKED, "n": 3, "data": pack_symmetric(np.eye(2))["data"]},
     "the packed matrix holds 24 bytes; n = 3 needs 48"),
    ([[1.0, 2.0, 3.0]], "expected a square matrix, got shape (1, 3)"),
])
def test_bad_forms_name_the_field(value, message):
    with pytest.raises(InputError) as e:
        unpack_symmetric(value, "robot_errors.covariance_xzw")
    assert e.value.reason == message and e.value.field == "robot_errors.covariance_xzw"


def test_a_result_file_with_a_broken_field_covariance_names_file_and_field(tmp_path):
    from rwhe import solve
    from rwhe.datasets.synthetic import simulate
    from rwhe.result import dumps_result, load_result

    ds, _ = simulate(seed=5, n_captures=12)
    d = solve(ds, robot_errors="independent").to_dict()
    d["robot_errors"] = {"model": "correlated", "covariance_xzw": {"packed": PACKED, "n": 3, "data": "AAAA"}}
    path = tmp_path / "r.json"
    path.write_text(dumps_result(d))
    with pytest.raises(InputError) as e:
        load_result(path)
    assert str(e.value) == (f"{path}: robot_errors.covariance_xzw: the packed matrix holds 3 bytes; n = 3 needs 48")
