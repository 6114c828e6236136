"""Benchmark of issue 4: fit the four empirical parameters to 6 runs of 12 cycles each
(target: under 60 s on this machine). Checks its answer: the truth is recovered."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
sys.path.insert(0, str(HERE))

import jbr  # noqa: E402
from _results import on_machine, write_section  # noqa: E402
from jbr._estimation import FINE_DT  # noqa: E402
from jbr.simulate import default_dt  # noqa: E402
from synthetic import OPERATING_POINTS, TRUE_RIG, make_runs  # noqa: E402

FREE = ("cf", "lv", "fric_beta", "fric_alpha")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--section", default="fit",
                    help="RESULTS.md section (another name, e.g. fit-zen5, keeps a second "
                         "machine's run beside the first)")
    ap.add_argument("--no-write", action="store_true", help="print, do not write RESULTS.md")
    args = ap.parse_args(argv)
    runs = make_runs(points=OPERATING_POINTS[:6], n_cycles=12, seed=0)
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    res = jbr.fit(runs, observation=jbr.Observation(lag=2e-3), n_starts=3, progress=False)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    load1 = os.getloadavg()[0]
    rows = []
    for n in FREE:
        true = getattr(TRUE_RIG, n)
        err = res.values[n] - true
        rows.append(f"| {n} | {true:g} | {res.values[n]:.5g} | {res.stderr[n]:.2g} | "
                    f"{err / res.stderr[n]:+.2f} |")
        assert abs(err) <= 0.05 * abs(true), (n, res.values[n], true)
    body = "\n".join([
        "## Fitting (issue 4)",
        "",
        f"Four empirical parameters fitted jointly to 6 synthetic runs of 12 cycles each "
        f"(0.8 mm position rounding, 0.5 kPa pressure noise, 2 ms transducer lag), 3 starts: "
        f"**{elapsed:.1f} s** wall (target < 60 s), {cpu:.1f} s of CPU (all threads; the "
        f"machine is shared, so the CPU time is the comparable figure), "
        f"{res.n_simulations} simulations, RK4 step {default_dt(FINE_DT):g} s (the default for "
        f"the fit's {FINE_DT:g} s output grid), load average "
        f"{load0:.2f} at start and {load1:.2f} at end.",
        "",
        "| parameter | truth | fitted | std err | (fitted − truth)/se |",
        "|---|---|---|---|---|",
        *rows,
    ])
    if args.section != "fit":  # a second machine's run: its heading names the machine
        body = on_machine(body)
    if not args.no_write:
        write_section(args.section, body)
    print(body)


if __name__ == "__main__":
    main()
