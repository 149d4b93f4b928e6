"""pfarena: a 2D multi-robot simulator for battery-aware potential-field control, on pymunk.

Start with :func:`pfarena.level.load_level` and :class:`pfarena.sim.Simulation`; the command
line is ``pfarena play levels/paper.json --frames out/``.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
