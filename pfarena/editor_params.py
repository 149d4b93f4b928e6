"""The editor's parameter panel: every parameter of :data:`pfarena.level.PARAMS`, with its range,
unit and meaning, edited in place and checked by the loader as it is typed in.

Nothing here lists parameters by hand: the section tabs are the sections of ``PARAMS`` (in table
order) and the rows are that section's parameters, ``ROWS`` to a page, so a parameter added to the
table appears in the editor without a change here. A value is checked with
:func:`pfarena.editing.param_from_text` (the loader's rule and message); a bad one turns its box red,
the panel's hint line says why in the loader's words, and the level keeps its last good value. A
good one is one undo step. An empty box puts back the default.
"""

from __future__ import annotations

from . import editing as E
from .level import PARAM_INDEX, PARAMS, LevelError, param_range

#: Parameter rows per page of the panel.
ROWS = 10
_BOX_OK = "#fafafa"
_BOX_SET = "#eef5ff"
_BOX_BAD = "#fde2e0"
_RED = "#d62728"


def sections() -> list[str]:
    """The sections of PARAMS, in table order."""
    return list(dict.fromkeys(p.section for p in PARAMS))


def section_params(section: str) -> list[str]:
    """The dotted keys of one section, in table order."""
    return [f"{p.section}.{p.key}" for p in PARAMS if p.section == section]


def short_range(p) -> str:
    """The allowed range as the panel shows it: ``[0, 9.22e18] integer`` rather than 19 digits."""
    import re

    if p.kind == "choice" and len(p.choices) > 3:  # a long list does not fit the panel's column
        return f"one of {len(p.choices)} (see help)"
    text = param_range(p).replace("`", "")
    return re.sub(r"\d{8,}", lambda m: f"{float(m.group()):.3g}", text)


def shown_value(v) -> str:
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


class ParamPanel:
    """Section tabs and ``ROWS`` rows of (key, value box, range and unit) inside ``rect``
    (figure coordinates ``[x, y, w, h]``) of the editor ``app`` (a LevelEditorApp)."""

    def __init__(self, app, rect):
        from matplotlib.widgets import Button

        from .editor_widgets import text_box_class

        TextBox = text_box_class()
        self.app = app
        fig = app.fig
        x, y, w, h = rect
        self.section = sections()[0]
        self.page = 0
        self.errors: dict[str, tuple[str, str]] = {}  # key -> (typed text, loader message)
        self.artists: list = []
        self.tabs: dict[str, Button] = {}
        names = sections()
        tw = (w - 0.004 * (len(names) - 1)) / len(names)
        for k, name in enumerate(names):
            bax = fig.add_axes([x + k * (tw + 0.004), y + h - 0.04, tw, 0.034])
            b = Button(bax, name, color="#e9e9e6", hovercolor="#dcdcd8")
            b.label.set_fontsize(8)
            b.on_clicked(lambda _ev, n=name: self.show_section(n))
            self.tabs[name] = b
        self.rows = []
        self.keys: list[str | None] = [None] * ROWS
        top = y + h - 0.09
        for i in range(ROWS):
            ry = top - i * 0.05
            tb = TextBox(fig.add_axes([x + 0.125, ry, 0.058, 0.032]), "", color=_BOX_OK, hovercolor="#f0f0f0")
            tb.text_disp.set_fontsize(8.5)
            tb.on_submit(lambda text, i=i: self.submit(i, text))
            tb.on_begin = lambda box, i=i: self._describe(i)
            label = fig.text(x, ry + 0.016, "", fontsize=8, va="center")
            rng = fig.text(x + 0.188, ry + 0.016, "", fontsize=7, va="center", color="#555")
            self.rows.append((tb, label, rng))
        self.more = Button(fig.add_axes([x + w - 0.06, top - ROWS * 0.05 + 0.012, 0.06, 0.03]), "more ▸",
                           color="#e9e9e6", hovercolor="#dcdcd8")
        self.more.label.set_fontsize(8)
        self.more.on_clicked(lambda _ev: self.next_page())
        self.hint = fig.text(x, y + 0.045, "", fontsize=7.5, color="#444", wrap=True, va="top")
        self.hint_width = w
        self.visible = True
        self.show_section(self.section, refresh=False)

    # -- layout ------------------------------------------------------------------------------

    def axes(self) -> list:
        return [b.ax for b in self.tabs.values()] + [r[0].ax for r in self.rows] + [self.more.ax]

    def boxes(self):
        return [r[0] for r in self.rows]

    def set_visible(self, on: bool) -> None:
        self.visible = on
        for b in self.tabs.values():
            b.ax.set_visible(on)
        for i, (tb, label, rng) in enumerate(self.rows):
            show = on and self.keys[i] is not None
            tb.ax.set_visible(show)
            label.set_visible(show)
            rng.set_visible(show)
        self.more.ax.set_visible(on and self._pages() > 1)
        self.hint.set_visible(on)

    def _pages(self) -> int:
        n = len(section_params(self.section))
        return max(1, -(-n // ROWS))

    def show_section(self, name: str, page: int = 0, refresh: bool = True) -> None:
        """Show section ``name`` (page ``page``) in the rows."""
        for tb in self.boxes():
            tb.stop_typing()
        self.section = name
        keys = section_params(name)
        self.page = page % self._pages()
        shown = keys[self.page * ROWS:(self.page + 1) * ROWS]
        self.keys = shown + [None] * (ROWS - len(shown))
        for tab, b in self.tabs.items():
            b.color = "#cfe3ff" if tab == name else "#e9e9e6"
            b.ax.set_facecolor(b.color)
        self.more.label.set_text(f"page {self.page + 1}/{self._pages()} ▸")
        pages = f" (page {self.page + 1} of {self._pages()})" if self._pages() > 1 else ""
        self.hint.set_text(f"{name}: {len(keys)} parameters{pages}. Click a value, type, Enter to apply; "
                           "Esc cancels, an empty box restores the default.")
        self.hint.set_color("#444")
        self.set_visible(self.visible)
        if refresh:
            self.app.refresh()
        else:
            self.fill(self.app.ed.state)

    def next_page(self) -> None:
        self.show_section(self.section, self.page + 1)

    def _describe(self, i: int) -> None:
        key = self.keys[i]
        if key is None:
            return
        p = PARAM_INDEX[key]
        unit = f" [{p.unit}]" if p.unit else ""
        paper = f" (paper: {p.paper})" if p.paper else ""
        self.hint.set_text(f"{key}{unit}: {p.doc}{paper} Default {shown_value(p.default)}.")
        self.hint.set_color("#444")

    # -- values ------------------------------------------------------------------------------

    def fill(self, data: dict) -> None:
        """Show the draft's values (a box being typed in, or holding a refused value, is left alone)."""
        for i, (tb, label, rng) in enumerate(self.rows):
            key = self.keys[i]
            if key is None:
                continue
            p = PARAM_INDEX[key]
            is_set = E.param_is_set(data, key) and E.param_value(data, key) != p.default
            label.set_text(p.key)
            label.set_weight("bold" if is_set else "normal")
            rng.set_text(f"{short_range(p)} {p.unit}".strip())
            if key in self.errors:
                text, _ = self.errors[key]
                color = _BOX_BAD
            else:
                text = shown_value(E.param_value(data, key))
                color = _BOX_SET if is_set else _BOX_OK
            tb.color = color
            tb.ax.set_facecolor(color)
            if not tb.capturekeystrokes:
                tb.text_disp.set_text(text)
                tb.cursor.set_visible(False)

    def submit(self, i: int, text: str) -> None:
        key = self.keys[i]
        if key is None or self.app._updating:
            return
        data = self.app.ed.state
        text = str(text).strip()
        if text == shown_value(E.param_value(data, key)) and key not in self.errors:
            return
        try:
            value = PARAM_INDEX[key].default if text == "" else E.param_from_text(key, text)
        except LevelError as e:
            self.errors[key] = (text, str(e))
            self.hint.set_text(f"✗ {e}")
            self.hint.set_color(_RED)
            self.app.message = f"Not set: {e}"
            self.app.refresh()
            return
        self.errors.pop(key, None)
        before = self.app.ed.state
        self.app._do(E.set_param, key, value)
        if self.app.ed.state is not before:
            self.app.message = f"Set {key} = {shown_value(value)}."
            self.hint.set_text(f"✓ {key} = {shown_value(value)}")
            self.hint.set_color("#2b7a2b")
        self.app.refresh()

    def forget_errors(self) -> None:
        """Drop refused values (after undo/redo the draft's values are shown again)."""
        self.errors.clear()
