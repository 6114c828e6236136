"""Derived quantities of MODEL.md §9 (v2): accelerations as a camera measures them, the
per-cycle peaks and amplitudes, the steady metrics and their steady-state class, the
end-stop impacts and the air consumption."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Metrics", "metrics", "camera_acceleration", "metrics_arrays", "METRIC_NAMES",
           "A_MIX_GOOD", "STEADY_CLASSES", "min_trace_end", "RHO_ANR"]

#: Scalar §9 metrics per run, in the order of :class:`Metrics` (sweeps and maps carry
#: each as a variable).
METRIC_NAMES = ("a_up", "a_down", "a_mix", "amplitude", "z_mean", "spread",
                "impacts_bottom", "impacts_top", "impact_speed_bottom", "impact_speed_top",
                "a_up_impact", "a_down_impact", "air_mass", "air_nlpm")
METRIC_UNITS = {"a_up": "m/s^2", "a_down": "m/s^2", "a_mix": "m/s^2", "amplitude": "m",
                "z_mean": "m", "spread": "1", "impacts_bottom": "1/cycle",
                "impacts_top": "1/cycle", "impact_speed_bottom": "m/s",
                "impact_speed_top": "m/s", "a_up_impact": "1", "a_down_impact": "1",
                "air_mass": "kg/cycle", "air_nlpm": "NL/min (ANR)"}
METRIC_DOCS = {
    "a_up": "mean peak upward acceleration in the UP halves",
    "a_down": "mean peak downward acceleration in the DOWN halves",
    "a_mix": "min(a_up, a_down): the mixing indicator (good >= 55 m/s^2)",
    "amplitude": "mean peak-to-peak displacement per cycle",
    "z_mean": "mean displacement over the measured cycles",
    "spread": "largest (max - min)/mean over the measured cycles of a_up,k, a_down,k, "
              "amplitude_k",
    "impacts_bottom": "entries into the bottom stop per cycle",
    "impacts_top": "entries into the top stop per cycle",
    "impact_speed_bottom": "largest entry speed into the bottom stop (0: none)",
    "impact_speed_top": "largest entry speed into the top stop (0: none)",
    "a_up_impact": "1 where the UP peak lies near a stop contact in most measured cycles",
    "a_down_impact": "1 where the DOWN peak lies near a stop contact in most measured "
                     "cycles",
    "air_mass": "mass drawn from the feed per cycle",
    "air_nlpm": "free-air consumption, normal litres per minute (ISO 8778)",
}
#: Steady-state classes of §9, by code (0, 1, 2).
STEADY_CLASSES = ("periodic", "period-2", "unsettled")
#: Good gas-solid mixing needs a_mix at least this (thesis abstract), m/s^2.
A_MIX_GOOD = 55.0
#: ISO 8778 reference atmosphere (20 °C, 100 kPa), kg/m^3.
RHO_ANR = 1.185
#: spread <= this is steady (§9), as a fraction.
PERIODIC_SPREAD = 0.05
SG_WINDOW = 11
SG_ORDER = 3
SG_HALF = (SG_WINDOW - 1) // 2
# denominators of the spread: a cycle value below these is "zero" (a piston at rest)
_SPREAD_FLOOR = {"a": 1e-3, "amplitude": 1e-6}  # m/s^2, m


@dataclass(frozen=True)
class Metrics:
    """The §9 metrics of one run, SI units.

    a_up, a_down : mean over the measured cycles of the peak acceleration up in the UP
        half and down in the DOWN half, m/s²; a_mix = min(a_up, a_down).
    amplitude : mean peak-to-peak displacement per cycle, m; z_mean : mean z, m.
    spread, steady : the largest relative range of the per-cycle values, and the
        steady-state class it gives ("periodic", "period-2" or "unsettled").
    impacts_bottom, impacts_top : entries into each stop per cycle (mean);
    impact_speed_bottom, impact_speed_top : the largest entry speed, m/s (0: none;
        NaN when the trace carries no stop events, e.g. a measurement).
    a_up_impact, a_down_impact : whether the peak lies within (window − 1)/2 frames of a
        stop contact in most measured cycles (None without stop events).
    air_mass : mass drawn from the feed per cycle, kg; air_nlpm : the same as free air,
        NL/min at ISO 8778 reference conditions (NaN without the feed's mass channel).
    cycles, a_up_k, a_down_k, amplitude_k : the measured cycles' indices and values.
    """

    a_up: float
    a_down: float
    a_mix: float
    amplitude: float
    z_mean: float
    spread: float
    steady: str
    impacts_bottom: float
    impacts_top: float
    impact_speed_bottom: float
    impact_speed_top: float
    a_up_impact: bool | None
    a_down_impact: bool | None
    air_mass: float
    air_nlpm: float
    n_cycles: int
    n_measure: int
    cycles: tuple[int, ...] = field(repr=False, default=())
    a_up_k: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    a_down_k: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    amplitude_k: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def good_mixing(self) -> bool:
        """a_mix >= 55 m/s² (thesis)."""
        return self.a_mix >= A_MIX_GOOD

    def to_dict(self) -> dict[str, Any]:
        """Scalar metrics by name (the steady class as its label)."""
        d: dict[str, Any] = {k: getattr(self, k) for k in METRIC_NAMES}
        d["steady"] = self.steady
        return d

    def _repr_html_(self) -> str:
        from ._repr_html import table

        rows = [("a_up", self.a_up, "m/s²"), ("a_down", self.a_down, "m/s²"),
                ("a_mix", self.a_mix, "m/s²"), ("amplitude", self.amplitude * 1e3, "mm"),
                ("z_mean", self.z_mean * 1e3, "mm"),
                ("steady state", f"{self.steady} (spread {self.spread:.1%})", ""),
                ("impacts bottom", self.impacts_bottom, "per cycle"),
                ("largest bottom impact", self.impact_speed_bottom, "m/s"),
                ("impacts top", self.impacts_top, "per cycle"),
                ("largest top impact", self.impact_speed_top, "m/s"),
                ("UP peak impact-driven", self.a_up_impact, ""),
                ("DOWN peak impact-driven", self.a_down_impact, ""),
                ("air per cycle", self.air_mass * 1e3, "g"),
                ("free-air consumption", self.air_nlpm, "NL/min")]
        per_cycle = table("per measured cycle", [
            (k, up, down, amp * 1e3) for k, up, down, amp in
            zip(self.cycles, self.a_up_k, self.a_down_k, self.amplitude_k)],
            header=("cycle", "a_up (m/s²)", "a_down (m/s²)", "amplitude (mm)"))
        good = "good" if self.good_mixing else "poor"
        return (table(f"Metrics (MODEL.md §9): {good} mixing", rows,
                      header=("", "value", "unit"),
                      note=f"cycles {self.n_cycles - self.n_measure}..{self.n_cycles - 1}"
                           f" measured; good mixing needs a_mix ≥ {A_MIX_GOOD:g} m/s²")
                + per_cycle)

    def __repr__(self) -> str:
        imp = ""
        if math.isfinite(self.impact_speed_bottom):
            imp = (f", impacts/cycle bottom {self.impacts_bottom:.2g} (max "
                   f"{self.impact_speed_bottom:.3g} m/s) top {self.impacts_top:.2g} (max "
                   f"{self.impact_speed_top:.3g} m/s)")
        air = (f", air {self.air_mass * 1e3:.3g} g/cycle = {self.air_nlpm:.3g} NL/min"
               if math.isfinite(self.air_mass) else "")
        return (f"Metrics(a_up={self.a_up:.2f} m/s², a_down={self.a_down:.2f} m/s², "
                f"a_mix={self.a_mix:.2f} m/s², amplitude={self.amplitude * 1e3:.2f} mm, "
                f"z_mean={self.z_mean * 1e3:.2f} mm, {self.steady} (spread "
                f"{self.spread:.1%}){imp}{air}, cycles {self.n_cycles - self.n_measure}.."
                f"{self.n_cycles - 1})")


def camera_acceleration(t: np.ndarray, z: np.ndarray, fps: float = 1000.0
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Z resampled at ``fps`` and differentiated twice (Savitzky–Golay, 11 samples,
    order 3), as a high-speed camera measures it. NaN gaps in z are interpolated over.

    Returns ``(t_cam, a_cam)`` in s and m/s²; ``z`` may be 2-D (runs × samples).
    """
    t = np.asarray(t, dtype=float)
    z = np.asarray(z, dtype=float)
    tc, zc = _resample(t, z, fps)
    from scipy.signal import savgol_filter  # here, not at import: observe.py says why

    return tc, savgol_filter(zc, SG_WINDOW, SG_ORDER, deriv=2, delta=1.0 / fps, axis=-1)


def _resample(t: np.ndarray, z: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps={fps!r}: must be a finite positive frame rate in Hz")
    n = math.floor((t[-1] - t[0]) * fps + 1e-6) + 1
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


def min_trace_end(n_cycles: int, frequency: float, fps: float = 1000.0) -> float:
    """The least end time (s) of a trace whose metrics cover cycles up to
    ``n_cycles − 1``: the filter needs (window − 1)/2 frames beyond n_cycles/f (§9)."""
    return n_cycles / frequency + SG_HALF / fps


def _cycle_count(t_end: float, frequency: float, fps: float, n_cycles: int | None) -> int:
    avail = math.floor((t_end - SG_HALF / fps) * frequency + 1e-6)
    if n_cycles is None:
        if avail < 1:
            raise ValueError(f"the trace ends at {t_end:.6g} s: it holds no whole cycle at "
                             f"{frequency:g} Hz followed by the {SG_HALF} frames the "
                             "acceleration filter needs")
        return avail
    if int(n_cycles) != n_cycles or n_cycles < 1:
        raise ValueError(f"n_cycles={n_cycles!r}: must be a whole number >= 1")
    need = min_trace_end(int(n_cycles), frequency, fps)
    if t_end < need - 1e-9:
        raise ValueError(
            f"the trace ends at {t_end:.6g} s, too short for metrics over n_cycles="
            f"{n_cycles} at {frequency:g} Hz: it must reach at least {need:.6g} s "
            f"(n_cycles/f plus {SG_HALF} frames at {fps:g} fps), or the Savitzky-Golay "
            "edge fit distorts the last cycle's peaks (MODEL.md §9). Simulate one more "
            "cycle (jbr.simulate does by default) or record longer.")
    return int(n_cycles)


def _spread(values: Sequence[np.ndarray], floors: Sequence[float]) -> np.ndarray:
    """Largest (max − min)/mean over the cycles (axis 1) of each array, per run."""
    out = np.zeros(values[0].shape[0])
    for v, fl in zip(values, floors):
        mean = np.maximum(np.abs(v.mean(axis=1)), fl)
        out = np.maximum(out, (v.max(axis=1) - v.min(axis=1)) / mean)
    return out


def steady_class(a_up_k: np.ndarray, a_down_k: np.ndarray, amplitude_k: np.ndarray,
                 cycles: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """(spread, class code) per run from per-cycle values (runs × cycles); codes index
    :data:`STEADY_CLASSES`. Period-2 needs at least two even and two odd cycles."""
    vals = [np.atleast_2d(a_up_k), np.atleast_2d(a_down_k), np.atleast_2d(amplitude_k)]
    floors = [_SPREAD_FLOOR["a"], _SPREAD_FLOOR["a"], _SPREAD_FLOOR["amplitude"]]
    spread = _spread(vals, floors)
    code = np.where(spread <= PERIODIC_SPREAD, 0, 2)
    par = np.asarray(cycles) % 2
    if min(np.sum(par == 0), np.sum(par == 1)) >= 2:
        even = _spread([v[:, par == 0] for v in vals], floors)
        odd = _spread([v[:, par == 1] for v in vals], floors)
        code = np.where((code == 2) & (even <= PERIODIC_SPREAD) & (odd <= PERIODIC_SPREAD),
                        1, code)
    return spread, code


def _near_contact(t_peak: np.ndarray, intervals: np.ndarray, margin: float) -> np.ndarray:
    """Whether each instant lies within ``margin`` of one of the (start, end) intervals."""
    if intervals.size == 0:
        return np.zeros(t_peak.shape, dtype=bool)
    lo = intervals[:, 0][None, :] - margin
    hi = intervals[:, 1][None, :] + margin
    tp = t_peak.reshape(-1, 1)
    return np.any((tp >= lo) & (tp <= hi), axis=1).reshape(t_peak.shape)


def metrics_arrays(t: np.ndarray, z: np.ndarray, frequency: float, duty: float = 0.5, *,
                   n_cycles: int | None = None, n_measure: int = 5, fps: float = 1000.0,
                   m_supply: np.ndarray | None = None, stop_events: Sequence[Any] | None = None
                   ) -> dict[str, Any]:
    """The §9 metrics of many runs sharing a time grid and command timing.

    Parameters
    ----------
    t : (samples,) array
        Time grid, s; t = 0 is the first UP command edge.
    z : (runs, samples) array
        Displacement, m.
    frequency, duty : float
        Command timing, Hz and fraction.
    n_cycles : int, optional
        Cycles before the end of the measured ones (default: all whole cycles the trace
        holds with the filter's (window − 1)/2 frames after them). A trace too short for
        the cycles asked is refused.
    n_measure : int
        Measured cycles: the last ``n_measure`` of the ``n_cycles`` (default 5).
    fps : float
        Camera frame rate of the acceleration estimator, Hz.
    m_supply : (runs, samples) array, optional
        Cumulative mass drawn from the feed, kg (a simulated trace's ``m_supply``): the
        air consumption is NaN without it.
    stop_events : sequence of StopEvents, optional
        One per run (a simulated trace's ``stop_events``): the impact figures are NaN
        without them.

    Returns
    -------
    dict
        Metric name -> array over runs (:data:`METRIC_NAMES`), ``steady`` (class codes),
        ``a_up_k``, ``a_down_k``, ``amplitude_k`` (runs × cycles), ``cycles`` and
        ``n_cycles``.
    """
    t = np.asarray(t, dtype=float)
    z2 = np.atleast_2d(np.asarray(z, dtype=float))
    if z2.shape[-1] != t.shape[0]:
        raise ValueError(f"z has {z2.shape[-1]} samples for {t.shape[0]} times")
    if not (math.isfinite(frequency) and frequency > 0):
        raise ValueError(f"frequency={frequency!r}: must be positive (Hz)")
    if not 0 < duty < 1:
        raise ValueError(f"duty={duty!r}: must lie in (0, 1)")
    n_cycles = _cycle_count(float(t[-1]), frequency, fps, n_cycles)
    if int(n_measure) != n_measure or not 1 <= n_measure <= n_cycles:
        raise ValueError(f"n_measure={n_measure!r}: must be a whole number in [1, "
                         f"n_cycles={n_cycles}]")
    runs = z2.shape[0]
    if stop_events is not None and len(stop_events) != runs:
        raise ValueError(f"stop_events has {len(stop_events)} entries for {runs} runs")

    # ---- per measured cycle: peaks, their instants, amplitudes
    tc, a = camera_acceleration(t, z2, fps)
    zc = _resample(t, z2, fps)[1]
    period = 1.0 / frequency
    cycles = list(range(n_cycles - n_measure, n_cycles))
    bounds = []
    for k in cycles:
        i0, im, i1 = np.searchsorted(tc, [k * period - 1e-9, (k + duty) * period - 1e-9,
                                          (k + 1) * period - 1e-9])
        if im <= i0 or i1 <= im:
            raise ValueError(f"cycle {k} has no samples at fps={fps:g} (frequency too high)")
        bounds.append((i0, im, i1))
    a_up_k = np.stack([a[:, i0:im].max(axis=1) for i0, im, _ in bounds], axis=1)
    a_down_k = np.stack([(-a[:, im:i1]).max(axis=1) for _, im, i1 in bounds], axis=1)
    t_up = np.stack([tc[i0 + a[:, i0:im].argmax(axis=1)] for i0, im, _ in bounds], axis=1)
    t_down = np.stack([tc[im + (-a[:, im:i1]).argmax(axis=1)] for _, im, i1 in bounds], axis=1)
    amp_k = np.stack([zc[:, i0:i1].max(axis=1) - zc[:, i0:i1].min(axis=1)
                      for i0, _, i1 in bounds], axis=1)
    j0, j1 = bounds[0][0], bounds[-1][2]
    a_up, a_down = a_up_k.mean(axis=1), a_down_k.mean(axis=1)
    spread, steady = steady_class(a_up_k, a_down_k, amp_k, cycles)
    out: dict[str, Any] = {
        "a_up": a_up, "a_down": a_down, "a_mix": np.minimum(a_up, a_down),
        "amplitude": amp_k.mean(axis=1), "z_mean": zc[:, j0:j1].mean(axis=1),
        "spread": spread, "steady": steady, "a_up_k": a_up_k, "a_down_k": a_down_k,
        "amplitude_k": amp_k, "cycles": cycles, "n_cycles": n_cycles,
    }
    out.update(_impacts(stop_events, runs, cycles, period, t_up, t_down, SG_HALF / fps))
    out.update(_air(t, m_supply, runs, cycles, period, frequency))
    return out


def _impacts(stop_events: Sequence[Any] | None, runs: int, cycles: Sequence[int],
             period: float, t_up: np.ndarray, t_down: np.ndarray, margin: float
             ) -> dict[str, np.ndarray]:
    """§9 end-stop impacts per run: counts per cycle and largest entry speed at each
    stop, and whether the peaks are impact-driven (NaN without events)."""
    names = ("impacts_bottom", "impacts_top", "impact_speed_bottom", "impact_speed_top",
             "a_up_impact", "a_down_impact")
    out = {n: np.full(runs, np.nan) for n in names}
    if stop_events is None:
        return out
    t0, t1 = cycles[0] * period, (cycles[-1] + 1) * period
    for r, ev in enumerate(stop_events):
        for side, entries in (("bottom", ev.entries("bottom")), ("top", ev.entries("top"))):
            t_e, v_e = entries
            inside = (t_e >= t0) & (t_e < t1)
            out[f"impacts_{side}"][r] = inside.sum() / len(cycles)
            out[f"impact_speed_{side}"][r] = v_e[inside].max() if inside.any() else 0.0
        iv = ev.contact_intervals()
        out["a_up_impact"][r] = float(_near_contact(t_up[r], iv, margin).mean() > 0.5)
        out["a_down_impact"][r] = float(_near_contact(t_down[r], iv, margin).mean() > 0.5)
    return out


def _air(t: np.ndarray, m_supply: np.ndarray | None, runs: int, cycles: Sequence[int],
         period: float, frequency: float) -> dict[str, np.ndarray]:
    """§9 air consumption: mass drawn from the feed per measured cycle (mean), kg, and
    the free-air flow Q_ANR = m f / ρ_ANR in NL/min."""
    if m_supply is None:
        return {"air_mass": np.full(runs, np.nan), "air_nlpm": np.full(runs, np.nan)}
    m2 = np.atleast_2d(np.asarray(m_supply, dtype=float))
    edges = np.array([k * period for k in cycles] + [(cycles[-1] + 1) * period])
    at = np.stack([np.interp(edges, t, row) for row in m2])
    mass = np.diff(at, axis=1).mean(axis=1)
    return {"air_mass": mass, "air_nlpm": mass * frequency / RHO_ANR * 1e3 * 60.0}


def metrics(trajectory: Any, *, n_cycles: int | None = None, n_measure: int = 5,
            fps: float = 1000.0, frequency: float | None = None, duty: float | None = None
            ) -> Metrics:
    """The §9 metrics of one simulated or measured trace.

    Parameters
    ----------
    trajectory : Trajectory or Measurement
        Anything with arrays ``t`` (s, t = 0 at an UP command edge) and ``z`` (m), and
        ``params`` giving ``frequency`` and ``duty`` (or pass them). A simulated trace
        also gives the impact figures (its ``stop_events``) and the air consumption (its
        ``m_supply``).
    n_cycles : int, optional
        The measured cycles end at cycle ``n_cycles − 1`` (default: the last whole cycle
        the trace holds with (window − 1)/2 = 5 frames after it; for ``jbr.simulate``'s
        default trace, 12). The trace must reach that far (MODEL.md §9): a shorter one
        is refused with the length it needs.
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
    ev = getattr(trajectory, "stop_events", None)
    m = metrics_arrays(trajectory.t, trajectory.z, f, d, n_cycles=n_cycles,
                       n_measure=n_measure, fps=fps,
                       m_supply=getattr(trajectory, "m_supply", None),
                       stop_events=None if ev is None else [ev])
    vals = {k: float(m[k][0]) for k in METRIC_NAMES}
    for k in ("a_up_impact", "a_down_impact"):
        vals[k] = None if math.isnan(vals[k]) else bool(vals[k])
    return Metrics(**vals, steady=STEADY_CLASSES[int(m["steady"][0])],
                   n_cycles=int(m["n_cycles"]), n_measure=n_measure,
                   cycles=tuple(m["cycles"]), a_up_k=m["a_up_k"][0],
                   a_down_k=m["a_down_k"][0], amplitude_k=m["amplitude_k"][0])
