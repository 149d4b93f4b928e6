"""The editor's scene: the world drawn in a matplotlib axes from a draft, over the obstacle field.

:class:`SceneView` owns the scene axes, the heatmap of the static obstacle field
``sum_j A exp(-d^2 / (2 sigma^2))`` (:func:`pfarena.field.gaussian_potential`, recomputed only when an
obstacle or a field parameter changes), its colour bar and the snap grid. :meth:`SceneView.draw`
redraws the items from a draft: items the loader objects to in red, the selection ringed, a
selected robot's goal and home joined to it by dotted lines. Colours come from
:mod:`pfarena.render.style`, as in the frames of ``pfarena play``.
"""

from __future__ import annotations

import math

import numpy as np

from . import editing as E
from .level import FieldParams
from .render import style

#: Heatmap resolution: samples along the longer world side.
HEAT_SAMPLES = 220
LABEL_LIMIT = 80  # draw id labels only up to this many items

_RED = "#d62728"
_BAD_OBSTACLE = "#f4b4b0"
_SELECT = "#1f6feb"


def _hex(rgb) -> str:
    return "#%02x%02x%02x" % tuple(rgb)


def field_params(data: dict) -> dict:
    """The draft's field parameters for the heatmap (defaults where missing or unusable)."""
    fp = FieldParams()
    raw = data.get("field") if isinstance(data.get("field"), dict) else {}
    out = {}
    for key in ("obstacle_amplitude", "obstacle_sigma", "cutoff_tolerance"):
        v = raw.get(key, getattr(fp, key))
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        out[key] = float(v) if ok else float(getattr(fp, key))
    out["cutoff_tolerance"] = min(out["cutoff_tolerance"], 0.5)
    form = raw.get("obstacle_form", fp.obstacle_form)
    out["obstacle_form"] = form if form in ("clearance", "centre") else fp.obstacle_form
    wf = raw.get("wall_factor", fp.wall_factor)
    ok = isinstance(wf, (int, float)) and not isinstance(wf, bool) and math.isfinite(wf) and wf >= 0
    out["wall_factor"] = float(wf) if ok else float(fp.wall_factor)
    return out


class SceneView:
    """The scene axes at ``rect`` (figure coordinates) of ``fig``, first drawn from ``data``."""

    def __init__(self, fig, rect, data: dict):
        from matplotlib import colormaps
        from matplotlib.colors import ListedColormap, PowerNorm

        ax = self.ax = fig.add_axes(rect)
        ax.set_facecolor("white")
        fp = field_params(data)
        # the same slice of the colormap as the play frames (render/frames.py: 0 .. 0.7)
        cmap = ListedColormap(colormaps[style.HEATMAP_CMAP](np.linspace(0.0, 0.7, 256)), name="pfarena-heat")
        self.heat = ax.imshow(np.zeros((2, 2)), origin="lower", cmap=cmap,
                              norm=PowerNorm(0.5, vmin=0.0, vmax=fp["obstacle_amplitude"]),
                              interpolation="bilinear", zorder=0, alpha=0.9)
        x, y, w, h = rect
        cax = self.cax = fig.add_axes([x + w + 0.007, y, 0.008, h])
        cb = fig.colorbar(self.heat, cax=cax)
        cb.set_label("obstacle potential", fontsize=8)
        cb.ax.tick_params(labelsize=7)
        self.artists: list = []
        self.grid_artist = None
        self._heat_key = None

    def update_heat(self, data: dict) -> None:
        """The heatmap of the draft's obstacle field (recomputed only when obstacles or field change)."""
        fp = field_params(data)
        obs = tuple((o["x"], o["y"], o["radius"]) if not E.is_shaped(o)
                    else (o["shape"], tuple(map(tuple, o["points"])), o.get("thickness", 0.0))
                    for o in E.items(data, "obstacles"))
        w, h = E.world_size(data)
        key = (obs, w, h, tuple(sorted(fp.items())))
        if key == self._heat_key:
            return
        self._heat_key = key
        from .field import static_field
        from .level import Obstacle

        nx = max(8, round(HEAT_SAMPLES * w / max(w, h)))
        ny = max(8, round(HEAT_SAMPLES * h / max(w, h)))
        xs = (np.arange(nx) + 0.5) * w / nx
        ys = (np.arange(ny) + 0.5) * h / ny
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        circles = np.array([o for o in obs if not isinstance(o[0], str)], dtype=np.float64).reshape(-1, 3)
        shaped = [Obstacle(f"s{k}", 0.0, 0.0, 0.0, o[0], o[1], float(o[2])) for k, o in enumerate(obs)
                  if isinstance(o[0], str)]
        robot_r = min((float(r["radius"]) for r in E.items(data, "robots")), default=0.0)
        # the field a robot of the smallest radius feels, as the simulator computes it
        pot = static_field(pts, circles[:, :2], circles[:, 2], fp["obstacle_form"], fp["obstacle_amplitude"],
                           fp["obstacle_sigma"], fp["cutoff_tolerance"], fp["wall_factor"] * fp["obstacle_amplitude"],
                           w, h, robot_r, shaped)[0].reshape(ny, nx)
        self.heat.set_data(pot)
        self.heat.set_extent((0, w, 0, h))
        self.heat.norm.vmax = fp["obstacle_amplitude"]


    def draw(self, data: dict, validation, selected: str | None, title: str, grid: float | None,
             pending=()) -> None:
        """Redraw the items of ``data``; ``validation`` is its :class:`pfarena.editing.Validation`,
        ``grid`` the snap step to draw (None: no grid), ``pending`` the points of a polygon or wall
        being drawn."""
        from matplotlib.collections import PatchCollection
        from matplotlib.patches import Circle, Rectangle

        bad = validation.fault_ids
        ax = self.ax
        for a in self.artists:
            a.remove()
        arts = self.artists = []
        w, h = E.world_size(data)
        self.update_heat(data)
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
            from .level import Obstacle
            from .render.figures import obstacle_patch

            circles = [Circle((o["x"], o["y"]), o["radius"]) if not E.is_shaped(o) else obstacle_patch(
                Obstacle(o["id"], 0.0, 0.0, 0.0, o["shape"], tuple(map(tuple, o["points"])),
                         float(o.get("thickness", 0.0)))) for o in obs]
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
                    ix, iy = E.anchor(it)
                    arts.append(ax.text(ix + off * 0.75 + 0.08, iy + off * 0.75 + 0.08, it["id"],
                                        fontsize=7.5, color=_RED if it["id"] in bad else "#222", zorder=6,
                                        clip_on=True))
        if selected is not None:
            it = E.get(data, selected)
            kind = E.kind_of(data, selected)
            if E.is_shaped(it):
                ix, iy = E.anchor(it)
                rr = max(np.hypot(float(a) - ix, float(b) - iy) for a, b in it["points"]) + 0.25 * max(w, h) / 20
            else:
                ix, iy = it["x"], it["y"]
                rr = (it.get("radius", 0.0) if kind in E.CIRCLES else 0.0) + 0.25 * max(w, h) / 20
            arts.append(ax.add_patch(Circle((ix, iy), rr, fill=False, ec=_SELECT, lw=2.0, ls="--", zorder=7)))
            if kind == "robots":  # show which goal and home this robot serves
                for key, col in (("goal", _hex(style.GOAL)), ("home", _hex(style.HOME))):
                    tid = it.get(key) or (E.items(data, key + "s")[0]["id"] if E.items(data, key + "s") else None)
                    if tid and tid in E.all_ids(data):
                        t = E.get(data, tid)
                        arts.extend(ax.plot([it["x"], t["x"]], [it["y"], t["y"]], ls=":", lw=1.4, color=col,
                                            zorder=3))
        if pending:
            pxy = np.asarray(pending, dtype=float)
            arts.extend(ax.plot(pxy[:, 0], pxy[:, 1], ls="--", lw=1.6, marker="o", ms=5, color=_SELECT, zorder=8))
        ax.set_title(title, fontsize=10, loc="left")
        self.draw_grid(w, h, grid)

    def draw_grid(self, w: float, h: float, step: float | None) -> None:
        """Faint lines on the snap grid of ``step`` (None: no grid; only when the lines are far enough apart)."""
        from matplotlib.collections import LineCollection

        if self.grid_artist is not None:
            self.grid_artist.remove()
            self.grid_artist = None
        if step is None:
            return
        s = step
        xs, ys = np.arange(0.0, w + 1e-9, s), np.arange(0.0, h + 1e-9, s)
        if len(xs) + len(ys) > 400:
            return
        segs = [[(x, 0.0), (x, h)] for x in xs] + [[(0.0, y), (w, y)] for y in ys]
        self.grid_artist = self.ax.add_collection(LineCollection(segs, colors="#000000", linewidths=0.4,
                                                                  alpha=0.12, zorder=0.5))

