"""The three stages of :func:`jbr.design`: screening at the duty's corners, the nominal
maps, and the uncertainty stage on Sobol samples; the designs are judged with
:mod:`.evaluation` and the outcome is a :class:`.results.DesignResult`."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..metrics import A_MIX_GOOD
from ..opmap import DEFAULT_BAND
from ..params import Params, psig
from .catalogue import Catalogue, Design
from .evaluation import (
    DEFAULT_UNCERTAINTY,
    Duty,
    Judgement,
    Search,
    Uncertainty,
    check_catalogue,
    estimate,
    judge,
    objective_value,
    robust_search,
)
from .results import DesignResult
from .settling import SettleStats

__all__ = ["design"]


# ----------------------------------------------------------------------------- stages
_OBJECTIVES = {"air": "mean air consumption over the duty at the robust pressures, NL/min",
               "pressure": "highest robust pressure the duty needs, psig",
               "margin": "margin of the highest robust pressure below the supply, psig"}


def _corners(duty: Duty) -> list[tuple[float, float]]:
    fs, ms = duty.frequencies, duty.loads
    out = []
    for f in (min(fs), max(fs)):
        for m in (max(ms), min(ms)):
            if (f, m) not in out:
                out.append((f, m))
    return out


def _at(designs: Sequence[Design], points: Sequence[tuple[float, float]]) -> list[Params]:
    return [d.params.replace(frequency=f, m_load=m) for d in designs for f, m in points]


def design(catalogue: Catalogue | None = None, *, loads: Sequence[float],
           frequencies: Sequence[float], supply: float = psig(100),
           a_target: float = A_MIX_GOOD, impact_limit: float | None = None,
           band: float = DEFAULT_BAND, min_stroke: float | None = None, require_periodic: bool = True,
           objective: str = "air",
           uncertainty: Uncertainty | Any | None = DEFAULT_UNCERTAINTY, n_samples: int = 8,
           top: int = 3, confidence: float = 0.95, search: Search | None = None,
           threads: int | None = None, executor: Any = None, progress: bool | None = None,
           yes: bool = False, max_seconds: float = 1800.0, seed: int = 0):
    """Choose cylinder, valve and tubing from a catalogue for a duty, robust to the
    empirical parameters a new rig will have.

    Three stages, each one batched call per step across all designs (``executor``: a
    ``concurrent.futures.Executor`` or Dask client, as :func:`jbr.sweep`):

    1. **screen**: every design at the duty's corners (lightest/heaviest load × lowest/
       highest frequency) on a coarse grid (``search.screen_resolution``); a design
       whose best a_mix at or below the supply is short of the target by more than
       ``search.drop_margin`` at a corner is dropped;
    2. **nominal**: the operating map's robust pressure (:func:`jbr.operating_map`'s
       rule, grid ``search.resolution`` over ``search.p_low`` to supply +
       ``search.over_supply``, bisection to ``search.tol``) at every duty point;
       feasible: p_feed_robust ≤ supply everywhere, the impact limit held, a
       repeatable motion (period-1 or period-2) at every robust pressure; runs still
       "unsettled" at ``search.n_cycles`` are continued from their final state in
       batched rounds up to ``search.max_cycles`` first (the settling check,
       :mod:`.settling`; the result's ``settling`` says how many and how far);
    3. **uncertainty**: the ``top`` feasible designs by the objective, at
       ``n_samples`` Sobol samples of ``uncertainty`` (cf, lv, fric_beta, fric_alpha):
       the probability of meeting the duty and the pressure that meets it with
       ``confidence`` probability.

    Parameters
    ----------
    catalogue : Catalogue, optional
        From :func:`read_catalogue` (default: the built-in example catalogue).
    loads, frequencies : sequence of float
        The duty, kg and Hz: every pair must be served.
    supply : float
        Supply pressure available, Pa gauge (default 100 psig, the thesis lab's).
    a_target : float
        Mixing target, m/s² (default 55, :data:`jbr.A_MIX_GOOD`).
    impact_limit : float, optional
        Largest end-stop impact speed allowed at the robust pressure, m/s (default none).
    band : float
        Band of the robust pressure, Pa (default 5 psig).
    min_stroke : float, optional
        The stroke the motion needs, m: shorter cylinders are not simulated (and a
        catalogue with none longer is an error).
    require_periodic : bool
        The settled run at every robust pressure must be periodic or period-2 (default;
        a stable period-2 motion repeats every two cycles, see
        :data:`.settling.SETTLED`); False accepts runs still unsettled at
        ``search.max_cycles`` too.
    objective : {"air", "pressure", "margin"}
        Ranks the feasible designs: least mean air consumption (NL/min) over the duty,
        least highest pressure needed, or largest margin below the supply.
    uncertainty : Uncertainty or FitResult, optional
        Distribution of the empirical parameters (a FitResult: its estimate and
        covariance); default: stated ranges around the thesis rig's values; None or
        ``n_samples=0``: nominal only.
    n_samples, top, confidence
        Sobol samples per design (a power of 2 is balanced), designs taken to the
        uncertainty stage, and the probability asked of the robust pressure.
    search : Search, optional
        Grids, tolerances, screening margin and run settings.
    threads, executor, progress
        As in :func:`jbr.sweep`.
    yes, max_seconds
        A local run estimated above ``max_seconds`` (30 min) refuses to start
        (ValueError with the estimate) unless ``yes``.
    seed : int
        Seed of the scrambled Sobol sequence.

    Returns
    -------
    DesignResult
        ``.table()`` ranked, ``.best``, ``.pareto()``, ``.plot_maps()``,
        ``.report(dir)``.
    """
    duty = Duty(loads=loads, frequencies=frequencies, supply=supply, a_target=a_target,
                impact_limit=impact_limit, band=band, min_stroke=min_stroke,
                require_periodic=require_periodic)
    if objective not in _OBJECTIVES:
        raise ValueError(f"objective={objective!r}: must be one of {', '.join(_OBJECTIVES)}")
    search = Search() if search is None else search
    if uncertainty is not None and not isinstance(uncertainty, Uncertainty):
        uncertainty = Uncertainty.from_fit(uncertainty)
    n_samples = 0 if uncertainty is None else int(n_samples)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence={confidence!r}: must lie in (0, 1)")
    designs = check_catalogue(catalogue)
    p_lo, p_hi = search.p_range(duty)
    est = estimate(designs, duty, search, n_samples, top, threads)
    if est > max_seconds and not yes and executor is None:
        raise ValueError(f"this design run ({len(designs)} designs x {len(duty.points)} duty "
                         f"points) would take about {est / 3600:.1f} h on this machine "
                         f"({est / 60:.0f} min); pass yes=True (--yes) to run it anyway, or "
                         "use a smaller catalogue/duty or an executor (Dask cluster)")
    run = search.run_settings(threads=threads, executor=executor, progress=progress)
    t0 = time.perf_counter()
    n_sims = {"screen": 0, "nominal": 0, "uncertainty": 0}
    settling: dict[str, SettleStats] = {}
    rows: dict[int, dict[str, Any]] = {i: {"stage": "not simulated", "why": ""}
                                       for i in range(len(designs))}

    # ---- 0. a stroke the motion cannot fit in
    need = duty.min_stroke or 0.0
    live = []
    for i, d in enumerate(designs):
        if d.params.stroke < need:
            rows[i]["why"] = (f"stroke {d.params.stroke * 1e3:.4g} mm shorter than the "
                              f"{need * 1e3:.4g} mm the motion needs (min_stroke)")
        else:
            live.append(i)
    if not live:
        short = ", ".join(sorted({f"{d.cylinder.name!r} ({d.params.stroke * 1e3:.4g} mm)"
                                  for d in designs}))
        raise ValueError(f"min_stroke={need!r} m: every cylinder's stroke is shorter than the "
                         f"{need * 1e3:.4g} mm the motion needs: {short}; allowed: a "
                         "catalogue with at least one stroke >= min_stroke")

    # ---- 1. screen at the duty's corners, coarse grid, no bisection
    corners = _corners(duty)
    scr = robust_search(_at([designs[i] for i in live], corners),
                        search.grid(duty, search.screen_resolution), a_target=duty.a_target,
                        band=duty.band, tol=search.tol, supply=duty.supply, run=run,
                        desc="jbr design: screen", bisect=False)
    n_sims["screen"] = scr.n_simulations
    settling["screen"] = scr.settling
    survivors = []
    for k, i in enumerate(live):
        best = scr.best_a_mix[k * len(corners):(k + 1) * len(corners)]
        worst = int(np.argmin(best))
        rows[i]["best_a_mix_screen"] = float(best[worst])
        if best[worst] < (1 - search.drop_margin) * duty.a_target:
            f, m = corners[worst]
            rows[i]["stage"] = "screened out"
            rows[i]["why"] = (f"best a_mix at or below the supply {best[worst]:.3g} m/s^2 at "
                              f"{f:g} Hz {m:g} kg, {100 * (1 - best[worst] / duty.a_target):.0f} % "
                              f"short of {duty.a_target:g} (dropped: > "
                              f"{100 * search.drop_margin:.0f} %)")
        else:
            survivors.append(i)

    # ---- 2. nominal maps of the survivors, all in one search
    npt = len(duty.points)
    nominal = {}
    if survivors:
        nom = robust_search(_at([designs[i] for i in survivors], duty.points),
                            search.grid(duty), a_target=duty.a_target, band=duty.band,
                            tol=search.tol, supply=duty.supply, run=run,
                            desc="jbr design: nominal")
        n_sims["nominal"] = nom.n_simulations
        settling["nominal"] = nom.settling
        for k, i in enumerate(survivors):
            jd = judge(duty, nom, np.arange(k * npt, (k + 1) * npt), p_hi)
            nominal[i] = jd
            rows[i].update(stage="nominal", why=jd.why, feasible=jd.feasible,
                           p_required=jd.p_required, air=jd.air_mean, impact=jd.impact_max,
                           miss_psig=jd.miss_psig)

    # ---- 3. uncertainty stage for the best feasible designs
    feas = [i for i in survivors if nominal[i].feasible]
    feas.sort(key=lambda i: objective_value(rows[i], objective, duty))
    chosen = feas[:max(int(top), 0)] if n_samples > 0 else []
    samples = np.empty((0, 0))
    per_sample: dict[int, list[Judgement]] = {}
    if chosen:
        samples = uncertainty.sample(n_samples, seed)
        rigs = [uncertainty.apply(designs[i].params, s).replace(frequency=f, m_load=m)
                for i in chosen for s in samples for f, m in duty.points]
        unc = robust_search(rigs, search.grid(duty), a_target=duty.a_target, band=duty.band,
                            tol=search.tol, supply=duty.supply, run=run,
                            desc="jbr design: uncertainty")
        n_sims["uncertainty"] = unc.n_simulations
        settling["uncertainty"] = unc.settling
        for c, i in enumerate(chosen):
            js = [judge(duty, unc, np.arange((c * n_samples + s) * npt,
                                             (c * n_samples + s + 1) * npt), p_hi)
                  for s in range(n_samples)]
            per_sample[i] = js
            ok = np.array([j.feasible for j in js])
            preq = np.array([j.p_required if np.isfinite(j.p_required) else np.inf for j in js])
            q = float(np.quantile(preq, confidence, method="higher"))
            fails = [j.why for j in js if not j.feasible]
            rows[i].update(stage="uncertainty", p_meet=float(ok.mean()),
                           p_confident=q if math.isfinite(q) else np.nan,
                           why=(f"meets the duty in {int(ok.sum())} of {n_samples} samples; "
                                f"e.g. {fails[0]}") if fails else "")
    elapsed = time.perf_counter() - t0
    return DesignResult.build(designs=tuple(designs), duty=duty, search=search,
                              objective=objective, confidence=confidence, rows=rows,
                              nominal=nominal, per_sample=per_sample, samples=samples,
                              uncertainty=uncertainty if chosen else None,
                              n_simulations=dict(n_sims), settling=settling, elapsed_s=elapsed,
                              estimate_s=est, p_range=(p_lo, p_hi))


