"""The library of candidate effects (MODEL.md §8) as the discrepancy workflow sees them:
which Params fields each one adds, where its refit starts, and the signature a
researcher would recognise. Built from the effect registry (jbr/_effects.py)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from .._effects import REGISTRY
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


CANDIDATES: dict[str, Candidate] = {
    e.id: Candidate(e.id, dict(e.switch), e.free, e.signature, e.neutral_values())
    for e in REGISTRY
}
assert set(CANDIDATES) == set(EFFECTS)
assert all(set(c.neutral) == set(c.free) for c in CANDIDATES.values())

#: Effects these data may not tell apart: reported as a family when both fit alike.
FAMILIES: dict[str, tuple[str, ...]] = {}
for _e in REGISTRY:
    if _e.family is not None:
        FAMILIES[_e.family] = (*FAMILIES.get(_e.family, ()), _e.id)
