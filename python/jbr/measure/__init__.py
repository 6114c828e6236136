"""Measured data in: recorded runs, transducer calibration and LED video tracking.

- :class:`Measurement` — one recorded run (t, z, optional chamber pressures) and the
  operating point it was taken at; :func:`read_measurement`, :func:`read_measurements`
  and :meth:`Measurement.to_csv` for the CSV + JSON-sidecar files (:mod:`.io`).
- :func:`fit_transducer` -> :class:`TransducerCalibration`; :func:`apply_calibration`
  converts a DAQ CSV of volts to Pa absolute (:mod:`.calibration`).
- :func:`track_led` -> :class:`TrackResult`: z(t) from a video of the red LED
  (:mod:`.video`, needs ``pip install jbr[video]``).
"""

from __future__ import annotations

from .calibration import TransducerCalibration, apply_calibration, fit_transducer
from .io import read_measurement, read_measurements
from .measurement import Measurement
from .video import RejectedFrame, TrackResult, track_led

__all__ = [
    "Measurement",
    "read_measurement",
    "read_measurements",
    "fit_transducer",
    "TransducerCalibration",
    "apply_calibration",
    "track_led",
    "TrackResult",
    "RejectedFrame",
]
