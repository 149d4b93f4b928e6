"""The one module that imports pymunk: builds a Space from a Level, drives robots with forces,
steps with enough substeps that nothing tunnels, and feeds real contacts to a contact book
(:mod:`pfarena.contacts`: episodes with duration, penetration, impulse and place).

No pymunk object escapes this module; callers get fresh numpy arrays.

Robots are dynamic circles with infinite moment (they do not spin), obstacles static circles,
and the world is closed by four thick static walls whose inner faces lie on the world's
border. Every obstacle and wall has its own static body, so the body ids of a pymunk arbiter name
exactly what touched what.

Driving model: a bounded velocity servo, solved with the contacts. Each robot has a kinematic
*control body* joined to it by a ``PivotJoint`` with ``max_bias = 0`` and ``max_force =
physics.max_force`` (pymunk's control-body idiom). A control step sets the control body's velocity
to the commanded ``v* = step / dt``; in every substep pymunk's solver then applies, together with
the contact impulses, the impulse that brings the robot's velocity to ``v*``, never more than
``max_force * h`` (see :func:`drive_force` for the one further cap). So the drive is a force in
every substep, bounded by ``max_force``: a free robot
accelerates at most at ``max_force / mass``, momentum carries over between steps, and a robot
resists a push up to its ``max_force`` (the joint and the contacts are one linear system).

Stability: the servo acts on velocity, not position (``max_bias = 0``), and the solver's impulse
is the one that zeroes the velocity error, clamped to ``max_force * h``. An unclamped substep is
dead-beat (the error is gone after one substep, for any ``h``); a clamped one removes
``max_force * h / mass`` of it. The error never changes sign through the servo alone, so the
drive cannot oscillate or overshoot, whatever the substep count.

Substeps. With speeds bounded by ``v_max = max_step / dt``, ``n = ceil(max_step / (f * r_min))``
substeps (``f = TUNNEL_FRACTION``; ``r_min`` the smallest robot, obstacle or wall radius) keep
every body's travel per substep under ``f * r_min``, so a contact is always detected before two
shapes could pass through each other. ``physics.substeps`` may raise ``n`` but never lower it.
Contacts (an elastic bounce, a crowd squeezed against an obstacle) can push a robot faster than
``v_max``; each step therefore takes at least ``ceil(v_peak * dt / (f * r_min))`` substeps, with
``v_peak`` the fastest robot's speed or command at the start of the step, so the rule bounds the
speeds that actually occur.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pb

from .contacts import KINDS, ContactBook
from .level import Level

TUNNEL_FRACTION = 0.5
#: The drive may change a robot's velocity by at most this many top speeds in one substep.
DRIVE_HEADROOM = 2.0
WALL_RADIUS = 1.0

ROBOT, OBSTACLE, WALL = 1, 2, 3
CONTACT_KINDS = dict(zip(((ROBOT, ROBOT), (ROBOT, OBSTACLE), (ROBOT, WALL)), KINDS))

_IO_FIELDS = pb.BodyFields.BODY_ID | pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
_SET_FIELDS = pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
_AF = pb.ArbiterFields
_ARB_FIELDS = (_AF.BODY_A_ID | _AF.BODY_B_ID | _AF.TOTAL_IMPULSE | _AF.CONTACT_COUNT | _AF.POINT_A_1
               | _AF.POINT_B_1 | _AF.DISTANCE_1 | _AF.DISTANCE_2)


def tunnel_substeps(level: Level) -> int:
    """Smallest substep count for which no body moving at up to ``max_step / dt`` travels more
    than TUNNEL_FRACTION * r_min in one substep (the level's geometry alone)."""
    radii = [r.radius for r in level.robots] + [o.radius for o in level.obstacles] + [WALL_RADIUS]
    r_min = min(radii)
    return max(1, math.ceil(level.controller.max_step / (TUNNEL_FRACTION * r_min) - 1e-12))


def safe_substeps(level: Level) -> int:
    """Substeps per control step: :func:`tunnel_substeps`, raised to ``physics.substeps``."""
    return max(tunnel_substeps(level), level.physics.substeps)


def drive_force(level: Level) -> float:
    """The drive's force limit: ``physics.max_force``, but never more than the force that changes
    a robot's velocity by DRIVE_HEADROOM top speeds within one substep at the level's own
    (:func:`tunnel_substeps`) count. Any more only makes pymunk's iterative solver trade impulses
    between the drive's joint and a contact it pushes into (with 10 iterations a 1e9 actuator
    pushes a robot through a thin post); it would not change a free robot's motion, which is
    dead-beat either way. It depends on the level, not on ``physics.substeps``."""
    v_top = level.controller.max_step / level.run.dt
    h0 = level.run.dt / tunnel_substeps(level)
    return min(level.physics.max_force, DRIVE_HEADROOM * level.physics.robot_mass * v_top / h0)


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
        #: pymunk body id -> global body index (robots, obstacles, walls: pfarena.contacts).
        self._g: dict[int, int] = {}
        for i, rb in enumerate(level.robots):
            body = pymunk.Body(self.mass, math.inf)
            body.position = (rb.x, rb.y)
            shape = pymunk.Circle(body, rb.radius)
            shape.elasticity, shape.friction = ph.elasticity, ph.friction
            shape.collision_type = ROBOT
            space.add(body, shape)
            self._g[body.id] = i
            self.bodies.append(body)
        self.drive_force = drive_force(level)
        # The drive: one kinematic control body per robot, joined by a velocity-only servo
        # (module docstring). Control bodies have no shape, so nothing collides with them.
        self.controls = []
        for body in self.bodies:
            ctrl = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            ctrl.position = body.position
            joint = pymunk.PivotJoint(ctrl, body, (0.0, 0.0), (0.0, 0.0))
            joint.max_bias = 0.0
            joint.max_force = self.drive_force
            joint.collide_bodies = False
            space.add(ctrl, joint)
            self.controls.append(ctrl)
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

        # Contacts (pfarena.contacts): a collision handler's `begin` marks the substep and notes the
        # closing speed of the new pair; after that substep, and after every substep while any pair
        # touches, the space's arbiters are read in bulk and handed to the contact book as arrays. A
        # step without contacts costs nothing, and a crowded one no Python call per touching pair.
        self.contacts = ContactBook(self.n, len(level.obstacles), len(walls))
        #: pairs that began to touch in this substep: key -> (closing speed, body a, body b, normal, 1/m_a + 1/m_b)
        self._impacts: dict[int, tuple] = {}
        self._dirty = False
        self._t0, self._step_no, self._sub, self._h = 0.0, 0, 0, self.h
        self._prev_ints, self._prev_touch, self._prev_two = b"", None, None
        for other in (ROBOT, OBSTACLE, WALL):
            space.on_collision(ROBOT, other, begin=self._begin)
        ids = np.array(sorted(self._g), dtype=np.uintp)
        self._ids_sorted = ids
        self._g_of_sorted = np.array([self._g[int(i)] for i in ids], dtype=np.int64)
        alay = pb.get_arbiter_layout(_ARB_FIELDS)
        self._arb_buf = pb.Buffer()
        self._arb_int = (alay.int_stride, alay[_AF.BODY_A_ID][0], alay[_AF.BODY_B_ID][0], alay[_AF.CONTACT_COUNT][0])
        self._arb_float = (alay.float_stride, alay[_AF.TOTAL_IMPULSE][0], alay[_AF.POINT_A_1][0],
                           alay[_AF.POINT_B_1][0], alay[_AF.DISTANCE_1][0], alay[_AF.DISTANCE_2][0])

        self._buf = pb.Buffer()
        layout = pb.get_body_layout(_IO_FIELDS)
        self._pos_slice = slice(layout[pb.BodyFields.POSITION][0], layout[pb.BodyFields.POSITION][0] + 2)
        self._vel_slice = slice(layout[pb.BodyFields.VELOCITY][0], layout[pb.BodyFields.VELOCITY][0] + 2)
        self._stride = layout.float_stride
        # pymunk.batch iterates bodies in its own order, static bodies included. Map it once to
        # level order (bodies are never added or removed afterwards, so it stays valid).
        self._buf.clear()
        pb.get_space_bodies(self.space, _IO_FIELDS, self._buf)
        native = np.frombuffer(self._buf.int_buf(), dtype=np.uintp).copy()
        where = {int(bid): k for k, bid in enumerate(native)}
        rows = np.array([where[int(b.id)] for b in self.bodies], dtype=np.intp)
        self._rows = slice(0, self.n) if np.array_equal(rows, np.arange(self.n)) else rows
        crows = np.array([where[int(b.id)] for b in self.controls], dtype=np.intp)
        self._crows = slice(self.n, 2 * self.n) if np.array_equal(crows, np.arange(self.n, 2 * self.n)) else crows
        # The control bodies' records (position, velocity) for the one bulk write per step; the
        # other bodies' records are written back unchanged.
        self._ctrl_rec = np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(-1, self._stride).copy()
        wlay = pb.get_body_layout(_SET_FIELDS)
        assert (wlay.float_stride, wlay[pb.BodyFields.POSITION][0], wlay[pb.BodyFields.VELOCITY][0]) == (
            self._stride, self._pos_slice.start, self._vel_slice.start), "pymunk.batch layouts differ"
        self._ctrl_buf = pb.Buffer()
        radii = [r.radius for r in level.robots] + [o.radius for o in level.obstacles] + [WALL_RADIUS]
        #: Longest travel of any body in one substep (TUNNEL_FRACTION of the smallest radius).
        self.max_travel = TUNNEL_FRACTION * min(radii)
        self.last_substeps = self.substeps
        self._read()

    def _static(self, body, shape, kind: int, index: int, ph) -> None:
        shape.elasticity, shape.friction = ph.elasticity, ph.friction
        shape.collision_type = kind
        self.space.add(body, shape)
        offset = {OBSTACLE: self.n, WALL: self.n + len(self.level.obstacles)}[kind]
        self._g[body.id] = offset + index

    def _begin(self, arbiter, space, data) -> None:
        """A pair began to touch: note its closing speed along the normal (the velocities are the
        ones that brought the shapes together: pymunk calls `begin` before it solves the substep)
        and what :meth:`_impact_speeds` needs once the substep is solved."""
        self._dirty = True
        try:
            sa, sb = arbiter.shapes
            ba, bb = sa.body, sb.body
            va, vb, nrm = ba.velocity, bb.velocity, arbiter.normal
            ga, gb = self._g[ba.id], self._g[bb.id]
            lo, hi = (ga, gb) if ga < gb else (gb, ga)
            inv_m = (2.0 if hi < self.n else 1.0) / self.mass
            self._impacts[lo * self.contacts.G + hi] = ((va.x - vb.x) * nrm.x + (va.y - vb.y) * nrm.y, ba, bb,
                                                         (nrm.x, nrm.y), inv_m)
        except Exception:  # noqa: BLE001 - never raise inside pymunk's step; the speed stays unknown (NaN)
            pass

    def _impact_speeds(self, keys: np.ndarray, impulses: np.ndarray) -> dict[int, float]:
        """The impact speed of each pair that began in this substep (``keys`` ``(K,)`` of every
        touching pair, ``impulses`` ``(K, 2)`` their impulse vectors): the closing speed the contact
        itself had to stop. That is the closing speed the bodies brought into the substep, unless
        their drives were already parting them within it: then it is the closing speed they would
        have had at its end without this contact's impulse (the solved closing speed plus the
        contact's normal impulse times ``1/m_a + 1/m_b``), which is <= 0 when the contact needed no
        impulse at all. One Python step per new pair (a begin), none per touching pair."""
        new = list(self._impacts.items())
        order = np.argsort(keys)
        ik = np.fromiter((k for k, _ in new), dtype=np.int64, count=len(new))
        at = np.minimum(np.searchsorted(keys[order], ik), len(keys) - 1)
        found = keys[order][at] == ik
        where = order[at].tolist()
        out = {}
        for (key, (c0, ba, bb, (nx, ny), inv_m)), j, ok in zip(new, where, found.tolist()):
            if not ok:
                continue
            va, vb = ba.velocity, bb.velocity
            c1 = (va.x - vb.x) * nx + (va.y - vb.y) * ny
            jn = abs(float(impulses[j, 0]) * nx + float(impulses[j, 1]) * ny)
            out[key] = min(c0, c1 + jn * inv_m)
        return out

    def _collect(self) -> None:
        """Read every arbiter after a substep and hand the touching pairs to the contact book.

        While the same pairs keep touching, pymunk lists the same arbiters in the same order, so
        the integer part of the read (body ids, contact counts) is byte-for-byte the previous one;
        then only the impulses, depths and points are handed on (:meth:`ContactBook.accumulate`)."""
        self._dirty = False
        buf = self._arb_buf
        buf.clear()
        pb.get_space_arbiters(self.space, _ARB_FIELDS, buf)
        raw = bytes(buf.int_buf())  # a copy: the buffer is reused by the next read
        sf, fimp, fpa, fpb, fd1, fd2 = self._arb_float
        floats = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, sf)
        time = self._t0 + self._sub * self._h
        same = not self._impacts and raw == self._prev_ints
        if same:
            touch, two = self._prev_touch, self._prev_two
        else:
            si, ia, ib, icount = self._arb_int
            ints = np.frombuffer(raw, dtype=np.uintp).reshape(-1, si)
            count = ints[:, icount]
            # pymunk also lists the arbiters it keeps for a few substeps after a separation (its
            # collision persistence), with no contact points: those pairs do not touch
            touch = None if count.all() else np.flatnonzero(count)
            if touch is not None:
                ints, count = ints[touch], count[touch]
            two = count > 1
            two = two if two.any() else None
        if touch is not None:
            floats = floats[touch]
        depth = -floats[:, fd1]
        if two is not None:
            depth = np.where(two, np.maximum(depth, -floats[:, fd2]), depth)
        np.maximum(depth, 0.0, out=depth)
        jvec = floats[:, fimp:fimp + 2]
        imp = np.hypot(jvec[:, 0], jvec[:, 1])
        pts = 0.5 * (floats[:, fpa:fpa + 2] + floats[:, fpb:fpb + 2])
        if same:
            self.contacts.accumulate(imp, depth, pts, time)
            return
        g = self._g_of_sorted[np.searchsorted(self._ids_sorted, ints[:, [ia, ib]])]
        lo, hi = g.min(axis=1), g.max(axis=1)
        impacts = self._impact_speeds(lo * self.contacts.G + hi, jvec) if self._impacts and len(lo) else {}
        self.contacts.observe(lo, hi, imp, depth, pts, time, self._step_no, impacts)
        self._impacts.clear()
        self._prev_ints, self._prev_touch, self._prev_two = raw, touch, two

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

    def substeps_for(self, velocity_command: np.ndarray) -> int:
        """Substeps for the next control step: the level's count, or more when a robot is (or is
        commanded to be) faster than ``max_step / dt`` (module docstring)."""
        v = self._vel
        peak2 = max(float(np.max(np.einsum("ij,ij->i", v, v), initial=0.0)),
                    float(np.max(np.einsum("ij,ij->i", velocity_command, velocity_command), initial=0.0)))
        need = math.ceil(math.sqrt(peak2) * self.dt / self.max_travel - 1e-9)
        if need <= self.substeps:
            return self.substeps
        from .level import MAX_SUBSTEPS

        return min(need, MAX_SUBSTEPS)

    def set_velocities(self, velocities: np.ndarray) -> None:
        """Give the robots these velocities ``(N, 2)`` units/s (applied at the next :meth:`step`):
        a scene's initial state, e.g. robots coasting at a known speed."""
        v = np.array(velocities, dtype=np.float64).reshape(self.n, 2)
        if not np.isfinite(v).all():
            raise ValueError("velocities: must be finite")
        self._vel = v

    def step(self, velocity_command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one control step (``dt``) with each robot's drive servoing toward
        ``velocity_command`` ``(N, 2)`` units/s (finite; the caller checks it).

        Returns the rows in :attr:`contacts` of the episodes that began, and of those that ended,
        during the step.
        """
        rec = self._ctrl_rec  # every body's record: robots' as last read, so the write keeps them
        rec[self._rows, self._pos_slice] = self._pos
        rec[self._rows, self._vel_slice] = self._vel
        rec[self._crows, self._pos_slice] = self._pos
        rec[self._crows, self._vel_slice] = velocity_command
        self._ctrl_buf.set_float_buf(rec.tobytes())
        pb.set_space_bodies(self.space, _SET_FIELDS, self._ctrl_buf)
        n = self.substeps_for(velocity_command)
        self.last_substeps = n
        h = self.dt / n
        book = self.contacts
        book.start_step()
        self._t0, self._step_no, self._h = self._step_no * self.dt, self._step_no + 1, h
        step = self.space.step
        for k in range(1, n + 1):
            step(h)
            if self._dirty or book.touching:
                self._sub = k
                self._collect()
        self._read()
        return book.step_changes()
