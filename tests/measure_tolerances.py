"""Measure what the tolerances of test_independent.py are set from, at the kernel's
DEFAULT_DT, and print the tables to paste there (issue 12: 3x the measured error).

    python tests/measure_tolerances.py [--jobs 2]

MEASURED (kernel vs reference_model.solve over 3 cycles: z, v, p, a off the stops, a
in contact), MEASURED_SAME (vs rk4_kink_solve, the kernel's step plan on the reference
RHS: z, v, p, a), GRID_MEASURED (step_plan="grid" at GRID_DT/4 and the step plan at dt,
max |Δz| vs the reference) and METRIC_MEASURED (the §9 metrics over 13 cycles). Run it
after a change of the kernel's numerics or of its default dt, never to loosen a test
that fails for a physics reason.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _g(x: float) -> str:
    return f"{x:.3g}"


def measure(name: str) -> tuple[str, tuple, tuple, tuple]:
    import jbr
    import test_independent as ti

    p = ti._params(name)
    k, r, q = ti._kernel(name), ti._reference(name), ti._reference_rk4(name)
    dp = max(np.abs(k.p_lower - r["p_lower"]).max(), np.abs(k.p_upper - r["p_upper"]).max(),
             np.abs(k.p_supply - r["p_supply"]).max() if r["p_supply"] is not None else 0.0)
    contact = ti._contact(p, k.z, r["z"])
    da = np.abs(k.a - r["a"])
    meas = (np.abs(k.z - r["z"]).max(), np.abs(k.v - r["v"]).max(), dp,
            np.where(~contact, da, 0.0).max(), np.where(contact, da, 0.0).max())
    dps = max(np.abs(k.p_lower - q["p_lower"]).max(), np.abs(k.p_upper - q["p_upper"]).max(),
              np.abs(k.p_supply - q["p_supply"]).max() if q["p_supply"] is not None else 0.0)
    same = (np.abs(k.z - q["z"]).max(), np.abs(k.v - q["v"]).max(), dps,
            np.abs(k.a - q["a"]).max())
    km, rm_ = ti._metrics_pair(name)
    met = tuple(abs(getattr(km, f) - getattr(rm_, f)) for f in ti.METRIC_FIELDS)
    met += (abs(km.air_mass - rm_.air_mass) / abs(rm_.air_mass),)
    counts = [(f, getattr(km, f), getattr(rm_, f)) for f in ("impacts_bottom", "impacts_top", "steady")
              if getattr(km, f) != getattr(rm_, f)]
    if counts:
        print(f"# {name}: metric counts differ: {counts}", file=sys.stderr)
    grid = None
    if name in ti.GRID_MEASURED:
        ref = ti._reference(name)
        t_end = ti._t_end(p)
        g4 = jbr.simulate(p, t_end=t_end, dt=ti.GRID_DT / 4, sample_dt=ti.SAMPLE_DT,
                          step_plan="grid")
        grid = (np.abs(g4.z - ref["z"]).max(), meas[0])
    return name, meas, same, met, grid


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    import test_independent as ti

    with ProcessPoolExecutor(args.jobs) as ex:
        rows = list(ex.map(measure, list(ti.CASES)))
    print(f"# DEFAULT_DT = {ti.DT:g}")
    for title, idx in (("MEASURED", 1), ("MEASURED_SAME", 2), ("METRIC_MEASURED", 3)):
        print(f"{title} = {{")
        for row in rows:
            print(f'    "{row[0]}": (' + ", ".join(_g(x) for x in row[idx]) + "),")
        print("}")
    print("GRID_MEASURED = {" + ", ".join(f'"{r[0]}": ({_g(r[4][0])}, {_g(r[4][1])})'
                                        for r in rows if r[4] is not None) + "}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
