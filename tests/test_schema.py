"""The shipped JSON Schema: it is current, it is valid draft 2020-12, every level in levels/
satisfies it, and it agrees with the loader on the bad corpus in tests/levels/ and on every
parameter's range."""

from __future__ import annotations

import copy
import json
from importlib import resources
from pathlib import Path

import pytest

jsonschema = pytest.importorskip("jsonschema")

from conftest import BAD_LEVELS, EXPECTED, GOOD_LEVELS, REPO  # noqa: E402  (shared with test_schema/test_level)

from pfarena.level import (  # noqa: E402
    PARAMS,
    SCHEMA_DIALECT,
    SCHEMA_PATH,
    LevelError,
    join_path,
    json_schema,
    parse_json_text,
    parse_level,
    schema_text,
)


@pytest.fixture(scope="module")
def validator():
    return jsonschema.Draft202012Validator(json_schema())


def _schema_errors(validator, data) -> list:
    return sorted(validator.iter_errors(data), key=lambda e: list(e.absolute_path))


def _path(err) -> str:
    out = ""
    for part in err.absolute_path:
        out = join_path(out, part)
    return out


def _prefix(outer: str, inner: str) -> bool:
    """Is JSON path ``outer`` the same as, or an ancestor of, ``inner``?"""
    return outer == "" or inner == outer or inner.startswith(outer + ".") or inner.startswith(outer + "[")


def test_committed_schema_is_the_generated_one():
    committed = Path(SCHEMA_PATH).read_text(encoding="utf-8")
    assert committed == schema_text(), "pfarena/data/level.schema.json is stale: run `python -m pfarena.level`"


def test_schema_is_package_data():
    text = resources.files("pfarena").joinpath("data/level.schema.json").read_text(encoding="utf-8")
    assert json.loads(text) == json_schema()


def test_schema_is_valid_draft_2020_12():
    schema = json_schema()
    assert schema["$schema"] == SCHEMA_DIALECT
    jsonschema.Draft202012Validator.check_schema(schema)


def test_schema_documents_every_parameter_with_its_default():
    defs = json_schema()["$defs"]
    for p in PARAMS:
        prop = defs[p.section]["properties"][p.key]
        assert prop["default"] == p.default
        assert p.doc in prop["description"]
        if p.unit:
            assert p.unit in prop["description"]


@pytest.mark.parametrize("path", GOOD_LEVELS, ids=lambda p: str(p.relative_to(REPO)))
def test_every_level_validates_against_the_schema(path, validator):
    data = json.loads(path.read_text(encoding="utf-8"))
    assert _schema_errors(validator, data) == []


def test_schema_key_is_accepted_by_both(validator):
    data = json.loads((REPO / "levels" / "paper.json").read_text(encoding="utf-8"))
    data["$schema"] = "../pfarena/data/level.schema.json"
    assert _schema_errors(validator, data) == []
    parse_level(data)


def test_corpus_is_classified():
    assert set(EXPECTED) == {p.name for p in BAD_LEVELS}
    assert {v["schema"] for v in EXPECTED.values()} <= {"reject", "accept", "n/a"}
    # enough of each kind for the agreement test to mean something
    kinds = [v["schema"] for v in EXPECTED.values()]
    assert kinds.count("reject") >= 20 and kinds.count("accept") >= 10 and kinds.count("n/a") >= 5


@pytest.mark.parametrize("path", BAD_LEVELS, ids=lambda p: p.name)
def test_loader_and_schema_agree_on_the_bad_corpus(path, validator):
    kind = EXPECTED[path.name]["schema"]
    with pytest.raises(LevelError) as info:
        parse_level(parse_json_text(path.read_bytes()))
    loader_path = info.value.path
    if kind == "n/a":
        # not RFC 8259 JSON: the problem is in the text, so it carries a line and column
        assert info.value.line is not None and info.value.column is not None
        return
    data = json.loads(path.read_text(encoding="utf-8"))
    errors = _schema_errors(validator, data)
    if kind == "accept":
        assert errors == [], f"the schema rejects {path.name}; mark it 'reject' in expected.json"
        return
    assert errors, f"the schema accepts {path.name}, which the loader rejects at {loader_path}"
    # at least one schema error points at the loader's path or an enclosing object
    assert any(_prefix(_path(e), loader_path) for e in errors), (loader_path, [(_path(e), e.message) for e in errors])


def _paper() -> dict:
    return json.loads((REPO / "levels" / "paper.json").read_text(encoding="utf-8"))


def _cases():
    for p in PARAMS:
        if p.kind == "choice":
            yield p, p.choices[0], True
            yield p, p.choices[-1] + "x", False
            continue
        if p.minimum is not None:
            below = p.minimum - (1 if p.kind == "int" else max(abs(p.minimum) * 0.5, 1e-3))
            yield p, below, False
            if not p.exclusive_min:
                yield p, p.minimum, True
        if p.maximum is not None:
            yield p, p.maximum, True
            yield p, p.maximum + (1 if p.kind == "int" else abs(p.maximum)), False
        yield p, True, False  # a boolean is never a number
        if p.kind == "int":
            yield p, p.default + 0.5, False


def _assert_agree(validator, data: dict, path: str, ok: bool) -> None:
    """The schema and the loader both accept ``data`` (ok) or both reject it, the loader at ``path``."""
    schema_ok = not _schema_errors(validator, data)
    try:
        parse_level(copy.deepcopy(data))
        loader_ok = True
    except LevelError as e:
        loader_ok = False
        assert e.path == path, str(e)
    assert (schema_ok, loader_ok) == (ok, ok)


@pytest.mark.parametrize("param,value,ok", list(_cases()),
                         ids=lambda v: f"{v.section}.{v.key}" if hasattr(v, "section") else repr(v))
def test_loader_and_schema_agree_on_every_parameter_range(param, value, ok, validator):
    data = _paper()
    data.setdefault(param.section, {})[param.key] = value
    if param.section == "controller" and param.key == "stall_window":
        data["robots"] = data["robots"][:1]  # keep the history limit out of the way
    if param.section == "field" and param.key in ("alpha", "beta"):
        data["chargers"] = []  # keep the cross-field rule beta/alpha < 100 % out of the way
    _assert_agree(validator, data, f"{param.section}.{param.key}", ok)


@pytest.mark.parametrize("key,value,ok", [("description", "two\r\nlines\tand a tab", True), ("name", "two\nlines", False),
                                          ("description", "bell\x07", False), ("name", "caf\u00e9 \u2603", True)])
def test_loader_and_schema_agree_on_text(key, value, ok, validator):
    data = _paper()
    data[key] = value
    _assert_agree(validator, data, key, ok)
