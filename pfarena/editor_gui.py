"""The interactive level editor: a matplotlib window over :class:`pfarena.editing.Editor`.

Why it lives here and not in ``tools/``: ``pfarena edit LEVEL`` must work for anyone who
installed the package, and an installed package has no ``tools/`` directory (and the package
never imports ``tools/``). So the GUI class is :class:`LevelEditorApp` in this module, and
``tools/level_editor.py`` is a thin launcher that calls :func:`open_editor`. All editing logic
(operations, undo/redo, validation, saving) is in :mod:`pfarena.editing`, which has no GUI import;
this module only turns mouse and key events into those operations and draws the result.

Controls (also listed in the window):

* tools, by toolbar button or key: select ``v``/Esc, obstacle ``o``, robot ``r``, home ``h``,
  goal ``g``, charger ``c``, delete ``x``. With a placing tool, a click on empty ground places an
  item; a click on an item selects it (any tool), and dragging moves it. Right click deletes.
* scroll wheel: resize the selected obstacle or robot (10 % per notch);
  arrow keys nudge the selection by 0.1 (with shift: 1) world units; Delete/Backspace removes it;
* text boxes on the right edit the selected item's fields (id, x, y, radius, battery, goal,
  home) and the world (width, height, name);
* ctrl+z undo, ctrl+y (or ctrl+shift+z) redo, ctrl+s save, ``p`` preview.

The heatmap under the scene is the static obstacle field, ``sum_j A exp(-d^2 / (2 sigma^2))``
(:func:`pfarena.field.gaussian_potential`, the level's ``field`` parameters), recomputed whenever an
obstacle moves or changes size. Items the loader objects to are drawn red and the status bar shows
the loader's one-line message. Save is atomic and refuses an invalid level. Preview runs N control
steps and writes PNG frames with the renderer of ``pfarena play`` into ``<level>.preview/``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from . import editing as E
from .level import FieldParams, LevelError
from .render import style

TOOLS = ("select", "obstacle", "robot", "home", "goal", "charger", "delete")
TOOL_KEYS = {"v": "select", "escape": "select", "o": "obstacle", "r": "robot", "h": "home", "g": "goal",
             "c": "charger", "x": "delete"}
TOOL_LABELS = {"select": "Select  v", "obstacle": "Obstacle  o", "robot": "Robot  r", "home": "Home  h",
               "goal": "Goal  g", "charger": "Charger  c", "delete": "Delete  x"}
#: Heatmap resolution: samples along the longer world side.
HEAT_SAMPLES = 220
#: Pick radius of the mouse, in screen pixels.
PICK_PX = 9.0
LABEL_LIMIT = 80  # draw id labels only up to this many items

_BG = "#f4f4f2"
_PANEL = "#ffffff"
_ACTIVE = "#cfe3ff"
_BUTTON = "#e9e9e6"
_HOVER = "#dcdcd8"
_OK = "#e3f4e1"
_BAD = "#fde2e0"
_RED = "#d62728"
_BAD_OBSTACLE = "#f4b4b0"
_SELECT = "#1f6feb"


def _hex(rgb) -> str:
    return "#%02x%02x%02x" % tuple(rgb)


class NoDisplay(RuntimeError):
    """No interactive matplotlib backend is available (headless machine)."""


def write_preview(level, out_dir: str | os.PathLike, steps: int, every: int | None = None,
                  scale: float | None = None) -> int:
    """Run ``steps`` control steps of a valid Level and write ``frame_00000.png``, ... into
    ``out_dir`` exactly as ``pfarena play --frames`` does (same renderer and frame schedule: the
    state at steps 0, K, 2K, ... below ``steps``). Atomic: the directory appears, or is replaced,
    only when every frame was written. ``scale`` (pixels per world unit) defaults to ~600 px wide.
    Returns the number of frames."""
    from .output import AtomicDir
    from .render.frames import FrameRenderer, save_png
    from .sim import Simulation

    every = every or level.run.frame_every
    if scale is None:
        scale = min(40.0, max(2.0, 600.0 / max(level.width, level.height)))
    renderer = FrameRenderer(level, scale=scale)
    sim = Simulation(level)
    n = 0
    with AtomicDir(out_dir, overwrite=True) as tmp:
        snap = sim.snapshot()
        renderer.observe(snap)
        for k in range(steps):
            if k % every == 0:
                save_png(renderer.render(snap), Path(tmp) / f"frame_{n:05d}.png")
                n += 1
            snap = sim.step()
            renderer.observe(snap)
    return n


def _field_params(data: dict):
    """The draft's field parameters for the heatmap (defaults where missing or unusable)."""
    fp = FieldParams()
    raw = data.get("field") if isinstance(data.get("field"), dict) else {}
    out = {}
    for key in ("obstacle_amplitude", "obstacle_sigma", "cutoff_tolerance"):
        v = raw.get(key, getattr(fp, key))
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        out[key] = float(v) if ok else float(getattr(fp, key))
    out["cutoff_tolerance"] = min(out["cutoff_tolerance"], 0.5)
    return out


def _text_box_class():
    from matplotlib.widgets import TextBox

    class QuietTextBox(TextBox):
        """A TextBox that redraws on a click elsewhere only if it was being typed in (the stock
        one redraws the whole figure for every click, once per box)."""

        def stop_typing(self):
            if self.capturekeystrokes:
                super().stop_typing()

    return QuietTextBox


class LevelEditorApp:
    """The editor window. ``LevelEditorApp(editor)`` builds the figure (``self.fig``) on the current
    matplotlib backend; :meth:`show` enters the event loop. Tests drive it with synthetic events.
    """

    def __init__(self, editor: E.Editor, *, preview_steps: int = 200, preview_dir: str | os.PathLike | None = None,
                 figsize=(13.5, 8.6)):
        import matplotlib.pyplot as plt
        from matplotlib.colors import PowerNorm
        from matplotlib.widgets import Button

        TextBox = _text_box_class()

        self.ed = editor
        self.tool = "select"
        self.selected: str | None = None
        self.drag: tuple[str, float, float, int] | None = None
        self._drag_count = 0
        self.preview_steps = int(preview_steps)
        self.preview_dir = preview_dir
        self.message = "Ready. Pick a tool (toolbar or key), click to place, drag to move, scroll to resize."
        self._updating = False
        self._heat_key = None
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
        ax = self.ax = fig.add_axes([0.045, 0.105, 0.60, 0.80])
        ax.set_facecolor("white")
        fp = _field_params(self.ed.state)
        from matplotlib import colormaps
        from matplotlib.colors import ListedColormap

        # the same slice of the colormap as the play frames (render/frames.py: 0 .. 0.7)
        cmap = ListedColormap(colormaps[style.HEATMAP_CMAP](np.linspace(0.0, 0.7, 256)), name="pfarena-heat")
        self.heat = ax.imshow(np.zeros((2, 2)), origin="lower", cmap=cmap,
                              norm=PowerNorm(0.5, vmin=0.0, vmax=fp["obstacle_amplitude"]),
                              interpolation="bilinear", zorder=0, alpha=0.9)
        cax = self.cax = fig.add_axes([0.652, 0.105, 0.008, 0.80])
        cb = fig.colorbar(self.heat, cax=cax)
        cb.set_label("obstacle potential", fontsize=8)
        cb.ax.tick_params(labelsize=7)
        self._scene_artists: list = []

        # --- toolbar ------------------------------------------------------------------------
        self.buttons: dict[str, Button] = {}
        labels = [(t, TOOL_LABELS[t]) for t in TOOLS] + [("undo", "Undo  ^Z"), ("redo", "Redo  ^Y"),
                                                           ("save", "Save  ^S"), ("preview", "Preview  p")]
        x, w, gap = 0.01, 0.079, 0.0075
        for k, (name, label) in enumerate(labels):
            if k == len(TOOLS):
                x += 0.02  # separate tools from actions
            bax = fig.add_axes([x, 0.935, w, 0.045])
            b = Button(bax, label, color=_BUTTON, hovercolor=_HOVER)
            b.label.set_fontsize(9)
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
        self.sel_title = fig.text(px, 0.872, "", fontsize=11, weight="bold")
        self.sel_hint = fig.text(px, 0.848, "", fontsize=8, color="#555")
        self.boxes: dict[str, TextBox] = {}
        fields = ("id", "x", "y", "radius", "battery", "goal", "home")
        def textbox(y: float, label: str, initial: str = "") -> TextBox:
            tb = TextBox(fig.add_axes([px + 0.075, y, 0.2, 0.036]), f"{label} ", initial=initial,
                         color="#fafafa", hovercolor="#f0f0f0", label_pad=0.02)
            tb.label.set_fontsize(9)
            tb.text_disp.set_fontsize(9)
            return tb

        for k, name in enumerate(fields):
            tb = textbox(0.79 - k * 0.046, name)
            tb.on_submit(lambda text, n=name: self._field_submit(n, text))
            self.boxes[name] = tb
        fig.text(px, 0.445, "World", fontsize=11, weight="bold")
        self.world_boxes: dict[str, TextBox] = {}
        for k, name in enumerate(("width", "height", "name")):
            tb = textbox(0.395 - k * 0.046, name)
            tb.on_submit(lambda text, n=name: self._world_submit(n, text))
            self.world_boxes[name] = tb
        self.steps_box = textbox(0.395 - 3 * 0.046, "preview steps", str(self.preview_steps))
        self.steps_box.on_submit(self._steps_submit)
        help_text = ("click: place / select   drag: move   right click: delete\n"
                     "scroll: resize   arrows: nudge (shift ×10)   Del: remove\n"
                     "^Z undo   ^Y redo   ^S save   p preview")
        fig.text(px, 0.125, help_text, fontsize=8, color="#444", linespacing=1.5, family="monospace")
        self.counts_text = fig.text(px, 0.195, "", fontsize=9, color="#333", linespacing=1.5)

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
        self.refresh()

    # ------------------------------------------------------------------------------------------
    # Drawing
    # ------------------------------------------------------------------------------------------

    def _update_heat(self, data: dict) -> None:
        fp = _field_params(data)
        obs = tuple((o["x"], o["y"]) for o in E.items(data, "obstacles"))
        w, h = E.world_size(data)
        key = (obs, w, h, fp["obstacle_amplitude"], fp["obstacle_sigma"])
        if key == self._heat_key:
            return
        self._heat_key = key
        from .field import gaussian_potential

        nx = max(8, round(HEAT_SAMPLES * w / max(w, h)))
        ny = max(8, round(HEAT_SAMPLES * h / max(w, h)))
        xs = (np.arange(nx) + 0.5) * w / nx
        ys = (np.arange(ny) + 0.5) * h / ny
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        if obs:
            pot = gaussian_potential(pts, np.array(obs), fp["obstacle_amplitude"], 2.0 * fp["obstacle_sigma"] ** 2,
                                     fp["cutoff_tolerance"]).reshape(ny, nx)
        else:
            pot = np.zeros((ny, nx))
        self.heat.set_data(pot)
        self.heat.set_extent((0, w, 0, h))
        self.heat.norm.vmax = fp["obstacle_amplitude"]

    def refresh(self) -> None:
        """Redraw the scene, the panel and the status bar from the editor's state."""
        from matplotlib.collections import PatchCollection
        from matplotlib.patches import Circle, Rectangle

        data = self.ed.state
        v = self.ed.validation()
        bad = v.fault_ids
        if self.selected is not None and self.selected not in E.all_ids(data):
            self.selected = None
        ax = self.ax
        for a in self._scene_artists:
            a.remove()
        arts = self._scene_artists = []
        w, h = E.world_size(data)
        self._update_heat(data)
        pad = 0.02 * max(w, h)
        ax.set_xlim(-pad, w + pad)
        ax.set_ylim(-pad, h + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.apply_aspect()  # the scene box for this world shape; the colour bar follows its height
        pos = ax.get_position()
        self.cax.set_position([pos.x1 + 0.008, pos.y0, 0.008, pos.height])
        ax.tick_params(labelsize=8)
        arts.append(ax.add_patch(Rectangle((0, 0), w, h, fill=False, ec="#333", lw=1.5, zorder=1)))

        obs = E.items(data, "obstacles")
        if obs:
            circles = [Circle((o["x"], o["y"]), o["radius"]) for o in obs]
            fc = [_BAD_OBSTACLE if o["id"] in bad else _hex(style.OBSTACLE) for o in obs]
            ec = [_RED if o["id"] in bad else _hex(style.OBSTACLE_EDGE) for o in obs]
            lw = [2.5 if o["id"] in bad else 1.0 for o in obs]
            pc = PatchCollection(circles, facecolors=fc, edgecolors=ec, linewidths=lw, alpha=0.92, zorder=2)
            arts.append(ax.add_collection(pc))
        robots = E.items(data, "robots")
        if robots:
            circles = [Circle((r["x"], r["y"]), r["radius"]) for r in robots]
            fc = [_RED if r["id"] in bad else style.robot_color_hex(i) for i, r in enumerate(robots)]
            ec = ["#4a0000" if r["id"] in bad else "#141414" for r in robots]
            lw = [2.0 if r["id"] in bad else 1.0 for r in robots]
            pc = PatchCollection(circles, facecolors=fc, edgecolors=ec, linewidths=lw, zorder=4)
            arts.append(ax.add_collection(pc))
        ms = 11 if len(robots) + len(obs) < 300 else 7
        for kind, marker, color, edge, size in (("homes", "s", "none", _hex(style.HOME), ms),
                                                 ("goals", "*", _hex(style.GOAL), "#141414", ms * 1.5),
                                                 ("chargers", "P", _hex(style.CHARGER), "#141414", ms * 1.1)):
            pts = E.items(data, kind)
            if not pts:
                continue
            xy = np.array([[p["x"], p["y"]] for p in pts])
            good = np.array([p["id"] not in bad for p in pts])
            if good.any():
                arts.extend(ax.plot(xy[good, 0], xy[good, 1], linestyle="none", marker=marker, ms=size,
                                    mfc=color, mec=edge, mew=2.2 if kind == "homes" else 1.0, zorder=5))
            if (~good).any():  # keep the marker, ring it in red on a white halo
                arts.extend(ax.plot(xy[~good, 0], xy[~good, 1], linestyle="none", marker="o", ms=size * 2.0,
                                    mfc="white", mec=_RED, mew=2.5, zorder=5, alpha=0.95))
                arts.extend(ax.plot(xy[~good, 0], xy[~good, 1], linestyle="none", marker=marker, ms=size,
                                    mfc=color, mec=edge, mew=2.2 if kind == "homes" else 1.0, zorder=5))
        n_items = sum(len(E.items(data, k)) for k in E.KINDS)
        if n_items <= LABEL_LIMIT:
            for kind in E.KINDS:
                for it in E.items(data, kind):
                    off = it.get("radius", 0.0) if kind in E.CIRCLES else 0.25 * max(w, h) / 20
                    arts.append(ax.text(it["x"] + off * 0.75 + 0.08, it["y"] + off * 0.75 + 0.08, it["id"],
                                        fontsize=7.5, color=_RED if it["id"] in bad else "#222", zorder=6,
                                        clip_on=True))
        if self.selected is not None:
            it = E.get(data, self.selected)
            kind = E.kind_of(data, self.selected)
            rr = (it.get("radius", 0.0) if kind in E.CIRCLES else 0.0) + 0.25 * max(w, h) / 20
            arts.append(ax.add_patch(Circle((it["x"], it["y"]), rr, fill=False, ec=_SELECT, lw=2.0, ls="--",
                                            zorder=7)))
            if kind == "robots":  # show which goal and home this robot serves
                for key, col in (("goal", _hex(style.GOAL)), ("home", _hex(style.HOME))):
                    tid = it.get(key) or (E.items(data, key + "s")[0]["id"] if E.items(data, key + "s") else None)
                    if tid and tid in E.all_ids(data):
                        t = E.get(data, tid)
                        arts.extend(ax.plot([it["x"], t["x"]], [it["y"], t["y"]], ls=":", lw=1.4, color=col,
                                            zorder=3))
        name = data.get("name", "untitled")
        where = self.ed.path or "(unsaved)"
        ax.set_title(f"{name}   —   {where}{'  •  modified' if self.ed.dirty else ''}", fontsize=10, loc="left")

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
        self.counts_text.set_text(f"obstacles {n['obstacles']}   robots {n['robots']}\n"
                                  f"homes {n['homes']}   goals {n['goals']}   chargers {n['chargers']}")
        for t in TOOLS:
            b = self.buttons[t]
            b.color = _ACTIVE if t == self.tool else _BUTTON
            b.ax.set_facecolor(b.color)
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

    def _fill_panel(self) -> None:
        data = self.ed.state
        if self.selected is None:
            self.sel_title.set_text("Nothing selected")
            self.sel_hint.set_text("click an item to edit its fields")
            self.sel_hint.set_color("#555")
            for tb in self.boxes.values():
                self._show_text(tb, "")
                tb.ax.set_visible(False)
        else:
            it = E.get(data, self.selected)
            kind = E.kind_of(data, self.selected)
            self.sel_title.set_text(f"{kind[:-1].capitalize()} {self.selected}")
            reason = self.ed.validation().faults.get(self.selected)
            self.sel_hint.set_text(("✗ " + reason) if reason else "edit a field, then press Enter")
            self.sel_hint.set_color(_RED if reason else "#555")
            for name, tb in self.boxes.items():
                show = name in E.FIELDS[kind]
                tb.ax.set_visible(show)
                if show:
                    val = it.get(name, "")
                    if name in ("goal", "home") and not val:  # the loader's default: the first one
                        first = E.items(data, name + "s")
                        val = first[0]["id"] if first else ""
                    self._show_text(tb, f"{val:g}" if isinstance(val, float) else str(val))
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
        self.message = f"Tool: {tool}."
        self.refresh()

    def _do(self, op, *args, merge=None, **kw):
        try:
            value = self.ed.do(op, *args, merge=merge, **kw)
        except E.EditError as e:
            self.message = f"Not done: {e}"
            return None
        return value

    def undo(self) -> None:
        self.message = "Undone." if self.ed.undo() else "Nothing to undo."
        self.drag = None
        self.refresh()

    def redo(self) -> None:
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
        """Run ``preview_steps`` steps and write PNG frames; returns the frame count (0 if not run)."""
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
        self.message = f"Preview: {self.preview_steps} steps, {n} frames written to {out}/ (same renderer as play)."
        self.refresh()
        if self._live and n:
            self._show_frame(out / f"frame_{n - 1:05d}.png", f"preview: last frame (step {(n - 1) * (v.level.run.frame_every)})")
        return n

    def _show_frame(self, png: Path, title: str) -> None:
        import matplotlib.pyplot as plt
        from PIL import Image

        with Image.open(png) as im:
            arr = np.asarray(im.convert("RGB"))
        h, w = arr.shape[:2]
        f = plt.figure(figsize=(min(10.0, w / 80), min(10.0, w / 80) * h / w))
        a = f.add_axes([0, 0, 1, 1])
        a.imshow(arr)
        a.set_axis_off()
        mgr = getattr(f.canvas, "manager", None)
        if mgr is not None:
            try:
                mgr.set_window_title(title)
            except Exception:
                pass
        f.show()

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

    def _field_submit(self, name: str, text: str) -> None:
        if self._updating or self.selected is None:
            return
        kind = E.kind_of(self.ed.state, self.selected)
        if name not in E.FIELDS[kind]:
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
        return any(tb.capturekeystrokes for tb in [*self.boxes.values(), *self.world_boxes.values(), self.steps_box])

    def _navigating(self) -> bool:
        tb = getattr(self.fig.canvas, "toolbar", None)
        return bool(tb is not None and getattr(tb, "mode", ""))

    def on_press(self, event) -> None:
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
        self._drag_count += 1
        if hit:
            self.selected = hit
            it = E.get(self.ed.state, hit)
            self.drag = (hit, x - it["x"], y - it["y"], self._drag_count)
            self.message = f"Selected {hit}: drag to move, scroll to resize, or edit its fields."
        elif self.tool in E.KIND_OF:
            new_id = self._do(E.add_item, self.tool, round(x, 3), round(y, 3))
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
        x, y = round(float(event.xdata) - dx, 3), round(float(event.ydata) - dy, 3)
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
        if E.kind_of(self.ed.state, self.selected) not in E.CIRCLES:
            self.message = f"{self.selected} is a point; only obstacles and robots have a radius."
            self.refresh()
            return
        step = getattr(event, "step", 0) or (1 if event.button == "up" else -1)
        self._do(E.resize_item, self.selected, factor=1.1 ** step, merge=("scroll", self.selected))
        r = E.get(self.ed.state, self.selected)["radius"]
        self.message = f"Radius of {self.selected}: {r:.3g}."
        self.refresh()

    def on_key(self, event) -> None:
        if self._typing():
            return
        raw = event.key or ""
        key = raw.lower()
        if raw in ("ctrl+Z", "cmd+Z"):  # ctrl+shift+z arrives with a capital Z
            key = "ctrl+shift+z"
        if key in ("ctrl+z", "cmd+z"):
            self.undo()
        elif key in ("ctrl+y", "cmd+y", "ctrl+shift+z", "cmd+shift+z"):
            self.redo()
        elif key in ("ctrl+s", "cmd+s"):
            self.save()
        elif key == "p":
            self.preview()
        elif key in ("delete", "backspace") and self.selected:
            self.delete(self.selected)
        elif key in TOOL_KEYS:
            self.set_tool(TOOL_KEYS[key])
        elif self.selected and key.replace("shift+", "") in ("left", "right", "up", "down"):
            d = 1.0 if key.startswith("shift+") else 0.1
            dx, dy = {"left": (-d, 0), "right": (d, 0), "up": (0, d), "down": (0, -d)}[key.replace("shift+", "")]
            it = E.get(self.ed.state, self.selected)
            self._do(E.move_item, self.selected, round(it["x"] + dx, 3), round(it["y"] + dy, 3),
                     merge=("nudge", self.selected))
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
