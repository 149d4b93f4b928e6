"""The editor's preview: run the level with the renderer of ``pfarena play`` and play the frames as an
animation inside the editor window, over the scene.

:func:`write_preview` writes the frames (the same files ``pfarena play --frames`` would write);
:class:`PreviewPlayer` loads them and steps through them on the canvas's timer until it is stopped.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

#: Preview frames kept in memory at most (a longer run shows every k-th frame).
MAX_FRAMES = 400
#: Frames per second of the in-window animation.
FPS = 10.0


def write_preview(level, out_dir: str | os.PathLike, steps: int, every: int | None = None,
                  scale: float | None = None) -> int:
    """Run ``steps`` control steps of a valid Level and write ``frame_00000.png``, ... into
    ``out_dir`` exactly as ``pfarena play --frames`` does (same renderer and frame schedule: the
    state at steps 0, K, 2K, ... below ``steps``, and the final state). Atomic: the directory
    appears, or is replaced, only when every frame was written. ``scale`` (pixels per world unit)
    defaults to ~600 px wide. Returns the number of frames."""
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
        save_png(renderer.render(snap), Path(tmp) / f"frame_{n:05d}.png")
        n += 1
    return n


def load_frames(out_dir: str | os.PathLike, n: int, limit: int = MAX_FRAMES) -> tuple[list[np.ndarray], list[int]]:
    """RGB arrays of the preview frames (every k-th when there are more than ``limit``; the last is
    always kept) and their indices."""
    from PIL import Image

    stride = max(1, -(-n // limit))
    idx = list(range(0, n, stride))
    if idx[-1] != n - 1:
        idx.append(n - 1)
    frames = []
    for k in idx:
        with Image.open(Path(out_dir) / f"frame_{k:05d}.png") as im:
            frames.append(np.asarray(im.convert("RGB")))
    return frames, idx


class PreviewPlayer:
    """An axes over the editor's scene that plays preview frames in a loop on the canvas timer.

    ``start(frames, steps)`` shows the first frame and starts the timer; :meth:`tick` advances
    one frame (the timer calls it; tests may call it directly); :meth:`stop` hides it again.
    """

    def __init__(self, fig, scene_ax, fps: float = FPS):
        self.fig = fig
        self.scene_ax = scene_ax
        self.ax = fig.add_axes(scene_ax.get_position().bounds, zorder=20)
        self.ax.set_axis_off()
        self.ax.set_visible(False)
        self.image = None
        self.label = self.ax.text(0.01, 0.01, "", transform=self.ax.transAxes, va="bottom", ha="left", fontsize=9,
                                  bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="#888", alpha=0.9))
        self.frames: list[np.ndarray] = []
        self.steps: list[int] = []
        self.k = 0
        self.timer = fig.canvas.new_timer(interval=round(1000.0 / fps))
        self.timer.add_callback(self.tick)

    @property
    def playing(self) -> bool:
        return self.ax.get_visible()

    def start(self, frames: list[np.ndarray], steps: list[int]) -> None:
        self.frames, self.steps, self.k = frames, steps, 0
        self.ax.set_position(self.scene_ax.get_position().bounds)
        if self.image is None:
            self.image = self.ax.imshow(frames[0], interpolation="nearest")
        else:
            self.image.set_data(frames[0])
            self.image.set_extent((-0.5, frames[0].shape[1] - 0.5, frames[0].shape[0] - 0.5, -0.5))
        self.ax.set_xlim(-0.5, frames[0].shape[1] - 0.5)
        self.ax.set_ylim(frames[0].shape[0] - 0.5, -0.5)
        self.ax.set_visible(True)
        self._label()
        self.timer.start()

    def _label(self) -> None:
        self.label.set_text(f"preview  step {self.steps[self.k]}  ({self.k + 1}/{len(self.frames)})   "
                            "click, p or Esc: back to editing")

    def tick(self) -> None:
        if not self.playing or not self.frames:
            return
        self.k = (self.k + 1) % len(self.frames)
        self.image.set_data(self.frames[self.k])
        self._label()
        self.fig.canvas.draw_idle()

    def stop(self) -> None:
        self.timer.stop()
        self.ax.set_visible(False)
        self.frames = []
