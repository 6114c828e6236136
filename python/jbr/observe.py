"""The observation model: how a rig's instruments see the simulated piston.

Every real rig has nuisances that are part of measuring, not of the physics: a
first-order lag of the pressure transducers, a time offset between camera and DAQ, a
pressure offset of the transducers. The fitter and the discrepancy workflow simulate the
model and pass it through this layer before comparing with a :class:`Measurement`.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from . import _core

# scipy.signal is imported where it is used: it was 2.4 s of `import jbr`'s 3.1 s

__all__ = ["Observation", "observe", "OBSERVATION_FIELDS", "noise_level", "CHANNELS"]

CHANNELS = ("z", "p_lower", "p_upper")


@dataclass(frozen=True)
class Observation:
    """Instrument nuisances.

    lag : float
        First-order time constant of both pressure transducers, s (e.g. 2e-3).
    time_offset : float
        Camera clock behind the DAQ/model clock, s: the camera sample stamped t shows
        the piston at t − time_offset (a frame or so on a real rig).
    p_offset : float
        Offset added by both pressure transducers, Pa.
    """

    lag: float = 0.0
    time_offset: float = 0.0
    p_offset: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v):
                raise ValueError(f"Observation.{f.name}={v!r}: must be finite")
        if not 0.0 <= self.lag <= 0.1:
            raise ValueError(f"Observation.lag={self.lag!r}: must be in [0, 0.1] s")
        if abs(self.time_offset) > 0.05:
            raise ValueError(f"Observation.time_offset={self.time_offset!r}: must be within "
                             "±0.05 s")
        if abs(self.p_offset) > 5e4:
            raise ValueError(f"Observation.p_offset={self.p_offset!r}: must be within ±5e4 Pa")

    def replace(self, **kw: float) -> Observation:
        return replace(self, **kw)

    def to_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


OBSERVATION_FIELDS = tuple(f.name for f in fields(Observation))
#: bounds used when an observation nuisance is fitted
OBSERVATION_BOUNDS: Mapping[str, tuple[float, float]] = {
    "lag": (0.0, 0.02), "time_offset": (-0.005, 0.005), "p_offset": (-5e3, 5e3)}


@functools.lru_cache(maxsize=256)
def _lag_filter(dt: float, tau: float) -> tuple[tuple[float, float], tuple[float, float], float]:
    """The lag's discrete filter (b, a) and its steady-state initial condition per unit
    input. Cached: a fit evaluates every run and channel at the same few lags, and
    scipy's lfilter_zi (a companion matrix and a solve) cost more than the filtering."""
    from scipy.signal import lfilter_zi

    a = np.exp(-dt / tau)
    q = tau / dt * (1.0 - a)
    b = (1.0 - q, q - a)
    zi = lfilter_zi(b, [1.0, -a])
    return b, (1.0, -a), float(zi[0])


def _lag(p: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Exact solution of tau·y' = p − y, y(0) = p(0), for p linear between samples
    (first-order hold): smooth in tau down to 0, where it tends to p(t − tau)."""
    if tau <= 0:
        return p
    (b0, b1), (_, a1), zi = _lag_filter(float(dt), float(tau))
    # scipy.signal.lfilter(b, a, p, zi=zi·p[0]) in the kernel: a fit filters every
    # pressure channel of every run at each residual evaluation, and SciPy's call took
    # 18 µs on 1,000 samples and 33 µs on 3,000 against 8 and 22 µs (timeit, this machine)
    return _core.first_order_filter(p, b0, b1, a1, zi * p[0])


def observe(traj: Any, t: np.ndarray, obs: Observation | None = None) -> dict[str, np.ndarray]:
    """Sample a simulated trajectory at measurement times as the instruments see it.

    ``traj`` needs ``t, z, p_lower, p_upper`` on a uniform grid fine enough for the lag
    (the fitter uses 0.2 ms); returns channel -> values at ``t``.
    """
    obs = obs or Observation()
    out = {"z": np.interp(np.asarray(t) - obs.time_offset, traj.t, traj.z)}
    out.update(observed_pressures(traj, t, obs.lag, obs.p_offset))
    return out


def observed_pressures(traj: Any, t: np.ndarray, lag: float,
                       p_offset: float = 0.0) -> dict[str, np.ndarray]:
    """The pressure channels of :func:`observe` alone: each transducer's lagged signal
    at ``t``, plus ``p_offset``."""
    ts = np.asarray(traj.t)
    dt = ts[1] - ts[0]
    return {c: np.interp(t, ts, _lag(np.asarray(getattr(traj, c)), dt, lag)) + p_offset
            for c in ("p_lower", "p_upper")}


def noise_level(t: np.ndarray, y: np.ndarray) -> float:
    """Robust white-noise level (same units as y) of a sampled signal: the MAD of its
    residual from a Savitzky–Golay smooth (11 samples, order 3), corrected for the part
    of the noise the smooth keeps. NaNs are ignored."""
    ok = np.isfinite(y)
    y = np.asarray(y, float)[ok]
    if y.size < 25:
        raise ValueError(f"need at least 25 finite samples to estimate noise, got {y.size}")
    from scipy.signal import savgol_coeffs, savgol_filter

    smooth = savgol_filter(y, 11, 3)
    r = y - smooth

    c0 = savgol_coeffs(11, 3)[5]
    mad = np.median(np.abs(r - np.median(r))) / 0.6745
    return float(mad / np.sqrt(1.0 - c0))
