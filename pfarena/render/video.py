"""Animations from frame images: APNG (Pillow) and MP4 (imageio-ffmpeg, the optional ``video`` extra).

Frames are PIL images (the palette frames of :mod:`pfarena.render.frames`), all the same size.
Writers take an iterable, so frames can stream from disk without being held in memory.
"""

from __future__ import annotations

import os
from typing import Iterable

import numpy as np

VIDEO_EXTRA_HINT = "pip install 'pfarena[video]'"


class MissingExtra(RuntimeError):
    """An optional dependency is not installed; the message names the extra to install."""


def require_ffmpeg():
    """Return the ``imageio_ffmpeg`` module, or raise MissingExtra with a one-line install hint."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise MissingExtra(f"--mp4 needs imageio-ffmpeg, which is not installed: {VIDEO_EXTRA_HINT}") from None
    return imageio_ffmpeg


def write_apng(fh, frames: Iterable, fps: float) -> int:
    """Write an animated PNG (loops forever) to the binary file ``fh``; returns the frame count.

    Pillow reads ``append_images`` twice and keeps every frame while encoding, so the frames are
    held in memory here (about width*height bytes each for palette frames).
    """
    frames = list(frames)
    if not frames:
        raise RuntimeError("no frames to put in the APNG")
    frames[0].save(fh, format="PNG", save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0,
                   compress_level=6)
    return len(frames)


def write_mp4(path: str | os.PathLike, frames: Iterable, fps: float, quality: float = 7.0) -> int:
    """Encode frames as H.264 MP4 (yuv420p, so any player shows it) at ``path``; returns the count.

    Odd frame sizes are padded by one white pixel row/column (yuv420p needs even sizes).
    """
    ffmpeg = require_ffmpeg()
    writer = None
    count = 0
    try:
        for im in frames:
            rgb = np.asarray(im.convert("RGB"))
            h, w = rgb.shape[:2]
            if writer is None:
                size = (w + w % 2, h + h % 2)
                writer = ffmpeg.write_frames(os.fspath(path), size, fps=fps, codec="libx264", pix_fmt_in="rgb24",
                                             pix_fmt_out="yuv420p", quality=quality, macro_block_size=1,
                                             ffmpeg_log_level="error")
                writer.send(None)
            if w % 2 or h % 2:
                pad = np.full((h + h % 2, w + w % 2, 3), 255, dtype=np.uint8)
                pad[:h, :w] = rgb
                rgb = pad
            writer.send(np.ascontiguousarray(rgb))
            count += 1
    finally:
        if writer is not None:
            writer.close()
    if count == 0:
        raise RuntimeError("no frames to put in the MP4")
    return count
