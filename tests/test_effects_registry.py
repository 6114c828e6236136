"""The effect registry (jbr/_effects.py) is the one table of the §8 effects: Params, the
fit's bounds and scales, the discrepancy candidates and the kernel's field table all
follow it, and every entry is wired to physics the kernel actually has."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import jbr
from jbr import _core
from jbr._effects import REGISTRY, effect_field, field_owner
from jbr._estimation import DEFAULT_BOUNDS, SCALE
from jbr.discrepancy.candidates import CANDIDATES, FAMILIES

IDS = [e.id for e in REGISTRY]


def test_every_consumer_follows_the_registry():
    fields = {f.name: f for f in dataclasses.fields(jbr.Params)}
    assert list(jbr.EFFECTS) == IDS
    assert set(_core.EFFECT_FIELDS) == {n for e in REGISTRY for n in e.field_names}
    for e in REGISTRY:
        assert jbr.EFFECTS[e.id] == e.field_names
        c = CANDIDATES[e.id]
        assert (c.free, dict(c.switch), c.signature) == (e.free, dict(e.switch), e.signature)
        for f in e.fields:
            md = fields[f.name].metadata
            assert (md["unit"], md["doc"]) == (f.unit, f.doc)
            assert fields[f.name].default == f.off
            assert field_owner(f.name) is e
            if f.fit is not None:
                assert DEFAULT_BOUNDS[f.name] == f.fit
                assert SCALE[f.name] == f.scale
    assert FAMILIES == {"delay": ("valve_dead_time", "tube_delay")}
    assert field_owner("cf") is None


def test_ranges_come_from_the_registry():
    f = effect_field("coulomb_force")
    with pytest.raises(ValueError, match=r"coulomb_force=200000\.0: must be finite and in"):
        jbr.Params(coulomb_force=2 * f.hi)
    with pytest.raises(ValueError, match=r"leak_cross_area=9e-05: must be below the bore"):
        jbr.Params(leak_cross_area=9e-5, bore=0.0105, rod_d=0.002)
    with pytest.raises(ValueError, match="supply droop needs both"):
        jbr.Params(supply_volume=1e-4)


def _z(p: jbr.Params) -> np.ndarray:
    return jbr.simulate(p, t_end=0.4).z


@pytest.mark.parametrize("eid", IDS)
def test_switch_changes_the_motion_and_neutral_restores_it(eid):
    """Each entry reaches physics: switched on at its typical magnitude the motion
    changes; at its neutral values (where off is inside the fit's bounds) the nested
    model is the base model, bit for bit."""
    e = next(e for e in REGISTRY if e.id == eid)
    base = jbr.Params(tube_l=2.0)  # a long tube, so the delay is several steps
    z0 = _z(base)
    on = base.replace(**e.switch)
    assert on.effects == (eid,)
    assert np.abs(_z(on) - z0).max() > 1e-4  # > 0.1 mm within 0.4 s
    neutral = e.neutral_values()
    if neutral and all(neutral[f.name] == f.off for f in e.fields if f.fit is not None):
        np.testing.assert_array_equal(_z(on.replace(**neutral)), z0)
