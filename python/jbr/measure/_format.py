"""The measurement file format (CSV + JSON sidecar) as constants and the writer: a
leaf module that both the Measurement class and the readers import, so neither needs
the other to write a file."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any

from ..params import Params

__all__ = ["FORMAT", "VERSION", "OPERATING_POINT", "CHANNELS", "csv_file_path",
           "write_measurement"]

FORMAT = "jbr.measurement"
VERSION = 1
#: The Params fields that make up the operating point of a run.
OPERATING_POINT: tuple[str, ...] = ("p_feed", "frequency", "m_load", "duty")
#: Data channels in file order; ``t`` and ``z`` are required.
CHANNELS: tuple[str, ...] = ("t", "z", "p_lower", "p_upper")

PathLike = str | os.PathLike


def csv_file_path(path: PathLike) -> Path:
    p = Path(path)
    if p.suffix.lower() == ".json":
        return p.with_suffix(".csv")
    if p.suffix == "":
        return p.with_suffix(".csv")
    if p.suffix.lower() != ".csv":
        raise ValueError(
            f"path={str(path)!r}: a measurement is a .csv file (with a "
            f".json sidecar); got suffix {p.suffix!r}"
        )
    return p


def write_measurement(m: Any, path: PathLike) -> Path:
    """Write ``m`` as ``<path>.csv`` + ``<path>.json``; returns the CSV path.

    The CSV holds the channels present with full float precision (gaps in z as
    empty cells); the sidecar holds the operating point and every
    :class:`jbr.Params` field that differs from its default, plus ``m.metadata``.
    """
    csv_path = csv_file_path(path)
    side = csv_path.with_suffix(".json")
    cols = [c for c in CHANNELS if getattr(m, c) is not None]
    arrays = [getattr(m, c) for c in cols]
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for row in zip(*arrays, strict=True):
            w.writerow(["" if math.isnan(v) else repr(float(v)) for v in row])
    default = Params().to_dict()
    pd_ = m.params.to_dict()
    params = {k: pd_[k] for k in OPERATING_POINT}
    params.update({k: v for k, v in pd_.items() if k not in params and v != default[k]})
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "params": params,
        "metadata": dict(m.metadata),
    }
    side.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return csv_path
