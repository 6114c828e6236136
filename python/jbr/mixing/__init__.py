"""Mixing analysis from video: concentration variance, CV, and the mixing threshold.

The thesis judges gas-solid mixing from high-speed video of white sand in a
transparent vessel against black (thesis 1.2, 4.3, 5.2). This subpackage

- finds and follows the vessel in the frames (:mod:`jbr.mixing.vessel`),
- classes pixels as sand and computes the concentration variance and CV over cells,
  column averages (lateral) and row averages (vertical), per frame and for the
  time-averaged frame (:func:`analyse`, :mod:`jbr.mixing.concentration`),
- estimates the acceleration above which mixing is good (:func:`threshold`) and plots
  CV against the piston motion (:func:`plot_cv_motion`).

Only reading and writing video files needs OpenCV (``pip install jbr[video]``); it is
imported when first needed.

Examples
--------
>>> res = jbr.mixing.analyse("trial.mp4", vessel=(200, 40, 120, 380), fps=1000)
>>> res.cv_vertical, res.cv_lateral            # of the time-averaged frame
>>> res.plot()                                  # like thesis Figure 5-10
>>> thr = jbr.mixing.threshold(cv_vertical, a_mix)   # one value per trial
"""

from __future__ import annotations

from .analysis import MIN_CONTRAST, MixingResult, analyse
from .concentration import (
    ConcentrationStats,
    cell_concentration,
    classify,
    concentration_stats,
    otsu_threshold,
)
from .motion import ThresholdResult, threshold
from .plot import plot_cv_motion, plot_frame, plot_series, plot_threshold
from .vessel import (
    MIN_SCORE,
    Marker,
    TrackLostError,
    TrackMatch,
    VesselBox,
    VesselTrack,
    VesselTracker,
    Wrap,
    find_vessel,
    find_wrap,
    track_vessel,
)
from .video import read_video, to_gray, write_video

__all__ = [
    "analyse",
    "MixingResult",
    "MIN_CONTRAST",
    "ConcentrationStats",
    "concentration_stats",
    "cell_concentration",
    "classify",
    "otsu_threshold",
    "threshold",
    "ThresholdResult",
    "plot_cv_motion",
    "plot_frame",
    "plot_series",
    "plot_threshold",
    "VesselBox",
    "Marker",
    "Wrap",
    "VesselTracker",
    "find_wrap",
    "find_vessel",
    "track_vessel",
    "VesselTrack",
    "TrackMatch",
    "TrackLostError",
    "MIN_SCORE",
    "read_video",
    "write_video",
    "to_gray",
]
