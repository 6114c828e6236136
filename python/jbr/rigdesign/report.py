"""Plots and the HTML page of a design result. A leaf module: it reads plain tables,
arrays and a finished result's public attributes, and imports nothing of the code that
made them."""

from __future__ import annotations

import base64
import html as _html
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["pareto", "duty_maps", "html"]


def pareto(table: Any, supply_psig: float, ax: Any = None) -> Any:
    """Mean air (NL/min) against the highest robust pressure (psig) of every design
    with both; the non-dominated ones joined and labelled. Returns the Figure."""
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(figsize=(7.5, 4.8), constrained_layout=True)
    else:
        fig = ax.figure
    t = table[np.isfinite(table["p_required_psig"]) & np.isfinite(table["air_nlpm_mean"])]
    ok = t["feasible_nominal"].to_numpy(bool)
    ax.scatter(t["p_required_psig"][~ok], t["air_nlpm_mean"][~ok], s=18, color="0.6",
               label="fails the duty")
    ax.scatter(t["p_required_psig"][ok], t["air_nlpm_mean"][ok], s=24, color="tab:blue",
               label="meets it at nominal parameters")
    pts = t[ok].sort_values(["p_required_psig", "air_nlpm_mean"])
    front, best = [], np.inf
    for r in pts.itertuples():
        if r.air_nlpm_mean < best:
            front.append(r)
            best = r.air_nlpm_mean
    if front:
        ax.plot([r.p_required_psig for r in front], [r.air_nlpm_mean for r in front],
                color="tab:green", lw=1.2, label="Pareto front")
        for r in front:
            ax.annotate(r.design.split(" | ")[0], (r.p_required_psig, r.air_nlpm_mean),
                        fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.axvline(supply_psig, color="firebrick", ls="--", lw=1, label="supply")
    ax.set_xlabel("highest robust pressure over the duty (psig)")
    ax.set_ylabel("mean air consumption over the duty (NL/min)")
    ax.legend(fontsize=8)
    return fig


def duty_maps(maps: Sequence[tuple[str, dict[str, np.ndarray]]], freqs: Sequence[float],
              loads: Sequence[float], supply_psig: float) -> Any:
    """One panel per design: the robust pressure (psig) over frequency × load, cells
    above the supply or without an answer hatched, the air (NL/min) written in."""
    import matplotlib.pyplot as plt

    n = max(len(maps), 1)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False,
                             constrained_layout=True)
    for ax, (name, m) in zip(axes[0], maps):
        p = m["p_robust_psig"]
        im = ax.imshow(p, origin="lower", aspect="auto", cmap="viridis", vmin=0,
                       vmax=supply_psig, extent=(-0.5, len(loads) - 0.5, -0.5, len(freqs) - 0.5))
        for i in range(len(freqs)):
            for j in range(len(loads)):
                bad = not np.isfinite(p[i, j]) or p[i, j] > supply_psig
                txt = "×" if not np.isfinite(p[i, j]) else f"{p[i, j]:.0f}\n{m['air_nlpm'][i, j]:.0f}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=6,
                        color="red" if bad else "white")
        ax.set_xticks(range(len(loads)), [f"{v:g}" for v in loads], fontsize=7)
        ax.set_yticks(range(len(freqs)), [f"{v:g}" for v in freqs], fontsize=7)
        ax.set_xlabel("load (kg)")
        ax.set_ylabel("frequency (Hz)")
        ax.set_title(name, fontsize=7)
        fig.colorbar(im, ax=ax, label="p_feed_robust (psig)")
    return fig


def _png(fig: Any) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1500px;color:#222}
table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px;
text-align:right}th{background:#f3f3f3}img{max-width:100%;border:1px solid #ddd}"""


def html(result: Any, out: Path) -> Path:
    """Write ``index.html`` for a design result into ``out`` (created if missing)."""
    out.mkdir(parents=True, exist_ok=True)
    table = result.table()
    pareto_png = _png(result.pareto())
    maps_png = _png(result.plot_maps()) if result.nominal else ""
    valves = {}
    for d in result.designs:
        v, vm = d.valve, d.valve_model
        valves[v.name] = [v.name, v.C / 1e-8, v.b, v.port_radius * 1e3, vm.area * 1e6, vm.cf,
                          vm.iso_b]
    vrows = "".join("<tr>" + "".join(f"<td>{_html.escape(f'{x:.4g}' if isinstance(x, float) else str(x))}</td>"
                                     for x in r) + "</tr>" for r in valves.values())
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>jbr design</title>
<style>{_CSS}</style></head><body>
<h1>Rig design</h1>
<p>{_html.escape(result.summary())}</p>
<pre>{_html.escape(json.dumps(result.settings, indent=1, default=str))}</pre>
<h2>Valves as the model sees them (MODEL.md §4.2)</h2>
<p>C = cf·A·C1/(ρ0·√T0) with A the inflow passage's area at full spool travel, so the
model chokes at the catalogue's flow ρ0·C·pu·√(T0/T); iso_b = b; flow law ISO 6358.</p>
<table><tr><th>valve</th><th>C (dm³/(s·bar))</th><th>b</th><th>port radius (mm)</th>
<th>full-open area (mm²)</th><th>cf</th><th>iso_b</th></tr>{vrows}</table>
<h2>Air consumption against required pressure</h2>
<img alt="Pareto front" src="data:image/png;base64,{pareto_png}">
<h2>Robust pressure over the duty, top designs (psig; air NL/min below)</h2>
{f'<img alt="duty maps" src="data:image/png;base64,{maps_png}">' if maps_png else "<p>no design was mapped</p>"}
<h2>All designs, ranked</h2>
{table.to_html(index=False, float_format=lambda v: f"{v:.4g}", na_rep="–")}
</body></html>
"""
    path = out / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
