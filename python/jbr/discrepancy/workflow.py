"""The discrepancy workflow: observation model, baseline fit, localisation, candidate
ranking, nested refits, leave-one-operating-point-out cross-validation, honest decision,
adoption and repetition (issue 5), without being handed the instrument truth (issue
12): the transducer lag is estimated unless the user fixes it, a refit that a profile
or a fold shows unconverged is continued, and a misfit well above the noise is
reported even when no candidate explains it."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .._blas import one_blas_thread
from .._estimation import DEFAULT_FREE, as_list, optimise, random_starts, staged
from ..observe import Observation
from ..params import PSI, Params
from .candidates import CANDIDATES, FAMILIES
from .identify import Identifiability, identifiability
from .localise import RES_CHANNELS, Localisation, localise, quantum
from .problem import LAG_PRIOR, LAG_START, NuisanceProblem

__all__ = ["diagnose", "Diagnosis", "Step", "ModelSpec", "Misfit", "MISFIT_RATIO",
           "SIZE_FLOOR", "CALIBRATION"]

#: in-sample RMSE of a channel, in units of its noise level (for z at least the
#: quantisation floor q/√12), above which the misfit is an unexplained discrepancy:
#: repaired models reach about 1 on data from an independent model with unmodelled
#: errors of a few per cent; a missed effect leaves several
MISFIT_RATIO = 2.0
#: an effect is named only if its contribution to the fitted model's observed
#: trajectories (the RMS change, in noise units, when it is switched off with all other
#: values kept) reaches this on some channel: below it the effect changes the records
#: by less than their noise, whatever a test statistic over many samples says
SIZE_FLOOR = 1.0
#: times a refit is continued from a lower-cost point that a profile or a fold found
#: (a candidate still unconverged after that is rejected, and its reason says so)
MAX_CONTINUE = 4
#: two members of a family are told apart when one's held-out error is this many
#: times the other's, whatever share of the baseline's gap each explains (the CI
#: valve_dead_time case: 2.9 against tube_delay's 81 noise units, both "99 % of a gap
#: of 3384")
FAMILY_RATIO = 1.5
#: the model's own constants that are literature values, not properties measured on
#: this rig (MODEL.md §2: the polytropic exponents of Richer & Hurmuzlu), refitted
#: within jbr.fit's physical bounds as the rival explanation of every discrepancy: an
#: effect is named only if it still gains the margin held out once they are refitted
#: too, and a misfit that refitting them removes is a calibration error, not an effect
CALIBRATION = ("k_in", "k_out", "k_vol")


@dataclass(frozen=True)
class ModelSpec:
    """A model under test: the rig (switches of adopted effects included), the fitted
    names, their values and the effects it contains."""

    rig: Params
    free: tuple[str, ...]
    theta: np.ndarray
    effects: tuple[str, ...] = ()

    def with_theta(self, theta: np.ndarray) -> ModelSpec:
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
class Misfit:
    """How far a fitted model is from the data, per channel: in-sample ``rmse`` (SI:
    m, Pa), the ``noise`` level it is judged against (SI) and their ``ratio``; ``large``
    when some ratio exceeds ``threshold`` (:data:`MISFIT_RATIO`)."""

    rmse: dict[str, float]
    noise: dict[str, float]
    threshold: float = MISFIT_RATIO

    @property
    def ratio(self) -> dict[str, float]:
        return {c: self.rmse[c] / self.noise[c] for c in self.rmse}

    @property
    def large(self) -> bool:
        return any(r > self.threshold for r in self.ratio.values())

    def describe(self) -> str:
        """One line: each channel's RMSE against its noise level."""
        parts = []
        for c, r in self.ratio.items():
            scale, unit = (1e3, "mm") if c == "z" else (1e-3, "kPa")
            parts.append(f"{c} {self.rmse[c] * scale:.3g} {unit} = {r:.2f}× noise "
                         f"{self.noise[c] * scale:.3g} {unit}")
        return ", ".join(parts)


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
    misfit: Misfit | None = None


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
    unexplained : plain-language places of significant structure that remains, and
        the misfit when it is well above the noise
    misfit, baseline_misfit : in-sample RMSE per channel against the noise level, of
        the final and of the baseline model (:class:`Misfit`)
    unexplained_misfit : the final model's misfit is well above the noise
        (``misfit.large``): a discrepancy no library effect explains
    observation : the instrument nuisances as used (the lag as estimated, unless
        fixed: ``lag_estimated``)
    checks : what the final checks decided (two effects against each alone)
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
    misfit: Misfit | None = None
    baseline_misfit: Misfit | None = None
    lag_estimated: bool = False
    checks: tuple[str, ...] = ()
    calibrated_misfit: Misfit | None = None
    calibration: dict[str, float] = field(default_factory=dict)

    @property
    def unexplained_misfit(self) -> bool:
        """The final model misses the data by well above the noise (:data:`MISFIT_RATIO`)
        and refitting the model's literature constants (:data:`CALIBRATION`) does not
        bring it down: a discrepancy neither a library effect nor a calibration of the
        model explains."""
        return bool(self.misfit is not None and self.misfit.large
                    and (self.calibrated_misfit is None or self.calibrated_misfit.large))

    @property
    def calibration_error(self) -> bool:
        """The final model misses the data by well above the noise, and refitting the
        model's literature constants (:data:`CALIBRATION`, values in ``calibration``)
        removes it: the model's constants, not a missing effect."""
        return bool(self.misfit is not None and self.misfit.large
                    and self.calibrated_misfit is not None
                    and not self.calibrated_misfit.large)

    @property
    def gap_ratio(self) -> float:
        """Held-out excess error after / before (≤ 0.5: the gap shrank by half)."""
        return self.gap_after / self.gap_before if self.gap_before > 0 else float("nan")

    def _repr_html_(self) -> str:
        from .._repr_html import table

        verdict = (self.effect or ("family " + "/".join(self.family) if self.family
                                   else "nothing to add"))
        rows = [("named", verdict), ("effects adopted", ", ".join(self.effects) or "none"),
                ("held-out gap before", self.gap_before), ("held-out gap after", self.gap_after),
                ("gap ratio", self.gap_ratio),
                ("transducer lag, ms", self.observation.lag * 1e3),
                ("lag estimated", self.lag_estimated),
                ("unexplained misfit", self.unexplained_misfit),
                ("calibration error", self.calibration_error),
                ("simulations", self.n_simulations), ("time, s", self.elapsed_s)]
        rows += [(f"new {k}", v) for k, v in self.params.to_dict().items()
                 if k not in self.baseline.to_dict() or v != getattr(self.baseline, k)]
        return table(f"Diagnosis of {len(self.measurements)} runs", rows,
                     header=("", "value"),
                     note="how the workflow decides: README, Measured data; the evidence: "
                          "Diagnosis.report(dir)")

    def __repr__(self) -> str:
        name = self.effect or "no library effect"
        lines = [f"Diagnosis: {name}" + (f" (family {' / '.join(self.family)}: these data "
                                          "cannot tell them apart)" if self.family else ""),
                 f"  held-out excess error (noise units): {self.gap_before:.3f} -> "
                 f"{self.gap_after:.3f}"]
        lag = self.observation.lag * 1e3
        lines.append(f"  transducer lag {lag:.2f} ms " + (
            f"(estimated, prior {LAG_PRIOR[0] * 1e3:g}-{LAG_PRIOR[1] * 1e3:g} ms)"
            if self.lag_estimated else "(fixed by the user)"))
        if self.baseline_misfit is not None:
            lines.append(f"  baseline misfit: {self.baseline_misfit.describe()}")
        if self.misfit is not None:
            lines.append(f"  final misfit: {self.misfit.describe()}"
                         + (" — UNEXPLAINED DISCREPANCY" if self.unexplained_misfit else ""))
        if self.calibrated_misfit is not None:
            ks = ", ".join(f"{n} {getattr(self.params, n):g} -> {v:.4f}"
                           for n, v in self.calibration.items())
            lines.append(f"  with the model's constants refitted ({ks}): "
                         f"{self.calibrated_misfit.describe()}"
                         + (" — a calibration error, not a library effect"
                            if self.calibration_error else ""))
        for st in self.steps:
            lines.append(f"  round: accepted={st.accepted}")
            for cid, why in st.reasons.items():
                lines.append(f"    {cid:18s} {why}")
        for c in self.checks:
            lines.append(f"  check: {c}")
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


@dataclass(frozen=True)
class _Fitted:
    """A fitted model: its spec, the problem it was fitted on and its cost (½ Σ r²);
    where they were computed, its held-out errors and its localisation."""

    spec: ModelSpec
    prob: NuisanceProblem
    cost: float
    cv: CVResult | None = None
    loc: Localisation | None = None


@dataclass(frozen=True)
class _Point:
    """A parameter vector of a model and its cost on all runs."""

    theta: np.ndarray
    cost: float


class _Workflow:
    def __init__(self, ms: list, base: Params, obs: Observation, free: tuple[str, ...],
                 dt: float | None, threads: int | None, max_nfev: int, n_boot: int, seed: int,
                 show: bool, margin: float = 0.05):
        self.ms, self.base, self.obs, self.free0 = ms, base, obs, free
        self.dt, self.threads, self.max_nfev, self.n_boot, self.seed = dt, threads, max_nfev, n_boot, seed
        self.show, self.margin = show, margin
        self.n_sims = 0
        #: the user's values of the fitted names (the lag: where its estimate starts)
        self.theta0 = np.array([getattr(base, n) if n != "lag" else obs.lag for n in free],
                               float)
        #: the current model with the model's constants refitted (:meth:`rival_of`)
        self._rival: _Fitted | None = None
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

    def problem(self, ms: list, rig: Params, free: Sequence[str], lag: float | None = None,
                **kw: Any) -> NuisanceProblem:
        """The fitting problem; the lag, where free, searched within LAG_PRIOR;
        ``lag`` (s) the observation's lag where it is not free (a fitted value)."""
        obs = self.obs if lag is None else self.obs.replace(lag=float(lag))
        bounds = {"lag": LAG_PRIOR} if "lag" in free else None
        return NuisanceProblem(ms, free, rig, observation=obs, dt=self.dt, bounds=bounds,
                               threads=self.threads, weights=self.w, **kw)

    def refit(self, spec: ModelSpec, ms: list | None = None, max_nfev: int | None = None,
              extra_starts: Sequence[np.ndarray] = (), continuation: bool = False,
              direct_starts: Sequence[np.ndarray] = ()) -> _Fitted:
        """Fit ``spec`` on ``ms`` from its values and ``extra_starts``; with
        ``continuation`` each of those is first fitted on the first cycles of each run
        (as jbr.fit does), so long records cannot trap it in a phase-slip minimum.
        ``direct_starts`` go straight to the full records (points already fitted on
        them, such as the optimum of the model a nested one extends)."""
        ms = self.ms if ms is None else ms
        nfev = max_nfev or self.max_nfev
        starts = [np.asarray(spec.theta, float), *extra_starts]
        if continuation:
            starts, n = staged(lambda runs: self.problem(runs, spec.rig, spec.free), ms,
                               starts, nfev)
            self.n_sims += n
        prob = self.problem(ms, spec.rig, spec.free)
        best = optimise(prob, [*starts, *direct_starts], nfev)
        self.n_sims += prob.n_sims
        return _Fitted(spec.with_theta(best.x), prob, best.cost)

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
            fitted = self.refit(spec, train, max_nfev=self.max_nfev)
            fold_theta.append(fitted.spec.theta)
            hprob = self.problem([self.ms[i] for i in held], spec.rig, spec.free,
                                 p_offsets=dict(fitted.prob.last_p_offsets))
            r = hprob.residuals(fitted.spec.theta)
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
        return ModelSpec(rig, free, theta, (*spec.effects, cid))



    # ------------------------------------------------------------------ judgements
    def lag_of(self, spec: ModelSpec) -> float:
        """The transducer lag of a model (fitted, or the fixed one), s."""
        return float(spec.theta[spec.free.index("lag")]) if "lag" in spec.free else self.obs.lag

    def misfit(self, prob: NuisanceProblem, theta: np.ndarray) -> Misfit:
        """In-sample RMSE per channel of ``prob`` at ``theta`` against the noise level."""
        r = prob.residuals(theta)
        self.n_sims += len(prob.ms)
        sq: dict[str, list[float]] = {}
        k = 0
        for _, c, mask, _ in prob.blocks:
            n = int(mask.sum())
            sq.setdefault(c, []).extend(r[k:k + n] ** 2)
            k += n
        rmse = {c: math.sqrt(float(np.mean(v))) * self.w[c] for c, v in sq.items()}
        return Misfit(rmse, {c: self.w[c] for c in rmse})

    def lower_fold(self, spec: ModelSpec, cost: float, cv: CVResult) -> _Point | None:
        """A fold's estimate whose cost on all runs is below the fit's: the fit had not
        converged (a fold started from it and went further downhill)."""
        prob = self.problem(self.ms, spec.rig, spec.free)
        best: _Point | None = None
        for th in cv.fold_theta:
            try:
                c = 0.5 * float(np.sum(prob.residuals(th) ** 2))
            except FloatingPointError:
                continue
            if c < cost - max(1e-6 * cost, 1e-9) and (best is None or c < best.cost):
                best = _Point(np.asarray(th, float), c)
        self.n_sims += prob.n_sims
        return best

    def contribution(self, spec: ModelSpec, cid: str) -> float:
        """The size of effect ``cid`` in the fitted model ``spec``: the RMS change of the
        observed channels, in noise units (largest over channels), when it is switched
        off and every other value kept (nuisances refitted to each)."""
        cand = CANDIDATES[cid]
        off = {n: (False if isinstance(v, bool) else 0.0) for n, v in cand.switch.items()}
        keep = [j for j, n in enumerate(spec.free) if n not in cand.free]
        on_p = self.problem(self.ms, spec.rig, spec.free)
        rig_off = spec.params.replace(**off)
        off_p = self.problem(self.ms, rig_off, tuple(spec.free[j] for j in keep))
        try:
            on = on_p.predictions(*on_p.simulate_at(spec.theta))
            offp = off_p.predictions(*off_p.simulate_at(spec.theta[keep]))
        except FloatingPointError:
            return float("inf")  # switching it off breaks the model: it matters
        self.n_sims += on_p.n_sims + off_p.n_sims
        size = 0.0
        for c in RES_CHANNELS:
            d = [a[c] - b[c] for a, b, m in zip(on, offp, self.ms) if getattr(m, c, None) is not None]
            if d:
                size = max(size, math.sqrt(float(np.mean(np.concatenate(d) ** 2))) / self.w[c])
        return size

    def recalibrated(self, spec: ModelSpec, start: ModelSpec | None = None,
                     cross_validate: bool = True,
                     extra_starts: Sequence[np.ndarray] = ()) -> _Fitted:
        """``spec`` with the model's literature constants (:data:`CALIBRATION`) refitted
        too, from their values in ``start`` (default: ``spec``'s rig), and its
        leave-one-operating-point-out errors.

        From the model's values (no ``start``) the refit goes by horizon continuation,
        as jbr.fit does: fitted on all cycles at once, exponents far from the model's
        (1.2/1.2/1.4 for its 1.4/1.0/1.2) stopped in a phase-slip minimum at 28x the
        noise (k_in 1.39, k_out 1.00, k_vol 1.24), where continuation reaches the
        noise (1.19/1.19/1.40). From a ``start`` that already fitted them, it does not
        need to."""
        add = tuple(n for n in CALIBRATION if n not in spec.free)
        src = start if start is not None else spec
        vals = [float(src.theta[src.free.index(n)]) if n in src.free
                else float(getattr(spec.rig, n)) for n in add]
        rspec = ModelSpec(spec.rig, spec.free + add, np.concatenate([spec.theta, vals]),
                          spec.effects)
        if start is None:
            fitted = self.refit(rspec, max_nfev=2 * self.max_nfev, continuation=True,
                                extra_starts=extra_starts)
        else:
            fitted = self.refit(rspec, max_nfev=2 * self.max_nfev, direct_starts=extra_starts)
        if not cross_validate:
            return fitted
        return replace(fitted, cv=self.cross_validate(fitted.spec))

    def rival_of(self, spec: ModelSpec) -> _Fitted | None:
        """The model ``spec`` with the model's constants refitted, cross-validated and
        localised: the rival of every effect, and the model candidates are also nested
        in (cached for the current model's effects). None when the refit cannot run,
        or when ``spec`` already fits the constants (it is its own rival)."""
        if all(n in spec.free for n in CALIBRATION):
            return None
        if self._rival is None or self._rival.spec.effects != spec.effects:
            self.log("refitting the model's constants (the rival of every effect)")
            try:
                riv = self.recalibrated(spec)
                loc = localise(riv.prob, riv.spec.theta, n_boot=self.n_boot, seed=self.seed)
                self._rival = replace(riv, loc=loc)
            except FloatingPointError:
                self._rival = None
        return self._rival

    def localised(self, fit: _Fitted) -> _Fitted:
        """``fit`` with the localisation of its residuals."""
        return replace(fit, loc=localise(fit.prob, fit.spec.theta, n_boot=self.n_boot,
                                         seed=self.seed))

    def cached_rival(self, spec: ModelSpec) -> _Fitted | None:
        """The rival already fitted for ``spec``'s effects, if any."""
        riv = self._rival
        return riv if riv is not None and riv.spec.effects == spec.effects else None

    def beyond_calibration(self, t: _Trial, rival: _Fitted
                           ) -> tuple[bool, str, _Fitted | None]:
        """Does candidate ``t`` still gain the margin held out when the model's
        constants are refitted with it? ``rival``: the current model with them refitted
        (its spec, cost and held-out errors). Nested, like every other test: the effect
        added to the recalibrated model, against the recalibrated model. As in
        :meth:`trial`, a gain held out needs a gain in-sample: one whose in-sample cost
        falls by less than half the margin is not cross-validated (on a null case of 3
        points x 3 cycles, the recalibrated model with a rod leak added gained 28 % held
        out, from 2.13 to 1.53 noise units, with the fold fits of 8 parameters on 2
        points each as the only difference).

        Returns the verdict, its reason and the effect nested in the rival (with its
        held-out errors; None where it was not cross-validated)."""
        rspec, rcv = rival.spec, rival.cv
        self.log(f"against the recalibrated model: {t.cid}")
        ks = ", ".join(f"{n} {float(rspec.theta[rspec.free.index(n)]):.4f}" for n in CALIBRATION)
        # also from the rival's optimum with the effect off: a nested model at its
        # optimum cannot cost more than the rival (from the rival's constants and the
        # candidate's values alone the refit ended 40 % above it on a cross-leak case
        # once the rival itself was fitted by continuation)
        cand = CANDIDATES[t.cid]
        off = np.array([float(rspec.theta[rspec.free.index(n)]) if n in rspec.free
                        else float(cand.neutral[n]) for n in (*t.spec.free, *(
                            n for n in CALIBRATION if n not in t.spec.free))])
        try:
            both = self.recalibrated(t.spec, start=rspec, cross_validate=False,
                                     extra_starts=[off])
            gain = (rival.cost - both.cost) / rival.cost if rival.cost > 0 else 0.0
            if gain < 0.5 * self.margin:
                return False, (f"with the model's constants refitted ({ks}) adding {t.cid} "
                               f"lowers the in-sample cost {gain:+.1%} (< half the "
                               f"{self.margin:.0%} margin)"), None
            bcv = self.cross_validate(both.spec)
        except FloatingPointError as exc:
            return False, f"refit with the model's constants failed: {exc}", None
        improve = (rcv.error - bcv.error) / rcv.error
        folds_better = int(np.sum(bcv.fold_error < rcv.fold_error))
        ok = improve >= self.margin and folds_better > len(self.folds) / 2
        why = (f"with the model's constants refitted ({ks}) the held-out error is "
               f"{rcv.error:.3f}; adding {t.cid} takes it to {bcv.error:.3f} ({improve:+.1%}, "
               f"better in {folds_better}/{len(self.folds)} folds; in-sample cost "
               f"{gain:+.1%})")
        return ok, why, replace(both, cv=bcv)

    def trial(self, cur: _Fitted, cid: str, step: float) -> _Trial:
        """Add ``cid`` to the current model ``cur``, refit (continuing from any
        lower-cost point a fold or a profile finds), cross-validate, and test: held-out
        improvement in most folds, structure weakens, identifiable, and a size that
        matters. A refit whose in-sample cost falls by less than half the margin is not
        cross-validated: the held-out error, which the fit did not see, cannot fall by
        the margin when the fitted one does not fall by half of it. ``step`` is the
        score test's optimal multiple of the effect's typical magnitude."""
        self.log(f"nested refit + cross-validation: {cid}")
        cspec = self.candidate_spec(cur.spec, cid, step)
        new = tuple(n for n in cspec.free if n not in cur.spec.free)
        notes: list[str] = []
        try:
            fit = self.nested_refit(cur, cspec, notes)
            gain = (cur.cost - fit.cost) / cur.cost if cur.cost > 0 else 0.0
            if gain < 0.5 * self.margin:
                return _Trial(cid=cid, ok=False, improve=-math.inf, fit=fit,
                              reason=f"fail: in-sample cost falls {gain:+.1%} (< half the "
                                     f"{self.margin:.0%} margin), not cross-validated"
                                     + "".join(f"; {n}" for n in notes),
                              notes=tuple(notes))
            fit, idf = self.converge(cur, fit, new, notes)
        except FloatingPointError as exc:
            return _Trial(cid=cid, ok=False, improve=-math.inf,
                          fit=_Fitted(cur.spec, None, math.nan),
                          reason=f"refit failed: {exc}", notes=tuple(notes))
        return self.judge(cur, cid, fit, new, idf, notes)

    def nested_refit(self, cur: _Fitted, cspec: ModelSpec, notes: list[str]) -> _Fitted:
        """The first refit of the candidate model ``cspec`` nested in ``cur``.

        Three starts: the effect at its typical magnitude (scaled by the score test)
        on ``cur``'s optimum and on the user's base values (the baseline fit may have
        bent the empirical parameters to mimic the missing effect), both by horizon
        continuation; and ``cur``'s optimum with the effect off (its new parameters at
        their neutral values), which reproduces ``cur``'s cost. A nested model at its
        optimum cannot cost more than the model it extends, so a refit that ends above
        ``cur``'s cost has not converged: it is continued from the better point, and
        ``notes`` says so."""
        cand = CANDIDATES[cspec.effects[-1]]
        new = [n for n in cspec.free if n not in cur.spec.free]
        fresh = cspec.theta.copy()
        free0 = list(self.free0)
        for j, n in enumerate(cur.spec.free):
            fresh[j] = self.theta0[free0.index(n)] if n in free0 else fresh[j]
        off = (np.concatenate([cur.spec.theta, [cand.neutral[n] for n in new]])
               if new else None)
        fit = self.refit(cspec, max_nfev=2 * self.max_nfev, extra_starts=[fresh],
                         continuation=True, direct_starts=[off] if off is not None else ())
        # (the bound moves a start on it inside by a hair: a relative 1e-9 is the same cost)
        if off is None or fit.cost <= cur.cost * (1.0 + 1e-9):
            return fit
        # continue from the better of the refit's end and the extended model's optimum
        better = self.refit(fit.spec, max_nfev=2 * self.max_nfev, extra_starts=[off])
        notes.append(f"the refit ended at cost {fit.cost:.5g}, above the {cur.cost:.5g} of "
                     f"the model it extends: continued with {cand.id} off, to "
                     f"{better.cost:.5g}")
        return better if better.cost < fit.cost else fit

    def converge(self, cur: _Fitted, fit: _Fitted, new: tuple[str, ...], notes: list[str]
                 ) -> tuple[_Fitted, Identifiability | None]:
        """Cross-validate the nested refit ``fit``; while a fold's estimate or (for a
        promising candidate with new parameters) a profile point finds a lower cost on
        all runs, continue the fit from there and judge again (at most
        :data:`MAX_CONTINUE` times). Returns the fit with its held-out errors and the
        identifiability checks (None where they were not run)."""
        idf = None
        for attempt in range(MAX_CONTINUE + 1):
            fit = replace(fit, cv=self.cross_validate(fit.spec))
            last = attempt == MAX_CONTINUE
            lower = None if last else self.lower_fold(fit.spec, fit.cost, fit.cv)
            if lower is not None:
                notes.append(f"a fold's estimate costs {lower.cost:.5g} < {fit.cost:.5g} on "
                             "all runs: fit continued from it")
                fit = self.refit(fit.spec.with_theta(lower.theta), max_nfev=2 * self.max_nfev)
                continue
            if not (new and self.promising(cur.cv, fit.cv)):
                break
            idf = self.identify(fit, new)
            if idf.not_converged and not last:
                notes.append(f"{idf.reason}: fit continued from there")
                fit = self.refit(fit.spec.with_theta(idf.better_theta),
                                 max_nfev=2 * self.max_nfev)
                continue
            break
        return fit, idf

    def promising(self, cv: CVResult, ccv: CVResult) -> bool:
        """The held-out error improves by the margin overall and in most folds."""
        improve = (cv.error - ccv.error) / cv.error
        folds_better = int(np.sum(ccv.fold_error < cv.fold_error))
        return improve >= self.margin and folds_better > len(self.folds) / 2

    def identify(self, fit: _Fitted, new: tuple[str, ...]) -> Identifiability:
        """The identifiability checks of the new parameters ``new`` of ``fit``, its
        problems built with the lag it estimated."""
        lag = self.lag_of(fit.spec)

        def make_problem(ms: list, rig: Params, free: Sequence[str],
                         lag: float | None = lag) -> NuisanceProblem:
            return self.problem(ms, rig, free, lag=lag)

        idf, n_id = identifiability(fit.prob, fit.spec.theta, fit.spec.free, new, fit.cost,
                                    make_problem, self.folds, self.ms, fit.spec.rig,
                                    labels=self.fold_labels)
        self.n_sims += n_id
        return idf

    def judge(self, cur: _Fitted, cid: str, fit: _Fitted, new: tuple[str, ...],
              idf: Identifiability | None, notes: list[str]) -> _Trial:
        """The verdict on a cross-validated nested refit: held-out improvement in most
        folds, localised structure weakens, identifiable, size above the floor."""
        cloc = localise(fit.prob, fit.spec.theta, n_boot=self.n_boot, seed=self.seed)
        fit = replace(fit, loc=cloc)
        size = self.contribution(fit.spec, cid)
        if not new:
            ident, why_id = True, "no new parameter (its size is the known geometry)"
        elif idf is None:
            ident, why_id = False, "identifiability not checked (held-out test failed)"
        else:
            ident = idf.ok
            why_id = idf.summary if idf.ok else f"not identifiable: {idf.reason}"
        cv, ccv, loc = cur.cv, fit.cv, cur.loc
        improve = (cv.error - ccv.error) / cv.error
        folds_better = int(np.sum(ccv.fold_error < cv.fold_error))
        # structure in noise units²: weakens by a quarter, or falls below a tenth of
        # the noise variance
        weakens = (cloc.structure < 0.75 * loc.structure
                   or cloc.structure < 0.1 * max(loc.structure, 1.0))
        big = size >= SIZE_FLOOR
        ok = self.promising(cv, ccv) and weakens and ident and big
        reason = (f"{'PASS' if ok else 'fail'}: held-out error {cv.error:.3f} -> "
                  f"{ccv.error:.3f} ({improve:+.1%}, better in {folds_better}/"
                  f"{len(self.folds)} folds), structure {loc.structure:.3g} -> "
                  f"{cloc.structure:.3g}{'' if weakens else ' (does not weaken)'}, size "
                  f"{size:.2g} noise units{'' if big else f' (< floor {SIZE_FLOOR:g})'}; "
                  f"{why_id}" + "".join(f"; {n}" for n in notes))
        return _Trial(cid=cid, ok=ok, improve=improve, fit=fit, reason=reason, ident=idf,
                      size=size, notes=tuple(notes))


@dataclass(frozen=True)
class _Trial:
    """One candidate's nested refit (``fit``: with its held-out errors and
    localisation once cross-validated) and its tests."""

    cid: str
    ok: bool
    improve: float
    fit: _Fitted
    reason: str
    ident: Identifiability | None = None
    size: float = 0.0
    notes: tuple[str, ...] = ()
    #: nested in the model with its constants refitted (the rival), not in the
    #: current model: it is beyond the constants by construction
    calibrated: bool = False
    #: what ``beyond_calibration`` decided (None: not tested against the rival)
    beyond: bool | None = None

    @property
    def spec(self) -> ModelSpec:
        return self.fit.spec

    @property
    def error(self) -> float:
        return self.fit.cv.error if self.fit.cv is not None else math.inf


def _family_of(cid: str) -> tuple[str, ...] | None:
    return next((tuple(m) for m in FAMILIES.values() if cid in m), None)


def _decide(passing: Sequence[tuple[str, float]], error0: float, margin: float,
            refitted: dict[str, float] | None = None
            ) -> tuple[str | None, tuple[str, ...] | None]:
    """The accepted candidate and its family, from the candidates that passed every
    test, as ``(id, held-out error)`` best first, and the held-out error ``error0``
    without them; ``refitted`` the held-out errors of every candidate refitted (passed
    or not).

    * A parameter-free candidate (its size is the known geometry) is adopted alone
      only if it beats the parametrised members of its family. If one of them,
      refitted, explains more than ``margin`` of the gap beyond it (even one that failed
      another test), nothing is named this round; if one explains more, but by less
      than that, the family is reported (these data cannot tell them apart).
    * A family is reported when another member of the best one's family passed too,
      explains all but ``margin`` of the gap the best one explains, and predicts the
      held-out data within :data:`FAMILY_RATIO` of it: these data cannot tell them
      apart."""
    if not passing:
        return None, None
    best, e_best = passing[0]
    errs = dict(passing)
    errs.update(refitted or {})
    fam = _family_of(best)
    if fam is not None and not CANDIDATES[best].free:
        rivals = [errs[m] for m in fam if m != best and CANDIDATES[m].free and m in errs]
        if len(rivals) < sum(1 for m in fam if m != best and CANDIDATES[m].free):
            return None, None  # not compared with its parametrised rival: not adopted
        if rivals and min(rivals) < e_best - margin * (error0 - e_best):
            return None, None
        if rivals and min(rivals) < e_best:  # not beaten by much, but not beaten
            return best, fam
    if fam is not None:
        others = [e for cid, e in passing if cid in fam and cid != best]
        if (others and others[0] - e_best <= margin * (error0 - e_best)
                and others[0] <= FAMILY_RATIO * e_best):
            return best, fam
    return best, None


def _aic_bic(cost: float, k: int, n_cycles: int, n_res: int) -> tuple[float, float]:
    """AIC/BIC with cycles (not samples) as N: the chi-square per cycle."""
    chi2_per_cycle = 2 * cost / n_res * n_cycles
    return (chi2_per_cycle + 2 * k, chi2_per_cycle + k * math.log(n_cycles))


@one_blas_thread
def diagnose(measurements: Any, *, base: Params | None = None,
             candidates: Sequence[str] | None = None, observation: Observation | None = None,
             fit_lag: bool = True, free: Sequence[str] = DEFAULT_FREE, margin: float = 0.05,
             max_effects: int = 2, top: int | None = None, screen: float = 9.0,
             n_boot: int = 200, seed: int = 0, dt: float | None = None,
             threads: int | None = None, max_nfev: int = 30, n_starts: int = 3,
             progress: bool | None = None) -> Diagnosis:
    """Find where the model and the measurements disagree, name the missing effect, add
    it, and show the held-out gap shrink.

    1. Observation model: the pressure-transducer lag is estimated by default
       (``fit_lag=True``: a fitted nuisance within ``LAG_PRIOR`` = 0–5 ms, starting at
       ``observation.lag`` if given, else 2.5 ms); ``fit_lag=False`` fixes it at
       ``observation.lag``, which must then be given. A camera time offset per run
       (within ±1 ms) and a pressure offset per transducer (within ±5 kPa) are
       projected out of every fit; z quantisation enters the weights.
    2. Baseline: the empirical parameters ``free`` fitted jointly on all runs, from the
       base values and ``n_starts − 1`` random starts, by horizon continuation. Its
       in-sample misfit against the noise level is measured.
    3. Localise: residuals binned by phase per direction, position, velocity, pressure
       difference, time since the command edge, dwell/motion; block-bootstrap
       significance over cycles; channel lags at the edges.
    4. Name: candidates (MODEL.md §8; all by default) ranked by a score test of their
       signature against the residuals; every one whose score-test chi-square reaches
       ``screen`` (or the ``top`` best of them) is refitted (nested) — all of them when
       the misfit is well above the noise (:data:`MISFIT_RATIO`), since an effect the
       baseline absorbed can leave no score. Each nested refit also starts from the
       current model's optimum with the effect off, and one that still ends above the
       current model's cost (which a nested model cannot do at its optimum) is
       continued; a refit that a fold or a profile point shows unconverged (a lower
       cost) is continued from there and judged again. A candidate that fails nested
       in the current model is refitted nested in the model with its literature
       constants (:data:`CALIBRATION`) refitted, and judged against that model: an
       error of the constants can hide an effect (a Coulomb force taken up by the
       power-law friction) as well as fake one.
    5. Decide: accept only if the leave-one-operating-point-out error (normalised per
       channel) improves by ``margin`` overall and in most folds, the structure of the
       localised residuals (all features) weakens, the new parameters are
       identifiable, and the effect's contribution to the fitted records reaches
       :data:`SIZE_FLOOR` noise units; it must also gain the margin held out (and
       half of it in-sample) beyond the model with its constants refitted, or have
       been found nested in that model (then the repaired model keeps the refitted
       constants); a parameter-free effect must beat the
       parametrised members of its family; the delay pair is reported as a family
       when both pass alike. AIC/BIC (cycles as N) are reported as supporting evidence.
    6. Adopt and repeat up to ``max_effects``; a final model with two effects is
       checked against each effect alone (the simpler kept if it explains as well).
       Remaining significant structure, and a misfit still well above the noise, are
       reported as an unexplained discrepancy.
    7. Before/after held-out errors with intervals; ``Diagnosis.report(folder)``.
    """
    t0 = time.perf_counter()
    ms = as_list(measurements)
    base = Params() if base is None else base
    obs, pool = _check_arguments(base, candidates, observation, fit_lag, margin, top)
    free = tuple(free) + (("lag",) if fit_lag else ())
    show = progress if progress is not None else sys.stderr.isatty()
    wf = _Workflow(ms, base, obs, free, dt, threads, max_nfev, n_boot, seed, show, margin)
    bl = _baseline(wf, n_starts, seed)
    rounds = _rounds(wf, bl, pool, screen, top, max_effects)
    rounds = _check_two_effects(wf, bl, rounds)
    final = rounds.current
    verdict = _final_misfit(wf, final)
    return Diagnosis(
        effect=rounds.named[0] if rounds.named else None, effects=rounds.named,
        family=rounds.family, params=final.spec.params, baseline=bl.fit.spec.params,
        ranking=rounds.ranking, steps=rounds.steps, before=_error_table(wf, bl.fit.cv),
        after=_error_table(wf, final.cv), gap_before=_gap(bl.fit.cv),
        gap_after=_gap(final.cv), unexplained=_unexplained(final.loc, verdict),
        observation=obs.replace(lag=wf.lag_of(final.spec)),
        measurements=tuple(ms), final_localisation=final.loc,
        baseline_localisation=bl.fit.loc, elapsed_s=time.perf_counter() - t0,
        n_simulations=wf.n_sims, time_offsets=final.prob.last_time_offsets.copy(),
        p_offsets=dict(final.prob.last_p_offsets), baseline_time_offsets=bl.time_offsets,
        baseline_p_offsets=bl.p_offsets, misfit=verdict.misfit, baseline_misfit=bl.misfit,
        lag_estimated=fit_lag, checks=rounds.checks, calibrated_misfit=verdict.calibrated,
        calibration=verdict.calibration)


def _check_arguments(base: Params, candidates: Sequence[str] | None,
                     observation: Observation | None, fit_lag: bool, margin: float,
                     top: int | None) -> tuple[Observation, list[str]]:
    """The observation the fits start from and the candidates to try (those already in
    ``base`` left out); a clear error for bad input."""
    pool = list(CANDIDATES) if candidates is None else list(candidates)
    for c in pool:
        if c not in CANDIDATES:
            raise ValueError(f"candidates: unknown candidate {c!r}; the library is "
                             f"{', '.join(CANDIDATES)}")
    if not fit_lag and observation is None:
        raise ValueError("fit_lag=False fixes the transducer lag: give it as "
                         "observation=Observation(lag=...), or let it be estimated")
    obs = observation or Observation(lag=LAG_START)
    if fit_lag and not LAG_PRIOR[0] <= obs.lag <= LAG_PRIOR[1]:
        raise ValueError(f"observation.lag={obs.lag!r} starts the lag estimate: must lie "
                         f"in its prior range {LAG_PRIOR[0]:g}-{LAG_PRIOR[1]:g} s")
    already = set(base.effects)
    pool = [c for c in pool if c not in already]
    if not 0 < margin < 1:
        raise ValueError(f"margin={margin!r}: must be in (0, 1)")
    if top is not None and (int(top) != top or top < 1):
        raise ValueError(f"top={top!r}: must be a whole number >= 1, or None for all")
    return obs, pool


@dataclass(frozen=True)
class _Baseline:
    """The baseline fit (cross-validated, localised), its misfit and the instrument
    nuisances at it."""

    fit: _Fitted
    misfit: Misfit
    time_offsets: np.ndarray
    p_offsets: dict[str, float]


def _baseline(wf: _Workflow, n_starts: int, seed: int) -> _Baseline:
    """The baseline from the user's values and from ``n_starts − 1`` random points
    inside the bounds (as jbr.fit), each by horizon continuation: one biased baseline
    would make every later judgement about the effects a judgement about its local
    minimum."""
    wf.log("baseline fit")
    probe = wf.problem(wf.ms, wf.base, wf.free0)
    extra = random_starts(probe, max(int(n_starts) - 1, 0), np.random.default_rng(seed))
    fit = wf.refit(ModelSpec(wf.base, wf.free0, wf.theta0), max_nfev=max(wf.max_nfev, 40),
                   extra_starts=extra, continuation=True)
    misfit = wf.misfit(fit.prob, fit.spec.theta)  # also sets the nuisances at the fit
    offsets = (fit.prob.last_time_offsets.copy(), dict(fit.prob.last_p_offsets))
    loc = localise(fit.prob, fit.spec.theta, n_boot=wf.n_boot, seed=wf.seed)
    wf.log("cross-validating the baseline")
    fit = replace(fit, loc=loc, cv=wf.cross_validate(fit.spec))
    return _Baseline(fit, misfit, *offsets)


@dataclass(frozen=True)
class _Round:
    """One round's ranking, refits, reasons and decision."""

    ranking: Any
    trials: dict[str, _Trial]
    reasons: dict[str, str]
    accepted: str | None
    family: tuple[str, ...] | None


@dataclass(frozen=True)
class _Rounds:
    """Where the rounds ended: the current model (cross-validated, localised), the
    names adopted, the rounds, the first round's ranking and refits, and the checks
    made after the rounds."""

    current: _Fitted
    named: tuple[str, ...]
    family: tuple[str, ...] | None
    steps: tuple[Step, ...]
    ranking: Any
    first_trials: dict[str, _Trial]
    checks: tuple[str, ...] = ()


def _rounds(wf: _Workflow, bl: _Baseline, pool: list[str], screen: float,
            top: int | None, max_effects: int) -> _Rounds:
    """Rank, refit, decide and adopt, round after round, until nothing is adopted,
    ``max_effects`` are, the pool is empty, or nothing significant is left."""
    cur, misfit, pool = bl.fit, bl.misfit, list(pool)
    steps: list[Step] = []
    named: list[str] = []
    family: tuple[str, ...] | None = None
    first: _Round | None = None
    while pool and len(named) < max_effects:
        if steps and cur.loc.n_significant == 0 and not misfit.large:
            break  # nothing significant left to explain: no candidate could pass
        rnd = _one_round(wf, cur, misfit, pool, screen, top)
        first = first or rnd
        if rnd.accepted is not None:
            cur = rnd.trials[rnd.accepted].fit
            misfit = wf.misfit(cur.prob, cur.spec.theta)
            named.append("|".join(rnd.family) if rnd.family else rnd.accepted)
            family = family or rnd.family
            for m in (rnd.family or (rnd.accepted,)):
                if m in pool:
                    pool.remove(m)
        idents = {c: t.ident for c, t in rnd.trials.items() if t.ident is not None}
        steps.append(Step(cur.spec, cur.loc, rnd.ranking, rnd.accepted, rnd.family,
                          rnd.reasons, idents, misfit))
        if rnd.accepted is None:
            break
    return _Rounds(cur, tuple(named), family, tuple(steps),
                   first.ranking if first else None, first.trials if first else {})


def _one_round(wf: _Workflow, cur: _Fitted, misfit: Misfit, pool: list[str],
               screen: float, top: int | None) -> _Round:
    """One round: rank the pool against the current model, refit what the screen
    passes, compare parameter-free effects with their family, test what passed against
    the recalibrated model, and decide."""
    # a misfit well above the noise that refitting the model's constants does not
    # remove: an effect the baseline absorbed may leave no score, so every
    # candidate is refitted; one the constants remove is theirs, not an effect's
    refit_all = misfit.large
    if refit_all:
        riv = wf.rival_of(cur.spec)
        refit_all = riv is None or wf.misfit(riv.prob, riv.spec.theta).large
    ranking = wf.rank(cur.spec, cur.prob, pool)
    trials, reasons = _screened_trials(wf, cur, ranking, screen, top, refit_all)
    _family_trials(wf, cur, ranking, pool, trials, reasons)
    _against_calibration(wf, cur, trials, reasons)
    _calibrated_trials(wf, cur, ranking, trials, reasons)
    passing = sorted([t for t in trials.values() if t.ok], key=lambda t: -t.improve)
    accepted, fam = _decide([(t.cid, t.error) for t in passing], cur.cv.error, wf.margin,
                            {t.cid: t.error for t in trials.values()})
    if passing and accepted is None:
        best = passing[0].cid
        beat = min((t for t in trials.values() if t.cid != best
                    and t.cid in (_family_of(best) or ())),
                   key=lambda t: t.error, default=None)
        reasons[best] += (
            f"; NOT adopted: a parameter-free effect must beat its family's "
            f"parametrised member, and {beat.cid if beat else 'none'} explains more "
            f"(held-out error {beat.error if beat else float('nan'):.3f})")
    return _Round(ranking, trials, reasons, accepted, fam)


def _ranked(ranking: Any, cid: str) -> Any:
    """Candidate ``cid``'s row of the ranking table."""
    return ranking.loc[ranking["candidate"] == cid].iloc[0]


def _screened_trials(wf: _Workflow, cur: _Fitted, ranking: Any, screen: float,
                     top: int | None, refit_all: bool
                     ) -> tuple[dict[str, _Trial], dict[str, str]]:
    """Refit every candidate whose score-test chi-square reaches ``screen`` (the
    ``top`` best of them), or every candidate with ``refit_all``; the reason for each
    candidate, refitted or screened out."""
    order = list(ranking["candidate"])
    passed = [c for c in order if float(_ranked(ranking, c)["score"]) > 0
              and float(_ranked(ranking, c)["chi2_gain"]) >= screen]
    if top is not None:
        passed = passed[:int(top)]
    reasons: dict[str, str] = {}
    trials: dict[str, _Trial] = {}
    for cid in order:
        row = _ranked(ranking, cid)
        if cid not in passed and not refit_all:
            reasons[cid] = (f"signature does not match the residuals (score-test "
                            f"chi-square {float(row['chi2_gain']):.1f} < {screen:g})")
            continue
        t = wf.trial(cur, cid, float(row["step"]))
        trials[cid] = t
        reasons[cid] = t.reason if cid in passed else (
            t.reason + f" (refitted despite the screen, chi-square "
            f"{float(row['chi2_gain']):.1f}: the misfit is well above the noise, "
            f"with the model's constants refitted too)")
    return trials, reasons


def _family_trials(wf: _Workflow, cur: _Fitted, ranking: Any, pool: list[str],
                   trials: dict[str, _Trial], reasons: dict[str, str]) -> None:
    """A parameter-free effect that passed is compared with its family's parametrised
    members: refit those not refitted yet (``trials`` and ``reasons`` updated)."""
    for t in list(trials.values()):
        fam = _family_of(t.cid)
        if not (t.ok and fam and not CANDIDATES[t.cid].free):
            continue
        for m in fam:
            if m != t.cid and m in pool and m not in trials and CANDIDATES[m].free:
                tm = wf.trial(cur, m, float(_ranked(ranking, m)["step"]))
                trials[m] = tm
                reasons[m] = tm.reason + f" (refitted to compare with {t.cid})"


def _against_calibration(wf: _Workflow, cur: _Fitted, trials: dict[str, _Trial],
                         reasons: dict[str, str]) -> None:
    """The rival of every effect: the model's literature constants refitted; a
    candidate that passed stays passed only if it still gains the margin beyond them
    (``trials`` and ``reasons`` updated).

    A candidate that passes both ways is adopted in the form that predicts better held
    out: nested in the rival (the effect with the constants refitted) where that beats
    it nested in the current model. An error in the constants that the effect's
    parameters took up otherwise stays in the model: on the tier's coulomb_friction-08
    (polytropic exponents 2 % off) the force nested in the current model was fitted at
    21.2 N for a true 12.5 N and the held-out gap fell only to 0.56 of the baseline's,
    while the misfit with the constants refitted was at the noise."""
    passing = sorted([t for t in trials.values() if t.ok and not t.calibrated],
                     key=lambda t: -t.improve)
    riv = wf.rival_of(cur.spec) if passing else None
    if riv is None:
        return
    for t in passing:
        ok, why, both = wf.beyond_calibration(t, riv)
        reasons[t.cid] += ("; beyond the model's constants: " if ok else
                           "; NOT beyond the model's constants: ") + why
        if ok and both is not None and both.cv.error < t.error:
            reasons[t.cid] += (f"; adopted with the model's constants refitted (held-out "
                               f"error {both.cv.error:.3f} < {t.error:.3f} nested in the "
                               f"current model)")
            trials[t.cid] = replace(t, fit=wf.localised(both), calibrated=True,
                                    beyond=True,
                                    improve=(cur.cv.error - both.cv.error) / cur.cv.error)
        else:
            trials[t.cid] = replace(t, ok=t.ok and ok, beyond=ok)


def _calibrated_trials(wf: _Workflow, cur: _Fitted, ranking: Any,
                       trials: dict[str, _Trial], reasons: dict[str, str]) -> None:
    """Every refitted candidate that failed nested in the current model is refitted
    nested in the model with its constants refitted (the rival), and judged against
    the rival by the same tests (``trials`` and ``reasons`` updated).

    An error in the model's literature constants can hide an effect as well as fake
    one: with the polytropic exponents 2 % off, the power-law friction of the current
    model takes up a Coulomb force (fric_alpha 1.15 -> 0.75) and adding the force to it
    gains nothing, while with the exponents refitted the force is recovered (7.2 of
    7.3 N) and the cost falls by a tenth. Candidates that passed nested in the current
    model are not refitted again: ``beyond_calibration`` already nested them in the
    rival."""
    failed = [cid for cid, t in trials.items()
              if not t.ok and t.beyond is None and t.fit.prob is not None]
    riv = wf.rival_of(cur.spec) if failed else None
    if riv is None:
        return
    for cid in failed:
        t = wf.trial(riv, cid, float(_ranked(ranking, cid)["step"]))
        reasons[cid] += "; nested in the model with its constants refitted: " + t.reason
        if t.ok:
            trials[cid] = replace(t, calibrated=True)


def _check_two_effects(wf: _Workflow, bl: _Baseline, rounds: _Rounds) -> _Rounds:
    """A final model with two effects (not a family) against each effect alone: the
    second alone may explain all of it, and then it alone is kept.

    The first effect alone is its round-1 refit. The second alone is refitted from the
    final model with the first taken out (and from its round-1 refit, if it had one):
    its round-1 verdict is not enough, since a refit that failed there (stopped short
    of its optimum, or mimicked while the first effect was missing) may explain
    everything once fitted well."""
    named = rounds.named
    if len(named) != 2 or rounds.family is not None:
        return rounds
    first = rounds.first_trials.get(named[0])
    second = _second_alone(wf, rounds.current, named, rounds.first_trials.get(named[1]))
    singles = [(named[0], first.fit)] if first is not None and first.ok else []
    if second is not None and second.cv is not None:
        singles.append((named[1], second))
    if not singles:
        return replace(rounds, checks=("neither effect could be fitted alone: both kept",))
    cid, alone = min(singles, key=lambda t: t[1].cv.error)
    cv, margin = rounds.current.cv, wf.margin
    gain = (alone.cv.error - cv.error) / alone.cv.error
    head = (f"{' + '.join(named)} (held-out error {cv.error:.3f}) against {cid} "
            f"alone ({alone.cv.error:.3f}): {gain:+.1%}")
    if gain < margin:
        if alone.loc is None:
            alone = replace(alone, loc=localise(alone.prob, alone.spec.theta,
                                                n_boot=wf.n_boot, seed=wf.seed))
        return replace(rounds, current=alone, named=(cid,),
                       checks=(f"{head} < {margin:.0%}, so {cid} alone is kept",))
    return replace(rounds, checks=(f"{head} ≥ {margin:.0%}, both kept",))


def _second_alone(wf: _Workflow, final: _Fitted, named: tuple[str, ...],
                  trial: _Trial | None) -> _Fitted | None:
    """The model with ``named[1]`` and without ``named[0]``, refitted (from the final
    model's values, and from the round-1 refit of ``named[1]`` if there was one) and
    cross-validated; None if the refit fails."""
    gone = CANDIDATES[named[0]]
    keep = [j for j, n in enumerate(final.spec.free) if n not in gone.free]
    free = tuple(final.spec.free[j] for j in keep)
    rig = final.spec.rig.replace(**{n: getattr(wf.base, n) for n in gone.switch})
    effects = tuple(e for e in final.spec.effects if e != named[0])
    spec = ModelSpec(rig, free, final.spec.theta[keep], effects)
    starts = ([trial.spec.theta] if trial is not None and trial.spec.free == free else [])
    wf.log(f"refitting {named[1]} alone (the final model without {named[0]})")
    try:
        fit = wf.refit(spec, max_nfev=2 * wf.max_nfev, extra_starts=starts)
        return replace(fit, cv=wf.cross_validate(fit.spec))
    except FloatingPointError:
        return None


@dataclass(frozen=True)
class _MisfitVerdict:
    """The final model's misfit, and where it is well above the noise, the misfit with
    the model's constants refitted and their values."""

    misfit: Misfit
    calibrated: Misfit | None = None
    calibration: dict[str, float] = field(default_factory=dict)


def _final_misfit(wf: _Workflow, final: _Fitted) -> _MisfitVerdict:
    """The final misfit; when it is well above the noise, does refitting the model's
    constants remove it? (The nuisances reported are the final fit's.)"""
    misfit = wf.misfit(final.prob, final.spec.theta)
    if not misfit.large:
        return _MisfitVerdict(misfit)
    if all(n in final.spec.free for n in CALIBRATION):  # it refitted them: no rival
        return _MisfitVerdict(misfit, misfit, {n: float(final.spec.theta[
            final.spec.free.index(n)]) for n in CALIBRATION})
    try:
        riv = wf.cached_rival(final.spec)
        if riv is None:
            wf.log("refitting the model's constants of the final model")
            riv = wf.recalibrated(final.spec, cross_validate=False)
        cal = wf.misfit(riv.prob, riv.spec.theta)
        calibration = {n: float(riv.spec.theta[riv.spec.free.index(n)]) for n in CALIBRATION}
    except FloatingPointError:
        cal, calibration = None, {}
    misfit = wf.misfit(final.prob, final.spec.theta)  # the nuisances at the final fit
    return _MisfitVerdict(misfit, cal, calibration)


def _unexplained(loc: Localisation, verdict: _MisfitVerdict) -> tuple[str, ...]:
    """Remaining structure nobody explains, and a misfit well above the noise."""
    where = tuple(loc.where(5)) if loc.n_significant else ()
    if not verdict.misfit.large:
        return where
    cal = verdict.calibrated
    tail = ("" if cal is None else
            f"; with the model's constants refitted: {cal.describe()}"
            + ("" if cal.large else " (a calibration error, not a library effect)"))
    return (f"misfit well above the noise (> {MISFIT_RATIO:g}×): "
            f"{verdict.misfit.describe()}{tail}", *where)


def _gap(cv: CVResult) -> float:
    """Held-out excess error: mean over (run, channel) of the MSE above the noise."""
    return float(np.mean([max(v - 1.0, 0.0) for v in cv.channel_mse.values()]))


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

