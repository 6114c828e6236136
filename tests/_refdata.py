"""Measurements for the fit tests made without the fitter's own machinery.

The piston comes from ``reference_model.solve`` (SciPy DOP853 on the MODEL.md RHS,
not the RK4 kernel) on a fine 50 µs grid; the instruments are written here, not taken
from ``jbr.observe``:

* pressure transducers: a first-order lag ``tau·y' = p - y``, ``y(0) = p(0)``,
  integrated by ``scipy.signal.lsim`` (matrix exponential of the state-space system,
  input linear between the fine samples), then white noise (0.5 kPa) at the DAQ;
* camera: the sample stamped t shows the piston at t - offset, the offset drawn per
  run (uniform within ±1 ms), read from a cubic Hermite spline of (z, v) (the piston
  rests at z = 0 before t = 0); positions rounded to 0.8 mm (1.25 px/mm video).

``trajectories`` caches the clean reference solutions (one per rig and operating
point), so many noise realisations can be drawn onto one set: ``draw_runs`` only
samples, filters and adds noise (milliseconds per run).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.signal import StateSpace, lfilter, lsim

import jbr
import reference_model as rm

FINE_DT = 5e-5  # s, output grid of the reference solutions
FPS = 1000.0  # Hz, camera and DAQ rate
Z_STEP = 0.8e-3  # m, position quantum
P_NOISE = 500.0  # Pa, pressure noise (1 sigma)
MAX_OFFSET = 1e-3  # s, camera offsets are drawn uniformly in ±MAX_OFFSET

#: The rig the fit tests measure: empirical parameters away from jbr.Params' defaults
#: (cf 0.8, lv 0.5, fric_beta 30, fric_alpha 1.0), from tests/synthetic.TRUE_RIG
#: (0.65, 0.9, 45, 1.15), and a non-default tube length the user knows.
TRUE_RIG = jbr.Params(cf=0.71, lv=0.68, fric_beta=38.0, fric_alpha=1.22, tube_l=0.65)
#: The transducer lag of that rig, s (the fit's default lag is 0, jbr.diagnose's 2 ms).
TRUE_LAG = 2.6e-3
#: What the user knows of the rig: its geometry, nothing of the empirical parameters.
KNOWN_RIG = jbr.Params(tube_l=TRUE_RIG.tube_l)
EMPIRICAL = ("cf", "lv", "fric_beta", "fric_alpha")

#: Operating points (none is jbr.Params' default 25 psig, 5.3 Hz, 3.951 kg, duty 0.5).
POINTS = (
    dict(p_feed=jbr.psig(28), frequency=5.8, m_load=3.4),
    dict(p_feed=jbr.psig(38), frequency=7.2, m_load=2.7, duty=0.45),
    dict(p_feed=jbr.psig(44), frequency=4.4, m_load=5.6),
    dict(p_feed=jbr.psig(22), frequency=4.9, m_load=2.2, duty=0.55),
)


@dataclass(frozen=True)
class Truth:
    """What generated a set of runs (per run: camera offset, s)."""

    rig: jbr.Params
    lag: float
    time_offsets: tuple[float, ...]


def _t_end(p: jbr.Params, n_cycles: int) -> float:
    """The record length plus the 10 ms the fitter simulates past it, on FINE_DT."""
    return math.ceil((n_cycles / p.frequency + 0.02) / FINE_DT) * FINE_DT


@functools.cache
def _solve(rig_json: str, n_cycles: int) -> dict:
    p = jbr.Params.from_json(rig_json)
    return rm.solve(p.to_dict(), _t_end(p, n_cycles), sample_dt=FINE_DT)


def trajectories(rig: jbr.Params = TRUE_RIG, points=POINTS, n_cycles: int = 3) -> list[dict]:
    """Reference solutions (cached) of ``rig`` at each operating point."""
    return [_solve(rig.replace(**op).to_json(), n_cycles) for op in points]


def lagged(t: np.ndarray, p: np.ndarray, tau: float) -> np.ndarray:
    """First-order transducer ``tau·y' = p - y`` from ``y(0) = p(0)`` (lsim, exact for
    p linear between samples)."""
    if tau <= 0:
        return p.copy()
    sys_ = StateSpace([[-1.0 / tau]], [[1.0 / tau]], [[1.0]], [[0.0]])
    _, y, _ = lsim(sys_, p, t, X0=[p[0]])
    return np.asarray(y, float)


def _camera(ref: dict, t: np.ndarray, offset: float) -> np.ndarray:
    spline = CubicHermiteSpline(ref["t"], ref["z"], ref["v"])
    s = t - offset
    return np.where(s > 0.0, spline(np.clip(s, 0.0, None)), 0.0)


def _noise(rng: np.random.Generator, sigma: float, rho: float, n: int) -> np.ndarray:
    """Gaussian noise of standard deviation sigma, white or AR(1) with coefficient rho."""
    e = rng.normal(0.0, sigma, n)
    if rho:
        e = lfilter([np.sqrt(1.0 - rho * rho)], [1.0, -rho], e, zi=[rho * e[0]])[0]
    return e


def draw_runs(seed: int, *, rig: jbr.Params = TRUE_RIG, points=POINTS, n_cycles: int = 3,
              lag: float = TRUE_LAG, time_offsets=None, z_step: float = Z_STEP,
              p_noise: float = P_NOISE, z_noise: float = 0.0, p_rho: float = 0.0) -> tuple[list[jbr.Measurement], Truth]:
    """One noise realisation of ``rig`` at ``points``: Measurements (operating point
    only in their params) and the Truth. Camera offsets are drawn per run from ``seed``
    unless given."""
    rng = np.random.default_rng(seed)
    refs = trajectories(rig, points, n_cycles)
    if time_offsets is None:
        time_offsets = rng.uniform(-MAX_OFFSET, MAX_OFFSET, len(points))
    runs = []
    for k, (op, ref, off) in enumerate(zip(points, refs, time_offsets)):
        p = rig.replace(**op)
        t = np.arange(0.0, n_cycles / p.frequency, 1.0 / FPS)
        idx = np.rint(t / FINE_DT).astype(int)  # the DAQ grid lies on the fine grid
        assert np.allclose(ref["t"][idx], t, rtol=0, atol=1e-12)
        z = _camera(ref, t, off) + (rng.normal(0.0, z_noise, t.size) if z_noise else 0.0)
        z = np.round(z / z_step) * z_step if z_step else z
        pres = {c: lagged(ref["t"], ref[c], lag)[idx] + _noise(rng, p_noise, p_rho, t.size)
                for c in ("p_lower", "p_upper")}
        opp = {k2: getattr(p, k2) for k2 in ("p_feed", "frequency", "m_load", "duty")}
        runs.append(jbr.Measurement(t, z, params=jbr.Params(**opp), name=f"ref{k}", **pres))
    return runs, Truth(rig, lag, tuple(float(o) for o in time_offsets))
