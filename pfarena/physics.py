"""The one module that imports pymunk: builds a Space from a Level, drives robots with forces,
steps with enough substeps that nothing tunnels, and feeds real contacts to a contact book
(:mod:`pfarena.contacts`: episodes with duration, penetration, impulse and place).

No pymunk object escapes this module; callers get fresh numpy arrays.

Robots are dynamic circles with infinite moment (they do not spin), obstacles static circles,
and the world is closed by four thick static walls whose inner faces lie on the world's
border. Every obstacle and wall has its own static body, so the body ids of a pymunk arbiter name
exactly what touched what.

Driving model: a bounded velocity servo, solved with the contacts. Each robot has a kinematic
*control body* joined to it by a ``PivotJoint`` with ``max_bias = 0`` (pymunk's control-body
idiom). A control step sets the control body's velocity to the commanded ``v* = step / dt``; in
every substep pymunk's solver then applies, together with the contact impulses, the impulse that
brings the robot's velocity to ``v*``, bounded by the joint's force limit. So the drive is a force
in every substep, bounded by ``F = physics.max_force`` (see :func:`drive_force` for the one
further cap): a free robot accelerates at most at ``F / mass``, momentum carries over between
steps, and a robot resists a push up to its drive's force (the joint and the contacts are one
linear system).

The drive leads the step. pymunk integrates a substep's positions *before* it solves that
substep's joints, so without more the first substep of every control step would move at the last
step's velocity, and a step's travel would be ``v* dt - (v* - v_old) h``: it would depend on the
substep length ``h = dt / n`` (5 and 20 substeps differed by 15 % of every change of command).
So a step's drive impulse, at most ``F dt``, is split into ``n + 1`` equal parts at the level's
substep count ``n``: one is applied as the step begins (the velocity moves toward ``v*`` by at
most ``F dt / ((n + 1) mass)``, in the same bulk write that sets the commands), and the joint's
limit is ``F n / (n + 1)`` for the other ``n``. Then, whatever the level's ``n``: a robot that can reach
``v*`` at once travels exactly ``v* dt``, and one that accelerates at its limit for the whole step
gains exactly ``F dt / mass`` and travels exactly ``v_old dt + F dt^2 / (2 mass)``, the
continuous motion (the first parts move it at ``v_old + k F dt / ((n + 1) mass)``, ``k = 1..n``).
A robot touching something as the step begins gets no lead (it would move the robot into the
contact before the solver sees it) and its joint the whole ``F`` for that step, as before; a robot
that starts to touch within a step pushes with the joint's share until the step ends. In a step that
takes more substeps than the level's (a robot faster than the top speed, see below) the step's
impulse is still at most ``F dt`` but its travel is no longer exactly the continuous one (1.4778
against 1.48 units for a robot braking from 3 top speeds at 15 instead of 5 substeps).

Stability: the servo acts on velocity, not position (``max_bias = 0``), and the solver's impulse
is the one that zeroes the velocity error, clamped to the joint's limit. An unclamped substep is
dead-beat (the error is gone after one substep, for any ``h``); a clamped one removes
``limit * h / mass`` of it, and so does the lead. The error never changes sign through the servo
alone, so the drive cannot oscillate or overshoot, whatever the substep count.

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
from pymunk._chipmunk import lib as _cp

from . import kernels, shapes
from .contacts import KINDS, ContactBook
from .level import Level

TUNNEL_FRACTION = 0.5
#: The drive may change a robot's velocity by at most this many top speeds in one substep.
DRIVE_HEADROOM = 2.0
WALL_RADIUS = 1.0

ROBOT, OBSTACLE, WALL = 1, 2, 3
CONTACT_KINDS = dict(zip(((ROBOT, ROBOT), (ROBOT, OBSTACLE), (ROBOT, WALL)), KINDS))

_IO_FIELDS = pb.BodyFields.BODY_ID | pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
_SET_FIELDS = pb.BodyFields.VELOCITY
_AF = pb.ArbiterFields
_ARB_FIELDS = (_AF.BODY_A_ID | _AF.BODY_B_ID | _AF.TOTAL_IMPULSE | _AF.CONTACT_COUNT | _AF.POINT_A_1
               | _AF.POINT_B_1 | _AF.DISTANCE_1)


def _sizes(level: Level) -> list[float]:
    """Every body's thinnest half size: robot radii, obstacles' (:func:`pfarena.shapes.thin_size`:
    a circle's radius, half a wall's thickness, a polygon's smallest triangle inradius), the walls'."""
    return ([r.radius for r in level.robots] + [shapes.thin_size(o) for o in level.obstacles] + [WALL_RADIUS])


def tunnel_substeps(level: Level) -> int:
    """Smallest substep count for which no body moving at up to ``max_step / dt`` travels more
    than TUNNEL_FRACTION * r_min in one substep (the level's geometry alone)."""
    r_min = min(_sizes(level))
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
        space.collision_slop = 0.05 * min(_sizes(level))
        self.space = space
        self._space_ptr = space._space  # chipmunk's cpSpace, which step() steps directly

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
        #: The joint's share of the drive, n / (n + 1) (module docstring: the drive leads the step).
        self._share = self.substeps / (self.substeps + 1)
        self.joint_force = self.drive_force * self._share
        #: The lead: the largest velocity change a step's first part of the drive makes.
        self.lead_dv = self._lead_of(self.drive_force)
        #: Each robot's drive force ``(N,)`` (all ``drive_force`` unless :meth:`set_drive_force`)
        #: and its lead, as above.
        self._force = np.full(self.n, self.drive_force)
        self._lead_dv = np.full(self.n, self.lead_dv)
        # The drive: one kinematic control body per robot, joined by a velocity-only servo
        # (module docstring). Control bodies have no shape, so nothing collides with them.
        self.controls, self.joints = [], []
        #: robots whose joints have the drive's whole force this step (in contact: :meth:`_hold`)
        self._full, self._full_count = np.zeros(self.n, dtype=bool), 0
        for body in self.bodies:
            ctrl = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            ctrl.position = body.position
            joint = pymunk.PivotJoint(ctrl, body, (0.0, 0.0), (0.0, 0.0))
            joint.max_bias = 0.0
            joint.max_force = self.joint_force
            joint.collide_bodies = False
            space.add(ctrl, joint)
            self.controls.append(ctrl)
            self.joints.append(joint)
        for j, o in enumerate(level.obstacles):
            body = pymunk.Body(body_type=pymunk.Body.STATIC)
            if o.shape == "circle":
                body.position = (o.x, o.y)
                parts = [pymunk.Circle(body, o.radius)]
            elif o.shape == "polygon":  # pymunk collides convex shapes: one Poly per triangle
                parts = [pymunk.Poly(body, tri, radius=0.0) for tri in shapes.convex_parts(o.points)]
            else:  # a polyline wall: one capsule per piece
                parts = [pymunk.Segment(body, a, b, 0.5 * o.thickness) for a, b in zip(o.points, o.points[1:])]
            self._static(body, parts, OBSTACLE, j, ph)
        w, hgt, r = level.width, level.height, WALL_RADIUS
        walls = [((-r, -r), (-r, hgt + r)), ((w + r, -r), (w + r, hgt + r)),
                 ((-r, -r), (w + r, -r)), ((-r, hgt + r), (w + r, hgt + r))]
        for j, (a, b) in enumerate(walls):
            body = pymunk.Body(body_type=pymunk.Body.STATIC)
            self._static(body, [pymunk.Segment(body, a, b, r)], WALL, j, ph)

        # Contacts (pfarena.contacts): a collision handler's `begin` marks the substep and notes the
        # closing speed of the new pair; after that substep, and after every substep while pymunk
        # lists any arbiter, the space's arbiters are read in bulk, and at the end of the step all
        # the reads go to the contact book as arrays. A step without contacts costs nothing, and a
        # crowded one no Python call per touching pair.
        self.contacts = ContactBook(self.n, len(level.obstacles), len(walls))
        #: pairs that began to touch in this substep: (key, closing speed, body a, body b, normal x, y, 1/m_a + 1/m_b)
        self._begun: list[tuple] = []
        #: pairs that began in this step, once solved: (code, closing speed before, after, normal x, y, 1/m sum)
        self._new: list[tuple] = []
        self._obs: list[tuple] = []  # this step's arbiter reads: (substep, int bytes, float bytes)
        self._dirty = False
        self._t0, self._step_no = 0.0, 0
        for other in (ROBOT, OBSTACLE, WALL):
            space.on_collision(ROBOT, other, begin=self._begin)
        ids = np.array(sorted(self._g), dtype=np.uintp)
        self._ids_sorted = ids
        self._g_of_sorted = np.array([self._g[int(i)] for i in ids], dtype=np.int64)
        alay = pb.get_arbiter_layout(_ARB_FIELDS)
        self._arb_buf = pb.Buffer()
        self._arb_int = (alay.int_stride, alay[_AF.BODY_A_ID][0], alay[_AF.BODY_B_ID][0], alay[_AF.CONTACT_COUNT][0])
        self._arb_float = (alay.float_stride, alay[_AF.TOTAL_IMPULSE][0], alay[_AF.POINT_A_1][0],
                           alay[_AF.POINT_B_1][0], alay[_AF.DISTANCE_1][0])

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
        # Every body's velocity for the one bulk write per step (robots' and control bodies' set
        # there, the other bodies' written back unchanged). Positions are not written: a robot's is
        # where pymunk left it, and a control body's does not act on its robot (max_bias = 0 and
        # anchors at the centres: the joint's impulse depends on the velocities alone).
        rec = np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(-1, self._stride)
        self._ctrl_rec = rec[:, self._vel_slice].copy()  # C-contiguous, owned: the write buffer's storage
        wlay = pb.get_body_layout(_SET_FIELDS)
        assert (wlay.float_stride, wlay[pb.BodyFields.VELOCITY][0]) == (2, 0), "pymunk.batch layouts differ"
        self._ctrl_buf = pb.Buffer()
        self._ctrl_buf.set_float_buf(self._ctrl_rec)  # shared, not copied: a step writes _ctrl_rec in place
        radii = _sizes(level)
        #: Longest travel of any body in one substep (TUNNEL_FRACTION of the smallest radius).
        self.max_travel = TUNNEL_FRACTION * min(radii)
        self.last_substeps = self.substeps
        self._read()

    def _static(self, body, parts, kind: int, index: int, ph) -> None:
        for shape in parts:
            shape.elasticity, shape.friction = ph.elasticity, ph.friction
            shape.collision_type = kind
        self.space.add(body, *parts)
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
            self._begun.append((lo * self.contacts.G + hi, (va.x - vb.x) * nrm.x + (va.y - vb.y) * nrm.y, ba, bb,
                                nrm.x, nrm.y, inv_m))
        except Exception:  # noqa: BLE001 - never raise inside pymunk's step; the speed stays unknown (NaN)
            pass

    def _read_arbiters(self, k: int, n: int) -> bool:
        """After substep ``k`` of ``n``: keep a copy of the space's arbiters (one bulk read) for
        :meth:`_flush`, and note the solved closing speed of each pair that began in it (one
        Python step per new pair, none per touching pair). True if pymunk listed any arbiter."""
        self._dirty = False
        buf = self._arb_buf
        buf.clear()
        pb.get_space_arbiters(self.space, _ARB_FIELDS, buf)
        ints = bytes(buf.int_buf())  # copies: the buffer is reused by the next read
        if not ints:
            self._begun.clear()
            return False
        self._obs.append((k, ints, bytes(buf.float_buf())))
        if self._begun:
            for key, c0, ba, bb, nx, ny, inv_m in self._begun:
                va, vb = ba.velocity, bb.velocity
                self._new.append((key * (n + 1) + k, c0, (va.x - vb.x) * nx + (va.y - vb.y) * ny, nx, ny, inv_m))
            self._begun.clear()
        return True

    def _flush(self, n: int, h: float) -> None:
        """Hand the step's arbiter reads to the contact book in one batch: pairs (global indices),
        substeps, impulse magnitudes, depths, contact points and the impact speeds of new pairs
        (:meth:`_impact_speeds`)."""
        si, ia, ib, icount = self._arb_int
        sf, fimp, fpa, fpb, fd1 = self._arb_float
        obs = self._obs
        ints = np.frombuffer(b"".join(o[1] for o in obs), dtype=np.uintp).reshape(-1, si)
        floats = np.frombuffer(b"".join(o[2] for o in obs), dtype=np.float64).reshape(-1, sf)
        sub = np.repeat(np.array([o[0] for o in obs], dtype=np.int64),
                        np.array([len(o[1]) // (8 * si) for o in obs], dtype=np.int64))
        obs.clear()
        count = ints[:, icount]
        if not count.all():  # pymunk also lists the arbiters it keeps for a few substeps after a
            touch = np.flatnonzero(count)  # separation (its collision persistence), with no contact points
            ints, floats, sub = ints[touch], floats[touch], sub[touch]
        g = self._g_of_sorted[np.searchsorted(self._ids_sorted, ints[:, ia:ib + 1] if ib == ia + 1 else ints[:, [ia, ib]])]
        lo, hi = np.minimum(g[:, 0], g[:, 1]), np.maximum(g[:, 0], g[:, 1])
        # every shape is a circle or a thick segment: one contact point per touching pair
        depth = np.maximum(-floats[:, fd1], 0.0)
        jvec = floats[:, fimp:fimp + 2]
        imp = np.hypot(jvec[:, 0], jvec[:, 1])
        pts = floats[:, fpa:fpa + 2] + floats[:, fpb:fpb + 2]
        pts *= 0.5
        times = self._t0 + h * np.arange(n + 1)
        codes = speeds = None
        if self._new:
            codes, speeds = self._impact_speeds((lo * self.contacts.G + hi) * (n + 1) + sub, jvec)
        self.contacts.observe_step(lo, hi, sub, imp, depth, pts, times, self._step_no, codes, speeds)

    def _impact_speeds(self, obs_codes: np.ndarray, impulses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The impact speed of each pair that began in this step: the closing speed the contact
        itself had to stop. That is the closing speed the bodies brought into their first substep,
        unless their drives were already parting them within it: then it is the closing speed they
        would have had at its end without this contact's impulse (the solved closing speed plus the
        contact's normal impulse times ``1/m_a + 1/m_b``), which is <= 0 when the contact needed no
        impulse at all. ``obs_codes`` ``(K,)`` name every observation (pair and substep),
        ``impulses`` ``(K, 2)`` are their impulse vectors. Returns sorted codes and speeds."""
        rec = np.array(self._new, dtype=np.float64).reshape(-1, 6)
        codes = np.array([r[0] for r in self._new], dtype=np.int64)  # exact: float64 would round large codes
        self._new.clear()
        order = np.argsort(obs_codes)
        sc = obs_codes[order]
        if not len(sc):  # every listed arbiter had lost its contact points: no solved speed to read
            o = np.argsort(codes)
            return codes[o], np.full(len(codes), np.nan)
        at = np.minimum(np.searchsorted(sc, codes), len(sc) - 1)
        j = np.where(sc[at] == codes, order[at], -1)
        c0, c1, nx, ny, inv_m = rec[:, 1], rec[:, 2], rec[:, 3], rec[:, 4], rec[:, 5]
        jn = np.abs(impulses[j, 0] * nx + impulses[j, 1] * ny)
        speed = np.where(j >= 0, np.minimum(c0, c1 + jn * inv_m), np.nan)
        o = np.argsort(codes)
        return codes[o], speed[o]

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

    def bare_c_steps(self, steps: int) -> None:
        """:meth:`bare_steps` through chipmunk's own ``cpSpaceStep``, without pymunk's Python
        wrapper around it (its checks of new bodies and its deferred additions, removals and
        callbacks, none of which a stepped world has), as :meth:`step` calls it: what the physics
        itself costs, for the bench's batch ceiling."""
        step, ptr, h = _cp.cpSpaceStep, self._space_ptr, self.h
        for _ in range(steps * self.substeps):
            step(ptr, h)

    def substeps_for(self, velocity_command: np.ndarray) -> int:
        """Substeps for the next control step: the level's count, or more when a robot is (or is
        commanded to be) faster than ``max_step / dt`` (module docstring)."""
        v = self._vel
        if not self.n:
            return self.substeps
        fast = kernels.kernel("max_sq")
        if fast is not None:  # one compiled pass over both
            peak2 = fast(v, np.ascontiguousarray(velocity_command, dtype=np.float64))
        else:
            peak2 = float(np.max((np.einsum("ij,ij->i", v, v).max(),  # np.max keeps a NaN
                                  np.einsum("ij,ij->i", velocity_command, velocity_command).max())))
        if not math.isfinite(peak2):  # checked here, before anything reaches pymunk
            raise ValueError("World.step: the velocities (commanded or the robots') must be finite")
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

    def _lead(self, velocity_command: np.ndarray) -> np.ndarray:
        """The robots' velocities as the step begins: moved toward ``velocity_command`` by at most
        :attr:`lead_dv` (the first part of the step's drive, module docstring), except for robots
        in contact, whose joints then get the drive's whole force (:meth:`_hold`)."""
        v = self._vel
        held = self._hold()
        fast = kernels.kernel("lead")
        if fast is not None and np.shape(velocity_command) == v.shape:  # one compiled call (else numpy broadcasts)
            out = np.empty_like(v)
            c = np.ascontiguousarray(velocity_command, dtype=np.float64)
            mask = self._full if held is not None else kernels.NO_MASK
            return out if fast(v, c, self._lead_dv, mask, out) else velocity_command
        d = velocity_command - v
        gap = np.hypot(d[:, 0], d[:, 1])
        lead = self._lead_dv
        far = gap > lead
        if held is None and not np.count_nonzero(far):
            return velocity_command
        scale = np.ones_like(gap)
        scale[far] = lead[far] / gap[far]
        if held is not None:
            scale[held] = 0.0
        d *= scale[:, None]
        d += v
        return d

    def _hold(self) -> np.ndarray | None:
        """The robots touching something as the step begins (None if none). They get no lead: it
        would move them into the contact before pymunk's solver sees it. Their joints get the
        drive's whole force instead, so their drive, too, pushes with up to ``F dt`` per step; a
        joint's limit is written only when its robot's state changes."""
        book = self.contacts
        held = book.touching_robots() if book.touching else None
        if held is None and not self._full_count:
            return None
        want = np.zeros(self.n, dtype=bool)
        if held is not None:
            want[held] = True
        changed = np.flatnonzero(want != self._full)
        self._full = want
        self._full_count = int(np.count_nonzero(want))
        self._set_joints(changed)
        return held

    def _lead_of(self, force: float) -> float:
        """The lead of a drive of this force: ``F dt / ((n + 1) mass)``."""
        return force * self.dt / ((self.substeps + 1) * self.mass)

    def _set_joints(self, rows) -> None:
        """Write the force limit of these robots' joints: the whole drive while held, else its share."""
        for i in rows:
            self.joints[i].max_force = float(self._force[i] if self._full[i] else self._force[i] * self._share)

    def set_drive_force(self, robot: int, force: float) -> None:
        """Give robot ``robot`` (level order) a drive of its own: force limit ``force`` (> 0,
        finite) instead of :attr:`drive_force`, its lead scaled alike (module docstring)."""
        force = float(force)
        if not (math.isfinite(force) and force > 0.0):
            raise ValueError(f"drive force: must be a finite number > 0, got {force!r}")
        self._force[robot] = force
        self._lead_dv[robot] = self._lead_of(force)
        self._set_joints([robot])

    def step(self, velocity_command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one control step (``dt``) with each robot's drive servoing toward
        ``velocity_command`` ``(N, 2)`` units/s (finite: a NaN or an infinite value raises
        ValueError before anything is written).

        Returns the rows in :attr:`contacts` of the episodes that began, and of those that ended,
        during the step (read-only arrays; the same empty one on a step without a change).
        """
        n = self.substeps_for(velocity_command)  # first: it refuses a velocity that is not finite
        rec = self._ctrl_rec  # every body's velocity (static bodies' unchanged)
        rec[self._rows] = self._lead(velocity_command)
        rec[self._crows] = velocity_command
        pb.set_space_bodies(self.space, _SET_FIELDS, self._ctrl_buf)
        self.last_substeps = n
        h = self.dt / n
        book = self.contacts
        book.start_step()
        self._t0, self._step_no = self._step_no * self.dt, self._step_no + 1
        # chipmunk's own step, without pymunk's wrapper (a world adds and removes nothing once built,
        # and its collision callback only takes notes: the wrapper's checks of new bodies and its
        # deferred additions, removals and callbacks have nothing to do); the space is marked
        # locked while it steps, as the wrapper does, so that anything that tried would be deferred
        space, step, ptr = self.space, _cp.cpSpaceStep, self._space_ptr
        # arbiters are read after every substep from the first one in which a pair touches (or
        # began to) until pymunk lists none; the step's reads go to the book together
        listed = bool(book.touching)
        space._locked = True
        try:
            for k in range(1, n + 1):
                step(ptr, h)
                if listed or self._dirty:
                    listed = self._read_arbiters(k, n)
        finally:
            space._locked = False
        if self._obs or book.touching:
            self._flush(n, h)
        self._read()
        return book.step_changes()
