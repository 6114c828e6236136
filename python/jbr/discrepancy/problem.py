"""The fitting problem of the discrepancy workflow: jbr.fit's joint output-error least
squares with the rig's nuisances in the observation model (MODEL.md has none of them):

* a first-order transducer lag, fitted by default as an outer parameter within the
  prior range ``LAG_PRIOR`` (0–5 ms) from ``LAG_START`` (or fixed where the user
  knows it);
* a camera–DAQ time offset per run (searched within ±``MAX_TIME_OFFSET``, 1 ms) and a
  pressure offset per transducer (within ±``MAX_P_OFFSET``), both eliminated inside
  each residual evaluation (variable projection: the time offset by Gauss–Newton on
  the model's velocity, the offsets in closed form), so they never compete with the
  physics for the residual;
* z quantisation (0.8 mm video) enters through the channel weights, not as signal.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .._estimation import Problem
from ..observe import Observation, observed_pressures

__all__ = ["NuisanceProblem", "MAX_TIME_OFFSET", "MAX_P_OFFSET", "LAG_PRIOR", "LAG_START"]

#: s, per-run camera offset searched: the rig's sync prior (±1 ms). A wider search lets
#: the per-run offsets absorb part of a delay effect in z (with ±3 ms, 3 of an 8 ms
#: valve dead time vanished from the camera's edge lag)
MAX_TIME_OFFSET = 1e-3
MAX_P_OFFSET = 5e3  # Pa, transducer zero offset searched (rigs: ±1 kPa)
LAG_PRIOR = (0.0, 5e-3)  # s, transducer lag range searched when it is estimated
LAG_START = 2.5e-3  # s, where its estimate starts (the middle of the prior)


class NuisanceProblem(Problem):
    """:class:`jbr._estimation.Problem` with per-run time offsets and per-transducer pressure
    offsets projected out of every residual evaluation.

    ``p_offsets`` fixed (e.g. estimated on training runs and applied to a held-out run)
    switches the closed-form offset estimate off.
    """

    def __init__(self, *args: Any, p_offsets: dict[str, float] | None = None, **kw: Any):
        super().__init__(*args, **kw)
        self.fixed_p_offsets = p_offsets
        self.last_time_offsets = np.zeros(len(self.ms))
        self.last_p_offsets: dict[str, float] = {}
        # per run, the samples with a position and their times and positions: the time
        # offset's Gauss-Newton fits those at every residual evaluation
        self._z_ok = []
        for m in self.ms:
            ok = np.isfinite(m.z)
            self._z_ok.append((np.asarray(m.t)[ok], np.asarray(m.z)[ok]))

    def predictions(self, runs: list[Any], obs: Observation) -> list[dict[str, np.ndarray]]:
        """Per run: the observed channels as the instruments would show them, with the
        run's time offset and the pressure offsets fitted."""
        preds = []
        for i, (m, tr) in enumerate(zip(self.ms, runs)):
            if not tr.success:
                raise FloatingPointError(tr.message)
            pred = observed_pressures(tr, m.t, obs.lag)
            # time offset: Gauss-Newton on z(t - d) ~ z_meas, d in [-MAX, MAX]
            t_ok, z_ok = self._z_ok[i]
            d = 0.0
            for _ in range(3):
                tq = t_ok - d
                zs = np.interp(tq, tr.t, tr.z)
                vs = np.interp(tq, tr.t, tr.v)
                den = float(vs @ vs)
                if den <= 0:
                    break
                d = min(max(d + float((zs - z_ok) @ vs) / den, -MAX_TIME_OFFSET),
                        MAX_TIME_OFFSET)
            pred["z"] = np.interp(m.t - d, tr.t, tr.z)
            pred["v"] = np.interp(m.t - d, tr.t, tr.v)
            self.last_time_offsets[i] = d
            preds.append(pred)
        offs = self.fixed_p_offsets
        if offs is None:
            offs = {}
            for c in ("p_lower", "p_upper"):
                num, den = 0.0, 0
                for m, pred in zip(self.ms, preds):
                    y = getattr(m, c, None)
                    if y is not None:
                        num += float(np.sum(y - pred[c]))
                        den += y.size
                offs[c] = float(np.clip(num / den, -MAX_P_OFFSET, MAX_P_OFFSET)) if den else 0.0
        for pred in preds:
            for c in ("p_lower", "p_upper"):
                pred[c] = pred[c] + offs.get(c, 0.0)
        self.last_p_offsets = dict(offs)
        return preds

    def _residual_of(self, runs: list[Any], obs: Observation) -> np.ndarray:
        preds = self.predictions(runs, obs)
        out = []
        for i, c, mask, sigma in self.blocks:
            y = getattr(self.ms[i], c)
            out.append((preds[i][c][mask] - y[mask]) / sigma)
        return np.concatenate(out)

    def simulate_at(self, theta: Sequence[float]) -> tuple[list[Any], Observation]:
        (runs, obs), = self._simulate([np.asarray(theta, float)])
        return runs, obs
