"""The settling check of design evaluation: runs that are still "unsettled" (MODEL.md
§9's steady-state class) after the map's cycles are continued from their final state,
in batches, for more cycles up to a stated maximum, and classified again.

MODEL.md's defaults (12 cycles, metrics of the last 5) stay the defaults of
:func:`jbr.metrics` and :func:`jbr.operating_map`; at 12 cycles the transient has not
died out at most points above about 5 Hz (8 Hz / 3 kg settles by cycle 15–20), and a
design tool must not reject a rig, nor accept one, on the figures of a transient."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..metrics import STEADY_CLASSES
from ..params import Params
from ..sweep import run_grid

__all__ = ["SettleStats", "Settler", "settled_grid", "SETTLED", "UNSETTLED"]

UNSETTLED = STEADY_CLASSES.index("unsettled")
#: The classes a design accepts as a repeatable motion: period-1 and period-2. A stable
#: period-2 motion (the even and the odd cycles each repeat to 5 %, MODEL.md §9) is the
#: same two cycles over and over: the rig does the same thing every two cycles, its
#: mean peaks and air are steady, and a map made from it is reproducible on the rig. An
#: "unsettled" run after the maximum has no repeatable motion to design on (a drifting
#: transient, or a longer period such as the period-4 motions found above 6 Hz).
SETTLED = (STEADY_CLASSES.index("periodic"), STEADY_CLASSES.index("period-2"))


@dataclass(frozen=True)
class SettleStats:
    """What the settling check did in one stage of a design run.

    ``runs``: runs at the map's cycles; ``continued``: runs continued at least once
    (unsettled there, and a decision depends on them); ``settled_at``: equivalent run
    length (cycles, as one run from rest) -> runs settled (period-1 or period-2) with
    figures of that length, the map's own cycles included; ``unsettled``: runs still
    unsettled at the maximum; ``not_needed``: runs left unsettled short of the
    maximum because no decision depends on them (a pressure above a robust band that
    already holds); ``continuation_runs``: continuation simulations, each ``step + 1``
    cycles long; ``restarted``: of those, runs simulated again from rest for the
    longer length because their state could not be carried (supply droop, tube delay,
    or the spool not at rest at the cycle's end); ``cycles``: simulated cycles of all
    runs, the continuations included."""

    runs: int = 0
    continued: int = 0
    settled_at: dict[int, int] = field(default_factory=dict)
    unsettled: int = 0
    not_needed: int = 0
    continuation_runs: int = 0
    restarted: int = 0
    cycles: float = 0.0

    def __add__(self, other: SettleStats) -> SettleStats:
        at = dict(self.settled_at)
        for k, v in other.settled_at.items():
            at[k] = at.get(k, 0) + v
        return SettleStats(self.runs + other.runs, self.continued + other.continued,
                           dict(sorted(at.items())), self.unsettled + other.unsettled,
                           self.not_needed + other.not_needed,
                           self.continuation_runs + other.continuation_runs,
                           self.restarted + other.restarted, self.cycles + other.cycles)

    def as_dict(self) -> dict[str, Any]:
        return {"runs": self.runs, "continued": self.continued,
                "settled_at_cycles": {str(k): v for k, v in self.settled_at.items()},
                "unsettled_at_max": self.unsettled, "not_needed": self.not_needed,
                "continuation_runs": self.continuation_runs, "restarted": self.restarted,
                "cycles_simulated": self.cycles}


def _carries_state(p: Params) -> bool:
    """Whether (z, v, p_L, p_U) is the rig's whole state at a cycle boundary (no supply
    droop's p_s, no tube delay's flow history)."""
    return not (p.supply_volume > 0 and p.supply_area > 0) and not p.tube_delay


class Settler:
    """Runs of ``params`` whose unsettled ones are continued round by round.

    The first runs simulate ``n_cycles`` (+ 1) cycles. :meth:`round` continues the
    runs asked, all in one batched call, from their state at the end of their last
    simulated cycle for ``step`` (+ 1) more cycles, and replaces their metrics by those
    of the continuation's measured cycles: after ``r`` rounds a run's figures are those
    of a single run from rest of ``n_cycles + r (step + 1)`` cycles (the same cycles
    measured, to rounding: the state is taken at the last output sample before the
    boundary and the valve schedule shifted by the gap, see :func:`jbr.sweep.run_grid`'s
    ``lead``). Runs whose state cannot be carried are simulated again from rest for
    that length instead. ``out`` holds run_grid's arrays plus ``cycles`` (the
    equivalent run length of each run's figures).

    Parameters
    ----------
    params : sequence of Params
        One rig per run, each at its frequency, load and feed pressure.
    n_cycles, n_measure : int
        The first runs' cycles and the measured cycles of every run (MODEL.md §9).
    step : int
        Cycles added per round (at least ``n_measure``).
    max_cycles : int
        Longest equivalent run, cycles (``n_cycles``: no continuation).
    desc : str
        Progress-bar label.
    **run
        ``dt``, ``fps``, ``threads``, ``executor``, ``progress`` for
        :func:`jbr.sweep.run_grid`.
    """

    def __init__(self, params: Sequence[Params], *, n_cycles: int, n_measure: int, step: int,
                 max_cycles: int, desc: str, **run: Any) -> None:
        if not n_measure <= step:
            raise ValueError(f"step={step!r}: must be at least n_measure={n_measure} cycles")
        if max_cycles < n_cycles:
            raise ValueError(f"max_cycles={max_cycles!r}: must be at least n_cycles="
                             f"{n_cycles}")
        self.params = list(params)
        self.n_cycles, self.n_measure, self.step, self.max_cycles = (n_cycles, n_measure,
                                                                     step, max_cycles)
        self.desc, self.run = desc, run
        n = len(self.params)
        self.out = run_grid(self.params, n_cycles=n_cycles, n_measure=n_measure,
                            keep_state=True, desc=desc, **run)
        self.out["cycles"] = np.full(n, n_cycles, dtype=np.int64)
        self.touched = np.zeros(n, dtype=bool)
        self.rounds = self.continuation_runs = self.restarted = 0
        self.sim_cycles = float(n * (n_cycles + 1))

    def open(self) -> np.ndarray:
        """Runs still unsettled with a round left before the maximum (bool per run)."""
        return ((self.out["steady"] == UNSETTLED)
                & (self.out["cycles"] + self.step + 1 <= self.max_cycles))

    def round(self, which: np.ndarray) -> None:
        """Continue the runs ``which`` (indices, each :meth:`open`) one round."""
        which = np.asarray(which, dtype=np.int64)
        if not which.size:
            return
        self.rounds += 1
        out, plist, step = self.out, self.params, self.step
        keep = np.array([_carries_state(plist[i]) and out["spool_end"][i] == 0.0
                         for i in which], dtype=bool)
        parts = []
        if keep.any():
            idx = which[keep]
            parts.append((idx, run_grid([plist[i] for i in idx], n_cycles=step,
                                        n_measure=self.n_measure, y0=out["y_end"][idx],
                                        lead=out["t_before_end"][idx], keep_state=True,
                                        desc=f"{self.desc}: settling {self.rounds}",
                                        **self.run)))
            self.sim_cycles += idx.size * (step + 1)
        for length in np.unique(out["cycles"][which[~keep]] + step + 1):
            idx = which[~keep][out["cycles"][which[~keep]] + step + 1 == length]
            parts.append((idx, run_grid([plist[i] for i in idx], n_cycles=int(length),
                                        n_measure=self.n_measure, keep_state=True,
                                        desc=f"{self.desc}: settling {self.rounds} "
                                             "(from rest)", **self.run)))
            self.sim_cycles += idx.size * (length + 1)
            self.restarted += idx.size
        self.continuation_runs += which.size
        self.touched[which] = True
        length = out["cycles"][which] + step + 1
        for idx, res in parts:
            for k, v in res.items():
                out[k][idx] = v
        out["cycles"][which] = length

    def stats(self) -> SettleStats:
        out = self.out
        ok = np.isin(out["steady"], SETTLED)
        lengths, counts = np.unique(out["cycles"][ok], return_counts=True)
        uns = out["steady"] == UNSETTLED
        return SettleStats(runs=len(self.params), continued=int(self.touched.sum()),
                           settled_at={int(k): int(v) for k, v in zip(lengths, counts)},
                           unsettled=int((uns & ~self.open()).sum()),
                           not_needed=int((uns & self.open()).sum()),
                           continuation_runs=self.continuation_runs,
                           restarted=self.restarted, cycles=self.sim_cycles)


def settled_grid(params: Sequence[Params], **kw: Any) -> tuple[dict[str, np.ndarray],
                                                              SettleStats]:
    """Metrics of ``params`` (as :func:`jbr.sweep.run_grid`) with every unsettled run
    continued until it settles or reaches ``max_cycles``: :class:`Settler` (the same
    keywords) with a round for every open run until none is left.

    Returns
    -------
    (dict, SettleStats)
        run_grid's arrays plus ``cycles`` (the equivalent run length of each run's
        figures), and what the check did.
    """
    st = Settler(params, **kw)
    while (todo := np.flatnonzero(st.open())).size:
        st.round(todo)
    return st.out, st.stats()
