"""Measurement files: one CSV per run plus a JSON sidecar with its operating point.

Format (version 1)
------------------
``run01.csv``: a header line and one row per sample, SI units, comma-separated::

    t,z,p_lower,p_upper
    0.0,0.00012,101325.0,274000.0
    0.001,,101890.0,273100.0
    0.002,0.00031,102950.0,271800.0

(the empty z at t = 0.001 s is a gap: a lost video frame). Columns ``t`` (s) and
``z`` (m, up from the bottom stop) are required; ``p_lower`` and ``p_upper`` (Pa
absolute) are optional, each on its own; no other columns. Lines starting with ``#``
are comments. Empty cells (or ``nan``) are allowed only in ``z``.

``run01.json`` (the sidecar, same folder and stem)::

    {
      "format": "jbr.measurement",
      "version": 1,
      "params": {"p_feed": 172368.93, "frequency": 5.3, "m_load": 3.951, "duty": 0.5},
      "metadata": {"date": "2018-03-12", "video": "run01.avi"}
    }

``params`` holds :class:`jbr.Params` fields in SI (``p_feed`` in Pa gauge); it must
give ``p_feed``, ``frequency`` and ``m_load``; ``duty`` defaults to 0.5 and every
other field to its :class:`jbr.Params` default. ``metadata`` is free (any JSON
object). ``format`` and ``version`` are optional when reading.
"""

from __future__ import annotations

import csv
import glob as _glob
import json
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..params import FIELD_NAMES, Params
from ._format import FORMAT, VERSION, csv_file_path, write_measurement
from .measurement import CHANNELS, Measurement

__all__ = [
    "read_measurement",
    "read_measurements",
    "write_measurement",
    "FORMAT",
    "VERSION",
]

_SIDECAR_KEYS = ("format", "version", "params", "metadata")
_SIDECAR_EXAMPLE = (
    '{"params": {"p_feed": 172368.93, "frequency": 5.3, '
    '"m_load": 3.951, "duty": 0.5}, "metadata": {}}'
)

PathLike = str | os.PathLike


def _read_sidecar(csv_path: Path) -> tuple[Params, dict[str, Any]]:
    side = csv_path.with_suffix(".json")
    if not side.is_file():
        raise FileNotFoundError(
            f"{csv_path}: missing JSON sidecar {side.name} with the operating point; "
            f"write one like {_SIDECAR_EXAMPLE}"
        )
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{side}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(
            f"{side}: must hold a JSON object like {_SIDECAR_EXAMPLE}, "
            f"got {type(doc).__name__}"
        )
    unknown = sorted(set(doc) - set(_SIDECAR_KEYS))
    if unknown:
        raise ValueError(
            f"{side}: unknown key(s) {unknown}; allowed: "
            f'{", ".join(_SIDECAR_KEYS)} (Params fields go under "params", '
            'anything else under "metadata")'
        )
    if "format" in doc and doc["format"] != FORMAT:
        raise ValueError(f"{side}: format={doc['format']!r}; allowed: {FORMAT!r}")
    if "version" in doc and doc["version"] != VERSION:
        raise ValueError(
            f"{side}: version={doc['version']!r}; this jbr reads version {VERSION}"
        )
    if "params" not in doc:
        raise ValueError(
            f'{side}: missing "params" (the operating point); '
            f"write it like {_SIDECAR_EXAMPLE}"
        )
    params = doc["params"]
    if not isinstance(params, dict):
        raise ValueError(
            f"{side}: params={params!r} must be a JSON object of jbr.Params fields"
        )
    unknown = sorted(set(params) - set(FIELD_NAMES))
    if unknown:
        raise ValueError(
            f'{side}: unknown Params field(s) {unknown} in "params"; '
            f"known fields: {', '.join(FIELD_NAMES)}"
        )
    missing = [k for k in ("p_feed", "frequency", "m_load") if k not in params]
    if missing:
        raise ValueError(
            f'{side}: "params" lacks {", ".join(missing)}; the '
            "operating point needs p_feed (Pa gauge), frequency (Hz), "
            "m_load (kg) and optionally duty (default 0.5)"
        )
    meta = doc.get("metadata", {})
    if not isinstance(meta, dict):
        raise ValueError(f"{side}: metadata={meta!r} must be a JSON object")
    try:
        p = Params(**params)
    except ValueError as exc:
        raise ValueError(f"{side}: {exc}") from None
    except TypeError as exc:  # pragma: no cover - unknown keys caught above
        raise ValueError(f"{side}: {exc}") from None
    return p, meta


def _read_csv(csv_path: Path) -> dict[str, np.ndarray]:
    try:
        fh = open(csv_path, newline="", encoding="utf-8")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        raise FileNotFoundError(f"{csv_path}: no such measurement file") from None
    with fh:
        lines = [
            (i + 1, ln)
            for i, ln in enumerate(fh)
            if ln.strip() and not ln.lstrip().startswith("#")
        ]
    if not lines:
        raise ValueError(
            f"{csv_path}: empty file; expected a header "
            f"{','.join(CHANNELS)} and data rows"
        )
    rows = list(csv.reader([ln for _, ln in lines]))
    header = [h.strip() for h in rows[0]]
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise ValueError(f"{csv_path}: duplicate column(s) {dup}")
    unknown = [h for h in header if h not in CHANNELS]
    if unknown:
        raise ValueError(
            f"{csv_path}: unknown column(s) {unknown}; allowed: "
            f"{', '.join(CHANNELS)} (SI units, pressures absolute; convert "
            "DAQ volts with jbr.measure.apply_calibration)"
        )
    missing = [c for c in ("t", "z") if c not in header]
    if missing:
        raise ValueError(
            f"{csv_path}: missing column(s) {missing}; required: t (s), "
            "z (m); optional: p_lower, p_upper (Pa absolute)"
        )
    if len(rows) < 2:
        raise ValueError(f"{csv_path}: no data rows after the header")
    data = {h: np.empty(len(rows) - 1) for h in header}
    for k, row in enumerate(rows[1:]):
        lineno = lines[k + 1][0]
        if len(row) != len(header):
            raise ValueError(
                f"{csv_path}, line {lineno}: {len(row)} value(s) for "
                f"{len(header)} column(s) {header}"
            )
        for h, cell in zip(header, row, strict=True):
            s = cell.strip()
            if s == "" or s.lower() == "nan":
                if h != "z":
                    raise ValueError(
                        f"{csv_path}, line {lineno}: empty/NaN {h}={s!r}; only z may "
                        "have gaps (lost tracking frames)"
                    )
                data[h][k] = math.nan
                continue
            try:
                data[h][k] = float(s)
            except ValueError:
                raise ValueError(
                    f"{csv_path}, line {lineno}: {h}={s!r} is not a number"
                ) from None
    return data


def read_measurement(path: PathLike) -> Measurement:
    """Read one run: ``<name>.csv`` and its sidecar ``<name>.json``.

    Parameters
    ----------
    path : str or path-like
        The CSV (``run01.csv``), its sidecar (``run01.json``) or the stem
        (``run01``). The format is described in :mod:`jbr.measure.io`.

    Returns
    -------
    Measurement
        Named after the file stem, with the sidecar's ``metadata``.

    Raises
    ------
    FileNotFoundError
        The CSV or its sidecar is missing.
    ValueError
        For unknown or missing columns or sidecar keys, non-numeric cells, and every
        check of :class:`Measurement` and :class:`jbr.Params`; the message starts
        with the file (and line) at fault.
    """
    csv_path = csv_file_path(path)
    if not csv_path.is_file():
        raise FileNotFoundError(f"{csv_path}: no such measurement file")
    params, meta = _read_sidecar(csv_path)
    data = _read_csv(csv_path)
    try:
        return Measurement(
            data["t"],
            data["z"],
            data.get("p_lower"),
            data.get("p_upper"),
            params=params,
            name=csv_path.stem,
            metadata=meta,
        )
    except ValueError as exc:
        raise ValueError(f"{csv_path}: {exc}") from None


def read_measurements(source: PathLike | Iterable[PathLike]) -> list[Measurement]:
    """Read several runs, sorted by name.

    Parameters
    ----------
    source : str, path-like or iterable of them
        A folder (all its ``*.csv``), a glob pattern (``"data/run*.csv"``,
        ``**`` recurses) or an explicit list of CSV paths.

    Returns
    -------
    list of Measurement
        Sorted by :attr:`Measurement.name` (then by path).

    Raises
    ------
    FileNotFoundError
        Nothing matches ``source``, or a file or sidecar is missing.
    ValueError
        From :func:`read_measurement`, naming the file.
    """
    if isinstance(source, (str, os.PathLike)):
        p = Path(source)
        if p.is_dir():
            paths = sorted(p.glob("*.csv"))
        elif p.is_file():
            paths = [p]
        else:
            matched = [Path(s) for s in _glob.glob(str(source), recursive=True)]
            paths = [q for q in matched if q.suffix.lower() == ".csv" and q.is_file()]
        if not paths:
            raise FileNotFoundError(
                f"{str(source)!r}: no measurement .csv files match "
                "(give a folder, a glob like 'data/*.csv' or a list)"
            )
    else:
        paths = [Path(s) for s in source]
        if not paths:
            raise FileNotFoundError("read_measurements: the list of files is empty")
    runs = [(read_measurement(q), str(q)) for q in paths]
    runs.sort(key=lambda r: (r[0].name, r[1]))
    return [m for m, _ in runs]
