"""Fast construction of pfarena's frozen records (:class:`pfarena.sim.Snapshot`,
:class:`pfarena.controllers.base.TeamState`), which the loop builds every control step.

A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__``; for a record of
twenty fields that is a measurable part of a small team's step. :func:`maker` returns a function
that fills the instance's ``__dict__`` in one update instead: the same object, with the same
fields, the same frozenness (``__setattr__`` still refuses) and the same ``repr``.

>>> from dataclasses import dataclass, field
>>> @dataclass(frozen=True)
... class P:
...     x: int
...     y: int = 0
...     tags: dict = field(default_factory=dict)
>>> make = maker(P)
>>> make(1, 2)
P(x=1, y=2, tags={})
>>> make(1, 2) == P(1, 2)
True
"""

from __future__ import annotations

import dataclasses
from typing import Callable


def maker(cls) -> Callable:
    """``make(*values)``: an instance of the frozen dataclass ``cls`` from its ``__init__`` fields'
    values in declaration order; fields left out, and fields with ``init=False``, take their
    defaults (a ``default_factory`` is called each time). Only for classes without
    ``__post_init__`` or ``InitVar`` fields."""
    if not dataclasses.is_dataclass(cls) or hasattr(cls, "__post_init__"):
        raise TypeError(f"maker: {cls!r} is not a dataclass without __post_init__")
    fields = [f for f in dataclasses.fields(cls) if f.init]
    names = tuple(f.name for f in fields)
    defaults = [(f.name, f.default, f.default_factory) for f in fields]
    fixed = [(f.name, f.default, f.default_factory) for f in dataclasses.fields(cls) if not f.init]
    new = object.__new__

    def make(*values):
        if len(values) > len(names):
            raise TypeError(f"{cls.__name__}: {len(names)} fields, got {len(values)} values")
        obj = new(cls)
        d = obj.__dict__
        d.update(zip(names, values))
        for name, default, factory in defaults[len(values):]:
            if default is not dataclasses.MISSING:
                d[name] = default
            elif factory is not dataclasses.MISSING:
                d[name] = factory()
            else:
                raise TypeError(f"{cls.__name__}: missing a value for {name!r}")
        for name, default, factory in fixed:
            if default is not dataclasses.MISSING:
                d[name] = default
            elif factory is not dataclasses.MISSING:
                d[name] = factory()
        return obj

    return make
