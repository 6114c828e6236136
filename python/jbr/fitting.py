"""Output-error least-squares fitting of model parameters to measured runs (thesis 3.6.2,
5.1): the four empirical parameters by default, any Params field or observation nuisance
on request. All runs are fitted jointly with one parameter vector; the problem, the
optimiser and the covariance are the estimation core's (``jbr._estimation``)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ._blas import one_blas_thread
from ._estimation import (
    DEFAULT_FREE,
    Problem,
    optimise,
    random_starts,
    staged,
    uncertainty,
)
from ._util import progress_bar
from .observe import Observation, observe
from .params import FIELDS, Params
from .simulate import simulate_batch

__all__ = ["fit", "FitResult"]


@dataclass(frozen=True, repr=False)
class FitResult:
    """A fitted model: parameters, uncertainties, errors before and after.

    ``params`` is the rig with the fitted values; ``values``/``stderr`` map each free
    name to its estimate and standard error (sandwich with each run/channel's residual
    autocorrelation, and for positions rounded to a pixel grid the rounding error's
    covariance, :func:`_hac_cov`); ``corr`` is their correlation matrix;
    ``rmse_before``/``rmse_after`` are per (run, channel) in SI units. With
    ``per_run`` nuisances, ``free`` names them ``time_offset[i]`` (run i) and
    ``run_observations`` holds each run's observation (``observation`` the shared part).
    ``bounds`` holds the range each free name was searched in; :attr:`at_bound` names
    the estimates that ended on an end of it.
    """

    params: Params
    observation: Observation
    free: tuple[str, ...]
    values: dict[str, float]
    stderr: dict[str, float]
    corr: np.ndarray
    cost: float
    rmse_before: dict[tuple[int, str], float]
    rmse_after: dict[tuple[int, str], float]
    n_simulations: int
    n_starts: int
    success: bool
    message: str
    measurements: tuple = field(default=())
    base: Params = field(default_factory=Params)
    start_costs: tuple[float, ...] = ()
    run_observations: tuple[Observation, ...] = ()
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)

    #: an estimate within this fraction of its range from an end counts as on it
    BOUND_TOL: ClassVar[float] = 1e-6

    def bound_of(self, name: str) -> str | None:
        """``"lower"`` or ``"upper"`` when the estimate of ``name`` ended on that end of
        its search range, else None."""
        if name not in self.bounds:
            return None
        lo, hi = self.bounds[name]
        tol = self.BOUND_TOL * (hi - lo)
        v = self.values[name]
        return "lower" if v <= lo + tol else "upper" if v >= hi - tol else None

    @property
    def at_bound(self) -> tuple[str, ...]:
        """Free names whose estimate ended on a bound. The data pull such a parameter
        beyond its range, most often because the model lacks something and the fit
        bends what it may move to make up for it (jbr.diagnose looks for what), or
        because a bound is too tight; its standard error assumes an interior optimum
        and does not hold there."""
        return tuple(n for n in self.free if self.bound_of(n) is not None)

    def _bound_note(self) -> str:
        ends = []
        for n in self.at_bound:
            side = self.bound_of(n)
            lo, hi = self.bounds[n]
            ends.append(f"{n} ({side} {hi if side == 'upper' else lo:.5g})")
        names = ", ".join(ends)
        return (f"on a bound: {names}: the data pull them beyond their range (a missing "
                "effect, see jbr.diagnose, or a bound set too tight); their standard "
                "errors do not hold there")

    def __repr__(self) -> str:
        lines = [f"FitResult({'converged' if self.success else 'NOT converged'}: "
                 f"{self.message}; {len(self.measurements)} runs, {self.n_starts} starts, "
                 f"{self.n_simulations} simulations)",
                 f"  {'parameter':16s} {'start':>12s} {'fitted':>12s} {'std err':>12s}"]
        for n in self.free:
            start = (getattr(self.base, n) if n in FIELDS else 0.0)
            side = self.bound_of(n)
            mark = f"  at {side} bound" if side else ""
            lines.append(f"  {n:16s} {start:12.5g} {self.values[n]:12.5g} "
                         f"{self.stderr[n]:12.3g}{mark}")
        if self.at_bound:
            lines.append(f"  {self._bound_note()}")
        lines.append("  RMSE per run and channel (before -> after):")
        for (i, c), b in self.rmse_before.items():
            a = self.rmse_after[(i, c)]
            unit, f = ("mm", 1e3) if c == "z" else ("kPa", 1e-3)
            name = getattr(self.measurements[i], "name", "") or f"run {i}"
            lines.append(f"    {name:14s} {c:8s} {b * f:9.3f} -> {a * f:9.3f} {unit}")
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        from ._repr_html import table

        rows = [(n, getattr(self.base, n) if n in FIELDS else 0.0, self.values[n],
                 self.stderr[n]) for n in self.free]
        rmse = []
        for (i, c), b in self.rmse_before.items():
            unit, f = ("mm", 1e3) if c == "z" else ("kPa", 1e-3)
            name = getattr(self.measurements[i], "name", "") or f"run {i}"
            rmse.append((f"{name} {c} ({unit})", b * f, self.rmse_after[(i, c)] * f))
        state = "converged" if self.success else "NOT converged"
        bound = f"; {self._bound_note()}" if self.at_bound else ""
        return (table(f"FitResult: {state}", rows,
                      header=("parameter", "start", "fitted", "std err"),
                      note=f"{len(self.measurements)} runs, {self.n_starts} starts, "
                           f"{self.n_simulations} simulations; {self.message}{bound}")
                + table("RMSE per run and channel", rmse,
                        header=("run, channel", "before", "after")))

    def table(self):
        """Fitted values, standard errors and relative errors as a DataFrame."""
        import pandas as pd

        return pd.DataFrame({"fitted": self.values, "stderr": self.stderr,
                             "rel_stderr": {n: self.stderr[n] / abs(self.values[n])
                                            if self.values[n] else np.inf for n in self.free},
                             "at_bound": {n: self.bound_of(n) or "" for n in self.free}})

    def rmse_table(self):
        import pandas as pd

        rows = [{"run": i, "name": getattr(self.measurements[i], "name", "") or f"run {i}",
                 "channel": c, "before": b, "after": self.rmse_after[(i, c)]}
                for (i, c), b in self.rmse_before.items()]
        return pd.DataFrame(rows)

    def plot(self, runs: Sequence[int] | None = None) -> Any:
        """Measured, initial and fitted traces per run (z and both pressures), each run
        observed with its own fitted observation (per-run camera offsets included)."""
        from .plot import fit_overlay

        ms = self.measurements
        idx = list(range(len(ms))) if runs is None else list(runs)
        starts = [self.base.replace(**ms[i].operating_point) for i in idx]
        fitted = [self.params.replace(**ms[i].operating_point) for i in idx]
        t_end = [float(ms[i].t[-1]) + 0.01 for i in idx]
        sims = simulate_batch(starts + fitted, t_end=t_end * 2, sample_dt=2e-4, throw=False)
        obs = getattr(self, "run_observations", None) or (self.observation,) * len(ms)
        pre = [observe(sims[k], ms[i].t, Observation()) if sims[k].success else None
               for k, i in enumerate(idx)]
        post = [observe(sims[len(idx) + k], ms[i].t, obs[i]) for k, i in enumerate(idx)]
        return fit_overlay([ms[i] for i in idx], pre, post, names=[f"run {i}" for i in idx])


@one_blas_thread
def fit(measurements: Any, *, free: Sequence[str] = DEFAULT_FREE, base: Params | None = None,
        bounds: Mapping[str, tuple[float, float]] | None = None,
        weights: Mapping[str, float] | None = None, observation: Observation | None = None,
        n_starts: int = 3, seed: int = 0, dt: float | None = None, threads: int | None = None,
        max_nfev: int = 60, starts: Iterable[Mapping[str, float]] | None = None,
        progress: bool | None = None, per_run: Sequence[str] = ()) -> FitResult:
    """Fit parameters of the model to measured runs by output-error least squares.

    Simulated z and, where measured, both pressures are compared with the
    measurements at their sample times, each channel divided by its noise level; all
    runs share one parameter vector. ``scipy.optimize.least_squares`` (trust-region
    reflective, physical bounds) is started from the base values and from
    ``n_starts − 1`` random points inside the bounds; the best result is kept.

    Parameters
    ----------
    measurements : Measurement or sequence of Measurement
        Runs, each with its operating point (p_feed, frequency, m_load, duty); t = 0 is
        the first UP command, the piston at rest at the bottom.
    free : sequence of str
        Names to fit: Params fields (default the four empirical parameters ``cf, lv,
        fric_beta, fric_alpha``) and/or observation nuisances ``lag, time_offset,
        p_offset``.
    base : Params, optional
        The rig: every other field, and the start values (default ``Params()``).
    bounds : mapping, optional
        ``name -> (low, high)``; defaults are physical ranges (:data:`DEFAULT_BOUNDS`).
    weights : mapping, optional
        Noise levels ``{"z": m, "p": Pa}`` (or per channel); default: estimated from each
        record (robust high-pass MAD).
    observation : Observation, optional
        Known instrument nuisances (e.g. ``Observation(lag=2e-3)``), fixed unless named
        in ``free`` or ``per_run``.
    n_starts, seed, starts
        Number of starts, the random seed of the extra starts, or explicit start points.
    dt, threads, max_nfev
        RK4 step (s; default that of the fit's 2e-4 s output grid, 2e-4:
        :func:`jbr.simulate.default_dt`), kernel threads, evaluations per start.
    per_run : sequence of str
        Observation nuisances fitted once per run (:data:`PER_RUN_FIELDS`): e.g.
        ``("time_offset",)`` when each run's video was synchronised on its own (a
        camera offset shared by all runs cannot absorb sub-frame offsets that differ
        between runs, and the physics parameters then absorb them instead). Started
        from ``observation``'s value; results are named ``time_offset[i]``.

    Returns
    -------
    FitResult
    """
    base = Params() if base is None else base
    prob = Problem(measurements, free, base, bounds, weights, observation, dt, threads,
                   per_run=per_run)
    if int(n_starts) != n_starts or n_starts < 1:
        raise ValueError(f"n_starts={n_starts!r}: must be a positive integer")
    x0 = np.array([prob.value0(n) for n in prob.free])
    x0 = np.clip(x0, prob.lo, prob.hi)
    start_list = [x0]
    if starts is not None:
        start_list = [np.array([float(s.get(n, prob.value0(n))) for n in prob.free])
                      for s in starts]
    else:
        start_list += random_starts(prob, int(n_starts) - 1, np.random.default_rng(seed))

    def make(runs: list) -> Problem:
        return Problem(runs, free, base, bounds, weights, observation, dt, threads,
                       per_run=per_run)

    continued = []
    bar = progress_bar(len(start_list), "jbr fit: starts", "start", progress,
                       long=len(start_list) > 1)
    try:
        for s0 in start_list:
            xs, n = staged(make, prob.ms, [s0], max_nfev)
            continued += xs
            prob.n_sims += n
            bar.update(1)
    finally:
        bar.close()
    best = optimise(prob, continued, max_nfev)
    theta, cost, ok, msg, costs = (best.x, best.cost, best.success, best.message,
                                   best.start_costs)
    se, corr = uncertainty(prob, theta)
    rig, obs = prob.split(theta)
    before = prob.rmse(x0)
    after = prob.rmse(theta)
    return FitResult(
        params=rig, observation=obs, free=prob.free,
        values={n: float(v) for n, v in zip(prob.free, theta)},
        stderr={n: float(v) for n, v in zip(prob.free, se)}, corr=corr,
        cost=cost, rmse_before=before, rmse_after=after,
        n_simulations=prob.n_sims, n_starts=len(start_list), success=ok,
        message=msg, measurements=tuple(prob.ms), base=base,
        start_costs=tuple(costs), run_observations=prob.observations(theta),
        bounds={n: (float(a), float(b)) for n, a, b in zip(prob.free, prob.lo, prob.hi)})
