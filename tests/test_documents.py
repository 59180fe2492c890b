"""The one document loader (rwhe.io.documents): every YAML/JSON reader of the package goes through it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from rwhe.errors import InputError
from rwhe.io import documents as D


def _error(text, tmp_path, name="d.yaml", **kw):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(InputError) as e:
        D.read_document(p, **kw)
    return str(e.value)


def test_json_and_yaml_give_the_same_data(tmp_path):
    doc = {"a": [1, 2.5, 1e-3, -7, None, True, "x"], "b": {"c": [[1, 2], [3, 4]], "d": 12345678901234567890}}
    p = tmp_path / "d.json"
    p.write_text(json.dumps(doc))
    assert D.read_document(p) == doc == yaml.load(p.read_text(), Loader=D.Loader)
    p.write_text(json.dumps(doc, indent="\t"))                     # tabs: JSON, not YAML indentation
    assert D.read_document(p) == doc


def test_json_is_checked_as_yaml_is(tmp_path):
    assert _error('{"a": 1,\n "a": 2}', tmp_path, "d.json") == f"{tmp_path / 'd.json'}: duplicate key 'a' at line 2"
    deep = "[" * 40 + "]" * 40
    assert "nesting deeper than 32 levels at line 1" in _error(deep, tmp_path, "d.json")
    assert _error('{"a": 1', tmp_path, "d.json") == (f"{tmp_path / 'd.json'}: YAML syntax error at line 2, column 1: "
                                                     "did not find expected ',' or '}'")
    assert _error("x" * 200, tmp_path, "d.json", max_bytes=100).endswith("the file is 200 bytes; at most 100 are read")
    assert D.parse_document('{"x": NaN}') == {"x": "NaN"}         # not JSON: read as YAML reads it


def test_markers_and_camera_files_are_hardened(tmp_path):
    from rwhe.estimation import robot_world as M
    from rwhe.io.exchange import read_camera_yaml

    p = tmp_path / "m.yaml"
    p.write_text("dictionary: DICT_4X4_50\nmarkers:\n  3: [[0, 1, 0], [1, 1, 0], [1, 0, 0], [0, 0, 0]]\n"
                 "dictionary: DICT_5X5_50\n")
    with pytest.raises(InputError, match=r"m.yaml: duplicate key 'dictionary' at line 4$"):
        M.read_markers(p)
    c = tmp_path / "c.yaml"
    c.write_text("camera:\n  K: [[800, 0, 320], [0, 800, 240], [0, 0, 1]]\n  K: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n")
    with pytest.raises(InputError, match=r"duplicate key 'K' at line 3$"):
        read_camera_yaml(c)
    c.write_text("camera:\n  K: [[800, 0, 320], [0, 800, 240], [0, 0, 1]]\n  image_size: [640, 480]\n  lens: x\n")
    with pytest.raises(InputError) as e:
        read_camera_yaml(c)
    assert e.value.field == "camera.lens" and "unknown key 'lens'" in str(e.value)
    c.write_text("camera:\n  K: [[800, 0, 320], [0, 800, 240], [0, 0, 1]]\n  image_size: [640, 480]\n")
    cam = read_camera_yaml(c)
    assert cam.image_size == (640, 480) and np.all(cam.dist == 0)
    assert M.read_camera_file(c).image_size == (640, 480)


def test_dump_writes_flow_lists_on_one_line():
    text = D.dump_yaml({"K": [D.Flow([1.0, 0.0]), D.Flow([0.0, 1.0])], "name": "x"})
    assert text == "K:\n- [1.0, 0.0]\n- [0.0, 1.0]\nname: x\n"
    assert D.parse_document(text) == {"K": [[1.0, 0.0], [0.0, 1.0]], "name": "x"}


def _by_event_scan(text):
    """What the loader gave before it composed once (issue 16): the event-stream scan, then the load."""
    D._scan(text, "f.yaml")
    try:
        return yaml.load(text, Loader=D.Loader)
    except yaml.YAMLError as e:
        raise InputError(D._yaml_message(e, text, "YAML error"), file="f.yaml") from None


@pytest.mark.parametrize("text", [
    "a: 1\nb: {c: 1, c: 2}\nb: 3\n",                      # the first duplicate in the stream, nested
    "a:\n  b: 1\n  b: 2\nc: " + "[" * 40 + "]" * 40 + "\n",   # a duplicate before deep nesting
    "- " + "[" * 33 + "]" * 33 + "\n- {a: 1, a: 2}\n",    # deep nesting before a duplicate
    "[" * 32 + "]" * 32, "[" * 33 + "]" * 33,             # 32 levels pass, 33 do not
    "? [1]\n: 1\n? [1]\n: 2\n",                            # collections as keys: not compared
    "a: 1\n---\nb: 2\n", "a: [1, 2\n", "x: !!python/object:os.system 1\n", "", "# only a comment\n", "3",
    "a: 1e-3\nb: 1_000\nc: 0x1F\nd: yes\ne: 2001-12-14\n<<: {f: 1}\n",
    "a: &x 1\nb: *x\n", "a: *x\n",                         # anchors and aliases: the event scan itself
])
def test_one_parse_refuses_and_reads_as_the_event_scan_did(text):
    def outcome(f):
        try:
            return "data", f(text)
        except InputError as e:
            return "refused", str(e)
    assert outcome(lambda t: D.parse_document(t, "f.yaml")) == outcome(_by_event_scan)


_KEYS = [                                       # (text, the duplicate's line, or the data: no duplicate)
    ("a: 1\na: 2\n", 2), ("a: 1\n'a': 2\n", 2), ("!!str a: 1\n'a': 2\n", 2), ("a: 1\n!!str a: 2\n", 2),
    ("1: x\n!!int 1: y\n", 2), ("1: x\n0x1: y\n", 2), ("~: 1\nnull: 2\n", 2),  # one key in the data
    ('1: x\n"1": y\n', {1: "x", "1": "y"}), ("a: 1\nb: {'a': 2}\n", {"a": 1, "b": {"a": 2}}),  # two keys
]


@pytest.mark.parametrize("text, line", _KEYS)
@pytest.mark.parametrize("path", ["one parse", "event scan"])
def test_duplicate_keys_are_the_keys_the_data_holds(text, line, path):
    """A key is a duplicate where the mapping built would hold it once (``a``, ``'a'`` and ``!!str a``
    are one string), whichever path checks it: an anchor sends the text through the event scan."""
    if path == "event scan":
        text += "z: &anchor 3\n"
    if isinstance(line, dict):
        assert D.parse_document(text, "f.yaml") == dict(line, **({"z": 3} if path == "event scan" else {}))
        return
    with pytest.raises(InputError) as e:
        D.parse_document(text, "f.yaml")
    key = text.split("\n")[line - 1].split(":")[0].split()[-1].strip("'\"")
    assert str(e.value) == f"f.yaml: duplicate key {key!r} at line {line}"


@pytest.mark.parametrize("text, line", _KEYS)
def test_the_two_paths_compare_keys_alike(text, line):
    tree = yaml.compose(text, Loader=D.Loader)
    outcomes = []
    for check in (lambda: D._scan_tree(tree, "f.yaml"), lambda: D._scan(text, "f.yaml")):
        try:
            check()
            outcomes.append(None)
        except InputError as e:
            outcomes.append(str(e))
    assert outcomes[0] == outcomes[1] and (outcomes[0] is None) == isinstance(line, dict)


def test_deep_nesting_without_libyaml_is_the_depth_error(monkeypatch):
    """The pure-Python composer recurses once a level: 2,000 levels exhaust the stack before any check
    runs; the event scan, which does not recurse, names the depth as libyaml's path does."""
    pure = type("Pure", (yaml.SafeLoader,), {"yaml_implicit_resolvers": D.Loader.yaml_implicit_resolvers})
    monkeypatch.setattr(D, "Loader", pure)
    deep = "a: " + "[" * 2000 + "]" * 2000 + "\n"
    with pytest.raises(InputError) as e:
        D.parse_document(deep, "f.yaml")
    assert str(e.value) == "f.yaml: nesting deeper than 32 levels at line 1"
    assert D.parse_document("a: [[1e-3]]\n", "f.yaml") == {"a": [[0.001]]}   # the fallback still reads


def test_results_are_written_as_pyyamls_emitter_writes_them():
    """The YAML result file is PyYAML's text whichever emitter writes it: libyaml writes an empty key
    differently (``'': 1`` for ``? ''`` then ``: 1``), such data take PyYAML's."""
    from rwhe.result.base import dumps_result

    for d in ({"estimator": "x", "": 1.5, "notes": ["", {"": "a"}]}, {"a": {"": None}}, {"a": "", "b": [1, "x"]},
              {"estimator": "park", "X": [[1.0, 0.0], [0.0, 1.0]], "note": "plain ascii: text"}):
        assert dumps_result(d, yaml_out=True) == yaml.dump(d, Dumper=yaml.SafeDumper, sort_keys=False)
