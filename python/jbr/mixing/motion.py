"""Mixing against piston motion: the acceleration above which the bed is well mixed.

The thesis (5.2.3, abstract) correlates the vertical CV of the time-averaged frame
with the piston's acceleration and finds good mixing for a_mix = min(a_up, a_down)
>= 55 m/s². :func:`threshold` estimates that acceleration from trials, two ways:

``method="segmented"`` (default)
    Continuous two-segment ("hinge") regression of CV on a::

        CV = level + slope_below * min(a - a*, 0) [+ slope_above * max(a - a*, 0)]

    fitted by least squares; the breakpoint a* (the threshold) by profiling the sum of
    squares over a grid, then refining it with a bounded scalar search. With
    ``flat_above=True`` (default) CV is constant above a* (mixing stops improving).
``method="logistic"``
    Each trial is classed well mixed when CV <= ``cv_good`` (or by ``good=``), and
    P(well mixed) = 1 / (1 + exp(-(a - a50) / scale)) is fitted by maximum likelihood;
    the threshold is a50. A weak ridge penalty on 1/scale keeps the fit finite when the
    two classes are perfectly separated (the threshold then falls between them).

The interval is a percentile bootstrap over trials (pairs resampled with replacement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._util import as_1d

__all__ = ["threshold", "ThresholdResult"]

_GRID = 256  # breakpoint candidates per fit


@dataclass(frozen=True, eq=False)
class ThresholdResult:
    """An estimated mixing threshold and its bootstrap interval.

    Attributes
    ----------
    method : str
        ``"segmented"`` or ``"logistic"``.
    a_threshold : float
        The acceleration above which mixing is good, m/s² (NaN if the fit says mixing
        does not improve with acceleration).
    ci : (float, float)
        Percentile bootstrap interval of ``a_threshold``, m/s² (NaN without bootstrap).
    ci_level : float
        Its coverage, e.g. 0.95.
    params : dict
        segmented: ``level``, ``slope_below``, ``slope_above`` (CV per m/s²), ``sse``,
        ``r2``; logistic: ``a50`` and ``scale`` (m/s²).
    a, cv : ndarray
        The data (m/s², dimensionless).
    good : ndarray of bool or None
        The well-mixed classification (logistic only).
    cv_good : float or None
        CV at or below which a trial counted as well mixed.
    boot : ndarray
        The bootstrap estimates that succeeded (m/s²).
    n_boot : int
        Bootstrap resamples requested.
    x_name : str
        What ``a`` is (for labels), e.g. ``"a_mix"``.
    """

    method: str
    a_threshold: float
    ci: tuple[float, float]
    ci_level: float
    params: dict[str, float]
    a: np.ndarray
    cv: np.ndarray
    good: np.ndarray | None
    cv_good: float | None
    boot: np.ndarray = field(repr=False)
    n_boot: int = 0
    x_name: str = "a_mix"
    flat_above: bool = True

    def __repr__(self) -> str:
        lo, hi = self.ci
        pct = f"{100 * self.ci_level:g}%"
        return (f"ThresholdResult({self.method}: {self.x_name}* = {self.a_threshold:.4g} "
                f"m/s² [{pct} CI {lo:.4g}, {hi:.4g}; {self.boot.size}/{self.n_boot} "
                f"resamples], n={self.a.size})")

    def predict(self, a: Any) -> np.ndarray:
        """Fitted CV (segmented) or P(well mixed) (logistic) at accelerations ``a``."""
        x = np.asarray(a, dtype=np.float64)
        p = self.params
        if self.method == "segmented":
            d = x - self.a_threshold
            return p["level"] + p["slope_below"] * np.minimum(d, 0.0) + \
                p["slope_above"] * np.maximum(d, 0.0)
        if not math.isfinite(p["a50"]):
            return np.full_like(x, np.nan)
        return 1.0 / (1.0 + np.exp(-(x - p["a50"]) / p["scale"]))

    def to_pandas(self) -> Any:
        """The trials as a ``pandas.DataFrame`` with the fitted values.

        Columns: ``a`` (m/s²), ``cv``, ``fitted`` (CV or P(well mixed)) and, for the
        logistic method, ``good``. The estimate and interval are in ``.attrs``.
        """
        import pandas as pd

        df = pd.DataFrame({"a": self.a, "cv": self.cv, "fitted": self.predict(self.a)})
        if self.good is not None:
            df["good"] = self.good
        df.attrs.update(method=self.method, a_threshold=self.a_threshold,
                        ci_low=self.ci[0], ci_high=self.ci[1], ci_level=self.ci_level,
                        x_name=self.x_name, units="m/s^2", **self.params)
        return df

    def plot(self, ax: Any = None) -> Any:
        """CV against acceleration with the fit and the threshold; returns the Figure."""
        from .plot import plot_threshold

        return plot_threshold(self, ax=ax)


def _candidates(a_sorted_unique: np.ndarray, min_side: int, k: int) -> np.ndarray:
    lo, hi = a_sorted_unique[min_side - 1], a_sorted_unique[-min_side]
    return np.linspace(lo, hi, k)


def _hinge_sse(a: np.ndarray, y: np.ndarray, bp: np.ndarray, flat_above: bool
               ) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares hinge fits for each breakpoint. a, y: (B, n); bp: (B, K).

    Returns sse (B, K) and coefficients (B, K, p): level, slope_below[, slope_above].
    """
    d = a[:, None, :] - bp[:, :, None]
    cols = [np.ones_like(d), np.minimum(d, 0.0)]
    if not flat_above:
        cols.append(np.maximum(d, 0.0))
    x = np.stack(cols, axis=-1)  # (B, K, n, p)
    xtx = np.einsum("bkni,bknj->bkij", x, x)
    xty = np.einsum("bkni,bn->bki", x, y)
    try:
        theta = np.linalg.solve(xtx, xty[..., None])[..., 0]
    except np.linalg.LinAlgError:
        theta = (np.linalg.pinv(xtx) @ xty[..., None])[..., 0]
    res = y[:, None, :] - np.einsum("bkni,bki->bkn", x, theta)
    return np.einsum("bkn,bkn->bk", res, res), theta


def _segmented(a: np.ndarray, y: np.ndarray, min_side: int, flat_above: bool,
               refine: bool) -> tuple[float, np.ndarray, float]:
    from scipy.optimize import minimize_scalar

    u = np.unique(a)
    bp = _candidates(u, min_side, _GRID)
    sse, theta = _hinge_sse(a[None], y[None], bp[None], flat_above)
    k = int(np.argmin(sse[0]))
    best, th, s = float(bp[k]), theta[0, k], float(sse[0, k])
    if refine and bp.size > 1:
        step = bp[1] - bp[0]
        lo, hi = max(bp[0], best - step), min(bp[-1], best + step)
        if hi > lo:
            f = lambda b: float(_hinge_sse(a[None], y[None], np.array([[b]]),  # noqa: E731
                                           flat_above)[0][0, 0])
            r = minimize_scalar(f, bounds=(lo, hi), method="bounded",
                                options={"xatol": 1e-6 * max(1.0, abs(best))})
            if r.fun < s:
                best = float(r.x)
                s2, th2 = _hinge_sse(a[None], y[None], np.array([[best]]), flat_above)
                s, th = float(s2[0, 0]), th2[0, 0]
    return best, th, s


def _logistic_newton(z: np.ndarray, y: np.ndarray, ridge: float,
                     iters: int = 200) -> np.ndarray:
    """Penalised ML logistic fits, one per row: z, y (B, n) -> beta (B, 2).

    Minimises sum(softplus(eta) - y * eta) + ridge / 2 * b1**2, eta = b0 + b1 * z, by
    Newton's method with backtracking (the objective is convex), all rows at once.
    """
    b = np.zeros((z.shape[0], 2))
    b[:, 1] = 1.0

    def objective(beta: np.ndarray, sel: Any = slice(None)) -> np.ndarray:
        eta = beta[:, :1] + beta[:, 1:] * z[sel]
        return ((np.logaddexp(0.0, eta) - y[sel] * eta).sum(axis=1)
                + 0.5 * ridge * beta[:, 1] ** 2)

    f = objective(b)
    active = np.ones(z.shape[0], bool)
    for _ in range(iters):
        eta = b[:, :1] + b[:, 1:] * z
        p = 0.5 * (1.0 + np.tanh(0.5 * eta))  # sigmoid without overflow
        r = p - y
        g = np.stack([r.sum(1), (r * z).sum(1) + ridge * b[:, 1]], axis=1)
        w = p * (1.0 - p)
        h00 = w.sum(1) + 1e-12
        h01 = (w * z).sum(1)
        h11 = (w * z * z).sum(1) + ridge
        det = h00 * h11 - h01 * h01
        step = -np.stack([h11 * g[:, 0] - h01 * g[:, 1],
                          h00 * g[:, 1] - h01 * g[:, 0]], axis=1) / det[:, None]
        slope = (g * step).sum(1)
        t = np.ones(z.shape[0])
        new = b + step
        fn = objective(new)
        for _ in range(60):  # backtracking (Armijo), only where needed
            bad = active & ~(fn <= f + 1e-4 * t * slope)
            if not bad.any():
                break
            t[bad] *= 0.5
            new[bad] = b[bad] + t[bad, None] * step[bad]
            fn[bad] = objective(new[bad], bad)
        done = np.abs(f - fn) <= 1e-13 * (1.0 + np.abs(f))
        b = np.where(active[:, None], new, b)
        f = np.where(active, fn, f)
        active &= ~done
        if not active.any():
            break
    return b


def _logistic(a: np.ndarray, good: np.ndarray, ridge: float) -> tuple[np.ndarray, np.ndarray]:
    """Penalised ML logistic fit of each row of a, good (B, n).

    Returns a50 and scale (B,) in the units of a; NaN where P(good) does not increase.
    """
    mu = a.mean(axis=1, keepdims=True)
    sd = a.std(axis=1, keepdims=True)
    sd = np.where(sd > 0, sd, 1.0)
    beta = _logistic_newton((a - mu) / sd, good.astype(np.float64), ridge)
    b0, b1 = beta[:, 0], beta[:, 1]
    ok = b1 > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        a50 = np.where(ok, mu[:, 0] - sd[:, 0] * b0 / b1, np.nan)
        scale = np.where(ok, sd[:, 0] / b1, np.nan)
    return a50, scale


def threshold(
    cv_values: Any,
    a_mix_values: Any,
    *,
    method: str = "segmented",
    cv_good: float | None = None,
    good: Any = None,
    flat_above: bool = True,
    n_boot: int = 1000,
    ci: float = 0.95,
    seed: int | np.random.Generator | None = 0,
    min_side: int = 3,
    ridge: float = 1e-3,
    x_name: str = "a_mix",
) -> ThresholdResult:
    """Estimate the acceleration above which mixing is good (thesis 5.2.3).

    Parameters
    ----------
    cv_values : array_like, shape (n,)
        CV of each trial (e.g. ``MixingResult.cv_vertical``), dimensionless.
    a_mix_values : array_like, shape (n,)
        The acceleration of each trial, m/s² (a_mix = min(a_up, a_down), or another
        motion measure; set ``x_name`` for labels).
    method : {"segmented", "logistic"}
        Hinge regression of CV on a, or a logistic fit of the well-mixed class.
    cv_good : float, optional
        Logistic: a trial is well mixed when CV <= cv_good.
    good : array_like of bool, shape (n,), optional
        Logistic: the classification itself, instead of ``cv_good``.
    flat_above : bool
        Segmented: CV constant above the threshold (else a second slope is fitted).
    n_boot : int
        Bootstrap resamples for the interval (0: no interval).
    ci : float
        Interval coverage, in (0, 1).
    seed : int, numpy.random.Generator or None
        Bootstrap randomness (default 0: reproducible).
    min_side : int
        Segmented: least number of distinct accelerations on each side of a*.
    ridge : float
        Logistic: penalty on the standardised slope (keeps separated data finite).
    x_name : str
        Name of the acceleration for labels.

    Returns
    -------
    ThresholdResult

    Notes
    -----
    The point estimate of the segmented fit is refined to 1e-6 relative; each
    bootstrap refit takes the best of 128 candidate breakpoints spread over its
    admissible range (a resolution well inside the interval). Percentile intervals
    under-cover a little in small samples: with 40 trials, noise 0.03 in CV and a
    slope of 0.01 per m/s², 92 of 100 nominal 95 % intervals held the planted 55 m/s².
    """
    cv = as_1d(cv_values, "cv_values", finite=True)
    a = as_1d(a_mix_values, "a_mix_values", finite=True)
    if cv.size != a.size:
        raise ValueError(f"cv_values has {cv.size} values and a_mix_values {a.size}; "
                         "allowed: one CV per acceleration")
    if method not in ("segmented", "logistic"):
        raise ValueError(f"method={method!r}; allowed: 'segmented' or 'logistic'")
    if isinstance(n_boot, bool) or not isinstance(n_boot, (int, np.integer)) or n_boot < 0:
        raise ValueError(f"n_boot={n_boot!r}; allowed: a non-negative integer")
    if not (isinstance(ci, (int, float)) and 0.0 < ci < 1.0):
        raise ValueError(f"ci={ci!r}; allowed: a coverage in (0, 1), e.g. 0.95")
    if isinstance(min_side, bool) or not isinstance(min_side, (int, np.integer)) or \
            min_side < 2:
        raise ValueError(f"min_side={min_side!r}; allowed: an integer >= 2")
    rng = np.random.default_rng(seed)
    n = a.size
    q = ((1.0 - ci) / 2.0, 1.0 - (1.0 - ci) / 2.0)

    if method == "segmented":
        if cv_good is not None or good is not None:
            raise ValueError("cv_good/good are for method='logistic'; the segmented fit "
                             "uses the CVs themselves")
        n_u = np.unique(a).size
        if n_u < 2 * min_side:
            raise ValueError(f"a_mix_values has {n_u} distinct values; allowed: at least "
                             f"{2 * min_side} (2 * min_side) for a segmented fit")
        best, th, sse = _segmented(a, cv, min_side, flat_above, refine=True)
        sst = float(np.sum((cv - cv.mean()) ** 2))
        params = {"level": float(th[0]), "slope_below": float(th[1]),
                  "slope_above": float(th[2]) if not flat_above else 0.0,
                  "sse": sse, "r2": 1.0 - sse / sst if sst > 0 else float("nan")}
        boot = _boot_segmented(a, cv, min_side, flat_above, n_boot, rng)
        a_thr, cls, cvg = best, None, None
    else:
        if (cv_good is None) == (good is None):
            raise ValueError("method='logistic' needs exactly one of cv_good= (CV at or "
                             "below which a trial is well mixed) or good= (bool per trial)")
        if good is not None:
            cls = np.asarray(good)
            if cls.shape != (n,) or cls.dtype != np.bool_:
                raise ValueError(f"good has shape {cls.shape} and dtype {cls.dtype}; "
                                 f"allowed: {n} booleans, one per trial")
            cvg = None
        else:
            if not (isinstance(cv_good, (int, float)) and math.isfinite(cv_good)):
                raise ValueError(f"cv_good={cv_good!r}; allowed: a finite CV")
            cls, cvg = cv <= cv_good, float(cv_good)
        n_good = int(cls.sum())
        if n_good in (0, n):
            which = "well mixed" if n_good == n else "poorly mixed"
            raise ValueError(f"all {n} trials are {which} (cv_good={cv_good!r}); allowed: "
                             "a classification with both classes")
        if not (isinstance(ridge, (int, float)) and ridge > 0):
            raise ValueError(f"ridge={ridge!r}; allowed: a positive penalty")
        a50_, scale_ = _logistic(a[None], cls[None], float(ridge))
        a50, scale = float(a50_[0]), float(scale_[0])
        params = {"a50": a50, "scale": scale}
        boot = _boot_logistic(a, cls, float(ridge), n_boot, rng)
        a_thr = a50
    ci_v = (tuple(float(v) for v in np.quantile(boot, q)) if boot.size
            else (float("nan"), float("nan")))
    return ThresholdResult(method=method, a_threshold=float(a_thr), ci=ci_v,  # type: ignore[arg-type]
                           ci_level=float(ci), params=params, a=a, cv=cv, good=cls,
                           cv_good=cvg, boot=boot, n_boot=int(n_boot), x_name=str(x_name),
                           flat_above=bool(flat_above))


def _boot_segmented(a: np.ndarray, y: np.ndarray, min_side: int, flat_above: bool,
                    n_boot: int, rng: np.random.Generator) -> np.ndarray:
    n = a.size
    out: list[np.ndarray] = []
    k = 128  # grid per resample: resolution (range)/127, well inside the interval
    chunk = max(1, 200_000 // (k * n))
    done = 0
    while done < n_boot:
        m = min(chunk, n_boot - done)
        idx = rng.integers(0, n, size=(m, n))
        ab, yb = a[idx], y[idx]
        srt = np.sort(ab, axis=1)
        # distinct values per resample, to place the candidate range
        keep, bps = [], []
        for i in range(m):
            u = np.unique(srt[i])
            if u.size >= 2 * min_side:
                keep.append(i)
                bps.append(_candidates(u, min_side, k))
        done += m
        if not keep:
            continue
        sel = np.asarray(keep)
        bp = np.stack(bps)
        sse, _ = _hinge_sse(ab[sel], yb[sel], bp, flat_above)
        out.append(bp[np.arange(sel.size), np.argmin(sse, axis=1)])
    return np.concatenate(out) if out else np.empty(0)


def _boot_logistic(a: np.ndarray, good: np.ndarray, ridge: float, n_boot: int,
                   rng: np.random.Generator) -> np.ndarray:
    n = a.size
    out: list[np.ndarray] = []
    chunk = max(1, 200_000 // n)
    done = 0
    while done < n_boot:
        m = min(chunk, n_boot - done)
        idx = rng.integers(0, n, size=(m, n))
        g = good[idx]
        both = g.any(axis=1) & ~g.all(axis=1)  # resamples with both classes
        done += m
        if both.any():
            a50, _ = _logistic(a[idx[both]], g[both], ridge)
            out.append(a50[np.isfinite(a50)])
    return np.concatenate(out) if out else np.empty(0)
