"""The estimation core shared by ``jbr.fit`` (fitting.py) and the discrepancy workflow
(discrepancy/): the output-error least-squares problem over measured runs, start points,
horizon continuation, the bounded optimiser, and the parameter covariance (the
Jacobian's inverse on unit-norm columns and the residual-autocorrelation sandwich)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._effects import effect_bounds, effect_scales
from .observe import (
    CHANNELS,
    OBSERVATION_BOUNDS,
    OBSERVATION_FIELDS,
    Observation,
    noise_level,
    observe,
)
from .params import FIELDS, Params
from .simulate import simulate_batch

__all__ = ["Problem", "Optimum", "optimise", "uncertainty", "random_starts", "staged",
           "hac_cov", "jtj_inv", "unit_columns", "horizons", "truncate", "as_list", "field_of", "quantum",
           "DEFAULT_FREE", "DEFAULT_BOUNDS", "PER_RUN_FIELDS", "SCALE", "HORIZON_CYCLES"]

DEFAULT_FREE = ("cf", "lv", "fric_beta", "fric_alpha")
#: physical bounds of the empirical parameters (and a few others) used by default
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "cf": (0.05, 1.5), "lv": (0.0, 10.0), "fric_beta": (0.0, 2000.0), "fric_alpha": (0.2, 3.0),
    **effect_bounds(),  # the §8 effects' fields (jbr/_effects.py)
    "k_in": (1.0, 1.6), "k_out": (1.0, 1.6), "k_vol": (1.0, 1.6),
    **OBSERVATION_BOUNDS,
}
# typical magnitudes: parameters are scaled by these inside the optimiser
SCALE = {"cf": 0.8, "lv": 0.5, "fric_beta": 30.0, "fric_alpha": 1.0, **effect_scales(),
          "lag": 2e-3, "time_offset": 1e-3, "p_offset": 500.0, "k_in": 1.0, "k_out": 1.0,
          "k_vol": 1.0}
FINE_DT = 2e-4  # s, simulated output grid (the lag filter needs it finer than 1 ms)
#: observation nuisances that can be fitted once per run (``per_run=``): each video has
#: its own camera sync, and a transducer can drift between runs
PER_RUN_FIELDS = ("time_offset", "p_offset")


def field_of(name: str) -> tuple[str, int | None]:
    """``"time_offset[2]"`` -> ``("time_offset", 2)``; a shared name -> ``(name, None)``."""
    if name.endswith("]") and "[" in name:
        field_, idx = name[:-1].split("[", 1)
        return field_, int(idx)
    return name, None


def check_free(free: Sequence[str], per_run: Sequence[str]
                ) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The names to fit: Params fields (continuous, not the operating point) or
    observation nuisances, no repeats; per-run nuisances only from PER_RUN_FIELDS."""
    free = tuple(free)
    if not free:
        raise ValueError("free is empty: name at least one parameter to fit")
    for name in free:
        if name not in FIELDS and name not in OBSERVATION_FIELDS:
            raise ValueError(f"free parameter {name!r} is neither a Params field nor an "
                             f"observation nuisance ({', '.join(OBSERVATION_FIELDS)})")
        if name in ("flow_law", "tube_delay", "n_rods"):
            raise ValueError(f"free parameter {name!r} is not continuous; set it in base")
        if name in ("p_feed", "frequency", "m_load", "duty"):
            raise ValueError(f"free parameter {name!r} is part of each run's operating "
                             "point, not of the rig")
    if len(set(free)) != len(free):
        raise ValueError(f"free repeats a name: {free}")
    per_run = tuple(per_run)
    for name in per_run:
        if name not in PER_RUN_FIELDS:
            raise ValueError(f"per_run name {name!r}: only {', '.join(PER_RUN_FIELDS)} "
                             "can be fitted per run")
        if name in free:
            raise ValueError(f"{name!r} is both in free (one value for all runs) and "
                             "in per_run (one per run)")
    if len(set(per_run)) != len(per_run):
        raise ValueError(f"per_run repeats a name: {per_run}")
    return free, per_run


def check_weights(weights: Mapping[str, float] | None) -> dict[str, float]:
    """Noise levels given by the user: keys z, p or a pressure channel, positive."""
    w = dict(weights or {})
    for k in w:
        if k not in ("z", "p", "p_lower", "p_upper"):
            raise ValueError(f"weights key {k!r}: use 'z' (m) and 'p' (Pa) or the channel "
                             "names")
        if not (np.isfinite(w[k]) and w[k] > 0):
            raise ValueError(f"weights[{k!r}]={w[k]!r}: must be a positive noise level")
    return w


def as_list(measurements: Any) -> list:
    from .measure import Measurement

    ms = [measurements] if isinstance(measurements, Measurement) else list(measurements)
    if not ms:
        raise ValueError("measurements is empty: give at least one jbr.Measurement")
    for i, m in enumerate(ms):
        if not isinstance(m, Measurement):
            raise TypeError(f"measurements[{i}] is a {type(m).__name__}, expected jbr.Measurement")
    return ms


class Problem:
    """The joint least-squares problem: runs, free parameters, weights, observation.

    ``residuals(theta)`` and ``jacobian(theta)`` simulate every run (and every
    finite-difference column) in one batched kernel call.
    """

    def __init__(self, measurements: Any, free: Sequence[str], base: Params,
                 bounds: Mapping[str, tuple[float, float]] | None = None,
                 weights: Mapping[str, float] | None = None,
                 observation: Observation | None = None, dt: float | None = None,
                 threads: int | None = None, channels: Sequence[str] = CHANNELS,
                 per_run: Sequence[str] = ()):
        self.ms = as_list(measurements)
        if not isinstance(base, Params):
            raise TypeError(f"base must be jbr.Params, got {type(base).__name__}")
        free, per_run = check_free(free, per_run)
        self.per_run = per_run
        #: the parameter vector: the shared names, then ``name[i]`` for each per-run
        #: nuisance and run i
        self.free = free + tuple(f"{n}[{i}]" for n in per_run for i in range(len(self.ms)))
        self.base = base
        self.obs0 = observation or Observation()
        self.dt = dt
        self.threads = threads
        self.channels = tuple(channels)
        self.lo, self.hi = self._bounds(bounds or {})
        self.scale = np.array([SCALE.get(field_of(n)[0], max(abs(self.value0(n)), 1e-12))
                               for n in self.free])
        # per run, per channel: sample mask and noise level
        self.blocks: list[tuple[int, str, np.ndarray, float]] = []
        #: per block: ``(quantum, readings)`` when the readings lie on a grid (a camera
        #: rounding positions to whole pixels), else None (:func:`quantum`)
        self.quanta: list[tuple[float, np.ndarray] | None] = []
        w = check_weights(weights)
        for i, m in enumerate(self.ms):
            for c in self.channels:
                y = getattr(m, c, None)
                if y is None:
                    continue
                mask = np.isfinite(y)
                sigma = w.get(c, w.get("p") if c != "z" else None)
                if sigma is None:
                    sigma = max(noise_level(m.t, y), 1e-5 if c == "z" else 10.0)
                self.blocks.append((i, c, mask, float(sigma)))
                q = quantum(y[mask]) if c == "z" else None
                self.quanta.append((q, y[mask]) if q else None)
        self.n_res = sum(int(b[2].sum()) for b in self.blocks)
        if self.n_res <= len(self.free):
            raise ValueError(f"{self.n_res} residuals cannot determine {len(self.free)} "
                             "parameters")
        self.n_sims = 0

    # ---------------------------------------------------------------- parameters
    def value0(self, name: str) -> float:
        name = field_of(name)[0]
        if name in OBSERVATION_FIELDS:
            return float(getattr(self.obs0, name))
        return float(getattr(self.base, name))

    def _bounds(self, user: Mapping[str, tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = [], []
        for k in user:
            if k not in self.free and k not in self.per_run:
                raise ValueError(f"bounds given for {k!r}, which is not free ({self.free})")
        for name in self.free:
            n = field_of(name)[0]  # a per-run nuisance takes its field's bounds
            if name in user:
                a, b = (float(v) for v in user[name])
            elif n in user:
                a, b = (float(v) for v in user[n])
            elif n in DEFAULT_BOUNDS:
                a, b = DEFAULT_BOUNDS[n]
            else:
                md = FIELDS[n].metadata
                a, b = md["lo"], md["hi"]
            if n in FIELDS:  # stay inside the field's valid range
                md = FIELDS[n].metadata
                eps = 1e-9 * max(abs(md["hi"] - md["lo"]), 1e-300)
                a = max(a, md["lo"] + (eps if md["lo_open"] else 0.0))
                b = min(b, md["hi"] - (eps if md["hi_open"] else 0.0))
            if not (np.isfinite(a) and np.isfinite(b) and a < b):
                raise ValueError(f"bounds[{n!r}]=({a!r}, {b!r}): need finite low < high")
            lo.append(a)
            hi.append(b)
        return np.array(lo), np.array(hi)

    def split(self, theta: Sequence[float]) -> tuple[Params, Observation]:
        """The rig and the shared observation (per-run nuisances: :meth:`observations`)."""
        pk = {n: float(v) for n, v in zip(self.free, theta) if n in FIELDS}
        ok = {n: float(v) for n, v in zip(self.free, theta) if n in OBSERVATION_FIELDS}
        return self.base.replace(**pk), self.obs0.replace(**ok)

    def observations(self, theta: Sequence[float]) -> tuple[Observation, ...]:
        """The observation of each run: the shared one with the run's own nuisances."""
        obs = self.split(theta)[1]
        per: list[dict[str, float]] = [{} for _ in self.ms]
        for name, v in zip(self.free, theta):
            n, i = field_of(name)
            if i is not None:
                per[i][n] = float(v)
        return tuple(obs.replace(**kw) for kw in per)

    def _obs_of(self, theta: np.ndarray) -> Any:
        """What ``_residual_of`` takes: one Observation, or one per run with per_run."""
        return self.observations(theta) if self.per_run else self.split(theta)[1]

    def run_params(self, rig: Params) -> list[Params]:
        return [rig.replace(**m.operating_point) for m in self.ms]

    # ------------------------------------------------------------------ simulate
    def _simulate(self, thetas: Sequence[np.ndarray]) -> list[tuple[list[Any], Observation]]:
        plist, obs = [], []
        for th in thetas:
            plist.extend(self.run_params(self.split(th)[0]))
            obs.append(self._obs_of(th))
        t_end = [max(float(m.t[-1]) + 0.01, 10 * FINE_DT) for m in self.ms] * len(thetas)
        try:
            res = simulate_batch(plist, t_end=t_end, dt=self.dt, sample_dt=FINE_DT,
                                 threads=self.threads, throw=False)
        except ValueError as exc:  # a trial point the kernel cannot integrate at this dt
            raise FloatingPointError(str(exc)) from None
        self.n_sims += len(plist)
        k = len(self.ms)
        return [(list(res.runs[j * k:(j + 1) * k]), obs[j]) for j in range(len(thetas))]

    def _residual_of(self, runs: list[Any], obs: Observation) -> np.ndarray:
        out = []
        preds: dict[int, dict[str, np.ndarray]] = {}
        for i, c, mask, sigma in self.blocks:
            tr = runs[i]
            if not tr.success:
                raise FloatingPointError(tr.message)
            if i not in preds:
                preds[i] = observe(tr, self.ms[i].t, obs[i] if isinstance(obs, tuple) else obs)
            y = getattr(self.ms[i], c)
            out.append((preds[i][c][mask] - y[mask]) / sigma)
        return np.concatenate(out)

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        (runs, obs), = self._simulate([np.asarray(theta, float)])
        return self._residual_of(runs, obs)

    def residuals_and_jacobian(self, theta: np.ndarray, rel_step: float = 1e-3
                               ) -> tuple[np.ndarray, np.ndarray]:
        """Residuals and a forward-difference Jacobian from one batched call (columns of
        observation nuisances reuse the unperturbed simulation)."""
        theta = np.asarray(theta, float)
        h = rel_step * self.scale
        cols = []
        for j in range(len(theta)):
            th = theta.copy()
            step = h[j] if theta[j] + h[j] <= self.hi[j] else -h[j]
            th[j] += step
            cols.append((th, step))
        physical = [j for j, n in enumerate(self.free)
                    if field_of(n)[0] not in OBSERVATION_FIELDS]
        try:
            simulated = self._simulate([theta] + [cols[j][0] for j in physical])
        except FloatingPointError:  # one column cannot run: evaluate them one by one
            sims = None
        else:
            sims = [simulated[0]] + [(simulated[0][0], self._obs_of(th)) for th, _ in cols]
            for k, j in enumerate(physical):
                sims[1 + j] = simulated[1 + k]
        if sims is None:
            r0 = self.residuals(theta)
            jac = np.zeros((r0.size, len(theta)))
            for j, (_, step) in enumerate(cols):
                for s_ in (step, -step):
                    th2 = theta.copy()
                    th2[j] += s_
                    try:
                        jac[:, j] = (self.residuals(th2) - r0) / s_
                        break
                    except FloatingPointError:
                        continue
            return r0, jac
        r0 = self._residual_of(*sims[0])
        jac = np.empty((r0.size, len(theta)))
        for j, (sim, (_, step)) in enumerate(zip(sims[1:], cols)):
            try:
                jac[:, j] = (self._residual_of(*sim) - r0) / step
            except FloatingPointError:
                jac[:, j] = 0.0
        return r0, jac

    def rmse(self, theta: np.ndarray) -> dict[tuple[int, str], float]:
        """RMSE per (run, channel) in SI units (m, Pa)."""
        (runs, obs), = self._simulate([np.asarray(theta, float)])
        r = self._residual_of(runs, obs)
        out, k = {}, 0
        for i, c, mask, sigma in self.blocks:
            n = int(mask.sum())
            out[(i, c)] = float(np.sqrt(np.mean(r[k:k + n] ** 2)) * sigma)
            k += n
        return out


def unit_columns(jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Jacobian with every column scaled to unit norm, and the norms (a column of
    zeros is left as it is; its norm is reported as 0).

    Parameters of very different scales (a leak area in m² next to a discharge
    coefficient) make the raw Jacobian's conditioning a statement about units; on unit
    columns it is one about the directions the data can tell apart."""
    norms = np.linalg.norm(jac, axis=0)
    return jac / np.where(norms > 0, norms, 1.0), norms


def jtj_inv(jac: np.ndarray) -> np.ndarray:
    """(JᵀJ)⁻¹ computed on unit-norm columns (:func:`unit_columns`): parameters of very
    different scales leave JᵀJ too ill-conditioned for a direct pseudo-inverse, which
    would silently drop the small directions."""
    js, norms = unit_columns(jac)
    norms = np.where(norms > 0, norms, 1.0)
    return np.linalg.pinv(js.T @ js) / np.outer(norms, norms)


def bandwidth(r: np.ndarray) -> int:
    """Andrews' (1991) AR(1) plug-in bandwidth of the Bartlett kernel for one block of
    residuals: 1.1447·(α n)^(1/3), α = 4ρ²/((1 − ρ)²(1 + ρ)²), ρ the lag-1
    autocorrelation (clipped to [0, 0.97]). White residuals get 0–3 lags, AR(1) noise
    with ρ = 0.8 over 2000 samples about 40."""
    den = float(r @ r)
    if r.size < 3 or den <= 0:
        return 0
    rho = min(max(float(r[1:] @ r[:-1]) / den, 0.0), 0.97)
    alpha = 4.0 * rho**2 / ((1.0 - rho) ** 2 * (1.0 + rho) ** 2)
    return int(min(np.ceil(1.1447 * (alpha * r.size) ** (1.0 / 3.0)), r.size - 1))


def quantum(y: np.ndarray) -> float | None:
    """The step of the grid the readings ``y`` lie on (positions rounded to whole
    pixels), or None: fewer than two levels, a step at float resolution, or levels that
    are not whole multiples of the smallest step (within 0.1 %)."""
    u = np.unique(y[np.isfinite(y)])
    if u.size < 2:
        return None
    q = float(np.min(np.diff(u)))
    if q <= 1e-9 * max(float(np.max(np.abs(u))), 1e-300):
        return None
    k = (u - u[0]) / q
    return q if float(np.max(np.abs(k - np.rint(k)))) < 1e-3 else None


QUANT_HARMONICS = 32  # Fourier terms of the rounding-error covariance (the rest: white)


def quantisation_s(jb: np.ndarray, x: np.ndarray, var: float) -> np.ndarray:
    """Σ_t Σ_s J_t J_sᵀ C(x_t − x_s) for rounding to a unit grid at an unknown phase:
    the error of a reading is a sawtooth of the true position x (in steps), so two
    readings Δ apart have covariance C(Δ) = var·(1 − 6u(1 − u)), u = frac(Δ), whatever
    their time apart; var = step²/12. Summed through the Fourier series C(Δ) =
    Σ_m 6·var/(π²m²)·cos(2πmΔ) (positive semi-definite by construction), harmonics
    past :data:`QUANT_HARMONICS` as white noise."""
    s = np.zeros((jb.shape[1], jb.shape[1]))
    left = var
    for m in range(1, QUANT_HARMONICS + 1):
        cm = 6.0 * var / (np.pi * m) ** 2
        a, b = jb.T @ np.cos(2 * np.pi * m * x), jb.T @ np.sin(2 * np.pi * m * x)
        s += cm * (np.outer(a, a) + np.outer(b, b))
        left -= cm
    return s + left * (jb.T @ jb)


def hac_cov(jac: np.ndarray, r: np.ndarray, blocks: list, lag: int | None = None,
             quanta: Sequence[tuple[float, np.ndarray] | None] | None = None) -> np.ndarray:
    """Autocorrelation-consistent covariance of the least-squares estimate,
    (JᵀJ)⁻¹ S (JᵀJ)⁻¹ with S = Σ_blocks Σ_l w_l γ_l (Σ_t J_{t+l} J_tᵀ + transpose):
    γ_l the residual autocovariance of each run/channel (assumed stationary within
    it), w_l Bartlett weights over ``lag`` lags (default: :func:`bandwidth` per
    block).

    Not the Newey–West estimator on the scores J_t r_t it replaces: on reference-model
    data (3 cycles, 2 runs, 24 noise seeds) that one's S, dominated by the few
    high-leverage samples at edges and impacts, was so noisy at 20 lags that the full
    covariance was too small in its weak directions (mean δᵀΣ⁻¹δ/k = 1.60, outside the
    99 % χ² interval [0.70, 1.36]; 1.2 at 0 lags). The residual autocovariance is
    estimated from every sample of a block instead, and the bandwidth follows it.

    Rounded readings (``quanta[b] = (step, readings)`` for block b, :func:`quantum`):
    their error is a function of the true position, not noise in time, so it is
    correlated between readings at nearby heights however far apart in time (the same
    height passed at the same speed on the rise and the fall, in every cycle; the
    ~10 ms a turning point dwells inside one step). A stationary γ_l averages those
    few correlated stretches away (lag-1 correlation 0.04), and on 2 operating points x
    2 cycles, 0.8 mm steps, the standard errors were too small (mean δᵀΣ⁻¹δ/k = 1.16 ±
    0.02 over 600 seeds, time offsets' spread 1.27x their standard error). Such a
    block takes the rounding covariance :func:`quantisation_s` at the fitted
    positions (readings + residuals), plus the stationary estimate scaled by the share
    of the residual variance the rounding (step²/12) does not explain (1.05 on the
    same 600 seeds)."""
    inv = jtj_inv(jac)
    s = np.zeros((jac.shape[1], jac.shape[1]))
    k = 0
    for b, (_, _, mask, sigma) in enumerate(blocks):
        n = int(mask.sum())
        jb, rb = jac[k:k + n], r[k:k + n]
        k += n
        nl = bandwidth(rb) if lag is None else min(int(lag), n - 1)
        sb = (rb @ rb / n) * (jb.T @ jb)
        for lg in range(1, nl + 1):
            w = (1.0 - lg / (nl + 1.0)) * float(rb[lg:] @ rb[:-lg]) / n
            m = jb[lg:].T @ jb[:-lg]
            sb += w * (m + m.T)
        quant = quanta[b] if quanta is not None else None
        if quant is not None:
            step, y = quant
            var_q = (step / sigma) ** 2 / 12.0  # rounding variance, residual units
            rest = max(0.0, 1.0 - var_q / max(float(rb @ rb) / n, 1e-300))
            sb = quantisation_s(jb, (y + sigma * rb) / step, var_q) + rest * sb
        s += sb
    dof = max(jac.shape[0] - jac.shape[1], 1)
    return inv @ s @ inv * (jac.shape[0] / dof)


HORIZON_CYCLES = (1, 2, 4, 8)  # cycles of the continuation stages before the full records


def horizons(ms: Sequence[Any]) -> list[int]:
    """Continuation stages (cycles) shorter than the shortest record."""
    shortest = min(float(m.t[-1]) * m.params.frequency for m in ms)
    return [h for h in HORIZON_CYCLES if h < 0.8 * shortest]


def truncate(m: Any, n_cycles: float) -> Any:
    """The first ``n_cycles`` of a measurement."""
    from .measure import Measurement

    k = int(np.searchsorted(m.t, n_cycles / m.params.frequency, side="right"))
    cut = {c: (getattr(m, c)[:k] if getattr(m, c) is not None else None)
           for c in ("p_lower", "p_upper")}
    return Measurement(m.t[:k], m.z[:k], params=m.params, name=m.name, **cut)


@dataclass(frozen=True)
class Optimum:
    """The best of several bounded least-squares runs: the parameters ``x`` (physical
    units), its ``cost`` (½ Σ r²), whether the optimiser reported convergence, its
    message, and the final cost of every start in order."""

    x: np.ndarray
    cost: float
    success: bool
    message: str
    start_costs: tuple[float, ...]


def optimise(prob: Problem, starts: Iterable[np.ndarray], max_nfev: int = 60) -> Optimum:
    """Bounded trust-region least squares of ``prob`` from each start; the best wins.
    Residuals and the forward-difference Jacobian of a point share one batched call."""
    from scipy.optimize import least_squares

    sc = prob.scale
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def both(xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = np.asarray(xs).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = prob.residuals_and_jacobian(xs * sc)
        return cache[key]

    def fun(xs: np.ndarray) -> np.ndarray:
        key = np.asarray(xs).tobytes()
        if key in cache:
            return cache[key][0]
        try:
            return prob.residuals(xs * sc)
        except FloatingPointError:  # a blown-up trial point: a wall, not a crash
            return np.full(prob.n_res, 1e6)

    def jac(xs: np.ndarray) -> np.ndarray:
        return both(xs)[1] * sc

    best, costs = None, []
    for s in starts:
        x0 = np.clip(np.asarray(s, float), prob.lo, prob.hi) / sc
        sol = least_squares(fun, x0, jac=jac, bounds=(prob.lo / sc, prob.hi / sc),
                            method="trf", x_scale=1.0, max_nfev=max_nfev, xtol=1e-8,
                            ftol=1e-10)
        costs.append(float(sol.cost))
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        raise ValueError("no start points")
    return Optimum(best.x * sc, float(best.cost), bool(best.success), str(best.message),
                   tuple(costs))


def random_starts(prob: Problem, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``n`` start points drawn uniformly in the middle half of each bound (away from
    the walls, where the trust region stalls)."""
    return [prob.lo + rng.uniform(0.25, 0.75, size=len(prob.lo)) * (prob.hi - prob.lo)
            for _ in range(int(n))]


def staged(make_problem: Callable[[list], Problem], measurements: Sequence[Any],
           starts: Iterable[np.ndarray], max_nfev: int) -> tuple[list[np.ndarray], int]:
    """Horizon continuation: long records make the output-error objective multimodal (a
    small parameter error becomes a phase slip after a few cycles), so each start is
    first fitted on the first cycles of every run (:data:`HORIZON_CYCLES`), then on
    longer spans; ``make_problem(runs)`` builds the problem on truncated runs. Returns
    the continued starts and the simulations they took."""
    out, n_sims = [], 0
    hz = horizons(measurements)
    for x in starts:
        for n_cyc in hz:
            short = make_problem([truncate(m, n_cyc) for m in measurements])
            x = optimise(short, [x], max_nfev).x
            n_sims += short.n_sims
        out.append(x)
    return out, n_sims


def uncertainty(prob: Problem, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Standard errors and correlation matrix at ``theta`` (:func:`hac_cov`)."""
    r, jmat = prob.residuals_and_jacobian(theta)
    cov = hac_cov(jmat, r, prob.blocks, quanta=prob.quanta)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    return se, corr


