"""Fast construction of the frozen records (pfarena.records) gives the objects their constructors do."""

from __future__ import annotations

import dataclasses
import doctest

import numpy as np
import pytest

from pfarena import records
from pfarena.sim import Event, Snapshot


def test_records_doctest():
    assert doctest.testmod(records).failed == 0


def test_made_snapshot_is_the_constructed_one():
    arrays = [np.arange(4.0).reshape(2, 2), np.zeros((2, 2)), np.array([50.0, 60.0]), np.zeros(2, dtype=np.int8),
              np.array([1, 2]), np.array([0.5, 0.25])]
    pos, vel, bat, modes, targets, odo = arrays
    events = (Event(3, "goal", "r1", "g1"),)
    want = Snapshot(3, 0.3, pos, vel, bat, modes, targets, odo, events)
    got = records.maker(Snapshot)(3, 0.3, pos, vel, bat, modes, targets, odo, events)
    assert type(got) is Snapshot and repr(got) == repr(want)
    assert [f.name for f in dataclasses.fields(got)] == [f.name for f in dataclasses.fields(want)]
    for f in dataclasses.fields(want):
        a, b = getattr(got, f.name), getattr(want, f.name)
        assert (a is b) or (np.array_equal(a, b) and a.dtype == b.dtype), f.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.step = 4


def test_maker_refuses_what_it_cannot_build():
    @dataclasses.dataclass(frozen=True)
    class Checked:
        x: int

        def __post_init__(self):
            pass

    with pytest.raises(TypeError):
        records.maker(Checked)
    make = records.maker(Snapshot)
    with pytest.raises(TypeError, match="missing a value for 'positions'"):
        make(1, 0.1)
    with pytest.raises(TypeError, match="fields"):
        make(*range(20))


def test_fields_outside_init_take_their_defaults():
    @dataclasses.dataclass(frozen=True)
    class WithFixed:
        x: int
        seen: list = dataclasses.field(default_factory=list, init=False)
        tag: str = dataclasses.field(default="t", init=False)

    got = records.maker(WithFixed)(3)
    assert got == WithFixed(3) and got.seen == [] and got.tag == "t"
    assert got.seen is not records.maker(WithFixed)(3).seen
