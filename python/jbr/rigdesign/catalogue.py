"""Component catalogues for rig design: cylinders, tubing and valves in a TOML file, the
ISO 6358 valve data converted to the model's ``cf`` and ``iso_b`` (MODEL.md §4.2), and
the designs they make, each a :class:`jbr.Params`."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._rig import parse_quantity, read_toml
from ..params import C1, FIELDS, Params

__all__ = ["Cylinder", "Tube", "Valve", "ValveModel", "Design", "Catalogue",
           "read_catalogue", "builtin_catalogue", "valve_model", "full_opening_area",
           "RHO0", "T0", "SONIC_CONDUCTANCE_UNIT"]

#: ISO 6358 reference density and temperature (MODEL.md §4.2), kg/m^3 and K.
RHO0 = 1.185
T0 = 293.15
#: Sonic conductance as makers publish it: dm^3/(s bar) (ANR) -> m^3/(s Pa).
SONIC_CONDUCTANCE_UNIT = 1e-3 / 1e5
#: Table 3-2 (MODEL.md §3): the inflow passage's effective opening at full spool travel
#: (x = 17 mm) is 17 − 10.65 mm, whatever the port radius (absolute millimetres).
_H_FULL = 0.017 - 0.01065


@dataclass(frozen=True)
class Cylinder:
    """A double-acting cylinder: bore, stroke, rods (diameter and count on the upper
    side), moving mass and port bore, SI."""

    name: str
    bore: float
    stroke: float
    rod_d: float
    n_rods: int
    m_piston: float
    port_d: float


@dataclass(frozen=True)
class Tube:
    """Tubing of one inner diameter, in each of the lengths offered (one per chamber), m."""

    name: str
    d: float
    lengths: tuple[float, ...]


@dataclass(frozen=True)
class Valve:
    """A 5/2 valve as its maker publishes it: ISO 6358 sonic conductance ``C``
    (m^3/(s Pa); catalogues give dm^3/(s bar)), critical ratio ``b``, and the port
    radius of the model's spool passage (``valve_rh``), m."""

    name: str
    C: float
    b: float
    port_radius: float


@dataclass(frozen=True)
class ValveModel:
    """A valve in the model's terms (MODEL.md §4.2): ``cf`` and ``iso_b`` such that the
    full-open inflow passage of area ``area`` (m^2) chokes at the catalogue's flow,
    ρ0·C·pu·√(T0/T)."""

    cf: float
    iso_b: float
    area: float


@dataclass(frozen=True)
class Design:
    """One combination of catalogue components: its name, the parts and the rig."""

    name: str
    cylinder: Cylinder
    tube: Tube
    tube_l: float
    valve: Valve
    valve_model: ValveModel
    params: Params
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class Catalogue:
    """Cylinders, tubes and valves, and the rig fields they do not set (``base``).
    :meth:`designs` is their cartesian product."""

    cylinders: tuple[Cylinder, ...]
    tubes: tuple[Tube, ...]
    valves: tuple[Valve, ...]
    base: Params = field(default_factory=Params)
    source: str = ""

    def __len__(self) -> int:
        return len(self.cylinders) * sum(len(t.lengths) for t in self.tubes) * len(self.valves)

    def designs(self) -> list[Design]:
        """Every cylinder × tube × length × valve as a :class:`Design`. ValueError
        naming the design when the combination is not a valid rig."""
        out = []
        for cyl, tube, valve in itertools.product(self.cylinders, self.tubes, self.valves):
            for length in tube.lengths:
                out.append(make_design(self.base, cyl, tube, length, valve))
        return out


def full_opening_area(port_radius: float) -> float:
    """Uncovered area of the inflow passage at full spool travel (MODEL.md §3, Table
    3-2 and eq. 3-11), m^2: the circular segment of height 17 − 10.65 mm of a port of
    radius ``port_radius`` (the whole port when that height reaches its diameter)."""
    rh, h = port_radius, _H_FULL
    if h >= 2 * rh:
        return math.pi * rh**2
    return rh**2 * math.acos((rh - h) / rh) - (rh - h) * math.sqrt(h * (2 * rh - h))


def valve_model(valve: Valve, T: float = T0) -> ValveModel:
    """ISO 6358 data (C, b) -> the model's ``cf``, ``iso_b`` at full opening (MODEL.md
    §4.2): C = cf·A·C1/(ρ0·√T0) with A the full-open inflow area of the valve's port,
    so the model's choked flow cf·A·C1·pu/√T equals the catalogue's ρ0·C·pu·√(T0/T);
    iso_b = b. ValueError naming the valve when cf would leave (0, 2]."""
    area = full_opening_area(valve.port_radius)
    cf = valve.C * RHO0 * math.sqrt(T0) / (area * C1)
    lo, hi = FIELDS["cf"].metadata["lo"], FIELDS["cf"].metadata["hi"]
    if not lo < cf <= hi:
        raise ValueError(
            f"valve {valve.name!r}: C = {valve.C / SONIC_CONDUCTANCE_UNIT:.4g} dm^3/(s bar) "
            f"through a port of radius {valve.port_radius * 1e3:.4g} mm (full-open area "
            f"{area * 1e6:.4g} mm^2) needs cf = {cf:.4g}, outside ({lo:g}, {hi:g}]; give "
            "the valve a port_radius that matches its size")
    return ValveModel(cf=cf, iso_b=valve.b, area=area)


def make_design(base: Params, cyl: Cylinder, tube: Tube, length: float,
                valve: Valve) -> Design:
    """The rig of one combination of parts: ``base`` with the cylinder's, tube's and
    valve's fields (the valve through :func:`valve_model`, ``flow_law = "iso6358"``)."""
    vm = valve_model(valve, base.T)
    name = f"{cyl.name} | {tube.name} x {length:g} m | {valve.name}"
    try:
        p = base.replace(bore=cyl.bore, stroke=cyl.stroke, rod_d=cyl.rod_d, n_rods=cyl.n_rods,
                         m_piston=cyl.m_piston, port_d=cyl.port_d, tube_d=tube.d, tube_l=length,
                         valve_rh=valve.port_radius, flow_law="iso6358", iso_b=vm.iso_b,
                         cf=vm.cf)
    except ValueError as exc:
        raise ValueError(f"design {name!r}: {exc}") from None
    notes = []
    a_tube = math.pi * tube.d**2 / 4
    if a_tube < vm.area:
        notes.append(f"the tube's bore ({a_tube * 1e6:.3g} mm^2) is smaller than the valve's "
                     f"full opening ({vm.area * 1e6:.3g} mm^2): the valve's flow is capped "
                     "by the tube (MODEL.md §3)")
    return Design(name=name, cylinder=cyl, tube=tube, tube_l=length, valve=valve,
                  valve_model=vm, params=p, notes=tuple(notes))


# --------------------------------------------------------------------------- parsing
_KEYS = {
    "cylinder": {"name": None, "bore": "m", "stroke": "m", "rod_d": "m", "n_rods": "-",
                 "m_piston": "kg", "port_d": "m"},
    "tube": {"name": None, "d": "m", "lengths": "m"},
    "valve": {"name": None, "C": "-", "b": "-", "port_radius": "m"},
}
_REQUIRED = {"cylinder": ("bore", "stroke", "rod_d"), "tube": ("d", "lengths"),
             "valve": ("C", "b", "port_radius")}
_DEFAULTS = {"n_rods": 1, "m_piston": None, "port_d": None}


def _number(where: str, key: str, v: Any, unit: str) -> float:
    if isinstance(v, str) and unit not in ("-", None):
        v = parse_quantity(f"{where}: {key}", v, unit)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{where}: {key}={v!r}: must be a number"
                         + (f" in {unit} or a string with a unit, e.g. \"2 in\"" if unit != "-"
                            else ""))
    x = float(v)
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{where}: {key}={v!r}: must be a positive, finite size"
                         + (f" ({unit})" if unit != "-" else ""))
    return x


def _entries(raw: dict[str, Any], kind: str, src: str) -> list[dict[str, Any]]:
    items = raw.get(kind, [])
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ValueError(f"catalogue {src}: [[{kind}]] must be an array of tables "
                         f"([[{kind}]] entries)")
    out = []
    for k, item in enumerate(items):
        where = f"catalogue {src}: {kind} {k + 1}"
        if "name" in item:
            where += f" ({item['name']!r})"
        unknown = sorted(set(item) - set(_KEYS[kind]))
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: "
                             f"{', '.join(_KEYS[kind])}")
        missing = [key for key in _REQUIRED[kind] if key not in item]
        if missing:
            raise ValueError(f"{where}: missing key(s) {missing}")
        vals: dict[str, Any] = {"name": str(item.get("name", f"{kind} {k + 1}"))}
        for key, unit in _KEYS[kind].items():
            if key == "name" or key not in item:
                continue
            v = item[key]
            if key == "lengths":
                v = v if isinstance(v, list) else [v]
                if not v:
                    raise ValueError(f"{where}: lengths is empty; give at least one length")
                vals[key] = tuple(_number(where, "lengths", x, unit) for x in v)
            elif key == "n_rods":
                if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 8:
                    raise ValueError(f"{where}: n_rods={v!r}: must be a whole number in 0..8")
                vals[key] = v
            else:
                vals[key] = _number(where, key, v, unit)
        out.append(vals)
    return out


def parse_catalogue(raw: dict[str, Any], src: str = "<dict>") -> Catalogue:
    """A catalogue from its TOML tables (see :func:`read_catalogue`)."""
    unknown = sorted(set(raw) - {"cylinder", "tube", "valve", "base"})
    if unknown:
        raise ValueError(f"catalogue {src}: unknown key(s) {unknown}; allowed: [[cylinder]], "
                         "[[tube]], [[valve]] and [base]")
    base_raw = raw.get("base", {})
    if not isinstance(base_raw, dict):
        raise ValueError(f"catalogue {src}: [base] must be a table of Params fields")
    base_vals = {}
    for key, v in base_raw.items():
        f = FIELDS.get(key)
        if f is not None and isinstance(v, str) and f.type not in ("str", "bool"):
            v = parse_quantity(key, v, f.metadata.get("unit", "-"))
        base_vals[key] = v
    try:
        base = Params.from_dict(base_vals)
    except ValueError as exc:
        raise ValueError(f"catalogue {src}: [base]: {exc}") from None
    cyls = []
    for c in _entries(raw, "cylinder", src):
        cyls.append(Cylinder(name=c["name"], bore=c["bore"], stroke=c["stroke"],
                             rod_d=c["rod_d"], n_rods=c.get("n_rods", 1),
                             m_piston=c.get("m_piston", base.m_piston),
                             port_d=c.get("port_d", base.port_d)))
    tubes = [Tube(name=t["name"], d=t["d"], lengths=t["lengths"])
             for t in _entries(raw, "tube", src)]
    valves = []
    for v in _entries(raw, "valve", src):
        if not v["b"] < 1:
            raise ValueError(f"catalogue {src}: valve {v['name']!r}: b={v['b']!r}: the "
                             "critical pressure ratio must lie in (0, 1)")
        valves.append(Valve(name=v["name"], C=v["C"] * SONIC_CONDUCTANCE_UNIT, b=v["b"],
                            port_radius=v["port_radius"]))
    for kind, items in (("cylinder", cyls), ("tube", tubes), ("valve", valves)):
        if not items:
            raise ValueError(f"catalogue {src}: no [[{kind}]] entries: a catalogue needs at "
                             "least one cylinder, one tube and one valve")
    cat = Catalogue(tuple(cyls), tuple(tubes), tuple(valves), base, src)
    cat.designs()  # every combination must be a valid rig (named errors otherwise)
    return cat


def read_catalogue(path: str | Path) -> Catalogue:
    """A catalogue TOML file::

        [base]                      # optional: rig fields the parts do not set
        spool_time = "30 ms"
        [[cylinder]]
        name = "2 in x 12 in"
        bore = "2 in"; stroke = "12 in"; rod_d = "0.3125 in"; n_rods = 2
        m_piston = "0.5 kg"; port_d = "4 mm"      # optional (the base's otherwise)
        [[tube]]
        name = "3/8 in"; d = "0.375 in"; lengths = ["0.5 m", "1 m"]
        [[valve]]
        name = "1/4 in ports"; C = 3.6; b = 0.32; port_radius = "3 mm"

    Sizes are SI numbers or strings with a unit; ``C`` is the ISO 6358 sonic
    conductance in dm^3/(s bar) (ANR), as makers publish it, ``b`` its critical
    pressure ratio. Unknown keys, missing keys, sizes that are not positive and empty
    sections are ValueErrors naming the entry, the key and what is allowed."""
    p = Path(path)
    raw, _ = read_toml(p, "catalogue")
    return parse_catalogue(raw, repr(str(p)))


def builtin_catalogue() -> Catalogue:
    """The example catalogue shipped with jbr (``jbr/data/catalogue.toml``): NFPA bores
    3/4–4 in with common rods and strokes, 1/4–1/2 in tubing, a few valve sizes, and
    the thesis rig among them."""
    return read_catalogue(Path(__file__).resolve().parent.parent / "data" / "catalogue.toml")
