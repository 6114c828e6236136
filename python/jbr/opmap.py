"""The operating map of the thesis (Figure 5-18, Table 5-2): for every (frequency,
m_load), the least feed pressure at which a_mix reaches the target (MODEL.md §9)."""

from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np

from .metrics import A_MIX_GOOD, METRIC_NAMES, METRIC_UNITS
from .params import PSI, Params, psig
from .simulate import DEFAULT_DT
from .sweep import _check_axes, _coord, provenance, run_grid

__all__ = ["operating_map", "operation_table"]


def operating_map(
    base: Params | None = None,
    *,
    frequency: Sequence[float],
    m_load: Sequence[float],
    a_target: float = A_MIX_GOOD,
    p_range: tuple[float, float] = (psig(5), psig(100)),
    tol: float = psig(0.1),
    n_scan: int | None = None,
    near: float = 0.05,
    n_fine: int = 4,
    threads: int | None = None,
    executor: Any = None,
    progress: bool | None = None,
    dt: float = DEFAULT_DT,
    n_cycles: int = 12,
    n_measure: int = 5,
    fps: float = 1000.0,
):
    """Least feed pressure for good mixing over a (frequency, m_load) grid.

    ``a_mix`` is not monotonic in ``p_feed`` everywhere, so no point is bisected
    blindly: every (frequency, load) point is first scanned on a pressure grid of
    ``n_scan`` values across ``p_range`` (all points in one batched call), then the
    first scan interval where ``a_mix`` crosses ``a_target`` is refined by bisection,
    all unresolved points together in one batched call per step, until the bracket is
    narrower than ``tol``. Where a_mix comes within ``near`` (a fraction) of the target
    below the first crossing, the scan intervals there are looked at again with
    ``n_fine`` extra pressures each (one batched call), so a good window narrower than
    the scan step is not missed there; a window that appears with no warning on the
    scan can still be; raise ``n_scan`` to look closer everywhere.

    Parameters
    ----------
    base : Params, optional
        The rig (default ``Params()``, the thesis JBR).
    frequency, m_load : sequence of float
        Grid values, Hz and kg.
    a_target : float
        Required a_mix, m/s² (default 55, thesis).
    p_range : (float, float)
        Feed pressures searched, Pa gauge (default 5–100 psig).
    tol : float
        Width of the final bracket, Pa (default 0.1 psig).
    n_scan : int, optional
        Scan points across ``p_range`` (default: one per 5 psig, at least 8).
    threads, executor, progress, dt, n_cycles, n_measure, fps
        As in :func:`jbr.sweep`.

    Returns
    -------
    xarray.Dataset
        Dims (frequency, m_load): ``p_feed_min`` (Pa gauge: the upper end of the final
        bracket, where a_mix ≥ a_target was simulated), ``p_feed_min_psig``, the metrics
        ``a_mix, a_up, a_down, amplitude, z_mean`` at that pressure, ``no_solution``
        (no pressure in range reaches the target; p_feed_min is NaN there),
        ``at_lower_bound`` (already good at the lowest pressure of the range) and
        ``n_crossings`` (how often a_mix rises through the target along the scan; more
        than one marks a point where it is not monotonic in pressure). attrs
        hold the search settings, the number of simulations and the wall time.
    """
    base = Params() if base is None else base
    ax = _check_axes(base, {"frequency": frequency, "m_load": m_load})
    p_lo, p_hi = (float(v) for v in p_range)
    if not (np.isfinite(p_lo) and np.isfinite(p_hi) and 0 < p_lo < p_hi):
        raise ValueError(f"p_range=({p_lo!r}, {p_hi!r}): needs 0 < low < high, Pa gauge "
                         "(use jbr.psig)")
    for v in (p_lo, p_hi):
        base.replace(p_feed=v)  # in the valid range of the field
    if not (np.isfinite(a_target) and a_target > 0):
        raise ValueError(f"a_target={a_target!r}: must be a positive acceleration in m/s^2")
    if not (np.isfinite(tol) and 0 < tol < p_hi - p_lo):
        raise ValueError(f"tol={tol!r}: must be in (0, {p_hi - p_lo:g}) Pa")
    if n_scan is None:
        n_scan = max(8, int(np.ceil((p_hi - p_lo) / psig(5))) + 1)
    if int(n_scan) != n_scan or n_scan < 2:
        raise ValueError(f"n_scan={n_scan!r}: must be an integer >= 2")
    if not 0 <= near < 1:
        raise ValueError(f"near={near!r}: must be a fraction in [0, 1)")
    if int(n_fine) != n_fine or n_fine < 0:
        raise ValueError(f"n_fine={n_fine!r}: must be a whole number >= 0")
    freqs, loads = ax["frequency"], ax["m_load"]
    points = [(f, m) for f in freqs for m in loads]
    npts = len(points)
    run = dict(dt=dt, n_cycles=n_cycles, n_measure=n_measure, fps=fps, threads=threads,
               executor=executor, progress=progress)
    t0 = time.perf_counter()
    n_sims = 0
    refined: dict[int, tuple[float, float, dict[str, float]]] = {}

    # 1. scan: every point at every scan pressure, one batched call
    scan_p = np.linspace(p_lo, p_hi, int(n_scan))
    plist = [base.replace(frequency=f, m_load=m, p_feed=p) for f, m in points for p in scan_p]
    scan = run_grid(plist, desc="jbr map: scan", **run)
    n_sims += len(plist)
    a_scan = scan["a_mix"].reshape(npts, len(scan_p))
    scan_m = {k: scan[k].reshape(npts, -1) for k in METRIC_NAMES}
    good = a_scan >= a_target  # NaN (failed run) counts as not good
    # upward crossings seen on the scan: more than one means a_mix is not monotonic
    n_cross = good[:, 0].astype(int) + np.sum(good[:, 1:] & ~good[:, :-1], axis=1)

    # 1b. a good window narrower than the scan step hides where a_mix comes near the
    # target without reaching it: look closer (one batched call) in the intervals below
    # each point's first crossing where either end is within `near` of the target
    first = np.where(good.any(axis=1), good.argmax(axis=1), len(scan_p))
    close = np.nan_to_num(a_scan, nan=0.0) >= (1.0 - near) * a_target
    fine = np.linspace(0, 1, n_fine + 2)[1:-1]
    todo = [(i, j) for i in range(npts) for j in range(min(first[i], len(scan_p) - 1))
            if close[i, j] or (close[i, j + 1] and j + 1 < first[i])]
    n_closer = 0
    if todo:
        n_closer = 1
        plist = [base.replace(frequency=points[i][0], m_load=points[i][1],
                              p_feed=float(scan_p[j] + u * (scan_p[j + 1] - scan_p[j])))
                 for i, j in todo for u in fine]
        res = run_grid(plist, desc="jbr map: closer look", **run)
        n_sims += len(plist)
        a_f = res["a_mix"].reshape(len(todo), len(fine))
        for k, (i, j) in enumerate(todo):
            hit = np.flatnonzero(a_f[k] >= a_target)
            if hit.size and j < first[i]:
                # the first crossing now lies in [fine point before, first good fine point]
                h = hit[0]
                b_hi = scan_p[j] + fine[h] * (scan_p[j + 1] - scan_p[j])
                b_lo = scan_p[j] + (fine[h - 1] if h else 0.0) * (scan_p[j + 1] - scan_p[j])
                first[i] = j  # marks "found below the old crossing"
                refined[i] = (b_lo, b_hi, {m: res[m].reshape(len(todo), -1)[k, h]
                                           for m in METRIC_NAMES})
                n_cross[i] += 1
    has = good.any(axis=1) | np.array([i in refined for i in range(npts)])

    lo = np.full(npts, np.nan)
    hi = np.full(npts, np.nan)
    best = {k: np.full(npts, np.nan) for k in METRIC_NAMES}
    for i in range(npts):
        if i in refined:
            lo[i], hi[i], vals = refined[i]
            for name in METRIC_NAMES:
                best[name][i] = vals[name]
        elif has[i]:
            k = first[i]
            hi[i] = scan_p[k]
            lo[i] = scan_p[k - 1] if k > 0 else scan_p[k]
            for name in METRIC_NAMES:
                best[name][i] = scan_m[name][i, k]

    # 2. bisection on the first crossing, all open brackets per batched call
    n_iter = 0
    while True:
        open_ = np.flatnonzero(np.isfinite(lo) & (hi - lo > tol))
        if open_.size == 0:
            break
        mid = 0.5 * (lo[open_] + hi[open_])
        plist = [base.replace(frequency=points[i][0], m_load=points[i][1], p_feed=float(p))
                 for i, p in zip(open_, mid)]
        res = run_grid(plist, desc=f"jbr map: bisection {n_iter + 1}", **run)
        n_sims += len(plist)
        n_iter += 1
        up = res["a_mix"] >= a_target
        for j, i in enumerate(open_):
            if up[j]:
                hi[i] = mid[j]
                for name in METRIC_NAMES:
                    best[name][i] = res[name][j]
            else:
                lo[i] = mid[j]
    elapsed = time.perf_counter() - t0

    import xarray as xr

    shape = (len(freqs), len(loads))
    dims = ["frequency", "m_load"]
    no_sol = ~has
    at_lo = has & (hi == scan_p[0])
    data = {
        "p_feed_min": (dims, hi.reshape(shape),
                       {"units": "Pa (gauge)", "long_name": "least feed pressure with "
                                                             f"a_mix >= {a_target:g} m/s^2"}),
        "p_feed_min_psig": (dims, (hi / PSI).reshape(shape), {"units": "psig"}),
        "no_solution": (dims, no_sol.reshape(shape),
                        {"long_name": "no feed pressure in range reaches the target"}),
        "at_lower_bound": (dims, at_lo.reshape(shape),
                           {"long_name": "already good at the lowest pressure searched"}),
        "n_crossings": (dims, n_cross.reshape(shape),
                        {"long_name": "times a_mix rises through the target on the scan "
                                      "(> 1: not monotonic in p_feed)"}),
    }
    for name in METRIC_NAMES:
        data[name] = (dims, best[name].reshape(shape),
                      {"units": METRIC_UNITS[name], "long_name": f"{name} at p_feed_min"})
    coords = {n: _coord(n, v) for n, v in ax.items()}
    ds = xr.Dataset(data, coords=coords, attrs=provenance(base, dict(
        a_target=a_target, p_range_pa=[p_lo, p_hi], tol_pa=tol, n_scan=int(n_scan),
        n_closer_look_calls=n_closer, near=near, n_fine=int(n_fine),
        n_bisection_steps=n_iter, n_simulations=n_sims, elapsed_s=elapsed, dt=dt,
        n_cycles=n_cycles, n_measure=n_measure, fps=fps)))
    return ds


def operation_table(ds) -> "Any":
    """Table 5-2 of the thesis from an operating map: one row per (frequency, load) with
    the least feed pressure (psig) and the accelerations and amplitude reached there.

    Returns a pandas DataFrame (``.to_csv(path)`` for the CSV export); points with no
    solution in range keep NaN pressures and ``no_solution = True``.
    """
    import pandas as pd

    for v in ("p_feed_min_psig", "a_up", "a_down", "a_mix", "amplitude", "no_solution"):
        if v not in ds:
            raise ValueError(f"not an operating map: variable {v!r} is missing (use "
                             "jbr.operating_map)")
    rows = []
    for f in ds["frequency"].values:
        for m in ds["m_load"].values:
            pt = ds.sel(frequency=f, m_load=m)
            rows.append({
                "frequency_hz": float(f), "load_kg": float(m),
                "p_feed_min_psig": float(pt["p_feed_min_psig"]),
                "a_up_m_s2": float(pt["a_up"]), "a_down_m_s2": float(pt["a_down"]),
                "a_mix_m_s2": float(pt["a_mix"]), "amplitude_mm": float(pt["amplitude"]) * 1e3,
                "no_solution": bool(pt["no_solution"]),
            })
    return pd.DataFrame(rows)
