"""Plots (matplotlib): trajectories, sweeps and the operating map. Lab units at the edge:
mm, psig, kPa."""

from __future__ import annotations

from typing import Any

import numpy as np

from .metrics import A_MIX_GOOD
from .params import PSI, lab_units

__all__ = ["trajectory", "operating_map", "sweep", "fit_overlay"]


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _shade_up(ax: Any, t: np.ndarray, command: np.ndarray) -> None:
    """Shade the intervals where the command is UP."""
    up = np.asarray(command) > 0.5
    if not up.any():
        return
    edges = np.flatnonzero(np.diff(up.astype(int)))
    starts = [0] if up[0] else []
    starts += [i + 1 for i in edges if not up[i]]
    stops = [i + 1 for i in edges if up[i]]
    if len(stops) < len(starts):
        stops.append(len(t) - 1)
    for a, b in zip(starts, stops):
        ax.axvspan(t[a], t[b], color="tab:orange", alpha=0.12, lw=0)


def trajectory(traj: Any, axes: Any = None, label: str | None = None) -> Any:
    """Z (mm), chamber pressures (psig) and acceleration (m/s²) against time, with the
    UP command shaded. Returns the matplotlib Figure."""
    plt = _plt()
    if axes is None:
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 7), constrained_layout=True)
    else:
        fig = axes[0].figure
    t = traj.t
    p_atm = traj.params.p_atm
    axes[0].plot(t, traj.z * 1e3, label=label or "z")
    axes[0].set_ylabel("z (mm)")
    axes[1].plot(t, (traj.p_lower - p_atm) / PSI, label="p_lower")
    axes[1].plot(t, (traj.p_upper - p_atm) / PSI, label="p_upper")
    if getattr(traj, "p_supply", None) is not None:
        axes[1].plot(t, (traj.p_supply - p_atm) / PSI, label="p_supply", ls="--")
    axes[1].set_ylabel("pressure (psig)")
    axes[1].legend(loc="upper right", fontsize="small")
    axes[2].plot(t, traj.a, lw=0.8)
    axes[2].set_ylabel("a (m/s²)")
    axes[2].set_xlabel("t (s)")
    cmd = getattr(traj, "command", None)
    if cmd is not None:
        for ax in axes:
            _shade_up(ax, t, cmd)
    p = traj.params
    axes[0].set_title(f"p_feed = {p.p_feed / PSI:.3g} psig, f = {p.frequency:g} Hz, "
                      f"m_load = {p.m_load:g} kg (UP command shaded)")
    return fig


_FLAG_MARKERS = (  # variable, label, marker style
    ("flag_isolated", "target met at isolated pressures below the answer",
     dict(marker="^", facecolors="none", edgecolors="darkorange", s=46, linewidths=1.2)),
    ("flag_not_periodic", "not periodic at the answer",
     dict(marker="s", facecolors="none", edgecolors="deepskyblue", s=70, linewidths=1.2)),
    ("flag_impact", "peak impact-driven at the answer",
     dict(marker="*", color="crimson", s=40, linewidths=0)),
)


def operating_map(ds: Any, ax: Any = None, levels: Any = None, which: str = "robust",
                  air: bool = False) -> Any:
    """Figure 5-18: frequency (x) against load (y), filled contours of the feed pressure
    for good mixing (psig), labelled; the region without an answer hatched; the flagged
    points of MODEL.md §9 marked (isolated good windows, non-periodic runs,
    impact-driven peaks) with a legend.

    Parameters
    ----------
    ds : xarray.Dataset
        A result of :func:`jbr.operating_map`.
    ax : matplotlib Axes, optional
        Where to draw the map (with ``air``, a sequence of two Axes).
    levels : sequence of float, optional
        Contour levels, psig.
    which : {"robust", "min"}
        Draw ``p_feed_robust`` (default: the pressure that holds over the band) or
        ``p_feed_min``.
    air : bool
        Add a second panel: the air consumption at the answer (NL/min, ANR).
    """
    plt = _plt()
    if which not in ("robust", "min"):
        raise ValueError(f"which={which!r}: must be 'robust' or 'min'")
    if ax is None:
        if air:
            fig, axes = plt.subplots(1, 2, figsize=(14, 5.5), constrained_layout=True)
        else:
            fig, axes = plt.subplots(figsize=(7.5, 5.5), constrained_layout=True)
            axes = [axes]
    else:
        axes = list(ax) if air else [ax]
        fig = axes[0].figure
    f = ds["frequency"].values
    m = ds["m_load"].values
    p = ds[f"p_feed_{which}_psig"].values.T  # (load, frequency)
    none_var = "no_robust" if which == "robust" else "no_solution"
    nos = ds[none_var].values.T.astype(float) if none_var in ds else np.zeros_like(p)
    _contours(fig, axes[0], f, m, p, levels, "viridis",
              f"{'robust' if which == 'robust' else 'least'} feed pressure for good mixing "
              "(psig)")
    ax0 = axes[0]
    grid2d = len(f) > 1 and len(m) > 1
    ff, mm = np.meshgrid(f, m)
    if nos.any() and grid2d:
        # hatch the whole grid behind the filled contours: what they leave blank (every
        # cell touching a point without an answer) shows hatched, with no white gaps at
        # the boundary; the red line (nos = 0.5) estimates the boundary between points
        from matplotlib.patches import Rectangle

        ax0.add_patch(Rectangle((f.min(), m.min()), np.ptp(f), np.ptp(m), fill=False,
                                hatch="//", edgecolor="0.25", linewidth=0, zorder=0))
        ax0.contour(f, m, nos, levels=[0.5], colors="firebrick", linewidths=1.0)
    if nos.any():
        what = "band" if which == "robust" else "pressure"
        ax0.scatter(ff[nos > 0.5], mm[nos > 0.5], marker="x", color="firebrick", s=14,
                    label=f"no {what} in range reaches the target")
    failed = ~np.isfinite(p) & (nos < 0.5)
    if failed.any():
        if nos.any() and grid2d:  # a failed run is no "no solution"
            ax0.contourf(f, m, failed.astype(float), levels=[1e-6, 1.5], colors=["white"],
                         zorder=0.5)
        ax0.scatter(ff[failed], mm[failed], marker="o", facecolors="none", edgecolors="0.3",
                    s=18, label="no result (run failed)")
    for var, label, style in _FLAG_MARKERS:
        if var in ds and ds[var].values.any():
            sel = ds[var].values.T
            ax0.scatter(ff[sel], mm[sel], label=label, zorder=3, **style)
    if ax0.get_legend_handles_labels()[1]:
        ax0.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2,
                   fontsize="small", frameon=False)
    target = ds.attrs.get("a_target", A_MIX_GOOD)
    pr = ds.attrs.get("p_range_pa", [np.nan, np.nan])
    res = ds.attrs.get("resolution_pa", np.nan) / PSI
    rule = (f"a_mix ≥ {target:g} m/s² over a {ds.attrs.get('band_pa', np.nan) / PSI:g} psig "
            "band" if which == "robust" else f"least p_feed for a_mix ≥ {target:g} m/s²")
    ax0.set_xlabel("frequency (Hz)")
    ax0.set_ylabel("load (kg)")
    ax0.set_title(f"Operating map: {rule}\n(grid {res:.3g} psig, searched "
                  f"{pr[0] / PSI:.0f}–{pr[1] / PSI:.0f} psig)", fontsize="medium")
    if air:
        q = ds[f"air_nlpm_at_{which}"].values.T
        if nos.any() and grid2d:  # no answer, no air figure: hatched as on the map
            from matplotlib.patches import Rectangle

            axes[1].add_patch(Rectangle((f.min(), m.min()), np.ptp(f), np.ptp(m), fill=False,
                                        hatch="//", edgecolor="0.25", linewidth=0, zorder=0))
        _contours(fig, axes[1], f, m, q, None, "magma_r",
                  "air consumption at the answer (NL/min, ANR)")
        axes[1].set_xlabel("frequency (Hz)")
        axes[1].set_ylabel("load (kg)")
        axes[1].set_title("Free-air consumption at the operating point (ISO 8778)",
                          fontsize="medium")
    return fig


def _contours(fig: Any, ax: Any, f: np.ndarray, m: np.ndarray, v: np.ndarray, levels: Any,
              cmap: str, label: str) -> None:
    """Filled, labelled contours of v (load × frequency) with a colour bar."""
    finite = np.isfinite(v)
    if levels is None and finite.any():
        lo, hi = np.nanmin(v), np.nanmax(v)
        raw = (hi - lo) / 10 if hi > lo else 1.0
        mag = 10 ** np.floor(np.log10(raw))
        step = min((s * mag for s in (1, 2, 2.5, 5, 10) if s * mag >= raw), default=raw)
        levels = np.arange(np.floor(lo / step) * step, np.ceil(hi / step) * step + step, step)
        if len(levels) < 2:
            levels = [lo - 0.5, lo + 0.5]
    if finite.sum() >= 1 and len(f) > 1 and len(m) > 1:
        cs = ax.contourf(f, m, np.ma.masked_invalid(v), levels=levels, cmap=cmap)
        lines = ax.contour(f, m, np.ma.masked_invalid(v), levels=levels, colors="k",
                           linewidths=0.6)
        ax.clabel(lines, fmt="%g", fontsize=8)
        fig.colorbar(cs, ax=ax, label=label)


def sweep(ds: Any, x: str, hue: str | None = None, var: str = "a_mix", ax: Any = None,
          **sel: Any) -> Any:
    """Line plot of one metric of a sweep against axis ``x``, one line per ``hue``
    value; other axes must be fixed by ``sel`` (nearest value) or have length 1."""
    plt = _plt()
    if var not in ds:
        raise ValueError(f"var={var!r}: not in the dataset; have {list(ds.data_vars)}")
    for name in [x] + ([hue] if hue else []):
        if name not in ds.dims:
            raise ValueError(f"{name!r} is not a sweep axis; axes are {list(ds.dims)}")
    da = ds[var].sel(**sel, method="nearest") if sel else ds[var]
    extra = [d for d in da.dims if d not in (x, hue)]
    for d in extra:
        if da.sizes[d] != 1:
            raise ValueError(f"axis {d!r} has {da.sizes[d]} values: fix it with {d}=...")
        da = da.isel({d: 0})
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    else:
        fig = ax.figure

    xu, xf = lab_units(x)
    hues = da[hue].values if hue else [None]
    for h in hues:
        line = da.sel({hue: h}) if hue else da
        lab = None
        if hue:
            hu, hf = lab_units(hue)
            lab = f"{hue} = {h / hf:g} {hu}"
        ax.plot(da[x].values / xf, line.values * (1e3 if var in ("amplitude", "z_mean") else 1),
                marker="o", ms=3, label=lab)
    units = "mm" if var in ("amplitude", "z_mean") else ds[var].attrs.get("units", "")
    ax.set_xlabel(f"{x} ({xu})")
    ax.set_ylabel(f"{var} ({units})")
    if var == "a_mix":
        ax.axhline(A_MIX_GOOD, color="grey", ls="--", lw=0.8,
                   label=f"good mixing ({A_MIX_GOOD:g} m/s²)")
    if hue or var == "a_mix":
        ax.legend(fontsize="small")
    return fig


def fit_overlay(measurements: Any, start: Any, fitted: Any, names: Any = None) -> Any:
    """Measured (dots), initial (dashed) and fitted (line) traces of a fit, one row per
    run: z (mm) and, where measured, the chamber pressures (psig).

    ``start`` and ``fitted`` hold, per measurement, the observed model channels
    (``{"z": ..., "p_lower": ..., "p_upper": ...}`` at the measurement's times) or None
    where the model could not be run; ``FitResult.plot`` computes them."""
    plt = _plt()
    ms = list(measurements)
    has_p = any(getattr(m, "p_lower", None) is not None for m in ms)
    ncol = 2 if has_p else 1
    fig, axes = plt.subplots(len(ms), ncol, figsize=(6.5 * ncol, 2.6 * len(ms)),
                             squeeze=False, constrained_layout=True)
    for row, (m, pre, post) in enumerate(zip(ms, start, fitted)):
        ax = axes[row][0]
        ax.plot(m.t, m.z * 1e3, ".", ms=1.5, color="k", label="measured")
        if pre is not None:
            ax.plot(m.t, pre["z"] * 1e3, "--", lw=0.8, color="tab:grey", label="start")
        ax.plot(m.t, post["z"] * 1e3, lw=1.0, color="tab:red", label="fitted")
        ax.set_ylabel("z (mm)")
        ax.set_title(m.name or (names[row] if names else f"run {row}"), fontsize="small")
        if row == 0:
            ax.legend(fontsize="x-small", loc="upper right")
        if ncol == 2:
            ax = axes[row][1]
            for c, col in (("p_lower", "tab:blue"), ("p_upper", "tab:orange")):
                y = getattr(m, c, None)
                if y is None:
                    continue
                pa = m.params.p_atm
                ax.plot(m.t, (y - pa) / PSI, ".", ms=1.0, color=col, alpha=0.5)
                ax.plot(m.t, (post[c] - pa) / PSI, lw=1.0, color=col, label=f"{c} fitted")
            ax.set_ylabel("p (psig)")
            if row == 0:
                ax.legend(fontsize="x-small", loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    return fig
