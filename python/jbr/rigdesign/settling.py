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

__all__ = ["SettleStats", "settled_grid", "SETTLED", "UNSETTLED"]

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

    ``runs``: runs at the map's cycles; ``continued``: of those, runs unsettled there
    and continued; ``settled_at``: equivalent run length (cycles, as a single run
    from rest) -> runs first settled there (period-1 or period-2), the map's own
    cycles included; ``unsettled``: runs still unsettled at the maximum;
    ``continuation_runs``: continuation simulations, each ``step + 1`` cycles long;
    ``restarted``: of those, runs simulated again from rest for the longer length
    because their state could not be carried (supply droop, tube delay, or the spool
    not at rest at the cycle's end); ``cycles``: simulated cycles of all runs, the
    continuations included."""

    runs: int = 0
    continued: int = 0
    settled_at: dict[int, int] = field(default_factory=dict)
    unsettled: int = 0
    continuation_runs: int = 0
    restarted: int = 0
    cycles: float = 0.0

    def __add__(self, other: SettleStats) -> SettleStats:
        at = dict(self.settled_at)
        for k, v in other.settled_at.items():
            at[k] = at.get(k, 0) + v
        return SettleStats(self.runs + other.runs, self.continued + other.continued,
                           dict(sorted(at.items())), self.unsettled + other.unsettled,
                           self.continuation_runs + other.continuation_runs,
                           self.restarted + other.restarted, self.cycles + other.cycles)

    def as_dict(self) -> dict[str, Any]:
        return {"runs": self.runs, "continued": self.continued,
                "settled_at_cycles": {str(k): v for k, v in self.settled_at.items()},
                "unsettled_at_max": self.unsettled,
                "continuation_runs": self.continuation_runs, "restarted": self.restarted,
                "cycles_simulated": self.cycles}


def _carries_state(p: Params) -> bool:
    """Whether (z, v, p_L, p_U) is the rig's whole state at a cycle boundary (no supply
    droop's p_s, no tube delay's flow history)."""
    return not (p.supply_volume > 0 and p.supply_area > 0) and not p.tube_delay


def settled_grid(params: Sequence[Params], *, n_cycles: int, n_measure: int, step: int,
                 max_cycles: int, desc: str, **run: Any) -> tuple[dict[str, np.ndarray],
                                                                    SettleStats]:
    """Metrics of ``params`` (as :func:`jbr.sweep.run_grid`) with unsettled runs
    continued until they settle or reach ``max_cycles``.

    Every run first simulates ``n_cycles`` (+ 1) cycles. The runs classified
    "unsettled" are continued, all in one batched call per round, from their state at
    the end of their last simulated cycle for ``step`` (+ 1) more cycles, and their
    metrics replaced by those of the continuation's measured cycles: after ``r`` rounds
    a run's figures are those of a single run from rest of ``n_cycles + r (step + 1)``
    cycles (the same cycles measured, to rounding: the state is taken at the last
    output sample before the boundary and the valve schedule shifted by the gap, see
    :func:`jbr.sweep.run_grid`'s ``lead``). Runs whose state cannot be carried are
    simulated again from rest for that length instead. Rounds stop when no run is
    unsettled or the next would exceed ``max_cycles``.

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

    Returns
    -------
    (dict, SettleStats)
        run_grid's arrays plus ``cycles`` (the equivalent run length of each run's
        figures), and what the check did.
    """
    if not n_measure <= step:
        raise ValueError(f"step={step!r}: must be at least n_measure={n_measure} cycles")
    if max_cycles < n_cycles:
        raise ValueError(f"max_cycles={max_cycles!r}: must be at least n_cycles={n_cycles}")
    plist = list(params)
    n = len(plist)
    out = run_grid(plist, n_cycles=n_cycles, n_measure=n_measure, keep_state=True,
                   desc=desc, **run)
    cycles = np.full(n, n_cycles, dtype=np.int64)
    sim_cycles = float(n * (n_cycles + 1))
    first = (out["steady"] == UNSETTLED)
    settled_at: dict[int, int] = {}
    n_settled0 = int(np.isin(out["steady"], SETTLED).sum())
    if n_settled0:
        settled_at[n_cycles] = n_settled0
    n_cont = n_restart = 0
    rnd = 0
    while True:
        todo = np.flatnonzero(out["steady"] == UNSETTLED)
        length = n_cycles + (rnd + 1) * (step + 1)
        if not todo.size or length > max_cycles:
            break
        rnd += 1
        keep = np.array([_carries_state(plist[i]) and out["spool_end"][i] == 0.0
                         for i in todo], dtype=bool)
        parts = []
        if keep.any():
            idx = todo[keep]
            parts.append((idx, run_grid([plist[i] for i in idx], n_cycles=step,
                                        n_measure=n_measure, y0=out["y_end"][idx],
                                        lead=out["t_before_end"][idx], keep_state=True,
                                        desc=f"{desc}: settling {rnd}", **run)))
            sim_cycles += idx.size * (step + 1)
        if (~keep).any():
            idx = todo[~keep]
            parts.append((idx, run_grid([plist[i] for i in idx], n_cycles=length,
                                        n_measure=n_measure, keep_state=True,
                                        desc=f"{desc}: settling {rnd} (from rest)", **run)))
            sim_cycles += idx.size * (length + 1)
            n_restart += idx.size
        n_cont += todo.size
        for idx, res in parts:
            for k, v in res.items():
                out[k][idx] = v
        cycles[todo] = length
        now = int(np.isin(out["steady"][todo], SETTLED).sum())
        if now:
            settled_at[length] = settled_at.get(length, 0) + now
    out["cycles"] = cycles
    stats = SettleStats(runs=n, continued=int(first.sum()), settled_at=settled_at,
                        unsettled=int((out["steady"] == UNSETTLED).sum()),
                        continuation_runs=n_cont, restarted=n_restart, cycles=sim_cycles)
    return out, stats
