"""Evaluating designs against a duty: the duty and the uncertainty of the empirical
parameters, the batched robust-pressure search (MODEL.md §9, the operating map's rule,
across many rigs in one call), and the three stages of :func:`design`: screening at the
duty's corners, the nominal maps, and the uncertainty stage on Sobol samples."""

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
from ..sweep import estimate_seconds
from .catalogue import Catalogue, Design, builtin_catalogue
from .settling import SETTLED, Settler, SettleStats, settled_grid

__all__ = ["Duty", "Uncertainty", "Search", "PointResults", "robust_search", "UNCERTAIN",
           "design_estimate", "SETTLE_ALLOWANCE"]

#: The empirical parameters a new rig does not know until it is fitted.
UNCERTAIN = ("cf", "lv", "fric_beta", "fric_alpha")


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
    ``impact_limit`` (m/s; None: no limit), and (``require_periodic``) a repeatable
    motion there: periodic or period-2 once settled (:data:`.settling.SETTLED` says
    why period-2 counts; the settling check continues unsettled runs up to
    :attr:`Search.max_cycles`)."""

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
    """The pressure search (the operating map's, MODEL.md §9) and the run settings.

    Every run simulates ``n_cycles`` (MODEL.md's 12) and measures the last
    ``n_measure`` (5); runs still "unsettled" there are continued from their final
    state ``settle_step`` (+ 1) cycles at a time until they settle or their equivalent
    length would pass ``max_cycles`` (default 51: three rounds, 25, 38, 51 cycles;
    ``max_cycles = n_cycles`` turns the check off), :func:`.settling.settled_grid`.
    """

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
    settle_step: int = 12
    max_cycles: int = 51

    def __post_init__(self) -> None:
        for name in ("n_cycles", "n_measure", "settle_step", "max_cycles"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= 1):
                raise ValueError(f"{name}={v!r}: must be a whole number of cycles >= 1")
        if self.n_measure > self.n_cycles:
            raise ValueError(f"n_measure={self.n_measure!r}: must be at most n_cycles="
                             f"{self.n_cycles}")
        if self.settle_step < self.n_measure:
            raise ValueError(f"settle_step={self.settle_step!r}: must be at least n_measure="
                             f"{self.n_measure} (each continuation measures its own cycles)")
        if self.max_cycles < self.n_cycles:
            raise ValueError(f"max_cycles={self.max_cycles!r}: must be at least n_cycles="
                             f"{self.n_cycles} (equal: no settling check)")

    @property
    def rounds(self) -> int:
        """Continuation rounds at most: equivalent lengths n_cycles + r (settle_step + 1)."""
        return (self.max_cycles - self.n_cycles) // (self.settle_step + 1)

    def run_settings(self, **run: Any) -> dict[str, Any]:
        """Keywords of :func:`.settling.settled_grid` (plus ``run``'s)."""
        return dict(dt=self.dt, n_cycles=self.n_cycles, n_measure=self.n_measure,
                    fps=self.fps, step=self.settle_step, max_cycles=self.max_cycles, **run)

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
    range) and the metrics of the run there (settled: ``cycles`` is the equivalent
    run length they come from), the best a_mix on the grid at or below the supply, the
    scan, and what the settling check did."""

    p_robust: np.ndarray
    air_nlpm: np.ndarray
    impact_speed: np.ndarray
    steady: np.ndarray
    a_mix: np.ndarray
    best_a_mix: np.ndarray
    a_mix_scan: np.ndarray
    cycles: np.ndarray
    n_simulations: int
    settling: SettleStats


def robust_search(rigs: Sequence[Params], scan_p: np.ndarray, *, a_target: float, band: float,
                  tol: float, supply: float, run: dict[str, Any], desc: str,
                  bisect: bool = True) -> PointResults:
    """``p_feed_robust`` of every rig (each with its frequency and m_load set) by the
    rule of :func:`jbr.operating_map`: every rig at every grid pressure in one batched
    call, the least grid pressure from which a_mix ≥ ``a_target`` holds over ``band``,
    refined by bisection below it to ``tol`` (all open brackets per batched call).

    The figures decisions rest on are settled ones (:class:`.settling.Settler` with
    ``run``, the keywords of :meth:`Search.run_settings`): every bisection run, and
    the scan's runs up to the top of each row's robust band (every one on a row
    without a band); above a band that holds, a run's class decides nothing, and it is
    left as it is."""
    n, n_grid = len(rigs), len(scan_p)
    spacing = float(scan_p[1] - scan_p[0]) if n_grid > 1 else 1.0
    n_band = math.floor(band / spacing + 1e-9)
    settler = Settler([r.replace(p_feed=float(p)) for r in rigs for p in scan_p],
                      desc=f"{desc}: scan", **run)
    settle_scan(settler, (n, n_grid), a_target, n_band)
    scan, stats = settler.out, settler.stats()
    n_sims = n * n_grid + stats.continuation_runs
    grid = {k: np.asarray(scan[k]).reshape(n, n_grid)
            for k in ("a_mix", "air_nlpm", "impact_speed_bottom", "impact_speed_top", "steady",
                      "cycles")}
    good = grid["a_mix"] >= a_target
    j = robust_index(good, n_band)
    has = j >= 0
    jj = np.maximum(j, 0)
    rows = np.arange(n)
    hi = np.where(has, scan_p[jj], np.nan)
    lo = np.where(has, scan_p[np.maximum(j - 1, 0)], np.nan)
    best = {k: np.where(has, v[rows, jj], np.nan if k not in ("steady", "cycles") else -1)
            for k, v in grid.items()}
    step = 0
    while bisect:
        todo = np.flatnonzero(np.isfinite(lo) & (hi - lo > tol))
        if not todo.size:
            break
        step += 1
        mids = 0.5 * (lo[todo] + hi[todo])
        res, st = settled_grid([rigs[i].replace(p_feed=float(m)) for i, m in zip(todo, mids)],
                               desc=f"{desc}: bisection {step}", **run)
        n_sims += todo.size + st.continuation_runs
        stats = stats + st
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
                        steady=best["steady"].astype(np.int64), a_mix=best["a_mix"],
                        best_a_mix=a_under.max(axis=1), a_mix_scan=grid["a_mix"],
                        cycles=best["cycles"].astype(np.int64), n_simulations=n_sims,
                        settling=stats)


def settle_scan(settler: Settler, shape: tuple[int, int], a_target: float,
                n_band: int) -> None:
    """Continue a scan's unsettled runs (rows: rigs, columns: grid pressures) that the
    robust answer depends on, a round at a time until none is left: on a row with a
    robust band, the pressures up to the band's top (a lower band may appear once
    they settle; the band itself must hold), on a row without one, all of them."""
    cols = np.arange(shape[1])
    while True:
        j = robust_index(settler.out["a_mix"].reshape(shape) >= a_target, n_band)
        need = np.where((j >= 0)[:, None], cols[None, :] <= (j + n_band)[:, None], True)
        todo = np.flatnonzero(need.ravel() & settler.open())
        if not todo.size:
            return
        settler.round(todo)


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
    ≤ supply everywhere, the impact limit held, a repeatable (period-1 or period-2)
    motion once settled; what it misses and by how much."""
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
    notper = ~none & ~np.isin(steady, SETTLED) & duty.require_periodic
    if notper.any():
        k = int(np.flatnonzero(notper)[0])
        f, m = pts_fm[k]
        lab = STEADY_CLASSES[steady[k]] if steady[k] >= 0 else "failed"
        reasons.append(f"no repeatable motion at {int(notper.sum())} point(s), e.g. {f:g} Hz "
                       f"{m:g} kg ({lab} after {int(pts.cycles[rows][k])} cycles)")
    miss = np.inf if none.any() else max(0.0, float(np.max(p) - duty.supply) / PSI)
    return Judgement(feasible=not reasons, p_required=float(np.max(p)) if not none.any() else np.nan,
                     air_mean=float(np.mean(pts.air_nlpm[rows])) if not none.any() else np.nan,
                     impact_max=float(np.nanmax(imp)) if (~none).any() else np.nan,
                     why="; ".join(reasons), miss_psig=miss,
                     per_point={"p_robust": p, "air_nlpm": pts.air_nlpm[rows],
                                "impact_speed": imp, "steady": steady,
                                "cycles": pts.cycles[rows]})


def check_catalogue(catalogue: Catalogue | None) -> list[Design]:
    cat = builtin_catalogue() if catalogue is None else catalogue
    if not isinstance(cat, Catalogue):
        raise TypeError(f"catalogue must be a jbr.rigdesign.Catalogue (read_catalogue), got "
                        f"{type(cat).__name__}")
    designs = cat.designs()
    if not designs:
        raise ValueError("the catalogue is empty: it needs at least one cylinder, tube and valve")
    return designs


#: Extra simulated cycles of the settling check, as a fraction of the first runs'
#: cycles, measured on the benchmark (bench/RESULTS.md "Rig design", code 9cd580c: the
#: built-in catalogue against 5 loads x 5 frequencies, max_cycles 51, simulated 733,122
#: cycles against 506,818 without the check: x1.45).
SETTLE_ALLOWANCE = 0.45


def estimate(designs: Sequence[Design], duty: Duty, search: Search, n_samples: int,
             top: int, threads: int | None) -> float:
    """Seconds on this machine, from the kernel's measured throughput: the screen at
    the duty's corners, nominal maps for every design (an upper bound) and the
    uncertainty stage for ``top`` designs, with :data:`SETTLE_ALLOWANCE` for the
    settling check's continuations when it is on."""
    probe = [d.params.replace(frequency=f, m_load=m) for d in designs[:1] for f, m in duty.points]
    per_point = estimate_seconds(probe, search.n_cycles + 1, search.dt, threads) / max(len(probe), 1)
    n_grid = len(search.grid(duty))
    n_bis = math.ceil(math.log2(max(search.resolution / search.tol, 1.0)))
    n_screen = len(search.grid(duty, search.screen_resolution)) * 4
    per_map = len(duty.points) * (n_grid + n_bis)
    runs = len(designs) * (n_screen + per_map) + min(top, len(designs)) * n_samples * per_map
    return per_point * runs * (1.0 + (SETTLE_ALLOWANCE if search.rounds > 0 else 0.0))


def design_estimate(catalogue: Catalogue | None = None, *, loads: Sequence[float],
                    frequencies: Sequence[float], supply: float = psig(100),
                    n_samples: int = 8, top: int = 3, search: Search | None = None,
                    threads: int | None = None) -> float:
    """The wall time :func:`design` expects for these arguments on this machine, s
    (what it compares with ``max_seconds`` before it starts).

    Parameters
    ----------
    catalogue, loads, frequencies, supply, n_samples, top, search, threads
        As in :func:`design`.

    Returns
    -------
    float
        Seconds.
    """
    duty = Duty(loads=loads, frequencies=frequencies, supply=supply)
    return estimate(check_catalogue(catalogue), duty, Search() if search is None else search,
                    int(n_samples), top, threads)


def objective_value(row: dict[str, Any], objective: str, duty: Duty) -> float:
    """Smaller is better: air (NL/min), pressure (Pa) or minus the margin (Pa)."""
    if objective == "air":
        return row.get("air", np.inf)
    return row.get("p_required", np.inf)  # least pressure == largest margin below supply
