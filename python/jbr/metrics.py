"""Derived quantities of MODEL.md §9: accelerations as a camera measures them, and the
steady metrics a_up, a_down, a_mix, amplitude, z_mean."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

__all__ = ["Metrics", "metrics", "camera_acceleration", "metrics_arrays", "METRIC_NAMES",
           "A_MIX_GOOD"]

#: Names of the §9 metrics, in the order of :class:`Metrics`.
METRIC_NAMES = ("a_up", "a_down", "a_mix", "amplitude", "z_mean")
METRIC_UNITS = {"a_up": "m/s^2", "a_down": "m/s^2", "a_mix": "m/s^2", "amplitude": "m",
                "z_mean": "m"}
#: Good gas-solid mixing needs a_mix at least this (thesis abstract), m/s^2.
A_MIX_GOOD = 55.0
SG_WINDOW = 11
SG_ORDER = 3


@dataclass(frozen=True)
class Metrics:
    """Steady metrics of one run (MODEL.md §9), SI units.

    a_up, a_down : mean over the measured cycles of the peak acceleration up in the UP
        half and down in the DOWN half, m/s²; a_mix = min(a_up, a_down).
    amplitude : mean peak-to-peak displacement per cycle, m; z_mean : mean z, m.
    """

    a_up: float
    a_down: float
    a_mix: float
    amplitude: float
    z_mean: float
    n_cycles: int
    n_measure: int

    @property
    def good_mixing(self) -> bool:
        """a_mix >= 55 m/s² (thesis)."""
        return self.a_mix >= A_MIX_GOOD

    def to_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in METRIC_NAMES}

    def __repr__(self) -> str:
        return (f"Metrics(a_up={self.a_up:.2f} m/s², a_down={self.a_down:.2f} m/s², "
                f"a_mix={self.a_mix:.2f} m/s², amplitude={self.amplitude * 1e3:.2f} mm, "
                f"z_mean={self.z_mean * 1e3:.2f} mm, last {self.n_measure} of "
                f"{self.n_cycles} cycles)")


def camera_acceleration(t: np.ndarray, z: np.ndarray, fps: float = 1000.0
                        ) -> tuple[np.ndarray, np.ndarray]:
    """z resampled at ``fps`` and differentiated twice (Savitzky–Golay, 11 samples,
    order 3), as a high-speed camera measures it. NaN gaps in z are interpolated over.

    Returns ``(t_cam, a_cam)`` in s and m/s²; ``z`` may be 2-D (runs × samples).
    """
    t = np.asarray(t, dtype=float)
    z = np.asarray(z, dtype=float)
    tc, zc = _resample(t, z, fps)
    return tc, savgol_filter(zc, SG_WINDOW, SG_ORDER, deriv=2, delta=1.0 / fps, axis=-1)


def _resample(t: np.ndarray, z: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps={fps!r}: must be a finite positive frame rate in Hz")
    n = int(math.floor((t[-1] - t[0]) * fps + 1e-6)) + 1
    if n < SG_WINDOW:
        raise ValueError(f"the trace spans {t[-1] - t[0]:.4g} s, fewer than {SG_WINDOW} frames "
                         f"at fps={fps:g}")
    tc = t[0] + np.arange(n) / fps
    z2 = np.atleast_2d(z)
    out = np.empty((z2.shape[0], n))
    uniform = len(t) == n and np.allclose(t, tc, rtol=0, atol=1e-9 / fps)
    for i, row in enumerate(z2):
        ok = np.isfinite(row)
        if uniform and ok.all():
            out[i] = row
            continue
        if ok.sum() < 2:
            raise ValueError("z has fewer than 2 finite samples")
        out[i] = np.interp(tc, t[ok], row[ok])
    return tc, out if z.ndim == 2 else out[0]


def metrics_arrays(t: np.ndarray, z: np.ndarray, frequency: float, duty: float = 0.5, *,
                   n_cycles: int | None = None, n_measure: int = 5, fps: float = 1000.0
                   ) -> dict[str, np.ndarray]:
    """The §9 metrics of many runs sharing a time grid and command timing.

    ``z`` is (runs × samples) in m on the grid ``t`` (s; t = 0 is the first UP edge).
    Returns metric name -> array over runs, plus ``n_cycles``.
    """
    t = np.asarray(t, dtype=float)
    z2 = np.atleast_2d(np.asarray(z, dtype=float))
    if z2.shape[-1] != t.shape[0]:
        raise ValueError(f"z has {z2.shape[-1]} samples for {t.shape[0]} times")
    if not (math.isfinite(frequency) and frequency > 0):
        raise ValueError(f"frequency={frequency!r}: must be positive (Hz)")
    if not 0 < duty < 1:
        raise ValueError(f"duty={duty!r}: must lie in (0, 1)")
    avail = int(math.floor(t[-1] * frequency + 1e-6))
    if n_cycles is None:
        n_cycles = avail
    if n_cycles > avail:
        raise ValueError(f"n_cycles={n_cycles}: the trace holds only {avail} whole cycles")
    if not 1 <= n_measure <= n_cycles:
        raise ValueError(f"n_measure={n_measure!r}: must be in [1, n_cycles={n_cycles}]")
    tc, a = camera_acceleration(t, z2, fps)
    zc = _resample(t, z2, fps)[1]
    period = 1.0 / frequency
    ups, downs, amps = [], [], []
    k0 = n_cycles - n_measure
    for k in range(k0, n_cycles):
        t0, tm, t1 = k * period, (k + duty) * period, (k + 1) * period
        i0, im, i1 = np.searchsorted(tc, [t0 - 1e-9, tm - 1e-9, t1 - 1e-9])
        if im <= i0 or i1 <= im:
            raise ValueError(f"cycle {k} has no samples at fps={fps:g} (frequency too high)")
        ups.append(a[:, i0:im].max(axis=1))
        downs.append((-a[:, im:i1]).max(axis=1))
        amps.append(zc[:, i0:i1].max(axis=1) - zc[:, i0:i1].min(axis=1))
    i0, i1 = np.searchsorted(tc, [k0 * period - 1e-9, n_cycles * period - 1e-9])
    a_up = np.mean(ups, axis=0)
    a_down = np.mean(downs, axis=0)
    return {"a_up": a_up, "a_down": a_down, "a_mix": np.minimum(a_up, a_down),
            "amplitude": np.mean(amps, axis=0), "z_mean": zc[:, i0:i1].mean(axis=1),
            "n_cycles": n_cycles}


def metrics(trajectory: Any, *, n_cycles: int | None = None, n_measure: int = 5,
            fps: float = 1000.0, frequency: float | None = None, duty: float | None = None
            ) -> Metrics:
    """The §9 metrics of one simulated or measured trace.

    Parameters
    ----------
    trajectory : Trajectory or Measurement
        Anything with arrays ``t`` (s, t = 0 at an UP command edge) and ``z`` (m), and
        ``params`` giving ``frequency`` and ``duty`` (or pass them).
    n_cycles : int, optional
        Cycles in the trace (default: all whole cycles it holds, e.g. 12).
    n_measure : int
        The metrics average the last ``n_measure`` cycles (default 5).
    fps : float
        Camera frame rate of the acceleration estimator, Hz (default 1000).
    """
    if getattr(trajectory, "success", True) is False:
        raise ValueError(f"cannot take metrics of a failed run: {trajectory.message}")
    p = getattr(trajectory, "params", None)
    f = frequency if frequency is not None else getattr(p, "frequency", None)
    d = duty if duty is not None else getattr(p, "duty", 0.5)
    if f is None:
        raise ValueError("frequency unknown: pass frequency= or a trace with params")
    m = metrics_arrays(trajectory.t, trajectory.z, f, d, n_cycles=n_cycles,
                       n_measure=n_measure, fps=fps)
    return Metrics(**{k: float(m[k][0]) for k in METRIC_NAMES}, n_cycles=int(m["n_cycles"]),
                   n_measure=n_measure)
