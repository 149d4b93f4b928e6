"""The parameter table: every parameter of the sections ``field``, ``controller``, ``battery``,
``physics`` and ``run``, declared once in :data:`PARAMS` (the loader, the docs' tables, the
schema and the sweep overrides all read it), and the frozen section classes made from it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .limits import MAX_STEPS, MAX_SUBSTEPS


@dataclass(frozen=True)
class Param:
    """One tunable quantity: section.key, type, default, allowed range and meaning."""

    section: str
    key: str
    kind: str  # "float", "int", "choice", "float|null"
    default: Any
    doc: str
    unit: str = ""
    minimum: float | None = None
    exclusive_min: bool = False
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    paper: str = ""


PARAMS: tuple[Param, ...] = (
    # --- field --------------------------------------------------------------------------------
    Param("field", "obstacle_amplitude", "float", 10.0, "A: peak of each obstacle's Gaussian.", "potential",
          0.0, False, 1e6, paper="eq. 1"),
    Param("field", "obstacle_sigma", "float", 1.0, "sigma: spread of each obstacle's Gaussian, exp(-d^2/(2 sigma^2)).",
          "world units", 1e-3, False, 1e4, paper="eq. 1"),
    Param("field", "alpha", "float", 0.05, "alpha: strength of the quadratic pull to the task target (goal or home).",
          "1/units^2", 1e-9, False, 1e4, paper="eq. 2"),
    Param("field", "beta", "float", 2.0, "beta: charger coefficient; gamma_i = beta / B_i, switch threshold B = beta/alpha.",
          "percent/units^2", 1e-9, False, 1e6, paper="eq. 3, 15-16"),
    Param("field", "well_strength", "float", 1.0, "Strength of the -1/(d^2+eps^2) well at each attractor (the paper uses 1).",
          "units^2", 0.0, False, 1e6, paper="eq. 2"),
    Param("field", "epsilon", "float", 0.5, "Softening of the -1/d^2 well: -1/(d^2 + eps^2). Keeps forces finite on the target.",
          "world units", 1e-6, False, 1e3, paper="paper-notes 2"),
    Param("field", "robot_amplitude_factor", "float", 0.2, "Robot-robot Gaussian amplitude as a fraction of A (paper: 1/5).",
          "", 0.0, False, 1e3, paper="eq. 17"),
    Param("field", "robot_sigma_factor", "float", 1.0, "Robot-robot Gaussian denominator as a fraction of sigma^2 (paper: 1/16, which lets crowds collide).",
          "", 1e-3, False, 1e3, paper="eq. 17"),
    Param("field", "obstacle_form", "choice", "clearance", "clearance: each obstacle repels as a function of the distance to its surface, A exp(-(c+sigma)^2/(2 sigma^2)), the same at every size; centre: eq. 1, A exp(-d^2/(2 sigma^2)) of the centre distance.",
          choices=("clearance", "centre"), paper="eq. 1 (centre)"),
    Param("field", "target_zone", "float", 2.0, "Within this distance of its active target a robot's obstacle and wall repulsion fades as (d/zone)^2, so targets next to obstacles or walls stay reachable (0: off, as in the paper).",
          "world units", 0.0, False, 1e4),
    Param("field", "wall_factor", "float", 1.0, "The world's walls repel with the clearance form at amplitude wall_factor * A (0: walls have no field, as in the paper).",
          "", 0.0, False, 1e3),
    Param("field", "cutoff_tolerance", "float", 1e-6, "Gaussians are cut off where they fall below this fraction of their peak.",
          "", 1e-12, False, 0.5),
    # --- controller ---------------------------------------------------------------------------
    Param("controller", "mode", "choice", "switch", "sum: eq. 9 literally (all terms summed); switch: eqs. 15/16 (one active attractor).",
          choices=("sum", "switch"), paper="eq. 9 / 15-16"),
    Param("controller", "max_step", "float", 0.5, "Longest commanded displacement per control step (the paper's 0.5).",
          "world units", 1e-6, False, 1e3, paper="sec. 2.2"),
    Param("controller", "arrival_radius", "float", 0.6, "A robot within this distance of its target has arrived.",
          "world units", 1e-6, False, 1e4),
    Param("controller", "stall_window", "int", 40, "Control steps over which progress is measured to detect a stall.",
          "steps", 2, False, 100_000),
    Param("controller", "stall_distance", "float", 0.25, "A robot that moved less than this over stall_window steps is stalled.",
          "world units", 0.0, False, 1e4),
    Param("controller", "noise", "float", 0.0, "Std. dev. of Gaussian noise added to each commanded step (seeded).",
          "world units", 0.0, False, 1e3),
    Param("controller", "arrival_gain", "float", 0.5, "Near its target a robot's step is at most arrival_gain * (distance to the target), so it settles instead of hopping (1: only never past it).",
          "", 0.01, False, 1.0),
    Param("controller", "smoothing", "float", 0.5, "Each step's command is smoothing x the last step's plus (1 - smoothing) x the field's new step, so a robot does not zigzag where the field curves more sharply than its step can follow; it restarts when the robot's target changes (0: the field's step as it is, the paper).",
          "", 0.0, False, 0.95),
    Param("controller", "safety", "choice", "brake", "brake: a robot never approaches an obstacle, wall or robot faster than it can stop, sqrt(2 a c), nor closes more than half the clearance c in a step; none: the field's step as it is (the paper).",
          choices=("brake", "none")),
    Param("controller", "keep_right", "float", 30.0, "The robot-robot repulsion is turned this far counter-clockwise, so two robots meeting head-on both pass on the right (0: straight repulsion, the paper).",
          "degrees", 0.0, False, 90.0),
    Param("controller", "escape", "choice", "path", "What a stalled robot does: path (follow the shortest path on the free-space grid toward its target; before any stall, a robot whose straight line to its target crosses an obstacle is pulled along that path), vortex (circle the strongest repulsor, alternating sides), random (a seeded random heading), virtual (a repulsor left at the trap), none (nothing, the paper).",
          choices=("path", "vortex", "random", "virtual", "none")),
    Param("controller", "escape_steps", "int", 20, "Control steps an escape lasts once the stall detector fires (virtual repulsors last 10x as long).",
          "steps", 1, False, 100_000),
    Param("controller", "divert", "choice", "energy", "When a robot leaves its task for a charger (switch mode): threshold (the paper: battery below beta/alpha); energy (when the energy to reach a charger from the end of the current trip leg, plus the expected wait there and divert_reserve, would exceed what the battery will then hold; path lengths on the free-space grid).",
          choices=("energy", "threshold"), paper="eq. 15-16 (threshold)"),
    Param("controller", "charger_choice", "choice", "least_time", "Which charger a diverting robot heads for: nearest (shortest path on the free-space grid) or least_time (travel plus the expected queue, among the chargers its battery can reach).",
          choices=("least_time", "nearest")),
    Param("controller", "divert_reserve", "float", 5.0, "energy rule: battery kept in hand on arrival at the charger, on top of the predicted cost.",
          "percent", 0.0, False, 100.0),
    Param("controller", "path_factor", "float", 1.3, "energy rule: predicted travel = path_factor x the free-space grid's shortest path (crowds, the field's curves and the brake make real paths longer).",
          "", 1.0, False, 100.0),
    # --- battery ------------------------------------------------------------------------------
    Param("battery", "drain_per_unit", "float", 0.25, "Battery used per world unit travelled.", "percent/unit",
          0.0, False, 1e6),
    Param("battery", "drain_per_second", "float", 0.02, "Battery used per simulated second, moving or not (except while charging, queued or flat).",
          "percent/s", 0.0, False, 1e6),
    Param("battery", "drain_idle", "float", 0.02, "Battery used per simulated second while waiting in a charger's queue (instead of drain_per_second).",
          "percent/s", 0.0, False, 1e6),
    Param("battery", "charging", "choice", "instant", "instant: back to 100 on arrival (as in the paper); rate: charge_rate per second. A charger with its own rate always charges at that rate.",
          choices=("instant", "rate")),
    Param("battery", "charge_rate", "float", 20.0, "Charging speed when charging is 'rate' (for chargers without their own rate).", "percent/s",
          1e-9, False, 1e6),
    # --- physics ------------------------------------------------------------------------------
    Param("physics", "robot_mass", "float", 1.0, "Mass of every robot body.", "mass units", 1e-6, False, 1e6),
    Param("physics", "max_force", "float", 2000.0, "Actuator limit: the largest force a robot's drive applies.",
          "mass*units/s^2", 1e-6, False, 1e9),
    Param("physics", "elasticity", "float", 0.0, "Restitution of every contact (0: no bounce).", "", 0.0, False, 1.0),
    Param("physics", "friction", "float", 0.0, "Coulomb friction of every contact.", "", 0.0, False, 10.0),
    Param("physics", "substeps", "int", 0, "Physics substeps per control step; 0 picks the smallest safe count (no tunnelling).",
          "", 0, False, MAX_SUBSTEPS),
    Param("physics", "solver_iterations", "int", 10, "pymunk solver iterations per substep (pinned for determinism).",
          "", 1, False, 1000),
    # --- run ----------------------------------------------------------------------------------
    Param("run", "dt", "float", 0.1, "Simulated seconds per control step.", "s", 1e-6, False, 1e3),
    Param("run", "steps", "int", 3000, "Control steps in a default run.", "steps", 1, False, MAX_STEPS),
    Param("run", "seed", "int", 0, "Seed of the run's one random generator (used by controller.noise).", "", 0, False, 2**63 - 1),
    Param("run", "frame_every", "int", 10, "Default --every for `pfarena play`: one frame per this many steps.", "steps",
          1, False, MAX_STEPS),
)

SECTIONS = ("field", "controller", "battery", "physics", "run")

#: The paper's controller as printed, without what pfarena adds (no wall field, centre-distance
#: obstacles, no fade near the target, no arrival settling, no brake, no head-on rule, no escape,
#: diversion at the beta/alpha threshold to the nearest charger).
#: ``levels/paper-sum.json`` uses it to show eq. 9's stall; ``Level.with_overrides(PAPER_LITERAL)``
#: gives any level the literal controller.
PAPER_LITERAL: dict[str, Any] = {
    "field.obstacle_form": "centre", "field.wall_factor": 0.0, "field.target_zone": 0.0,
    "controller.arrival_gain": 1.0, "controller.smoothing": 0.0, "controller.safety": "none", "controller.keep_right": 0.0,
    "controller.escape": "none", "controller.divert": "threshold", "controller.charger_choice": "nearest",
}
PARAM_INDEX: dict[str, Param] = {f"{p.section}.{p.key}": p for p in PARAMS}


def _section_class(name: str, section: str):
    params = [p for p in PARAMS if p.section == section]
    ann = {p.key: {"float": float, "int": int, "choice": str}[p.kind] for p in params}
    ns = {"__annotations__": ann, "__doc__": f"The level's ``{section}`` section (see docs/level-format.md)."}
    for p in params:
        ns[p.key] = p.default
    return dataclass(frozen=True)(type(name, (), ns))


FieldParams = _section_class("FieldParams", "field")
ControllerParams = _section_class("ControllerParams", "controller")
BatteryParams = _section_class("BatteryParams", "battery")
PhysicsParams = _section_class("PhysicsParams", "physics")
RunParams = _section_class("RunParams", "run")
_SECTION_CLASSES = {
    "field": FieldParams,
    "controller": ControllerParams,
    "battery": BatteryParams,
    "physics": PhysicsParams,
    "run": RunParams,
}


def _fmt_num(v: float) -> str:
    """``1e+06`` -> ``1e6``, ``2000.0`` -> ``2000``, ints exactly."""
    if isinstance(v, int) and not isinstance(v, bool):
        return str(v)
    s = f"{v:g}"
    if "e" in s:
        mant, exp = s.split("e")
        s = f"{mant}e{int(exp)}"
    return s
