"""The paper's controller behind the controller protocol: the potential field
(:class:`pfarena.controller.Controller`) and the escape from traps (:class:`pfarena.escape.Escape`).

:meth:`FieldController.command` runs the field's stages in the order the simulation always ran
them, on the arrays of a :class:`~pfarena.controllers.base.TeamState`: the escape's bookkeeping
for robots the stall detector flagged after the last step; the attractor terms of each robot's
mode; the gradient and the virtual repulsors; the clipped step and the arrival limit; the
escape's steering; the smoothing (``controller.smoothing``, below); zero for busy robots;
velocity = step / dt; the safety brake (as the level's ``controller.safety`` says).

Smoothing. The field's step is gradient descent with a unit gain, which is stable only where the
field's curvature is below 2 per world unit; the obstacles' and the robots' repulsion curve up to
about 4.5 (``obstacle_amplitude = 10``, ``sigma = 1``), so a robot passing them zigzags: on the
suite's levels 72 % of moving robot-steps reverse the last step's command. The command is therefore
``s * last + (1 - s) * step`` with ``s = controller.smoothing`` (0.5: 22 % reversals, and 29-55 %
more trips per robot on the suite than 0; docs/paper-notes.md has the table). The filter restarts
(the command is the step itself) when a robot's active target changes, so an arrival turns the
robot at once, and it holds zero for busy robots. The smoothed
command is held to the arrival limit again (``arrival_gain`` times the distance left), since a
lagging command would carry a robot past its target. It runs before the brake, so the brake's
bound holds for the smoothed command.
"""

from __future__ import annotations

import numpy as np

from .. import kernels
from ..controller import Controller
from ..escape import Escape
from ..level import Level
from .base import TeamState

#: A robot heading for a charger with less than this share of beta/alpha left never backs off in
#: the path escape (:meth:`pfarena.escape.Escape.steer`).
URGENT_SHARE = 0.5


class FieldController:
    """The potential-field controller of :mod:`pfarena.controller`, with its escape.

    Usable on its own: ``FieldController()`` is set up by the simulation that runs it
    (``setup(level, rng)``); ``FieldController(level, rng)`` is ready at once, e.g. to compute the
    field's commands for an environment. ``field`` and ``escape`` are the wrapped objects.
    """

    def __init__(self, level: Level | None = None, rng: np.random.Generator | None = None):
        self.field: Controller | None = None
        self.escape: Escape | None = None
        if level is not None:
            self.setup(level, np.random.default_rng(level.run.seed) if rng is None else rng)

    def setup(self, level: Level, rng: np.random.Generator) -> None:
        """Build the field and the escape for ``level``, drawing noise and escape headings from
        ``rng`` (the run's generator)."""
        from ..physics import drive_force

        self.field = Controller(level, accel=drive_force(level) / level.physics.robot_mass)
        self.escape = Escape(level, rng)
        self.rng = rng
        self.inv_dt = 1.0 / level.run.dt
        #: Battery (percent) below which a robot on its way to a charger has right of way in the
        #: path escape (:data:`URGENT_SHARE` of the level's beta/alpha).
        self.urgent = URGENT_SHARE * level.switch_threshold
        self.smoothing = level.controller.smoothing
        #: The last step's smoothed command (world units per step) and active targets, (N, 2) each.
        #: ``_last_step``: the step of the last state commanded (a smaller one starts a new run).
        self._last = self._last_target = self._last_step = None

    def _smoothing_from(self, target: np.ndarray, step_no: int | None):
        """``(last, before)``: the last step's command and targets to smooth this step's from, or
        ``(None, None)`` when nothing is smoothed (no smoothing, the first step, or the last call
        was not for the step before). Notes ``target`` and ``step_no`` for the next step."""
        fresh = True
        if step_no is not None:
            fresh = self._last_step is not None and step_no == self._last_step + 1
            self._last_step = step_no
        if not self.smoothing:
            return None, None
        last, before = self._last, self._last_target
        self._last_target = target.copy()
        if last is None or not fresh or last.shape != target.shape:  # (a team of another size: a new run)
            return None, None
        return last, before

    def _smooth(self, step: np.ndarray, positions: np.ndarray, target: np.ndarray,
                escaping: np.ndarray | None = None, step_no: int | None = None) -> np.ndarray:
        """``controller.smoothing`` (module docstring): the smoothed command for ``step`` ``(N, 2)``,
        held to the arrival limit again (a lagging command would carry a robot past its target),
        except for ``escaping`` robots (bool ``(N,)``), whose escape moves at full ``max_step``.
        ``step_no``: the control steps done so far; when the last call was not for the step before
        (the simulation was given commands of another controller meanwhile), nothing is smoothed."""
        last, before = self._smoothing_from(target, step_no)
        if last is None:
            return step
        s = self.smoothing
        # numpy's version of kernels._command_tail (tests/test_kernels.py compares them)
        out = s * last + (1.0 - s) * step
        ne = target != before
        if ne.any():  # a robot whose target changed starts from its new step
            moved = ne[:, 0] | ne[:, 1]
            out[moved] = step[moved]
        settled = self.field.settle(out, positions, target)
        if escaping is not None and np.count_nonzero(escaping):
            settled[escaping] = out[escaping]
        return settled

    def _tail(self, step: np.ndarray, settled: bool, escaping: np.ndarray | None, p: np.ndarray,
              target: np.ndarray, state: TeamState, any_busy: int) -> np.ndarray:
        """The command (units/s) from this step's ``step`` (world units; the raw ``-grad U``, or
        already clipped and steered when ``settled``): clipped unless ``settled``, smoothed
        (:meth:`_smooth`), zero for busy robots. One compiled call, or numpy's step by step."""
        fast = kernels.kernel("command_tail")
        if fast is None:
            cmd = step if settled else self.field.settle(step, p, target)
            cmd = self._smooth(cmd, p, target, escaping, state.step)
            if any_busy:
                cmd[state.busy] = 0.0
            if self.smoothing:
                self._last = cmd.copy()
            cmd *= self.inv_dt
            return cmd
        last, before = self._smoothing_from(target, state.step)
        use = last is not None
        c = self.field
        out_last, out = np.empty(step.shape), np.empty(step.shape)
        fast(np.ascontiguousarray(step, dtype=np.float64), not settled, np.ascontiguousarray(p, dtype=np.float64),
             np.ascontiguousarray(target, dtype=np.float64), last if use else step, before if use else step,
             float(self.smoothing), use, kernels.NO_MASK if escaping is None else escaping,
             state.busy if any_busy else kernels.NO_MASK, float(self.inv_dt), float(c.max_step), float(c.arrival_gain),
             out_last, out)
        if self.smoothing:
            self._last = out_last
        return out

    def prefetch(self, positions: np.ndarray) -> None:
        """Called by :class:`pfarena.sim.Simulation` at the start of a step this controller will
        command, with the robots' positions: a big team's field starts its neighbour searches on
        the background thread (:meth:`pfarena.controller.Controller.prefetch`)."""
        if self.field is not None:
            self.field.prefetch(positions)

    def command(self, state: TeamState) -> np.ndarray:
        """Velocities ``(N, 2)`` units/s for every robot (module docstring)."""
        if self.field is None:
            raise RuntimeError("FieldController: not set up; pass it to Simulation(controller=...) or "
                               "construct it as FieldController(level)")
        ctrl, esc = self.field, self.escape
        p = state.positions
        if self._last_step is not None and state.step < self._last_step:
            # an earlier step than the last one commanded: a new run (an environment's reset) with
            # this controller, which starts from no escape and nothing to smooth (_smooth notes the step)
            esc.reset()
            self._last = self._last_target = None
        # the escape's clock and starts, for what the stall detector saw after the last step
        esc.tick()
        if np.count_nonzero(state.stalled):
            esc.start(state.stalled & ~esc.active, p)
        pos, k, w = ctrl.attractors(state.task_positions, state.charger_positions, state.batteries,
                                    state.to_charger)
        target = pos[:, 0]
        any_busy = np.count_nonzero(state.busy)
        guided = esc.guide(p, target, ~state.busy if any_busy else None)
        if guided is not None:
            pos = pos.copy()
            pos[:, 0] = guided
        grad, rep = ctrl.gradients(p, pos, k, w, target)
        virtual = esc.gradient(p)
        if virtual is not None:
            grad += virtual
            rep += virtual
        step = ctrl.raw_step(grad, self.rng)
        escaping = esc.escaping()
        if escaping is not None:  # the escape steers the clipped step (the usual step has no escape)
            urgent = state.to_charger & (state.batteries < self.urgent)  # in a deadlock, the others make way
            step = esc.steer(ctrl.settle(step, p, target), rep, p, target, urgent)
        return ctrl.safe_velocity(self._tail(step, escaping is not None, escaping, p, target, state, any_busy))
