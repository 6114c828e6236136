"""Rig files: a :class:`jbr.Params` as TOML, one key per field (SI), lab-unit strings
such as ``"25 psig"`` or ``"50.8 mm"`` accepted on reading. Private: the public entry
points are ``Params.from_toml`` / ``Params.to_toml`` and the CLI's ``--rig``."""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["read_rig", "read_toml", "rig_text", "parse_quantity"]

PSI = 6894.757293168361  # Pa per psi

#: SI unit of a field (its metadata) -> the unit strings a rig file may use, SI per unit
_ACCEPTED: dict[str, dict[str, float]] = {
    "Pa (gauge)": {"pa": 1.0, "kpa": 1e3, "mpa": 1e6, "bar": 1e5, "psig": PSI, "psi": PSI},
    "Pa": {"pa": 1.0, "kpa": 1e3, "mpa": 1e6, "bar": 1e5, "psi": PSI, "psia": PSI},
    "m": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254},
    "s": {"s": 1.0, "ms": 1e-3},
    "kg": {"kg": 1.0, "g": 1e-3},
    "Hz": {"hz": 1.0},
    "m^2": {"m^2": 1.0, "mm^2": 1e-6},
    "m^3": {"m^3": 1.0, "l": 1e-3, "cm^3": 1e-6},
    "K": {"k": 1.0},
    "m/s": {"m/s": 1.0, "mm/s": 1e-3},
    "N": {"n": 1.0},
}
_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z][\w^/]*)?\s*$")


def parse_quantity(name: str, text: str, unit: str) -> float:
    """``"25 psig"`` for a field whose SI unit is ``unit`` -> its SI value; ValueError
    naming the field, the text and the units allowed."""
    accepted = _ACCEPTED.get(unit, {})
    allowed = ", ".join(accepted) if accepted else f"none: give a number in {unit}"
    m = _QUANTITY.match(text)
    if not m:
        raise ValueError(f"{name}={text!r}: not a number with a unit; allowed units: "
                         f"{allowed}")
    value, u = float(m.group(1)), (m.group(2) or "").lower()
    if not u:
        return value
    if u not in accepted:
        raise ValueError(f"{name}={text!r}: unit {m.group(2)!r} is not one of {allowed} "
                         f"(the field is in {unit})")
    return value * accepted[u]


def read_toml(path: str | Path, what: str) -> tuple[dict[str, Any], str]:
    """A TOML file's table and text; ValueError naming ``what`` (e.g. "rig file") and
    the path when it cannot be read or is not TOML."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{what} {str(p)!r}: cannot be read ({exc.strerror})") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{what} {str(p)!r}: not valid TOML: {exc}") from None


def read_rig(path: str | Path, fields: dict[str, Any]) -> tuple[dict[str, Any], str]:
    """The field values of a rig file (SI) and its text; ``fields`` maps the Params
    field names to their dataclass fields. ValueError on a file that is not TOML, a
    table or array where a value belongs, or a quantity in a wrong unit. Unknown keys
    and out-of-range values are left to Params (the same errors)."""
    p = Path(path)
    raw, text = read_toml(p, "rig file")
    values: dict[str, Any] = {}
    for key, v in raw.items():
        if isinstance(v, (dict, list)):
            raise ValueError(f"rig file {str(p)!r}: {key!r} is a "
                             f"{'table' if isinstance(v, dict) else 'list'}; every key "
                             "must be a Params field with one value")
        f = fields.get(key)
        if f is not None and isinstance(v, str) and f.type not in ("str", "bool"):
            try:
                v = parse_quantity(key, v, f.metadata.get("unit", "-"))
            except ValueError as exc:
                raise ValueError(f"rig file {str(p)!r}: {exc}") from None
        values[key] = v
    return values, text


def rig_text(params: Any) -> str:
    """Every field of ``params`` as TOML, SI, with its unit and meaning as a comment."""
    import dataclasses

    lines = ["# jbr rig file: every jbr.Params field in SI units (p_feed is gauge);",
             "# a quantity may also be a string with a unit, e.g. p_feed = \"25 psig\".", ""]
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        if isinstance(v, bool):
            text = "true" if v else "false"
        elif isinstance(v, str):
            text = f'"{v}"'
        elif isinstance(v, int):
            text = str(v)
        else:
            if not math.isfinite(v):  # pragma: no cover - Params refuses these
                raise ValueError(f"{f.name}={v!r}: not finite")
            text = repr(float(v))
        unit = f.metadata.get("unit", "")
        doc = f.metadata.get("doc", "")
        lines.append(f"{f.name} = {text}".ljust(40) + f"# {unit}  {doc}".rstrip())
    return "\n".join(lines) + "\n"
