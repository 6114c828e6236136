"""Diagnosis.report: one self-contained HTML page (figures embedded as PNG) a
researcher can read without code."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_report", "phase_map_figure", "overlay_figure"]


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def phase_map_figure(before: Any, after: Any) -> Any:
    """Residual phase maps (run × phase bin, noise units) before and after the repair."""
    import matplotlib.pyplot as plt

    from .localise import N_PHASE, RES_CHANNELS

    fig, axes = plt.subplots(2, 3, figsize=(12, 5), constrained_layout=True, squeeze=False)
    for row, (loc, title) in enumerate(((before, "baseline"), (after, "repaired"))):
        for col, c in enumerate(RES_CHANNELS):
            ax = axes[row][col]
            pm = loc.phase_map(c)
            if np.all(np.isnan(pm)):
                ax.set_axis_off()
                continue
            lim = max(np.nanmax(np.abs(before.phase_map(c))), 1e-9)
            im = ax.imshow(pm, aspect="auto", cmap="RdBu_r", vmin=-lim, vmax=lim,
                           extent=(0, 2 * N_PHASE, pm.shape[0] - 0.5, -0.5))
            ax.axvline(N_PHASE, color="k", lw=0.8)
            ax.set_title(f"{c} residual, {title} (σ)", fontsize="small")
            ax.set_xticks([N_PHASE / 2, 1.5 * N_PHASE], ["UP half", "DOWN half"])
            ax.set_ylabel("run")
            fig.colorbar(im, ax=ax, shrink=0.8)
    return fig


def overlay_figure(diag: Any, run: int) -> Any:
    """Measured, baseline and repaired z and pressures of one run."""
    import matplotlib.pyplot as plt

    from ..observe import observe
    from ..params import PSI
    from ..simulate import simulate_batch

    m = diag.measurements[run]
    ps = [diag.baseline.replace(**m.operating_point), diag.params.replace(**m.operating_point)]
    sims = simulate_batch(ps, t_end=float(m.t[-1]) + 0.01, sample_dt=2e-4, throw=False)
    # each model with its own fitted nuisances: camera time offset, transducer offsets
    nuis = ((diag.baseline_time_offsets, diag.baseline_p_offsets),
            (diag.time_offsets, diag.p_offsets))
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.2), constrained_layout=True)
    axes[0].plot(m.t, m.z * 1e3, ".", ms=1.5, color="k", label="measured")
    for tr, (toffs, poffs), lab, col in zip(sims, nuis, ("baseline", "repaired"),
                                            ("tab:grey", "tab:red")):
        if tr.success:
            d = float(toffs[run]) if len(toffs) > run else 0.0
            y = observe(tr, m.t, diag.observation.replace(time_offset=0.0, p_offset=0.0))
            y["z"] = np.interp(m.t - d, tr.t, tr.z)
            axes[0].plot(m.t, y["z"] * 1e3, lw=1, color=col, label=lab)
            if m.p_lower is not None:
                for c, ls in (("p_lower", "-"), ("p_upper", "--")):
                    axes[1].plot(m.t, (y[c] + poffs.get(c, 0.0) - m.params.p_atm) / PSI, ls,
                                 lw=1, color=col)
    if m.p_lower is not None:
        for c in ("p_lower", "p_upper"):
            axes[1].plot(m.t, (getattr(m, c) - m.params.p_atm) / PSI, ".", ms=1, color="k",
                         alpha=0.4)
    axes[0].set_ylabel("z (mm)")
    axes[1].set_ylabel("p (psig): lower solid, upper dashed")
    for ax in axes:
        ax.set_xlabel("t (s)")
    axes[0].legend(fontsize="x-small")
    axes[0].set_title(m.name or f"run {run}", fontsize="small")
    return fig


def identifiability_figure(idf: Any) -> Any:
    """Per new parameter: its profile (Δcost at ±2 se, the others refitted, against the
    Jacobian's quadratic) and its estimate at each operating point alone (± 2 se)."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    names = list(idf.se)
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 2.8 * len(names)),
                             constrained_layout=True, squeeze=False)
    for row, n in enumerate(names):
        ax_p, ax_s = axes[row]
        th, se = idf.estimate[n], idf.se[n]
        pts = idf.profile.get(n, [])
        if pts:
            c = max(p[2] / (p[0] - th) ** 2 for p in pts if p[0] != th)
            xs = np.linspace(th - 2.5 * se, th + 2.5 * se, 101)
            ax_p.plot(xs, c * (xs - th) ** 2, color="grey", lw=1, label="quadratic (Jacobian)")
            ax_p.plot([th] + [p[0] for p in pts], [0.0] + [p[1] for p in pts], "o",
                      color="tab:red", label="profile (others refitted)")
            ax_p.legend(fontsize="x-small")
        ax_p.set_xlabel(n)
        ax_p.set_ylabel("Δ cost")
        ax_p.set_title(f"profile of {n}", fontsize="small")
        rows = idf.per_point.get(n, [])
        if rows:
            y = np.arange(len(rows))
            ax_s.errorbar([v for _, v, _ in rows], y, xerr=[2 * s for _, _, s in rows],
                          fmt="o", color="tab:blue", capsize=3)
            ax_s.set_yticks(y, [lab for lab, _, _ in rows], fontsize="x-small")
            ax_s.axvline(th, color="tab:red", lw=1, label="joint fit")
            ax_s.axvspan(th - 2 * se, th + 2 * se, color="tab:red", alpha=0.1)
            ax_s.legend(fontsize="x-small")
        spread = idf.spread.get(n)
        ax_s.set_title(f"{n} per operating point" + (
            f": spread {spread:.0%}, heterogeneity p = {idf.q_pvalue[n]:.2g}"
            if spread is not None else ""), fontsize="small")
        ax_s.set_xlabel(n)
        for ax in (ax_p, ax_s):
            ax.xaxis.set_major_locator(MaxNLocator(5))
    return fig


def write_report(diag: Any, path: Any) -> Path:
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    esc = html.escape
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>jbr diagnosis</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}"
             "table{border-collapse:collapse;font-size:0.85em}td,th{border:1px solid #ccc;"
             "padding:2px 6px}img{max-width:100%}</style></head><body>"]
    parts.append("<h1>Discrepancy diagnosis</h1>")
    if diag.effect:
        fam = (f" — <b>family</b> {esc(' / '.join(diag.family))}: these data cannot tell "
               "them apart" if diag.family else "")
        parts.append(f"<p>Named effect: <b>{esc(diag.effect)}</b>{fam}. "
                     f"All named, in order: {esc(', '.join(diag.effects))}.</p>")
    else:
        parts.append("<p><b>No library effect</b> passed the cross-validated test.</p>")
    parts.append(f"<p>Held-out excess error (mean over runs and channels of MSE/σ² − 1): "
                 f"{diag.gap_before:.3f} before, {diag.gap_after:.3f} after "
                 f"(ratio {diag.gap_ratio:.2f}).</p>")
    lag = diag.observation.lag * 1e3
    parts.append(f"<p>Transducer lag {lag:.2f} ms ("
                 + ("estimated within its prior range" if diag.lag_estimated
                    else "fixed by the user") + "). "
                 + (f"Misfit of the baseline: {esc(diag.baseline_misfit.describe())}. "
                    if diag.baseline_misfit is not None else "")
                 + (f"Misfit of the final model: {esc(diag.misfit.describe())}."
                    if diag.misfit is not None else "") + "</p>")
    if diag.unexplained_misfit:
        parts.append("<p><b>Unexplained discrepancy</b>: the final model misses the data "
                     f"by more than {diag.misfit.threshold:g}× the noise on some channel; "
                     "no library effect explains it, nor does refitting the model's "
                     "constants.</p>")
    if diag.calibrated_misfit is not None:
        ks = ", ".join(f"{n} {getattr(diag.params, n):g} → {v:.4f}"
                       for n, v in diag.calibration.items())
        parts.append("<p>" + ("<b>Calibration error</b>: " if diag.calibration_error else "")
                     + f"with the model's literature constants refitted ({esc(ks)}) the "
                     f"misfit is {esc(diag.calibrated_misfit.describe())}"
                     + (": the model's constants, not a missing library effect."
                        if diag.calibration_error else ".") + "</p>")
    if diag.checks:
        parts.append("<p>Final checks:</p><ul>" +
                     "".join(f"<li>{esc(c)}</li>" for c in diag.checks) + "</ul>")
    if diag.unexplained:
        parts.append("<h2>Unexplained discrepancy</h2><p>Significant structure remains that "
                     "no candidate explains:</p><ul>" +
                     "".join(f"<li>{esc(w)}</li>" for w in diag.unexplained) + "</ul>")
    parts.append("<h2>Where the baseline disagrees</h2><ul>" +
                 "".join(f"<li>{esc(w)}</li>" for w in diag.baseline_localisation.where(8)) +
                 "</ul><p>Channel lags at the command edges: " +
                 esc(", ".join(f"{c} {v * 1e3:+.2f} ms"
                               for c, v in diag.baseline_localisation.lags.items())) + "</p>")
    parts.append(diag.baseline_localisation.top(15).to_html(index=False, float_format="%.3g"))
    parts.append("<h2>Candidates</h2>")
    for k, st in enumerate(diag.steps):
        parts.append(f"<h3>Round {k + 1}: accepted {esc(str(st.accepted))}</h3>")
        parts.append(st.ranking.to_html(index=False, float_format="%.4g"))
        parts.append("<ul>" + "".join(f"<li><b>{esc(c)}</b>: {esc(w)}</li>"
                                      for c, w in st.reasons.items()) + "</ul>")
        for cid, idf in st.identifiability.items():
            verdict = "identifiable" if idf.ok else f"not identifiable: {idf.reason}"
            parts.append(f"<h4>Identifiability of {esc(cid)}: {esc(verdict)}</h4>"
                         f"<p>{esc(idf.summary)}</p>")
            if idf.profile or idf.per_point:
                parts.append("<img src='data:image/png;base64,"
                             f"{_png(identifiability_figure(idf))}'>")
    parts.append("<h2>Held-out error per run and channel (leave one operating point out)</h2>")
    tab = diag.before.merge(diag.after, on=["run", "name", "channel", "noise", "unit"],
                            suffixes=("_before", "_after"))
    parts.append(tab.to_html(index=False, float_format="%.4g"))
    parts.append("<h2>Residual phase maps</h2>")
    parts.append(f"<img src='data:image/png;base64,{_png(phase_map_figure(diag.baseline_localisation, diag.final_localisation))}'>")
    parts.append("<h2>Measured, baseline and repaired</h2>")
    for i in range(len(diag.measurements)):
        parts.append(f"<img src='data:image/png;base64,{_png(overlay_figure(diag, i))}'>")
    parts.append("<h2>Parameters</h2><pre>" + esc(diag.params.describe()) + "</pre>")
    parts.append("</body></html>")
    f = out / "report.html"
    f.write_text("\n".join(parts))
    return f
