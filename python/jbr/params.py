"""Model parameters of the JBR piston (MODEL.md §2), SI units, validated on construction."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ._effects import REGISTRY, effect_field
from ._rig import read_rig, rig_text

__all__ = [
    "Params",
    "psig",
    "to_psig",
    "PSI",
    "GAMMA",
    "R_AIR",
    "OMEGA",
    "C1",
    "C2",
    "G_ACC",
    "MU_AIR",
    "EFFECTS",
    "lab_units",
]

PSI = 6894.757293168361  # Pa per psi
GAMMA = 1.4  # heat-capacity ratio of air
R_AIR = 287.0  # J/(kg K)
G_ACC = 9.81  # m/s^2
MU_AIR = 1.81e-5  # Pa s
OMEGA = (2.0 / (GAMMA + 1.0)) ** (GAMMA / (GAMMA - 1.0))  # critical pressure ratio, eq. 3-6c
C1 = math.sqrt(GAMMA / R_AIR * (2.0 / (GAMMA + 1.0)) ** ((GAMMA + 1.0) / (GAMMA - 1.0)))
C2 = math.sqrt(2.0 * GAMMA / (R_AIR * (GAMMA - 1.0)))

#: The candidate effects of MODEL.md §8: id -> the Params fields that switch it on
#: (from the effect registry, jbr/_effects.py).
EFFECTS: dict[str, tuple[str, ...]] = {e.id: e.field_names for e in REGISTRY}


def psig(x: Any) -> Any:
    """Gauge pressure in psi -> Pa (gauge); floats and NumPy arrays.
    ``jbr.psig(25)`` is the default feed."""
    if hasattr(x, "__len__") or hasattr(x, "shape"):
        import numpy as np

        return np.asarray(x, dtype=float) * PSI
    return float(x) * PSI


def to_psig(pa: Any) -> Any:
    """Gauge pressure in Pa -> psi (works on floats and NumPy arrays)."""
    return pa / PSI


def _f(default: float, lo: float, hi: float, unit: str, doc: str, *,
       lo_open: bool = False, hi_open: bool = False) -> Any:
    return field(default=default, metadata=dict(lo=lo, hi=hi, unit=unit, doc=doc,
                                                lo_open=lo_open, hi_open=hi_open))


def _effect(name: str) -> Any:
    """A §8 effect field: off by default, its range, unit and meaning from the registry."""
    e = effect_field(name)
    if e.kind is bool:
        return field(default=bool(e.off), metadata=dict(unit=e.unit, doc=e.doc, effect=True))
    return field(default=float(e.off), metadata=dict(lo=e.lo, hi=e.hi, unit=e.unit, doc=e.doc,
                                                     lo_open=False, hi_open=False, effect=True))


@dataclass(frozen=True)
class Params:
    """One parameter set of the JBR piston model (MODEL.md §2).

    All fields are SI; pressures are absolute except ``p_feed`` (gauge, Pa). Every
    field is checked on construction: a ``ValueError`` names the field, its value and
    the allowed range. Use :func:`psig` for lab units, ``params.replace(**changes)`` to
    derive a new set.
    """

    p_feed: float = _f(25 * PSI, 0.0, 1.5e6, "Pa (gauge)", "regulated feed pressure", lo_open=True)
    frequency: float = _f(5.3, 0.0, 100.0, "Hz", "relay frequency", lo_open=True)
    duty: float = _f(0.5, 0.0, 1.0, "-", "fraction of each period UP is commanded",
                     lo_open=True, hi_open=True)
    m_load: float = _f(3.951, 0.0, 1000.0, "kg", "weight load: plate + vessel + solids")
    m_piston: float = _f(0.5, 0.0, 100.0, "kg", "moving block and rods", lo_open=True)
    cf: float = _f(0.8, 0.0, 2.0, "-", "empirical mass-flow coefficient", lo_open=True)
    lv: float = _f(0.5, 0.0, 50.0, "m", "empirical virtual-tube length")
    fric_beta: float = _f(30.0, 0.0, 1e5, "N/(m/s)^alpha", "kinetic friction coefficient")
    fric_alpha: float = _f(1.0, 0.0, 3.0, "-", "kinetic friction exponent", lo_open=True)
    bore: float = _f(0.0508, 0.0, 1.0, "m", "cylinder bore", lo_open=True)
    stroke: float = _f(0.3048, 0.0, 5.0, "m", "cylinder stroke", lo_open=True)
    rod_d: float = _f(0.00794, 0.0, 1.0, "m", "rod diameter")
    n_rods: int = _f(2, 0, 8, "-", "number of rods (upper side)")
    z0_lower: float = _f(0.005, 0.0, 1.0, "m", "inactive length, lower end")
    z0_upper: float = _f(0.005, 0.0, 1.0, "m", "inactive length, upper end")
    tube_d: float = _f(0.009525, 0.0, 0.1, "m", "tube inner diameter", lo_open=True)
    tube_l: float = _f(0.5, 0.0, 50.0, "m", "tube length (one per chamber)")
    port_d: float = _f(0.004, 0.0, 0.1, "m", "cylinder port bore", lo_open=True)
    valve_rh: float = _f(0.00635, 0.0, 0.05, "m", "valve port radius", lo_open=True)
    spool_travel: float = _f(0.017, 0.01065, 0.017, "m", "spool stroke (Table 3-2 spans 0-17 mm)",
                             lo_open=True)
    spool_time: float = _f(0.030, 0.0, 1.0, "s", "time for a full spool stroke", lo_open=True)
    k_in: float = _f(1.4, 1.0, 1.67, "-", "polytropic exponent, charging")
    k_out: float = _f(1.0, 1.0, 1.67, "-", "polytropic exponent, discharging")
    k_vol: float = _f(1.2, 1.0, 1.67, "-", "polytropic exponent, volume change")
    r_lin: float = _f(0.999, 0.0, 1.0, "-", "pressure ratio above which psi is linear",
                      lo_open=True)
    stop_k: float = _f(5e6, 0.0, 1e10, "N/m", "end-stop contact stiffness", lo_open=True)
    stop_c: float = _f(2000.0, 0.0, 1e7, "N s/m", "end-stop contact damping")
    v_eps: float = _f(1e-3, 0.0, 1.0, "m/s", "velocity scale smoothing sign(v)", lo_open=True)
    flow_law: str = field(default="nozzle", metadata=dict(
        choices=("nozzle", "iso6358"), unit="-", doc="flow law: eq. 3-7 or ISO 6358"))
    iso_b: float = _f(OMEGA, 0.0, 1.0, "-", "critical pressure ratio of ISO 6358",
                      lo_open=True, hi_open=True)
    T: float = _f(293.15, 200.0, 400.0, "K", "lab temperature")
    p_atm: float = _f(101325.0, 5e4, 1.2e5, "Pa", "atmospheric pressure")
    # candidate effects (MODEL.md §8), all off by default; one entry each in the effect
    # registry (jbr/_effects.py), which holds their ranges, checks and fit settings
    leak_cross_area: float = _effect("leak_cross_area")
    leak_rod_area: float = _effect("leak_rod_area")
    valve_dead_time: float = _effect("valve_dead_time")
    coulomb_force: float = _effect("coulomb_force")
    supply_volume: float = _effect("supply_volume")
    supply_area: float = _effect("supply_area")
    tube_delay: bool = _effect("tube_delay")

    def __post_init__(self) -> None:
        for f in fields(self):
            self._set_checked(f, getattr(self, f.name))
        self._check_relations()

    def _set_checked(self, f: dataclasses.Field, v: Any) -> None:
        """Check one field's value and store it as its declared type."""
        _check_field(f, v)
        if f.type in ("float", float):
            v = float(v)
        elif f.type in ("int", int):
            v = int(v)
        elif f.type in ("bool", bool):
            v = bool(v)
        object.__setattr__(self, f.name, v)

    def _check_relations(self) -> None:
        """The checks that involve more than one field."""
        a_l = math.pi * self.bore**2 / 4
        a_r = self.n_rods * math.pi * self.rod_d**2 / 4
        if not a_r < a_l:
            raise ValueError(
                f"rod_d={self.rod_d!r} with n_rods={self.n_rods!r}: the rods' area "
                f"{a_r:.4g} m^2 must be smaller than the bore area {a_l:.4g} m^2")
        if a_l * min(self.z0_lower, self.z0_upper) + math.pi * self.tube_d**2 / 4 * (
                self.tube_l + self.lv) <= 0:
            raise ValueError(
                f"z0_lower={self.z0_lower!r}, z0_upper={self.z0_upper!r}, tube_l={self.tube_l!r}, "
                f"lv={self.lv!r}: a chamber would have zero volume at its end stop; make the "
                "inactive length or the (virtual) tube positive")
        b = self.iso_b if self.flow_law == "iso6358" else OMEGA
        if not self.r_lin > b:
            raise ValueError(
                f"r_lin={self.r_lin!r}: must lie in ({b:.6g}, 1], above the critical "
                f"pressure ratio of the {self.flow_law!r} law")
        for effect in REGISTRY:
            if effect.check is not None:
                effect.check(self)

    # ------------------------------------------------------------------ helpers
    def replace(self, **changes: Any) -> Params:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - set(FIELD_NAMES)
        if unknown:
            raise ValueError(f"unknown Params field(s) {sorted(unknown)}; "
                             f"known fields: {', '.join(FIELD_NAMES)}")
        # the other fields were checked when self was made: check the changed ones and
        # the relations (a fit makes thousands of copies; checking all ~50 fields of
        # each was a tenth of its time)
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        for name, v in changes.items():
            out._set_checked(FIELDS[name], v)
        out._check_relations()
        return out

    def to_dict(self) -> dict[str, Any]:
        """Field name -> value (JSON-serialisable)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Params:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        unknown = set(d) - set(FIELD_NAMES)
        if unknown:
            raise ValueError(f"unknown Params field(s) {sorted(unknown)}; "
                             f"known fields: {', '.join(FIELD_NAMES)}")
        return cls(**dict(d))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_toml(cls, path: str | Path) -> Params:
        """A rig file: one key per field (SI; ``p_feed`` gauge), every field optional
        (the default otherwise). A quantity may be a string with a unit, e.g.
        ``p_feed = "25 psig"``, ``bore = "2 in"``, ``spool_time = "30 ms"``. Unknown keys
        and bad values give the same errors as ``Params(...)``, with the file named."""
        values, _ = read_rig(path, FIELDS)
        try:
            return cls.from_dict(values)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"rig file {str(path)!r}: {exc}") from None

    def to_toml(self, path: str | Path) -> Path:
        """Write every field as a rig file (SI, units and meanings as comments), readable
        by :meth:`from_toml`; returns the path."""
        out = Path(path)
        out.write_text(rig_text(self), encoding="utf-8")
        return out

    @classmethod
    def from_json(cls, s: str) -> Params:
        return cls.from_dict(json.loads(s))

    @property
    def effects(self) -> tuple[str, ...]:
        """Ids of the §8 candidate effects switched on in this set."""
        on = []
        for eid, names in EFFECTS.items():
            vals = [getattr(self, n) for n in names]
            if all(bool(v) and v > 0 for v in vals):
                on.append(eid)
        return tuple(on)

    @property
    def period(self) -> float:
        """1 / frequency, s."""
        return 1.0 / self.frequency

    def describe(self) -> str:
        """A table of all fields with units."""
        rows = []
        for f in fields(self):
            v = getattr(self, f.name)
            rows.append(f"{f.name:16s} {v!s:>14s}  {f.metadata.get('unit', '')}")
        return "\n".join(rows)


FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Params))
FIELDS = {f.name: f for f in fields(Params)}
# every registry field is a Params field declared with _effect, and no other is
_declared = {f.name for f in fields(Params) if f.metadata.get("effect")}
if _declared != {n for e in REGISTRY for n in e.field_names}:  # pragma: no cover
    raise ImportError(f"Params effect fields {sorted(_declared)} differ from the effect "
                      "registry (jbr/_effects.py)")


def field_info(name: str) -> dict[str, Any]:
    """Metadata (unit, doc, range) of a Params field; ValueError if unknown."""
    if name not in FIELDS:
        raise ValueError(f"unknown Params field {name!r}; known fields: {', '.join(FIELD_NAMES)}")
    return dict(FIELDS[name].metadata)


def _check_field(f: dataclasses.Field, v: Any) -> None:
    md = f.metadata
    name = f.name
    if "choices" in md:
        if v not in md["choices"]:
            raise ValueError(f"{name}={v!r}: must be one of {md['choices']}")
        return
    if f.type in ("bool", bool):
        if not isinstance(v, (bool, int)) or v not in (0, 1, True, False):
            raise ValueError(f"{name}={v!r}: must be True or False")
        return
    if isinstance(v, bool) or (not isinstance(v, (int, float)) and not hasattr(v, "__float__")):
        raise ValueError(f"{name}={v!r}: must be a real number ({md['unit']})")
    x = float(v)
    if f.type in ("int", int) and x != int(x):
        raise ValueError(f"{name}={v!r}: must be an integer")
    lo, hi = md["lo"], md["hi"]
    lo_ok = x > lo if md["lo_open"] else x >= lo
    hi_ok = x < hi if md["hi_open"] else x <= hi
    if not math.isfinite(x) or not (lo_ok and hi_ok):
        lb = "(" if md["lo_open"] else "["
        rb = ")" if md["hi_open"] else "]"
        raise ValueError(f"{name}={v!r}: must be finite and in {lb}{lo:g}, {hi:g}{rb} "
                         f"{md['unit']} ({md['doc']})")


# lab units for coordinates: field -> (unit name, SI value per lab unit)
_LAB = {"p_feed": ("psig", PSI), "p_atm": ("kPa", 1e3), "m_load": ("kg", 1.0),
        "m_piston": ("kg", 1.0), "frequency": ("Hz", 1.0)}
for _name in ("bore", "stroke", "rod_d", "z0_lower", "z0_upper", "tube_d", "port_d", "valve_rh",
              "spool_travel"):
    _LAB[_name] = ("mm", 1e-3)
for _name in ("spool_time", "valve_dead_time"):
    _LAB[_name] = ("ms", 1e-3)


def lab_units(field: str) -> tuple[str, float]:
    """(lab unit, SI per lab unit) of a Params field, e.g. ("psig", 6894.76)."""
    if field in _LAB:
        return _LAB[field]
    return FIELDS[field].metadata.get("unit", "-"), 1.0
