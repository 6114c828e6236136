"""The discrepancy workflow: observation model, baseline fit, localisation, candidate
ranking, nested refits, leave-one-operating-point-out cross-validation, honest decision,
adoption and repetition (issue 5)."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .._estimation import DEFAULT_FREE, as_list, optimise, random_starts, staged
from ..observe import Observation
from ..params import PSI, Params
from ..simulate import DEFAULT_DT
from .candidates import CANDIDATES, FAMILIES
from .identify import Identifiability, identifiability
from .localise import RES_CHANNELS, Localisation, localise, quantum
from .problem import NuisanceProblem

__all__ = ["diagnose", "Diagnosis", "Step", "ModelSpec"]


@dataclass(frozen=True)
class ModelSpec:
    """A model under test: the rig (switches of adopted effects included), the fitted
    names, their values and the effects it contains."""

    rig: Params
    free: tuple[str, ...]
    theta: np.ndarray
    effects: tuple[str, ...] = ()

    def with_theta(self, theta: np.ndarray) -> "ModelSpec":
        return ModelSpec(self.rig, self.free, np.asarray(theta, float), self.effects)

    @property
    def params(self) -> Params:
        phys = {n: float(v) for n, v in zip(self.free, self.theta) if n in Params.__dataclass_fields__}
        return self.rig.replace(**phys)


@dataclass(frozen=True)
class CVResult:
    """Leave-one-operating-point-out errors: ``fold_error`` (mean over channels of the
    held-out MSE in noise units, per fold), ``channel_mse[(run, channel)]`` and the fold
    estimates of the fitted names."""

    fold_error: np.ndarray
    channel_mse: dict[tuple[int, str], float]
    fold_theta: np.ndarray
    boot: dict[tuple[int, str], tuple[float, float]]

    @property
    def error(self) -> float:
        return float(np.mean(self.fold_error))


@dataclass(frozen=True)
class Step:
    """One round of the workflow: the ranking, the refits and the decision."""

    model: ModelSpec
    localisation: Localisation
    ranking: Any  # DataFrame
    accepted: str | None
    family: tuple[str, ...] | None
    reasons: dict[str, str]
    identifiability: dict[str, Identifiability] = field(default_factory=dict)


@dataclass(frozen=True, repr=False)
class Diagnosis:
    """What the workflow found.

    effect : the first named effect id (``"a|b"`` for a family), or None
    effects : all named, in order
    family : the members of a family that these data cannot tell apart, or None
    params : the repaired Params (baseline fit plus the adopted effects)
    ranking : the ranking table of the first round
    before, after : held-out (leave-one-operating-point-out) RMSE per (run, channel)
        in SI units with bootstrap intervals, for the baseline and the repaired model
    unexplained : plain-language places of significant structure that remains
    """

    effect: str | None
    effects: tuple[str, ...]
    family: tuple[str, ...] | None
    params: Params
    baseline: Params
    ranking: Any
    steps: tuple[Step, ...]
    before: Any
    after: Any
    gap_before: float
    gap_after: float
    unexplained: tuple[str, ...]
    observation: Observation
    measurements: tuple
    final_localisation: Localisation
    baseline_localisation: Localisation
    elapsed_s: float
    n_simulations: int
    time_offsets: np.ndarray = field(default_factory=lambda: np.zeros(0))
    p_offsets: dict[str, float] = field(default_factory=dict)
    baseline_time_offsets: np.ndarray = field(default_factory=lambda: np.zeros(0))
    baseline_p_offsets: dict[str, float] = field(default_factory=dict)

    @property
    def gap_ratio(self) -> float:
        """Held-out excess error after / before (≤ 0.5: the gap shrank by half)."""
        return self.gap_after / self.gap_before if self.gap_before > 0 else float("nan")

    def __repr__(self) -> str:
        name = self.effect or "no library effect"
        lines = [f"Diagnosis: {name}" + (f" (family {' / '.join(self.family)}: these data "
                                          "cannot tell them apart)" if self.family else ""),
                 f"  held-out excess error (noise units): {self.gap_before:.3f} -> "
                 f"{self.gap_after:.3f}"]
        for st in self.steps:
            lines.append(f"  round: accepted={st.accepted}")
            for cid, why in st.reasons.items():
                lines.append(f"    {cid:18s} {why}")
        if self.unexplained:
            lines.append("  unexplained discrepancy remains:")
            lines += [f"    {w}" for w in self.unexplained]
        lines.append(f"  ({self.n_simulations} simulations, {self.elapsed_s:.1f} s)")
        return "\n".join(lines)

    def report(self, path: Any) -> Any:
        """Write a self-contained HTML report (figures embedded) into the folder
        ``path`` (created); returns the path of ``report.html``."""
        from .report import write_report

        return write_report(self, path)


class _Workflow:
    def __init__(self, ms: list, base: Params, obs: Observation, free: tuple[str, ...],
                 dt: float, threads: int | None, max_nfev: int, n_boot: int, seed: int,
                 show: bool):
        self.ms, self.base, self.obs, self.free0 = ms, base, obs, free
        self.dt, self.threads, self.max_nfev, self.n_boot, self.seed = dt, threads, max_nfev, n_boot, seed
        self.show = show
        self.n_sims = 0
        # folds: runs grouped by operating point
        keys: dict[tuple, list[int]] = {}
        for i, m in enumerate(ms):
            op = tuple(round(v, 9) for v in m.operating_point.values())
            keys.setdefault(op, []).append(i)
        self.folds = list(keys.values())
        self.fold_labels = [f"{ms[f[0]].params.p_feed / PSI:.3g} psig, "
                            f"{ms[f[0]].params.frequency:.3g} Hz, {ms[f[0]].params.m_load:.3g} kg"
                            for f in self.folds]
        if len(self.folds) < 3:
            raise ValueError(f"the workflow cross-validates over operating points: need at "
                             f"least 3 distinct ones, got {len(self.folds)}")
        # noise level per channel, estimated once on all runs and used by every fit
        prob0 = NuisanceProblem(ms, free, base, observation=obs, dt=dt, threads=threads)
        self.w: dict[str, float] = {}
        for c in RES_CHANNELS:
            vals = [s for _, cc, _, s in prob0.blocks if cc == c]
            if vals:
                self.w[c] = float(np.median(vals))
        # video positions are rounded to q (a pixel): their error is at least q/√12 even
        # where the smooth-based noise estimate sees none (a resting piston)
        q = min((quantum(m.z) for m in ms), default=0.0)
        if q > 0 and "z" in self.w:
            self.w["z"] = max(self.w["z"], q / math.sqrt(12.0))

    def log(self, msg: str) -> None:
        if self.show:
            print(f"jbr diagnose: {msg}", file=sys.stderr)

    def problem(self, ms: list, rig: Params, free: Sequence[str], **kw: Any) -> NuisanceProblem:
        return NuisanceProblem(ms, free, rig, observation=self.obs, dt=self.dt,
                               threads=self.threads, weights=self.w, **kw)

    def refit(self, spec: ModelSpec, ms: list | None = None, max_nfev: int | None = None,
              extra_starts: Sequence[np.ndarray] = (), continuation: bool = False
              ) -> tuple[ModelSpec, NuisanceProblem, float]:
        """Fit ``spec`` on ``ms``; with ``continuation`` every start is first fitted on
        the first cycles of each run (as jbr.fit does), so long records cannot trap it
        in a phase-slip minimum."""
        ms = self.ms if ms is None else ms
        nfev = max_nfev or self.max_nfev
        starts = [np.asarray(spec.theta, float), *extra_starts]
        if continuation:
            starts, n = staged(lambda runs: self.problem(runs, spec.rig, spec.free), ms,
                               starts, nfev)
            self.n_sims += n
        prob = self.problem(ms, spec.rig, spec.free)
        best = optimise(prob, starts, nfev)
        theta, cost = best.x, best.cost
        self.n_sims += prob.n_sims
        return spec.with_theta(theta), prob, cost

    def cross_validate(self, spec: ModelSpec) -> CVResult:
        """Refit on all but one operating point (warm start), predict the held-out runs
        (their own time offsets fitted, pressure offsets from the training runs)."""
        fold_err, fold_theta = [], []
        mse: dict[tuple[int, str], float] = {}
        boot: dict[tuple[int, str], tuple[float, float]] = {}
        rng = np.random.default_rng(self.seed)
        for held in self.folds:
            train = [m for i, m in enumerate(self.ms) if i not in held]
            # warm start from the fit on all runs: the fold fit must converge from it,
            # or the held-out point it saw would flatter the held-out error
            fitted, tprob, _ = self.refit(spec, train, max_nfev=self.max_nfev)
            fold_theta.append(fitted.theta)
            hprob = self.problem([self.ms[i] for i in held], spec.rig, spec.free,
                                 p_offsets=dict(tprob.last_p_offsets))
            r = hprob.residuals(fitted.theta)
            self.n_sims += hprob.n_sims
            k, errs = 0, []
            for j, c, mask, sigma in hprob.blocks:
                n = int(mask.sum())
                rr = r[k:k + n] ** 2
                k += n
                run = held[j]
                mse[(run, c)] = float(np.mean(rr))
                errs.append(float(np.mean(rr)))
                # bootstrap over cycles of the held-out run for an interval of its RMSE
                m = self.ms[run]
                cyc = np.floor(m.t[mask] * m.params.frequency + 1e-9).astype(int)
                u, inv = np.unique(cyc, return_inverse=True)
                s = np.bincount(inv, weights=rr)
                cnt = np.bincount(inv).astype(float)
                wts = rng.poisson(1.0, size=(200, u.size))
                reps = np.sqrt((wts @ s) / np.maximum(wts @ cnt, 1)) * sigma
                boot[(run, c)] = (float(np.quantile(reps, 0.025)), float(np.quantile(reps, 0.975)))
            fold_err.append(float(np.mean(errs)))
        return CVResult(np.array(fold_err), mse, np.array(fold_theta), boot)

    def rank(self, spec: ModelSpec, prob: NuisanceProblem, pool: Sequence[str]) -> Any:
        """Score test of each candidate: switched on at its typical magnitude, the change
        it makes to the residuals, with the baseline parameters' directions projected
        out (its signature), regressed on the residuals: ``score`` the fraction of the
        residual sum of squares it explains, ``step`` the optimal multiple of the typical
        magnitude, ``chi2_gain`` the score-test chi-square (0 where the fitted step is
        negative, i.e. the effect would have to act backwards)."""
        import pandas as pd

        r0, jac = prob.residuals_and_jacobian(spec.theta)
        self.n_sims += prob.n_sims
        q, _ = np.linalg.qr(jac)
        rows = []
        for cid in pool:
            cand = CANDIDATES[cid]
            cprob = self.problem(self.ms, spec.rig.replace(**cand.switch), spec.free)
            try:
                rc = cprob.residuals(spec.theta)
            except FloatingPointError:
                rows.append({"candidate": cid, "score": 0.0, "step": 0.0, "chi2_gain": 0.0,
                             "signature": cand.signature})
                continue
            self.n_sims += cprob.n_sims
            d = rc - r0
            d_perp = d - q @ (q.T @ d)
            dd = float(d_perp @ d_perp)
            alpha = -float(d_perp @ r0) / dd if dd > 0 else 0.0
            explained = (float(d_perp @ r0) ** 2 / dd) if dd > 0 else 0.0
            frac = explained / float(r0 @ r0)
            rows.append({"candidate": cid, "score": frac if alpha > 0 else 0.0,
                         "step": alpha, "chi2_gain": 2 * explained if alpha > 0 else 0.0,
                         "signature": cand.signature})
        return pd.DataFrame(rows).sort_values("score", ascending=False).reset_index(drop=True)

    def candidate_spec(self, spec: ModelSpec, cid: str, step: float = 1.0) -> ModelSpec:
        """The model with candidate ``cid`` added, its new parameters starting at the
        typical magnitude scaled by the score test's optimal step (clipped)."""
        cand = CANDIDATES[cid]
        scale = float(np.clip(step, 0.3, 10.0)) if np.isfinite(step) else 1.0
        free = spec.free + tuple(n for n in cand.free if n not in spec.free)
        start = {n: float(cand.switch[n]) for n in cand.free}
        if "supply_volume" in start:  # droop grows as the volume shrinks
            start["supply_volume"] /= scale
        else:
            start = {n: v * scale for n, v in start.items()}
        theta = np.concatenate([spec.theta, [start[n] for n in cand.free if n not in spec.free]])
        rig = spec.rig.replace(**cand.switch)
        return ModelSpec(rig, free, theta, spec.effects + (cid,))


def _decide(passing: Sequence[tuple[str, float]], error0: float, margin: float
            ) -> tuple[str | None, tuple[str, ...] | None]:
    """The accepted candidate and its family, from the candidates that passed every
    test, as ``(id, held-out error)`` best first, and the held-out error ``error0``
    without them. A family is reported when another member of the best one's family
    passed too and explains all but ``margin`` of the gap the best one explains: these
    data cannot tell them apart."""
    if not passing:
        return None, None
    best, e_best = passing[0]
    for members in FAMILIES.values():
        if best in members:
            others = [e for cid, e in passing if cid in members and cid != best]
            if others and others[0] - e_best <= margin * (error0 - e_best):
                return best, tuple(members)
    return best, None


def _aic_bic(cost: float, k: int, n_cycles: int, n_res: int) -> tuple[float, float]:
    """AIC/BIC with cycles (not samples) as N: the chi-square per cycle."""
    chi2_per_cycle = 2 * cost / n_res * n_cycles
    return (chi2_per_cycle + 2 * k, chi2_per_cycle + k * math.log(n_cycles))


def diagnose(measurements: Any, *, base: Params | None = None,
             candidates: Sequence[str] | None = None, observation: Observation | None = None,
             fit_lag: bool = False, free: Sequence[str] = DEFAULT_FREE, margin: float = 0.05,
             max_effects: int = 2, top: int = 2, screen: float = 9.0, n_boot: int = 200,
             seed: int = 0,
             dt: float = DEFAULT_DT, threads: int | None = None, max_nfev: int = 30,
             n_starts: int = 3, progress: bool | None = None) -> Diagnosis:
    """Find where the model and the measurements disagree, name the missing effect, add
    it, and show the held-out gap shrink.

    1. Observation model: a transducer lag (``observation.lag``, default 2 ms; fitted
       with ``fit_lag=True``), a camera time offset per run and a pressure offset per
       transducer (projected out of every fit), z quantisation in the weights.
    2. Baseline: the empirical parameters ``free`` fitted jointly on all runs, from the
       base values and ``n_starts − 1`` random starts, by horizon continuation.
    3. Localise: residuals binned by phase per direction, position, velocity, pressure
       difference, time since the command edge, dwell/motion; block-bootstrap
       significance over cycles; channel lags at the edges.
    4. Name: candidates (MODEL.md §8; all by default) ranked by a score test of their
       signature against the residuals; the ``top`` ones whose score-test chi-square
       reaches ``screen`` are refitted (nested).
    5. Decide: accept only if the leave-one-operating-point-out error (normalised per
       channel) improves by ``margin`` overall and in most folds, the structure of the
       localised residuals weakens, and the new parameters are identifiable; the delay
       pair is reported as a family when both pass alike. AIC/BIC (cycles as N) are
       reported as supporting evidence.
    6. Adopt and repeat up to ``max_effects``; remaining significant structure is
       reported as an unexplained discrepancy.
    7. Before/after held-out errors with intervals; ``Diagnosis.report(folder)``.
    """
    t0 = time.perf_counter()
    ms = as_list(measurements)
    base = Params() if base is None else base
    obs = observation or Observation(lag=2e-3)
    pool = list(CANDIDATES) if candidates is None else list(candidates)
    for c in pool:
        if c not in CANDIDATES:
            raise ValueError(f"unknown candidate {c!r}; the library is {', '.join(CANDIDATES)}")
    already = set(base.effects)
    pool = [c for c in pool if c not in already]
    if not 0 < margin < 1:
        raise ValueError(f"margin={margin!r}: must be in (0, 1)")
    free = tuple(free) + (("lag",) if fit_lag else ())
    show = progress if progress is not None else sys.stderr.isatty()
    wf = _Workflow(ms, base, obs, free, dt, threads, max_nfev, n_boot, seed, show)
    n_cycles = int(sum(math.floor(m.t[-1] * m.params.frequency + 1e-9) for m in ms))

    theta0 = np.array([getattr(base, n) if n != "lag" else obs.lag for n in free], float)
    wf.log("baseline fit")
    # the baseline from the user's values and from n_starts - 1 random points inside the
    # bounds (as jbr.fit), each by horizon continuation: one biased baseline would make
    # every later judgement about the effects a judgement about its local minimum
    probe = wf.problem(ms, base, free)
    rng = np.random.default_rng(seed)
    extra = random_starts(probe, max(int(n_starts) - 1, 0), rng)
    spec, prob, cost = wf.refit(ModelSpec(base, free, theta0), max_nfev=max(max_nfev, 40),
                                extra_starts=extra, continuation=True)
    baseline = spec
    prob.residuals(spec.theta)  # the nuisances (time and pressure offsets) at the fit
    wf.n_sims += len(ms)
    base_offsets = (prob.last_time_offsets.copy(), dict(prob.last_p_offsets))
    loc = localise(prob, spec.theta, n_boot=n_boot, seed=seed)
    base_loc = loc
    wf.log("cross-validating the baseline")
    cv = wf.cross_validate(spec)
    base_cv = cv
    steps: list[Step] = []
    named: list[str] = []
    family: tuple[str, ...] | None = None
    first_ranking = None
    while pool and len(named) < max_effects:
        if steps and loc.n_significant == 0:
            break  # nothing significant left to explain: no candidate could pass
        ranking = wf.rank(spec, prob, pool)
        if first_ranking is None:
            first_ranking = ranking
        reasons: dict[str, str] = {}
        idents: dict[str, Identifiability] = {}
        trials = []
        for cid in ranking["candidate"].head(top):
            row = ranking.loc[ranking["candidate"] == cid].iloc[0]
            if float(row["score"]) <= 0 or float(row["chi2_gain"]) < screen:
                reasons[cid] = (f"signature does not match the residuals (score-test "
                                f"chi-square {float(row['chi2_gain']):.1f} < {screen:g})")
                continue
            wf.log(f"nested refit + cross-validation: {cid}")
            cspec = wf.candidate_spec(spec, cid, float(row["step"]))
            # a second start from the user's base values: the baseline fit may have bent
            # the empirical parameters to mimic the missing effect
            fresh = cspec.theta.copy()
            for j, n in enumerate(spec.free):
                fresh[j] = theta0[free.index(n)] if n in free else fresh[j]
            try:
                cspec, cprob, ccost = wf.refit(cspec, max_nfev=2 * max_nfev, extra_starts=[fresh],
                                               continuation=True)
                ccv = wf.cross_validate(cspec)
            except FloatingPointError as exc:
                reasons[cid] = f"refit failed: {exc}"
                continue
            cloc = localise(cprob, cspec.theta, n_boot=n_boot, seed=seed)
            new = tuple(n for n in cspec.free if n not in spec.free)
            if new:
                idf, n_id = identifiability(cprob, cspec.theta, cspec.free, new, ccost,
                                            wf.problem, wf.folds, wf.ms, cspec.rig,
                                            labels=wf.fold_labels)
                wf.n_sims += n_id
                idents[cid] = idf
                ident = idf.ok
                why_id = idf.summary if idf.ok else f"not identifiable: {idf.reason}"
            else:
                ident, why_id = True, "no new parameter (its size is the known geometry)"
            improve = (cv.error - ccv.error) / cv.error
            folds_better = int(np.sum(ccv.fold_error < cv.fold_error))
            weakens = cloc.structure < 0.75 * loc.structure or cloc.structure < 0.1 * max(loc.structure, 1.0)
            aic_b, bic_b = _aic_bic(cost, len(spec.free), n_cycles, prob.n_res)
            aic_c, bic_c = _aic_bic(ccost, len(cspec.free), n_cycles, cprob.n_res)
            ok = (improve >= margin and folds_better > len(wf.folds) / 2 and weakens and ident)
            reasons[cid] = (f"{'PASS' if ok else 'fail'}: held-out error {cv.error:.3f} -> "
                            f"{ccv.error:.3f} ({improve:+.1%}, better in {folds_better}/"
                            f"{len(wf.folds)} folds), structure {loc.structure:.0f} -> "
                            f"{cloc.structure:.0f}, ΔBIC(cycles) {bic_c - bic_b:+.1f}, "
                            f"ΔAIC {aic_c - aic_b:+.1f}; {why_id}")
            trials.append((ok, improve, cid, cspec, cprob, ccost, ccv, cloc))
        passing = sorted([t for t in trials if t[0]], key=lambda t: -t[1])
        accepted, fam = _decide([(t[2], t[6].error) for t in passing], cv.error, margin)
        if passing:
            best = passing[0]
            _, _, cid, spec, prob, cost, cv, loc = best
            named.append("|".join(fam) if fam else cid)
            family = family or fam
            for m in (fam or (cid,)):
                if m in pool:
                    pool.remove(m)
        steps.append(Step(spec, loc, ranking, accepted, fam, reasons, idents))
        if accepted is None:
            break
    # remaining structure nobody explains
    unexplained: tuple[str, ...] = ()
    if loc.n_significant:
        unexplained = tuple(loc.where(5))
    prob.residuals(spec.theta)
    wf.n_sims += len(ms)
    before = _error_table(wf, base_cv)
    after = _error_table(wf, cv)
    gap_b = float(np.mean([max(v - 1.0, 0.0) for v in base_cv.channel_mse.values()]))
    gap_a = float(np.mean([max(v - 1.0, 0.0) for v in cv.channel_mse.values()]))
    return Diagnosis(
        effect=named[0] if named else None, effects=tuple(named), family=family,
        params=spec.params, baseline=baseline.params,
        ranking=first_ranking, steps=tuple(steps), before=before, after=after,
        gap_before=gap_b, gap_after=gap_a, unexplained=unexplained,
        observation=obs.replace(lag=float(spec.theta[spec.free.index("lag")]))
        if "lag" in spec.free else obs,
        measurements=tuple(ms), final_localisation=loc, baseline_localisation=base_loc,
        elapsed_s=time.perf_counter() - t0, n_simulations=wf.n_sims,
        time_offsets=prob.last_time_offsets.copy(), p_offsets=dict(prob.last_p_offsets),
        baseline_time_offsets=base_offsets[0], baseline_p_offsets=base_offsets[1])


def _error_table(wf: _Workflow, cv: CVResult) -> Any:
    import pandas as pd

    rows = []
    for (i, c), v in sorted(cv.channel_mse.items()):
        s = wf.w[c]
        lo, hi = cv.boot[(i, c)]
        rows.append({"run": i, "name": wf.ms[i].name or f"run {i}", "channel": c,
                     "heldout_rmse": math.sqrt(v) * s, "ci_low": lo, "ci_high": hi,
                     "noise": s, "unit": "m" if c == "z" else "Pa"})
    return pd.DataFrame(rows)

