"""The registry of the candidate effects of MODEL.md §8: one entry per effect.

An entry holds everything the Python side needs to know about an effect apart from its
physics (which lives in the C++ kernel, ``cpp/include/jbr/effects.hpp`` and the table
``JBR_EFFECT_FIELDS`` there, and in ``tests/reference_model.py``):

- the :class:`jbr.Params` fields that switch it on, with their allowed range, unit and
  meaning (``Params`` declares each field by name and takes its metadata from here);
- the cross-field checks of those fields (run by ``Params`` on construction);
- their fit bounds and typical magnitudes (``jbr._estimation``: ``DEFAULT_BOUNDS``,
  ``SCALE``);
- how the discrepancy workflow tries it (``jbr.discrepancy.candidates``): the values
  that switch it on at a typical magnitude (also where its refit starts), the values
  at which the refitted model is the model it extends, the signature a researcher
  would recognise, and the family of effects the data may not tell apart.

Adding an effect: one :class:`Effect` here, one field line per new field in ``Params``,
one line per field in the C++ ``JBR_EFFECT_FIELDS`` table, and its physics in the
kernel and the test reference.

This module imports nothing from jbr, so every other module may use it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Effect", "EffectField", "REGISTRY", "effect_field", "effect_bounds",
           "effect_scales", "field_owner"]


@dataclass(frozen=True)
class EffectField:
    """One Params field of an effect: off at ``off``; allowed range ``[lo, hi]``;
    ``fit``: its bounds in a fit (None: not fitted, e.g. a switch); ``scale``: its
    typical magnitude inside the optimiser."""

    name: str
    unit: str
    doc: str
    lo: float = 0.0
    hi: float = math.inf
    kind: type = float
    off: float | bool = 0.0
    fit: tuple[float, float] | None = None
    scale: float | None = None


@dataclass(frozen=True)
class Effect:
    """One §8 effect (see the module docstring)."""

    id: str
    fields: tuple[EffectField, ...]
    switch: Mapping[str, float | bool]
    signature: str
    #: values of the fitted fields at which the effect is off, or as nearly off as the
    #: fit's bounds allow; default: each field's ``off``
    neutral: Mapping[str, float] = field(default_factory=dict)
    family: str | None = None
    #: cross-field checks, given the Params being built; raise ValueError naming fields
    check: Callable[[Any], None] | None = None

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    @property
    def free(self) -> tuple[str, ...]:
        """The fields a refit of this effect adds (those with fit bounds)."""
        return tuple(f.name for f in self.fields if f.fit is not None)

    def neutral_values(self) -> dict[str, float]:
        out = {f.name: float(f.off) for f in self.fields if f.fit is not None}
        out.update(self.neutral)
        return out


def _check_cross_leak(p: Any) -> None:
    a_l = math.pi * p.bore**2 / 4
    if p.leak_cross_area >= a_l:
        raise ValueError(f"leak_cross_area={p.leak_cross_area!r}: must be below the "
                         f"bore area {a_l:.4g} m^2")


def _check_droop(p: Any) -> None:
    if (p.supply_volume > 0) != (p.supply_area > 0):
        raise ValueError(
            f"supply_volume={p.supply_volume!r}, supply_area={p.supply_area!r}: "
            "supply droop needs both > 0 (or both 0 to switch it off)")


_SUPPLY_VOLUME_FIT = (5e-6, 5e-3)
_SUPPLY_AREA_FIT = (1e-8, 1e-4)

#: The effects, in MODEL.md §8 order.
REGISTRY: tuple[Effect, ...] = (
    Effect("cross_leakage",
           (EffectField("leak_cross_area", "m^2", "cross-piston leakage area", hi=1e-4,
                        fit=(0.0, 2e-5), scale=1e-6),),
           {"leak_cross_area": 5e-7},
           "chamber pressures drift toward each other while the spool holds them "
           "apart (dwell), most where the pressure difference is large",
           check=_check_cross_leak),
    Effect("rod_leakage",
           (EffectField("leak_rod_area", "m^2", "rod-seal leakage area", hi=1e-4,
                        fit=(0.0, 2e-5), scale=1e-6),),
           {"leak_rod_area": 5e-7},
           "upper-chamber pressure sags toward atmosphere, above all while it is fed "
           "and high; the lower chamber follows only through the motion"),
    Effect("valve_dead_time",
           (EffectField("valve_dead_time", "s", "delay from command change to spool motion",
                        hi=1.0, fit=(0.0, 0.05), scale=5e-3),),
           {"valve_dead_time": 3e-3},
           "every response starts a constant time late after each command edge, at "
           "every operating point", family="delay"),
    Effect("coulomb_friction",
           (EffectField("coulomb_force", "N", "Coulomb friction force", hi=1e5,
                        fit=(0.0, 500.0), scale=10.0),),
           {"coulomb_force": 8.0},
           "a force residual that steps with the sign of the velocity: shorter "
           "strokes, earlier stops, a flat deficit in acceleration whatever the speed"),
    Effect("supply_droop",
           (EffectField("supply_volume", "m^3", "feed volume between regulator and valve",
                        hi=10.0, fit=_SUPPLY_VOLUME_FIT, scale=2e-4),
            EffectField("supply_area", "m^2", "regulator refill orifice area", hi=1e-2,
                        fit=_SUPPLY_AREA_FIT, scale=5e-6)),
           {"supply_volume": 5e-4, "supply_area": 1e-5},
           "the filling chamber rises slower than the regulator allows early in each "
           "stroke; stronger at high frequency and high feed pressure",
           # off would be 0 (no droop) but the fit's bounds exclude 0: the largest
           # volume refilled through the largest area is the nearest to off
           neutral={"supply_volume": _SUPPLY_VOLUME_FIT[1], "supply_area": _SUPPLY_AREA_FIT[1]},
           check=_check_droop),
    Effect("tube_delay",
           (EffectField("tube_delay", "-", "delay valve flow by the sound-speed transit tube_l/c",
                        lo=0.0, hi=1.0, kind=bool, off=False),),
           {"tube_delay": True},
           "the chamber pressures answer the valve a tube transit time late, at every "
           "edge and operating point", family="delay"),
)

_FIELDS = {f.name: f for e in REGISTRY for f in e.fields}


def field_owner(name: str) -> Effect | None:
    """The effect a Params field belongs to, or None for a base-model field."""
    for e in REGISTRY:
        if name in e.field_names:
            return e
    return None


def effect_field(name: str) -> EffectField:
    """The registry entry of one effect field (KeyError if it is not one)."""
    return _FIELDS[name]


def effect_bounds() -> dict[str, tuple[float, float]]:
    """Fit bounds of every fitted effect field."""
    return {f.name: f.fit for f in _FIELDS.values() if f.fit is not None}


def effect_scales() -> dict[str, float]:
    """Typical magnitudes of every fitted effect field."""
    return {f.name: f.scale for f in _FIELDS.values() if f.scale is not None}
