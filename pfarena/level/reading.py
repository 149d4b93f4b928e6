"""Strict JSON reading: the text parser (duplicate keys, NaN, overflowing numbers and deep nesting
refused with a located :class:`~pfarena.level.LevelError`) and the capped, non-blocking file reader."""

from __future__ import annotations

import json
import math
import os
import re
import stat
from typing import Any

from .limits import MAX_FILE_BYTES, MAX_NESTING, LevelError

_IDENT_KEY = re.compile(r"[A-Za-z_$][A-Za-z0-9_$]*\Z")
#: One JSON token (after optional whitespace): a string, punctuation, a number or a bare word.
_TOKEN = re.compile(r'[ \t\n\r]*(?:("[^"\\]*(?:\\.[^"\\]*)*")|([{}\[\],:])'
                    r'|(-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?)|(-?[A-Za-z]+))', re.S)
_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)
_SURROGATE = re.compile("[\ud800-\udfff]")
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f]")
_CONTROL_TEXT = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")  # as _CONTROL, but tab, CR, LF are fine
#: Longest integer literal read (more digits than any finite 64-bit float has).
MAX_INT_DIGITS = 309


def join_path(parent: str, key: str | int) -> str:
    """``join_path("robots", 2)`` -> ``robots[2]``; ``join_path("robots[2]", "x")`` -> ``robots[2].x``.

    Keys that are not identifiers are quoted: ``notes["my key"]``. The root is ``""`` (shown as ``$``)."""
    if isinstance(key, int):
        return f"{parent}[{key}]"
    if _IDENT_KEY.match(key):
        return f"{parent}.{key}" if parent else key
    return f"{parent}[{json.dumps(key)}]"


def _line_col(text: str, pos: int) -> tuple[int, int]:
    line = text.count("\n", 0, pos) + 1
    return line, pos - (text.rfind("\n", 0, pos) + 1) + 1


class _Literal(Exception):
    """Raised from inside json.loads by the strict hooks; located afterwards by _scan."""


def _scan(text: str, stop: int | None = None) -> tuple[str, int, str] | None:
    """Walk the JSON tokens of ``text`` in order, tracking the JSON path, without recursion.

    The reference implementation, one Python step per token (tens of seconds on a 16 MiB file):
    the loader uses :mod:`pfarena.jsonlocate` instead, and the tests check both agree.

    Returns ``(path, offset, problem)`` for the first duplicate key or non-finite, overflowing or
    over-long number literal; with ``stop``, ``(path, offset, "")`` for the value being read at
    character offset ``stop`` (used to name the path of a syntax error). None if nothing is found.
    """
    stack: list[list] = []  # per open container: [is_object, key or index, seen keys]

    def path() -> str:
        out = ""
        for is_obj, k, _ in stack:
            if k is None:
                break
            out = join_path(out, k)
        return out

    last = len(text) + 1 if stop is None else stop
    for m in _TOKEN.finditer(text):
        kind = m.lastindex  # 1 string, 2 punctuation, 3 number, 4 bare word
        start = m.start(kind)
        if start >= last:
            return path(), start, ""
        tok = m.group(kind)
        if kind == 2:
            if tok == ",":
                if stack:
                    top = stack[-1]
                    if top[0]:
                        top[1] = None
                    else:
                        top[1] += 1
            elif tok == "{":
                stack.append([True, None, set()])
            elif tok == "[":
                stack.append([False, 0, None])
            elif tok != ":" and stack:
                stack.pop()
        elif kind == 1:
            top = stack[-1] if stack else None
            if top is not None and top[0] and top[1] is None:
                if "\\" in tok:
                    try:
                        key = json.loads(tok)
                    except ValueError:
                        key = tok[1:-1]
                else:
                    key = tok[1:-1]
                top[1] = key
                if key in top[2]:
                    return path(), start, f"duplicate key {key!r} (JSON keeps only the last one)"
                top[2].add(key)
        elif kind == 3:
            if len(tok) > 15 or "e" in tok or "E" in tok:
                problem = _number_problem(tok)
                if problem:
                    return path(), start, problem
        elif tok not in ("true", "false", "null"):
            return path(), start, f"invalid number literal {tok} (NaN and Infinity are not allowed)"
    return (path(), len(text), "") if stop is not None else None


def _number_problem(literal: str) -> str:
    if "." in literal or "e" in literal or "E" in literal:
        if not math.isfinite(float(literal)):
            return f"number literal {_clip(literal)} overflows a 64-bit float"
        return ""
    digits = len(literal.lstrip("-"))
    if digits > MAX_INT_DIGITS or not math.isfinite(float(int(literal))):
        return f"integer literal {_clip(literal)} overflows a 64-bit float"
    return ""


def _clip(text: str, n: int = 24) -> str:
    return text if len(text) <= n else f"{text[:n]}... ({len(text)} characters)"


#: Where a number literal could overflow a float: a run of 290+ digits, or a positive exponent of
#: two or more significant digits. Every number is parsed by json's own C code; only the literals
#: at these places (none in most files) are then checked one by one (:func:`_overflowing`).
_RISKY = (re.compile(r"[0-9]{290}"), re.compile(r"[eE]\+?0*[1-9][0-9]"))
_NUMBER = re.compile(r"-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?")


def _risky_at(text: str) -> list[int]:
    """For each of the _RISKY patterns, the offset of its first match (len(text) for none)."""
    out = []
    for rx in _RISKY:
        m = rx.search(text)
        out.append(m.start() if m else len(text))
    return out


def _overflowing(doc, first: list[int], before: int | None = None) -> tuple[int, str, str] | None:
    """``(offset, literal, problem)`` of the first number literal outside strings that overflows a
    float (or has more than MAX_INT_DIGITS digits), before offset ``before`` if given; ``first``
    is what :func:`_risky_at` found (the scan starts there)."""
    import heapq

    import numpy as np

    text, q = doc.text, doc.q
    end = len(text) if before is None else before
    covered = -1
    for at in heapq.merge(*(((m.start() for m in rx.finditer(text, f, end))) for rx, f in zip(_RISKY, first))):
        if at < covered:
            continue  # inside a literal already judged
        start = at
        while start > 0 and text[start - 1] in "0123456789-+.eE":
            start -= 1
            if start < covered:
                break
        tok = _NUMBER.match(text, start)
        if tok is None or int(np.searchsorted(q, start)) % 2:  # not a number, or inside a string
            covered = at + 1
            continue
        covered = tok.end()
        problem = _number_problem(tok.group())
        if problem:
            return start, tok.group(), problem
    return None


class _Hooks:
    """The strict hooks of one ``json.loads`` call. They count their calls, so a refused literal
    is "the n-th NaN/Infinity" or "the n-th object to close", which :mod:`pfarena.jsonlocate`
    turns into an offset without a Python loop over the tokens."""

    __slots__ = ("counts", "kind")

    def __init__(self):
        self.counts = {"const": 0, "object": 0}
        self.kind = ""

    def parse_constant(self, name: str):
        self.counts["const"] += 1
        self.kind = "const"
        raise _Literal(name)

    def pairs(self, pairs: list[tuple[str, Any]]) -> dict:
        self.counts["object"] += 1
        out: dict[str, Any] = {}
        for k, v in pairs:
            if k in out:
                self.kind = "object"
                raise _Literal(k)
            out[k] = v
        return out

    def locate(self, doc, literal: str) -> tuple[str, int, str] | None:
        """``(path, offset, problem)`` of the literal or key the hooks refused."""
        from .. import jsonlocate as JL

        n = self.counts[self.kind]
        if self.kind == "object":
            hit = JL.duplicate_key_offset(doc, n)
            if hit is None:
                return None
            pos, key = hit
            return (join_path(JL.path_at(doc, pos), key), pos,
                    f"duplicate key {key!r} (JSON keeps only the last one)")
        pos = JL.nth_value_offset(doc, n, "const")
        if pos is None:
            return None
        return JL.path_at(doc, pos), pos, f"invalid number literal {literal} (NaN and Infinity are not allowed)"


def _located(text: str, path: str, pos: int, problem: str) -> LevelError:
    line, col = _line_col(text, pos)
    return LevelError(path, f"{problem} at line {line} column {col}", line=line, column=col)


def _depth(obj: Any, limit: int) -> int:
    """Nesting depth of a parsed JSON value: the number of arrays/objects on the deepest path
    (as in the text: ``[[1]]`` is 2, a scalar 0). Iterative (no recursion); stops once over ``limit``."""
    stack = [(obj, 1)]
    worst = 0
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict):
            children = o.values()
        elif isinstance(o, (list, tuple)):
            children = o
        else:
            continue
        worst = max(worst, d)
        if d > limit:
            return d
        stack.extend((v, d + 1) for v in children)
    return worst


_NOT_BRACKET = re.compile(r"[^\[\]{}]+")
_PAIR = re.compile(r"\[\]|\{\}")


def _too_deep(text: str) -> bool:
    """Might ``text`` nest deeper than MAX_NESTING? Without a Python loop over characters: drop the
    strings and everything but brackets, then strip innermost ``[]``/``{}`` pairs MAX_NESTING
    times; a well-formed text within the limit is then empty. True also for unbalanced brackets."""
    skeleton = _NOT_BRACKET.sub("", _STRING.sub("", text))
    for _ in range(MAX_NESTING):
        reduced = _PAIR.sub("", skeleton)
        if reduced == skeleton:
            break
        skeleton = reduced
    return bool(skeleton)


#: Above this many characters the nesting check runs vectorised (numpy) rather than by regex passes.
_BIG_TEXT = 1 << 20


def parse_json_text(text: str | bytes) -> Any:
    """Strict JSON: UTF-8, no NaN/Infinity/overflowing literals, no duplicate keys, bounded size and
    nesting. Raises LevelError naming the JSON path and, for text-level problems, line and column."""
    if isinstance(text, (bytes, bytearray)):
        if len(text) > MAX_FILE_BYTES:
            raise LevelError("", f"file is {len(text)} bytes, over the {MAX_FILE_BYTES}-byte limit")
        try:
            text = bytes(text).decode("utf-8-sig")
        except UnicodeDecodeError as e:
            line = text.count(b"\n", 0, e.start) + 1
            col = e.start - (text.rfind(b"\n", 0, e.start) + 1) + 1
            raise LevelError("", f"not UTF-8: invalid byte 0x{text[e.start]:02x} at line {line} column {col} "
                             f"(byte offset {e.start})", line=line, column=col) from None
    elif text.startswith("\ufeff"):
        text = text[1:]
    if len(text) > MAX_FILE_BYTES:
        raise LevelError("", f"text is {len(text)} characters, over the {MAX_FILE_BYTES} limit")
    # Bound nesting before json recurses into it (a deep file would raise RecursionError).
    doc = None  # the vectorised analysis of the text, made at most once (pfarena.jsonlocate)
    if text.count("[") + text.count("{") > MAX_NESTING and (len(text) > _BIG_TEXT or _too_deep(text)):
        from ..jsonlocate import Doc, first_too_deep, path_at

        doc = Doc(text)
        pos = first_too_deep(doc, MAX_NESTING)  # None: brackets unbalanced, json says where
        if pos is not None:
            raise _located(text, path_at(doc, pos), pos, f"nesting deeper than {MAX_NESTING} levels")
    hooks = _Hooks()
    failure: tuple | None = None
    try:
        value = json.loads(text, parse_constant=hooks.parse_constant, object_pairs_hook=hooks.pairs)
    except json.JSONDecodeError as e:
        failure = (e.pos, f"malformed JSON: {e.msg}")
    except _Literal as e:
        failure = ("literal", str(e))
    except ValueError:  # an integer literal too long for int(): found below
        failure = (len(text), "")
    except RecursionError:  # pragma: no cover - the bracket scan above bounds the depth
        raise LevelError("", f"nesting deeper than {MAX_NESTING} levels") from None
    first = _risky_at(text)
    risky = min(first) < len(text)
    if failure is None and not risky:
        return value
    from .. import jsonlocate as JL

    doc = doc or JL.Doc(text)
    if failure is not None and failure[0] == "literal":
        found = hooks.locate(doc, failure[1])
        if found is None:  # pragma: no cover - the locator and json disagree
            raise LevelError("", f"invalid JSON literal or duplicate key {_clip(failure[1])}")
    elif failure is not None:
        found = (None, failure[0], failure[1])
    else:
        found = None
    big = _overflowing(doc, first, None if found is None else found[1]) if risky else None
    if big is not None:  # a number before the other problem (or the only problem)
        found = (None, big[0], big[2])
    if found is None:
        return value
    path, pos, problem = found
    if not problem:  # pragma: no cover - json refused a number the scan did not find
        raise LevelError("", "a number literal cannot be read")
    raise _located(text, JL.path_at(doc, pos) if path is None else path, pos, problem) from None


def _file_kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_file_capped(path: str | os.PathLike, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes, for any reader of user files.

    Never blocks and never reads without bound: the file is opened non-blocking (a FIFO with no
    writer does not hang), must be a regular file (not a FIFO, device or socket: LevelError),
    and is read to at most ``limit + 1`` bytes (a file that grows past the limit while read is
    refused too). A directory raises IsADirectoryError; a missing file FileNotFoundError."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(21, "Is a directory", os.fspath(path))
        if not stat.S_ISREG(st.st_mode):
            raise LevelError("", f"is {_file_kind(st.st_mode)}, not a regular file; levels are read only "
                             "from regular files")
        if st.st_size > limit:
            raise LevelError("", f"file is {st.st_size} bytes, over the {limit}-byte limit")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        chunks, total = [], 0
        while total <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > limit:
            raise LevelError("", f"file is over the {limit}-byte limit")
        return b"".join(chunks)
    finally:
        os.close(fd)
