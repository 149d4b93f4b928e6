"""The interactive level editor: a matplotlib window over :class:`pfarena.editing.Editor`.

Why it lives here and not in ``tools/``: ``pfarena edit LEVEL`` must work for anyone who
installed the package, and an installed package has no ``tools/`` directory (and the package
never imports ``tools/``). So the GUI class is :class:`LevelEditorApp` in this module, and
``tools/level_editor.py`` is a thin launcher that calls :func:`open_editor`. All editing logic
(operations, undo/redo, validation, saving) is in :mod:`pfarena.editing`, which has no GUI import;
this module only turns mouse and key events into those operations and draws the result.

The controls are listed once, in :data:`pfarena.editor_keys.CONTROLS` (the window's help,
``pfarena edit --help`` and docs/editor.md show that table). In short: tools by toolbar button or
key (select ``v``/Esc, obstacle ``o``, robot ``r``, home ``h``, goal ``g``, charger ``c``, delete
``x``); click places, drag moves, scroll resizes; positions snap to a grid (``n`` toggles it); the
side panel's two tabs edit the selected item and the world, and every level parameter
(:mod:`pfarena.editor_params`, generated from ``PARAMS``); ctrl+z/ctrl+y undo/redo, ctrl+s save,
``p`` preview (an animation played in the window, :mod:`pfarena.editor_preview`). Text boxes
give the keyboard back on Enter and Esc (:mod:`pfarena.editor_widgets`).

The scene (:mod:`pfarena.editor_scene`) is drawn over the static obstacle field of the level's
``field`` parameters, recomputed whenever an obstacle or one of those parameters changes. Items the
loader objects to are drawn red and the status bar shows
the loader's one-line message. Save is atomic and refuses an invalid level. Preview runs N control
steps, writes PNG frames with the renderer of ``pfarena play`` into ``<level>.preview/`` and plays
them over the scene.
"""

from __future__ import annotations

import os
from pathlib import Path

from . import editing as E
from .editor_keys import SNAP_KEY, TOOL_KEYS
from .editor_preview import write_preview  # noqa: F401  (part of this module's API)
from .editor_widgets import snap, snap_step, text_box_class
from .level import LevelError

TOOLS = ("select", "obstacle", "polygon", "wall", "robot", "home", "goal", "charger", "delete")
TOOL_LABELS = {"select": "Select  v", "obstacle": "Obstacle  o", "polygon": "Polygon  y", "wall": "Wall  w",
               "robot": "Robot  r", "home": "Home  h", "goal": "Goal  g", "charger": "Charger  c",
               "delete": "Delete  x"}
#: Tools that draw a shape point by point (Enter finishes it, Esc drops it) -> the obstacle shape.
SHAPE_TOOLS = {"polygon": "polygon", "wall": "segment"}
#: Pick radius of the mouse, in screen pixels.
PICK_PX = 9.0
#: Item fields with a text box, in panel order; each item shows those of
#: :func:`pfarena.editing.item_fields` it has (a polygon its id, a wall its id and thickness) (a robot's per-robot drains are edited with ``pfarena level`` or in the file).
GUI_FIELDS = ("id", "x", "y", "radius", "thickness", "battery", "goal", "home", "battery_capacity", "capacity", "rate")
#: Vertical distance between two item text boxes (figure fraction).
BOX_STEP = 0.039
#: Vertical distance between two of the world's text boxes (figure fraction).
WORLD_STEP = 0.042
#: Labels shorter than the field name, where the name would not fit the panel (empty box: default 1).
GUI_LABELS = {"battery_capacity": "battery size"}

_BG = "#f4f4f2"
_PANEL = "#ffffff"
_ACTIVE = "#cfe3ff"
_BUTTON = "#e9e9e6"
_HOVER = "#dcdcd8"
_OK = "#e3f4e1"
_BAD = "#fde2e0"
_RED = "#d62728"


class NoDisplay(RuntimeError):
    """No interactive matplotlib backend is available (headless machine)."""


class LevelEditorApp:
    """The editor window. ``LevelEditorApp(editor)`` builds the figure (``self.fig``) on the current
    matplotlib backend; :meth:`show` enters the event loop. Tests drive it with synthetic events.
    """

    def __init__(self, editor: E.Editor, *, preview_steps: int = 200, preview_dir: str | os.PathLike | None = None,
                 figsize=(13.5, 8.6)):
        import matplotlib.pyplot as plt
        from matplotlib.widgets import Button

        TextBox = text_box_class()

        self.ed = editor
        self.tool = "select"
        #: Points of the polygon or wall being drawn (world units).
        self.pending: list[tuple[float, float]] = []
        self.selected: str | None = None
        self.drag: tuple[str, float, float, int] | None = None
        self._drag_count = 0
        self.preview_steps = int(preview_steps)
        self.preview_dir = preview_dir
        self.message = "Ready. Pick a tool (toolbar or key), click to place, drag to move, scroll to resize."
        self.snap_on = True
        self.page = "item"
        self._updating = False
        self._live = _interactive_backend()

        fig = self.fig = plt.figure(figsize=figsize, facecolor=_BG)
        mgr = getattr(fig.canvas, "manager", None)
        if mgr is not None and getattr(mgr, "key_press_handler_id", None) is not None:
            fig.canvas.mpl_disconnect(mgr.key_press_handler_id)  # our keys, not pyplot's (s, o, g, ...)
            try:
                mgr.set_window_title("pfarena level editor")
            except Exception:
                pass

        # --- scene --------------------------------------------------------------------------
        from .editor_scene import SceneView

        self.scene = SceneView(fig, [0.045, 0.105, 0.60, 0.80], self.ed.state)
        self.ax, self.heat, self.cax = self.scene.ax, self.scene.heat, self.scene.cax

        # --- toolbar ------------------------------------------------------------------------
        self.buttons: dict[str, Button] = {}
        labels = [(t, TOOL_LABELS[t]) for t in TOOLS] + [("undo", "Undo  ^Z"), ("redo", "Redo  ^Y"),
                                                           ("save", "Save  ^S"), ("preview", "Preview  p"),
                                                           ("snap", f"Snap  {SNAP_KEY}")]
        x, w, gap = 0.008, 0.0625, 0.0045
        for k, (name, label) in enumerate(labels):
            if k == len(TOOLS):
                x += 0.012  # separate tools from actions
            bax = fig.add_axes([x, 0.935, w, 0.045])
            b = Button(bax, label, color=_BUTTON, hovercolor=_HOVER)
            b.label.set_fontsize(8.5)
            for s in bax.spines.values():
                s.set_edgecolor("#b9b9b4")
            b.on_clicked(lambda _ev, n=name: self._button(n))
            self.buttons[name] = b
            x += w + gap

        # --- side panel ---------------------------------------------------------------------
        px = 0.70
        panel = fig.add_axes([px - 0.012, 0.105, 0.31, 0.80])
        panel.set_facecolor(_PANEL)
        panel.set_xticks([])
        panel.set_yticks([])
        for s in panel.spines.values():
            s.set_edgecolor("#d0d0cc")
        panel.set_navigate(False)
        self.panel = panel
        self.page_buttons: dict[str, Button] = {}
        for k, (name, label) in enumerate((("item", "Item & world"), ("params", "Parameters"))):
            b = Button(fig.add_axes([px + k * 0.143, 0.862, 0.138, 0.034]), label, color=_BUTTON, hovercolor=_HOVER)
            b.label.set_fontsize(9)
            b.on_clicked(lambda _ev, n=name: self.show_page(n))
            self.page_buttons[name] = b
        self.sel_title = fig.text(px, 0.832, "", fontsize=11, weight="bold")
        self.sel_hint = fig.text(px, 0.810, "", fontsize=8, color="#555")
        #: A polygon's or wall's points, size and centroid, under its boxes.
        self.shape_text = fig.text(px, 0.6, "", fontsize=9, color="#333", linespacing=1.5, va="top")
        self.boxes: dict[str, TextBox] = {}
        fields = GUI_FIELDS
        def textbox(y: float, label: str, initial: str = "") -> TextBox:
            tb = TextBox(fig.add_axes([px + 0.075, y, 0.2, 0.036]), f"{label} ", initial=initial,
                         color="#fafafa", hovercolor="#f0f0f0", label_pad=0.02)
            tb.label.set_fontsize(9)
            tb.text_disp.set_fontsize(9)
            return tb

        for k, name in enumerate(fields):
            tb = textbox(0.755 - min(k, len(GUI_FIELDS) - 1) * BOX_STEP, GUI_LABELS.get(name, name))
            tb.on_submit(lambda text, n=name: self._field_submit(n, text))
            self.boxes[name] = tb
        self.world_title = fig.text(px, 0.445, "World", fontsize=11, weight="bold")
        self.world_boxes: dict[str, TextBox] = {}
        for k, name in enumerate(("width", "height", "name")):
            tb = textbox(0.400 - k * WORLD_STEP, name)
            tb.on_submit(lambda text, n=name: self._world_submit(n, text))
            self.world_boxes[name] = tb
        self.steps_box = textbox(0.400 - 3 * WORLD_STEP, "preview steps", str(self.preview_steps))
        self.steps_box.on_submit(self._steps_submit)
        help_text = ("o r h g c: place obstacle, robot, home, goal, charger\n"
                     "y polygon  w wall: click points, Enter ends, Esc drops\n"
                     "v select  x delete   drag: move   right click: delete\n"
                     f"scroll: resize   arrows: nudge (shift ×10)   {SNAP_KEY}: snap\n"
                     "^Z undo   ^Y redo   ^S save   p preview\n"
                     "text box: Enter applies, Esc cancels")
        self.help_text = fig.text(px, 0.112, help_text, fontsize=8, color="#444", linespacing=1.5,
                                  family="monospace")
        self.counts_text = fig.text(px, 0.243, "", fontsize=9, color="#333", linespacing=1.5)
        from .editor_params import ParamPanel

        self.params = ParamPanel(self, (px, 0.115, 0.29, 0.735))
        from .editor_preview import PreviewPlayer

        self.player = PreviewPlayer(fig, self.ax)

        # --- status bar ---------------------------------------------------------------------
        self.status = fig.text(0.012, 0.045, "", fontsize=10, va="center", family="monospace",
                               bbox=dict(boxstyle="round,pad=0.45", fc=_OK, ec="#9ac59a"))
        self.info = fig.text(0.012, 0.012, "", fontsize=9, va="center", color="#333")

        c = fig.canvas
        self._cids = [c.mpl_connect("button_press_event", self.on_press),
                      c.mpl_connect("button_release_event", self.on_release),
                      c.mpl_connect("motion_notify_event", self.on_motion),
                      c.mpl_connect("scroll_event", self.on_scroll),
                      c.mpl_connect("key_press_event", self.on_key),
                      c.mpl_connect("close_event", self.on_close)]
        self.recovered: Path | None = None
        self.show_page("item", refresh=False)
        self.refresh()

    # ------------------------------------------------------------------------------------------
    # Drawing
    # ------------------------------------------------------------------------------------------

    def refresh(self) -> None:
        """Redraw the scene, the panel and the status bar from the editor's state."""
        data = self.ed.state
        v = self.ed.validation()
        if self.selected is not None and self.selected not in E.all_ids(data):
            self.selected = None
        w, h = E.world_size(data)
        self.scene.draw(data, v, self.selected, f"{data.get('name', 'untitled')}   —   {self.ed.path or '(unsaved)'}"
                        f"{'  •  modified' if self.ed.dirty else ''}", snap_step(w, h) if self.snap_on else None,
                        self.pending)

        # status bar: the loader's verdict, in its words
        if v.ok:
            self.status.set_text("✓ valid: this level loads and plays")
            self.status.get_bbox_patch().set(fc=_OK, ec="#9ac59a")
        else:
            prefix = "… incomplete: " if v.incomplete else "✗ "
            more = f"   (+{len(v.problems) - 1} more)" if len(v.problems) > 1 else ""
            self.status.set_text(prefix + v.message + more)
            self.status.get_bbox_patch().set(fc="#fff4d6" if v.incomplete else _BAD,
                                             ec="#d8b55a" if v.incomplete else _RED)
        self.info.set_text(self.message)
        n = {k: len(E.items(data, k)) for k in E.KINDS}
        self.counts_text.set_text(f"obstacles {n['obstacles']}   robots {n['robots']}   "
                                  f"homes {n['homes']}   goals {n['goals']}   chargers {n['chargers']}")
        for t in TOOLS:
            b = self.buttons[t]
            b.color = _ACTIVE if t == self.tool else _BUTTON
            b.ax.set_facecolor(b.color)
        sb = self.buttons["snap"]
        sb.color = _ACTIVE if self.snap_on else _BUTTON
        sb.ax.set_facecolor(sb.color)
        sb.label.set_text(f"Snap {snap_step(w, h):g}  {SNAP_KEY}" if self.snap_on else f"Snap off  {SNAP_KEY}")
        self.buttons["undo"].label.set_alpha(1.0 if self.ed.can_undo else 0.4)
        self.buttons["redo"].label.set_alpha(1.0 if self.ed.can_redo else 0.4)
        self._fill_panel()
        if self._live:  # on a headless canvas draw_idle would draw at once; there savefig draws
            self.fig.canvas.draw_idle()

    @staticmethod
    def _show_text(tb, text: str) -> None:
        """Put text in a box without firing its callbacks or forcing a full redraw (set_val does
        both); a box the user is typing in is left alone."""
        if tb.capturekeystrokes:
            return
        tb.text_disp.set_text(text)
        tb.cursor.set_visible(False)

    @staticmethod
    def _shape_lines(s: dict) -> str:
        """The panel's lines about a polygon or wall (:func:`pfarena.editing.shape_summary`)."""
        cx, cy = s["centroid"]
        size = f"area {s['area']:.3g}" if s["kind"] == "polygon" else f"length {s['length']:.3g}"
        return (f"{s['points']} points   {size}\ncentroid ({cx:.3g}, {cy:.3g})\n"
                "drag or arrows move it; y / w draw new points")

    def _fill_panel(self) -> None:
        data = self.ed.state
        if self.page != "item":
            self.shape_text.set_text("")
            for tb in self.boxes.values():
                tb.ax.set_visible(False)
            self.params.fill(data)
            return
        if self.selected is None:
            self.shape_text.set_text("")
            self.sel_title.set_text("Nothing selected")
            self.sel_hint.set_text("click an item to edit its fields")
            self.sel_hint.set_color("#555")
            for tb in self.boxes.values():
                self._show_text(tb, "")
                tb.ax.set_visible(False)
        else:
            it = E.get(data, self.selected)
            kind = E.kind_of(data, self.selected)
            shaped = kind == "obstacles" and E.is_shaped(it)
            summary = E.shape_summary(it) if shaped else None
            label = ("Polygon obstacle" if summary["kind"] == "polygon" else "Wall") if shaped \
                else kind[:-1].capitalize()
            self.sel_title.set_text(f"{label} {self.selected}")
            reason = self.ed.validation().faults.get(self.selected)
            self.sel_hint.set_text(("✗ " + reason) if reason else "edit a field, then press Enter")
            self.sel_hint.set_color(_RED if reason else "#555")
            shown = [f for f in GUI_FIELDS if f in E.item_fields(data, self.selected)]
            for name, tb in self.boxes.items():
                show = name in shown
                tb.ax.set_visible(show)
                if show:  # the kind's fields, one under the other
                    x0, _, w0, h0 = tb.ax.get_position().bounds
                    tb.ax.set_position([x0, 0.755 - shown.index(name) * BOX_STEP, w0, h0])
                    val = it.get(name, "")
                    if name in ("goal", "home") and not val:  # the loader's default: the first one
                        first = E.items(data, name + "s")
                        val = first[0]["id"] if first else ""
                    self._show_text(tb, f"{val:g}" if isinstance(val, float) else str(val))
            self.shape_text.set_text(self._shape_lines(summary) if shaped else "")
            self.shape_text.set_y(0.755 - len(shown) * BOX_STEP + 0.012)
        w, h = E.world_size(data)
        for name, val in (("width", f"{w:g}"), ("height", f"{h:g}"), ("name", str(data.get("name", "")))):
            self._show_text(self.world_boxes[name], val)
        self._show_text(self.steps_box, str(self.preview_steps))

    # ------------------------------------------------------------------------------------------
    # Actions
    # ------------------------------------------------------------------------------------------

    def set_tool(self, tool: str) -> None:
        if tool not in TOOLS:
            raise ValueError(f"unknown tool {tool!r}")
        self.tool = tool
        self.pending = []
        self.message = (f"Tool: {tool}. Click its points; Enter finishes it, Esc drops it." if tool in SHAPE_TOOLS
                        else f"Tool: {tool}.")
        self.refresh()

    def finish_shape(self) -> None:
        """Add the polygon or wall drawn so far (its points in :attr:`pending`)."""
        shape, pts = SHAPE_TOOLS[self.tool], self.pending
        self.pending = []
        new_id = self._do(E.add_shape, shape, pts)
        if new_id is not None:
            self.selected = new_id
            self.message = f"Added {self.tool} {new_id} through {len(pts)} points."
        self.refresh()

    def _do(self, op, *args, merge=None, **kw):
        try:
            value = self.ed.do(op, *args, merge=merge, **kw)
        except E.EditError as e:
            self.message = f"Not done: {e}"
            return None
        return value

    def show_page(self, name: str, refresh: bool = True) -> None:
        """The side panel's tab: ``"item"`` (selection, world, preview length) or ``"params"``."""
        self._stop_typing()
        self.page = name
        item = name == "item"
        for tb in [*self.world_boxes.values(), self.steps_box]:
            tb.ax.set_visible(item)
        for t in (self.sel_title, self.sel_hint, self.shape_text, self.world_title, self.help_text, self.counts_text):
            t.set_visible(item)
        self.params.set_visible(not item)
        for n, b in self.page_buttons.items():
            b.color = _ACTIVE if n == name else _BUTTON
            b.ax.set_facecolor(b.color)
        if refresh:
            self.refresh()

    def toggle_snap(self) -> None:
        self.snap_on = not self.snap_on
        w, h = E.world_size(self.ed.state)
        self.message = (f"Grid snap on: positions round to multiples of {snap_step(w, h):g}." if self.snap_on
                        else "Grid snap off: positions are kept as placed (to 0.001).")
        self.refresh()

    def snap_xy(self, x: float, y: float) -> tuple[float, float]:
        """A mouse position as an item position: on the grid when the snap is on, else to 0.001."""
        if not self.snap_on:
            return round(x, 3), round(y, 3)
        s = snap_step(*E.world_size(self.ed.state))
        return snap(x, s), snap(y, s)

    def _stop_typing(self) -> None:
        for tb in self._all_boxes():
            tb.stop_typing()

    def _all_boxes(self) -> list:
        return [*self.boxes.values(), *self.world_boxes.values(), self.steps_box, *self.params.boxes()]

    def undo(self) -> None:
        self.params.forget_errors()
        self.message = "Undone." if self.ed.undo() else "Nothing to undo."
        self.drag = None
        self.refresh()

    def redo(self) -> None:
        self.params.forget_errors()
        self.message = "Redone." if self.ed.redo() else "Nothing to redo."
        self.drag = None
        self.refresh()

    def save(self) -> bool:
        """Save atomically; an invalid level is not written (the status says why)."""
        try:
            level = self.ed.save()
        except LevelError as e:
            self.message = f"Not saved: {e}"
            self.refresh()
            return False
        except (OSError, E.EditError) as e:
            self.message = f"Not saved: {e}"
            self.refresh()
            return False
        self.message = (f"Saved {self.ed.path}: {len(level.robots)} robots, {len(level.obstacles)} obstacles "
                        "(written atomically, reloads identically).")
        self.refresh()
        return True

    def preview_path(self) -> Path:
        if self.preview_dir is not None:
            return Path(self.preview_dir)
        base = Path(self.ed.path) if self.ed.path else Path("untitled.json")
        return base.with_name(base.stem + ".preview")

    def preview(self) -> int:
        """Run ``preview_steps`` steps, write PNG frames and play them over the scene; returns
        the frame count (0 if not run). While it plays, p, Esc or a click stops it."""
        if self.player.playing:
            self.stop_preview()
            return 0
        self._stop_typing()
        v = self.ed.validation()
        if not v.ok:
            self.message = f"Cannot preview an invalid level: {v.message}"
            self.refresh()
            return 0
        out = self.preview_path()
        try:
            n = write_preview(v.level, out, self.preview_steps)
        except (OSError, ValueError) as e:
            self.message = f"Preview failed: {e}"
            self.refresh()
            return 0
        from .editor_preview import load_frames
        from .render.frames import frame_steps

        frames, idx = load_frames(out, n)
        steps = frame_steps(self.preview_steps, v.level.run.frame_every)
        self.player.start(frames, [steps[k] for k in idx])
        self.message = (f"Preview: {self.preview_steps} steps, {n} frames written to {out}/ (same renderer as "
                        "play), playing over the scene; click, p or Esc returns to editing.")
        self.refresh()
        return n

    def stop_preview(self) -> None:
        if self.player.playing:
            self.player.stop()
            self.message = "Preview closed."
            self.refresh()

    def recovery_path(self) -> Path:
        base = Path(self.ed.path) if self.ed.path else Path("untitled.json")
        return base.with_name(base.stem + ".unsaved.json")

    def on_close(self, event=None) -> None:
        """Closing with unsaved changes never loses them: the draft (valid or not) is written,
        atomically, to ``<level>.unsaved.json`` next to the level; the level file is untouched."""
        if not self.ed.dirty:
            return
        import json

        from .output import AtomicFile, OutputError

        path = self.recovery_path()
        text = json.dumps(self.ed.state, indent=2, allow_nan=False) + "\n"
        for attempt in (path, path.with_name(f"{path.stem}-{os.getpid()}.json")):
            try:  # a name pfarena chose: never written through a symbolic link (then the second name)
                with AtomicFile(attempt, "w", confined=True) as fh:
                    fh.write(text)
            except OutputError:
                continue
            except (OSError, ValueError):
                return
            self.recovered = attempt
            return

    def delete(self, item_id: str) -> None:
        self._do(E.delete_item, item_id)
        self.message = f"Deleted {item_id}."
        if self.selected == item_id:
            self.selected = None
        self.refresh()

    def _button(self, name: str) -> None:
        if name in TOOLS:
            self.set_tool(name)
        elif name == "undo":
            self.undo()
        elif name == "redo":
            self.redo()
        elif name == "save":
            self.save()
        elif name == "preview":
            self.preview()
        elif name == "snap":
            self.toggle_snap()

    def _field_submit(self, name: str, text: str) -> None:
        if self._updating or self.selected is None:
            return
        if name not in E.item_fields(self.ed.state, self.selected):
            return
        cur = E.get(self.ed.state, self.selected).get(name, "")
        if name in ("goal", "home") and not cur:
            first = E.items(self.ed.state, name + "s")
            cur = first[0]["id"] if first else ""
        if str(text).strip() == (f"{cur:g}" if isinstance(cur, float) else str(cur)):
            return
        before = self.ed.state
        self._do(E.set_field, self.selected, name, text)
        if self.ed.state is not before:
            if name == "id":
                self.selected = str(text).strip()
            self.message = f"Set {name} = {text.strip()}."
        self.refresh()

    def _world_submit(self, name: str, text: str) -> None:
        if self._updating:
            return
        data = self.ed.state
        w, h = E.world_size(data)
        if name == "name":
            if text != data.get("name", ""):
                self._do(E.set_name, text)
        else:
            try:
                val = float(text)
            except ValueError:
                self.message = f"Not done: world {name} must be a number, got {text!r}"
                self.refresh()
                return
            nw, nh = (val, h) if name == "width" else (w, val)
            if (nw, nh) != (w, h):
                self._do(E.set_world, nw, nh)
        self.refresh()

    def _steps_submit(self, text: str) -> None:
        if self._updating:
            return
        try:
            n = int(text)
            if n < 1:
                raise ValueError
        except ValueError:
            self.message = f"preview steps must be a whole number >= 1, got {text!r}"
        else:
            self.preview_steps = n
            self.message = f"Preview will run {n} steps."
        self.refresh()

    # ------------------------------------------------------------------------------------------
    # Events
    # ------------------------------------------------------------------------------------------

    def _pick_tolerance(self) -> float:
        x0, x1 = self.ax.get_xlim()
        width_px = max(1.0, self.ax.get_window_extent().width)
        return PICK_PX * (x1 - x0) / width_px

    def _typing(self) -> bool:
        return any(tb.capturekeystrokes for tb in self._all_boxes())

    def _navigating(self) -> bool:
        tb = getattr(self.fig.canvas, "toolbar", None)
        return bool(tb is not None and getattr(tb, "mode", ""))

    def on_press(self, event) -> None:
        if self.player.playing:
            if event.inaxes is self.player.ax:
                self.stop_preview()
            return
        if event.inaxes is not self.ax or event.xdata is None or self._navigating():
            return
        x, y = float(event.xdata), float(event.ydata)
        hit = E.hit_test(self.ed.state, x, y, self._pick_tolerance())
        if event.button == 3:
            if hit:
                self.delete(hit)
            return
        if event.button != 1:
            return
        if self.tool == "delete":
            if hit:
                self.delete(hit)
            else:
                self.message = "Nothing here to delete."
                self.refresh()
            return
        if self.tool in SHAPE_TOOLS:  # drawing: every click is a point, whatever lies under it
            self.pending.append(self.snap_xy(x, y))
            need = 3 if self.tool == "polygon" else 2
            more = f"; {need - len(self.pending)} more to go" if len(self.pending) < need else "; Enter finishes it"
            self.message = f"{self.tool.capitalize()}: {len(self.pending)} points{more}, Esc drops it."
            self.refresh()
            return
        self._drag_count += 1
        if hit:
            self.selected = hit
            it = E.get(self.ed.state, hit)
            ax_, ay_ = E.anchor(it)
            self.drag = (hit, x - ax_, y - ay_, self._drag_count)
            resize = "" if E.kind_of(self.ed.state, hit) not in E.CIRCLES or E.is_shaped(it) else "scroll to resize, "
            self.message = f"Selected {hit}: drag to move, {resize}or edit its fields."
        elif self.tool in E.KIND_OF:
            x, y = self.snap_xy(x, y)
            new_id = self._do(E.add_item, self.tool, x, y)
            if new_id is None:
                self.refresh()
                return
            self.selected = new_id
            self.drag = (new_id, 0.0, 0.0, self._drag_count)
            self.message = f"Placed {self.tool} {new_id} at ({x:.2f}, {y:.2f})."
        else:
            self.selected = None
            self.drag = None
            self.message = "Selection cleared."
        self.ed.end_merge()
        self.refresh()

    def on_motion(self, event) -> None:
        if self.drag is None or event.inaxes is not self.ax or event.xdata is None:
            return
        item_id, dx, dy, token = self.drag
        x, y = self.snap_xy(float(event.xdata) - dx, float(event.ydata) - dy)
        self._do(E.move_item, item_id, x, y, merge=("drag", token))
        self.message = f"Moving {item_id} to ({x:.2f}, {y:.2f})."
        self.refresh()

    def on_release(self, event) -> None:
        if self.drag is not None:
            self.drag = None
            self.ed.end_merge()

    def on_scroll(self, event) -> None:
        if self.selected is None or self._navigating():
            return
        if (E.kind_of(self.ed.state, self.selected) not in E.CIRCLES
                or E.is_shaped(E.get(self.ed.state, self.selected))):
            it = E.get(self.ed.state, self.selected)
            hint = " (type its thickness in the panel)" if it.get("shape") == "segment" else ""
            self.message = f"{self.selected} has no radius; only circle obstacles and robots do{hint}."
            self.refresh()
            return
        step = getattr(event, "step", 0) or (1 if event.button == "up" else -1)
        self._do(E.resize_item, self.selected, factor=1.1 ** step, merge=("scroll", self.selected))
        r = E.get(self.ed.state, self.selected)["radius"]
        self.message = f"Radius of {self.selected}: {r:.3g}."
        self.refresh()

    def on_key(self, event) -> None:
        raw = event.key or ""
        key = raw.lower()
        if raw in ("ctrl+Z", "cmd+Z"):  # ctrl+shift+z arrives with a capital Z
            key = "ctrl+shift+z"
        commands = ("ctrl+s", "cmd+s", "ctrl+z", "cmd+z", "ctrl+y", "cmd+y", "ctrl+shift+z", "cmd+shift+z")
        if any(getattr(tb, "consumed", None) is event for tb in self._all_boxes()):
            return  # the Enter or Esc that ended typing in a box
        if self._typing():
            if key not in commands:
                return
            self._stop_typing()  # ctrl+s while typing: the typed value is applied first, then saved
        if self.player.playing and key in ("escape", "p"):
            self.stop_preview()
            return
        if self.pending and key in ("enter", "escape"):
            if key == "enter":
                self.finish_shape()
            else:
                self.pending = []
                self.message = f"{self.tool.capitalize()} dropped."
                self.refresh()
            return
        if key in ("ctrl+z", "cmd+z"):
            self.undo()
        elif key in ("ctrl+y", "cmd+y", "ctrl+shift+z", "cmd+shift+z"):
            self.redo()
        elif key in ("ctrl+s", "cmd+s"):
            self.save()
        elif key == "p":
            self.preview()
        elif key == SNAP_KEY:
            self.toggle_snap()
        elif key in ("delete", "backspace") and self.selected:
            self.delete(self.selected)
        elif key in TOOL_KEYS:
            self.set_tool(TOOL_KEYS[key])
        elif self.selected and key.replace("shift+", "") in ("left", "right", "up", "down"):
            d = snap_step(*E.world_size(self.ed.state)) if self.snap_on else 0.1
            d *= 10.0 if key.startswith("shift+") else 1.0
            dx, dy = {"left": (-d, 0), "right": (d, 0), "up": (0, d), "down": (0, -d)}[key.replace("shift+", "")]
            ax_, ay_ = E.anchor(E.get(self.ed.state, self.selected))
            x, y = self.snap_xy(ax_ + dx, ay_ + dy)
            self._do(E.move_item, self.selected, x, y, merge=("nudge", self.selected))
            self.refresh()

    def show(self) -> None:
        import matplotlib.pyplot as plt

        plt.show()


def _interactive_backend() -> bool:
    import matplotlib

    backend = matplotlib.get_backend().lower()
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        return backend in backend_registry.list_builtin(BackendFilter.INTERACTIVE) or backend.startswith("module://")
    except ImportError:  # matplotlib < 3.9
        return backend not in ("agg", "pdf", "ps", "svg", "cairo", "pgf", "template")


def open_editor(path: str | os.PathLike, size: tuple[float, float] | None = None, *, preview_steps: int = 200,
                require_display: bool = True) -> LevelEditorApp:
    """Open ``path`` (a draft may be invalid: it opens, and the faults show red) or, if it does
    not exist, start a new level of ``size`` (default 20 x 20) that will be saved there.
    Raises LevelError for a file that is not a level at all, NoDisplay without a display."""
    import matplotlib.pyplot as plt  # noqa: F401  (selects the backend)

    if require_display and not _interactive_backend():
        import matplotlib

        raise NoDisplay(f"no display for the editor (matplotlib backend {matplotlib.get_backend()!r}); "
                        "on a headless machine use `pfarena level new|add|rm|render|random`")
    p = Path(path)
    if p.exists():
        try:
            ed = E.Editor.open(p)
        except LevelError as e:
            e.file = os.fspath(path)
            raise
    else:
        w, h = size or (20.0, 20.0)
        ed = E.Editor.create(p, w, h)
    return LevelEditorApp(ed, preview_steps=preview_steps)
