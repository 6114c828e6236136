"""Can these data pin down a candidate's new parameters? Three checks before a name is
given (issue 5, step 5), each on the nested refit:

* **conditioning / collinearity** of the Jacobian: the multiple correlation of each new
  parameter with all the others (from the inverse of the estimates' correlation
  matrix, so combinations of baseline parameters count too, not only pairs) and the
  condition number of the column-scaled Jacobian; a parameter beyond
  ``MAX_MULTIPLE_CORR`` fails when its standard error is not finite or does not
  separate it from 0, or when a later check fails (the reason then names the
  collinearity; its per-point values must pass the heterogeneity test itself, not
  only the spread tolerance), and passes when the data pin it down all the same;
* **profile** of each new parameter: fixed at θ̂ ± 2 se (HAC), the other parameters
  refitted; the cost must rise on both sides (bounded sides excepted) by at least a
  quarter of what the Jacobian's local quadratic predicts. A flat or one-sided profile
  means the linearised standard error is not to be believed; a profile point below the
  optimum means the refit had not converged;
* **stability across operating points**: the new parameters refitted on each
  operating point alone (everything else held at the joint fit) must agree: Cochran's
  heterogeneity Q significant at ``alpha`` *and* a weighted relative spread above
  ``MAX_SPREAD`` marks the value as unstable, i.e. the candidate absorbs something that
  differs from point to point instead of a property of the rig.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._estimation import hac_cov, jtj_inv, optimise, unit_columns

__all__ = ["Identifiability", "identifiability", "MAX_MULTIPLE_CORR", "MAX_SPREAD"]

MAX_MULTIPLE_CORR = 0.999  # a new parameter explained by the others beyond this: collinear
MIN_PROFILE_RISE = 0.25  # profile rise at ±2 se, as a fraction of the quadratic prediction
MAX_SPREAD = 0.3  # weighted relative spread of the per-point estimates
PROFILE_K = 2.0  # profile points at θ̂ ± PROFILE_K · se
PROFILE_NFEV = 10  # evaluations of each profile refit (it starts next to its optimum)
POINT_NFEV = 12  # evaluations of each per-operating-point fit


@dataclass(frozen=True)
class Identifiability:
    """The three checks for one candidate's new parameters.

    ``estimate``: the new parameters' values in the nested refit; ``se``/``se_naive``:
    HAC and white-noise standard errors; ``multiple_corr``: of each
    new parameter with all others; ``condition``: of the column-scaled Jacobian;
    ``profile[name]``: rows ``(value, Δcost, Δcost predicted by the quadratic)``;
    ``per_point[name]``: rows ``(point label, estimate, se)``; ``q_pvalue[name]`` and
    ``spread[name]``: the heterogeneity test and weighted relative spread; ``ok`` and
    ``reason`` the verdict, ``summary`` one line for the ranking table.
    """

    ok: bool
    reason: str
    summary: str
    estimate: dict[str, float] = field(default_factory=dict)
    se: dict[str, float] = field(default_factory=dict)
    se_naive: dict[str, float] = field(default_factory=dict)
    multiple_corr: dict[str, float] = field(default_factory=dict)
    condition: float = float("nan")
    profile: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)
    per_point: dict[str, list[tuple[str, float, float]]] = field(default_factory=dict)
    q_pvalue: dict[str, float] = field(default_factory=dict)
    spread: dict[str, float] = field(default_factory=dict)
    better_theta: np.ndarray | None = None
    better_cost: float = float("nan")

    @property
    def not_converged(self) -> bool:
        """A profile point found a lower cost than the fit: continue from it."""
        return self.better_theta is not None


def _covariances(prob: Any, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """HAC covariance, white-noise covariance (JᵀJ)⁻¹ and the Jacobian at ``theta``."""
    r, jac = prob.residuals_and_jacobian(theta)
    # a problem that does not say which readings are rounded (quanta) has none
    return (hac_cov(jac, r, prob.blocks, quanta=getattr(prob, "quanta", None)),
            jtj_inv(jac), jac)


def collinearity(jac: np.ndarray, free: Sequence[str], idx: Sequence[int]
                 ) -> tuple[dict[str, float], float]:
    """Check 1: the multiple correlation of each new parameter (columns ``idx`` of
    ``jac``, names ``free``) with all the others, and the condition number of the
    column-scaled Jacobian.

    Each new parameter's unit-norm Jacobian column is regressed on all the others: the
    (uncentred) multiple correlation is how much of its effect on the residuals they
    can mimic, combinations of baseline parameters included.

    Returns
    -------
    mcorr : dict
        Multiple correlation per new parameter (1 for a column of zeros: anything
        mimics no effect at all; 0 when there is no other parameter).
    condition : float
        Ratio of the largest to the smallest singular value of the scaled Jacobian.
    """
    scaled, norms = unit_columns(jac)
    sv = np.linalg.svd(scaled, compute_uv=False)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    mcorr: dict[str, float] = {}
    for i in idx:
        rest = np.delete(scaled, i, axis=1)
        if norms[i] == 0:
            mcorr[free[i]] = 1.0
        elif rest.shape[1] == 0:
            mcorr[free[i]] = 0.0
        else:
            col = scaled[:, i]
            coef, *_ = np.linalg.lstsq(rest, col, rcond=None)
            res = col - rest @ coef
            mcorr[free[i]] = float(np.sqrt(max(0.0, 1.0 - float(res @ res))))
    return mcorr, condition


@dataclass(frozen=True)
class _ProfileSide:
    """One profile point: the fixed ``value``, the cost rise over the fit ``dcost``,
    the rise the local quadratic predicts ``pred`` and the full parameter vector of the
    profile's optimum ``theta``."""

    value: float
    dcost: float
    pred: float
    theta: np.ndarray


def _profile_sides(prob: Any, theta: np.ndarray, cov0: np.ndarray, se_all: np.ndarray,
                   free: tuple[str, ...], i: int, others: Sequence[int], cost: float,
                   make_problem: Callable[..., Any], ms: Sequence[Any], rig: Any
                   ) -> tuple[list[_ProfileSide], int]:
    """The profile of parameter ``i`` at θ̂ ± PROFILE_K·se (clipped to its bounds, a side
    on the bound skipped), the other parameters refitted from their conditional
    optimum of the quadratic. Returns the sides and the simulations they cost."""
    name = free[i]
    lo, hi = float(prob.lo[i]), float(prob.hi[i])
    sides, n_sims = [], 0
    for sgn in (-1.0, 1.0):
        val = float(np.clip(theta[i] + sgn * PROFILE_K * se_all[i], lo, hi))
        if val == theta[i]:
            continue  # the estimate sits on this bound: nothing to profile this side
        d = val - theta[i]
        start = theta.copy()
        start[i] = val
        if cov0[i, i] > 0:
            start[others] += cov0[others, i] / cov0[i, i] * d
        pfree = tuple(free[j] for j in range(len(free)) if j != i)
        pprob = make_problem(ms, rig.replace(**{name: val}), pfree)
        best = optimise(pprob, [np.delete(start, i)], PROFILE_NFEV)
        n_sims += pprob.n_sims
        pred = 0.5 * d * d / cov0[i, i] if cov0[i, i] > 0 else 0.0
        sides.append(_ProfileSide(val, float(best.cost - cost), float(pred),
                                  np.insert(best.x, i, val)))
    return sides, n_sims


def _profile_fault(name: str, sides: Sequence[_ProfileSide], cost: float
                   ) -> tuple[str, _ProfileSide | None] | None:
    """What is wrong with a profile, if anything: a side below the fit (returned, to
    continue from) or a side that rises less than MIN_PROFILE_RISE of the quadratic's
    prediction; None when it rises on every side."""
    for sd in sides:
        if sd.dcost < -max(0.05 * sd.pred, 1e-6 * cost):
            return (f"profile of {name}: cost falls below the fit at {sd.value:.3g} "
                    f"(Δ {sd.dcost:.3g}); the refit had not converged", sd)
        if sd.pred > 0 and sd.dcost < MIN_PROFILE_RISE * sd.pred:
            # a ratio to a predicted rise at rounding level (the Jacobian sees no
            # curvature: a side at a bound of a parameter it cannot fix) means nothing
            share = (f", {sd.dcost / sd.pred:.0%} of the {sd.pred:.3g}"
                     if sd.pred > 1e-9 * max(cost, 1.0) else
                     f"; the Jacobian predicts next to no rise ({sd.pred:.3g}) either")
            rest = " the Jacobian predicts" if share.startswith(",") else ""
            return (f"profile of {name} is flat at {sd.value:.3g}: it rises "
                    f"{sd.dcost:.3g}{share}{rest}", None)
    return None


def _per_point(theta: np.ndarray, free: tuple[str, ...], new: Sequence[str],
               idx: Sequence[int], others: Sequence[int], make_problem: Callable[..., Any],
               folds: Sequence[Sequence[int]], ms: Sequence[Any], rig: Any,
               labels: Sequence[str]) -> tuple[dict[str, list[tuple[str, float, float]]], int]:
    """Check 3's estimates: the new parameters refitted on each operating point alone,
    everything else held at the joint fit; rows ``(label, estimate, se)`` per name,
    and the simulations it cost. A point whose fit cannot run is left out."""
    rig_fixed = rig.replace(**{free[j]: float(theta[j]) for j in others
                               if free[j] in type(rig).__dataclass_fields__})
    per_point: dict[str, list[tuple[str, float, float]]] = {n: [] for n in new}
    x_new = theta[list(idx)]
    n_sims = 0
    for k, runs in enumerate(folds):
        fprob = make_problem([ms[r] for r in runs], rig_fixed, tuple(new))
        try:
            x = optimise(fprob, [x_new], POINT_NFEV).x
            cv_k, _, _ = _covariances(fprob, x)
            n_sims += fprob.n_sims
        except FloatingPointError:
            continue
        sk = np.sqrt(np.clip(np.diag(cv_k), 0, None))
        for j, n in enumerate(new):
            per_point[n].append((labels[k], float(x[j]), float(sk[j])))
    return per_point, n_sims


def heterogeneity(per_point: dict[str, list[tuple[str, float, float]]]
                  ) -> tuple[dict[str, float], dict[str, float]]:
    """Cochran's Q p-value and the weighted relative spread of each name's per-point
    estimates (rows with a positive, finite se; names with fewer than two left out)."""
    from scipy.stats import chi2

    q_p: dict[str, float] = {}
    spread: dict[str, float] = {}
    for n, rows in per_point.items():
        vals = np.array([v for _, v, s in rows if s > 0 and np.isfinite(s)])
        sds = np.array([s for _, v, s in rows if s > 0 and np.isfinite(s)])
        if vals.size < 2:
            continue
        w = 1.0 / sds ** 2
        mean = float(np.sum(w * vals) / np.sum(w))
        q = float(np.sum(w * (vals - mean) ** 2))
        q_p[n] = float(chi2.sf(q, vals.size - 1))
        spread[n] = (float(np.sqrt(q / np.sum(w)) / abs(mean)) if mean else float("inf"))
    return q_p, spread


def identifiability(prob: Any, theta: np.ndarray, free: Sequence[str], new: Sequence[str],
                    cost: float, make_problem: Callable[..., Any], folds: Sequence[Sequence[int]],
                    ms: Sequence[Any], rig: Any, *, alpha: float = 0.01,
                    labels: Sequence[str] | None = None) -> tuple[Identifiability, int]:
    """Run the three checks for the new parameters of a fit, in order; the first that
    fails gives the verdict.

    Parameters
    ----------
    prob : Problem
        The fitted problem (``residuals_and_jacobian``, ``lo``, ``hi``, ``blocks``).
    theta : ndarray
        The fit, names ``free``, cost ``cost``.
    free, new : sequence of str
        All fitted names, and the new parameters among them to check.
    cost : float
        The fit's cost (½ Σ r²).
    make_problem : callable
        ``make_problem(ms, rig, free)`` builds a problem like ``prob`` on other runs,
        rig or free names.
    folds : sequence of sequence of int
        The runs of each operating point; ``ms`` the runs, ``rig`` the fit's Params.
    alpha : float
        Significance of the heterogeneity test.
    labels : sequence of str, optional
        A label per operating point.

    Returns
    -------
    Identifiability, int
        The verdict and the simulations it cost.
    """
    theta = np.asarray(theta, float)
    free = tuple(free)
    cov, cov0, jac = _covariances(prob, theta)
    n_sims = prob.n_sims
    se_all = np.sqrt(np.clip(np.diag(cov), 0, None))
    se0_all = np.sqrt(np.clip(np.diag(cov0), 0, None))
    idx = [free.index(n) for n in new]
    se = {free[i]: float(se_all[i]) for i in idx}
    se0 = {free[i]: float(se0_all[i]) for i in idx}

    # ---------------------------------------------------------------- 1. collinearity
    mcorr, condition = collinearity(jac, free, idx)
    base_summary = f"multiple corr {max(mcorr.values()):.3f}, cond {condition:.2g}"

    def verdict(ok: bool, reason: str, **kw: Any) -> tuple[Identifiability, int]:
        summary = base_summary + ("; " + kw.pop("extra") if "extra" in kw else "")
        est = {free[i]: float(theta[i]) for i in idx}
        return Identifiability(ok, reason, summary, est, se, se0, mcorr, condition, **kw), n_sims

    # A multiple correlation above MAX_MULTIPLE_CORR alone does not reject: it says the
    # others can mimic most of the parameter's effect, and what is left decides. Long,
    # low-noise records pin down a parameter at 0.9997 (the tier's cross_leakage-05 and
    # coulomb_friction-05: the true effect passed every other test and was rejected at
    # 0.9996-0.9997). Collinear parameters fail when the rest shows it: a standard error
    # that cannot be computed or does not separate the value from 0, a flat profile or
    # values that differ between operating points; the verdict then names the
    # collinearity as the cause.
    collinear = {n: rho for n, rho in mcorr.items() if not rho < MAX_MULTIPLE_CORR}
    why_col = "; ".join(f"{n} is collinear with the other parameters (multiple correlation "
                        f"{rho:.4f} ≥ {MAX_MULTIPLE_CORR})" for n, rho in collinear.items())

    def failed(reason: str, **kw: Any) -> tuple[Identifiability, int]:
        return verdict(False, f"{why_col}, and {reason}" if why_col else reason, **kw)

    for i in idx:
        if not (np.isfinite(se_all[i]) and np.isfinite(cov[i, i])) or (
                free[i] in collinear and not se_all[i] > 0):
            return failed(f"{free[i]} has no finite standard error")
        if se_all[i] > 0 and abs(theta[i]) < 2 * se_all[i]:
            return failed(f"{free[i]} = {theta[i]:.3g} is not distinguishable from 0 "
                          f"(se {se_all[i]:.2g})")

    # ---------------------------------------------------------------- 2. profiles
    profile: dict[str, list[tuple[float, float, float]]] = {}
    rises: list[str] = []
    others = [j for j in range(len(free)) if free[j] not in new]
    for i in idx:
        sides, n = _profile_sides(prob, theta, cov0, se_all, free, i, others, cost,
                                  make_problem, ms, rig)
        n_sims += n
        profile[free[i]] = [(sd.value, sd.dcost, sd.pred) for sd in sides]
        fault = _profile_fault(free[i], sides, cost)
        if fault is not None:
            reason, lower = fault
            if lower is not None:
                return failed(reason, profile=profile, better_theta=lower.theta,
                              better_cost=float(cost + lower.dcost))
            return failed(reason, profile=profile)
        if sides:
            rises.append(f"{free[i]} profile "
                         f"{'/'.join(f'{sd.dcost / sd.pred:.0%}' for sd in sides if sd.pred > 0)}")

    # ---------------------------------------------------------------- 3. stability
    labels = list(labels) if labels is not None else [f"point {k}" for k in range(len(folds))]
    per_point, n = _per_point(theta, free, new, idx, others, make_problem, folds, ms, rig,
                              labels)
    n_sims += n
    q_p, spread = heterogeneity(per_point)
    extra = ", ".join(rises + [f"{n} per-point spread {spread[n]:.0%} (Q p={q_p[n]:.2g})"
                               for n in spread])
    kw = dict(profile=profile, per_point=per_point, q_pvalue=q_p, spread=spread, extra=extra)
    # a collinear parameter must be stable by the test alone, not within the spread
    # tolerance: its value is set by the sliver of its effect the others cannot mimic,
    # which is where a point-to-point model error goes (out-of-library data, ISO 6358
    # flow: a supply area at 0.9996 fitted with a 2 % spread and Q p = 1.5e-11 stood in
    # for the flow law)
    for n in spread:
        if q_p[n] < alpha and (spread[n] > MAX_SPREAD or n in collinear):
            return failed(f"{n} unstable across operating points: per-point values "
                          f"spread {spread[n]:.0%} (heterogeneity Q p = {q_p[n]:.2g})", **kw)
    if collinear:  # beyond the collinearity bound, and pinned down all the same
        cols = ", ".join(f"{n} {rho:.4f}" for n, rho in collinear.items())
        kw["extra"] = "; ".join(x for x in (extra, f"collinear ({cols}) but pinned down") if x)
    return verdict(True, "identifiable", **kw)
