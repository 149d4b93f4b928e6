"""A live window for ``pfarena play --show``: a matplotlib animation of the frames; space pauses.

The window knows nothing about the simulation: it pulls frames from ``advance()`` (which steps the
run and returns a PIL image, or None when the run is over) on a timer. The blocking ``show`` call
is injectable, so the window can be built and driven headless (Agg) in tests.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

#: Backends that cannot open a window.
NON_INTERACTIVE = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template", "module://matplotlib_inline.backend_inline"})


def interactive_backend() -> str | None:
    """The name of matplotlib's backend if it can open a window, else None."""
    import matplotlib

    name = matplotlib.get_backend()
    return None if name.lower() in NON_INTERACTIVE else name


class LiveWindow:
    """One figure showing frames as they come.

    ``advance()`` -> PIL image or None (finished). ``interval_ms``: timer period. Keys: space
    toggles pause; matplotlib's own keys (``q`` closes) still work.
    """

    def __init__(self, advance: Callable[[], object], first_frame, title: str = "pfarena",
                 interval_ms: float = 50.0):
        import matplotlib.pyplot as plt
        from matplotlib.animation import FuncAnimation

        self.advance = advance
        self.paused = False
        self.finished = False
        self.frames_shown = 1
        img = np.asarray(first_frame.convert("RGB"))
        h, w = img.shape[:2]
        dpi = 100.0
        self.fig = plt.figure(figsize=(w / dpi, h / dpi + 0.3), dpi=dpi)
        try:
            self.fig.canvas.manager.set_window_title(title)
        except AttributeError:
            pass
        self.ax = self.fig.add_axes((0.0, 0.0, 1.0, h / (h + 30.0)))
        self.ax.set_axis_off()
        self.image = self.ax.imshow(img, interpolation="nearest")
        self.status = self.fig.text(0.01, 1.0 - 4.0 / (h + 30.0), "", va="top", fontsize=9)
        self._set_status()
        self.fig.canvas.mpl_connect("key_press_event", self.on_key)
        self.anim = FuncAnimation(self.fig, self.update, interval=interval_ms, cache_frame_data=False,
                                  blit=False)

    def _set_status(self) -> None:
        if self.finished:
            text = "finished (close the window to exit)"
        elif self.paused:
            text = "paused: press space to resume"
        else:
            text = "playing: space pauses, q closes"
        self.status.set_text(text)

    def on_key(self, event) -> None:
        if event.key == " ":
            self.toggle()

    def toggle(self) -> None:
        if self.finished:
            return
        self.paused = not self.paused
        self._set_status()
        self.fig.canvas.draw_idle()

    def update(self, _frame=None):
        """One timer tick: pull and show the next frame unless paused or finished."""
        if self.paused or self.finished:
            return (self.image,)
        img = self.advance()
        if img is None:
            self.finished = True
            self._set_status()
            if self.anim.event_source is not None:
                self.anim.event_source.stop()
            return (self.image,)
        self.image.set_data(np.asarray(img.convert("RGB")))
        self.frames_shown += 1
        return (self.image,)

    def run(self, show: Callable[["LiveWindow"], None] | None = None) -> int:
        """Open the window and block until it is closed. ``show`` replaces the blocking
        ``plt.show()``: it is called with this window (tests drive :meth:`update` and key events
        from it). Returns the number of frames shown."""
        import matplotlib.pyplot as plt

        try:
            if show is None:
                plt.show()
            else:
                show(self)
        finally:
            plt.close(self.fig)
        return self.frames_shown
