"""Small pieces the level editor's window is built from: a text box that gives the keyboard back,
and the snapping grid.

:func:`text_box_class` returns a matplotlib ``TextBox`` subclass (matplotlib is imported lazily):

* **Enter** submits and releases the keyboard, so the next key is a shortcut again (``p``
  previews instead of typing a "p" into the box); **Escape** puts back the text the box had when
  typing began and releases the keyboard without submitting;
* each keystroke redraws only the box (a blit where the canvas supports it, else one coalesced
  ``draw_idle``), never the whole figure: the stock box redraws the entire window, heatmap and
  all, on every key, and typed text then trails the keyboard by seconds;
* a click elsewhere stops typing only in the box that was being typed in, and a hidden box (on
  the other tab of the side panel) takes neither clicks nor keys.
"""

from __future__ import annotations

import math

#: Grid steps the snap may use, world units; the editor picks about 40 cells across the world.
SNAP_STEPS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0,
              200.0, 250.0, 500.0, 1000.0, 2000.0, 5000.0)


def snap_step(width: float, height: float, cells: int = 40) -> float:
    """The grid step for a ``width x height`` world: the step of :data:`SNAP_STEPS` closest (on
    a log scale) to ``max(width, height) / cells``. ``snap_step(20, 20) == 0.5``."""
    target = max(width, height) / cells
    return min(SNAP_STEPS, key=lambda s: abs(math.log(s / target)))


def snap(value: float, step: float) -> float:
    """``value`` rounded to the nearest multiple of ``step``, free of binary noise:
    ``snap(16.981, 0.5) == 17.0``, ``snap(0.30000000000000004, 0.1) == 0.3``."""
    return float(f"{round(value / step) * step:.10g}")


def text_box_class():
    """The editor's TextBox class (see the module docstring)."""
    from matplotlib.widgets import TextBox

    class EditorTextBox(TextBox):
        on_begin = None  # optional callable(box), called when typing begins (the editor shows help)

        def ignore(self, event):
            # a hidden box (another tab of the panel) neither takes clicks nor keys
            return super().ignore(event) or not self.ax.get_visible()

        def begin_typing(self):
            self._before = self.text
            super().begin_typing()
            if self.on_begin is not None:
                self.on_begin(self)

        def stop_typing(self):
            if self.capturekeystrokes:
                super().stop_typing()

        def cancel_typing(self):
            """Escape: the text from before typing began, no submit, keyboard released."""
            if not self.capturekeystrokes:
                return
            self.text_disp.set_text(getattr(self, "_before", self.text))
            events, self.eventson = self.eventson, False
            try:
                super().stop_typing()
            finally:
                self.eventson = events

        def _keypress(self, event):
            if self.ignore(event) or not self.capturekeystrokes:
                return
            if event.key in ("enter", "return"):
                self.consumed = event  # the editor's own key handler skips this event
                self.stop_typing()  # submits once, then the keys are shortcuts again
                return
            if event.key == "escape":
                self.consumed = event
                self.cancel_typing()
                return
            super()._keypress(event)

        def _rendercursor(self):
            """The stock cursor placement, then a redraw of this box alone."""
            fig = self.ax.get_figure(root=True)
            renderer = fig._get_renderer()
            if renderer is None:
                return super()._rendercursor()
            text = self.text_disp.get_text()
            bb_text = self.text_disp.get_window_extent(renderer)
            self.text_disp.set_text(text[:self.cursor_index] or ",")
            bb_width = self.text_disp.get_window_extent(renderer)
            if bb_text.y0 == bb_text.y1:
                bb_text.y0 -= bb_width.height / 2
                bb_text.y1 += bb_width.height / 2
            elif not text[:self.cursor_index]:
                bb_text.x1 = bb_text.x0
            else:
                bb_text.x1 = bb_text.x0 + bb_width.width
            self.cursor.set(segments=[[(bb_text.x1, bb_text.y0), (bb_text.x1, bb_text.y1)]], visible=True)
            self.text_disp.set_text(text)
            self.redraw_box()

        def redraw_box(self):
            fig = self.ax.get_figure(root=True)
            canvas = fig.canvas
            renderer = fig._get_renderer()
            if renderer is not None and getattr(canvas, "supports_blit", False) and hasattr(canvas, "copy_from_bbox"):
                for a in (self.ax.patch, *self.ax.spines.values(), self.text_disp, self.cursor):
                    self.ax.draw_artist(a)
                canvas.blit(self.ax.bbox)
            else:
                canvas.draw_idle()

    return EditorTextBox
