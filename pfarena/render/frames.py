"""PNG frames with Pillow: a function of a snapshot, drawn over a cached static layer.

The static layer (heatmap of the obstacle potential, obstacles, home/goal/charger markers) is
computed once per renderer. Each frame copies it and draws trails, robots, battery bars and a
HUD line, and rings at contact points (a thick ring where a contact began since the previous
frame, a thin one where a pair still touches). Images are palette ("P") images: drawing and PNG encoding of one byte per pixel is
several times faster than RGB, and 200 heatmap shades are plenty.

Coordinates: a fixed viewport of the whole world, y up, ``scale`` pixels per world unit.

With ``legend=True`` (``pfarena play --legend``) a strip under the world holds a scale bar, a
colour bar of the heatmap (the obstacle potential from 0 to its peak A, or, under ``--field-of``,
the robot's field from low to high) and a key to every marker and ring. Trails are drawn with a
light halo so that they stay visible over any heatmap.
"""

from __future__ import annotations

import os
from collections import deque

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .. import field as F
from ..errors import InputError
from ..level import Level
from ..modes import CHARGING, DEPLETED, STALLED
from . import style

HEAT_LEVELS = 200
HUD_HEIGHT = 18
MAX_FRAME_PIXELS = 16_000_000
#: The world's shorter side must get at least this many pixels (smaller frames show nothing).
MIN_WORLD_PIXELS = 64
#: Robot ids are written next to the robots when there are at most this many (and room for them).
MAX_LABELLED_ROBOTS = 20
#: Height of one line of the legend strip, pixels.
LEGEND_LINE = 20
#: Scale bar lengths to choose from, world units.
SCALE_BARS = (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)


class FrameSizeError(InputError):
    """The requested frame would be larger than MAX_FRAME_PIXELS (bad input, exit 2: lower the scale)."""


def frame_size(level: Level, scale: float, extra_height: int = 0) -> tuple[int, int]:
    """Pixel size ``(width, height)`` of a frame of ``level`` at ``scale`` px/unit (HUD and
    ``extra_height`` rows of legend included); raises FrameSizeError over MAX_FRAME_PIXELS or
    under MIN_WORLD_PIXELS on the shorter side, before any pixel is allocated."""
    width = max(1, round(level.width * scale))
    world_h = max(1, round(level.height * scale))
    height = world_h + HUD_HEIGHT + extra_height
    short = min(level.width, level.height)
    if short * scale < MIN_WORLD_PIXELS:
        raise FrameSizeError(f"--scale {scale:g}: a {level.width:g} x {level.height:g} world would be "
                             f"{width}x{world_h} pixels; use --scale {MIN_WORLD_PIXELS / short:.3g} "
                             f"or more")
    if width * height > MAX_FRAME_PIXELS:
        raise FrameSizeError(f"--scale {scale:g}: a {level.width:g} x {level.height:g} world makes "
                             f"{width}x{height}-pixel frames, over the {MAX_FRAME_PIXELS:,}-pixel limit; lower --scale")
    return width, height


class _Palette:
    """A 256-entry palette: 0..HEAT_LEVELS-1 heatmap, then named colours."""

    def __init__(self, cmap_name: str):
        from matplotlib import colormaps  # lazily: only the palette needs it

        cmap = colormaps[cmap_name]
        lut = (np.asarray(cmap(np.linspace(0.0, 0.7, HEAT_LEVELS)))[:, :3] * 255).round().astype(np.uint8)
        self.colors: list[tuple[int, int, int]] = [tuple(int(v) for v in c) for c in lut]
        self.index: dict[tuple[int, int, int], int] = {}

    def __call__(self, rgb: tuple[int, int, int]) -> int:
        if rgb not in self.index:
            if len(self.colors) >= 256:
                raise ValueError("palette full")
            self.index[rgb] = len(self.colors)
            self.colors.append(rgb)
        return self.index[rgb]

    def flat(self) -> list[int]:
        out = [v for c in self.colors for v in c]
        return out + [0] * (768 - len(out))


class FrameRenderer:
    """Draws snapshots of one level.

    Feed every snapshot to :meth:`observe` (cheap: it keeps the last ``trail`` positions for the
    trails) and call :meth:`render` for the ones to draw.
    """

    def __init__(self, level: Level, scale: float = 40.0, trail: int = 40, field_layer: bool = True,
                 legend: bool = False):
        self.level = level
        self.scale = float(scale)
        self.legend = bool(legend)
        self.width = max(1, round(level.width * self.scale))
        try:
            self.font = ImageFont.load_default(size=13)
            self.small_font = ImageFont.load_default(size=10)
        except TypeError:  # Pillow without FreeType sizes
            self.font = self.small_font = ImageFont.load_default()
        self.legend_items = self._legend_layout() if self.legend else []
        self.legend_h = (max(it[3] for it in self.legend_items) + 1) * LEGEND_LINE + 4 if self.legend else 0
        self.width, self.height = frame_size(level, self.scale, self.legend_h)
        self.world_h = self.height - HUD_HEIGHT - self.legend_h
        #: (low label, high label, title) of the heatmap's colour bar in the legend
        self.heat_caption = ("0", f"{level.field.obstacle_amplitude:g}", "obstacle potential")
        self.pal = _Palette(style.HEATMAP_CMAP)
        self.n = len(level.robots)
        # Cycle robot colours; fixed colours are allocated once so every frame shares one palette.
        self.robot_idx = [self.pal(style.robot_color(i)) for i in range(min(self.n, len(style.ROBOT_COLORS)))]
        c = {name: self.pal(getattr(style, name)) for name in (
            "OBSTACLE", "OBSTACLE_EDGE", "HOME", "GOAL", "CHARGER", "INK", "PAPER", "HUD_BG", "BATTERY_OK",
            "BATTERY_LOW", "BATTERY_BAD", "STALLED_RING", "CHARGING_RING", "DEPLETED", "CONTACT_RING")}
        self.c = c
        self.labels = len(level.robots) <= MAX_LABELLED_ROBOTS and self.scale >= 15
        self.trail: deque[np.ndarray] = deque(maxlen=max(1, trail))
        self._flashes: list[np.ndarray] = []  # contact points begun since the last render, world units
        self._flash_count = 0
        self.radii = np.array([r.radius for r in level.robots]) * self.scale
        self.threshold = level.switch_threshold
        self.base = self._static_layer(field_layer)

    # -- coordinates -------------------------------------------------------------------------

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """World ``(K, 2)`` -> pixel ``(K, 2)`` (y flipped, HUD strip on top)."""
        xy = np.asarray(xy, dtype=np.float64)
        out = np.empty_like(xy)
        out[..., 0] = xy[..., 0] * self.scale
        out[..., 1] = HUD_HEIGHT + self.world_h - xy[..., 1] * self.scale
        return out

    def pixel_centres(self) -> np.ndarray:
        """World coordinates of every pixel of the world area, ``(H*W, 2)``, row-major from the top."""
        xs = (np.arange(self.width) + 0.5) / self.scale
        ys = self.level.height - (np.arange(self.world_h) + 0.5) / self.scale
        gx, gy = np.meshgrid(xs, ys)
        return np.column_stack([gx.ravel(), gy.ravel()])

    def heat_indices(self, values: np.ndarray, vmin: float | None = None, vmax: float | None = None) -> np.ndarray:
        """Map potential values ``(H*W,)`` to palette indices ``(H, W)`` (uint8), on a square-root
        scale so that the Gaussians' tails stay visible."""
        v = np.asarray(values, dtype=np.float64)
        lo = np.nanmin(v) if vmin is None else vmin
        hi = np.nanmax(v) if vmax is None else vmax
        t = np.sqrt(np.clip((v - lo) / (hi - lo), 0.0, 1.0)) if hi > lo else np.zeros_like(v)
        idx = np.clip((t * (HEAT_LEVELS - 1)).round(), 0, HEAT_LEVELS - 1).astype(np.uint8)
        return idx.reshape(self.world_h, self.width)

    # -- layers ------------------------------------------------------------------------------

    def _static_layer(self, field_layer: bool) -> Image.Image:
        lv, fp = self.level, self.level.field
        img = Image.new("P", (self.width, self.height), 0)
        img.putpalette(self.pal.flat())
        if field_layer and (lv.obstacles or fp.wall_factor > 0):
            pot = F.level_static_potential(lv, self.pixel_centres())
            heat = self.heat_indices(pot, 0.0, max(fp.obstacle_amplitude, 1e-12))
            img.paste(Image.fromarray(heat, "P"), (0, HUD_HEIGHT))
        self._draw_static(ImageDraw.Draw(img))
        return img

    # -- legend ------------------------------------------------------------------------------

    def scale_bar_units(self) -> float:
        """The scale bar's length in world units: the longest of SCALE_BARS within 1/4 of the width."""
        fits = [u for u in SCALE_BARS if u * self.scale <= self.width / 4]
        return fits[-1] if fits else SCALE_BARS[0]

    def _legend_layout(self) -> list[tuple[str, str, int, int]]:
        """``(kind, text, x, line)`` of each legend entry, flowed left to right over lines."""
        f = self.small_font
        u = self.scale_bar_units()
        self.bar_w = max(30, min(80, self.width // 4))
        longest = max((r.id for r in self.level.robots), key=len, default="")
        captions = (self._caption_text(("0", f"{self.level.field.obstacle_amplitude:g}", "obstacle potential")),
                    self._caption_text(("low", "high", f"field of {longest}")))
        entries = [("scale", f"{u:g} units", round(u * self.scale) + 8 + f.getlength(f"{u:g} units")),
                   ("colorbar", "", 0.0), ("robot", "robot", 0.0), ("home", "home", 0.0), ("goal", "goal", 0.0),
                   ("charger", "charger", 0.0), ("obstacle", "obstacle", 0.0), ("charging", "charging", 0.0),
                   ("stalled", "stalled", 0.0), ("depleted", "battery flat", 0.0), ("contact", "contact", 0.0)]
        out, x, line = [], 6, 0
        for kind, text, w in entries:
            if kind == "colorbar":
                w = self.bar_w + 6 + max(f.getlength(t) for t in captions)
            elif kind != "scale":
                w = 18 + f.getlength(text)
            if x + w > self.width - 4 and x > 6:
                x, line = 6, line + 1
            out.append((kind, text, x, line))
            x += round(w) + 18
        return out

    @staticmethod
    def _caption_text(caption) -> str:
        lo, hi, title = caption
        return f"{title} {lo}..{hi}"

    def _draw_legend(self, d: ImageDraw.ImageDraw) -> None:
        c, f = self.c, self.small_font
        top = self.height - self.legend_h
        d.rectangle([0, top, self.width, self.height], fill=c["HUD_BG"])
        d.line([0, top, self.width, top], fill=c["INK"])
        for kind, text, x, line in self.legend_items:
            y = top + 4 + line * LEGEND_LINE + LEGEND_LINE // 2 - 2  # the line's middle
            if kind == "scale":
                n = round(self.scale_bar_units() * self.scale)
                d.rectangle([x, y - 2, x + n, y + 1], fill=c["INK"])
                d.line([x, y - 5, x, y + 4], fill=c["INK"])
                d.line([x + n, y - 5, x + n, y + 4], fill=c["INK"])
                d.text((x + n + 6, y - 6), text, fill=c["INK"], font=f)
            elif kind == "colorbar":
                bw = self.bar_w
                for k in range(bw):
                    d.line([x + k, y - 5, x + k, y + 4], fill=round(k * (HEAT_LEVELS - 1) / (bw - 1)))
                d.rectangle([x, y - 5, x + bw - 1, y + 4], outline=c["INK"])
                d.text((x + bw + 6, y - 6), self._caption_text(self.heat_caption), fill=c["INK"], font=f)
            else:
                m = 6
                if kind == "robot":
                    d.ellipse([x, y - m, x + 2 * m, y + m], fill=self.robot_idx[0], outline=c["INK"])
                elif kind == "home":
                    d.rectangle([x, y - m, x + 2 * m, y + m], outline=c["HOME"], width=2)
                elif kind == "goal":
                    pts = [(x + m + (m * 1.3 if k % 2 == 0 else m * 0.55) * np.cos(np.pi / 2 + k * np.pi / 5),
                            y - (m * 1.3 if k % 2 == 0 else m * 0.55) * np.sin(np.pi / 2 + k * np.pi / 5))
                           for k in range(10)]
                    d.polygon(pts, fill=c["GOAL"], outline=c["INK"])
                elif kind == "charger":
                    d.rectangle([x, y - m * 0.7, x + 2 * m, y + m * 0.7], fill=c["CHARGER"], outline=c["INK"])
                elif kind == "obstacle":
                    d.ellipse([x, y - m, x + 2 * m, y + m], fill=c["OBSTACLE"], outline=c["OBSTACLE_EDGE"])
                elif kind in ("charging", "stalled"):
                    ring = c["CHARGING_RING"] if kind == "charging" else c["STALLED_RING"]
                    d.ellipse([x, y - m, x + 2 * m, y + m], fill=self.robot_idx[0], outline=ring, width=2)
                elif kind == "depleted":
                    d.ellipse([x, y - m, x + 2 * m, y + m], fill=c["DEPLETED"], outline=c["INK"])
                elif kind == "contact":
                    d.ellipse([x, y - m, x + 2 * m, y + m], outline=c["CONTACT_RING"], width=3)
                d.text((x + 2 * m + 5, y - 6), text, fill=c["INK"], font=f)

    def _draw_static(self, d: ImageDraw.ImageDraw) -> None:
        lv, s, c = self.level, self.scale, self.c
        d.rectangle([0, 0, self.width, HUD_HEIGHT - 1], fill=c["HUD_BG"])
        if self.legend:
            self._draw_legend(d)
        for o in lv.obstacles:
            if o.shape == "polygon":
                d.polygon([tuple(q) for q in self.to_px(o.points)], fill=c["OBSTACLE"], outline=c["OBSTACLE_EDGE"])
                continue
            if o.shape == "segment":
                pts = [tuple(q) for q in self.to_px(o.points)]
                w = max(1, int(round(o.thickness * s)))
                d.line(pts, fill=c["OBSTACLE"], width=w, joint="curve")
                rr = 0.5 * o.thickness * s
                for px, py in (pts[0], pts[-1]):  # round caps, as the pymunk segments are
                    d.ellipse([px - rr, py - rr, px + rr, py + rr], fill=c["OBSTACLE"])
                continue
            (px, py), = self.to_px([[o.x, o.y]])
            r = o.radius * s
            d.ellipse([px - r, py - r, px + r, py + r], fill=c["OBSTACLE"], outline=c["OBSTACLE_EDGE"])
        m = max(4.0, 0.35 * s)
        for p in lv.homes:
            (px, py), = self.to_px([[p.x, p.y]])
            d.rectangle([px - m, py - m, px + m, py + m], outline=c["HOME"], width=max(2, int(m / 3)))
        for p in lv.goals:
            (px, py), = self.to_px([[p.x, p.y]])
            pts = []
            for k in range(10):
                ang = np.pi / 2 + k * np.pi / 5
                rr = m * 1.3 if k % 2 == 0 else m * 0.55
                pts.append((px + rr * np.cos(ang), py - rr * np.sin(ang)))
            d.polygon(pts, fill=c["GOAL"], outline=c["INK"])
        for p in lv.chargers:
            (px, py), = self.to_px([[p.x, p.y]])
            d.rectangle([px - m, py - m * 0.7, px + m, py + m * 0.7], fill=c["CHARGER"], outline=c["INK"])
            d.line([px + m * 0.15, py - m * 0.55, px - m * 0.35, py + m * 0.05, px + m * 0.35, py - m * 0.05,
                    px - m * 0.15, py + m * 0.55], fill=c["INK"], width=2)

    def heatmap_image(self, values: np.ndarray, vmin=None, vmax=None, caption=None) -> Image.Image:
        """A full-frame base with ``values`` (H*W,) as the heatmap under the static markers;
        ``caption`` ``(low, high, title)`` labels the legend's colour bar (with ``legend``)."""
        img = Image.new("P", (self.width, self.height), 0)
        img.putpalette(self.pal.flat())
        img.paste(Image.fromarray(self.heat_indices(values, vmin, vmax), "P"), (0, HUD_HEIGHT))
        kept = self.heat_caption
        if caption is not None:
            self.heat_caption = caption
        try:
            self._draw_static(ImageDraw.Draw(img))
        finally:
            self.heat_caption = kept
        return img

    #: At most this many contact flashes are kept between two frames (a crowd's thousands of
    #: bounces would only paint the frame over).
    MAX_FLASHES = 20_000

    def observe(self, snap) -> None:
        """Record a snapshot's positions for the trails and its new contacts for the next frame's
        flashes (call for every step, in order)."""
        self.trail.append(self.to_px(snap.positions))
        new = getattr(snap, "contact_new", None)
        if new is not None and new.any() and self._flash_count < self.MAX_FLASHES:
            pts = snap.contact_points[new]
            self._flashes.append(pts)
            self._flash_count += len(pts)

    def _draw_contacts(self, d: ImageDraw.ImageDraw, snap) -> None:
        """A thick ring where a contact began since the last frame (a flash), a thin one where a
        pair touched during this step and had begun before."""
        pts = getattr(snap, "contact_points", None)
        flashes = self._flashes or ([pts[snap.contact_new]] if pts is not None and len(pts) else [])
        self._flashes, self._flash_count = [], 0
        r_robot = float(self.radii.max(initial=0.2 * self.scale))
        ring = self.c["CONTACT_RING"]
        if pts is not None and len(pts):
            old = pts[~snap.contact_new]
            r = max(3.0, 0.5 * r_robot)
            for x, y in self.to_px(old).tolist():
                d.ellipse([x - r, y - r, x + r, y + r], outline=ring, width=1)
        if flashes:
            r = max(5.0, 1.0 * r_robot)
            w = 2
            for x, y in self.to_px(np.concatenate(flashes)).tolist():
                d.ellipse([x - r, y - r, x + r, y + r], outline=ring, width=w)

    def render(self, snap, base: Image.Image | None = None) -> Image.Image:
        """Draw one snapshot (its trail comes from the snapshots passed to :meth:`observe`)."""
        img = (base or self.base).copy()
        d = ImageDraw.Draw(img)
        c = self.c
        px = self.to_px(snap.positions)
        ncol = len(self.robot_idx)
        if len(self.trail) > 1:
            # each robot's trail as one flat [x0, y0, x1, y1, ...] list, all built by one tolist()
            lines = np.stack(self.trail, axis=1).reshape(self.n, -1).tolist()
            paper = c["PAPER"]
            for xy in lines:  # a light halo first, so a trail stays visible over any heatmap
                d.line(xy, fill=paper, width=4)
            idx = self.robot_idx
            for i, xy in enumerate(lines):
                d.line(xy, fill=idx[i % ncol], width=2)
        bat = snap.batteries
        bw = max(8.0, 1.6 * float(self.radii.max(initial=0.2 * self.scale)))
        ring_of = {CHARGING: c["CHARGING_RING"], STALLED: c["STALLED_RING"]}
        ink, paper, depleted, thr = c["INK"], c["PAPER"], c["DEPLETED"], self.threshold
        ok, low, flat = c["BATTERY_OK"], c["BATTERY_LOW"], c["BATTERY_BAD"]
        half = bw / 2
        # Python floats and ints, one conversion per array: the same values, no numpy scalar per robot
        for i, ((x, y), r, mode, b) in enumerate(zip(px.tolist(), self.radii.tolist(), snap.modes.tolist(),
                                                     bat.tolist())):
            fill = depleted if mode == DEPLETED else self.robot_idx[i % ncol]
            d.ellipse([x - r, y - r, x + r, y + r], fill=fill, outline=ring_of.get(mode, ink),
                      width=2 if mode in (CHARGING, STALLED) else 1)
            # battery bar above the robot
            top = y - r - 6
            d.rectangle([x - half, top, x + half, top + 3], fill=paper, outline=ink)
            frac = max(0.0, min(1.0, b / 100.0))
            col = ok if b >= thr else (low if b > 10 else flat)
            if frac > 0:
                d.rectangle([x - half, top, x - half + bw * frac, top + 3], fill=col)
        self._draw_contacts(d, snap)
        if self.labels:
            for i in range(self.n):
                x, y = px[i]
                d.text((x + self.radii[i] + 2, y - 2), self.level.robots[i].id, fill=c["INK"], font=self.small_font)
        d.text((4, 3), self._hud(snap, bat), fill=c["INK"], font=self.font)
        return img

    def _hud(self, snap, bat) -> str:
        """One HUD line that fits the frame: step, time, then as many robots' batteries as fit,
        then ``(+k more, min b%)``; on narrow frames shorter forms, down to just the time."""
        fits = lambda text: self.font.getlength(text) <= self.width - 8  # noqa: E731
        head = f"step {snap.step}  t={snap.time:.1f}s"
        low = f"min {bat.min():.0f}%"
        parts: list[str] = []
        for k, r in enumerate(self.level.robots[:12]):
            rest = self.n - k - 1
            more = f"  (+{rest} more, {low})" if rest else ""
            if not fits("  ".join([head, *parts, f"{r.id} {bat[k]:.0f}%"]) + more):
                break
            parts.append(f"{r.id} {bat[k]:.0f}%")
        rest = self.n - len(parts)
        candidates = ["  ".join([head, *parts]) + (f"  (+{rest} more, {low})" if rest else ""),
                      f"{head}  {low}", head, f"t={snap.time:.1f}s"]
        return next((c for c in candidates if fits(c)), candidates[-1])


def frame_steps(steps: int, every: int) -> list[int]:
    """The control steps a run of ``steps`` steps draws with one frame every ``every``: the state
    at 0, K, 2K, ... and always the final state (step ``steps``), so ``ceil(N / K) + 1`` frames:

    >>> frame_steps(10, 10), frame_steps(25, 10)
    ([0, 10], [0, 10, 20, 25])
    """
    return [*range(0, steps, every), steps]


def save_png(img: Image.Image, path: str | os.PathLike) -> None:
    """Write a PNG (zlib level 6: frames of paper.json are ~60 KB instead of ~97 KB at level 1; play
    encodes on a thread pool, so this still runs at over 60 frames/s)."""
    img.save(path, format="PNG", compress_level=6)
