"""Where do model and measurement disagree? Residuals binned by cycle phase (per
direction), stroke position, velocity, pressure difference, time since the last command
edge and dwell vs motion, with block-bootstrap (over cycles) significance, and the lag
of each channel at the command edges."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .problem import NuisanceProblem

__all__ = ["Localisation", "localise", "sample_table", "RES_CHANNELS"]

RES_CHANNELS = ("z", "p_lower", "p_upper")
DWELL_SPEED = 0.02  # m/s: below this the piston is "dwelling"
N_PHASE = 12  # bins per half cycle
MIN_EFFECT = 0.3  # noise units: smaller bin means are not called a discrepancy


def sample_table(prob: NuisanceProblem, theta: np.ndarray) -> Any:
    """One row per measured sample: run, cycle, phase, direction, time since the last
    command edge, model z/v/Δp and the normalised residuals (measured − model)/σ."""
    import pandas as pd

    runs, obs = prob.simulate_at(theta)
    preds = prob.predictions(runs, obs)
    sig = {(i, c): s for i, c, _, s in prob.blocks}
    frames = []
    for i, (m, pred) in enumerate(zip(prob.ms, preds)):
        f, duty = m.params.frequency, m.params.duty
        ph_all = m.t * f
        cyc = np.floor(ph_all + 1e-9).astype(int)
        ph = ph_all - cyc
        up = ph < duty
        since = np.where(up, ph, ph - duty) / f
        d = {"run": i, "t": m.t, "cycle": cyc, "phase": ph, "half": np.where(up, "UP", "DOWN"),
             "since_edge": since, "half_frac": np.where(up, ph / duty, (ph - duty) / (1 - duty)), "z_model": pred["z"], "v_model": pred["v"],
             "dp_model": pred["p_lower"] - pred["p_upper"],
             "dwell": np.abs(pred["v"]) < DWELL_SPEED}
        for c in RES_CHANNELS:
            y = getattr(m, c, None)
            d[f"r_{c}"] = (y - pred[c]) / sig[(i, c)] if y is not None else np.full(m.t.size, np.nan)
        frames.append(pd.DataFrame(d))
    return pd.concat(frames, ignore_index=True)


def _bins(tab: Any) -> dict[str, np.ndarray]:
    """Feature -> integer bin per sample (-1: outside)."""
    out = {}
    # phase within each half (UP bins first), N_PHASE bins per half
    half_off = np.where(tab["half"].to_numpy() == "UP", 0, N_PHASE)
    frac = tab["half_frac"].to_numpy()
    out["phase"] = half_off + np.clip((frac * N_PHASE).astype(int), 0, N_PHASE - 1)
    for feat, col in (("position", "z_model"), ("velocity", "v_model"),
                      ("pressure_difference", "dp_model"), ("since_edge", "since_edge")):
        x = tab[col].to_numpy()
        edges = np.unique(np.quantile(x, np.linspace(0, 1, 11)))
        out[feat] = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, max(len(edges) - 2, 0))
    out["dwell"] = tab["dwell"].to_numpy().astype(int)
    return out


def _label(feat: str, k: int, tab: Any, b: np.ndarray) -> str:
    if feat == "phase":
        half = "UP" if k < N_PHASE else "DOWN"
        j = k % N_PHASE
        return f"{half} {j / N_PHASE:.2f}-{(j + 1) / N_PHASE:.2f} of half"
    if feat == "dwell":
        return "dwell" if k else "motion"
    col = {"position": "z_model", "velocity": "v_model", "pressure_difference": "dp_model",
           "since_edge": "since_edge"}[feat]
    x = tab[col].to_numpy()[b == k]
    scale, unit = {"z_model": (1e3, "mm"), "v_model": (1.0, "m/s"), "dp_model": (1e-3, "kPa"),
                   "since_edge": (1e3, "ms")}[col]
    return f"{x.min() * scale:.3g}..{x.max() * scale:.3g} {unit}" if x.size else "-"


@dataclass(frozen=True, repr=False)
class Localisation:
    """Binned residuals: ``table`` (feature, bin, channel, mean residual in noise units,
    bootstrap standard error, z-score, significant; pooled over runs), ``structure``
    (per feature the sample-weighted squared means of the (run, bin) cells beyond
    their sampling error, in noise units²,
    summed over the features: 0 when only noise is left;
    ``structure_by_feature`` its terms), ``lags`` (s, per channel, at the
    command edges) and the per-sample table ``samples``."""

    table: Any
    structure: float
    n_significant: int
    lags: dict[str, float]
    samples: Any
    z_crit: float
    structure_by_feature: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        return (f"Localisation({self.n_significant} significant bins, structure "
                f"{self.structure:.1f}, lags " +
                ", ".join(f"{c}={v * 1e3:+.2f} ms" for c, v in self.lags.items()) + ")")

    def top(self, n: int = 8) -> Any:
        """The most significant bins."""
        t = self.table[self.table["significant"]]
        return t.reindex(t["z"].abs().sort_values(ascending=False).index).head(n)

    def where(self, n: int = 5) -> list[str]:
        """Plain-language places of the largest significant disagreements."""
        out = []
        for _, r in self.top(n).iterrows():
            sign = "above" if r["mean"] > 0 else "below"
            out.append(f"{r['channel']} measured {sign} the model by {abs(r['mean']):.2f} σ "
                       f"for {r['feature']} {r['label']}")
        return out

    def phase_map(self, channel: str) -> np.ndarray:
        """(run × phase bin) mean residual of a channel, in noise units."""
        s = self.samples
        b = _bins(s)["phase"]
        runs = int(s["run"].max()) + 1
        out = np.full((runs, 2 * N_PHASE), np.nan)
        r = s[f"r_{channel}"].to_numpy()
        for i in range(runs):
            sel = (s["run"].to_numpy() == i) & np.isfinite(r)
            if sel.any():
                sums = np.bincount(b[sel], weights=r[sel], minlength=2 * N_PHASE)
                cnt = np.bincount(b[sel], minlength=2 * N_PHASE)
                with np.errstate(invalid="ignore", divide="ignore"):
                    out[i] = sums / cnt
        return out


def quantum(z: np.ndarray) -> float:
    """The step of a quantised position record (e.g. 0.8 mm video pixels), or 0."""
    u = np.unique(np.round(z[np.isfinite(z)], 12))
    d = np.diff(u)
    d = d[d > 1e-12]
    if d.size < 10:
        return 0.0
    q = float(np.min(d))
    k = d / q
    return q if np.all(np.abs(k - np.round(k)) < 1e-3) else 0.0


def localise(prob: NuisanceProblem, theta: np.ndarray, *, n_boot: int = 200, seed: int = 0,
             alpha: float = 0.01) -> Localisation:
    """Bin the residuals of ``prob`` at ``theta`` and test each bin's mean against zero
    with a block bootstrap over (run, cycle) blocks; Bonferroni across bins. A position
    bin whose mean residual is within half the record's quantisation step is never
    significant: where the piston rests, rounding leaves a steady offset of up to q/2
    that repeats every cycle and is measurement, not physics."""
    import pandas as pd
    from scipy.stats import norm

    tab = sample_table(prob, theta)
    bins = _bins(tab)
    block = (tab["run"].to_numpy() * 10_000 + tab["cycle"].to_numpy())
    _, blk = np.unique(block, return_inverse=True)
    n_blk = blk.max() + 1
    rng = np.random.default_rng(seed)
    w = rng.poisson(1.0, size=(n_boot, n_blk)).astype(float)  # Poisson bootstrap
    blk_run = np.zeros(n_blk, int)
    blk_run[blk] = tab["run"].to_numpy()
    rows, cells = [], []
    for c in RES_CHANNELS:
        r = tab[f"r_{c}"].to_numpy()
        ok = np.isfinite(r)
        if not ok.any():
            continue
        for feat, b in bins.items():
            nb = int(b.max()) + 1
            idx = blk[ok] * nb + b[ok]
            s = np.bincount(idx, weights=r[ok], minlength=n_blk * nb).reshape(n_blk, nb)
            n = np.bincount(idx, minlength=n_blk * nb).reshape(n_blk, nb).astype(float)
            tot_n = n.sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = s.sum(axis=0) / tot_n
                boot = (w @ s) / (w @ n)
            se = np.nanstd(boot, axis=0)
            cells += _run_cells(feat, s, n, w, blk_run)
            for k in range(nb):
                if tot_n[k] < 20 or not np.isfinite(se[k]) or se[k] <= 0:
                    continue
                rows.append({"feature": feat, "bin": k, "label": _label(feat, k, tab, b),
                             "channel": c, "n": int(tot_n[k]), "mean": float(mean[k]),
                             "se": float(se[k]), "z": float(mean[k] / se[k])})
    table = pd.DataFrame(rows, columns=["feature", "bin", "label", "channel", "n", "mean",
                                        "se", "z"])
    z_crit = float(norm.isf(alpha / 2 / max(len(table), 1)))
    # significant: beyond the Bonferroni bootstrap bound, and large enough to matter
    table["significant"] = (table["z"].abs() > z_crit) & (table["mean"].abs() >= MIN_EFFECT)
    q = max((quantum(m.z) for m in prob.ms), default=0.0)
    sig_z = next((s for _, c, _, s in prob.blocks if c == "z"), None)
    if q > 0 and sig_z:
        is_z = table["channel"] == "z"
        table.loc[is_z, "significant"] &= table.loc[is_z, "mean"].abs() * sig_z > q / 2
    # the structure statistic: the size of the systematic residual, not its
    # significance. Per feature, the mean over samples of the squared (run, bin) means
    # beyond their sampling error, Σ n (mean² − se²) / Σ n (noise units², 0 when only
    # noise is left), summed over every feature (a discrepancy seen only by the dwell or
    # the position bins, a leak at rest, counts as much as one seen by the phase bins).
    # Per run, not pooled over runs: a residual whose sign differs between operating
    # points cancels in the pooled bin means (on the tier's supply_droop-05 and -07 the
    # droop's residual had opposite signs at low and high feed pressure, and the pooled
    # statistic rose when the droop was added).
    # A z² sum would not do: a residual that repeats every cycle has a large z however
    # small it is, so a small unmodelled error left after a repair (a per-cent error of
    # the polytropic exponents) kept the z² sum as high as the 40× larger misfit before
    # it (measured: held-out error 1706 -> 1.6 with a rod leak, z² sum 927 -> 1111)
    by_feature = {}
    for f in bins:
        cf = [cl for cl in cells if cl[0] == f]
        n = np.array([cl[1] for cl in cf], float)
        by_feature[f] = (float(sum(cl[1] * (cl[2] ** 2 - cl[3] ** 2) for cl in cf) / n.sum())
                         if n.sum() > 0 else 0.0)
    structure = float(sum(by_feature.values()))
    return Localisation(table=table, structure=structure, structure_by_feature=by_feature,
                        n_significant=int(table["significant"].sum()),
                        lags=edge_lags(prob, theta, tab), samples=tab, z_crit=z_crit)


def _run_cells(feat: str, s: np.ndarray, n: np.ndarray, w: np.ndarray, blk_run: np.ndarray
               ) -> list[tuple[str, float, float, float]]:
    """Per (run, bin) cell of one feature and channel: (feature, samples, mean, Poisson
    bootstrap standard error over the run's cycles). ``s``/``n``: residual sums and
    counts per (block, bin); ``w``: bootstrap weights per block; ``blk_run``: each
    block's run. Cells with fewer than 20 samples or no spread are left out."""
    out = []
    for r in np.unique(blk_run):
        sel = blk_run == r
        tot = n[sel].sum(axis=0)
        keep = np.flatnonzero(tot >= 20)
        if keep.size == 0:
            continue
        sr, nr = s[sel][:, keep], n[sel][:, keep]
        wn = w[:, sel] @ nr
        with np.errstate(invalid="ignore", divide="ignore"):
            boot = np.where(wn > 0, (w[:, sel] @ sr) / wn, np.nan)
        mean = sr.sum(axis=0) / tot[keep]
        n_ok = np.isfinite(boot).sum(axis=0)
        se = np.full(keep.size, np.nan)
        has = n_ok >= 2  # a bootstrap spread needs two finite replicates
        se[has] = np.nanstd(boot[:, has], axis=0)
        for j in np.flatnonzero(np.isfinite(se) & (se > 0)):
            out.append((feat, float(tot[keep[j]]), float(mean[j]), float(se[j])))
    return out


def edge_lags(prob: NuisanceProblem, theta: np.ndarray, tab: Any,
              window: float = 0.03, max_lag: float = 0.01, step: float = 2.5e-4) -> dict[str, float]:
    """Per channel, the shift δ (s) of the model that best matches the measurement in
    windows of ±``window`` around the command edges (positive: measurement late)."""
    runs, obs = prob.simulate_at(theta)
    preds = prob.predictions(runs, obs)
    lags = np.arange(-max_lag, max_lag + step / 2, step)
    out = {}
    for c in RES_CHANNELS:
        sse = np.zeros(lags.size)
        used = False
        for m, _, pred in zip(prob.ms, runs, preds):
            y = getattr(m, c, None)
            if y is None:
                continue
            period, duty = 1.0 / m.params.frequency, m.params.duty
            ph = np.mod(m.t, period)
            # both sides of the rising edge (phase 0 and the end of the period) and the
            # falling one
            dist = np.minimum(np.minimum(ph, period - ph), np.abs(ph - duty * period))
            near = (dist < window) & np.isfinite(y)
            near &= m.t > window
            if not near.any():
                continue
            used = True
            for k, d in enumerate(lags):
                shifted = np.interp(m.t[near] - d, m.t, pred[c])
                sse[k] += float(np.sum((y[near] - shifted) ** 2))
        if used:
            out[c] = float(lags[np.argmin(sse)])
    return out
