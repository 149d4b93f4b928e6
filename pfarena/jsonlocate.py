"""Where in a JSON text: the JSON path of a character offset, found with numpy in a few passes
over the text, so that naming the place of an error costs well under a second even at the loader's
16 MiB size limit.

The loader (:mod:`pfarena.level`) first learns *where* a problem is (the offset of a syntax error
from ``json``, the n-th NaN/Infinity or object its strict hooks refused, or the offset of an
overflowing literal), and only then asks this module for the path there. Only the text before
that offset is scanned for the path.

How: the real quotes (those not escaped by an odd run of backslashes) delimit the strings; the
structural characters ``{ } [ ] , :`` outside them, with a running depth, give the chain of open
containers at the offset; per container, the commas at its own depth give an array index, and
the first string after its last comma gives an object key. The results equal those of the
token-by-token reference scanner ``pfarena.level.reading._scan`` (the tests compare both on random texts).

numpy and the standard library only; imported only when a level is being rejected.
"""

from __future__ import annotations

import json
import re

import numpy as np

__all__ = ["path_at", "nth_value_offset", "duplicate_key_offset", "first_too_deep"]

_OPEN = (ord("{"), ord("["))
_LBRACE, _RBRACE, _LBRACK, _RBRACK = ord("{"), ord("}"), ord("["), ord("]")
_COMMA, _COLON, _QUOTE, _BSLASH = ord(","), ord(":"), ord('"'), ord("\\")
_NOT_WS = re.compile(r"[^ \t\n\r]")
_CONSTANT = re.compile(r"NaN|-?Infinity")


def _codes(text: str) -> np.ndarray:
    """The text as an array of code points, so that indices are character offsets."""
    return np.frombuffer(text.encode("utf-32-le", "surrogatepass"), dtype=np.uint32)


def _real_quotes(a: np.ndarray) -> np.ndarray:
    """Offsets of the ``"`` not preceded by an odd number of backslashes (sorted)."""
    q = np.flatnonzero(a == _QUOTE)
    b = np.flatnonzero(a == _BSLASH)
    if q.size == 0 or b.size == 0:
        return q
    # runs of consecutive backslashes: their last offset and length
    brk = np.flatnonzero(np.diff(b) != 1)
    ends = np.append(b[brk], b[-1])
    starts = np.insert(b[brk + 1], 0, b[0])
    lengths = ends - starts + 1
    k = np.searchsorted(ends, q - 1)
    k_ok = k < ends.size
    hit = np.zeros(q.size, dtype=bool)
    hit[k_ok] = ends[k[k_ok]] == q[k_ok] - 1
    run = np.zeros(q.size, dtype=np.int64)
    run[hit] = lengths[k[hit]]
    return q[run % 2 == 0]


class Doc:
    """A text analysed once: code points ``a``, real quotes ``q`` and the structural characters
    outside strings (offsets ``pos``, characters ``ch``, depth after each ``depth``).

    A quote's status depends only on the backslashes right before it, and a structural
    character's only on the quotes before it, so the analysis of any prefix is this one cut at
    the prefix's end, even when the text is broken after it."""

    def __init__(self, text: str):
        self.text = text
        a = self.a = _codes(text)
        q = self.q = _real_quotes(a)
        m = ((a == _LBRACE) | (a == _RBRACE) | (a == _LBRACK) | (a == _RBRACK) | (a == _COMMA) | (a == _COLON))
        pos = np.flatnonzero(m)
        if q.size:
            pos = pos[np.searchsorted(q, pos) % 2 == 0]  # an even number of quotes before: outside strings
        ch = a[pos]
        step = np.zeros(pos.size, dtype=np.int64)
        step[(ch == _LBRACE) | (ch == _LBRACK)] = 1
        step[(ch == _RBRACE) | (ch == _RBRACK)] = -1
        self.pos, self.ch, self.depth = pos, ch, np.cumsum(step)


def _doc(text: str | Doc) -> Doc:
    return text if isinstance(text, Doc) else Doc(text)


def _key(text: str, start: int, stop: int) -> str:
    tok = text[start:stop + 1]
    if "\\" in tok:
        try:
            return json.loads(tok)
        except ValueError:
            pass
    return tok[1:-1]


def path_at(text: str | Doc, offset: int) -> str:
    """The JSON path (as :func:`pfarena.level.join_path` spells it, root ``""``) of the value being
    read at character ``offset``: ``robots[2].x`` for an offset at the value of ``x``; the
    container's path where no key is read yet. ``text[:offset]`` should be a valid JSON prefix (it
    is, up to the offset ``json`` reports)."""
    from .level import join_path

    doc = _doc(text)
    text, q = doc.text, doc.q
    offset = max(0, min(int(offset), len(text)))
    k = int(np.searchsorted(q, offset))
    straddle = None  # a string that starts before the offset and ends after it is read whole
    if k % 2 == 1:
        if k < q.size:
            straddle = (int(q[k - 1]), int(q[k]))
        else:  # unterminated: no string token there
            offset = int(q[k - 1])
        k -= 1
    n = int(np.searchsorted(doc.pos, offset))
    if n == 0:
        return ""
    depth, ch, pos = doc.depth[:n], doc.ch[:n], doc.pos[:n]
    is_open = (ch == _LBRACE) | (ch == _LBRACK)
    top = int(depth[-1])
    chain: list[int] = []  # index (into pos) of the open container at each depth, outermost first
    upper = n
    for d in range(top, 0, -1):
        at = np.flatnonzero(is_open[:upper] & (depth[:upper] == d))
        upper = int(at[-1])
        chain.append(upper)
    chain.reverse()
    path = ""
    for lvl, i in enumerate(chain):
        d = lvl + 1
        nxt = chain[lvl + 1] if lvl + 1 < len(chain) else n
        seg_end = int(pos[nxt]) if nxt < n else offset
        own = (ch[i + 1:nxt] == _COMMA) & (depth[i + 1:nxt] == d)  # the commas of this container
        if ch[i] == _LBRACK:
            path = join_path(path, int(np.count_nonzero(own)))
            continue
        last = own.size - 1 - int(own[::-1].argmax()) if own.any() else -1
        after = int(pos[i + 1 + last]) if last >= 0 else int(pos[i])
        j = int(np.searchsorted(q, after, side="right"))
        if j < k and q[j] < seg_end:
            key = _key(text, int(q[j]), int(q[j + 1]))
        elif straddle is not None and nxt == n and after < straddle[0]:
            key = _key(text, *straddle)
        else:
            return path
        path = join_path(path, key)
    return path


def _next_non_ws(text: str, a: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """For each offset, the first offset at or after it that is not JSON whitespace."""
    p = starts.copy()
    ws = np.zeros(0x80, dtype=bool)
    ws[[32, 9, 10, 13]] = True
    for _ in range(64):
        inside = p < a.size
        c = np.full(p.size, ord("x"), dtype=np.uint32)
        c[inside] = a[p[inside]]
        w = (c < 0x80) & ws[np.minimum(c, 0x7F)]
        if not w.any():
            return p
        p[w] += 1
    for idx in np.flatnonzero((p < a.size) & np.isin(a[np.minimum(p, a.size - 1)], [32, 9, 10, 13])):
        m = _NOT_WS.search(text, int(p[idx]))
        p[idx] = m.start() if m else a.size
    return p


def nth_value_offset(text: str | Doc, n: int, kind: str = "any") -> int | None:
    """Offset of the ``n``-th (1-based) value of one kind in a syntactically valid JSON text, in
    document order: ``"int"`` (a number without ``.``, ``e``, ``E``), ``"float"`` (one with),
    ``"const"`` (NaN, Infinity, -Infinity) or ``"any"`` of these. This is the literal the ``n``-th
    call of the loader's hook for that kind saw (``true``, ``false`` and ``null`` call none)."""
    sk = _doc(text)
    a = sk.a
    if kind == "const":  # bare words are few: find them by regex, keep those outside strings
        seen = 0
        for m in _CONSTANT.finditer(sk.text):
            if int(np.searchsorted(sk.q, m.start())) % 2 == 0:
                seen += 1
                if seen == n:
                    return m.start()
        return None
    after = sk.pos[(sk.ch == _LBRACK) | (sk.ch == _COMMA) | (sk.ch == _COLON)] + 1
    starts = np.concatenate(([0], after)).astype(np.int64)
    first = _next_non_ws(sk.text, a, starts)
    first = first[first < a.size]
    c = a[first]
    second = a[np.minimum(first + 1, a.size - 1)]
    const = (c == ord("N")) | (c == ord("I")) | ((c == ord("-")) & (second == ord("I")))
    num = ((c == ord("-")) | ((c >= ord("0")) & (c <= ord("9")))) & ~const
    if kind == "const":
        hits = first[const]
    elif kind == "any":
        hits = first[const | num]
    else:
        starts = first[num]
        # a number runs to the next structural character (whitespace after it has no . e E)
        ends = sk.pos[np.minimum(np.searchsorted(sk.pos, starts, side="right"), sk.pos.size - 1)]
        ends = np.where(ends > starts, ends, a.size)
        marks = np.concatenate(([0], np.cumsum((a == ord(".")) | (a == ord("e")) | (a == ord("E")),
                                               dtype=np.int64)))
        is_float = marks[ends] - marks[starts] > 0
        hits = starts[is_float] if kind == "float" else starts[~is_float]
    return int(hits[n - 1]) if 0 < n <= hits.size else None


def duplicate_key_offset(text: str | Doc, n: int) -> tuple[int, str] | None:
    """``(offset, key)`` of the first repeated key of the ``n``-th (1-based) object to close, in a
    syntactically valid JSON text (the object the loader's pairs hook refused)."""
    sk = _doc(text)
    text, q = sk.text, sk.q
    closes = np.flatnonzero(sk.ch == _RBRACE)
    if not 0 < n <= closes.size:
        return None
    c = int(closes[n - 1])
    d = int(sk.depth[c]) + 1
    before = np.flatnonzero((sk.ch[:c] == _LBRACE) & (sk.depth[:c] == d))
    if before.size == 0:
        return None
    o = int(before[-1])
    colons = np.flatnonzero((sk.ch == _COLON) & (sk.depth == d))
    colons = colons[(colons > o) & (colons < c)]
    seen = set()
    for i in colons:
        e = int(np.searchsorted(q, sk.pos[i])) - 1  # the key's closing quote is the last quote before ':'
        if e < 1:
            continue
        key = _key(text, int(q[e - 1]), int(q[e]))
        if key in seen:
            return int(q[e - 1]), key
        seen.add(key)
    return None


def first_too_deep(text: str | Doc, limit: int) -> int | None:
    """Offset of the first ``[`` or ``{`` (outside strings) that opens level ``limit + 1``."""
    sk = _doc(text)
    deep = np.flatnonzero(((sk.ch == _LBRACE) | (sk.ch == _LBRACK)) & (sk.depth > limit))
    return int(sk.pos[deep[0]]) if deep.size else None
