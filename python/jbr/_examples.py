"""The example data set shipped with jbr (``jbr.example_data()``)."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["example_data"]


def example_data() -> Path:
    """The folder of the bundled example runs: ``run1.csv`` … ``run3.csv`` with their
    JSON sidecars, three operating points of a rig recorded for 6 cycles each, made by
    the independent reference model of the tests with a hidden valve dead time and
    instrument nuisances (transducer lag, camera offsets, quantisation, noise); the
    truth is in ``TRUTH.json``. Read them with
    ``jbr.read_measurements(jbr.example_data() / "run*.csv")``."""
    path = Path(str(files("jbr") / "data" / "example"))
    if not (path / "run1.csv").is_file():  # pragma: no cover - a broken install
        raise FileNotFoundError(f"jbr's example data are missing from {path}; reinstall "
                                "jbr (pip install .)")
    return path
