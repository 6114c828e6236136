"""The result of :func:`jbr.design`: every design's figures, ranked, with why each one
failed where it did; plots and the HTML report are drawn by :mod:`.report`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..params import PSI
from .catalogue import Design
from .evaluation import Duty, Judgement, Search, Uncertainty, objective_value
from .settling import SettleStats

__all__ = ["DesignResult", "STAGES"]

#: How far a design got, best first (its tier in the ranking).
STAGES = ("robust", "uncertainty", "nominal feasible", "nominal infeasible", "screened out",
          "not simulated")


@dataclass(frozen=True)
class DesignResult:
    """Designs ranked for a duty. ``status`` is ``"found"`` when a design meets the
    duty (robustly, if the uncertainty stage ran), ``"nominal only"`` when designs meet
    it at nominal parameters but none with the asked confidence, ``"none"`` when no
    design meets it (``table()`` says by how much each missed). ``settling`` says,
    per stage, how many runs the settling check continued and to how many cycles
    (:class:`.settling.SettleStats`; :attr:`settled` over all stages)."""

    designs: tuple[Design, ...]
    duty: Duty
    search: Search
    objective: str
    confidence: float
    ranking: tuple[int, ...]
    rows: dict[int, dict[str, Any]]
    nominal: dict[int, Judgement]
    per_sample: dict[int, list[Judgement]]
    samples: np.ndarray
    uncertainty: Uncertainty | None
    n_simulations: dict[str, int]
    settling: dict[str, SettleStats]
    elapsed_s: float
    estimate_s: float
    p_range: tuple[float, float]
    status: str = field(default="none")

    @classmethod
    def build(cls, **kw: Any) -> DesignResult:
        rows, duty, conf, obj = kw["rows"], kw["duty"], kw["confidence"], kw["objective"]
        for r in rows.values():
            if r["stage"] == "uncertainty":
                r["tier"] = 0 if r["p_meet"] >= conf else 1
            elif r["stage"] == "nominal":
                r["tier"] = 2 if r["feasible"] else 3
            else:
                r["tier"] = 4 if r["stage"] == "screened out" else 5

        def key(i: int) -> tuple:
            r = rows[i]
            if r["tier"] in (0, 2):
                return (r["tier"], 0.0, objective_value(r, obj, duty))
            if r["tier"] == 1:
                return (1, -r["p_meet"], objective_value(r, obj, duty))
            if r["tier"] == 3:
                return (3, r["miss_psig"], -np.nanmin([r.get("impact", 0.0), 0.0]))
            return (r["tier"], -r.get("best_a_mix_screen", 0.0), 0.0)

        ranking = tuple(sorted(rows, key=lambda i: (key(i), i)))
        tiers = {rows[i]["tier"] for i in rows}
        status = "found" if (0 in tiers or (2 in tiers and not kw["per_sample"])) else (
            "nominal only" if tiers & {1, 2} else "none")
        return cls(ranking=ranking, status=status, **kw)

    # ------------------------------------------------------------------ access
    @property
    def best(self) -> Design | None:
        """The first-ranked design when one meets the duty, else None."""
        return self.designs[self.ranking[0]] if self.status != "none" else None

    def table(self) -> Any:
        """One row per design, ranked (pandas DataFrame): the parts, the valve as the
        model sees it (cf, iso_b), the stage reached, feasibility, the highest robust
        pressure (psig), margin below the supply, mean air (NL/min), largest impact
        (m/s), the longest run its nominal figures needed to settle (cycles), probability of meeting the duty, the pressure that meets it with the
        asked confidence, and why it failed where it did."""
        import pandas as pd

        out = []
        for rank, i in enumerate(self.ranking, start=1):
            d, r = self.designs[i], self.rows[i]
            p_req = r.get("p_required", np.nan)
            out.append({
                "rank": rank, "design": d.name, "cylinder": d.cylinder.name,
                "bore_in": d.params.bore / 0.0254, "stroke_in": d.params.stroke / 0.0254,
                "rod_in": d.params.rod_d / 0.0254, "n_rods": d.params.n_rods,
                "tube": d.tube.name, "tube_d_mm": d.params.tube_d * 1e3,
                "tube_l_m": d.params.tube_l, "valve": d.valve.name,
                "C_dm3_s_bar": d.valve.C / 1e-8, "b": d.valve.b, "cf": d.params.cf,
                "iso_b": d.params.iso_b, "stage": STAGES[r["tier"]],
                "feasible_nominal": bool(r.get("feasible", False)),
                "p_required_psig": p_req / PSI,
                "margin_psig": (self.duty.supply - p_req) / PSI,
                "air_nlpm_mean": r.get("air", np.nan),
                "impact_max_m_s": r.get("impact", np.nan),
                "cycles_max": (int(self.nominal[i].per_point["cycles"].max())
                               if i in self.nominal else np.nan),
                "p_meet": r.get("p_meet", np.nan),
                f"p_{round(100 * self.confidence)}_psig": r.get("p_confident", np.nan) / PSI,
                "why": r["why"] or ("; ".join(d.notes) if d.notes else ""),
            })
        return pd.DataFrame(out)

    def params_of(self, rank: int = 1) -> Any:
        """The rig (:class:`jbr.Params`) of the design ranked ``rank`` (1 = best);
        ``.to_toml(path)`` writes its rig file."""
        return self.designs[self.ranking[rank - 1]].params

    def duty_map(self, rank: int = 1) -> dict[str, np.ndarray]:
        """Per duty point (frequency × load) of a mapped design: robust pressure
        (psig), air (NL/min), impact speed (m/s), the steady class code."""
        i = self.ranking[rank - 1]
        if i not in self.nominal:
            raise ValueError(f"design ranked {rank} ({self.designs[i].name!r}) was not "
                             f"mapped: {self.rows[i]['why']}")
        shape = (len(self.duty.frequencies), len(self.duty.loads))
        pp = self.nominal[i].per_point
        return {"p_robust_psig": (pp["p_robust"] / PSI).reshape(shape),
                "air_nlpm": pp["air_nlpm"].reshape(shape),
                "impact_speed": pp["impact_speed"].reshape(shape),
                "steady": pp["steady"].reshape(shape)}

    # ------------------------------------------------------------------ rendering
    def pareto(self, ax: Any = None) -> Any:
        """Mean air consumption (NL/min) against the highest robust pressure needed
        (psig) of every mapped design, the Pareto front joined, the supply marked."""
        from . import report

        return report.pareto(self.table(), self.duty.supply / PSI, ax=ax)

    def plot_maps(self, top: int = 3) -> Any:
        """Robust pressure over the duty for the ``top`` mapped designs."""
        from . import report

        ranks = [k + 1 for k, i in enumerate(self.ranking) if i in self.nominal][:top]
        return report.duty_maps([(self.designs[self.ranking[k - 1]].name, self.duty_map(k))
                                 for k in ranks], self.duty.frequencies, self.duty.loads,
                                self.duty.supply / PSI)

    def summary(self) -> str:
        n = self.n_simulations
        head = {"found": "a design meets the duty", "nominal only":
                "designs meet the duty at nominal parameters, none with the asked confidence",
                "none": "no design meets the duty"}[self.status]
        best = self.best
        lines = [f"DesignResult({head}; {len(self.designs)} designs, "
                 f"{sum(n.values())} simulations: screen {n['screen']}, nominal "
                 f"{n['nominal']}, uncertainty {n['uncertainty']}; {self.elapsed_s:.1f} s)"]
        st = self.settled
        if st.runs:
            at = ", ".join(f"{v} at {k}" for k, v in st.settled_at.items())
            lines.append(f"  settling: {st.continued} of {st.runs} runs unsettled at "
                         f"{self.search.n_cycles} cycles were continued "
                         f"({st.continuation_runs} continuation runs, {st.restarted} from "
                         f"rest); settled (period-1 or -2): {at} cycles; "
                         f"{st.unsettled} still unsettled at {self.search.max_cycles}, "
                         f"{st.not_needed} left unsettled (no decision rests on them)")
        if best is not None:
            r = self.rows[self.ranking[0]]
            lines.append(f"  best: {best.name}: needs {r['p_required'] / PSI:.4g} psig of "
                         f"{self.duty.supply / PSI:.4g}, {r['air']:.4g} NL/min mean air"
                         + (f", meets the duty in {100 * r['p_meet']:.0f} % of samples"
                            if "p_meet" in r else ""))
        return "\n".join(lines)

    __repr__ = summary

    def _repr_html_(self) -> str:
        from .. import _repr_html

        t = self.table().head(10)
        rows = [[r.design, r.stage, r.p_required_psig, r.air_nlpm_mean, r.p_meet, r.why]
                for r in t.itertuples()]
        return _repr_html.table(self.summary().splitlines()[0], rows,
                                ["design", "stage", "p needed (psig)", "air (NL/min)",
                                 "P(meets)", "why"])

    def report(self, out_dir: str | Path) -> Path:
        """A self-contained ``index.html`` in ``out_dir``: settings, the ranked table,
        the Pareto front, the duty maps of the top designs, and each valve's
        conversion (MODEL.md §4.2). Returns the path."""
        from . import report

        return report.html(self, Path(out_dir))

    @property
    def settled(self) -> SettleStats:
        """The settling check over all stages (:attr:`settling` has it per stage)."""
        total = SettleStats()
        for st in self.settling.values():
            total = total + st
        return total

    @property
    def settings(self) -> dict[str, Any]:
        d, s = self.duty, self.search
        return {"loads_kg": list(d.loads), "frequencies_hz": list(d.frequencies),
                "supply_psig": d.supply / PSI, "a_target": d.a_target,
                "impact_limit_m_s": d.impact_limit, "band_psig": d.band / PSI,
                "p_range_psig": [v / PSI for v in self.p_range],
                "resolution_psig": s.resolution / PSI, "tol_psig": s.tol / PSI,
                "screen_resolution_psig": s.screen_resolution / PSI,
                "drop_margin": s.drop_margin, "n_cycles": s.n_cycles,
                "n_measure": s.n_measure, "settle_step": s.settle_step,
                "max_cycles": s.max_cycles,
                "settling": {k: v.as_dict() for k, v in self.settling.items()},
                "objective": self.objective, "confidence": self.confidence,
                "n_samples": int(self.samples.shape[0]),
                "uncertain": list(self.uncertainty.names) if self.uncertainty else [],
                "elapsed_s": self.elapsed_s, "estimate_s": self.estimate_s,
                "n_simulations": dict(self.n_simulations)}


def _finite(x: float) -> bool:
    return isinstance(x, float) and math.isfinite(x)
