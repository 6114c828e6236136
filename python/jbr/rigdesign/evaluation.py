"""Evaluating designs against a duty: the duty and the uncertainty of the empirical
parameters, the batched robust-pressure search (MODEL.md §9, the operating map's rule,
across many rigs in one call), the judgement of one design's runs against the duty and
the objective that ranks feasible designs. The three stages of :func:`jbr.design` that
use them are in :mod:`.stages`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..metrics import A_MIX_GOOD, STEADY_CLASSES
from ..opmap import DEFAULT_BAND, RATED_PRESSURE, robust_index
from ..params import PSI, Params, psig
from ..simulate import DEFAULT_DT
from ..sweep import estimate_seconds, run_grid
from .catalogue import Catalogue, Design, builtin_catalogue

__all__ = ["Duty", "Uncertainty", "Search", "PointResults", "robust_search", "UNCERTAIN"]

#: The empirical parameters a new rig does not know until it is fitted.
UNCERTAIN = ("cf", "lv", "fric_beta", "fric_alpha")
_PERIODIC = STEADY_CLASSES.index("periodic")


def _values(x: Any, name: str, unit: str) -> tuple[float, ...]:
    arr = np.atleast_1d(np.asarray(x, dtype=float))
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name}: needs one or more values in {unit}, got {x!r}")
    bad = ~(np.isfinite(arr) & (arr > 0)) if name != "loads" else ~(np.isfinite(arr) & (arr >= 0))
    if bad.any():
        raise ValueError(f"{name}={float(arr[bad][0])!r}: must be finite and "
                         f"{'>= 0' if name == 'loads' else '> 0'} ({unit})")
    if len(set(arr.tolist())) != arr.size:
        raise ValueError(f"{name}: values repeat ({arr.tolist()})")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class Duty:
    """What the rig must serve: every (load, frequency) pair of ``loads`` (kg) ×
    ``frequencies`` (Hz), with a_mix ≥ ``a_target`` (m/s²) at a robust pressure
    (``band``, Pa) at most ``supply`` (Pa gauge), end-stop impacts no faster than
    ``impact_limit`` (m/s; None: no limit), and a periodic run there."""

    loads: Sequence[float]
    frequencies: Sequence[float]
    supply: float = psig(100)
    a_target: float = A_MIX_GOOD
    impact_limit: float | None = None
    band: float = DEFAULT_BAND
    min_stroke: float | None = None
    require_periodic: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "loads", _values(self.loads, "loads", "kg"))
        object.__setattr__(self, "frequencies", _values(self.frequencies, "frequencies", "Hz"))
        for name, v, hi in (("supply", self.supply, RATED_PRESSURE), ("band", self.band, psig(50)),
                            ("a_target", self.a_target, 1e4)):
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and 0 < v <= hi):
                raise ValueError(f"{name}={v!r}: must be positive and at most {hi:.6g}"
                                 + (" Pa gauge (use jbr.psig)" if name != "a_target" else " m/s^2"))
        if self.impact_limit is not None and not (math.isfinite(self.impact_limit)
                                                  and self.impact_limit >= 0):
            raise ValueError(f"impact_limit={self.impact_limit!r}: must be a speed >= 0 in m/s "
                             "or None (no limit)")
        if self.min_stroke is not None and not (math.isfinite(self.min_stroke)
                                                and self.min_stroke > 0):
            raise ValueError(f"min_stroke={self.min_stroke!r}: must be a positive length in m "
                             "or None (no check)")

    @property
    def points(self) -> list[tuple[float, float]]:
        """(frequency, load) of every duty point, frequency-major."""
        return [(f, m) for f in self.frequencies for m in self.loads]


@dataclass(frozen=True)
class Uncertainty:
    """The distribution of the empirical parameters of a rig not yet built: either a
    normal one (``mean``, ``cov`` over ``names``, e.g. a :class:`jbr.FitResult`'s
    estimate and covariance) or independent uniform ``ranges``. ``cf`` is relative:
    a sample's cf multiplies each design's catalogue cf by cf_sample / ``cf_reference``
    (the cf of the rig the distribution was taken from), since a new valve's cf comes
    from its catalogue data; the other parameters are taken as they are."""

    names: tuple[str, ...]
    mean: tuple[float, ...] = ()
    cov: tuple[tuple[float, ...], ...] = ()
    ranges: tuple[tuple[float, float], ...] = ()
    cf_reference: float = 0.8

    @classmethod
    def from_fit(cls, fit: Any, names: Sequence[str] = UNCERTAIN, scale: float = 1.0) -> Uncertainty:
        """From a :class:`jbr.FitResult`: its ``values`` and the covariance
        ``stderr ⊗ stderr · corr`` of ``names`` (those it fitted), widened by ``scale``."""
        free = list(fit.free)
        use = [n for n in names if n in free]
        if not use:
            raise ValueError(f"the fit has none of {list(names)} free (free: {free})")
        idx = [free.index(n) for n in use]
        se = np.array([fit.stderr[n] for n in use]) * scale
        corr = np.asarray(fit.corr)[np.ix_(idx, idx)]
        cov = corr * np.outer(se, se)
        return cls(names=tuple(use), mean=tuple(float(fit.values[n]) for n in use),
                   cov=tuple(tuple(float(v) for v in r) for r in cov),
                   cf_reference=float(fit.values.get("cf", fit.params.cf)))

    @classmethod
    def from_ranges(cls, cf_reference: float = 0.8, **ranges: tuple[float, float]) -> Uncertainty:
        """Independent uniform ranges, e.g. ``cf=(0.6, 0.9), lv=(0.2, 1.0)``."""
        for n, r in ranges.items():
            if n not in UNCERTAIN:
                raise ValueError(f"unknown uncertain parameter {n!r}; allowed: {', '.join(UNCERTAIN)}")
            lo, hi = (float(v) for v in r)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"{n}={r!r}: needs (low, high) with low <= high")
        if not ranges:
            raise ValueError("give at least one range, e.g. cf=(0.6, 0.9)")
        return cls(names=tuple(ranges), ranges=tuple((float(a), float(b)) for a, b in ranges.values()),
                   cf_reference=cf_reference)

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` scrambled Sobol points (scipy.stats.qmc), one row per sample, one
        column per name."""
        from scipy.stats import norm, qmc

        u = qmc.Sobol(d=len(self.names), scramble=True, seed=seed).random(n)
        if self.ranges:
            lo = np.array([r[0] for r in self.ranges])
            hi = np.array([r[1] for r in self.ranges])
            return lo + u * (hi - lo)
        z = norm.ppf(np.clip(u, 1e-9, 1 - 1e-9))
        chol = np.linalg.cholesky(np.asarray(self.cov) + 1e-30 * np.eye(len(self.names)))
        return np.asarray(self.mean) + z @ chol.T

    def apply(self, p: Params, row: np.ndarray) -> Params:
        """The rig ``p`` with one sample's values (cf relative, see the class)."""
        ch = {}
        for n, v in zip(self.names, row):
            v = float(v) * p.cf / self.cf_reference if n == "cf" else float(v)
            lo = {"cf": 1e-3, "lv": 0.0, "fric_beta": 0.0, "fric_alpha": 1e-3}[n]
            ch[n] = max(v, lo)  # a normal tail below a field's bound is clipped to it
        return p.replace(**ch)


DEFAULT_UNCERTAINTY = Uncertainty.from_ranges(cf=(0.68, 0.92), lv=(0.25, 1.0),
                                              fric_beta=(15.0, 45.0), fric_alpha=(0.8, 1.2))


@dataclass(frozen=True)
class Search:
    """The pressure search (the operating map's, MODEL.md §9) and the run settings."""

    p_low: float = psig(5)
    over_supply: float = psig(10)
    resolution: float = psig(5)
    tol: float = psig(0.5)
    screen_resolution: float = psig(10)
    drop_margin: float = 0.3
    dt: float = DEFAULT_DT
    n_cycles: int = 12
    n_measure: int = 5
    fps: float = 1000.0

    def p_range(self, duty: Duty) -> tuple[float, float]:
        hi = min(duty.supply + max(self.over_supply, duty.band), RATED_PRESSURE)
        if not self.p_low < hi:
            raise ValueError(f"p_low={self.p_low!r} Pa: must be below the supply "
                             f"{duty.supply / PSI:.4g} psig")
        return (self.p_low, hi)

    def grid(self, duty: Duty, resolution: float | None = None) -> np.ndarray:
        """The map's pressure grid: the spacing at most ``resolution`` that divides the
        range evenly (as :func:`jbr.operating_map`)."""
        lo, hi = self.p_range(duty)
        res = self.resolution if resolution is None else resolution
        n = math.ceil((hi - lo) / res - 1e-9) + 1
        return np.linspace(lo, hi, n)


@dataclass(frozen=True)
class PointResults:
    """Per (rig, duty point) of a search: the robust pressure (Pa gauge; NaN: none in
    range) and the metrics of the run there, the best a_mix on the grid at or below
    the supply, and the scan."""

    p_robust: np.ndarray
    air_nlpm: np.ndarray
    impact_speed: np.ndarray
    steady: np.ndarray
    a_mix: np.ndarray
    best_a_mix: np.ndarray
    a_mix_scan: np.ndarray
    n_simulations: int


def robust_search(rigs: Sequence[Params], scan_p: np.ndarray, *, a_target: float, band: float,
                  tol: float, supply: float, run: dict[str, Any], desc: str,
                  bisect: bool = True) -> PointResults:
    """``p_feed_robust`` of every rig (each with its frequency and m_load set) by the
    rule of :func:`jbr.operating_map`: every rig at every grid pressure in one batched
    call, the least grid pressure from which a_mix ≥ ``a_target`` holds over ``band``,
    refined by bisection below it to ``tol`` (all open brackets per batched call)."""
    n, n_grid = len(rigs), len(scan_p)
    spacing = float(scan_p[1] - scan_p[0]) if n_grid > 1 else 1.0
    n_band = math.floor(band / spacing + 1e-9)
    scan = run_grid([r.replace(p_feed=float(p)) for r in rigs for p in scan_p],
                    desc=f"{desc}: scan", **run)
    n_sims = n * n_grid
    grid = {k: np.asarray(scan[k]).reshape(n, n_grid)
            for k in ("a_mix", "air_nlpm", "impact_speed_bottom", "impact_speed_top", "steady")}
    good = grid["a_mix"] >= a_target
    j = robust_index(good, n_band)
    has = j >= 0
    jj = np.maximum(j, 0)
    rows = np.arange(n)
    hi = np.where(has, scan_p[jj], np.nan)
    lo = np.where(has, scan_p[np.maximum(j - 1, 0)], np.nan)
    best = {k: np.where(has, v[rows, jj], np.nan if k != "steady" else -1)
            for k, v in grid.items()}
    step = 0
    while bisect:
        todo = np.flatnonzero(np.isfinite(lo) & (hi - lo > tol))
        if not todo.size:
            break
        step += 1
        mids = 0.5 * (lo[todo] + hi[todo])
        res = run_grid([rigs[i].replace(p_feed=float(m)) for i, m in zip(todo, mids)],
                       desc=f"{desc}: bisection {step}", **run)
        n_sims += todo.size
        up = np.asarray(res["a_mix"]) >= a_target
        for r, i in enumerate(todo):
            if up[r]:
                hi[i] = mids[r]
                for k in best:
                    best[k][i] = res[k][r]
            else:
                lo[i] = mids[r]
    under = scan_p <= supply * (1 + 1e-12)
    a_under = np.where(under[None, :], np.nan_to_num(grid["a_mix"], nan=0.0), 0.0)
    impact = np.fmax(np.nan_to_num(best["impact_speed_bottom"], nan=0.0),
                     np.nan_to_num(best["impact_speed_top"], nan=0.0))
    return PointResults(p_robust=hi, air_nlpm=best["air_nlpm"],
                        impact_speed=np.where(has, impact, np.nan),
                        steady=best["steady"].astype(np.int64), a_mix=best["a_mix"], best_a_mix=a_under.max(axis=1),
                        a_mix_scan=grid["a_mix"], n_simulations=n_sims)


@dataclass(frozen=True)
class Judgement:
    """A design's figures over the duty (arrays over duty points) and the verdict."""

    feasible: bool
    p_required: float
    air_mean: float
    impact_max: float
    why: str
    miss_psig: float
    per_point: dict[str, np.ndarray] = field(default_factory=dict)


def judge(duty: Duty, pts: PointResults, rows: np.ndarray, p_hi: float) -> Judgement:
    """Feasibility of one design from its duty points' rows of a search: p_feed_robust
    ≤ supply everywhere, the impact limit held, periodic; what it misses and by how much."""
    pts_fm = duty.points
    p = pts.p_robust[rows]
    imp = pts.impact_speed[rows]
    steady = pts.steady[rows]
    reasons = []
    none = np.isnan(p)
    if none.any():
        k = int(np.flatnonzero(none)[0])
        f, m = pts_fm[k]
        reasons.append(f"no robust pressure up to {p_hi / PSI:.4g} psig at {int(none.sum())} "
                       f"point(s), e.g. {f:g} Hz {m:g} kg (best a_mix at or below the supply "
                       f"{pts.best_a_mix[rows][k]:.3g} of {duty.a_target:g} m/s^2)")
    over = ~none & (p > duty.supply)
    if over.any():
        k = int(np.argmax(np.where(over, p, -np.inf)))
        f, m = pts_fm[k]
        reasons.append(f"needs {p[k] / PSI:.4g} psig > supply {duty.supply / PSI:.4g} psig "
                       f"at {f:g} Hz {m:g} kg ({int(over.sum())} point(s))")
    if duty.impact_limit is not None:
        fast = ~none & (imp > duty.impact_limit)
        if fast.any():
            k = int(np.argmax(np.where(fast, imp, -np.inf)))
            f, m = pts_fm[k]
            reasons.append(f"impact {imp[k]:.3g} m/s > limit {duty.impact_limit:g} m/s at "
                           f"{f:g} Hz {m:g} kg ({int(fast.sum())} point(s))")
    notper = ~none & (steady != _PERIODIC) & duty.require_periodic
    if notper.any():
        k = int(np.flatnonzero(notper)[0])
        f, m = pts_fm[k]
        lab = STEADY_CLASSES[steady[k]] if steady[k] >= 0 else "failed"
        reasons.append(f"not periodic at {int(notper.sum())} point(s), e.g. {f:g} Hz {m:g} kg "
                       f"({lab})")
    miss = np.inf if none.any() else max(0.0, float(np.max(p) - duty.supply) / PSI)
    return Judgement(feasible=not reasons, p_required=float(np.max(p)) if not none.any() else np.nan,
                     air_mean=float(np.mean(pts.air_nlpm[rows])) if not none.any() else np.nan,
                     impact_max=float(np.nanmax(imp)) if (~none).any() else np.nan,
                     why="; ".join(reasons), miss_psig=miss,
                     per_point={"p_robust": p, "air_nlpm": pts.air_nlpm[rows],
                                "impact_speed": imp, "steady": steady})


def check_catalogue(catalogue: Catalogue | None) -> list[Design]:
    cat = builtin_catalogue() if catalogue is None else catalogue
    if not isinstance(cat, Catalogue):
        raise TypeError(f"catalogue must be a jbr.rigdesign.Catalogue (read_catalogue), got "
                        f"{type(cat).__name__}")
    designs = cat.designs()
    if not designs:
        raise ValueError("the catalogue is empty: it needs at least one cylinder, tube and valve")
    return designs


def estimate(designs: Sequence[Design], duty: Duty, search: Search, n_samples: int,
             top: int, threads: int | None) -> float:
    """Seconds on this machine, from the kernel's measured throughput: the screen at
    the duty's corners, nominal maps for every design (an upper bound) and the
    uncertainty stage for ``top`` designs."""
    probe = [d.params.replace(frequency=f, m_load=m) for d in designs[:1] for f, m in duty.points]
    per_point = estimate_seconds(probe, search.n_cycles + 1, search.dt, threads) / max(len(probe), 1)
    n_grid = len(search.grid(duty))
    n_bis = math.ceil(math.log2(max(search.resolution / search.tol, 1.0)))
    n_screen = len(search.grid(duty, search.screen_resolution)) * 4
    per_map = len(duty.points) * (n_grid + n_bis)
    runs = len(designs) * (n_screen + per_map) + min(top, len(designs)) * n_samples * per_map
    return per_point * runs


def objective_value(row: dict[str, Any], objective: str, duty: Duty) -> float:
    """Smaller is better: air (NL/min), pressure (Pa) or minus the margin (Pa)."""
    if objective == "air":
        return row.get("air", np.inf)
    return row.get("p_required", np.inf)  # least pressure == largest margin below supply
