"""The one module that imports pymunk: builds a Space from a Level, drives robots with forces,
steps with enough substeps that nothing tunnels, and records real contacts as events.

No pymunk object escapes this module; callers get fresh numpy arrays.

Robots are dynamic circles with infinite moment (they do not spin), obstacles static circles,
and the world is closed by four thick static walls whose inner faces lie on the world's
border. Every obstacle and wall has its own static body, so the body ids of a pymunk arbiter name
exactly what touched what.

Driving model. A robot's command is a desired velocity ``v* = step / dt`` for the control step.
Its drive applies, during the first substep, the force ``F = m (v* - v) / h`` (clipped to
``physics.max_force``), i.e. a dead-beat velocity controller; pymunk resets forces after each
substep, so the robot then coasts and only contacts change its velocity. This keeps the per-step
cost at one bulk write. pymunk moves positions before it applies forces, so from velocity ``v``
an unclipped drive displaces a free robot by ``h v + (dt - h) v*`` over the control step: never
more than ``controller.max_step`` when both speeds are within ``max_step / dt``.

Substeps. With speeds bounded by ``v_max = max_step / dt``, ``n = ceil(max_step / (f * r_min))``
substeps (``f = TUNNEL_FRACTION``; ``r_min`` the smallest robot, obstacle or wall radius) keep
every body's travel per substep under ``f * r_min``, so a contact is always detected before two
shapes could pass through each other. ``physics.substeps`` may raise ``n`` but never lower it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as pb

from .level import Level

TUNNEL_FRACTION = 0.5
WALL_RADIUS = 1.0

ROBOT, OBSTACLE, WALL = 1, 2, 3
CONTACT_KINDS = {(ROBOT, ROBOT): "robot-robot", (ROBOT, OBSTACLE): "robot-obstacle", (ROBOT, WALL): "robot-wall"}

_IO_FIELDS = pb.BodyFields.BODY_ID | pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
_FORCE_FIELD = pb.BodyFields.FORCE
_ARB_FIELDS = (pb.ArbiterFields.BODY_A_ID | pb.ArbiterFields.BODY_B_ID | pb.ArbiterFields.TOTAL_IMPULSE
               | pb.ArbiterFields.IS_FIRST_CONTACT)


@dataclass(frozen=True)
class Contact:
    """A new contact between a robot and something: kind, the two indices, the impulse magnitude.

    ``a`` is a robot index; ``b`` a robot, obstacle or wall index (walls: 0 left, 1 right,
    2 bottom, 3 top). ``substep`` counts substeps since the world was built.
    """

    kind: str
    a: int
    b: int
    impulse: float
    substep: int


def safe_substeps(level: Level) -> int:
    """Smallest substep count for which no body moves more than TUNNEL_FRACTION * r_min."""
    radii = [r.radius for r in level.robots] + [o.radius for o in level.obstacles] + [WALL_RADIUS]
    r_min = min(radii)
    need = math.ceil(level.controller.max_step / (TUNNEL_FRACTION * r_min) - 1e-12)
    return max(1, need, level.physics.substeps)


class World:
    """A pymunk Space built from a level. Arrays in and out are ``(N, 2) float64`` world units."""

    def __init__(self, level: Level):
        self.level = level
        ph = level.physics
        self.n = len(level.robots)
        self.dt = level.run.dt
        self.substeps = safe_substeps(level)
        self.h = self.dt / self.substeps
        self.mass = ph.robot_mass
        self.max_force = ph.max_force

        space = pymunk.Space(threaded=False)
        space.iterations = ph.solver_iterations
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        # pymunk's default slop (0.1 units) would let resting robots of radius 0.2 overlap by half a
        # radius; scale it to the smallest shape instead.
        space.collision_slop = 0.05 * min([r.radius for r in level.robots] + [o.radius for o in level.obstacles]
                                          + [WALL_RADIUS])
        self.space = space

        # Robots first (pymunk.batch then lists them first, in level order), then one static body per
        # obstacle and wall, so that an arbiter's body ids say exactly what touched what.
        self.bodies = []
        self._who: dict[int, tuple[int, int]] = {}
        for i, rb in enumerate(level.robots):
            body = pymunk.Body(self.mass, math.inf)
            body.position = (rb.x, rb.y)
            shape = pymunk.Circle(body, rb.radius)
            shape.elasticity, shape.friction = ph.elasticity, ph.friction
            shape.collision_type = ROBOT
            space.add(body, shape)
            self._who[body.id] = (ROBOT, i)
            self.bodies.append(body)
        for j, o in enumerate(level.obstacles):
            body = pymunk.Body(body_type=pymunk.Body.STATIC)
            body.position = (o.x, o.y)
            self._static(body, pymunk.Circle(body, o.radius), OBSTACLE, j, ph)
        w, hgt, r = level.width, level.height, WALL_RADIUS
        walls = [((-r, -r), (-r, hgt + r)), ((w + r, -r), (w + r, hgt + r)),
                 ((-r, -r), (w + r, -r)), ((-r, hgt + r), (w + r, hgt + r))]
        for j, (a, b) in enumerate(walls):
            body = pymunk.Body(body_type=pymunk.Body.STATIC)
            self._static(body, pymunk.Segment(body, a, b, r), WALL, j, ph)

        # Contacts: a collision handler's `begin` marks the substep; only then are the space's
        # arbiters read in bulk (ids, first-contact flag, impulse), so a step without new contacts
        # costs nothing and a crowded one no Python call per persisting contact.
        self._pending: list[Contact] = []
        self._substep = 0
        self._dirty = False
        for other in (ROBOT, OBSTACLE, WALL):
            space.on_collision(ROBOT, other, begin=self._begin)
        alay = pb.get_arbiter_layout(_ARB_FIELDS)
        self._arb_buf = pb.Buffer()
        self._arb_int = (alay.int_stride, alay[pb.ArbiterFields.BODY_A_ID][0], alay[pb.ArbiterFields.BODY_B_ID][0],
                         alay[pb.ArbiterFields.IS_FIRST_CONTACT][0])
        self._arb_float = (alay.float_stride, alay[pb.ArbiterFields.TOTAL_IMPULSE][0])

        self._buf = pb.Buffer()
        layout = pb.get_body_layout(_IO_FIELDS)
        self._pos_slice = slice(layout[pb.BodyFields.POSITION][0], layout[pb.BodyFields.POSITION][0] + 2)
        self._vel_slice = slice(layout[pb.BodyFields.VELOCITY][0], layout[pb.BodyFields.VELOCITY][0] + 2)
        self._stride = layout.float_stride
        self._force_buf = pb.Buffer()
        # pymunk.batch iterates bodies in its own order, static bodies included. Map it once to
        # level order (bodies are never added or removed afterwards, so it stays valid).
        self._buf.clear()
        pb.get_space_bodies(self.space, _IO_FIELDS, self._buf)
        native = np.frombuffer(self._buf.int_buf(), dtype=np.uintp).copy()
        where = {int(bid): k for k, bid in enumerate(native)}
        rows = np.array([where[int(b.id)] for b in self.bodies], dtype=np.intp)
        self._rows = slice(0, self.n) if np.array_equal(rows, np.arange(self.n)) else rows
        self._force_rec = np.zeros((len(native), 2))
        self._read()

    def _static(self, body, shape, kind: int, index: int, ph) -> None:
        shape.elasticity, shape.friction = ph.elasticity, ph.friction
        shape.collision_type = kind
        self.space.add(body, shape)
        self._who[body.id] = (kind, index)

    def _begin(self, arbiter, space, data) -> None:
        self._dirty = True

    def _collect(self) -> None:
        """Read the arbiters after a substep in which a contact began; record the first contacts."""
        self._dirty = False
        self._arb_buf.clear()
        pb.get_space_arbiters(self.space, _ARB_FIELDS, self._arb_buf)
        si, ia, ib, ifirst = self._arb_int
        ints = np.frombuffer(self._arb_buf.int_buf(), dtype=np.uintp).reshape(-1, si)
        sf, fimp = self._arb_float
        floats = np.frombuffer(self._arb_buf.float_buf(), dtype=np.float64).reshape(-1, sf)
        first = np.flatnonzero(ints[:, ifirst])
        if not len(first):
            return
        imp = np.hypot(floats[first, fimp], floats[first, fimp + 1]).tolist()
        who = self._who
        sub = self._substep
        for ida, idb, j in zip(ints[first, ia].tolist(), ints[first, ib].tolist(), imp):
            ka, xa = who[ida]
            kb, xb = who[idb]
            if ka != ROBOT:
                ka, xa, kb, xb = kb, xb, ka, xa
            if ka != ROBOT:
                continue
            if kb == ROBOT and xb < xa:
                xa, xb = xb, xa
            self._pending.append(Contact(CONTACT_KINDS[(ka, kb)], xa, xb, j, sub))

    def _read(self) -> None:
        self._buf.clear()
        pb.get_space_bodies(self.space, _IO_FIELDS, self._buf)
        # Bodies are never added or removed after construction, so pymunk's order is the one mapped
        # in __init__ (checked there); robots come first in practice, which makes this a slice.
        rec = np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(-1, self._stride)[self._rows]
        self._pos = rec[:, self._pos_slice].copy()
        self._vel = rec[:, self._vel_slice].copy()

    @property
    def positions(self) -> np.ndarray:
        """Robot centres ``(N, 2)``, a fresh copy."""
        return self._pos.copy()

    @property
    def velocities(self) -> np.ndarray:
        """Robot velocities ``(N, 2)`` in units/s, a fresh copy."""
        return self._vel.copy()

    def bare_steps(self, steps: int) -> None:
        """Step the space ``steps`` control steps (``substeps`` each) with no drive, no reads and no
        contact bookkeeping: the floor that benchmarks compare a pfarena step against."""
        space, h = self.space, self.h
        for _ in range(steps * self.substeps):
            space.step(h)

    def step(self, velocity_command: np.ndarray) -> list[Contact]:
        """Advance one control step (``dt``) driving each robot toward ``velocity_command`` ``(N, 2)``.

        Returns the contacts that began during the step.
        """
        force = (velocity_command - self._vel) * (self.mass / self.h)
        mag = np.hypot(force[:, 0], force[:, 1])
        over = mag > self.max_force
        if np.count_nonzero(over):
            force[over] *= (self.max_force / mag[over])[:, None]
        self._force_rec[self._rows] = force
        self._force_buf.set_float_buf(self._force_rec.tobytes())
        pb.set_space_bodies(self.space, _FORCE_FIELD, self._force_buf)
        step = self.space.step
        h = self.h
        for _ in range(self.substeps):
            step(h)
            self._substep += 1
            if self._dirty:
                self._collect()
        self._read()
        out, self._pending = self._pending, []
        return out
