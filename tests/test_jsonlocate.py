"""The loader under fuzzing (hypothesis), and the vectorised error locator (pfarena.jsonlocate)
against the token-by-token reference scanner ``pfarena.level._scan``.

Every hypothesis test is derandomized (the same examples on every run, no example database), so
a failure here is reproducible.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pfarena.level as L
from pfarena.jsonlocate import Doc, duplicate_key_offset, nth_value_offset, path_at
from pfarena.level import LevelError, parse_json_text, parse_level

ROOT = Path(__file__).resolve().parents[1]
PAPER = json.loads((ROOT / "levels" / "paper.json").read_text(encoding="utf-8"))

def fuzz(examples: int):
    return settings(derandomize=True, database=None, deadline=None, max_examples=examples,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# --------------------------------------------------------------------------------------------
# strategies
# --------------------------------------------------------------------------------------------

_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=8) | st.sampled_from(
    ['"', "\\", "\\\\", '\\"', "[", "]", "{", "}", ",", ":", "\\u0041", "x\"y", "é", "\n"])
_scalars = (st.none() | st.booleans() | st.integers(-10**6, 10**6)
            | st.floats(allow_nan=False, allow_infinity=False, width=64) | _text)
json_values = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=5)
                           | st.dictionaries(_text, inner, max_size=5), max_leaves=30)
layouts = st.sampled_from([None, 0, 1, 2]).flatmap(lambda indent: st.booleans().map(lambda a: (indent, a)))


def dumps(value, layout) -> str:
    indent, ascii_only = layout
    return json.dumps(value, indent=indent, ensure_ascii=ascii_only)


def ref_path(text: str, stop: int) -> str:
    return L._scan(text, stop)[0]


# --------------------------------------------------------------------------------------------
# the locator equals the reference scanner
# --------------------------------------------------------------------------------------------


@fuzz(600)
@given(json_values, layouts, st.data())
def test_the_path_at_any_offset_of_valid_json_is_the_reference_path(value, layout, data):
    text = dumps(value, layout)
    doc = Doc(text)
    for off in data.draw(st.lists(st.integers(0, len(text)), min_size=1, max_size=6)):
        assert path_at(doc, off) == ref_path(text, off), (text, off)


def _in_unterminated_string(text: str, pos: int) -> bool:
    import numpy as np

    from pfarena.jsonlocate import Doc

    q = Doc(text).q
    k = int(np.searchsorted(q, pos))
    return k % 2 == 1 and k == q.size


@fuzz(600)
@given(json_values, layouts, st.integers(0, 10**6), st.sampled_from(["del", "ins", "cut"]),
       st.sampled_from(list('x]}[{,:"\\ 0-')))
def test_syntax_errors_are_located_like_the_reference(value, layout, where, how, ch):
    text = dumps(value, layout)
    i = where % (len(text) + 1)
    broken = {"del": text[:i] + text[i + 1:], "ins": text[:i] + ch + text[i:], "cut": text[:i]}[how]
    try:
        json.loads(broken)
    except json.JSONDecodeError as e:
        if _in_unterminated_string(broken, e.pos):
            return  # the reference scanner reads the inside of such a string as tokens; the locator does not
        assert path_at(broken, e.pos) == ref_path(broken, e.pos), (broken, e.pos)
    except RecursionError:  # pragma: no cover - max_leaves keeps the nesting small
        pass


def _paths(value, prefix=""):
    """Every (container path, container) in a JSON value, containers only."""
    if isinstance(value, (dict, list)):
        yield prefix, value
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for k, v in items:
            yield from _paths(v, L.join_path(prefix, k))


@fuzz(400)
@given(json_values.filter(lambda v: isinstance(v, (dict, list))), layouts, st.data(),
       st.sampled_from(["NaN", "-Infinity", "1e999", "9" * 400, "dup"]))
def test_refused_literals_and_keys_are_located_like_the_reference(value, layout, data, bad):
    containers = list(_paths(value))
    path, box = data.draw(st.sampled_from(containers))
    sentinel = "\x00pfarena-bad\x00"
    if bad == "dup":
        if not isinstance(box, dict):
            return
        box["k"] = 1
        box[sentinel] = 2
    elif isinstance(box, dict):
        box[sentinel] = sentinel
    else:
        box.append(sentinel)
    text = dumps(value, layout)
    if bad == "dup":
        text = text.replace(json.dumps(sentinel, ensure_ascii=layout[1]), '"k"')
    else:
        text = text.replace(json.dumps(sentinel, ensure_ascii=layout[1]), bad)
        text = text.replace(f"{bad}:", json.dumps("\x00key") + ":")  # a sentinel used as a key stays a string
    try:
        parse_json_text(text)
    except LevelError as e:
        expected = L._scan(text)
        assert expected is not None
        assert e.path == expected[0][:200] + ("..." if len(expected[0]) > 200 else "")
        assert e.line == text.count("\n", 0, expected[1]) + 1
    else:  # pragma: no cover
        pytest.fail(f"accepted {text!r}")


def test_helpers_on_small_texts():
    text = '{"a": [1, {"b": NaN}], "c": {"d": 1, "d": 2}}'
    assert nth_value_offset(text, 2) == text.index("NaN")
    assert duplicate_key_offset(text, 2) == (text.rindex('"d"'), "d")
    assert path_at(text, text.index("NaN")) == "a[1].b"
    tricky = '{"a\\"[": [0, 1, '
    assert path_at(tricky, len(tricky)) == L._scan(tricky, len(tricky))[0] == '["a\\"["][2]'


# --------------------------------------------------------------------------------------------
# bounded work on a large bad file
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def big_text() -> str:
    """A level of about 16 MB (just under the size limit), ending in one robot to spoil."""
    data = copy.deepcopy(PAPER)
    n = 150_000
    data["robots"] = [{"id": f"r{i}", "x": 1.0, "y": 2.0, "radius": 0.1, "battery": 100} for i in range(n)]
    text = json.dumps(data, indent=1)
    assert L.MAX_FILE_BYTES * 0.7 < len(text) < L.MAX_FILE_BYTES, len(text)
    return text


BAD_ENDINGS = {
    "syntax": ('"y": 2.0', '"y": tru', "malformed JSON"),
    "nan": ('"y": 2.0', '"y": NaN', "NaN and Infinity are not allowed"),
    "duplicate": ('"y": 2.0', '"x": 2.0', "duplicate key 'x'"),
    "deep": ('"y": 2.0', '"y": ' + "[" * 40 + "]" * 40, "nesting deeper than"),
}


@pytest.mark.parametrize("kind", sorted(BAD_ENDINGS))
def test_a_large_file_with_one_bad_token_at_its_end_is_rejected_without_a_token_scan(big_text, monkeypatch, kind):
    """Bounded work: the reference scanner (one Python step per token) is never called; the error
    still names the path and line of the last robot."""
    good, bad, message = BAD_ENDINGS[kind]
    cut = big_text.rindex(good)
    text = big_text[:cut] + bad + big_text[cut + len(good):]

    def no_scan(*a, **kw):
        raise AssertionError("the token-by-token scan ran")

    monkeypatch.setattr(L.reading, "_scan", no_scan)
    with pytest.raises(LevelError) as info:
        parse_json_text(text.encode("utf-8"))
    e = info.value
    last = len(json.loads(big_text)["robots"]) - 1
    assert e.path.startswith(f"robots[{last}]"), str(e)
    assert message in e.message
    assert e.line == text.count("\n", 0, cut) + 1


def test_the_path_depends_only_on_the_text_before_the_offset(big_text):
    """The locator reads nothing past the offset: any text after it gives the same path."""
    off = big_text.rindex('"y"') + 5
    expected = path_at(big_text, off)
    assert expected.endswith(".y")
    for tail in ("", "]]]]}}}}", '"\\"\\\\', "garbage {[ \" ,,, :"):
        assert path_at(big_text[:off] + tail, off) == expected


# --------------------------------------------------------------------------------------------
# the loader under fuzzing
# --------------------------------------------------------------------------------------------

_BASE = {
    "format": "pfarena-level", "version": 1, "name": "fuzz", "world": {"width": 20, "height": 20},
    "obstacles": [{"id": "o1", "x": 10, "y": 10, "radius": 1}],
    "robots": [{"id": "r1", "x": 5.0, "y": 5.0, "radius": 0.2, "battery": 100},
               {"id": "r2", "x": 15.0, "y": 5.0, "radius": 0.2, "battery": 50, "goal": "g", "home": "h"}],
    "homes": [{"id": "h", "x": 3.0, "y": 3.0}], "goals": [{"id": "g", "x": 17.0, "y": 17.0}],
    "chargers": [{"id": "c", "x": 10.0, "y": 3.0}],
    "field": {"beta": 2.0}, "controller": {"mode": "switch"}, "run": {"steps": 10},
}

_wild = (st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=False, width=64)
         | st.floats(min_value=-1e6, max_value=1e6) | _text | st.just("") | st.just([]) | st.just({})
         | st.sampled_from(["r1", "g", "h", "c", "sum", "rate", "pfarena-level"]))


def _nodes(value, path=()):
    yield path
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _nodes(v, path + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _nodes(v, path + (i,))


@st.composite
def mutated_levels(draw):
    data = copy.deepcopy(_BASE)
    for _ in range(draw(st.integers(1, 4))):
        nodes = [p for p in _nodes(data) if p]
        if not nodes:
            break
        path = draw(st.sampled_from(nodes))
        parent = data
        for k in path[:-1]:
            parent = parent[k]
        action = draw(st.sampled_from(["set", "drop", "add"]))
        if action == "drop" and isinstance(parent, dict):
            del parent[path[-1]]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(_text)] = draw(_wild)
        elif action == "add" and isinstance(parent, list):
            parent.append(draw(_wild | st.just(copy.deepcopy(_BASE["robots"][0]))))
        else:
            parent[path[-1]] = draw(_wild)
    return data


def _one_line_level_error(fn, *a):
    try:
        return fn(*a)
    except LevelError as e:
        msg = str(e)
        assert "\n" not in msg and msg.strip() == msg and ": " in msg
        return None


@fuzz(2000)
@given(mutated_levels())
def test_the_loader_answers_any_level_with_a_level_or_one_line_error(data):
    level = _one_line_level_error(parse_level, data)
    if level is not None:  # what loads dumps to text that loads back equal
        assert parse_level(json.loads(L.dumps_level(level))) == level
    try:
        text = json.dumps(data, allow_nan=False)
    except ValueError:
        return
    parsed = _one_line_level_error(parse_json_text, text.encode("utf-8"))
    assert parsed == data or parsed is None


@fuzz(500)
@given(st.binary(max_size=300) | json_values.map(lambda v: json.dumps(v).encode("utf-8")))
def test_the_json_reader_answers_any_bytes_with_a_value_or_one_line_error(raw):
    _one_line_level_error(lambda b: parse_level(parse_json_text(b)), raw)
