"""The one module that imports pymunk: builds a Space from a Level, drives robots with forces,
steps with enough substeps that nothing tunnels, and records real contacts as events.

No pymunk object escapes this module; callers get fresh numpy arrays.

Robots are dynamic circles with infinite moment (they do not spin), obstacles static circles,
and the world is closed by four thick static walls whose inner faces lie on the world's
border. All static shapes hang off ``space.static_body`` so that ``pymunk.batch`` returns
exactly the robot bodies, in insertion (= level) order.

Driving model. A robot's command is a desired velocity ``v* = step / dt`` for the control step.
Its drive applies, during the first substep, the force ``F = m (v* - v) / h`` (clipped to
``physics.max_force``), i.e. a dead-beat velocity controller; pymunk resets forces after each
substep, so the robot then coasts and only contacts change its velocity. This keeps the per-step
cost at one bulk write, and with an unclipped drive the robot's free displacement over a control
step is exactly the commanded one (so it never exceeds ``controller.max_step``).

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
        self.space = space
        self._kind_of: dict[pymunk.Shape, tuple[int, int]] = {}

        sb = space.static_body
        for j, o in enumerate(level.obstacles):
            self._static(pymunk.Circle(sb, o.radius, (o.x, o.y)), OBSTACLE, j, ph)
        w, hgt, r = level.width, level.height, WALL_RADIUS
        walls = [((-r, -r), (-r, hgt + r)), ((w + r, -r), (w + r, hgt + r)),
                 ((-r, -r), (w + r, -r)), ((-r, hgt + r), (w + r, hgt + r))]
        for j, (a, b) in enumerate(walls):
            self._static(pymunk.Segment(sb, a, b, r), WALL, j, ph)

        self.bodies = []
        for i, rb in enumerate(level.robots):
            body = pymunk.Body(self.mass, math.inf)
            body.position = (rb.x, rb.y)
            shape = pymunk.Circle(body, rb.radius)
            shape.elasticity, shape.friction = ph.elasticity, ph.friction
            shape.collision_type = ROBOT
            space.add(body, shape)
            self._kind_of[shape] = (ROBOT, i)
            self.bodies.append(body)

        self._pending: list[Contact] = []
        self._substep = 0
        for other in (ROBOT, OBSTACLE, WALL):
            space.on_collision(ROBOT, other, post_solve=self._post_solve)

        self._buf = pb.Buffer()
        layout = pb.get_body_layout(_IO_FIELDS)
        self._pos_slice = slice(layout[pb.BodyFields.POSITION][0], layout[pb.BodyFields.POSITION][0] + 2)
        self._vel_slice = slice(layout[pb.BodyFields.VELOCITY][0], layout[pb.BodyFields.VELOCITY][0] + 2)
        self._stride = layout.float_stride
        self._force_buf = pb.Buffer()
        # pymunk.batch iterates bodies in its own order, which includes the static body. Map it
        # once to level order, and check on every read that it has not changed.
        self._buf.clear()
        pb.get_space_bodies(self.space, _IO_FIELDS, self._buf)
        self._native_ids = np.frombuffer(self._buf.int_buf(), dtype=np.uintp).copy()
        where = {int(bid): k for k, bid in enumerate(self._native_ids)}
        self._rows = np.array([where[int(b.id)] for b in self.bodies], dtype=np.intp)
        self._force_rec = np.zeros((len(self._native_ids), 2))
        self._read()

    def _static(self, shape, kind: int, index: int, ph) -> None:
        shape.elasticity, shape.friction = ph.elasticity, ph.friction
        shape.collision_type = kind
        self.space.add(shape)
        self._kind_of[shape] = (kind, index)

    def _post_solve(self, arbiter, space, data) -> None:
        if not arbiter.is_first_contact:
            return
        sa, sb = arbiter.shapes
        ka, ia = self._kind_of[sa]
        kb, ib = self._kind_of[sb]
        if ka != ROBOT:
            ka, ia, kb, ib = kb, ib, ka, ia
        imp = arbiter.total_impulse
        self._pending.append(Contact(CONTACT_KINDS[(ka, kb)], ia, ib, math.hypot(imp.x, imp.y), self._substep))

    def _read(self) -> None:
        self._buf.clear()
        pb.get_space_bodies(self.space, _IO_FIELDS, self._buf)
        ids = np.frombuffer(self._buf.int_buf(), dtype=np.uintp)
        if not np.array_equal(ids, self._native_ids):  # pragma: no cover - pymunk changed its order
            raise RuntimeError("pymunk body order changed between steps")
        rec = np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(-1, self._stride)[self._rows]
        self._pos = rec[:, self._pos_slice]
        self._vel = rec[:, self._vel_slice]

    @property
    def positions(self) -> np.ndarray:
        """Robot centres ``(N, 2)``, a fresh copy."""
        return self._pos.copy()

    @property
    def velocities(self) -> np.ndarray:
        """Robot velocities ``(N, 2)`` in units/s, a fresh copy."""
        return self._vel.copy()

    def step(self, velocity_command: np.ndarray) -> list[Contact]:
        """Advance one control step (``dt``) driving each robot toward ``velocity_command`` ``(N, 2)``.

        Returns the contacts that began during the step.
        """
        force = (velocity_command - self._vel) * (self.mass / self.h)
        mag = np.sqrt(np.einsum("ij,ij->i", force, force))
        over = mag > self.max_force
        if over.any():
            force[over] *= (self.max_force / mag[over])[:, None]
        self._force_rec[self._rows] = force
        self._force_buf.set_float_buf(self._force_rec.tobytes())
        pb.set_space_bodies(self.space, _FORCE_FIELD, self._force_buf)
        step = self.space.step
        h = self.h
        for _ in range(self.substeps):
            step(h)
            self._substep += 1
        self._read()
        out, self._pending = self._pending, []
        return out


def bare_pymunk_steps(level: Level, steps: int) -> float:
    """Floor for benchmarks: step the same bodies in bare pymunk (same substeps), return seconds."""
    import time

    w = World(level)
    space, h, n = w.space, w.h, w.substeps
    t0 = time.perf_counter()
    for _ in range(steps):
        for _ in range(n):
            space.step(h)
    return time.perf_counter() - t0
