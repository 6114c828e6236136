"""Cases for the discrepancy workflow made without the workflow's own machinery, and
without telling it the instrument truth (issue 12).

The piston comes from ``reference_model.solve`` (SciPy DOP853 on the MODEL.md RHS,
not the RK4 kernel, output every 0.1 ms); the instruments are written here, not taken
from ``jbr.observe``:

* pressure transducers: a first-order lag ``tau·y' = p − y``, ``y(0) = p(0)``
  (``scipy.signal.lsim``, input linear between samples), a constant offset per
  transducer, white noise 0.5 kPa;
* camera: the frame stamped t shows the piston at t − offset (offset per run), read
  from a cubic Hermite spline of (z, v), positions rounded to 0.8 mm.

Every case draws, from its own generator, what the workflow is not told:

* the transducer lag, uniform in 0–4 ms (``LAG_RANGE``);
* a camera offset per run, uniform within ±1 ms;
* a pressure offset per transducer, uniform within ±1 kPa;
* an unmodelled error: the three polytropic exponents of the truth each scaled by a
  factor within ±2 % (k_out only upwards: MODEL.md's range starts at 1.0), while the
  model keeps the MODEL.md values;

and, known to the user (it is in ``base``), the tube length, log-uniform in 1–4 m in
every case (transit 2.9–11.7 ms), so geometry alone cannot tell the delay pair apart.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.signal import StateSpace, lsim

import jbr
import reference_model as rm
from synthetic import OPERATING_POINTS, TRUE_RIG

REF_DT = 1e-4  # s, output grid of the reference solutions
FPS = 1000.0  # Hz, camera and DAQ rate
Z_STEP = 0.8e-3  # m, position quantum (1.25 px/mm video)
P_NOISE = 500.0  # Pa, pressure noise (1 sigma)
LAG_RANGE = (0.0, 4e-3)  # s, transducer lag drawn per case
MAX_CAMERA_OFFSET = 1e-3  # s
MAX_P_OFFSET = 1e3  # Pa
K_ERROR = 0.02  # relative error of the polytropic exponents
TUBE_RANGE = (1.0, 4.0)  # m, log-uniform
C_SOUND = math.sqrt(1.4 * 287.0 * 293.15)  # MODEL.md §1, m/s

#: empirical parameters of the rig (away from jbr.Params' defaults, which base keeps)
#: and the operating points: those of the kernel-made synthetic runs, so the two kinds
#: of case differ only in who made them
RIG = TRUE_RIG
POINTS = OPERATING_POINTS


@dataclass(frozen=True)
class Truth:
    """What generated a case: the rig (as a MODEL.md parameter dict, exponents
    perturbed), the lag (s), per-run camera offsets (s), per-transducer offsets (Pa)."""

    rig: dict
    lag: float
    time_offsets: tuple[float, ...]
    p_offsets: dict

    @property
    def tube_transit(self) -> float:
        return self.rig["tube_l"] / C_SOUND


@functools.cache
def _solve(rig_json: str, t_end: float) -> dict:
    # rtol 1e-8: within ~1e-6 m of the 1e-10 solution, far below the 0.8 mm quantum
    return rm.solve(json.loads(rig_json), t_end, sample_dt=REF_DT, rtol=1e-8)


def reference(rig: dict, t_end: float) -> dict:
    """The reference solution of ``rig`` (a MODEL.md dict) on [0, t_end], cached."""
    t_end = math.ceil(t_end / REF_DT) * REF_DT
    return _solve(json.dumps(rig, sort_keys=True), round(t_end, 10))


def lagged(t: np.ndarray, p: np.ndarray, tau: float) -> np.ndarray:
    """First-order transducer ``tau·y' = p − y`` from ``y(0) = p(0)``."""
    if tau <= 0:
        return p.copy()
    sys_ = StateSpace([[-1.0 / tau]], [[1.0 / tau]], [[1.0]], [[0.0]])
    _, y, _ = lsim(sys_, p, t, X0=[p[0]])
    return np.asarray(y, float)


def make_case(effect_fields: dict | None = None, *, seed: int, points=POINTS[:4],
              n_cycles: float = 4, lag: float | None = None, tube_l: float | None = None,
              rig: jbr.Params = RIG, k_error: float = K_ERROR
              ) -> tuple[list[jbr.Measurement], jbr.Params, Truth]:
    """(measurements, base, truth): ``effect_fields`` (MODEL.md §8 fields) in the truth;
    ``base`` is what the user knows (the geometry, tube length included; empirical
    parameters at jbr.Params' defaults; no effect; nothing of the instruments). ``lag``
    and ``tube_l`` are drawn unless given."""
    rng = np.random.default_rng(seed)
    lag = float(rng.uniform(*LAG_RANGE)) if lag is None else float(lag)
    if tube_l is None:
        tube_l = float(math.exp(rng.uniform(*np.log(TUBE_RANGE))))
    truth = rig.replace(tube_l=tube_l, **(effect_fields or {})).to_dict()
    for k, lo in (("k_in", -k_error), ("k_out", 0.0), ("k_vol", -k_error)):
        truth[k] = truth[k] * (1.0 + rng.uniform(lo, k_error))
    offs = {c: float(rng.uniform(-MAX_P_OFFSET, MAX_P_OFFSET)) for c in ("p_lower", "p_upper")}
    cams = rng.uniform(-MAX_CAMERA_OFFSET, MAX_CAMERA_OFFSET, len(points))
    runs = []
    for k, (op, cam) in enumerate(zip(points, cams)):
        rig_k = dict(truth, **op)
        t = np.arange(0.0, n_cycles / op["frequency"], 1.0 / FPS)
        ref = reference(rig_k, t[-1] + 0.005)
        spline = CubicHermiteSpline(ref["t"], ref["z"], ref["v"])
        s = t - cam
        z = np.where(s > 0.0, spline(np.clip(s, 0.0, None)), 0.0)
        z = np.round(z / Z_STEP) * Z_STEP
        idx = np.rint(t / REF_DT).astype(int)
        pres = {c: lagged(ref["t"], ref[c], lag)[idx] + offs[c]
                + rng.normal(0.0, P_NOISE, t.size) for c in ("p_lower", "p_upper")}
        opp = {n: op.get(n, getattr(jbr.Params(), n))
               for n in ("p_feed", "frequency", "m_load", "duty")}
        runs.append(jbr.Measurement(t, z, params=jbr.Params(**opp), name=f"ref{k}", **pres))
    base = jbr.Params(tube_l=tube_l)
    return runs, base, Truth(truth, lag, tuple(float(c) for c in cams), offs)
