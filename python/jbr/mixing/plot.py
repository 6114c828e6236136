"""Figures of the mixing analysis (thesis Figures 5-10 to 5-17).

Each function returns a matplotlib Figure (created with pyplot, so close it with
``plt.close(fig)`` when done). Accelerations are plotted in m/s², amplitudes in mm.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..metrics import A_MIX_GOOD

if TYPE_CHECKING:  # pragma: no cover
    from .analysis import MixingResult
    from .motion import ThresholdResult

__all__ = ["plot_frame", "plot_series", "plot_threshold", "plot_cv_motion"]


def _plt() -> Any:
    import matplotlib.pyplot as plt

    return plt


def plot_frame(result: MixingResult, *, cmap: str = "gray") -> Any:
    """The time-averaged frame with its row and column averages (Figures 5-10/5-11).

    Parameters
    ----------
    result : MixingResult
    cmap : str
        Colormap of the concentration image (0 black .. 1 white).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _plt()
    f = result.frame
    r, c = f.shape
    a = result.average
    fig = plt.figure(figsize=(8.0, 6.5), layout="constrained")
    gs = fig.add_gridspec(2, 2, width_ratios=(3, 1), height_ratios=(3, 1))
    ax_im = fig.add_subplot(gs[0, 0])
    ax_v = fig.add_subplot(gs[0, 1], sharey=ax_im)
    ax_l = fig.add_subplot(gs[1, 0], sharex=ax_im)
    im = ax_im.imshow(f, cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto",
                      interpolation="nearest")
    fig.colorbar(im, ax=ax_v, label="concentration (sand fraction)")
    t0, t1 = result.window_time
    ax_im.set_title(f"time-averaged frame, {t0:.3g}–{t1:.3g} s "
                    f"({result.window[1] - result.window[0]} frames); CV = {a.cv:.3g}")
    ax_im.set_ylabel(f"row (cells of {result.cell} px)")
    rows = f.mean(axis=1)
    cols = f.mean(axis=0)
    ax_v.plot(rows, np.arange(r), color="C0")
    ax_v.axvline(a.mean, color="0.5", ls="--", lw=0.8)
    ax_v.set_xlabel("row average")
    ax_v.set_title(f"vertical CV = {a.cv_vertical:.3g}")
    ax_v.tick_params(labelleft=False)
    ax_l.plot(np.arange(c), cols, color="C1")
    ax_l.axhline(a.mean, color="0.5", ls="--", lw=0.8)
    ax_l.set_xlabel(f"column (cells of {result.cell} px)")
    ax_l.set_ylabel("column average")
    ax_l.set_title(f"lateral CV = {a.cv_lateral:.3g}", fontsize="medium")
    return fig


def plot_series(result: MixingResult) -> Any:
    """Per-frame CVs against time and the tracked vessel offset.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _plt()
    s = result.series
    fig, (ax, ax_o) = plt.subplots(2, 1, sharex=True, figsize=(8.0, 5.5),
                                   layout="constrained", height_ratios=(2, 1))
    ax.plot(result.time, s.cv, label="CV (all cells)")
    ax.plot(result.time, s.cv_lateral, label="CV lateral")
    ax.plot(result.time, s.cv_vertical, label="CV vertical")
    t0, t1 = result.window_time
    ax.axvspan(t0, t1, color="0.9", zorder=0, label="time-average window")
    ax.set_ylabel("CV per frame")
    ax.legend(loc="best", fontsize="small")
    ax_o.plot(result.time, -result.offset, color="C3")
    ax_o.set_ylabel("vessel height (px, up)")
    ax_o.set_xlabel("time (s)")
    return fig


def plot_threshold(result: ThresholdResult, ax: Any = None) -> Any:
    """CV against acceleration with the fitted threshold and its interval.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _plt()
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.5, 4.5), layout="constrained")
    else:
        fig = ax.figure
    a, cv = result.a, result.cv
    if result.good is not None:
        ax.scatter(a[result.good], cv[result.good], color="C2", label="well mixed")
        ax.scatter(a[~result.good], cv[~result.good], color="C3", label="poorly mixed")
    else:
        ax.scatter(a, cv, color="C0", label="trials")
    lo, hi = result.ci
    if np.isfinite(lo) and np.isfinite(hi):
        ax.axvspan(lo, hi, color="C1", alpha=0.15,
                   label=f"{100 * result.ci_level:g}% bootstrap interval")
    ax.axvline(result.a_threshold, color="C1",
               label=f"threshold {result.a_threshold:.3g} m/s²")
    xs = np.linspace(a.min(), a.max(), 200)
    if result.method == "segmented":
        ax.plot(xs, result.predict(xs), color="k", lw=1, label="segmented fit")
    else:
        if result.cv_good is not None:
            ax.axhline(result.cv_good, color="0.4", ls=":", label=f"CV = {result.cv_good:g}")
        ax2 = ax.twinx()
        ax2.plot(xs, result.predict(xs), color="k", lw=1)
        ax2.set_ylim(-0.02, 1.02)
        ax2.set_ylabel("P(well mixed), logistic fit")
    ax.set_xlabel(f"{result.x_name} (m/s²)")
    ax.set_ylabel("CV")
    ax.legend(loc="best", fontsize="small")
    return fig


_LABELS = {
    "a_mix": "min(a_up, a_down) = a_mix (m/s²)",
    "a_max": "max(a_up, a_down) (m/s²)",
    "a_up": "a_up, max upward acceleration (m/s²)",
    "a_down": "a_down, max downward deceleration (m/s²)",
    "amplitude": "amplitude (mm)",
}


def _get(obj: Any, key: str) -> np.ndarray | None:
    if obj is None:
        return None
    val = None
    if isinstance(obj, Mapping) or hasattr(obj, "columns"):
        try:
            val = obj[key]
        except (KeyError, IndexError, TypeError):
            val = None
    else:
        val = getattr(obj, key, None)
    return None if val is None else np.asarray(val, dtype=np.float64)


def _derived(src: dict[str, np.ndarray | None]) -> dict[str, np.ndarray | None]:
    up, down = src.get("a_up"), src.get("a_down")
    out = dict(src)
    if up is not None and down is not None:
        if out.get("a_mix") is None:
            out["a_mix"] = np.minimum(up, down)
        out["a_max"] = np.maximum(up, down)
    else:
        out.setdefault("a_max", None)
    return out


def _cv_panel(ax: Any, k: str, xm: Any, xp: Any, yc: np.ndarray, yerr: Any,
              a_target: float | None, threshold: ThresholdResult | None) -> None:
    """One panel of :func:`plot_cv_motion`: CV against motion measure ``k``, measured
    (filled) and model (open) joined per trial, the target and the threshold."""
    scale = 1e3 if k == "amplitude" else 1.0
    if xm is not None and xp is not None:
        for i in range(yc.size):
            ax.plot([xm[i] * scale, xp[i] * scale], [yc[i], yc[i]], color="0.7",
                    lw=0.7, zorder=1)
    if xm is not None:
        ax.errorbar(xm * scale, yc, yerr=yerr, fmt="o", color="C0", ms=5, capsize=2,
                    label="measured", zorder=3)
    if xp is not None:
        ax.plot(xp * scale, yc, "o", mfc="none", mec="C3", ms=6, label="model", zorder=2)
    if a_target is not None and k != "amplitude":
        ax.axvline(a_target, color="0.3", ls="--", lw=0.8, label=f"{a_target:g} m/s²")
    if threshold is not None and k == "a_mix":
        lo, hi = threshold.ci
        if np.isfinite(lo) and np.isfinite(hi):
            ax.axvspan(lo, hi, color="C1", alpha=0.15)
        ax.axvline(threshold.a_threshold, color="C1",
                   label=f"threshold {threshold.a_threshold:.3g}")
    ax.set_xlabel(_LABELS[k])
    ax.legend(fontsize="x-small", loc="best")


def plot_cv_motion(
    cv: Any,
    *,
    a_mix: Any = None,
    a_up: Any = None,
    a_down: Any = None,
    amplitude: Any = None,
    model: Any = None,
    a_target: float | None = A_MIX_GOOD,
    threshold: ThresholdResult | None = None,
    cv_label: str = "CV vertical",
) -> Any:
    """CV of each trial against the piston motion (thesis Figures 5-12 to 5-17).

    One panel per motion measure that is given (measured or model-predicted): a_mix =
    min(a_up, a_down), max(a_up, a_down), a_up, a_down (m/s²) and amplitude (m,
    plotted in mm). Model predictions are drawn as open markers at the same CV as the
    measured ones, joined to them by a thin line (Figures 5-16/5-17).

    Parameters
    ----------
    cv : array_like, shape (n,) or (n, k)
        CV per trial; with k values per trial (e.g. per time window) the mean is
        plotted with a bar from the smallest to the largest.
    a_mix, a_up, a_down : array_like, shape (n,), optional
        Measured accelerations, m/s² (a_mix defaults to min(a_up, a_down)).
    amplitude : array_like, shape (n,), optional
        Measured piston amplitude (max z - min z), m.
    model : mapping, DataFrame or object, optional
        Model-predicted values under the same names (keys, columns or attributes),
        e.g. the steady metrics of simulated trials.
    a_target : float or None
        Draw this acceleration (m/s², default the thesis' 55) on acceleration panels.
    threshold : ThresholdResult, optional
        Draw its estimate and interval on the a_mix panel.
    cv_label : str
        Y-axis label.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _plt()
    y = np.asarray(cv, dtype=np.float64)
    if y.ndim not in (1, 2) or y.shape[0] == 0:
        raise ValueError(f"cv has shape {y.shape}; allowed: (n,) or (n, k), n >= 1")
    n = y.shape[0]
    meas = _derived({"a_mix": _get({"a_mix": a_mix}, "a_mix"),
                     "a_up": _get({"a_up": a_up}, "a_up"),
                     "a_down": _get({"a_down": a_down}, "a_down"),
                     "amplitude": _get({"amplitude": amplitude}, "amplitude")})
    mod = _derived({k: _get(model, k) for k in ("a_mix", "a_up", "a_down", "amplitude")})
    for src, label in ((meas, "measured"), (mod, "model")):
        for k, v in src.items():
            if v is not None and v.shape != (n,):
                raise ValueError(f"{label} {k} has shape {v.shape}; allowed: ({n},), one "
                                 "value per trial like cv")
    keys = [k for k in ("a_mix", "a_max", "a_up", "a_down", "amplitude")
            if meas.get(k) is not None or mod.get(k) is not None]
    if not keys:
        raise ValueError("plot_cv_motion: give at least one of a_mix, a_up, a_down, "
                         "amplitude (measured or in model=)")
    if y.ndim == 2:
        yc = np.nanmean(y, axis=1)
        yerr = np.vstack([yc - np.nanmin(y, axis=1), np.nanmax(y, axis=1) - yc])
    else:
        yc, yerr = y, None
    ncol = min(3, len(keys))
    nrow = -(-len(keys) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.6 * nrow), squeeze=False,
                             sharey=True, layout="constrained")
    for ax, k in zip(axes.flat, keys):
        _cv_panel(ax, k, meas.get(k), mod.get(k), yc, yerr, a_target, threshold)
    for ax in axes.flat[len(keys):]:
        ax.set_visible(False)
    for row in axes:
        row[0].set_ylabel(cv_label)
    return fig
