"""``pfarena play LEVEL --frames DIR``: run a level and write PNG frames, metrics, a trace, a GIF.

Frames are taken of the state at steps 0, K, 2K, ... below N and of the final state at step N
(``--every K``, ``--steps N``), so there are ``ceil(N / K) + 1`` of them, named ``frame_00000.png``, ``frame_00001.png``, ... Every output
is built under a temporary name and moved into place only when the whole run succeeded.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
from pathlib import Path

from .common import (
    UsageError,
    add_controller_args,
    add_run_args,
    apply_sets,
    check_extension,
    controller_factory,
    import_held,
    load,
    nonneg_int,
    positive_int,
    progress,
)


def register(sub) -> None:
    p = sub.add_parser("play", help="run a level and write PNG frames (and metrics, trace, GIF)",
                       description="Run a level and write a PNG frame sequence.")
    p.add_argument("level", help="level JSON file, e.g. levels/paper.json")
    p.add_argument("--frames", metavar="DIR", help="write frame_00000.png, ... into DIR")
    p.add_argument("--every", metavar="K", type=positive_int, help="one frame every K control steps "
                   "(default: the level's run.frame_every)")
    add_run_args(p)
    add_controller_args(p)
    p.add_argument("--metrics", metavar="FILE", help="write run metrics as JSON")
    p.add_argument("--trace", metavar="FILE", help="write a CSV row per robot per control step")
    p.add_argument("--contacts", metavar="FILE", help="write a CSV row per contact episode (kind, a, b, begin_step, "
                   "end_step, duration_s, x, y, impact_speed, peak_penetration, impulse)")
    p.add_argument("--gif", metavar="FILE", help="write an animated GIF of the frames")
    p.add_argument("--scale", metavar="PX_PER_UNIT", type=float, default=40.0,
                   help="pixels per world unit (default 40: 800 px for a 20-unit world)")
    p.add_argument("--apng", metavar="FILE", help="write an animated PNG of the frames")
    p.add_argument("--mp4", metavar="FILE", help="write an H.264 MP4 of the frames (needs pip install 'pfarena[video]')")
    p.add_argument("--field-of", metavar="ROBOT", help="draw the full field robot ROBOT (an id) sees under the scene, "
                   "updated every frame")
    p.add_argument("--show", action="store_true", help="play the run live in a window (space pauses); "
                   "not combined with file outputs")
    p.add_argument("--trail", metavar="N", type=nonneg_int, default=40,
                   help="each robot's trail spans its last N control steps (default 40; 0: no trail)")
    p.add_argument("--legend", action="store_true",
                   help="add a strip under each frame: scale bar, colour bar of the heatmap, key to the markers")
    p.add_argument("--fps", type=float, default=20.0, help="frame rate of GIF/APNG/MP4 and of --show (default 20)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty DIR / existing files")
    p.add_argument("--progress", action=__import__("argparse").BooleanOptionalAction, default=None,
                   help="progress bar (default: on when stderr is a terminal)")
    p.set_defaults(func=run)


TRACE_COLUMNS = ("step", "time", "robot", "x", "y", "vx", "vy", "battery", "target", "mode")
#: ``--contacts``: one row per episode. ``a`` is a robot id, ``b`` a robot or obstacle id or a wall
#: (``wall-left``, ...); ``end_step`` is empty for an episode still touching when the run ended
#: (its ``duration_s`` then runs to the end); ``x, y`` where it began.
CONTACT_COLUMNS = ("kind", "a", "b", "begin_step", "end_step", "duration_s", "x", "y", "impact_speed",
                   "peak_penetration", "impulse")


#: The file name endings each file output accepts (a GIF is refused as ``x.png``: exit 2).
EXTENSIONS = {"metrics": (".json",), "trace": (".csv",), "contacts": (".csv",), "gif": (".gif",),
              "apng": (".png", ".apng"), "mp4": (".mp4",)}
_FORMAT_NAMES = {"metrics": "JSON", "trace": "CSV", "contacts": "CSV", "gif": "GIF", "apng": "animated PNG",
                 "mp4": "MP4"}


def _check_file_target(path: str | None, overwrite: bool) -> None:
    if path and os.path.lexists(path) and not overwrite:  # lexists: never raises, sees dangling links
        raise UsageError(f"{path}: exists (pass --overwrite to replace it)")


def run(args) -> int:
    from ..output import Outputs

    level = apply_sets(load(args.level), args.sets)
    steps = args.steps or level.run.steps
    every = args.every or level.run.frame_every
    if not (args.scale > 0 and args.scale <= 200):
        raise UsageError(f"--scale: must be in (0, 200], got {args.scale:g}")
    if not (0 < args.fps <= 100):
        raise UsageError(f"--fps: must be in (0, 100], got {args.fps:g}")
    for f in (args.metrics, args.trace, args.contacts, args.gif, args.apng, args.mp4):
        _check_file_target(f, args.overwrite)
    factory = controller_factory(args)
    controller = factory(level) if factory else None  # a bad --controller fails before any output
    view_of = _robot_index(level, args.field_of) if args.field_of else None
    if args.show:
        given = [flag for flag, v in (("--frames", args.frames), ("--gif", args.gif), ("--apng", args.apng),
                                      ("--mp4", args.mp4), ("--trace", args.trace), ("--metrics", args.metrics),
                                      ("--contacts", args.contacts)) if v]
        if given:
            raise UsageError(f"--show plays the run live and writes nothing; drop {', '.join(given)} "
                             "(or run once more without --show)")
        return _run_show(args, level, steps, every, view_of, controller)
    if view_of is not None and not (args.frames or args.gif or args.apng or args.mp4):
        raise UsageError("--field-of draws into frames: add --frames, --gif, --apng, --mp4 or --show")
    if args.mp4:
        from ..render.video import require_ffmpeg

        require_ffmpeg()  # before the run: a missing extra fails fast with the install hint

    from ..render.frames import FrameRenderer, save_png
    from ..sim import MODES, Simulation

    animations = bool(args.gif or args.apng or args.mp4)
    want_frames = bool(args.frames or animations)

    with contextlib.ExitStack() as stack:
        # All outputs are declared (and their paths checked) here, before the run; they are moved
        # into place together, metrics last, only if everything succeeded (pfarena.output.Outputs).
        outs = stack.enter_context(Outputs(overwrite=args.overwrite))
        outs.protect(args.level)
        frames_dir = None
        if args.frames:
            frames_dir = outs.dir(args.frames, overwrite=args.overwrite)
        elif animations:
            import tempfile

            frames_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="pfarena-frames-")))
        gif_out = outs.file(args.gif, "wb") if args.gif else None
        apng_out = outs.file(args.apng, "wb") if args.apng else None
        mp4_out = outs.file(args.mp4, "wb") if args.mp4 else None
        trace = None
        if args.trace:
            fh = stack.enter_context(outs.file(args.trace, "w", newline=""))
            trace = csv.writer(fh)
            trace.writerow(TRACE_COLUMNS)
        contacts_out = outs.file(args.contacts, "w", newline="") if args.contacts else None
        metrics_out = outs.file(args.metrics, "w") if args.metrics else None
        # a path that cannot be used at all is named first (above); then one whose name says the
        # wrong format, e.g. --gif x.png: refused, exit 2, nothing is written
        for name, endings in EXTENSIONS.items():
            if getattr(args, name):
                check_extension(f"--{name}", getattr(args, name), endings, _FORMAT_NAMES[name])
        # the heavy set-up comes after every output path was checked, so a bad path fails fast;
        # matplotlib (the frames' palette) is imported with signals held (import_held)
        if want_frames:
            import_held("matplotlib")
        renderer = FrameRenderer(level, scale=args.scale, trail=args.trail, legend=args.legend) if want_frames else None
        sim = Simulation(level, seed=args.seed, controller=controller, brake=args.brake)
        view = None
        if renderer and view_of is not None:
            from ..render.fieldview import FieldView

            view = FieldView(renderer, view_of)
        bar = stack.enter_context(progress(steps, "play", args.progress))
        from ..textsafe import csv_text  # ids are text cells: never a spreadsheet formula

        ids, pids = [csv_text(i) for i in sim.robot_ids], [csv_text(p) for p in sim.place_ids]
        n_frames = 0
        writer = stack.enter_context(_FrameWriter()) if want_frames else None

        def frame(snap):
            nonlocal n_frames
            img = view.frame(snap, *sim.attractor_terms(view_of)) if view else renderer.render(snap)
            writer.submit(save_png, img, frames_dir / f"frame_{n_frames:05d}.png")
            n_frames += 1

        snap = sim.snapshot()
        if renderer:
            renderer.observe(snap)
        for k in range(steps):
            if renderer and k % every == 0:
                frame(snap)
            snap = sim.step()
            if renderer:
                renderer.observe(snap)
            if trace:
                _trace_rows(trace, snap, ids, pids, MODES)
            bar.update(1)
        if renderer:
            frame(snap)  # the final state, step N (pfarena.render.frames.frame_steps)
        if writer:
            writer.drain()
        metrics = sim.metrics()
        metrics["frames"] = n_frames
        metrics["every"] = every
        metrics["seed"] = sim.seed
        metrics["level"] = level.name
        if args.controller:
            metrics["controller"] = args.controller
        if args.gif:
            with gif_out as fh:
                _write_gif(fh, frames_dir, n_frames, args.fps)
        if args.apng:
            from ..render.video import write_apng

            with apng_out as fh:
                write_apng(fh, _read_frames(frames_dir, n_frames), args.fps)
        if args.mp4:
            _write_mp4(mp4_out, frames_dir, n_frames, args.fps)
        if args.contacts:
            with contacts_out as fh:
                write_contacts(fh, sim)
        if args.metrics:
            with metrics_out as fh:
                json.dump(metrics, fh, indent=2, allow_nan=False)
                fh.write("\n")
    t = metrics["totals"]
    where = f" to {args.frames}" if args.frames else ""
    print(f"{level.name}: {steps} steps, {n_frames} frame{'' if n_frames == 1 else 's'}{where}; trips {t['trips']}, charges {t['charges']}, "
          f"depleted {t['depleted']}, contacts {t['contacts']}, min battery {t['min_battery']:.1f}%")
    shown = f"{n_frames} frames, steps {', '.join(map(str, _shown_steps(steps, every)))}"
    for label, path in (("frames", args.frames), ("gif", args.gif), ("apng", args.apng), ("mp4", args.mp4)):
        if path:
            print(f"  {label}: {path}{'/' if label == 'frames' and not str(path).endswith('/') else ''} ({shown}"
                  f"{'' if label == 'frames' else f', {args.fps:g} fps'})")
    for label, path in (("trace", args.trace), ("metrics", args.metrics)):
        if path:
            print(f"  {label}: {path}")
    if args.contacts:
        n_ep = sim.contacts.count
        print(f"  contacts: {args.contacts} ({n_ep} episode{'' if n_ep == 1 else 's'})")
    return 0


def _shown_steps(steps: int, every: int) -> list:
    from ..render.frames import frame_steps

    s = frame_steps(steps, every)
    return s if len(s) <= 4 else [s[0], s[1], "...", s[-1]]


def _robot_index(level, robot_id: str) -> int:
    ids = [r.id for r in level.robots]
    if robot_id in ids:
        return ids.index(robot_id)
    import difflib

    close = difflib.get_close_matches(robot_id, ids, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else f" (robots: {', '.join(ids[:8])}{', ...' if len(ids) > 8 else ''})"
    raise UsageError(f"--field-of: no robot {robot_id!r} in {level.name}{hint}")


def _read_frames(frames_dir: Path, n: int):
    from PIL import Image

    for k in range(n):
        with Image.open(frames_dir / f"frame_{k:05d}.png") as im:
            im.load()
            yield im


def _write_mp4(out, frames_dir: Path, n: int, fps: float) -> None:
    """Encode to a scratch file (ffmpeg needs a seekable path), then copy into the atomic output."""
    import shutil
    import tempfile

    from ..render.video import write_mp4

    with tempfile.TemporaryDirectory(prefix="pfarena-mp4-") as tmp:
        scratch = Path(tmp) / "video.mp4"
        write_mp4(scratch, _read_frames(frames_dir, n), fps)
        with out as fh, open(scratch, "rb") as src:
            shutil.copyfileobj(src, fh)


def _run_show(args, level, steps: int, every: int, view_of: int | None, controller=None) -> int:
    """``--show``: step the run on the window's timer, one frame per ``every`` steps."""
    from ..render.frames import FrameRenderer
    from ..render.live import LiveWindow, interactive_backend
    from ..sim import Simulation

    if interactive_backend() is None and SHOW is None:
        import matplotlib

        raise RuntimeError(f"--show needs a window, but matplotlib's backend is {matplotlib.get_backend()!r} "
                           "(no display?); use --gif/--apng/--mp4 instead")
    renderer = FrameRenderer(level, scale=args.scale, trail=args.trail, legend=args.legend)
    sim = Simulation(level, seed=args.seed, controller=controller, brake=args.brake)
    view = None
    if view_of is not None:
        from ..render.fieldview import FieldView

        view = FieldView(renderer, view_of)

    def draw(snap):
        return view.frame(snap, *sim.attractor_terms(view_of)) if view else renderer.render(snap)

    snap = sim.snapshot()
    renderer.observe(snap)

    def advance():
        nonlocal snap
        if sim.step_count >= steps:
            return None
        for _ in range(min(every, steps - sim.step_count)):
            snap = sim.step()
            renderer.observe(snap)
        return draw(snap)

    win = LiveWindow(advance, draw(snap), title=f"pfarena: {level.name}", interval_ms=1000.0 / args.fps)
    win.run(SHOW)
    t = sim.metrics()["totals"]
    print(f"{level.name}: {sim.step_count} of {steps} steps shown live; trips {t['trips']}, charges {t['charges']}, "
          f"depleted {t['depleted']}, contacts {t['contacts']}, min battery {t['min_battery']:.1f}%")
    return 0


#: Replaces the blocking ``plt.show()`` of --show when set: called with the LiveWindow (tests set it
#: to drive the window headless).
SHOW = None


def _trace_rows(trace, snap, ids, pids, modes) -> None:
    pos, vel, bat = snap.positions, snap.velocities, snap.batteries
    tgt, mode = snap.targets, snap.modes
    step, time = snap.step, round(snap.time, 9)
    trace.writerows(
        (step, time, ids[i], repr(float(pos[i, 0])), repr(float(pos[i, 1])), repr(float(vel[i, 0])),
         repr(float(vel[i, 1])), repr(float(bat[i])), pids[tgt[i]] if tgt[i] >= 0 else "", modes[mode[i]])
        for i in range(len(ids)))


def write_contacts(fh, sim) -> int:
    """Write ``sim``'s contact episodes as CSV (CONTACT_COLUMNS) to the text file ``fh``; returns
    the number of rows. Columns are read from the contact book in bulk."""
    import numpy as np

    from ..contacts import KINDS
    from ..textsafe import csv_text

    book = sim.contacts
    rows = np.arange(book.count)
    kinds = [KINDS[k] for k in book.column("kind").tolist()]
    robot_ids = [csv_text(i) for i in sim.robot_ids]
    others = [csv_text(o) for o in book.other_ids(rows, sim.robot_ids, [o.id for o in sim.level.obstacles])]
    end = book.column("end_step")
    w = csv.writer(fh)
    w.writerow(CONTACT_COLUMNS)
    floats = [book.column(c).tolist() for c in ("duration", "x", "y", "impact_speed", "peak_penetration", "impulse")]
    w.writerows((k, robot_ids[a], b, s, "" if e < 0 else e, *map(repr, vals))
                for k, a, b, s, e, *vals in zip(kinds, book.column("a").tolist(), others,
                                                book.column("begin_step").tolist(), end.tolist(), *floats))
    return book.count


def _write_gif(fh, frames_dir: Path, n: int, fps: float) -> None:
    from PIL import Image

    if n == 0:
        raise RuntimeError("no frames to put in the GIF")

    def frames():
        for k in range(1, n):
            with Image.open(frames_dir / f"frame_{k:05d}.png") as im:
                im.load()
                yield im

    first = Image.open(frames_dir / "frame_00000.png")
    first.load()
    first.save(fh, format="GIF", save_all=True, append_images=frames(), duration=round(1000 / fps), loop=0)


class _FrameWriter:
    """Encodes PNGs on a small thread pool (zlib releases the GIL), bounded so memory stays flat."""

    def __init__(self, workers: int = 2, depth: int = 8):
        from concurrent.futures import ThreadPoolExecutor

        from ..output import signals_deferred

        self.held = signals_deferred
        self.pool = ThreadPoolExecutor(max_workers=workers)
        self.pending = []
        self.depth = depth

    def __enter__(self):
        return self

    def submit(self, fn, *a) -> None:
        """Queue ``fn(*a)``. Signals are held meanwhile: the pool may start a worker here, and a
        Terminated raised inside ``Thread.start`` (once the thread runs, before the pool records
        it) would leave a worker that the pool's shutdown does not wait for, still writing a frame
        while the temporary directory is removed."""
        with self.held():
            self.pending.append(self.pool.submit(fn, *a))
        if len(self.pending) > self.depth:
            self.pending.pop(0).result()

    def drain(self) -> None:
        while self.pending:
            self.pending.pop(0).result()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            for f in self.pending:
                f.cancel()
        self.pool.shutdown(wait=True)
        if exc_type is None:
            self.drain()
        return False
