"""The paper's figures (and the comparisons it lacks), drawn with matplotlib from a recorded run.

Everything here is a pure function of a :class:`~pfarena.level.Level` and a :class:`Recording`
(plain arrays copied out of a run's snapshots); this module never runs a simulation. matplotlib
is imported lazily, and figures are built on ``matplotlib.figure.Figure`` objects (no pyplot, no
global state), so drawing works with any backend.

Figures (``FIGURES`` lists the file stems):

* fig. 1 / fig. 2: the goal and obstacle potentials as a 3D surface and a top-down heatmap;
* figs. 3-6: snapshots at moments chosen from the run's events (:func:`choose_moments`);
* fig. 7: each robot's battery over time with the beta/alpha threshold and charge events (for more
  than 12 robots (``BAND_ROBOTS``): the median and percentile bands instead of one line per robot);
* fig. 8: ``sum`` versus ``switch`` trajectories on the same scene, with the stalls marked;
* fig. 9: the stall band of the literal sum (pure field, no physics; the scene of
  docs/paper-notes.md, "The stall of the literal sum");
* fig. 10: the chargers: a timeline of each charger's slots (which robot charged when) and the
  length of each charger's queue over time.

Every figure has a fixed size in pixels (``figsize * dpi``; no tight bounding box), so a caller
can check the files it gets.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .. import field as F
from ..level import Level
from ..modes import CHARGING, DEPLETED, QUEUED, STALLED
from ..textsafe import mpl_text  # ids from the level are text, never mathtext
from . import style

#: File stems of every figure, in order.
FIGURES = (
    "fig1_goal_potential",
    "fig2_obstacle_potential",
    "fig3_initial",
    "fig4_at_goal",
    "fig5_back_home",
    "fig6_charging",
    "fig7_battery",
    "fig8_sum_vs_switch",
    "fig9_stall_band",
    "contact_map",
    "fig10_chargers",
)

#: Figure sizes in inches; pixels are these times ``dpi``.
SIZE_WIDE = (10.0, 4.4)
SIZE_SCENE = (5.6, 5.6)
SIZE_PLOT = (8.0, 4.4)
SIZE = {
    "fig1_goal_potential": (13.0, 4.4),
    "fig2_obstacle_potential": SIZE_WIDE,
    "fig3_initial": SIZE_SCENE,
    "fig4_at_goal": SIZE_SCENE,
    "fig5_back_home": SIZE_SCENE,
    "fig6_charging": SIZE_SCENE,
    "fig7_battery": SIZE_PLOT,
    "fig8_sum_vs_switch": SIZE_WIDE,
    "fig9_stall_band": SIZE_WIDE,
    "contact_map": (6.4, 5.6),
    "fig10_chargers": (10.0, 6.4),
}

#: Fig. 7 draws one line per robot up to this many robots, percentile bands beyond.
BAND_ROBOTS = 12

#: Robot modes, as in ``pfarena.sim.MODES`` (index = code); repeated so render needs no sim import.
MODE_NAMES = ("to_goal", "to_home", "to_charger", "charging", "depleted", "stalled", "queued")

#: The pure-field scene of fig. 9 (no physics): goal, charger and start in world units, and the tabulated
#: gamma/alpha ratios (docs/figures.md lists their final distances).
BAND_GOAL = (15.0, 15.0)
BAND_CHARGER = (3.0, 17.0)
BAND_START = (5.0, 3.0)
BAND_TABLE_RATIOS = (0.3, 0.5, 0.9, 1.1, 2.0, 4.0)


def pixel_size(stem: str, dpi: float) -> tuple[int, int]:
    """(width, height) in pixels of figure ``stem`` saved at ``dpi``."""
    w, h = SIZE[stem]
    return int(round(w * dpi)), int(round(h * dpi))


# --------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------


@dataclass
class Recording:
    """A run, as arrays over steps ``0..S`` (row k = the state after k control steps).

    ``positions`` (S+1, N, 2) world units; ``batteries`` (S+1, N) percent; ``modes`` (S+1, N) int8
    index into ``MODE_NAMES``; ``targets`` (S+1, N) index into ``place_ids``; ``events`` a list of
    objects with ``step, kind, robot, other, detail, value`` (``pfarena.sim.Event``); ``metrics`` the
    run's metrics dict.
    """

    level: Level
    mode: str
    seed: int
    dt: float
    robot_ids: tuple[str, ...]
    place_ids: tuple[str, ...]
    place_pos: np.ndarray
    positions: np.ndarray
    batteries: np.ndarray
    modes: np.ndarray
    targets: np.ndarray
    events: list = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    contacts: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.positions) - 1

    @property
    def threshold(self) -> float:
        return self.level.switch_threshold

    def events_at(self, step: int) -> list:
        return [e for e in self.events if e.step == step]


def event_dict(ev) -> dict:
    """A JSON-ready dict of one event."""
    return {"step": int(ev.step), "kind": ev.kind, "robot": ev.robot, "other": ev.other,
            "detail": ev.detail, "value": round(float(ev.value), 6)}


# --------------------------------------------------------------------------------------------
# Choosing the moments of figs. 3-6 from events
# --------------------------------------------------------------------------------------------


def _first_per_robot(events, kind: str, after: dict[str, int] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for e in events:
        if e.kind == kind and e.robot not in out and (after is None or (e.robot in after and e.step > after[e.robot])):
            out[e.robot] = e
    return out


def choose_moments(rec: Recording) -> dict[str, dict]:
    """The steps of figs. 3-6 and the event that justifies each.

    * fig3: step 0, the initial setup (no event);
    * fig4: the goal arrival that completes the team's first visits to the goal (the latest of
      each robot's first ``goal`` event);
    * fig5: the home arrival that completes the team's return (the latest of each robot's first
      ``home`` event after its first goal arrival);
    * fig6: a ``charge`` event (a robot at the charger): the one at which the most other robots are
      heading for a charger (mode ``to_charger``), the earliest among equals.

    Returns ``{stem: {"step", "event" (dict or None), "reason", "trail_from"}}``; when the run has
    no such event the figure shows the final step and ``event`` is None, with the reason saying so.
    """
    ev = rec.events
    n = len(rec.robot_ids)
    last = rec.steps
    out: dict[str, dict] = {"fig3_initial": {"step": 0, "event": None, "trail_from": 0,
                                             "reason": "initial setup: the state before the first control step"}}
    goals = _first_per_robot(ev, "goal")
    if goals:
        e = max(goals.values(), key=lambda e: e.step)
        k = len(goals)
        who = "every robot" if k == n else f"{k} of {n} robots"
        out["fig4_at_goal"] = {"step": e.step, "event": event_dict(e), "trail_from": 0,
                               "reason": f"{e.robot} reaches {e.other}: {who} has now been to the goal"}
    else:
        out["fig4_at_goal"] = {"step": last, "event": None, "trail_from": 0,
                               "reason": f"no robot reached a goal in {last} steps; final state shown"}
    homes = _first_per_robot(ev, "home", {r: e.step for r, e in goals.items()})
    if homes:
        e = max(homes.values(), key=lambda e: e.step)
        k = len(homes)
        who = "every robot" if k == n else f"{k} of {n} robots"
        out["fig5_back_home"] = {"step": e.step, "event": event_dict(e), "trail_from": out["fig4_at_goal"]["step"],
                                 "reason": f"{e.robot} reaches {e.other}: {who} is back home after the goal"}
    else:
        out["fig5_back_home"] = {"step": last, "event": None, "trail_from": 0,
                                 "reason": f"no robot came home after the goal in {last} steps; final state shown"}
    charges = [e for e in ev if e.kind == "charge"]
    if charges:
        # Prefer the charge at which the most other robots are diverting to a charger (the paper's
        # fig. 6); ties, and a run where nobody else is diverting, go to the earliest charge.
        idx = {r: i for i, r in enumerate(rec.robot_ids)}

        def diverting(e):
            m = rec.modes[e.step]
            return int(np.count_nonzero(m == 2)) - int(m[idx[e.robot]] == 2)

        e = max(charges, key=lambda e: (diverting(e), -e.step))
        k = diverting(e)
        others = (f"{k} other robot{'s' if k != 1 else ''} heading for a charger" if k else
                  "no other robot heading for a charger at any charge")
        out["fig6_charging"] = {"step": e.step, "event": event_dict(e), "trail_from": max(0, e.step - 80),
                                "diverting": k,
                                "reason": f"{e.robot} reaches {e.other} with {e.value:.0f} % and charges; "
                                          f"{others}"}
    else:
        out["fig6_charging"] = {"step": last, "event": None, "trail_from": max(0, last - 80), "diverting": 0,
                                "reason": f"no robot charged in {last} steps; final state shown"}
    return out


# --------------------------------------------------------------------------------------------
# Style
# --------------------------------------------------------------------------------------------


def _rgb(c) -> tuple[float, float, float]:
    return tuple(v / 255.0 for v in c)


_RC = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "axes.grid": False,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "figure.facecolor": "white",
    "savefig.facecolor": "white",
}


def _figure(stem: str, dpi: float):
    from matplotlib.figure import Figure

    fig = Figure(figsize=SIZE[stem], dpi=dpi)
    return fig


def _grid(level: Level, res: int = 160):
    """World grid: xs (W,), ys (H,), points (H*W, 2)."""
    aspect = level.height / level.width
    nx = res
    ny = max(2, int(round(res * aspect)))
    xs = np.linspace(0.0, level.width, nx)
    ys = np.linspace(0.0, level.height, ny)
    gx, gy = np.meshgrid(xs, ys)
    return xs, ys, np.column_stack([gx.ravel(), gy.ravel()])


def obstacle_patch(o, **style_kw):
    """A matplotlib patch for an obstacle of any shape (circle, polygon, or a segment wall drawn as
    the outline of its capsules)."""
    from matplotlib.patches import Circle, PathPatch, Polygon
    from matplotlib.path import Path

    if o.shape == "polygon":
        return Polygon(np.asarray(o.points), closed=True, **style_kw)
    if o.shape == "segment":
        pts = np.asarray(o.points)
        r = 0.5 * o.thickness
        verts, codes = [], []
        for a, b in zip(pts[:-1], pts[1:]):
            t = (b - a) / np.hypot(*(b - a))
            nrm = np.array([-t[1], t[0]]) * r
            quad = [a + nrm, b + nrm, b - nrm, a - nrm, a + nrm]
            verts += quad
            codes += [Path.MOVETO, Path.LINETO, Path.LINETO, Path.LINETO, Path.CLOSEPOLY]
        return PathPatch(Path(verts, codes), **style_kw)
    return Circle((o.x, o.y), o.radius, **style_kw)


def obstacle_potential(level: Level, points) -> np.ndarray:
    """The obstacles' (and walls') potential at ``points`` (K, 2) -> (K,): eq. 1 with
    ``obstacle_form = centre``, the clearance form otherwise (:func:`pfarena.field.level_static_potential`)."""
    return F.level_static_potential(level, points)


def goal_potential(level: Level, points) -> np.ndarray:
    """Eq. 2 (softened) for the level's first goal, at ``points`` (K, 2) -> (K,)."""
    fp = level.field
    g = level.goals[0]
    return F.attractor_potential(points, [g.x, g.y], fp.alpha, fp.well_strength, fp.epsilon)


def _norm(vmin: float, vmax: float, power: float):
    from matplotlib.colors import Normalize, PowerNorm

    if power == 1.0 or vmin < 0:
        return Normalize(vmin=vmin, vmax=vmax)
    return PowerNorm(power, vmin=vmin, vmax=vmax)


def _heat(ax, level: Level, values_hw: np.ndarray, vmin: float, vmax: float, power: float = 0.5):
    return ax.imshow(values_hw, origin="lower", extent=(0, level.width, 0, level.height), cmap=style.HEATMAP_CMAP,
                     norm=_norm(vmin, vmax, power), interpolation="bilinear", aspect="equal")


def _scene_background(ax, level: Level, cache: dict | None = None):
    """Obstacle heatmap (cached in ``cache``), obstacles and place markers, axes in world units."""

    key = "obstacle_hw"
    if cache is not None and key in cache:
        vals = cache[key]
    else:
        xs, ys, pts = _grid(level, 200)
        vals = obstacle_potential(level, pts).reshape(len(ys), len(xs))
        if cache is not None:
            cache[key] = vals
    fp = level.field
    # Scale the obstacle heat to a pale range (cmap up to 70 %, as the frames do).
    _heat(ax, level, vals * 0.7, 0.0, max(fp.obstacle_amplitude, 1e-12))
    for o in level.obstacles:
        ax.add_patch(obstacle_patch(o, facecolor=_rgb(style.OBSTACLE), edgecolor=_rgb(style.OBSTACLE_EDGE),
                                    lw=0.8, zorder=3))
    _places(ax, level)
    ax.set_xlim(0, level.width)
    ax.set_ylim(0, level.height)
    ax.set_aspect("equal")
    ax.set_xlabel("x (world units)")
    ax.set_ylabel("y (world units)")


def _places(ax, level: Level, size: float = 11.0):
    kw = {"zorder": 5, "linestyle": "none"}
    if level.homes:
        ax.plot([p.x for p in level.homes], [p.y for p in level.homes], marker="s", ms=size, mfc="none",
                mec=_rgb(style.HOME), mew=2.2, label="home", **kw)
    if level.goals:
        ax.plot([p.x for p in level.goals], [p.y for p in level.goals], marker="*", ms=size * 1.5,
                mfc=_rgb(style.GOAL), mec=_rgb(style.INK), mew=0.6, label="goal", **kw)
    if level.chargers:
        ax.plot([p.x for p in level.chargers], [p.y for p in level.chargers], marker="P", ms=size * 1.1,
                mfc=_rgb(style.CHARGER), mec=_rgb(style.INK), mew=0.6, label="charger", **kw)


def _robots(ax, level: Level, pos: np.ndarray, modes: np.ndarray | None = None, labels: bool = True):
    from matplotlib.patches import Circle

    n = len(pos)
    for i in range(n):
        r = level.robots[i].radius
        mode = int(modes[i]) if modes is not None else 0
        face = _rgb(style.DEPLETED) if mode == DEPLETED else _rgb(style.robot_color(i))
        edge = {CHARGING: _rgb(style.CHARGING_RING), STALLED: _rgb(style.STALLED_RING)}.get(mode, _rgb(style.INK))
        ax.add_patch(Circle(pos[i], max(r, 0.004 * level.width), facecolor=face, edgecolor=edge,
                            lw=2.0 if mode in (CHARGING, STALLED) else 0.8, zorder=7))
        if labels and n <= 12:
            ax.annotate(mpl_text(level.robots[i].id), pos[i], xytext=(4, 4), textcoords="offset points", fontsize=7,
                        color=_rgb(style.INK), zorder=8)


def _trails(ax, rec: Recording, a: int, b: int, alpha: float = 0.9, lw: float = 1.3):
    seg = rec.positions[a:b + 1]
    if len(seg) < 2:
        return
    for i in range(seg.shape[1]):
        ax.plot(seg[:, i, 0], seg[:, i, 1], color=_rgb(style.robot_color(i)), lw=lw, alpha=alpha, zorder=4,
                solid_capstyle="round")


def _fixed_colours() -> list[tuple[int, int, int]]:
    named = [getattr(style, n) for n in ("OBSTACLE", "OBSTACLE_EDGE", "HOME", "GOAL", "CHARGER", "INK", "PAPER",
                                         "BATTERY_OK", "BATTERY_LOW", "BATTERY_BAD", "STALLED_RING", "CHARGING_RING",
                                         "DEPLETED")]
    out: list[tuple[int, int, int]] = [(255, 255, 255), (0, 0, 0)]
    for c in [*style.ROBOT_COLORS, *named]:
        if c not in out:
            out.append(tuple(c))
    return out


def _save(fig, path: str | os.PathLike, small: bool = True) -> None:
    """PNG at the figure's own size. ``small`` re-encodes it as a 256-colour palette PNG (about 4x
    smaller): the style's colours (robots, markers) are kept exactly, the rest of the palette is
    fitted to the image."""
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fig.dpi)
    if not small:
        with open(path, "wb") as fh:
            fh.write(buf.getvalue())
        return
    buf.seek(0)
    with Image.open(buf) as im:
        rgb = im.convert("RGB")
    fixed = _fixed_colours()
    adaptive = rgb.quantize(colors=256 - len(fixed), method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    palette = [v for c in fixed for v in c] + adaptive.getpalette()[: 3 * (256 - len(fixed))]
    pal_img = Image.new("P", (1, 1))
    pal_img.putpalette(palette + [0] * (768 - len(palette)))
    rgb.quantize(palette=pal_img, dither=Image.Dither.NONE).save(path, format="PNG", optimize=True)


# --------------------------------------------------------------------------------------------
# The figures
# --------------------------------------------------------------------------------------------


def _surface_and_heat(fig, level: Level, vals_hw: np.ndarray, xs, ys, title: str, zlabel: str, norm_power: float,
                      vmin: float, vmax: float, overlay=None, azim: float = -60, ncols: int = 2):
    ax3 = fig.add_subplot(1, ncols, 1, projection="3d")
    gx, gy = np.meshgrid(xs, ys)
    step = max(1, len(xs) // 80)
    ax3.plot_surface(gx[::step, ::step], gy[::step, ::step], vals_hw[::step, ::step], cmap=style.HEATMAP_CMAP,
                     norm=_norm(vmin, vmax, norm_power), linewidth=0, antialiased=False,
                     rstride=1, cstride=1)
    ax3.set_xlabel("x")
    ax3.set_ylabel("y")
    ax3.set_zlabel(zlabel)
    ax3.set_title(title + ": surface")
    ax3.view_init(elev=32, azim=azim)
    ax = fig.add_subplot(1, ncols, 2)
    im = _heat(ax, level, vals_hw, vmin, vmax, norm_power)
    ax.contour(xs, ys, vals_hw, levels=12, colors=[_rgb(style.INK)], linewidths=0.4, alpha=0.5)
    if overlay:
        overlay(ax)
    ax.set_xlim(0, level.width)
    ax.set_ylim(0, level.height)
    ax.set_aspect("equal")
    ax.set_xlabel("x (world units)")
    ax.set_ylabel("y (world units)")
    ax.set_title(title + ": top view")
    fig.colorbar(im, ax=ax, shrink=0.85, label=zlabel)


def fig_goal_potential(level: Level, dpi: float = 100):
    """Fig. 1: ``alpha d^2 - w/(d^2 + eps^2)`` around the level's first goal."""
    fig = _figure("fig1_goal_potential", dpi)
    xs, ys, pts = _grid(level, 160)
    vals = goal_potential(level, pts).reshape(len(ys), len(xs))
    fp = level.field
    g = level.goals[0]

    def overlay(ax):
        ax.plot([g.x], [g.y], marker="*", ms=14, mfc=_rgb(style.GOAL), mec=_rgb(style.INK), mew=0.6, ls="none")

    _surface_and_heat(fig, level, vals, xs, ys, "goal potential", "U_goal", 1.0, float(vals.min()),
                      float(vals.max()), overlay, azim=-60, ncols=3)
    # The well: a section through the goal, the paper's -1/d^2 against the softened one.
    ax = fig.add_subplot(1, 3, 3)
    x = np.linspace(0.0, level.width, 2001)
    line = np.column_stack([x, np.full_like(x, g.y)])
    with np.errstate(divide="ignore"):
        paper = F.attractor_potential(line, [g.x, g.y], fp.alpha, fp.well_strength, 0.0)
    soft = F.attractor_potential(line, [g.x, g.y], fp.alpha, fp.well_strength, fp.epsilon)
    floor = min(-12.0, float(soft.min()) * 2)
    ax.plot(x, np.maximum(paper, floor), color=_rgb(style.INK), lw=1.0, ls="--", label="paper: -1/d^2 (to -inf)")
    ax.plot(x, soft, color=_rgb(style.GOAL), lw=1.6, label=f"pfarena: -1/(d^2+{fp.epsilon:g}^2)")
    ax.axvline(g.x, color=_rgb(style.INK), lw=0.5, alpha=0.4)
    ax.set_ylim(floor, max(float(soft.max()), 1.0) * 1.05)
    ax.set_xlim(0, level.width)
    ax.set_xlabel(f"x (world units), section at y = {g.y:g}")
    ax.set_ylabel("U_goal")
    ax.set_title("the well at the goal")
    ax.legend(loc="lower left", fontsize=7, framealpha=0.9)
    fig.suptitle(f"Fig. 1  goal potential  alpha={fp.alpha:g}, well {fp.well_strength:g}, "
                 f"eps={fp.epsilon:g} (softened -1/d^2)", fontsize=10)
    fig.subplots_adjust(left=0.01, right=0.98, bottom=0.12, top=0.86, wspace=0.28)
    return fig


def fig_obstacle_potential(level: Level, dpi: float = 100):
    """Fig. 2: the sum of the obstacle Gaussians ``A exp(-d^2/(2 sigma^2))`` (eq. 1)."""

    fig = _figure("fig2_obstacle_potential", dpi)
    xs, ys, pts = _grid(level, 160)
    vals = obstacle_potential(level, pts).reshape(len(ys), len(xs))
    fp = level.field

    def overlay(ax):
        for o in level.obstacles:
            ax.add_patch(obstacle_patch(o, facecolor="none", edgecolor=_rgb(style.INK), lw=0.8, ls="--"))

    vmax = max(float(vals.max()), 1e-12)
    _surface_and_heat(fig, level, vals, xs, ys, "obstacle potential", "U_obs", 0.6, 0.0, vmax, overlay)
    fig.suptitle(f"Fig. 2  obstacle potential  A={fp.obstacle_amplitude:g}, sigma={fp.obstacle_sigma:g}, "
                 f"{len(level.obstacles)} obstacles (dashed: bodies)", fontsize=10)
    fig.subplots_adjust(left=0.02, right=0.95, bottom=0.11, top=0.86, wspace=0.15)
    return fig


def fig_snapshot(rec: Recording, stem: str, moment: dict, title: str, dpi: float = 100, cache: dict | None = None):
    """Figs. 3-6: the scene at ``moment["step"]`` with trails since ``moment["trail_from"]``."""
    fig = _figure(stem, dpi)
    ax = fig.add_subplot(1, 1, 1)
    level = rec.level
    _scene_background(ax, level, cache)
    step = int(moment["step"])
    _trails(ax, rec, int(moment.get("trail_from", 0)), step)
    _robots(ax, level, rec.positions[step], rec.modes[step])
    ev = moment.get("event")
    if ev:
        i = rec.robot_ids.index(ev["robot"])
        p = rec.positions[step, i]
        from matplotlib.patches import Circle

        ax.add_patch(Circle(
            p, max(3 * level.robots[i].radius, 0.03 * level.width), fill=False, ec=_rgb(style.INK), lw=1.2, ls=":",
            zorder=9))
    import textwrap

    sub = textwrap.fill(f"step {step} (t = {step * rec.dt:.1f} s): {mpl_text(moment['reason'])}", 78)
    ax.set_title(f"{title}\n{sub}", fontsize=8.5)
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, loc="upper left", framealpha=0.85, markerscale=0.6)
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.09, top=0.86)
    return fig


def fig_battery(rec: Recording, dpi: float = 100):
    """Fig. 7: battery (percent) over time per robot, the beta/alpha line, charge events marked."""
    fig = _figure("fig7_battery", dpi)
    ax = fig.add_subplot(1, 1, 1)
    t = np.arange(rec.steps + 1) * rec.dt
    n = len(rec.robot_ids)
    band = n > BAND_ROBOTS
    if band:  # many robots: the fleet's distribution, not a tangle of lines
        b = rec.batteries
        lo, p10, p25, med, p75, p90, hi = np.percentile(b, [0, 10, 25, 50, 75, 90, 100], axis=1)
        blue = _rgb(style.ROBOT_COLORS[0])
        ax.fill_between(t, lo, hi, color=blue, alpha=0.12, lw=0, label="min - max")
        ax.fill_between(t, p10, p90, color=blue, alpha=0.22, lw=0, label="10th - 90th percentile")
        ax.fill_between(t, p25, p75, color=blue, alpha=0.35, lw=0, label="25th - 75th percentile")
        ax.plot(t, med, color=blue, lw=1.6, label=f"median of {n} robots")
        ax.plot(t, lo, color=_rgb(style.BATTERY_BAD), lw=0.8, label="lowest robot")
    else:
        for i in range(n):
            ax.plot(t, rec.batteries[:, i], color=_rgb(style.robot_color(i)), lw=1.2,
                    label=mpl_text(rec.robot_ids[i]) if n <= 10 else None)
    thr = rec.threshold
    rule = getattr(rec.level.controller, "divert", "threshold")
    if rule == "threshold" or rec.mode == "sum":
        ax.axhline(thr, color=_rgb(style.INK), ls="--", lw=1.0)
        # the label sits in the right margin, level with the line: no battery curve or charge drop can cross it
        ax.annotate(f"switch\nthreshold\nbeta/alpha\n= {thr:g} %", (1.0, thr), xycoords=("axes fraction", "data"),
                    xytext=(6, 0), textcoords="offset points", ha="left", va="center", fontsize=8,
                    annotation_clip=False)
    else:
        ax.annotate("energy rule:\neach robot\ndiverts when\nits path to a\ncharger needs\nit", (1.0, 0.5),
                    xycoords="axes fraction", xytext=(6, 0), textcoords="offset points", ha="left", va="center",
                    fontsize=8, annotation_clip=False)
    charges = [e for e in rec.events if e.kind == "charge"]
    if charges and band:
        ax.scatter([e.step * rec.dt for e in charges], [e.value for e in charges], marker="v", s=10,
                   c=[_rgb(style.INK)], alpha=0.6, zorder=5, label=f"charge begins ({len(charges)})")
    elif charges:
        idx = {r: i for i, r in enumerate(rec.robot_ids)}
        cs = np.array([e.step for e in charges])
        ci = np.array([idx[e.robot] for e in charges])
        before = rec.batteries[np.maximum(cs - 1, 0), ci]
        ax.scatter(cs * rec.dt, before, marker="v", s=36, c=[_rgb(style.robot_color(i)) for i in ci],
                   edgecolors=_rgb(style.INK), linewidths=0.6, zorder=5, label=f"charge ({len(charges)})")
    dep = [e for e in rec.events if e.kind == "depleted"]
    if dep:
        ax.scatter([e.step * rec.dt for e in dep], [0.0] * len(dep), marker="x", s=40, c=[_rgb(style.BATTERY_BAD)],
                   zorder=5, label=f"depleted ({len(dep)})")
    ax.set_xlim(0, t[-1] if t[-1] > 0 else 1)
    ax.set_ylim(0, 105)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("battery (%)")
    what = f"battery of {n} robots" if band else "battery per robot"
    ax.set_title(f"Fig. 7  {what} ({rec.mode} mode, divert: {rule}, {rec.steps} steps)")
    if band:  # the bands fill the plot: the legend goes under it
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=4, framealpha=0.85, fontsize=7.5)
        fig.subplots_adjust(left=0.08, right=0.88, bottom=0.28, top=0.91)
    else:
        ax.legend(loc="lower left", ncol=min(6, n + 2), framealpha=0.85)
        fig.subplots_adjust(left=0.08, right=0.88, bottom=0.12, top=0.91)
    return fig


def charger_intervals(rec: Recording) -> dict[int, list[tuple[int, int, int]]]:
    """Charging intervals per charger (local index): ``(robot, first step, last step)``, one per
    charge (a robot's run of steps in mode ``charging`` at that charger; an instant charge is the
    one step of its ``charge`` event)."""
    first = next((k for k, kind in enumerate(_place_kinds(rec)) if kind == "charger"), len(rec.place_ids))
    out: dict[int, list[tuple[int, int, int]]] = {k: [] for k in range(len(rec.place_ids) - first)}
    ch = rec.modes == CHARGING  # (S+1, N)
    pad = np.zeros((1, ch.shape[1]), dtype=bool)
    edges = np.diff(np.vstack([pad, ch, pad]).astype(np.int8), axis=0)
    for i in np.flatnonzero(ch.any(axis=0)):
        starts = np.flatnonzero(edges[:, i] == 1)
        ends = np.flatnonzero(edges[:, i] == -1) - 1
        for a, b in zip(starts, ends):
            out[int(rec.targets[a, i]) - first].append((int(i), int(a), int(b)))
    pid = {p: k for k, p in enumerate(rec.place_ids)}
    idx = {r: k for k, r in enumerate(rec.robot_ids)}
    for e in rec.events:  # instant charges leave no charging step
        if e.kind == "charge" and not ch[min(e.step, rec.steps), idx[e.robot]]:
            out[pid[e.other] - first].append((idx[e.robot], e.step, e.step))
    for v in out.values():
        v.sort(key=lambda x: (x[1], x[0]))
    return out


def _place_kinds(rec: Recording) -> list[str]:
    lv = rec.level
    return ["home"] * len(lv.homes) + ["goal"] * len(lv.goals) + ["charger"] * len(lv.chargers)


def queue_lengths(rec: Recording) -> np.ndarray:
    """Robots queued at each charger at each step, ``(S+1, C)``."""
    first = len(rec.level.homes) + len(rec.level.goals)
    c = len(rec.level.chargers)
    out = np.zeros((rec.steps + 1, c), dtype=np.int64)
    for k in range(c):
        out[:, k] = ((rec.modes == QUEUED) & (rec.targets == first + k)).sum(axis=1)
    return out


def fig_chargers(rec: Recording, dpi: float = 100):
    """Fig. 10: each charger's slots over time (a bar per charge, coloured by robot) and its queue."""
    from matplotlib.patches import Patch

    fig = _figure("fig10_chargers", dpi)
    lv = rec.level
    spans = charger_intervals(rec)
    queue = queue_lengths(rec)
    t_end = rec.steps * rec.dt if rec.steps else 1.0
    ax = fig.add_axes([0.14, 0.42, 0.70, 0.48])
    ay = fig.add_axes([0.14, 0.09, 0.70, 0.24], sharex=ax)
    y = 0.0
    ticks, labels = [], []
    for k, c in enumerate(lv.chargers):
        lanes: list[int] = []  # last step of each slot lane in use
        bars: list[tuple[int, int, int, int]] = []
        for i, a, b in spans.get(k, []):
            lane = next((j for j, last in enumerate(lanes) if last < a), None)
            if lane is None:
                lanes.append(b)
                lane = len(lanes) - 1
            else:
                lanes[lane] = b
            bars.append((lane, i, a, b))
        n_lanes = c.capacity if c.capacity is not None else max(1, len(lanes))
        for lane, i, a, b in bars:
            w = max((b - a + 1) * rec.dt, t_end / 400.0)  # an instant charge: a visible sliver
            ax.broken_barh([(a * rec.dt, w)], (y + lane + 0.1, 0.8), facecolors=_rgb(style.robot_color(i)),
                           edgecolor=_rgb(style.INK), linewidth=0.3)
        for lane in range(n_lanes):
            ticks.append(y + lane + 0.5)
            labels.append(f"{mpl_text(c.id)} slot {lane + 1}" if c.capacity is not None else
                          (f"{mpl_text(c.id)}\n(no slot limit)" if lane == 0 else ""))
        y += n_lanes
        ax.axhline(y, color=_rgb(style.INK), lw=0.6)
    ax.set_ylim(0, max(y, 1.0))
    ax.set_yticks(ticks, labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, t_end)
    ax.tick_params(labelbottom=False)
    n_charges = sum(len(v) for v in spans.values())
    m = rec.metrics.get("chargers", {})
    util = ", ".join(f"{mpl_text(cid)} {100 * v['utilisation']:.0f} %" for cid, v in m.items()
                     if v.get("utilisation") is not None)
    ax.set_title(f"Fig. 10  chargers: {n_charges} charges" + (f"; utilisation {util}" if util else ""))
    n = len(rec.robot_ids)
    if n <= 10:
        ax.legend(handles=[Patch(color=_rgb(style.robot_color(i)), label=mpl_text(r))
                           for i, r in enumerate(rec.robot_ids)], loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  fontsize=8, frameon=False)
    else:
        ax.annotate("bars coloured\nby robot", (1.01, 0.5), xycoords="axes fraction", fontsize=8, va="center")
    t = np.arange(rec.steps + 1) * rec.dt
    for k, c in enumerate(lv.chargers):
        ay.step(t, queue[:, k], where="post", lw=1.3, label=f"{mpl_text(c.id)} (max {int(queue[:, k].max())})")
    ay.set_ylabel("robots\nqueued")
    ay.set_xlabel("time (s)")
    ay.set_ylim(0, max(1, int(queue.max()) + 1))
    if len(lv.chargers):
        ay.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    if not queue.any():
        ay.text(0.5, 0.5, "no robot queued (no charger was full)", transform=ay.transAxes, ha="center",
                va="center", fontsize=9, color="#555")
    return fig


def _stall_points(rec: Recording):
    idx = {r: i for i, r in enumerate(rec.robot_ids)}
    pts = [rec.positions[e.step, idx[e.robot]] for e in rec.events if e.kind == "stall"]
    return np.array(pts).reshape(-1, 2)


#: Fig. 8 claims a trap only when the sum run stalls more than this many times the switch run ...
TRAP_RATIO = 10.0
#: ... and for more than this fraction of its robot-steps (robots x steps).
TRAP_FRACTION = 0.10


def sum_traps(switch: Recording, summ: Recording) -> bool:
    """Whether the runs show the literal sum trapping robots between goal and charger: the level has a
    charger, and the ``sum`` run's stalled robot-steps exceed both ``TRAP_RATIO`` times the ``switch``
    run's and ``TRAP_FRACTION`` of its robot-steps (``N * steps``)."""
    if not summ.level.chargers:
        return False
    s = int(summ.metrics.get("totals", {}).get("stalled_steps", 0))
    w = int(switch.metrics.get("totals", {}).get("stalled_steps", 0))
    robot_steps = len(summ.robot_ids) * summ.steps
    return s > TRAP_RATIO * w and s > TRAP_FRACTION * robot_steps


def sum_vs_switch_title(switch: Recording, summ: Recording) -> str:
    """Fig. 8's title: it says the sum traps robots only when :func:`sum_traps` holds for these runs."""
    if sum_traps(switch, summ):
        s = int(summ.metrics["totals"]["stalled_steps"])
        share = 100.0 * s / (len(summ.robot_ids) * summ.steps)
        return (f"Fig. 8  the same scene, {switch.steps} steps: the literal sum traps robots between goal and "
                f"charger ({share:.0f} % of robot-steps stalled)")
    return f"Fig. 8  sum (eq. 9) vs switch (eqs. 15/16) on the same scene, {switch.steps} steps"


def fig_sum_vs_switch(switch: Recording, summ: Recording, dpi: float = 100, cache: dict | None = None):
    """Fig. 8: the same scene run in ``switch`` and ``sum`` mode; trajectories and stall points.

    The title claims a trap only when the runs show one (:func:`sum_vs_switch_title`)."""
    fig = _figure("fig8_sum_vs_switch", dpi)
    for k, rec in enumerate((switch, summ)):
        ax = fig.add_subplot(1, 2, k + 1)
        _scene_background(ax, rec.level, cache)
        _trails(ax, rec, 0, rec.steps, alpha=0.55, lw=0.9)
        _robots(ax, rec.level, rec.positions[-1], rec.modes[-1], labels=False)
        sp = _stall_points(rec)
        if len(sp):
            ax.plot(sp[:, 0], sp[:, 1], "x", color=_rgb(style.STALLED_RING), ms=6, mew=1.6, zorder=8,
                    label=f"stall began ({len(sp)})")
        tot = rec.metrics.get("totals", {})
        label = {"sum": "sum (eq. 9, literal)", "switch": "switch (eqs. 15/16)"}.get(rec.mode, rec.mode)
        ax.set_title(f"{label}\n{tot.get('trips', 0)} trips, {tot.get('charges', 0)} charges, "
                     f"{tot.get('stalled_steps', 0)} stalled robot-steps", fontsize=9)
        ax.legend(loc="upper left", framealpha=0.85, markerscale=0.6, fontsize=7)
        if k:
            ax.set_ylabel("")
    fig.suptitle(sum_vs_switch_title(switch, summ), fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.1, top=0.84, wspace=0.15)
    return fig


def stall_band(ratios: Sequence[float], alpha: float = 0.05, eps: float = 0.0, well: float = 1.0,
               max_step: float = 0.5, steps: int = 2000, goal=BAND_GOAL, charger=BAND_CHARGER, start=BAND_START,
               keep_paths: bool = False):
    """Gradient descent on ``alpha|p-g|^2 - w/(|p-g|^2+eps^2) + gamma|p-c|^2 - w/(|p-c|^2+eps^2)`` with
    ``gamma = ratio * alpha``, steps clipped to ``max_step``; no physics, no obstacles.

    ``ratios`` (R,) gamma/alpha values, all descended at once. Returns ``(d_goal (R,), d_charger (R,))``
    final distances in world units, plus the paths ``(steps+1, R, 2)`` when ``keep_paths``.
    """
    r = np.asarray(ratios, dtype=np.float64)
    g = np.asarray(goal, dtype=np.float64)
    c = np.asarray(charger, dtype=np.float64)
    p = np.repeat(np.asarray(start, dtype=np.float64)[None], len(r), axis=0)
    paths = [p.copy()] if keep_paths else None
    for _ in range(steps):
        grad = F.attractor_gradient(p, g, alpha, well, eps) + F.attractor_gradient(p, c, r * alpha, well, eps)
        norm = np.sqrt(np.einsum("ij,ij->i", grad, grad))
        p = p - grad * np.minimum(1.0, max_step / np.maximum(norm, 1e-300))[:, None]
        if keep_paths:
            paths.append(p.copy())
    dg = np.linalg.norm(p - g, axis=1)
    dc = np.linalg.norm(p - c, axis=1)
    if keep_paths:
        return dg, dc, np.stack(paths)
    return dg, dc


def fig_stall_band(level: Level | None = None, dpi: float = 100, steps: int = 2000, reach: float = 0.6):
    """Fig. 9: where the literal sum stalls, as a function of gamma/alpha (pure field, no physics).

    Left: paths from the start for the table's ratios. Right: final distances to goal and charger
    over gamma/alpha in [0.1, 10] for the paper's unsoftened well (eps = 0, solid) and for the
    level's eps (dashed). A robot farther than ``reach`` from both has stalled.
    """
    from matplotlib.patches import Patch

    eps_level = level.field.epsilon if level is not None else 0.5
    alpha = 0.05
    fig = _figure("fig9_stall_band", dpi)
    ax0 = fig.add_subplot(1, 2, 1)
    dg_t, dc_t, paths = stall_band(BAND_TABLE_RATIOS, alpha, 0.0, steps=steps, keep_paths=True)
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    for k, ratio in enumerate(BAND_TABLE_RATIOS):
        col = cmap(k / (len(BAND_TABLE_RATIOS) - 1))
        stalled = dg_t[k] > reach and dc_t[k] > reach
        ax0.plot(paths[:, k, 0], paths[:, k, 1], color=col, lw=1.4,
                 label=f"gamma/alpha={ratio:g}: {'stalls' if stalled else 'arrives'}")
        ax0.plot(paths[-1, k, 0], paths[-1, k, 1], marker="X" if stalled else "o", color=col, mec=_rgb(style.INK),
                 ms=8, ls="none")
    ax0.plot(*BAND_GOAL, marker="*", ms=16, mfc=_rgb(style.GOAL), mec=_rgb(style.INK), ls="none")
    ax0.plot(*BAND_CHARGER, marker="P", ms=12, mfc=_rgb(style.CHARGER), mec=_rgb(style.INK), ls="none")
    ax0.plot(*BAND_START, marker="o", ms=7, mfc="white", mec=_rgb(style.INK), ls="none")
    ax0.annotate("start", BAND_START, xytext=(6, -4), textcoords="offset points", fontsize=8)
    ax0.set_xlim(0, 20)
    ax0.set_ylim(0, 20)
    ax0.set_aspect("equal")
    ax0.set_xlabel("x (world units)")
    ax0.set_ylabel("y (world units)")
    ax0.set_title(f"paths, alpha={alpha:g}, eps=0, {steps} steps of <= 0.5")
    ax0.legend(loc="lower right", fontsize=6.5, framealpha=0.85)

    ax = fig.add_subplot(1, 2, 2)
    ratios = np.geomspace(0.1, 10.0, 121)
    dg0, dc0 = stall_band(ratios, alpha, 0.0, steps=steps)
    dge, dce = stall_band(ratios, alpha, eps_level, steps=steps)
    stalled = (dg0 > reach) & (dc0 > reach)
    lo_hi = ratios[stalled]
    if len(lo_hi):
        ax.axvspan(lo_hi.min(), lo_hi.max(), color=_rgb(style.STALLED_RING), alpha=0.12, lw=0)
    ax.plot(ratios, dg0, color=_rgb(style.GOAL), lw=1.6, label="to goal, eps=0")
    ax.plot(ratios, dc0, color=_rgb(style.CHARGER), lw=1.6, label="to charger, eps=0")
    ax.plot(ratios, dge, color=_rgb(style.GOAL), lw=1.0, ls="--", label=f"to goal, eps={eps_level:g}")
    ax.plot(ratios, dce, color=_rgb(style.CHARGER), lw=1.0, ls="--", label=f"to charger, eps={eps_level:g}")
    ax.plot(BAND_TABLE_RATIOS, dg_t, "o", color=_rgb(style.GOAL), mec=_rgb(style.INK), ms=5)
    ax.plot(BAND_TABLE_RATIOS, dc_t, "o", color=_rgb(style.CHARGER), mec=_rgb(style.INK), ms=5)
    ax.set_xscale("log")
    ax.set_xlabel("gamma / alpha  (gamma = beta / B rises as the battery B drains)")
    ax.set_ylabel("final distance (world units)")
    handles, labels = ax.get_legend_handles_labels()
    handles.append(Patch(color=_rgb(style.STALLED_RING), alpha=0.12))
    labels.append("stalled (eps=0): far from both")
    ax.set_ylim(-0.5, max(float(dg0.max()), float(dc0.max())) * 1.45)
    ax.legend(handles, labels, fontsize=7, loc="upper center", ncol=2, framealpha=0.9)
    ax.set_title(f"final distances; dots: gamma/alpha = {', '.join(f'{r:g}' for r in BAND_TABLE_RATIOS)}")
    fig.suptitle("Fig. 9  the literal sum's dead band: goal (15,15), charger (3,17), start (5,3), no physics",
                 fontsize=10)
    fig.subplots_adjust(left=0.05, right=0.98, bottom=0.12, top=0.86, wspace=0.2)
    return fig


#: Above this many episodes the contact map shows their density (hexagonal bins) instead of markers.
CONTACT_MAP_POINTS = 3000
_KIND_LABELS = ("robot-robot", "robot-obstacle", "robot-wall")


def fig_contact_map(rec: Recording, dpi: float = 100, cache: dict | None = None):
    """Where on the level contact episodes began: one marker per episode, coloured by kind, its
    area growing with the episode's impulse; a density map when there are very many."""
    fig = _figure("contact_map", dpi)
    ax = fig.add_subplot(1, 1, 1)
    level = rec.level
    _scene_background(ax, level, cache)
    c = rec.contacts or {}
    n = len(c.get("x", ()))
    if n > CONTACT_MAP_POINTS:
        hb = ax.hexbin(c["x"], c["y"], gridsize=48, extent=(0, level.width, 0, level.height), mincnt=1,
                       cmap="RdPu", bins="log", zorder=6, alpha=0.85, linewidths=0.2)
        fig.colorbar(hb, ax=ax, fraction=0.046, pad=0.03, label="contact episodes per cell")
    elif n:
        imp = np.asarray(c["impulse"], dtype=float)
        top = float(imp.max()) if n and imp.max() > 0 else 1.0
        size = 12.0 + 140.0 * np.sqrt(imp / top)
        for code, kind in enumerate(_KIND_LABELS):
            sel = np.asarray(c["kind"]) == code
            if sel.any():
                ax.scatter(np.asarray(c["x"])[sel], np.asarray(c["y"])[sel], s=size[sel], marker="o",
                           facecolors="none", edgecolors=[_rgb(style.CONTACT_COLORS[kind])], linewidths=1.3,
                           zorder=6, label=f"{kind} ({int(sel.sum())})")
        ax.legend(loc="upper left", framealpha=0.85, fontsize=7, title="contact marker area ~ impulse",
                  title_fontsize=7)
    else:
        ax.text(0.5 * level.width, 0.5 * level.height, "no contacts in this run", ha="center", va="center",
                fontsize=11, color=_rgb(style.INK), zorder=9,
                bbox={"boxstyle": "round", "fc": "white", "ec": _rgb(style.INK), "alpha": 0.9})
    counts = ", ".join(f"{k} {int(np.count_nonzero(np.asarray(c.get('kind', [])) == j))}"
                       for j, k in enumerate(_KIND_LABELS))
    ax.set_title(f"Contact map: {n} episode{'' if n == 1 else 's'} in {rec.steps} steps ({counts})", fontsize=9)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.09, top=0.92)
    return fig


SNAPSHOT_TITLES = {
    "fig3_initial": "Fig. 3  initial setup",
    "fig4_at_goal": "Fig. 4  robots at the goal",
    "fig5_back_home": "Fig. 5  robots back home",
    "fig6_charging": "Fig. 6  a robot reaches the charger",
}


def write_all(rec: Recording, other: Recording | None, out_dir: str | os.PathLike, dpi: float = 100,
              small: bool = True, on_figure=None) -> dict:
    """Draw every figure into ``out_dir`` as ``<stem>.png``; returns the manifest dict
    (``figures.json`` content): per figure its file, pixel size, and for figs. 3-6 the chosen step
    and the event that justified it. ``on_figure(stem)`` is called after each file is written.

    ``rec`` is the run figs. 3-7 show; ``other`` the same scene in the other controller mode
    (fig. 8 puts ``switch`` left and ``sum`` right); without it fig. 8 is skipped."""
    import matplotlib

    out = os.fspath(out_dir)
    moments = choose_moments(rec)
    cache: dict = {}
    level = rec.level
    manifest: dict[str, Any] = {"level": level.name, "mode": rec.mode, "seed": rec.seed, "steps": rec.steps,
                                "dpi": dpi, "figures": {}}

    def emit(stem: str, fig, extra: dict | None = None):
        path = os.path.join(out, stem + ".png")
        _save(fig, path, small)
        w, h = pixel_size(stem, dpi)
        entry = {"file": stem + ".png", "width": w, "height": h}
        if extra:
            entry.update(extra)
        manifest["figures"][stem] = entry
        if on_figure:
            on_figure(stem)

    with matplotlib.rc_context(_RC):
        emit("fig1_goal_potential", fig_goal_potential(level, dpi))
        emit("fig2_obstacle_potential", fig_obstacle_potential(level, dpi))
        for stem, title in SNAPSHOT_TITLES.items():
            m = moments[stem]
            emit(stem, fig_snapshot(rec, stem, m, title, dpi, cache), {
                k: v for k, v in m.items()})
        emit("fig7_battery", fig_battery(rec, dpi), {"charge_events": sum(e.kind == "charge" for e in rec.events)})
        if other is not None:
            sw, sm = (other, rec) if rec.mode == "sum" else (rec, other)
            emit("fig8_sum_vs_switch", fig_sum_vs_switch(sw, sm, dpi, cache),
                 {"switch_totals": sw.metrics.get("totals", {}), "sum_totals": sm.metrics.get("totals", {}),
                  "sum_traps": sum_traps(sw, sm), "title": sum_vs_switch_title(sw, sm)})
        dg, dc = stall_band(BAND_TABLE_RATIOS, 0.05, 0.0)
        emit("fig9_stall_band", fig_stall_band(level, dpi), {"table": [
            {"gamma_over_alpha": r, "d_goal": round(float(a), 2), "d_charger": round(float(b), 2)}
            for r, a, b in zip(BAND_TABLE_RATIOS, dg, dc)]})
        emit("contact_map", fig_contact_map(rec, dpi, cache), {"episodes": len(rec.contacts.get("x", ()))})
        q = queue_lengths(rec)
        emit("fig10_chargers", fig_chargers(rec, dpi), {
            "charges": sum(len(v) for v in charger_intervals(rec).values()),
            "max_queue": {c.id: int(q[:, k].max()) for k, c in enumerate(level.chargers)}})
    return manifest


__all__ = ["FIGURES", "Recording", "choose_moments", "write_all", "stall_band", "pixel_size", "sum_traps",
           "sum_vs_switch_title", "charger_intervals", "queue_lengths", "fig_chargers"]
