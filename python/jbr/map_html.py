"""A self-contained HTML page of an operating map (MODEL.md §9): the map and its air
panel, the operation table, and for every map point a small plot of a_mix against
p_feed along the scan with the target, both answers and the flags, so an engineer can
see why a point is what it is. Rendering only: it reads a finished map Dataset."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import Any

import numpy as np

from .metrics import A_MIX_GOOD
from .opmap import operation_table
from .params import PSI

__all__ = ["map_report", "scan_panels"]


def _png(fig: Any) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def scan_panels(ds: Any) -> Any:
    """Small multiples, one per (frequency, load): a_mix (m/s²) against p_feed (psig)
    on the scan grid, the target line, p_feed_min (dashed) and p_feed_robust (solid,
    with its band shaded), impact-driven grid points in red and non-periodic ones
    hollow; the flags in each title (I isolated, N not periodic, X impact-driven).
    Returns the matplotlib Figure."""
    import matplotlib.pyplot as plt

    freqs, loads = ds["frequency"].values, ds["m_load"].values
    p = ds["p_scan"].values / PSI
    target = ds.attrs.get("a_target", A_MIX_GOOD)
    band = ds.attrs.get("band_pa", 0.0) / PSI
    fig, axes = plt.subplots(len(freqs), len(loads), figsize=(2.1 * len(loads) + 0.6,
                                                             1.55 * len(freqs) + 0.6),
                             sharex=True, sharey=True, squeeze=False, constrained_layout=True)
    top = np.nanmax(ds["a_mix_scan"].values) if np.isfinite(ds["a_mix_scan"].values).any() \
        else 2 * target
    for i, f in enumerate(freqs):
        for j, m in enumerate(loads):
            ax = axes[i, j]
            pt = ds.sel(frequency=f, m_load=m)
            a = pt["a_mix_scan"].values
            imp = pt["impact_scan"].values.astype(bool)
            steady = pt["steady_scan"].values.astype(str)
            ax.axhline(target, color="0.4", lw=0.7, ls=":")
            ax.plot(p, a, color="0.2", lw=0.9)
            per = steady == "periodic"
            ax.scatter(p[per & ~imp], a[per & ~imp], s=5, color="0.2", zorder=3)
            ax.scatter(p[~per], a[~per], s=9, facecolors="none", edgecolors="deepskyblue",
                       linewidths=0.8, zorder=3)
            ax.scatter(p[imp & per], a[imp & per], s=7, color="crimson", zorder=3)
            p_min, p_rob = float(pt["p_feed_min_psig"]), float(pt["p_feed_robust_psig"])
            if np.isfinite(p_min):
                ax.axvline(p_min, color="tab:blue", lw=1.0, ls="--")
            if np.isfinite(p_rob):
                ax.axvspan(p_rob, p_rob + band, color="tab:green", alpha=0.15, lw=0)
                ax.axvline(p_rob, color="tab:green", lw=1.2)
            flags = "".join(c for c, v in (("I", "flag_isolated"), ("N", "flag_not_periodic"),
                                           ("X", "flag_impact")) if bool(pt[v]))
            ax.set_title(f"{f:g} Hz, {m:g} kg" + (f"  [{flags}]" if flags else ""),
                         fontsize=7, color="firebrick" if flags else "black")
            ax.tick_params(labelsize=6)
            ax.set_ylim(0, 1.05 * max(top, target))
    for ax in axes[-1]:
        ax.set_xlabel("p_feed (psig)", fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("a_mix (m/s²)", fontsize=7)
    return fig


_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1500px;color:#222}
table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px;
text-align:right}th{background:#f3f3f3}img{max-width:100%;border:1px solid #ddd}
.key span{margin-right:1.5em}code{background:#f5f5f5;padding:0 3px}"""


def map_report(ds: Any, out_dir: str | Path) -> Path:
    """Write ``index.html`` (images embedded, no other files needed) for an operating
    map into ``out_dir`` (created if missing); returns the path of the page."""
    from .plot import operating_map as plot_map

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    a = ds.attrs
    table = operation_table(ds)
    n = int(ds["frequency"].size * ds["m_load"].size)
    counts = {
        "with p_feed_min": int(np.isfinite(ds["p_feed_min"].values).sum()),
        "with p_feed_robust": int(np.isfinite(ds["p_feed_robust"].values).sum()),
        "flagged isolated": int(ds["flag_isolated"].values.sum()),
        "flagged not periodic": int(ds["flag_not_periodic"].values.sum()),
        "flagged impact-driven": int(ds["flag_impact"].values.sum()),
    }
    map_png = _png(plot_map(ds, air=True))
    min_png = _png(plot_map(ds, which="min"))
    scan_png = _png(scan_panels(ds))
    settings = (f"target a_mix ≥ {a.get('a_target', A_MIX_GOOD):g} m/s²; feed pressures "
                f"{a['p_range_pa'][0] / PSI:g}–{a['p_range_pa'][1] / PSI:g} psig on a grid of "
                f"{a['resolution_pa'] / PSI:.4g} psig, refined to {a['tol_pa'] / PSI:.3g} psig; "
                f"robust band {a['band_pa'] / PSI:g} psig; {a['n_cycles']} cycles per run, "
                f"the last {a['n_measure']} measured; dt = {a['dt']:g} s; "
                f"{a['n_simulations']} simulations in {a['elapsed_s']:.1f} s; jbr "
                f"{a.get('jbr_version', '?')}, {a.get('model', '')}")
    rows = "".join(f"<li>{v} of {n} points {html.escape(k)}</li>" for k, v in counts.items())
    rec = table[table["recommended"]][["load_kg", "frequency_hz", "p_feed_robust_psig",
                                       "air_nlpm", "impact_speed_m_s"]]
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>jbr operating map</title>
<style>{_CSS}</style></head><body>
<h1>Operating map</h1>
<p>{html.escape(settings)}</p>
<ul>{rows}</ul>
<h2>Robust feed pressure and air consumption</h2>
<p><code>p_feed_robust</code>: the least pressure from which a_mix stays at or above the
target at every grid pressure of the band above it (MODEL.md §9). Markers: △ the target is
met at isolated pressures below the answer; □ the run at the answer is not periodic;
★ a peak of the run at the answer is impact-driven; × no answer in range (hatched).</p>
<img alt="operating map (robust pressure) and air consumption"
 src="data:image/png;base64,{map_png}">
<h2>Least feed pressure</h2>
<img alt="operating map (least pressure)" src="data:image/png;base64,{min_png}">
<h2>Recommended operating points (least air per load)</h2>
{rec.to_html(index=False, float_format=lambda v: f"{v:.4g}", na_rep="–")}
<h2>Every point: a_mix along the scan</h2>
<p class="key"><span>dotted: target</span><span>dashed blue: p_feed_min</span>
<span>green: p_feed_robust and its band</span><span>red points: impact-driven peak</span>
<span>hollow points: not periodic</span><span>title flags: I isolated, N not periodic,
X impact-driven</span></p>
<img alt="a_mix against p_feed at every map point" src="data:image/png;base64,{scan_png}">
<h2>Operation table</h2>
{table.to_html(index=False, float_format=lambda v: f"{v:.4g}", na_rep="–")}
</body></html>
"""
    path = out / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
