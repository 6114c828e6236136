"""Can these data pin down a candidate's new parameters? Three checks before a name is
given (issue 5, step 5), each on the nested refit:

* **conditioning / collinearity** of the Jacobian: the multiple correlation of each new
  parameter with all the others (from the inverse of the estimates' correlation
  matrix, so combinations of baseline parameters count too, not only pairs) and the
  condition number of the column-scaled Jacobian;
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

from .._estimation import hac_cov, jtj_inv, optimise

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


# three checks in sequence, each returning a verdict; to be split (issue 13)
def identifiability(prob: Any, theta: np.ndarray, free: Sequence[str], new: Sequence[str],  # noqa: C901
                    cost: float, make_problem: Callable[..., Any], folds: Sequence[Sequence[int]],
                    ms: Sequence[Any], rig: Any, *, alpha: float = 0.01,
                    labels: Sequence[str] | None = None) -> tuple[Identifiability, int]:
    """Run the three checks for the new parameters ``new`` of the fit ``theta`` of
    ``prob`` (names ``free``, cost ``cost``). ``make_problem(ms, rig, free)`` builds a
    problem like ``prob`` on other runs, rig or free names; ``folds`` are the runs of
    each operating point. Returns the verdict and the simulations it cost."""
    from scipy.stats import chi2

    theta = np.asarray(theta, float)
    free = tuple(free)
    n_sims = 0
    cov, cov0, jac = _covariances(prob, theta)
    n_sims += prob.n_sims
    se_all = np.sqrt(np.clip(np.diag(cov), 0, None))
    se0_all = np.sqrt(np.clip(np.diag(cov0), 0, None))
    idx = [free.index(n) for n in new]
    se = {free[i]: float(se_all[i]) for i in idx}
    se0 = {free[i]: float(se0_all[i]) for i in idx}

    # 1. collinearity with any combination of the other parameters, and conditioning
    # each new parameter's Jacobian column regressed on all the others: the (uncentred)
    # multiple correlation is how much of its effect on the residuals they can mimic
    norms = np.linalg.norm(jac, axis=0)
    scaled = jac / np.where(norms > 0, norms, 1.0)
    sv = np.linalg.svd(scaled, compute_uv=False)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    mcorr: dict[str, float] = {}
    for i in idx:
        rest = np.delete(scaled, i, axis=1)
        col = scaled[:, i]
        if norms[i] == 0:
            mcorr[free[i]] = 1.0  # no effect at all: anything mimics it
            continue
        if rest.shape[1] == 0:
            mcorr[free[i]] = 0.0
            continue
        coef, *_ = np.linalg.lstsq(rest, col, rcond=None)
        res = col - rest @ coef
        mcorr[free[i]] = float(np.sqrt(max(0.0, 1.0 - float(res @ res))))
    base_summary = (f"multiple corr {max(mcorr.values()):.3f}, cond {condition:.2g}")

    def verdict(ok: bool, reason: str, **kw: Any) -> tuple[Identifiability, int]:
        summary = base_summary + ("; " + kw.pop("extra") if "extra" in kw else "")
        est = {free[i]: float(theta[i]) for i in idx}
        return Identifiability(ok, reason, summary, est, se, se0, mcorr, condition, **kw), n_sims

    for n, rho in mcorr.items():
        if not rho < MAX_MULTIPLE_CORR:
            return verdict(False, f"{n} is collinear with the other parameters (multiple "
                                  f"correlation {rho:.4f} ≥ {MAX_MULTIPLE_CORR})")
    for i in idx:
        if se_all[i] > 0 and abs(theta[i]) < 2 * se_all[i]:
            return verdict(False, f"{free[i]} = {theta[i]:.3g} is not distinguishable from "
                                  f"0 (se {se_all[i]:.2g})")

    # 2. profile of each new parameter at θ̂ ± 2 se, the others refitted
    profile: dict[str, list[tuple[float, float, float]]] = {}
    rises: list[str] = []
    others = [j for j in range(len(free)) if free[j] not in new]
    for i in idx:
        name = free[i]
        lo, hi = float(prob.lo[i]), float(prob.hi[i])
        rows = []
        for sgn in (-1.0, 1.0):
            target = theta[i] + sgn * PROFILE_K * se_all[i]
            val = float(np.clip(target, lo, hi))
            if val == theta[i]:
                continue  # the estimate sits on this bound: nothing to profile this side
            # the other parameters start at their conditional optimum of the quadratic
            d = val - theta[i]
            start = theta.copy()
            start[i] = val
            if cov0[i, i] > 0:
                start[others] += cov0[others, i] / cov0[i, i] * d
            pfree = tuple(free[j] for j in range(len(free)) if j != i)
            pprob = make_problem(ms, rig.replace(**{name: val}), pfree)
            x0 = np.delete(start, i)
            best = optimise(pprob, [x0], PROFILE_NFEV)
            px, pcost = best.x, best.cost
            n_sims += pprob.n_sims
            pred = 0.5 * d * d / cov0[i, i] if cov0[i, i] > 0 else 0.0
            rows.append((val, float(pcost - cost), float(pred), np.insert(px, i, val)))
        profile[name] = [r[:3] for r in rows]
        for val, dc, pred, full in rows:
            if dc < -max(0.05 * pred, 1e-6 * cost):
                return verdict(False, f"profile of {name}: cost falls below the fit at "
                                      f"{val:.3g} (Δ {dc:.3g}); the refit had not converged",
                               profile=profile, better_theta=full,
                               better_cost=float(cost + dc))
            if pred > 0 and dc < MIN_PROFILE_RISE * pred:
                return verdict(False, f"profile of {name} is flat at {val:.3g}: it rises "
                                      f"{dc:.3g}, {dc / pred:.0%} of the {pred:.3g} the "
                                      "Jacobian predicts", profile=profile)
        if rows:
            rises.append(f"{name} profile "
                         f"{'/'.join(f'{dc / p:.0%}' for _, dc, p, _ in rows if p > 0)}")

    # 3. stability across operating points: the new parameters alone, point by point
    rig_fixed = rig.replace(**{free[j]: float(theta[j]) for j in others
                               if free[j] in type(rig).__dataclass_fields__})
    per_point: dict[str, list[tuple[str, float, float]]] = {n: [] for n in new}
    labels = list(labels) if labels is not None else [f"point {k}" for k in range(len(folds))]
    x_new = theta[idx]
    for k, runs in enumerate(folds):
        sub = [ms[r] for r in runs]
        fprob = make_problem(sub, rig_fixed, tuple(new))
        try:
            x = optimise(fprob, [x_new], POINT_NFEV).x
            cv_k, _, _ = _covariances(fprob, x)
            n_sims += fprob.n_sims
        except FloatingPointError:
            continue
        sk = np.sqrt(np.clip(np.diag(cv_k), 0, None))
        for j, n in enumerate(new):
            per_point[n].append((labels[k], float(x[j]), float(sk[j])))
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
        spread[n] = float(np.sqrt(np.sum(w * (vals - mean) ** 2) / np.sum(w)) / abs(mean)) \
            if mean else float("inf")
    extra = ", ".join(rises + [f"{n} per-point spread {spread[n]:.0%} (Q p={q_p[n]:.2g})"
                               for n in spread])
    kw = dict(profile=profile, per_point=per_point, q_pvalue=q_p, spread=spread, extra=extra)
    for n in spread:
        if q_p[n] < alpha and spread[n] > MAX_SPREAD:
            return verdict(False, f"{n} unstable across operating points: per-point values "
                                  f"spread {spread[n]:.0%} (heterogeneity Q p = {q_p[n]:.2g})",
                           **kw)
    return verdict(True, "identifiable", **kw)
