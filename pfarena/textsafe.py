"""Escaping strings from a level (ids, names, descriptions, notes, file names) for the formats
pfarena writes, so that a string is always shown as the text it is and never acts as markup.

* :func:`csv_text` -- a spreadsheet cell: text that begins with ``=``, ``+``, ``-``, ``@``, a tab
  or a carriage return would be run as a formula by Excel, LibreOffice or Google Sheets (CSV
  formula injection), so it gets a leading apostrophe (the OWASP advice). Numbers are not text and
  are never passed here: a negative velocity stays ``-0.5``.
* :func:`mpl_text` -- matplotlib text: ``$`` would start mathtext (``$\\q$`` even fails to parse).
* :func:`md_text` -- Markdown: raw HTML (``<script>``), links and images (``[x](...)``), code
  spans, table pipes and ``$`` (math on some renderers) are escaped; the text reads the same
  when rendered.

Standard library only.
"""

from __future__ import annotations

import html

__all__ = ["csv_text", "mpl_text", "md_text", "md_block", "md_code"]

#: First characters that make a spreadsheet treat a cell as a formula.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def csv_text(s: str) -> str:
    """``"=1+1"`` -> ``"'=1+1"``; any other text unchanged."""
    return "'" + s if s.startswith(FORMULA_START) else s


def mpl_text(s: str) -> str:
    """``"$\\q$"`` -> ``"\\$\\q\\$"``: matplotlib shows the dollars instead of parsing mathtext."""
    return str(s).replace("$", r"\$")


_MD = str.maketrans({"\\": "\\\\", "`": "\\`", "[": "\\[", "]": "\\]", "|": "\\|", "$": "\\$"})


def md_text(s: str) -> str:
    """Plain text for a Markdown paragraph, heading or table cell (one line)."""
    one = " ".join(str(s).splitlines())
    return html.escape(one, quote=False).translate(_MD)


def md_block(s: str) -> str:
    """Plain text of several lines (a description): each line as :func:`md_text`, and a line
    that would open a heading starts with a backslash."""
    out = []
    for line in str(s).splitlines():
        t = md_text(line)
        out.append("\\" + t if t.lstrip().startswith("#") else t)
    return "\n".join(out)


def md_code(s: str) -> str:
    """An inline code span that holds ``s`` verbatim whatever backticks it contains."""
    one = " ".join(str(s).splitlines())
    run, longest = 0, 0
    for c in one:
        run = run + 1 if c == "`" else 0
        longest = max(longest, run)
    fence = "`" * (longest + 1)
    pad = " " if one.startswith("`") or one.endswith("`") else ""
    return f"{fence}{pad}{one}{pad}{fence}"
