"""The operating map of the thesis (Figure 5-18, Table 5-2), per MODEL.md v2 §9: for
every (frequency, m_load), the least feed pressure at which a_mix reaches the target
(``p_feed_min``) and the least from which it holds over a band of pressures
(``p_feed_robust``), with the steady state, impacts and air consumption there."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .metrics import A_MIX_GOOD, METRIC_NAMES, STEADY_CLASSES
from .params import PSI, Params, psig
from .simulate import DEFAULT_DT
from .sweep import axis_coord, check_axes, metric_variables, provenance, run_grid

__all__ = ["operating_map", "operation_table", "recommended", "RATED_PRESSURE",
           "DEFAULT_RESOLUTION", "DEFAULT_BAND"]

#: The cylinder's pressure rating (thesis 2.2, BIMBA FT-3112), Pa gauge.
RATED_PRESSURE = psig(200)
#: Default spacing of the pressure grid, Pa: 2.5 psig keeps the default ``jbr map``
#: under a minute on 2 cores (bench/RESULTS.md, map).
DEFAULT_RESOLUTION = psig(2.5)
#: Default band over which p_feed_robust must hold (the regulator's setting and the
#: supply's variation, MODEL.md §9), Pa.
DEFAULT_BAND = psig(5)


@dataclass(frozen=True)
class _Answer:
    """Per point: the grid index of an answer (-1: none) and its refined bracket."""

    grid: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def _check_search(base: Params, a_target: float, p_range: tuple[float, float],
                  resolution: float, band: float, tol: float) -> tuple[float, float]:
    p_lo, p_hi = (float(v) for v in p_range)
    if not (math.isfinite(p_lo) and math.isfinite(p_hi) and 0 <= p_lo < p_hi <= RATED_PRESSURE):
        raise ValueError(
            f"p_range=({p_lo!r}, {p_hi!r}) Pa = ({p_lo / PSI:.4g}, {p_hi / PSI:.4g}) psig: "
            f"needs 0 <= low < high <= {RATED_PRESSURE:.6g} Pa (200 psig, the cylinder's "
            "rating), Pa gauge (use jbr.psig)")
    for v in (p_lo, p_hi):
        if v > 0:
            base.replace(p_feed=v)  # in the valid range of the field
    width = p_hi - p_lo
    if not (math.isfinite(a_target) and a_target > 0):
        raise ValueError(f"a_target={a_target!r}: must be a positive acceleration in m/s^2")
    for name, v in (("resolution", resolution), ("band", band)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v)
                and 0 < v <= width):
            raise ValueError(f"{name}={v!r} Pa: must be positive and at most the width of "
                             f"p_range, {width:.6g} Pa ({width / PSI:.4g} psig)")
    if not (math.isfinite(tol) and 0 < tol < resolution):
        raise ValueError(f"tol={tol!r} Pa: must be positive and below the resolution "
                         f"{resolution:.6g} Pa")
    return p_lo, p_hi


def robust_index(good: np.ndarray, n_band: int) -> np.ndarray:
    """Least grid index j with good[j..j+n_band] all true (and in range), else -1."""
    n_p = good.shape[1]
    out = np.full(good.shape[0], -1)
    if n_band >= n_p:
        return out
    ok = np.ones((good.shape[0], n_p - n_band), dtype=bool)
    for k in range(n_band + 1):
        ok &= good[:, k:n_p - n_band + k]
    has = ok.any(axis=1)
    out[has] = ok[has].argmax(axis=1)
    return out


def _first_index(good: np.ndarray) -> np.ndarray:
    has = good.any(axis=1)
    return np.where(has, good.argmax(axis=1), -1)


def operating_map(
    base: Params | None = None,
    *,
    frequency: Sequence[float],
    m_load: Sequence[float],
    a_target: float = A_MIX_GOOD,
    p_range: tuple[float, float] = (psig(5), psig(100)),
    resolution: float = DEFAULT_RESOLUTION,
    band: float = DEFAULT_BAND,
    tol: float = psig(0.1),
    threads: int | None = None,
    executor: Any = None,
    progress: bool | None = None,
    dt: float = DEFAULT_DT,
    n_cycles: int = 12,
    n_measure: int = 5,
    fps: float = 1000.0,
):
    """Least and robust feed pressure for good mixing over a (frequency, m_load) grid
    (MODEL.md §9, thesis Figure 5-18).

    a_mix is not monotonic in p_feed everywhere (end-stop impacts come and go), so the
    search assumes nothing about its shape: every point is simulated at every pressure
    of a grid of spacing ``resolution`` across ``p_range`` (one batched call). Then

    * ``p_feed_min``: the least grid pressure with a_mix ≥ ``a_target``;
    * ``p_feed_robust``: the least grid pressure p such that a_mix ≥ ``a_target`` at
      every grid pressure of [p, p + ``band``] (the band must lie in the range);

    each refined by bisection between it and the grid pressure below until the bracket
    is narrower than ``tol`` (all open brackets of all points in one batched call per
    step). A good window narrower than the resolution can be missed: the resolution is
    part of the result.

    Parameters
    ----------
    base : Params, optional
        The rig (default ``Params()``, the thesis JBR).
    frequency, m_load : sequence of float
        Grid values, Hz and kg.
    a_target : float
        Required a_mix, m/s² (default 55, thesis).
    p_range : (float, float)
        Feed pressures searched, Pa gauge, within 0–200 psig (the cylinder's rating;
        default 5–100 psig).
    resolution : float
        Spacing of the pressure grid, Pa (default 2.5 psig; the grid spacing used is
        the largest at most this that divides the range evenly).
    band : float
        Width of the band over which ``p_feed_robust`` must hold, Pa (default 5 psig).
    tol : float
        Width of the final bisection bracket, Pa (default 0.1 psig).
    threads, executor, progress, dt, n_cycles, n_measure, fps
        As in :func:`jbr.sweep`.

    Returns
    -------
    xarray.Dataset
        Dims (frequency, m_load):

        - ``p_feed_min``, ``p_feed_robust`` (Pa gauge: the upper end of the final
          bracket, where the target was simulated to hold), their ``_psig`` versions and
          their ``_grid`` answers before refinement; NaN where there is none;
        - every §9 metric at each answer, suffixed ``_at_min`` and ``_at_robust``
          (``a_mix_at_robust``, ``steady_at_robust``, ``impact_speed_bottom_at_robust``,
          ``air_nlpm_at_robust`` …);
        - ``no_solution`` (no grid pressure reaches the target), ``no_robust`` (no band
          in range holds), ``at_lower_bound``, ``n_crossings`` (upward crossings of the
          target along the grid);
        - the flags of §9: ``flag_isolated`` (the target is met at grid pressures below
          p_feed_robust that are not part of a holding band, or only at isolated
          pressures), ``flag_not_periodic`` (the run at the answer is not periodic),
          ``flag_impact`` (a peak of the run at the answer is impact-driven), and
          ``flagged`` (any of them). The answer is p_feed_robust where there is one,
          else p_feed_min;
        - the scan along ``p_scan`` (Pa gauge): ``a_mix_scan``, ``impact_scan`` (a peak
          impact-driven) and ``steady_scan``.

        attrs hold the search settings (``resolution_pa`` is the grid spacing used),
        the number of simulations and the wall time.
    """
    base = Params() if base is None else base
    ax = check_axes(base, {"frequency": frequency, "m_load": m_load})
    p_lo, p_hi = _check_search(base, a_target, p_range, resolution, band, tol)
    n_grid = math.ceil((p_hi - p_lo) / resolution - 1e-9) + 1
    scan_p = np.linspace(p_lo, p_hi, n_grid)
    spacing = float(scan_p[1] - scan_p[0])
    n_band = math.floor(band / spacing + 1e-9)
    freqs, loads = ax["frequency"], ax["m_load"]
    points = [(f, m) for f in freqs for m in loads]
    npts = len(points)
    run = dict(dt=dt, n_cycles=n_cycles, n_measure=n_measure, fps=fps, threads=threads,
               executor=executor, progress=progress)
    t0 = time.perf_counter()

    def at(i: int, p: float) -> Params:
        return base.replace(frequency=points[i][0], m_load=points[i][1], p_feed=float(p))

    # ---- 1. scan: every point at every grid pressure, one batched call
    plist = [at(i, p) for i in range(npts) for p in scan_p]
    scan = run_grid(plist, desc="jbr map: scan", **run)
    n_sims = len(plist)
    grid_of = {k: np.asarray(v).reshape(npts, n_grid) for k, v in scan.items()
               if k in METRIC_NAMES or k == "steady"}
    good = grid_of["a_mix"] >= a_target  # NaN (failed run) counts as not good
    answers = {"min": _first_index(good), "robust": robust_index(good, n_band)}

    # ---- 2. bisection below each grid answer, all open brackets per batched call
    best = {name: {k: np.full(npts, np.nan) for k in METRIC_NAMES} for name in answers}
    for name in answers:
        best[name]["steady"] = np.full(npts, -1, dtype=np.int64)
    brackets: dict[str, _Answer] = {}
    for name, j in answers.items():
        has = j >= 0
        hi = np.where(has, scan_p[np.maximum(j, 0)], np.nan)
        lo = np.where(has, scan_p[np.maximum(j - 1, 0)], np.nan)
        brackets[name] = _Answer(j, lo, hi)
        for k in best[name]:
            best[name][k][has] = grid_of[k][has, j[has]]
    n_iter = 0
    while True:
        todo = {}  # (point, lo, hi) -> answers sharing that bracket
        for name, b in brackets.items():
            for i in np.flatnonzero(np.isfinite(b.lo) & (b.hi - b.lo > tol)):
                todo.setdefault((int(i), float(b.lo[i]), float(b.hi[i])), []).append(name)
        if not todo:
            break
        keys = list(todo)
        res = run_grid([at(i, 0.5 * (lo + hi)) for i, lo, hi in keys],
                       desc=f"jbr map: bisection {n_iter + 1}", **run)
        n_sims += len(keys)
        n_iter += 1
        for r, (i, lo, hi) in enumerate(keys):
            mid = 0.5 * (lo + hi)
            up = res["a_mix"][r] >= a_target
            for name in todo[(i, lo, hi)]:
                b = brackets[name]
                if up:
                    b.hi[i] = mid
                    for k in best[name]:
                        best[name][k][i] = res[k][r]
                else:
                    b.lo[i] = mid
    elapsed = time.perf_counter() - t0
    return _dataset(base, ax, scan_p, grid_of, good, brackets, best, dict(
        a_target=a_target, p_range_pa=[p_lo, p_hi], resolution_pa=spacing,
        resolution_requested_pa=float(resolution), band_pa=float(band),
        band_grid_steps=n_band, tol_pa=tol, n_scan=n_grid, n_bisection_steps=n_iter,
        n_simulations=n_sims, elapsed_s=elapsed, dt=dt, n_cycles=n_cycles,
        n_measure=n_measure, fps=fps))


def _dataset(base: Params, ax: dict[str, np.ndarray], scan_p: np.ndarray,
             grid_of: dict[str, np.ndarray], good: np.ndarray, brackets: dict[str, _Answer],
             best: dict[str, dict[str, np.ndarray]], settings: dict[str, Any]):
    """Assemble the map's Dataset from the search state."""
    import xarray as xr

    freqs, loads = ax["frequency"], ax["m_load"]
    shape = (len(freqs), len(loads))
    dims = ["frequency", "m_load"]
    target = settings["a_target"]
    j_min, j_rob = brackets["min"].grid, brackets["robust"].grid
    data: dict[str, Any] = {}
    for name, what in (("min", f"least feed pressure with a_mix >= {target:g} m/s^2"),
                       ("robust", f"least feed pressure from which a_mix >= {target:g} "
                                  f"m/s^2 holds over {settings['band_pa'] / PSI:g} psig")):
        b = brackets[name]
        grid_p = np.where(b.grid >= 0, scan_p[np.maximum(b.grid, 0)], np.nan)
        data[f"p_feed_{name}"] = (dims, b.hi.reshape(shape),
                                  {"units": "Pa (gauge)", "long_name": what})
        data[f"p_feed_{name}_psig"] = (dims, (b.hi / PSI).reshape(shape),
                                       {"units": "psig", "long_name": what})
        data[f"p_feed_{name}_grid"] = (dims, grid_p.reshape(shape), {
            "units": "Pa (gauge)", "long_name": what + " on the grid (before bisection)"})
        data.update(metric_variables(dims, shape, best[name], suffix=f"_at_{name}",
                                     where=f" (at p_feed_{name})"))
    # the answer a flag is about: robust where there is one, else the least pressure
    use_rob = j_rob >= 0

    def at_answer(k: str) -> np.ndarray:
        return np.where(use_rob, best["robust"][k], best["min"][k])

    steady = at_answer("steady")
    has_min = j_min >= 0
    below = np.array([good[i, :j_rob[i]].any() if j_rob[i] >= 0 else good[i].any()
                      for i in range(good.shape[0])])
    flags = {
        "flag_isolated": (below, "the target is met at grid pressures below p_feed_robust "
                                 "(or only at isolated pressures): not an operating point"),
        "flag_not_periodic": (has_min & (steady != 0), "the run at the answer is not "
                              "periodic (period-2 or unsettled)"),
        "flag_impact": (has_min & ((at_answer("a_up_impact") > 0.5)
                                   | (at_answer("a_down_impact") > 0.5)),
                        "a peak of the run at the answer is impact-driven (end-stop "
                        "contact within 5 frames)"),
    }
    for k, (v, doc) in flags.items():
        data[k] = (dims, v.reshape(shape), {"long_name": doc})
    data["flagged"] = (dims, np.any([v for v, _ in flags.values()], axis=0).reshape(shape),
                       {"long_name": "any flag of MODEL.md §9"})
    n_cross = good[:, 0].astype(int) + np.sum(good[:, 1:] & ~good[:, :-1], axis=1)
    data["no_solution"] = (dims, (~has_min).reshape(shape),
                           {"long_name": "no feed pressure in range reaches the target"})
    data["no_robust"] = (dims, (~use_rob).reshape(shape),
                         {"long_name": "no band of pressures in range holds the target"})
    data["at_lower_bound"] = (dims, (j_min == 0).reshape(shape),
                              {"long_name": "already good at the lowest pressure searched"})
    data["n_crossings"] = (dims, n_cross.reshape(shape), {
        "long_name": "times a_mix rises through the target along the grid (> 1: not "
                     "monotonic in p_feed)"})
    sdims = [*dims, "p_scan"]
    sshape = (*shape, len(scan_p))
    labels = np.array([*list(STEADY_CLASSES), ""], dtype=object)
    impact = (grid_of["a_up_impact"] > 0.5) | (grid_of["a_down_impact"] > 0.5)
    data["a_mix_scan"] = (sdims, grid_of["a_mix"].reshape(sshape),
                          {"units": "m/s^2", "long_name": "a_mix on the pressure grid"})
    data["impact_scan"] = (sdims, impact.reshape(sshape),
                           {"long_name": "a peak impact-driven, on the pressure grid"})
    data["steady_scan"] = (sdims, labels[grid_of["steady"]].astype(str).reshape(sshape),
                           {"long_name": "steady-state class on the pressure grid"})
    coords = {n: axis_coord(n, v) for n, v in ax.items()}
    coords["p_scan"] = ("p_scan", scan_p, {"units": "Pa (gauge)",
                                           "long_name": "feed pressures of the grid"})
    return xr.Dataset(data, coords=coords, attrs=provenance(base, settings))


_REQUIRED = ("p_feed_robust_psig", "p_feed_min_psig", "air_nlpm_at_robust",
             "no_solution", "flagged")


def _check_map(ds: Any) -> None:
    for v in _REQUIRED:
        if v not in ds:
            raise ValueError(f"not an operating map of this jbr version: variable {v!r} is "
                             "missing (use jbr.operating_map)")


def operation_table(ds: Any) -> Any:
    """Table 5-2 of the thesis from an operating map: per load and frequency, the robust
    feed pressure (psig) with the accelerations, air consumption and largest impact
    speed there, the least pressure, the flags, and per load the recommended operating
    point (``recommended``: the frequency whose robust pressure meets the target with
    the least air consumption).

    Returns a pandas DataFrame (``.to_csv(path)`` for the CSV export), sorted by load
    then frequency; points without an answer keep NaN.
    """
    import pandas as pd

    _check_map(ds)
    rows = []
    for m in ds["m_load"].values:
        for f in ds["frequency"].values:
            pt = ds.sel(frequency=f, m_load=m)
            impact = max(float(pt["impact_speed_bottom_at_robust"]),
                         float(pt["impact_speed_top_at_robust"]))
            rows.append({
                "load_kg": float(m), "frequency_hz": float(f),
                "p_feed_robust_psig": float(pt["p_feed_robust_psig"]),
                "p_feed_min_psig": float(pt["p_feed_min_psig"]),
                "a_mix_m_s2": float(pt["a_mix_at_robust"]),
                "a_up_m_s2": float(pt["a_up_at_robust"]),
                "a_down_m_s2": float(pt["a_down_at_robust"]),
                "amplitude_mm": float(pt["amplitude_at_robust"]) * 1e3,
                "air_nlpm": float(pt["air_nlpm_at_robust"]),
                "air_g_per_cycle": float(pt["air_mass_at_robust"]) * 1e3,
                "impact_speed_m_s": impact,
                "steady": str(pt["steady_at_robust"].values),
                "isolated": bool(pt["flag_isolated"]),
                "not_periodic": bool(pt["flag_not_periodic"]),
                "impact_driven": bool(pt["flag_impact"]),
                "no_solution": bool(pt["no_solution"]),
            })
    table = pd.DataFrame(rows)
    table["recommended"] = False
    for _, grp in table.groupby("load_kg"):
        ok = grp[np.isfinite(grp["p_feed_robust_psig"]) & np.isfinite(grp["air_nlpm"])]
        if len(ok):
            table.loc[ok["air_nlpm"].idxmin(), "recommended"] = True
    return table


def recommended(ds: Any) -> Any:
    """Per load, the recommended operating point of :func:`operation_table`: the
    (frequency, p_feed_robust) that meets the target with the least air consumption.
    One row per load that has one (a pandas DataFrame)."""
    t = operation_table(ds)
    return t[t["recommended"]].drop(columns="recommended").reset_index(drop=True)
