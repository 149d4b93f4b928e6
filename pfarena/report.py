"""Recording runs for figures, and the run report (Markdown + self-contained HTML).

:func:`record_run` runs a level and copies its snapshots into a
:class:`~pfarena.render.figures.Recording`; :func:`make_figures` draws the figure set of
:mod:`pfarena.render.figures` (the run, plus the same scene in ``sum`` mode for fig. 8);
:func:`write_report` writes ``report.md``, ``report.html`` and the figure files into a directory.

Nothing here prints: progress goes through a caller-supplied callback.
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
from typing import Any, Callable

import numpy as np

from .level import PARAMS, SECTIONS, Level
from .render.figures import MODE_NAMES
from .textsafe import md_block, md_code, md_text

#: File name of the per-robot field frame that make_figures writes beside the figures.
FIELD_VIEW_FILE = "field_view.png"

#: A timeline longer than this is cut (the report says how many events were left out).
MAX_TIMELINE = 2000


def record_run(level: Level, steps: int | None = None, seed: int | None = None,
               on_step: Callable[[int], None] | None = None, controller: Callable | None = None):
    """Run ``level`` for ``steps`` control steps and return a Recording of every snapshot.

    Memory: ``(steps + 1) * N * 40`` bytes. ``on_step(1)`` is called after each step (progress).
    ``controller``: a function ``level -> controller`` (default: the field controller).
    """
    from .render.figures import Recording
    from .sim import Simulation

    sim = Simulation(level, seed=seed, controller=controller(level) if controller else None)
    steps = level.run.steps if steps is None else int(steps)
    n = sim.n
    pos = np.empty((steps + 1, n, 2))
    bat = np.empty((steps + 1, n))
    modes = np.empty((steps + 1, n), dtype=np.int8)
    targets = np.empty((steps + 1, n), dtype=np.int64)
    events: list = []
    snap = sim.snapshot()
    pos[0], bat[0], modes[0], targets[0] = snap.positions, snap.batteries, snap.modes, snap.targets
    for k in range(1, steps + 1):
        snap = sim.step()
        pos[k], bat[k], modes[k], targets[k] = snap.positions, snap.batteries, snap.modes, snap.targets
        events.extend(snap.events)
        if on_step:
            on_step(1)
    book = sim.contacts
    contacts = book.table()
    contacts["other"] = book.other_ids(np.arange(book.count), sim.robot_ids, [o.id for o in level.obstacles])
    return Recording(level=level, mode=level.controller.mode, seed=sim.seed, dt=sim.dt, robot_ids=sim.robot_ids,
                     place_ids=sim.place_ids, place_pos=sim.place_pos.copy(), positions=pos, batteries=bat,
                     modes=modes, targets=targets, events=events, metrics=sim.metrics(), contacts=contacts)


def field_view_moment(rec) -> dict:
    """Robot and step for the field-view frame: the first robot to charge, half-way between the
    step it turned for the charger and the step it arrived; without charges, the first robot at
    the middle of the run."""
    charges = [e for e in rec.events if e.kind == "charge"]
    if charges:
        e = charges[0]
        i = rec.robot_ids.index(e.robot)
        heading = np.flatnonzero(rec.modes[: e.step, i] != 2)
        start = int(heading[-1]) + 1 if len(heading) else 0
        step = (start + e.step) // 2
        return {"robot": e.robot, "step": step,
                "reason": f"{e.robot} heading for {e.other} (turned at step {start}, arrives at step {e.step})"}
    return {"robot": rec.robot_ids[0], "step": rec.steps // 2, "reason": "no robot charged; the middle of the run"}


#: The field-view frame is at most this many pixels on its long side (a huge world is drawn smaller).
FIELD_VIEW_MAX_SIDE = 1200


def field_view_scale(level: Level, scale: float = 30.0) -> float:
    """Pixels per world unit of the field-view frame: ``scale``, lowered so that the long side is
    at most FIELD_VIEW_MAX_SIDE pixels and raised so that the short side has the renderer's minimum."""
    from .render.frames import MIN_WORLD_PIXELS

    s = min(scale, FIELD_VIEW_MAX_SIDE / max(level.width, level.height))
    return max(s, MIN_WORLD_PIXELS / min(level.width, level.height))


def write_field_view(level: Level, rec, path: str | os.PathLike, scale: float = 30.0,
                     controller: Callable | None = None) -> dict:
    """Re-run the (deterministic) level to the chosen step and write the ``--field-of`` frame there,
    at :func:`field_view_scale` (these commands have no ``--scale``: the size is chosen here)."""
    from .errors import InputError
    from .render.fieldview import FieldView
    from .render.frames import FrameRenderer, FrameSizeError, save_png
    from .sim import Simulation

    m = field_view_moment(rec)
    try:
        renderer = FrameRenderer(level, scale=field_view_scale(level, scale))
    except FrameSizeError:
        raise InputError(f"world: a {level.width:g} x {level.height:g} world is too elongated to draw the "
                         "field-view frame of the figures (its short side would be too few pixels, or its "
                         "long side too many); make the world less elongated") from None
    sim = Simulation(level, seed=rec.seed, controller=controller(level) if controller else None)
    i = rec.robot_ids.index(m["robot"])
    view = FieldView(renderer, i)
    snap = sim.snapshot()
    renderer.observe(snap)
    for _ in range(m["step"]):
        snap = sim.step()
        renderer.observe(snap)
    save_png(view.frame(snap, *sim.attractor_terms(i)), path)
    m.update({"file": os.path.basename(os.fspath(path)), "width": renderer.width, "height": renderer.height,
              "mode": MODE_NAMES[int(snap.modes[i])]})
    return m


def sum_variant(level: Level) -> Level:
    """The same scene with the literal eq. 9 controller: ``controller.mode = "sum"`` and the paper's
    controller as printed (:data:`pfarena.level.PAPER_LITERAL`: no brake, no escape, ...)."""
    from .level import PAPER_LITERAL

    return level.with_overrides({**PAPER_LITERAL, "controller.mode": "sum"})


def switch_variant(level: Level) -> Level:
    return level.with_overrides({"controller.mode": "switch"})


def make_figures(level: Level, out_dir: str | os.PathLike, steps: int | None = None, seed: int | None = None,
                 dpi: float = 100, on_step=None, on_figure=None, compare: bool = True, controller=None):
    """Run ``level`` (and, with ``compare``, the other controller mode on the same scene), draw every
    figure into ``out_dir`` and write ``figures.json``. Returns ``(manifest, recording)``.

    Fig. 8 always puts the ``switch`` run left and the ``sum`` run right; the level's own mode is
    the run that figs. 3-7 show. ``controller`` (a function ``level -> controller``) drives that run
    instead of the field; the comparison run is then not made.
    """
    from .render import figures as FG

    rec = record_run(level, steps, seed, on_step, controller)
    other = None
    if compare and controller is None:
        if level.controller.mode == "sum":
            other = record_run(switch_variant(level), steps, seed, on_step)
        else:
            other = record_run(sum_variant(level), steps, seed, on_step)
    manifest = FG.write_all(rec, other, out_dir, dpi, on_figure=on_figure)
    manifest["figures"] = {k: manifest["figures"][k] for k in FG.FIGURES if k in manifest["figures"]}
    manifest["field_view"] = write_field_view(level, rec, os.path.join(os.fspath(out_dir), FIELD_VIEW_FILE),
                                              controller=controller)
    if on_figure:
        on_figure("field_view")
    manifest["metrics"] = rec.metrics
    with open(os.path.join(os.fspath(out_dir), "figures.json"), "w", encoding="utf-8") as fh:
        json.dump(manifest, fh, indent=2, allow_nan=False)
        fh.write("\n")
    return manifest, rec


# --------------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------------


def flatten_metrics(metrics: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """``[("totals.trips", 121), ("robots.r1.contacts.wall", 0), ...]`` in dict order."""
    out: list[tuple[str, Any]] = []
    for k, v in metrics.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.extend(flatten_metrics(v, key + "."))
        else:
            out.append((key, v))
    return out


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


ROBOT_COLUMNS = ("goal_arrivals", "home_arrivals", "trips", "charges", "min_battery", "final_battery", "depleted",
                 "depleted_at_step", "distance", "stalled_steps", "contacts.robot", "contacts.obstacle",
                 "contacts.wall", "contact_time", "downtime", "energy_per_trip")

#: Units shown in the per-robot table's header (``min_battery (%)``); columns not listed are counts.
ROBOT_UNITS = {"min_battery": "%", "final_battery": "%", "distance": "world units", "contact_time": "s",
               "downtime": "s", "energy_per_trip": "%"}


def robot_header() -> tuple[str, ...]:
    """The per-robot table's header: ``robot`` and each of ``ROBOT_COLUMNS`` with its unit, if any."""
    return ("robot",) + tuple(f"{c} ({ROBOT_UNITS[c]})" if c in ROBOT_UNITS else c for c in ROBOT_COLUMNS)

#: Timeline text per event kind. ``{place}`` is the place's kind and quoted id (``goal 'g1'``),
#: ``{other}`` the raw id of the other body, ``{value}`` the event's value (battery in percent for
#: ``charge``, the battery on arrival, and ``charged``; contact impulse for ``contact``).
EVENT_TEXT = {
    "goal": "arrived at {place}",
    "home": "arrived at {place}",
    "queue": "joined the queue at {place} with {value:.1f} %",
    "charge": "arrived at {place} with {value:.1f} % and started charging",
    "charged": "fully charged at {place} ({value:.1f} %)",
    "depleted": "battery ran flat",
    "stall": "stalled on the way to {place}",
    "unstall": "moving again",
    "contact": "contact with {other} began ({detail}, closing at {value:.3g} units/s)",
    "separate": "contact with {other} ended ({detail}, impulse {value:.3g})",
}

#: The timeline's line for a contact episode (one row at the step it began).
EPISODE_TEXT = ("{what} at ({x:.2f}, {y:.2f}) for {duration:.3g} s ({until}): closing at {speed:.3g} "
                "units/s, deepest overlap {pen:.3g}, impulse {imp:.3g}")

#: Units of the run-level metrics (flattened keys); keys not listed are counts.
METRIC_UNITS = {
    "steps": "control steps",
    "time": "s",
    "totals.min_battery": "%",
    "totals.stalled_steps": "robot-steps",
    "totals.distance": "world units",
    **{f"contact_episodes.{k}.{m}": u for k in ("robot_robot", "robot_obstacle", "robot_wall")
       for m, u in (("episodes", "episodes"), ("contact_time", "s"), ("worst_penetration", "world units"),
                    ("max_impulse", "mass*units/s"), ("max_impact_speed", "units/s"))},
    "totals.mean_wait": "s", "totals.max_wait": "s", "totals.downtime": "robot-s",
    "totals.energy": "% of a standard battery", "totals.energy_per_trip": "% of a standard battery",
}
#: Units of each charger's metrics (``chargers.<id>.<metric>``).
CHARGER_UNITS = {"capacity": "slots", "rate": "%/s", "utilisation": "fraction of slot-time", "mean_charging": "robots",
                 "mean_queue": "robots", "max_queue": "robots", "mean_wait": "s", "max_wait": "s"}


def _unit(key: str) -> str:
    if key.startswith("chargers."):
        return CHARGER_UNITS.get(key.rsplit(".", 1)[-1], "")
    return METRIC_UNITS.get(key, "")


def _place_kinds(level: Level) -> dict[str, str]:
    return {p.id: kind for kind, items in (("home", level.homes), ("goal", level.goals), ("charger", level.chargers))
            for p in items}


def _event_text(e, kinds: dict[str, str] | None = None) -> str:
    """One timeline line; ``kinds`` maps place ids to ``home``/``goal``/``charger``."""
    kind = (kinds or {}).get(e.other)
    place = f"{kind} '{e.other}'" if kind else f"'{e.other}'"
    return EVENT_TEXT.get(e.kind, e.kind).format(place=place, other=e.other, detail=e.detail, value=e.value)


def _sections(level: Level, rec, manifest: dict, cmd: str):
    """The report's content as plain data, rendered by both writers."""
    m = rec.metrics
    flat = [(k, v, _unit(k)) for k, v in flatten_metrics({k: v for k, v in m.items() if k != "robots"})]
    robots = []
    for rid, rm in m["robots"].items():
        fr = dict(flatten_metrics(rm))
        robots.append([rid] + [_fmt(fr.get(c)) for c in ROBOT_COLUMNS])
    params = []
    for p in PARAMS:
        val = getattr(getattr(level, p.section), p.key)
        params.append((f"{p.section}.{p.key}", _fmt(val), p.unit, p.paper, p.doc))
    scene = [("name", level.name), ("world", f"{level.width:g} x {level.height:g}"),
             ("obstacles", str(len(level.obstacles))), ("robots", str(len(level.robots))),
             ("homes", str(len(level.homes))), ("goals", str(len(level.goals))),
             ("chargers", str(len(level.chargers))),
             ("switch threshold beta/alpha", f"{level.switch_threshold:g} %"),
             ("seed used", str(rec.seed)), ("steps run", str(rec.steps)), ("dt", f"{rec.dt:g} s")]
    kinds = _place_kinds(level)
    items = _timeline_items(rec)
    shown = items[:MAX_TIMELINE]
    timeline = [(str(step), f"{step * rec.dt:.1f}", who, kind, text(kinds)) for step, who, kind, text in shown]
    counts: dict[str, int] = {}
    for _, _, kind, _ in items:
        counts[kind] = counts.get(kind, 0) + 1
    events = items
    chargers = [(cid, _fmt(c["capacity"]) if c["capacity"] is not None else "no limit",
                 _fmt(c["rate"]) if c["rate"] is not None else "instant", str(c["charges"]),
                 "-" if c["utilisation"] is None else f"{100 * c['utilisation']:.1f} %",
                 f"{c['mean_queue']:.2f}", str(c["max_queue"]), f"{c['mean_wait']:.1f}", f"{c['max_wait']:.1f}")
                for cid, c in m.get("chargers", {}).items()]
    return {"flat": flat, "robots": robots, "params": params, "scene": scene, "timeline": timeline,
            "omitted": len(events) - len(shown), "counts": counts, "entities": _entities(level),
            "chargers": chargers}


#: Columns of the report's charger table.
CHARGER_HEADER = ("charger", "slots", "rate (%/s)", "charges", "utilisation", "mean queue", "max queue",
                  "mean wait (s)", "max wait (s)")


def charger_summary(m: dict, level: Level) -> str:
    """One sentence on the diversion rule, waits and downtime (empty without chargers)."""
    if not level.chargers:
        return ""
    t = m["totals"]
    ept = t.get("energy_per_trip")
    return (f"Diversion: {level.controller.divert}, charger choice: {level.controller.charger_choice}. "
            f"Waits at chargers: mean {t['mean_wait']:.1f} s, max {t['max_wait']:.1f} s; robot downtime "
            f"(to, queued at or charging at a charger, or flat) {t['downtime']:.0f} robot-s"
            + (f"; {ept:.2f} % of a battery per trip." if ept is not None else "."))


def _timeline_items(rec) -> list:
    """``(step, robot(s), kind, text(kinds))`` in step order: every event but contact begins and
    ends, and one ``contact`` row per contact episode at the step it began (both robots named for a
    robot-robot episode)."""
    items = [(e.step, e.robot, e.kind, lambda kinds, e=e: _event_text(e, kinds)) for e in rec.events
             if e.kind not in ("contact", "separate")]
    c = rec.contacts or {}
    if len(c.get("x", ())):
        from .contacts import KINDS

        ids = rec.robot_ids
        for k in range(len(c["x"])):
            kind = KINDS[int(c["kind"][k])]
            a, other = ids[int(c["a"][k])], c["other"][k]
            end = int(c["end_step"][k])
            until = f"until step {end}" if end >= 0 else "still touching at the end"
            what = ("robot-robot contact" if kind == "robot-robot" else
                    f"contact with {'obstacle' if kind == 'robot-obstacle' else 'wall'} '{other}'")
            text = EPISODE_TEXT.format(what=what, x=c["x"][k], y=c["y"][k], duration=c["duration"][k], until=until,
                                       speed=c["impact_speed"][k], pen=c["peak_penetration"][k], imp=c["impulse"][k])
            who = f"{a}, {other}" if kind == "robot-robot" else a
            items.append((int(c["begin_step"][k]), who, "contact", lambda kinds, t=text: t))
    items.sort(key=lambda it: it[0])  # stable: within a step, events before episodes
    return items


def _entities(level: Level) -> list[tuple[str, str, str]]:
    rows = []
    for r in level.robots:
        rows.append((r.id, "robot", f"start ({r.x:g}, {r.y:g}), radius {r.radius:g}, battery {r.battery:g} %, "
                                    f"goal {r.goal}, home {r.home}"))
    for kind, items in (("home", level.homes), ("goal", level.goals), ("charger", level.chargers)):
        for p in items:
            rows.append((p.id, kind, f"({p.x:g}, {p.y:g})"))
    for o in level.obstacles:
        if o.shape == "circle":
            rows.append((o.id, "obstacle", f"centre ({o.x:g}, {o.y:g}), radius {o.radius:g}"))
        else:
            what = f"{len(o.points)} points" + (f", thickness {o.thickness:g}" if o.shape == "segment" else "")
            rows.append((o.id, f"obstacle ({o.shape})", f"{what}, within ({o.x:g}, {o.y:g}) +- {o.radius:.3g}"))
    return rows


def _md_table(header, rows) -> str:
    """A Markdown table; every cell through :func:`pfarena.textsafe.md_text` (no raw HTML, links or
    pipes from a level's strings)."""
    cell = md_text
    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _figure_list(manifest: dict):
    from .render.figures import SNAPSHOT_TITLES

    captions = {
        "fig1_goal_potential": "Fig. 1: goal potential (surface and top view)",
        "fig2_obstacle_potential": "Fig. 2: obstacle potential (surface and top view)",
        **{k: v.replace("  ", ": ", 1) for k, v in SNAPSHOT_TITLES.items()},
        "fig7_battery": "Fig. 7: battery per robot, with the beta/alpha threshold and charge events",
        "fig8_sum_vs_switch": "Fig. 8: sum (eq. 9) versus switch (eqs. 15/16) on the same scene",
        "fig9_stall_band": "Fig. 9: the stall band of the literal sum (pure field)",
        "contact_map": "Contact map: where contact episodes began, by kind (marker area grows with the impulse)",
        "fig10_chargers": "Fig. 10: chargers: each slot over time (a bar per charge, coloured by robot) and the queues",
    }
    out = []
    for stem, entry in manifest["figures"].items():
        cap = captions.get(stem, stem)
        if entry.get("reason"):
            cap += f" (step {entry['step']}: {entry['reason']})"
        out.append((stem, entry["file"], cap))
    fv = manifest.get("field_view")
    if fv:
        out.append(("field_view", fv["file"], f"The field {fv['robot']} sees at step {fv['step']} "
                                              f"(pfarena play --field-of {fv['robot']}): {fv['reason']}"))
    return out


def render_markdown(level: Level, rec, manifest: dict, cmd: str, fig_prefix: str = "figures/") -> str:
    s = _sections(level, rec, manifest, cmd)
    m = rec.metrics
    t = m["totals"]
    lines = [f"# pfarena run report: {md_text(level.name)}", ""]
    if level.description:
        lines += [md_block(level.description), ""]
    lines += [f"Command: {md_code(cmd)}", "",
              f"{rec.steps} steps ({m['time']:g} s simulated), {level.controller.mode} mode, seed {rec.seed}: "
              f"{t['trips']} trips, {t['charges']} charges, {t['depleted']} depleted, {t['contacts']} contacts, "
              f"minimum battery {t['min_battery']:.1f} %.", "",
              "## Metrics", "", _md_table(("metric", "value", "unit"), [(k, _fmt(v), u) for k, v, u in s["flat"]]), "",
              "### Per robot (`robots.<id>.<metric>`)", "",
              _md_table(robot_header(), s["robots"]), ""]
    if s["chargers"]:
        lines += ["## Chargers", "", charger_summary(m, level), "", _md_table(CHARGER_HEADER, s["chargers"]), ""]
    lines += ["## Figures", ""]
    for stem, file, cap in _figure_list(manifest):
        lines += [f"![{md_text(cap)}]({fig_prefix}{file})", "", f"*{md_text(cap)}*", ""]
    lines += ["## Timeline of events", ""]
    counts = ", ".join(f"{k} {v}" for k, v in sorted(s["counts"].items())) or "none"
    lines += [f"Event counts: {counts}.", ""]
    if s["timeline"]:
        lines += [_md_table(("step", "time (s)", "robot", "event", "what happened"), s["timeline"]), ""]
    if s["omitted"]:
        lines += [f"({s['omitted']} later events not listed; the table stops at {MAX_TIMELINE}. Every contact "
                  "episode is in `pfarena play LEVEL --contacts FILE.csv`.)", ""]
    lines += ["## Scene", "", _md_table(("", "value"), s["scene"]), "",
              _md_table(("id", "kind", "where"), s["entities"]), "",
              "## Parameters", "", _md_table(("parameter", "value", "unit", "paper", "meaning"), s["params"]), ""]
    if level.notes:
        lines += ["### Notes from the level", "", _md_table(("key", "note"), sorted(level.notes.items())), ""]
    return "\n".join(lines)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
table{border-collapse:collapse;margin:.6em 0 1.4em;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .55em;text-align:left;vertical-align:top}
.wide{max-width:100%;overflow-x:auto}
.wide table{font-size:.74em}
.wide th,.wide td{padding:.2em .28em}
.wide th{vertical-align:bottom}
th{background:#f3f3f3}
tr:nth-child(even) td{background:#fafafa}
figure{margin:1.2em 0}
figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-style:italic;font-size:.9em;color:#444}
code{background:#f3f3f3;padding:0 .25em}
.tl{max-height:32em;overflow-y:auto;display:inline-block}
.kind-contact,.kind-depleted{color:#b00}
.kind-stall{color:#a60}
.kind-charge,.kind-charged{color:#775a00}
"""


_CODE = re.compile(r"`([^`\n]+)`")
#: A table with more columns than this is set smaller, its headers may break after ``_`` and ``.``,
#: and it scrolls sideways inside the page rather than running off it.
WIDE_TABLE = 6


def inline_html(text: str) -> str:
    """Plain text as HTML: escaped, with Markdown-style ```code``` spans as ``<code>``."""
    return _CODE.sub(lambda m: f"<code>{m.group(1)}</code>", html.escape(str(text)))


def _header_html(text: str) -> str:
    return re.sub(r"([_.])", r"\1<wbr>", html.escape(str(text)))


def _html_table(header, rows, row_class=None) -> str:
    wide = len(header) > WIDE_TABLE
    head = _header_html if wide else inline_html
    out = ['<div class="wide">' if wide else "",
           "<table><thead><tr>" + "".join(f"<th>{head(h)}</th>" for h in header) + "</tr></thead><tbody>"]
    for r in rows:
        cls = f' class="{row_class(r)}"' if row_class else ""
        out.append(f"<tr{cls}>" + "".join(f"<td>{inline_html(c)}</td>" for c in r) + "</tr>")
    out.append("</tbody></table>" + ("</div>" if wide else ""))
    return "\n".join(x for x in out if x)


def render_html(level: Level, rec, manifest: dict, cmd: str, fig_dir: str | os.PathLike) -> str:
    """One self-contained page: images inlined as ``data:image/png;base64`` URIs, CSS inline."""
    esc = html.escape
    s = _sections(level, rec, manifest, cmd)
    m = rec.metrics
    t = m["totals"]
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>pfarena run report: {esc(level.name)}</title>", f"<style>{_CSS}</style></head><body>",
             f"<h1>pfarena run report: {esc(level.name)}</h1>"]
    if level.description:
        parts.append(f"<p>{inline_html(level.description)}</p>")
    parts.append(f"<p>Command: <code>{esc(cmd)}</code></p>")
    parts.append(f"<p>{rec.steps} steps ({m['time']:g} s simulated), {esc(level.controller.mode)} mode, seed "
                 f"{rec.seed}: <b>{t['trips']} trips</b>, {t['charges']} charges, {t['depleted']} depleted, "
                 f"{t['contacts']} contacts, minimum battery {t['min_battery']:.1f} %.</p>")
    parts += ["<h2>Metrics</h2>", _html_table(("metric", "value", "unit"), [(k, _fmt(v), u) for k, v, u in s["flat"]]),
              "<h3>Per robot (<code>robots.&lt;id&gt;.&lt;metric&gt;</code>)</h3>",
              _html_table(robot_header(), s["robots"])]
    if s["chargers"]:
        parts += ["<h2>Chargers</h2>", f"<p>{inline_html(charger_summary(rec.metrics, level))}</p>",
                  _html_table(CHARGER_HEADER, s["chargers"])]
    parts.append("<h2>Figures</h2>")
    for stem, file, cap in _figure_list(manifest):
        with open(os.path.join(os.fspath(fig_dir), file), "rb") as fh:
            data = base64.b64encode(fh.read()).decode("ascii")
        parts.append(f'<figure id="{esc(stem)}"><img alt="{esc(cap)}" src="data:image/png;base64,{data}">'
                     f"<figcaption>{esc(cap)}</figcaption></figure>")
    parts.append("<h2>Timeline of events</h2>")
    counts = ", ".join(f"{k} {v}" for k, v in sorted(s["counts"].items())) or "none"
    parts.append(f"<p>Event counts: {esc(counts)}.</p>")
    if s["timeline"]:
        parts.append('<div class="tl">' + _html_table(("step", "time (s)", "robot", "event", "what happened"),
                                                       s["timeline"], lambda r: f"kind-{r[3]}") + "</div>")
    if s["omitted"]:
        parts.append(f"<p>({s['omitted']} later events not listed; the table stops at {MAX_TIMELINE}. Every contact "
                     "episode is in <code>pfarena play LEVEL --contacts FILE.csv</code>.)</p>")
    parts += ["<h2>Scene</h2>", _html_table(("", "value"), s["scene"]),
              _html_table(("id", "kind", "where"), s["entities"]),
              "<h2>Parameters</h2>", _html_table(("parameter", "value", "unit", "paper", "meaning"), s["params"])]
    if level.notes:
        parts += ["<h3>Notes from the level</h3>", _html_table(("key", "note"), sorted(level.notes.items()))]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_report(level: Level, out_dir: str | os.PathLike, steps: int | None = None, seed: int | None = None,
                 dpi: float = 100, cmd: str = "", on_step=None, on_figure=None, compare: bool = True) -> dict:
    """Run ``level``, write ``figures/*.png`` + ``figures/figures.json`` + ``report.md`` + ``report.html``
    into ``out_dir`` (an existing, empty directory: the caller makes it atomic). Returns the manifest."""
    out = os.fspath(out_dir)
    fig_dir = os.path.join(out, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    manifest, rec = make_figures(level, fig_dir, steps, seed, dpi, on_step=on_step, on_figure=on_figure,
                                 compare=compare)
    with open(os.path.join(out, "report.md"), "w", encoding="utf-8") as fh:
        fh.write(render_markdown(level, rec, manifest, cmd))
    with open(os.path.join(out, "report.html"), "w", encoding="utf-8") as fh:
        fh.write(render_html(level, rec, manifest, cmd, fig_dir))
    with open(os.path.join(out, "metrics.json"), "w", encoding="utf-8") as fh:
        json.dump(rec.metrics, fh, indent=2, allow_nan=False)
        fh.write("\n")
    return manifest


__all__ = ["record_run", "make_figures", "write_report", "flatten_metrics", "render_markdown", "render_html",
           "SECTIONS"]
