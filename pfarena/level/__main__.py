"""``python -m pfarena.level``: regenerate pfarena/data/level.schema.json and the parameter tables
of docs/level-format.md from the parameter table."""

from __future__ import annotations

import os

from .schema import SCHEMA_PATH, render_doc, schema_text

if __name__ == "__main__":  # python -m pfarena.level: regenerate the schema file and the doc tables
    import sys

    with open(SCHEMA_PATH, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(schema_text())
    docs = os.path.join(os.path.dirname(os.path.dirname(SCHEMA_PATH)), "..", "docs", "level-format.md")
    if os.path.exists(docs):
        with open(docs, encoding="utf-8") as fh:
            text = fh.read()
        with open(docs, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(render_doc(text))
    print(f"wrote {SCHEMA_PATH}" + (f" and {os.path.normpath(docs)}" if os.path.exists(docs) else ""), file=sys.stderr)
