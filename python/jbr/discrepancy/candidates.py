"""The library of candidate effects (MODEL.md §8) as the discrepancy workflow sees them:
which Params fields each one adds, where its refit starts, and the signature a
researcher would recognise."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from .._estimation import DEFAULT_BOUNDS
from ..params import EFFECTS

__all__ = ["Candidate", "CANDIDATES", "FAMILIES"]


@dataclass(frozen=True)
class Candidate:
    """One §8 effect: ``switch`` are the fields set to switch it on at a typical
    magnitude (also the start of its refit), ``free`` the fields its refit adds,
    ``neutral`` their values at which the effect is off (or, for supply droop, as
    nearly off as the fit's bounds allow: the largest volume, refilled through the
    largest area): the nested model there reproduces the model it extends."""

    id: str
    switch: Mapping[str, float | bool]
    free: tuple[str, ...]
    signature: str
    neutral: Mapping[str, float] = field(default_factory=dict)


CANDIDATES: dict[str, Candidate] = {c.id: c for c in (
    Candidate("cross_leakage", {"leak_cross_area": 5e-7}, ("leak_cross_area",),
              "chamber pressures drift toward each other while the spool holds them "
              "apart (dwell), most where the pressure difference is large",
              {"leak_cross_area": 0.0}),
    Candidate("rod_leakage", {"leak_rod_area": 5e-7}, ("leak_rod_area",),
              "upper-chamber pressure sags toward atmosphere, above all while it is fed "
              "and high; the lower chamber follows only through the motion",
              {"leak_rod_area": 0.0}),
    Candidate("valve_dead_time", {"valve_dead_time": 3e-3}, ("valve_dead_time",),
              "every response starts a constant time late after each command edge, at "
              "every operating point", {"valve_dead_time": 0.0}),
    Candidate("coulomb_friction", {"coulomb_force": 8.0}, ("coulomb_force",),
              "a force residual that steps with the sign of the velocity: shorter "
              "strokes, earlier stops, a flat deficit in acceleration whatever the speed",
              {"coulomb_force": 0.0}),
    Candidate("supply_droop", {"supply_volume": 5e-4, "supply_area": 1e-5},
              ("supply_volume", "supply_area"),
              "the filling chamber rises slower than the regulator allows early in each "
              "stroke; stronger at high frequency and high feed pressure",
              {"supply_volume": DEFAULT_BOUNDS["supply_volume"][1],
               "supply_area": DEFAULT_BOUNDS["supply_area"][1]}),
    Candidate("tube_delay", {"tube_delay": True}, (),
              "the chamber pressures answer the valve a tube transit time late, at every "
              "edge and operating point"),
)}
assert set(CANDIDATES) == set(EFFECTS)
assert all(set(c.neutral) == set(c.free) for c in CANDIDATES.values())

#: Effects these data may not tell apart: reported as a family when both fit alike.
FAMILIES = {"delay": ("valve_dead_time", "tube_delay")}
