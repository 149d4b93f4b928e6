"""The field one robot sees, as a heatmap under the scene (``pfarena play --field-of ROBOT``).

Robot i sees ``U_i = s (O + W) + sum_t [k_t d_t^2 - w_t/(d_t^2 + eps^2)] + R_i`` (see
:mod:`pfarena.controller`; ``s`` the fade near the active target). Over a frame's pixel grid:

* ``O + W`` (obstacles and walls, for robot i's radius) never changes: computed once per view;
* the attractor terms are evaluated on the grid by broadcasting ``(H, 1) + (1, W)`` squared offsets;
* ``R_i``, the other robots' Gaussians, is separable, ``exp(-(dx^2 + dy^2)/s) = exp(-dx^2/s) exp(-dy^2/s)``,
  so the sum over M robots is one matrix product ``(H, M) @ (M, W)``: no loop over robots, and no
  cutoff (the simulator drops terms below ``cutoff_tolerance`` of the peak; the difference is at most
  that tolerance times the amplitude per robot).

Colours: the range is large (wells of ``-w/eps^2`` at the targets, quadratic bowls growing with the
squared distance, Gaussians of height A), so values go through a symmetric log,
``sign(v) log(1 + |v|/scale)``, and then are stretched between the 1st and 99th percentile of the
frame; everything outside is clipped. Low potential is pale, high is dark, like the obstacle layer.
"""

from __future__ import annotations

import numpy as np
from PIL import ImageDraw

from .. import field as F
from ..level import Level

#: Percentiles of the (symlog) values mapped to the ends of the colour scale.
LOW_PCT, HIGH_PCT = 1.0, 99.0
#: Iso-potential lines: this many equal steps of the colour scale (0: none).
CONTOURS = 24


def symlog(values: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """``sign(v) * log1p(|v| / scale)``: linear near 0, logarithmic for large ``|v|``."""
    v = np.asarray(values, dtype=np.float64)
    return np.sign(v) * np.log1p(np.abs(v) / scale)


def robust_unit(values: np.ndarray, scale: float = 1.0, lo_pct: float = LOW_PCT, hi_pct: float = HIGH_PCT):
    """Map values to ``[0, 1]``: symlog, then the ``lo_pct``..``hi_pct`` percentiles to 0..1, clipped."""
    s = symlog(values, scale)
    lo, hi = np.percentile(s, [lo_pct, hi_pct])
    if not hi > lo:
        return np.zeros_like(s)
    return np.clip((s - lo) / (hi - lo), 0.0, 1.0)


class FieldView:
    """The field of one robot over a :class:`~pfarena.render.frames.FrameRenderer`'s pixel grid.

    ``robot``: the robot's index in level order. Call :meth:`values` with the current positions
    and the robot's attractor terms, or :meth:`frame` to get a finished frame image.
    """

    def __init__(self, renderer, robot: int):
        level: Level = renderer.level
        if not 0 <= robot < len(level.robots):
            raise IndexError(f"robot index {robot} out of range 0..{len(level.robots) - 1}")
        self.renderer = renderer
        self.level = level
        self.robot = robot
        self.robot_id = level.robots[robot].id
        fp = level.field
        pts = renderer.pixel_centres()
        h, w = renderer.world_h, renderer.width
        self.shape = (h, w)
        self.xs = pts[:w, 0].copy()  # (W,) world x of each pixel column
        self.ys = pts[::w, 1].copy()  # (H,) world y of each pixel row (top row first)
        # The static layer: obstacles and walls as this robot (its radius) feels them, once.
        self.static = F.level_static_potential(level, pts, level.robots[robot].radius).reshape(h, w)
        self.zone = fp.target_zone
        self.eps2 = fp.epsilon**2
        self.rob_amp = fp.robot_amplitude_factor * fp.obstacle_amplitude
        self.rob_denom = fp.robot_sigma_factor * fp.obstacle_sigma**2
        # Colour scale: about the size of one obstacle's peak, so the Gaussians stay distinct.
        self.scale = max(fp.well_strength / max(self.eps2, 1e-12) * 0.25, 1e-6)

    def values(self, positions: np.ndarray, att_pos, att_k, att_w) -> np.ndarray:
        """U_i over the pixel grid, ``(H, W)``.

        ``positions`` (N, 2): every robot (robot i's own row is skipped). ``att_pos`` (T, 2),
        ``att_k`` (T,), ``att_w`` (T,): robot i's attractor terms (positions, strengths, wells).
        """
        xs, ys = self.xs, self.ys
        ap = np.asarray(att_pos, dtype=np.float64).reshape(-1, 2)
        if self.zone > 0 and len(ap):  # the static part fades near the active target
            d2 = (ys - ap[0, 1])[:, None] ** 2 + ((xs - ap[0, 0]) ** 2)[None, :]
            pot = self.static * np.minimum(1.0, d2 / (self.zone * self.zone))
        else:
            pot = self.static.copy()
        for (ax, ay), k, w in zip(ap, np.ravel(att_k), np.ravel(att_w)):
            d2 = (ys - ay)[:, None] ** 2 + ((xs - ax) ** 2)[None, :]
            pot += k * d2 - w / (d2 + self.eps2)
        others = np.delete(np.asarray(positions, dtype=np.float64).reshape(-1, 2), self.robot, axis=0)
        if len(others) and self.rob_amp != 0.0:
            gx = np.exp(-((xs[None, :] - others[:, :1]) ** 2) / self.rob_denom)  # (M, W)
            gy = np.exp(-((ys[None, :] - others[:, 1:]) ** 2) / self.rob_denom)  # (M, H)
            pot += self.rob_amp * (gy.T @ gx)
        return pot

    def base(self, values: np.ndarray):
        """A frame base (palette image) with ``values`` (H, W) as the heatmap under the markers,
        with iso-potential lines (``CONTOURS`` equal steps of the colour scale) drawn dark."""
        t = robust_unit(values, self.scale)
        if CONTOURS:
            band = np.minimum((t * CONTOURS).astype(np.int16), CONTOURS - 1)
            edge = np.zeros(band.shape, dtype=bool)
            edge[:, 1:] |= band[:, 1:] != band[:, :-1]
            edge[1:, :] |= band[1:, :] != band[:-1, :]
            t = np.where(edge, np.minimum(t + 0.35, 1.0), t)
        # heatmap_image applies a square root to its normalised input; square first so the colour
        # position is exactly t.
        return self.renderer.heatmap_image((t * t).ravel(), 0.0, 1.0,
                                           caption=("low", "high", f"field of {self.robot_id}"))

    def frame(self, snap, att_pos, att_k, att_w):
        """The full frame for ``snap``: robot i's field under the scene, robot i ringed, a HUD label."""
        r = self.renderer
        img = r.render(snap, base=self.base(self.values(snap.positions, att_pos, att_k, att_w)))
        d = ImageDraw.Draw(img)
        (x, y), = r.to_px(snap.positions[self.robot:self.robot + 1])
        rad = r.radii[self.robot] + 4
        d.ellipse([x - rad, y - rad, x + rad, y + rad], outline=r.c["INK"], width=2)
        d.ellipse([x - rad - 2, y - rad - 2, x + rad + 2, y + rad + 2], outline=r.c["PAPER"], width=1)
        label = f"field of {self.robot_id}"
        tw = d.textlength(label, font=r.font)
        d.rectangle([r.width - tw - 10, 0, r.width, 15], fill=r.c["HUD_BG"])
        d.text((r.width - tw - 5, 3), label, fill=r.c["INK"], font=r.font)
        return img
