"""The one loader of YAML and JSON documents: bounded, safe, every failure one located error.

Every document rwhe reads (dataset files, markers files, camera files,
exchange formats, capture folders, inline ``--board`` mappings) goes through
:func:`read_document` (a file) or :func:`parse_document` (text).  Parsing
uses a safe loader (plain data only, never Python objects) that also reads
YAML 1.2 floats such as ``1e-3`` as numbers; JSON is read as the YAML it is.
Two paths check it before the data are built.  Text with no ``&`` or ``*``
(no anchor or alias can be in it) is composed once into a tree of nodes,
checked there for nesting deeper than :data:`MAX_DEPTH` and duplicate keys,
and built from that tree; anything else (and whatever the composer refuses
or cannot nest that deep) first goes through a scan of the event stream that
also refuses aliases expanding to far more data than the file holds.  Both
give the same refusals, the first in the order of the text; keys are compared
as the data will hold them (``a``, ``'a'`` and ``!!str a`` are one key, ``1``
and ``"1"`` two).  Strict JSON is parsed by :mod:`json` (the same data,
faster).  Files over ``max_bytes`` are refused unread
(:func:`rwhe.io.atomic.read_text`).  Every problem is an
:class:`rwhe.errors.InputError` naming the file and, where it has one, the
line.

:class:`Dumper` and :class:`Flow` are the writing side: :func:`dump_yaml`
writes plain data, a :class:`Flow` list on one line.
"""

from __future__ import annotations

import gc
import json
import os
import re
from typing import Any

import yaml

from rwhe.errors import InputError
from rwhe.io.atomic import read_text

MAX_BYTES = 64 * 1024 * 1024
MAX_DEPTH = 32

_Base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class Loader(_Base):  # type: ignore[misc, valid-type]
    """Safe loader that also resolves YAML 1.2 floats without a dot (``1e-3``)."""


Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


class Dumper(getattr(yaml, "CSafeDumper", yaml.SafeDumper)):  # type: ignore[misc]
    """Safe dumper that writes :class:`Flow` lists on one line."""


class Flow(list):
    """A list :class:`Dumper` writes in flow style (``[1, 2, 3]``)."""


Dumper.add_representer(
    Flow, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))


def dump_yaml(doc: Any) -> str:
    """``doc`` (plain data) as YAML text, keys in their order, :class:`Flow` lists on one line."""
    return yaml.dump(doc, Dumper=Dumper, sort_keys=False, width=100, allow_unicode=True)


def _line(err: yaml.YAMLError) -> str:
    mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
    return f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""


def _yaml_message(err: yaml.YAMLError, text: str, what: str) -> str:
    """One line: what, where (line, column) and the problem."""
    if isinstance(err, yaml.reader.ReaderError):
        line = text.count("\n", 0, max(err.position, 0)) + 1
        return f"{what} at line {line}: {err.reason} (character {err.character!r})"
    problem = getattr(err, "problem", None) or str(err)
    return " ".join(f"{what}{_line(err)}: {problem}".split())


_STR = "tag:yaml.org,2002:str"
_SCALAR_TAGS = ("tag:yaml.org,2002:null", "tag:yaml.org,2002:bool", "tag:yaml.org,2002:int",
                "tag:yaml.org,2002:float", "tag:yaml.org,2002:binary", "tag:yaml.org,2002:timestamp")
_constructor = yaml.constructor.SafeConstructor()


def _key(tag: str, value: str) -> Any:
    """A scalar key (its resolved tag, its text) as the mapping built will hold it: two keys are one
    where a dict takes them for one (``a``, ``'a'``, ``!!str a``; ``1``, ``!!int 1``, ``0x1``), two
    otherwise (``1``, ``"1"``).  A key its tag cannot build from the text is (tag, text): the load
    refuses it in its turn."""
    if tag == _STR:
        return value
    if tag in _SCALAR_TAGS:
        try:
            key = _constructor.yaml_constructors[tag](_constructor, yaml.ScalarNode(tag, value))
            hash(key)
            return key
        except Exception:  # noqa: BLE001  any failure to build is the load's to report, in its order
            pass
    return (tag, value)


def _scan(text: str, file: str | None) -> None:
    """Check nesting depth, alias expansion and duplicate keys on the event stream."""
    stack: list[list] = []  # per open collection: [expanded size, anchor, keys seen | None, key next]
    sizes: dict[str, int] = {}  # anchor -> expanded node count
    literal = done = 0

    def slot(key: Any, mark) -> None:  # a node fills the next key or value of a mapping
        if stack and stack[-1][2] is not None:
            top = stack[-1]
            if top[3] and key is not None:
                if key[0] in top[2]:
                    raise InputError(f"duplicate key {key[1]!r} at line {mark.line + 1}", file=file)
                top[2].add(key[0])
            top[3] = not top[3]

    def grow(n: int) -> None:
        nonlocal done
        if stack:
            stack[-1][0] += n
        else:
            done += n

    loader = Loader(text)
    try:
        while loader.check_event():
            ev = loader.get_event()
            if isinstance(ev, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                literal += 1
                if len(stack) >= MAX_DEPTH:
                    raise InputError(f"nesting deeper than {MAX_DEPTH} levels at line "
                                     f"{ev.start_mark.line + 1}", file=file)
                slot(None, ev.start_mark)
                keyed = isinstance(ev, yaml.MappingStartEvent)
                stack.append([1, ev.anchor, set() if keyed else None, True])
            elif isinstance(ev, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                size, anchor, _, _ = stack.pop()
                if anchor:
                    sizes[anchor] = size
                grow(size)
            elif isinstance(ev, yaml.ScalarEvent):
                literal += 1
                tag = ev.tag                # resolved as the composer resolves it
                if tag is None or tag == "!":
                    tag = loader.resolve(yaml.ScalarNode, ev.value, ev.implicit)
                slot((_key(tag, ev.value), ev.value), ev.start_mark)
                if ev.anchor:
                    sizes[ev.anchor] = 1
                grow(1)
            elif isinstance(ev, yaml.AliasEvent):
                slot(None, ev.start_mark)
                grow(sizes.get(ev.anchor, 1))
                if done + sum(f[0] for f in stack) > max(4 * literal, 1_000_000):
                    raise InputError("aliases expand to far more data than the file holds",
                                     file=file)
    except yaml.YAMLError as e:
        raise InputError(_yaml_message(e, text, "YAML syntax error"), file=file) from None
    finally:
        loader.dispose()


def _scan_tree(root, file: str | None) -> None:
    """:func:`_scan`'s checks on a composed document without anchors or aliases (a tree of nodes):
    nesting depth and duplicate keys, the first refusal in the order of the event stream with the
    same message and line.  Scalar keys are compared by :func:`_key` of the tag the composer resolved,
    as the event scan compares them."""
    scalar, mapping = yaml.ScalarNode, yaml.MappingNode
    if root.__class__ is scalar:
        return
    todo = [(root, 0, None)]                # (node, its depth, the keys seen where it is a mapping's key)
    while todo:
        node, depth, keys = todo.pop()
        if node.__class__ is scalar:        # only keys are pushed as scalars
            key = _key(node.tag, node.value)
            if key in keys:
                raise InputError(f"duplicate key {node.value!r} at line {node.start_mark.line + 1}", file=file)
            keys.add(key)
            continue
        if depth >= MAX_DEPTH:
            raise InputError(f"nesting deeper than {MAX_DEPTH} levels at line {node.start_mark.line + 1}", file=file)
        if node.__class__ is mapping:
            seen: set = set()
            for k, v in reversed(node.value):
                if v.__class__ is not scalar:
                    todo.append((v, depth + 1, None))
                todo.append((k, depth + 1, seen))
        else:
            todo.extend((v, depth + 1, None) for v in reversed(node.value) if v.__class__ is not scalar)


class _NotJson(Exception):
    pass


def _json_pairs(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _NotJson            # the YAML path names the duplicate and its line
        out[k] = v
    return out


def _refuse_constant(name):
    raise _NotJson                    # NaN, Infinity: not JSON, and YAML reads them as strings


def _json(text: str) -> tuple[bool, Any]:
    """(True, data) where ``text`` is strict JSON without duplicate keys; else (False, None)."""
    head = text.lstrip()[:1]
    if head not in ("{", "["):
        return False, None
    try:
        return True, json.loads(text, object_pairs_hook=_json_pairs, parse_constant=_refuse_constant)
    except (_NotJson, ValueError, RecursionError):
        return False, None


def parse_document(text: str, file: str | None = None) -> Any:
    """The plain data of YAML (or JSON) ``text``; ``file`` names the source in errors.

    Strict JSON (an object or array, no duplicate keys, no NaN) is parsed by
    :mod:`json`, which gives the same data as the YAML path forty times faster;
    anything else, and every error, takes the YAML path with its checks.
    """
    is_json, data = _json(text)
    if is_json and _depth(data) <= MAX_DEPTH:
        return data
    if "&" not in text and "*" not in text:
        # No anchor and no alias can be in it: compose once (libyaml), check the tree of nodes, build the
        # data from it; the scan of the event stream would parse the text a second time.  Anything the
        # composer refuses, or nests deeper than the pure-Python composer's recursion reaches (no libyaml),
        # takes the path below, which reports it as it always did.
        # The cyclic garbage collector is paused meanwhile: the tens of thousands of nodes, lists and
        # floats of a dataset file set it off every 700 allocations, and its older generations walk every
        # object of the modules loaded (numpy, gtsam, cv2), a third of the load; plain data without
        # aliases holds no cycles for it to find.
        paused = gc.isenabled()
        gc.disable()
        loader = Loader(text)
        try:
            try:
                root = loader.get_single_node()
            except (yaml.YAMLError, RecursionError):   # the pure-Python composer recurses per level
                root = False
            if root is not False:
                if root is None:
                    return None
                _scan_tree(root, file)
                return loader.construct_document(root)
        except yaml.YAMLError as e:
            raise InputError(_yaml_message(e, text, "YAML error"), file=file) from None
        except (RecursionError, MemoryError):
            raise InputError("the document is too large or too deeply nested", file=file) from None
        finally:
            loader.dispose()
            if paused:
                gc.enable()
    _scan(text, file)
    try:
        return yaml.load(text, Loader=Loader)  # a safe loader: plain data only
    except yaml.YAMLError as e:
        raise InputError(_yaml_message(e, text, "YAML error"), file=file) from None
    except (RecursionError, MemoryError):
        raise InputError("the document is too large or too deeply nested", file=file) from None


def _depth(v: Any) -> int:
    depth, level = 0, [v]
    while level:
        level = [x for c in level for x in (c.values() if isinstance(c, dict) else c if isinstance(c, list) else ())
                 if isinstance(x, (dict, list))] if depth <= MAX_DEPTH else []
        depth += 1
    return depth


def read_document(path: str | os.PathLike, *, max_bytes: int = MAX_BYTES, what: str | None = None) -> Any:
    """The plain data of a YAML or JSON file, at most ``max_bytes`` read.

    ``what`` names the kind of file in messages ("markers": "the markers
    file is ... bytes"); see :func:`rwhe.io.atomic.read_text` for the
    messages of a file that cannot be read.
    """
    return parse_document(read_text(path, max_bytes, what), str(path))


__all__ = ["MAX_BYTES", "MAX_DEPTH", "Loader", "Dumper", "Flow", "dump_yaml", "parse_document", "read_document"]
