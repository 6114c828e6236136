"""Engine benchmark: the issue 11 targets, then the issue 2 tables, with baselines.

Issue 11 (first, ``--issue11-only`` for just these): the kernel at its default dt
(``DEFAULT_DT``, steps landing on the valve law's kinks) is checked against the tight
independent reference (``tests/reference_model.solve`` at rtol 1e-11) over 13 cycles of
every ``tests/test_independent.py`` case (target max |Δz| ≤ 1 µm, |Δp| ≤ 50 Pa), and in
the same run: (1) the CPU cost of a standard run (default rig, 12+1 cycles) in a batch of
512 against the numba ``@njit`` loop at dt = 2e-5 (target ≤ 1.5 ms, ≥ 20×); (2) a single
``jbr.simulate(jbr.Params())`` (target ≤ 5 ms wall) and batches of 1..8 against the numba
``prange`` loop (never slower); (3) steps per second per core at the fixed dt = 2e-5 with
no step changes (``step_plan="grid"``; target ≥ 1.2×10^7), and the §7 step plan at the
same dt for comparison.

Issue 2 (after): for the default rig simulated for 12 cycles at dt = 2e-5 s, the
single-run time, the batch throughput for batch sizes 1, 8, 64, 512 and 1 and 2 threads,
and the ratio to the two baselines of ``baselines.py`` (numba, SciPy ``solve_ivp`` on a
Python RHS), each first checked against ``jbr.simulate``. Everything goes to the
``engine`` section of ``bench/RESULTS.md``.

    python bench/bench_engine.py                  # full run (~6-10 min), writes RESULTS.md
    python bench/bench_engine.py --issue11-only   # the issue 11 part only
    python bench/bench_engine.py --quick          # fewer repeats, batch of 128, no write
    pytest bench/bench_engine.py --benchmark-only

Timings are wall-clock and CPU (``time.process_time``, all threads), medians and best
of several repeats (the machine is shared). The kernel integrates blocks of
``jbr._core.N_WIDE_LANES`` = 16 runs while every thread still gets one, then the
narrowest of 8, 4, 2 or 1 lanes that still gives each thread a block; a single run is a
1-lane block (the kernel's own exp lane by lane with explicit fused multiply-adds, Eigen's
log in a 2-lane packet, and the build without FMA contraction, so that every width gives
the same bits: lanes.hpp, CMakeLists.txt).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import jbr
from jbr.simulate import DEFAULT_DT

sys.path.insert(0, str(Path(__file__).parent))
import baselines as B

DT = 2e-5
SAMPLE_DT = 1e-3
N_CYCLES = 12
BATCH_SIZES = (1, 8, 64, 512)
THREADS = (1, 2)
NUMBA_BATCH_SIZES = (1, 8, 64)  # numba's cost per run does not depend on batch size
P0 = jbr.Params()
TARGET_STEPS_PER_CORE = 2e7
TARGET_X_NUMBA = 10.0
TARGET_X_SCIPY = 1000.0
SCIPY_RTOL = 1e-6  # what a user would write; atol left at solve_ivp's default 1e-6
SCIPY_TIGHT = 1e-10  # rtol = atol that matches the kernel's accuracy (see accuracy table)
SCIPY_REF = 1e-11  # rtol = atol of the "exact" reference of the answer checks

# Agreement tolerances (see the section text for why they are what they are)
EARLY_CYCLES = 2  # before the stop impacts amplify rounding-level differences
# m, numba vs kernel, same dt: the kernel lands steps on the valve law's kinks and numba
# straddles them (O(dt²) there), so this is numba's kink error: measured 7.7e-6 m and
# 9.8e-5 of p_in on 5e33593 (it was 1e-8 / 1e-7 when both straddled them)
TOL_EARLY_Z = 2.5e-5
TOL_EARLY_P = 3e-4  # relative to p_in
TOL_FINAL_Z = 1e-4  # m, final z (the issue's 0.1 mm accuracy bound)
TOL_MAX_Z = 2e-4  # m, anywhere in the 12 cycles
TOL_METRIC = 5e-3  # relative, a_up, a_down, a_mix, amplitude (numba)
TOL_METRIC_SCIPY = 2e-2  # relative (a different integrator)


# ----------------------------------------------------------------------------- helpers
def steps_per_run(p: jbr.Params = P0, dt: float = DT, sample_dt: float = SAMPLE_DT,
                  n_cycles: float = N_CYCLES) -> int:
    """RK4 steps jbr.simulate takes: it integrates to the last whole sample."""
    every = round(sample_dt / dt)
    n_samples = math.ceil(n_cycles / p.frequency / sample_dt - 1e-9) + 1
    return (n_samples - 1) * every


def batch(n: int) -> list[jbr.Params]:
    """n runs of the default rig, feed spread over 24-26 psig so lanes differ (a sweep);
    a batch of 1 is the default rig itself. All take the same number of steps."""
    if n == 1:
        return [P0]
    return [P0.replace(p_feed=jbr.psig(24.0 + 2.0 * i / (n - 1))) for i in range(n)]


def timeit(fn, repeats: int) -> tuple[float, float, float]:
    """(best wall, median wall, best CPU) time of fn() over ``repeats`` calls, s. The CPU
    time counts every thread of this process: what it got from a shared machine."""
    ts, cs = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    return min(ts), float(np.median(ts)), min(cs)


def reps_for(estimate_s: float, budget_s: float, lo: int = 1, hi: int = 7) -> int:
    return int(max(lo, min(hi, budget_s // max(estimate_s, 1e-9))))


def as_trajectory(r: dict, p: jbr.Params = P0) -> jbr.Trajectory:
    z0 = np.zeros_like(r["z"])
    return jbr.Trajectory(t=r["t"], z=r["z"], v=r["v"], a=r["a"], p_lower=r["p_lower"],
                          p_upper=r["p_upper"], spool=z0, command=z0, params=p)


def metric_dev(a: jbr.Metrics, b: jbr.Metrics) -> dict[str, float]:
    """Relative deviation of b from a for the §9 metrics that a_mix depends on."""
    return {k: abs(getattr(b, k) - getattr(a, k)) / abs(getattr(a, k))
            for k in ("a_up", "a_down", "a_mix", "amplitude")}


def kernel_revision() -> str:
    """Last commit touching cpp/, and whether cpp/ has uncommitted changes."""
    root = Path(__file__).resolve().parents[1]
    try:
        rev = subprocess.run(["git", "log", "-1", "--format=%h %s", "--", "cpp"], cwd=root,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "cpp"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    if len(rev) > 80:
        rev = rev[:77] + "..."
    return rev + (" (+ uncommitted changes in cpp/)" if dirty else "")


# ----------------------------------------------------------------------------- checks
def check_numba(ref: jbr.Trajectory) -> dict:
    """The numba baseline against jbr.simulate on the default rig (12 cycles)."""
    r = B.simulate_numba(P0, dt=DT, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES)
    early = ref.t <= EARLY_CYCLES / P0.frequency + 1e-12
    p_in = P0.p_atm + P0.p_feed
    out = dict(
        early_z=float(np.max(np.abs(r["z"][early] - ref.z[early]))),
        early_p=float(max(np.max(np.abs(r["p_lower"][early] - ref.p_lower[early])),
                          np.max(np.abs(r["p_upper"][early] - ref.p_upper[early]))) / p_in),
        final_z=float(abs(r["z"][-1] - ref.z[-1])),
        max_z=float(np.max(np.abs(r["z"] - ref.z))),
        metrics=jbr.metrics(as_trajectory(r)),
    )
    out["metric_dev"] = metric_dev(jbr.metrics(ref), out["metrics"])
    out["run"] = r
    out["ok"] = (out["early_z"] <= TOL_EARLY_Z and out["early_p"] <= TOL_EARLY_P
                 and out["final_z"] <= TOL_FINAL_Z and out["max_z"] <= TOL_MAX_Z
                 and max(out["metric_dev"].values()) <= TOL_METRIC)
    return out


def check_scipy(ref: jbr.Trajectory, rtol: float = SCIPY_RTOL, atol: float = 1e-6) -> dict:
    """The SciPy baseline (RK45) against jbr.simulate on the default rig (12 cycles)."""
    r = B.simulate_scipy(P0, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES, rtol=rtol, atol=atol)
    out = dict(final_z=float(abs(r["z"][-1] - ref.z[-1])),
               max_z=float(np.max(np.abs(r["z"] - ref.z))),
               metrics=jbr.metrics(as_trajectory(r)), nfev=int(r["nfev"]))
    out["metric_dev"] = metric_dev(jbr.metrics(ref), out["metrics"])
    out["ok"] = (out["final_z"] <= TOL_FINAL_Z and out["max_z"] <= TOL_MAX_Z
                 and max(out["metric_dev"].values()) <= TOL_METRIC_SCIPY)
    return out


def reference_check(ref: jbr.Trajectory, numba_run: dict, rel: float = 1e-9) -> dict:
    """Who is closer to the exact solution? Both fixed-step solutions against SciPy at
    rtol = atol = SCIPY_REF (adaptive, error-controlled through the stop impacts), and
    how much each moves when p_feed changes by ``rel`` (smoothness in the parameters)."""
    exact = B.simulate_scipy(P0, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES, rtol=SCIPY_REF,
                             atol=SCIPY_REF)
    pp = P0.replace(p_feed=P0.p_feed * (1.0 + rel))
    k2, n2 = jbr.simulate(pp, dt=DT, t_end=N_CYCLES / pp.frequency), B.simulate_numba(pp)
    return dict(
        rel=rel,
        kernel=(float(np.max(np.abs(ref.z - exact["z"]))),
                float(abs(ref.z[-1] - exact["z"][-1]))),
        numba=(float(np.max(np.abs(numba_run["z"] - exact["z"]))),
               float(abs(numba_run["z"][-1] - exact["z"][-1]))),
        sens_kernel=float(np.max(np.abs(k2.z - ref.z))),
        sens_numba=float(np.max(np.abs(n2["z"] - numba_run["z"]))),
    )


def accuracy() -> dict:
    """z error over the first EARLY_CYCLES cycles against the kernel at dt/8 (before the
    stop impacts amplify differences): the kernel at dt and 5·dt, SciPy at two rtols."""
    ref = jbr.simulate(P0, t_end=EARLY_CYCLES / P0.frequency, dt=DT / 8)
    out = {}
    for dt in (DT, 5 * DT):
        tr = jbr.simulate(P0, t_end=EARLY_CYCLES / P0.frequency, dt=dt)
        out[f"jbr RK4, dt = {dt:g} s"] = (float(np.max(np.abs(tr.z - ref.z))),
                                          4 * steps_per_run(dt=dt, n_cycles=EARLY_CYCLES))
    for tol in (SCIPY_RTOL, SCIPY_TIGHT):
        r = B.simulate_scipy(P0, n_cycles=EARLY_CYCLES, rtol=tol, atol=tol)
        out[f"SciPy RK45, rtol = atol = {tol:g}"] = (float(np.max(np.abs(r["z"] - ref.z))),
                                                     int(r["nfev"]))
    return out


# ----------------------------------------------------------------------------- timings
def time_jbr(quick: bool) -> dict:
    s = steps_per_run()
    res = {"steps": s}
    jbr.simulate(P0, dt=DT, t_end=N_CYCLES / P0.frequency)  # warm up
    res["single"] = timeit(lambda: jbr.simulate(P0, dt=DT, t_end=N_CYCLES / P0.frequency),
                           5 if quick else 15)
    res["batch"] = {}
    for n in BATCH_SIZES:
        if quick and n > 64:
            continue
        ps = batch(n)
        for th in THREADS:
            t0 = time.perf_counter()
            jbr.simulate_batch(ps, dt=DT, sample_dt=SAMPLE_DT, t_end=N_CYCLES / P0.frequency, threads=th)
            first = time.perf_counter() - t0
            reps = reps_for(first, 2.0 if quick else 6.0, hi=3 if quick else 5)
            best, med, cpu = timeit(lambda: jbr.simulate_batch(
                ps, dt=DT, sample_dt=SAMPLE_DT, t_end=N_CYCLES / P0.frequency, threads=th),
                                    reps)
            best = min(best, first)
            res["batch"][(n, th)] = dict(best=best, median=med, reps=reps + 1,
                                         per_core=n * s / (best * th), per_cpu=n * s / cpu,
                                         cores=cpu / best,
                                         lanes=sum(jbr._core.block_plan(n, 1)))
    # Python-side overhead: the same 64 runs through the bare kernel entry point
    from jbr.simulate import pack_params

    ps = batch(64)
    packed = pack_params(ps)
    ns = np.full(64, s // round(SAMPLE_DT / DT) + 1, dtype=np.int64)
    every = round(SAMPLE_DT / DT)
    best, _, _ = timeit(lambda: jbr._core.run_batch(packed, DT, every, ns, 1),
                        1 if quick else 2)
    res["core_only_64_1"] = best
    return res


def time_numba(quick: bool) -> dict:
    s = steps_per_run()
    res = {"steps": s}
    B.simulate_numba(P0)  # compile (excluded) and warm up
    B.simulate_numba_batch(batch(2), threads=2)
    res["single"] = timeit(lambda: B.simulate_numba(P0), 3 if quick else 5)
    res["batch"] = {}
    for n in NUMBA_BATCH_SIZES:
        if quick and n > 8:
            continue
        ps = batch(n)
        for th in THREADS:
            best, med, cpu = timeit(lambda: B.simulate_numba_batch(
                ps, dt=DT, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES, threads=th),
                1 if n >= 64 or quick else 3)
            res["batch"][(n, th)] = dict(best=best, median=med, per_core=n * s / (best * th),
                                         per_cpu=n * s / cpu, cores=cpu / best)
    return res


def time_scipy(quick: bool) -> dict:
    res = {}
    for label, tol, atol in (("rk45", SCIPY_RTOL, 1e-6), ("tight", SCIPY_TIGHT, SCIPY_TIGHT)):
        box = {}

        def run():
            box["r"] = B.simulate_scipy(P0, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES, rtol=tol,
                                        atol=atol)

        best, med, cpu = timeit(run, 2 if quick else 3)
        res[label] = dict(best=best, median=med, cpu=cpu, nfev=int(box["r"]["nfev"]), rtol=tol,
                          atol=atol)
    return res


# ----------------------------------------------------------------------------- issue 11
N_CYCLES_STD = 12  # a standard run: 12 measured-from cycles + 1 (MODEL.md §9)
DT_OLD = 2e-5  # the old default, and the fixed dt of target 3
#: larger steps (sample_dt = 1 ms must stay a whole multiple): what fewer evaluations per
#: run would cost in accuracy, the other way to target 2 than a shorter RHS
DT_LARGER = (2.5e-4, 5e-4)
T11_RUN_CPU_MS = 1.5
T11_X_NUMBA = 20.0
T11_SINGLE_MS = 5.0
T11_STEPS = 1.2e7
T11_DZ, T11_DP = 1e-6, 50.0  # equal accuracy: m, Pa over 13 cycles of each case


def _ref13(name: str) -> dict:
    """The tight reference (rtol 1e-11) over 13 cycles of one test_independent case."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import reference_model as rm
    import test_independent as ti

    p = ti._params(name)
    t_end = round((N_CYCLES_STD + 1) / p.frequency / SAMPLE_DT) * SAMPLE_DT
    t0 = time.process_time()
    r = rm.solve(p.to_dict(), t_end, sample_dt=SAMPLE_DT, rtol=1e-11)
    return dict(name=name, t_end=t_end, cpu=time.process_time() - t0,
                **{k: r[k] for k in ("z", "p_lower", "p_upper")},
                p_supply=r["p_supply"])


def equal_accuracy(workers: int = 2) -> dict:
    """Kernel (default dt, and 2e-5) against the tight reference over 13 cycles of every
    tests/test_independent.py case: max |Δz| and max |Δp| (chambers and supply)."""
    from concurrent.futures import ProcessPoolExecutor

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import test_independent as ti

    names = list(ti.CASES)
    with ProcessPoolExecutor(workers) as ex:
        refs = list(ex.map(_ref13, names))
    out = {}
    for r in refs:
        p = ti._params(r["name"])
        row = {"ref_cpu": r["cpu"]}
        for dt in (DEFAULT_DT, DT_OLD, *DT_LARGER):
            k = jbr.simulate(p, t_end=r["t_end"], dt=dt)
            dp = max(np.abs(k.p_lower - r["p_lower"]).max(),
                     np.abs(k.p_upper - r["p_upper"]).max(),
                     np.abs(k.p_supply - r["p_supply"]).max() if r["p_supply"] is not None
                     else 0.0)
            row[dt] = (float(np.abs(k.z - r["z"]).max()), float(dp))
        out[r["name"]] = row
    return out


def issue11_timings(quick: bool) -> dict:
    """The three targets of issue 11, each with its numba baseline timed in the same run."""
    R: dict = {}
    big = 128 if quick else 512
    ps_big = batch(big)
    reps = 2 if quick else 5
    kw = dict(n_cycles=N_CYCLES_STD)
    jbr.simulate_batch(ps_big[:16], **kw)  # warm up
    # (1) a standard run in a large batch at the default settings
    cpu, wall = [], []
    for _ in range(reps):
        c0, w0 = time.process_time(), time.perf_counter()
        res = jbr.simulate_batch(ps_big, **kw)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    assert all(res.success)
    R["std"] = dict(n=big, cpu_ms=np.median(cpu) / big * 1e3, cpu_ms_best=min(cpu) / big * 1e3,
                    wall_s=np.median(wall), steps=res[0].n_steps,
                    kink=res[0].step_plan["kink_substeps"],
                    switch=res[0].step_plan["switch_splits"],
                    contact=res[0].step_plan["contact_splits"],
                    fine=res[0].step_plan["fine_steps"])
    # the numba loop at dt = 2e-5, one run of the same length (CPU per run)
    B.simulate_numba(P0, n_cycles=N_CYCLES_STD + 1)  # compile
    nb = [timeit(lambda: B.simulate_numba(P0, n_cycles=N_CYCLES_STD + 1), 1)[2]
          for _ in range(reps)]
    R["numba_run_ms"] = float(np.median(nb)) * 1e3
    R["numba_run_ms_best"] = float(min(nb)) * 1e3
    # (2) a single run, and batches of 1..8 against the numba loop (wall, default threads)
    jbr.simulate(P0)
    R["single"] = timeit(lambda: jbr.simulate(P0), 5 if quick else 21)
    # and at the larger steps of the accuracy table (what fewer evaluations would buy)
    R["single_larger"] = {dt: timeit(lambda dt=dt: jbr.simulate(P0, dt=dt), 5 if quick else 11)
                          for dt in DT_LARGER}
    # the floor under (2): one RHS evaluation of a 1-lane block in a dependent chain (the
    # next state needs this derivative), at a state of the lifting stroke (spool shifted,
    # the chambers apart), times the evaluations a single run makes at the least: 4 per
    # grid step and per sub-step (the switch cuts' re-evaluations not counted)
    from jbr.simulate import pack_params

    y0 = [P0.stroke / 2, 0.3, P0.p_atm + 0.7 * P0.p_feed, P0.p_atm + 0.2 * P0.p_feed]
    lat = [jbr._core.rhs_chain_seconds(pack_params([P0]), y0, P0.spool_travel, 200_000, 1)
           for _ in range(7)]
    plan = jbr.simulate(P0).step_plan
    R["chain"] = dict(best_ns=min(lat) * 1e9, median_ns=float(np.median(lat)) * 1e9,
                      evals=4 * (plan["grid_steps"] + plan["kink_substeps"]))
    B.simulate_numba_batch(batch(2), n_cycles=N_CYCLES_STD + 1)
    R["small"] = {}
    for n in range(1, 9):
        ps = batch(n)
        j = timeit(lambda: jbr.simulate_batch(ps, **kw), 3 if quick else 7)
        m = timeit(lambda: B.simulate_numba_batch(ps, n_cycles=N_CYCLES_STD + 1),
                   2 if quick else 3)
        R["small"][n] = (j, m)
    # (3) steps per second per core at the fixed dt = 2e-5, large batch, 1 and 2 threads:
    # the plain grid (step_plan="grid": no step changes, the target's definition) and,
    # for comparison, the §7 step plan at the same dt (its sub-steps come on top)
    every = round(SAMPLE_DT / DT_OLD)
    R["fixed"] = {}
    for plan in ("grid", "kinks"):
        for th in (1, 2):
            t = timeit(lambda: jbr.simulate_batch(ps_big, dt=DT_OLD, threads=th,
                                                  step_plan=plan, **kw),
                       2 if quick else 3)
            res = jbr.simulate_batch(ps_big[:1], dt=DT_OLD, step_plan=plan, **kw)
            steps = res[0].n_steps
            assert steps == (len(res[0].t) - 1) * every
            R["fixed"][plan, th] = dict(best=t[0], median=t[1], cpu=t[2], steps=steps,
                                        per_core=big * steps / (t[0] * th),
                                        per_core_med=big * steps / (t[1] * th),
                                        per_cpu=big * steps / t[2],
                                        plan=dict(res[0].step_plan))
    # (4) a sweep of feed pressure x frequency (8 x 16 runs of 1 s, equal lengths) in its
    # two orders: the kernel puts runs with the same valve law side by side, so with the
    # feed outermost a block still holds one or two frequencies, not sixteen
    sweep = {"feed outermost": [P0.replace(p_feed=jbr.psig(10.0 + 5.0 * i), frequency=2.0 + 0.5 * j)
                                for i in range(8) for j in range(16)]}
    sweep["frequency outermost"] = [P0.replace(p_feed=jbr.psig(10.0 + 5.0 * i),
                                               frequency=2.0 + 0.5 * j)
                                    for j in range(16) for i in range(8)]
    R["sweep"] = {}
    for name, ps in sweep.items():
        t = timeit(lambda: jbr.simulate_batch(ps, t_end=1.0), 2 if quick else 5)
        R["sweep"][name] = t[2] / len(ps) * 1e3  # CPU ms per run
    return R


def render_issue11(R: dict, A: dict, load: tuple) -> str:
    L: list[str] = []
    add = L.append
    add(f"## Engine: issue 11 targets (steps cut at known and state-dependent kinks, default dt "
        f"{DEFAULT_DT:g})\n")
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, cwd=Path(__file__).resolve().parents[1]).stdout.strip()
    add(f"Code revision `{head}` (kernel: `{kernel_revision()}`). DEFAULT_DT = "
        f"{DEFAULT_DT:g} s. Default rig, a "
        f"standard run = {N_CYCLES_STD}+1 cycles at {P0.frequency:g} Hz "
        f"({R['std']['steps']:,} grid steps at the default dt; {R['std']['kink']:,} sub-steps "
        f"at valve kinks and in the {R['std']['fine']:,} steps taken as equal sub-steps on "
        f"an end stop the piston is not resting on; {R['std']['switch']} steps cut where a "
        f"switch of the RHS changes sign; {R['std']['contact']} split at stop entries). "
        f"Load average {load[0]:.2f} at start, "
        f"{load[1]:.2f} at end, 2 cores shared with other jobs; medians of the repeats "
        f"(best in brackets).\n")
    # accuracy
    ok_all = True
    add(f"**Equal accuracy** (checked in this run): every tests/test_independent.py case "
        f"over 13 cycles, against `reference_model.solve` at rtol 1e-11; target max |Δz| ≤ "
        f"{T11_DZ * 1e6:g} µm and max |Δp| ≤ {T11_DP:g} Pa.\n")
    add(f"| case | dt = {DEFAULT_DT:g}: max abs dz | max abs dp | dt = {DT_OLD:g}: max abs dz | "
        f"max abs dp | meets at {DEFAULT_DT:g} |")
    add("|---|---:|---:|---:|---:|---|")
    worst = (0.0, 0.0)
    for name, row in A.items():
        dz, dp = row[DEFAULT_DT]
        dz2, dp2 = row[DT_OLD]
        ok = dz <= T11_DZ and dp <= T11_DP
        ok_all &= ok
        worst = (max(worst[0], dz), max(worst[1], dp))
        add(f"| {name} | {dz * 1e6:.3f} µm | {dp:.2f} Pa | {dz2 * 1e6:.3f} µm | {dp2:.2f} Pa | "
            f"{'yes' if ok else '**no**'} |")
    n_ok = sum(1 for r in A.values() if r[DEFAULT_DT][0] <= T11_DZ and r[DEFAULT_DT][1] <= T11_DP)
    n_ok2 = sum(1 for r in A.values() if r[DT_OLD][0] <= T11_DZ and r[DT_OLD][1] <= T11_DP)
    worst2 = (max(r[DT_OLD][0] for r in A.values()), max(r[DT_OLD][1] for r in A.values()))
    add(f"\n{n_ok}/{len(A)} cases meet it at {DEFAULT_DT:g} s (worst {worst[0] * 1e6:.2f} µm, "
        f"{worst[1]:.1f} Pa), {n_ok2}/{len(A)} at {DT_OLD:g} s (worst {worst2[0] * 1e6:.2f} µm, "
        f"{worst2[1]:.1f} Pa).\n")
    larger = []
    for dt in DT_LARGER:
        bad = [(n, r[dt][0]) for n, r in A.items() if not (r[dt][0] <= T11_DZ and r[dt][1] <= T11_DP)]
        w = max(A.items(), key=lambda kv: kv[1][dt][0])
        failing = ", ".join(f"{n} {dz * 1e6:.2f} µm" for n, dz in bad) or "none"
        larger.append(f"at {dt:g} s {len(A) - len(bad)}/{len(A)} meet it (worst {w[0]} "
                      f"{w[1][dt][0] * 1e6:.2f} µm, the default rig {A['default'][dt][0] * 1e6:.2f} "
                      f"µm; failing: {failing})")
    add("A larger default dt, the way to fewer evaluations per run: " + "; ".join(larger)
        + ".\n")
    # (1)
    s = R["std"]
    x = R["numba_run_ms"] / s["cpu_ms"]
    add(f"**(1) A standard run in a batch of {s['n']}** (`jbr.simulate_batch`, default dt "
        f"and threads, feed spread 24-26 psig): **{s['cpu_ms']:.2f} ms CPU per run** "
        f"[{s['cpu_ms_best']:.2f}]; the numba `@njit` loop at dt = {DT_OLD:g} takes "
        f"{R['numba_run_ms']:.1f} ms CPU per run [{R['numba_run_ms_best']:.1f}] → "
        f"**{x:.1f}×**. Targets ≤ {T11_RUN_CPU_MS} ms and ≥ {T11_X_NUMBA:g}×: "
        f"**{'met' if s['cpu_ms'] <= T11_RUN_CPU_MS and x >= T11_X_NUMBA else 'missed'}** "
        f"({s['cpu_ms'] / T11_RUN_CPU_MS:.1f}× the CPU target).\n")
    # (2)
    b, m, c = R["single"]
    add(f"**(2) Single run** `jbr.simulate(jbr.Params())`: **{m * 1e3:.1f} ms wall** "
        f"[{b * 1e3:.1f}], {c * 1e3:.1f} ms CPU (a 1-lane block); target ≤ {T11_SINGLE_MS:g} "
        f"ms: **{'met' if m * 1e3 <= T11_SINGLE_MS else 'missed'}** "
        f"({m * 1e3 / T11_SINGLE_MS:.1f}× the target). Against the numba loop (dt = "
        f"{DT_OLD:g}, `prange` batch, default threads), wall per call:\n")
    ch = R["chain"]
    floor_ms = ch["evals"] * ch["median_ns"] * 1e-6
    add(f"The floor under it: one RHS evaluation of a 1-lane block in a dependent chain "
        f"takes **{ch['median_ns']:.0f} ns** [{ch['best_ns']:.0f}] "
        f"(`_core.rhs_chain_seconds`), and the run makes at least {ch['evals']:,} of them "
        f"(4 per grid step and per sub-step), one after the other: **{floor_ms:.1f} ms** of "
        f"RHS latency before any step logic ({floor_ms / T11_SINGLE_MS:.1f}× the target). "
        f"The target needs a shorter chain per evaluation or fewer evaluations. Fewer: the "
        f"same single run at the larger steps of the accuracy paragraph above takes "
        + ", ".join(f"{t[1] * 1e3:.1f} ms [{t[0] * 1e3:.1f}] at {dt:g} s"
                    for dt, t in R["single_larger"].items())
        + ".\n")
    add("| runs | jbr | numba | numba / jbr |")
    add("|---:|---:|---:|---:|")
    never_slower = True
    for n, (j, nb) in R["small"].items():
        never_slower &= j[1] <= nb[1]
        add(f"| {n} | {j[1] * 1e3:.1f} ms [{j[0] * 1e3:.1f}] | {nb[1] * 1e3:.1f} ms "
            f"[{nb[0] * 1e3:.1f}] | {nb[1] / j[1]:.1f}× |")
    add(f"\nNever slower than numba at 1..8 runs (medians): "
        f"**{'met' if never_slower else 'missed'}**.\n")
    # (3)
    f1, f2 = R["fixed"]["grid", 1], R["fixed"]["grid", 2]
    # per core = per CPU-second of the kernel's threads: on a shared machine the wall
    # clock also counts the other jobs' time slices (both are shown)
    best = max(f1["per_cpu"], f2["per_cpu"])
    add(f"**(3) Fixed dt = {DT_OLD:g}, no step changes** (`step_plan=\"grid\"`: the plain "
        f"grid, split only at the {f1['plan']['contact_splits']} stop entries), batch of "
        f"{s['n']}: 1 thread {fmt_e(f1['per_core'])} steps/s "
        f"[median {fmt_e(f1['per_core_med'])}, {fmt_e(f1['per_cpu'])} per CPU-s]; 2 threads "
        f"{fmt_e(f2['per_core'])} per core [median {fmt_e(f2['per_core_med'])}, "
        f"{fmt_e(f2['per_cpu'])} per CPU-s]. Target ≥ {fmt_e(T11_STEPS)} per core, "
        f"taken per CPU-second (best {fmt_e(best)}): "
        f"**{'met' if best >= T11_STEPS else 'missed'}** ({best / T11_STEPS:.2f}×).\n")
    k1, k2 = R["fixed"]["kinks", 1], R["fixed"]["kinks", 2]
    add(f"With the §7 step plan at the same dt (grid steps counted; its "
        f"{k1['plan']['kink_substeps']:,} sub-steps at kinks and "
        f"{k1['plan']['switch_splits']} switch cuts per run come on top, and the switches "
        f"are evaluated at every step): 1 thread {fmt_e(k1['per_core'])} grid steps/s "
        f"[{fmt_e(k1['per_cpu'])} per CPU-s]; 2 threads {fmt_e(k2['per_core'])} per core "
        f"[{fmt_e(k2['per_cpu'])} per CPU-s]; the plan costs "
        f"{f1['per_cpu'] / k1['per_cpu'] - 1:+.0%} of CPU per grid step.\n")
    sw = R["sweep"]
    a, b = sw["feed outermost"], sw["frequency outermost"]
    add(f"**Sweep order**: feed 10-45 psig × 2-9.5 Hz (8 × 16 runs of 1 s, default threads), "
        f"CPU per run {a:.2f} ms with the feed outermost, {b:.2f} ms with the frequency "
        f"outermost ({a / b:.2f}×): the kernel orders runs of one length by valve law, so "
        f"the order a sweep is written in does not decide how many valve laws share a "
        f"block.\n")
    return "\n".join(L)


# ----------------------------------------------------------------------------- report
def fmt_e(x: float) -> str:
    m, e = f"{x:.2e}".split("e")
    return f"{m}×10^{int(e)}"


def render(J: dict, N: dict, S: dict, chk: dict, acc: dict, load: tuple) -> str:
    s = J["steps"]
    L = []
    add = L.append
    add("## Engine: RK4 kernel throughput vs Python baselines (issue 2)\n")
    add(f"Default rig (`jbr.Params()`), {N_CYCLES} cycles at {P0.frequency:g} Hz, "
        f"dt = {DT:g} s, samples every {SAMPLE_DT:g} s: **{s:,} RK4 steps per run** "
        f"(jbr integrates to the last whole sample, t = {s * DT:.3f} s). "
        f"Kernel: `{kernel_revision()}`, built by `pip install` with `-O3 -march=native` "
        f"(AVX-512 on this CPU), blocks of {jbr._core.N_WIDE_LANES} lanes while every "
        f"thread still gets one, then the narrowest of {jbr._core.N_LANES}, "
        f"{jbr._core.N_SMALL_LANES}, {jbr._core.N_PAIR_LANES} or {jbr._core.N_SINGLE_LANE} "
        f"(lanes computed: at 1 thread). Wall-clock, best of "
        f"the repeats (median in brackets); load average {load[0]:.2f} at start, "
        f"{load[1]:.2f} at end on 2 cores shared with other jobs, so medians can be "
        f"far above the best.\n")
    b1, m1, b1c = J["single"]
    add(f"**Single run** (`jbr.simulate(jbr.Params())`, one thread, one 1-lane block): "
        f"**{b1 * 1e3:.1f} ms** wall [{m1 * 1e3:.1f} ms], "
        f"{b1c * 1e3:.1f} ms CPU = {s / b1c:.3g} steps per CPU-s.\n")
    add("**Batch throughput**, `jbr.simulate_batch` (Python packing and Trajectory "
        "objects included), useful RK4 steps per second per core given:\n")
    add("| runs | lanes computed | 1 thread: time | steps/s/core | per CPU-s | 2 threads: "
        "time | steps/s/core | per CPU-s | vs target 2×10^7 |")
    add("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    best_pc = best_cpu = 0.0
    for n in BATCH_SIZES:
        cells = []
        lanes = None
        for th in THREADS:
            e = J["batch"].get((n, th))
            if e is None:
                cells += ["–", "–", "–"]
                continue
            lanes = e["lanes"]
            best_pc = max(best_pc, e["per_core"])
            best_cpu = max(best_cpu, e["per_cpu"])
            got = f", {e['cores']:.2f} cores" if th > 1 else ""
            cells += [f"{e['best']:.3g} s [{e['median']:.3g}{got}]", fmt_e(e["per_core"]),
                      fmt_e(e["per_cpu"])]
        if lanes is None:
            continue
        pcs = [max(J["batch"][(n, th)]["per_core"], J["batch"][(n, th)]["per_cpu"])
               for th in THREADS if (n, th) in J["batch"]]
        vs = max(pcs) / TARGET_STEPS_PER_CORE
        add(f"| {n} | {lanes} | " + " | ".join(cells) + f" | {vs:.2f}× |")
    if "core_only_64_1" in J and (64, 1) in J["batch"]:
        co = J["core_only_64_1"]
        frac = 1 - co / J["batch"][(64, 1)]["best"]
        add(f"\nThe bare kernel call (`jbr._core.run_batch`) takes {co:.3g} s for the 64 runs "
            f"on 1 thread ({fmt_e(64 * s / co)} steps/s), so the Python layer (packing, "
            f"Trajectory objects) costs "
            + (f"{100 * frac:.0f}% of the batch time.\n" if frac > 0.03 else
               "nothing measurable (within the timing noise).\n"))
    run_ms = s / best_pc * 1e3
    add("\"Per CPU-s\" divides by the CPU time the process actually got (all threads), "
        "which is less affected by the other jobs on the machine than wall time; \"cores\" "
        "is CPU time / wall time of the 2-thread call, i.e. how many of the 2 cores it "
        "really had (other sessions' jobs share them, invisible from here).\n")
    add(f"Best: **{fmt_e(best_cpu)} steps per CPU-second** ({fmt_e(best_pc)} steps/s per "
        f"core by wall time), i.e. a standard run costs **{s / best_cpu * 1e3:.1f} ms** of "
        f"CPU ({run_ms:.1f} ms of a core by wall time; target ≥ 2×10^7, ≈ 6 ms): "
        f"**{'met' if max(best_pc, best_cpu) >= TARGET_STEPS_PER_CORE else 'missed'}** "
        f"({max(best_pc, best_cpu) / TARGET_STEPS_PER_CORE:.2f}× the target at best).\n")

    # numba
    add("**numba baseline** (`baselines.py`: plain `@njit` RK4 of MODEL.md §3–§7, exact "
        "flow law, no table, compile time excluded; batch = `numba.prange` over runs with "
        "`parallel=True`, threads set by `numba.set_num_threads`):\n")
    add("| runs | 1 thread: time | steps/s/core | 2 threads: time | steps/s/core |")
    add("|---:|---:|---:|---:|---:|")
    nb1, nm1, nb1c = N["single"]
    add(f"| 1 (single `@njit` call) | {nb1:.3g} s [{nm1:.3g}] | {fmt_e(s / nb1)} | – | – |")
    for n in NUMBA_BATCH_SIZES:
        row = [N["batch"].get((n, th)) for th in THREADS]
        if all(e is None for e in row):
            continue
        cells = []
        for e in row:
            cells += ["–", "–"] if e is None else [
                f"{e['best']:.3g} s" + (f" [{e['cores']:.2f} cores]" if e is row[1] else ""),
                fmt_e(e["per_core"])]
        add(f"| {n} | " + " | ".join(cells) + " |")
    add("")

    # ratios
    def numba_pc(n, th):
        cand = [k for k in N["batch"] if k[1] == th]
        k = (n, th) if (n, th) in N["batch"] else max(cand) if cand else None
        return None if k is None else (N["batch"][k], k[0])

    add("**Ratio kernel / numba**, same batch size and threads: per-core throughput by wall "
        "time, and in brackets by CPU time (robust to the other jobs taking a core from one "
        "of the two calls). For 512 runs the numba figure of its largest measured batch is "
        "used — its cost per run does not depend on the batch size.\n")
    add("| runs | 1 thread | 2 threads |")
    add("|---:|---:|---:|")
    best_x_wall = best_x_cpu = 0.0
    for n in BATCH_SIZES:
        cells = []
        for th in THREADS:
            e, nb = J["batch"].get((n, th)), numba_pc(n, th)
            if e is None or nb is None:
                cells.append("–")
                continue
            xw, xc = e["per_core"] / nb[0]["per_core"], e["per_cpu"] / nb[0]["per_cpu"]
            if n >= 8:
                best_x_wall, best_x_cpu = max(best_x_wall, xw), max(best_x_cpu, xc)
            at = "" if nb[1] == n else f" (numba at {nb[1]})"
            cells.append(f"{xw:.1f}× [{xc:.1f}×]{at}")
        add(f"| {n} | " + " | ".join(cells) + " |")
    # conservative headline: numba's cost per run does not depend on batch size or thread
    # count, so give it its best per-CPU-second figure from any of its measurements
    nb_best = max([s / nb1c] + [e["per_cpu"] for e in N["batch"].values()])
    x_head = best_cpu / nb_best
    add(f"\nSingle run: {nb1c / b1c:.1f}× numba by CPU time (`jbr.simulate` is a 1-lane "
        f"block). Batch mode: the table's best is {best_x_cpu:.1f}× by CPU time "
        f"({best_x_wall:.1f}× by wall time), but single cells carry the noise of a shared "
        f"machine; the kernel's best batch throughput over numba's best figure from any of "
        f"its runs ({fmt_e(nb_best)} steps per CPU-s) is **{x_head:.1f}×** "
        f"(target ≥ 10×: **{'met' if x_head >= TARGET_X_NUMBA else 'missed'}**).\n")

    # scipy
    sr, st = S["rk45"], S["tight"]
    run_cpu = s / best_cpu  # kernel CPU-s per run, best batch
    x_run_single = sr["cpu"] / b1c
    x_run_batch = sr["cpu"] / run_cpu
    eval_scipy = sr["cpu"] / sr["nfev"]
    eval_jbr = run_cpu / (4.0 * s)
    add(f"**SciPy baseline** (`solve_ivp(method='RK45', rtol={SCIPY_RTOL:g}, atol=1e-6)` — "
        f"solve_ivp's default atol — on the plain-Python RHS of `baselines.py`, `t_eval` on "
        f"the 1 ms grid). It is adaptive, and the full 12 cycles are cheap enough to time "
        f"directly, so nothing is scaled: **{sr['best']:.3g} s** wall [{sr['median']:.3g}], "
        f"{sr['cpu']:.3g} s CPU per run, {sr['nfev']:,} RHS evaluations "
        f"({eval_scipy * 1e6:.1f} µs each) against the kernel's {4 * s:,}. With rtol = atol "
        f"= {SCIPY_TIGHT:g}, the setting that matches the kernel's accuracy (table below): "
        f"{st['cpu']:.3g} s CPU, {st['nfev']:,} evaluations. Ratios by CPU time:\n")
    add("| ratio SciPy / kernel | RK45 rtol 1e-6 | RK45 at the kernel's accuracy |")
    add("|---|---:|---:|")
    add(f"| per run, single run ({b1c * 1e3:.0f} ms) | {x_run_single:.1f}× | "
        f"{st['cpu'] / b1c:.1f}× |")
    add(f"| per run, best batch throughput ({run_cpu * 1e3:.1f} ms/run) | "
        f"{x_run_batch:.0f}× | {st['cpu'] / run_cpu:.0f}× |")
    add(f"| per RHS evaluation (batch) | {eval_scipy / eval_jbr:.0f}× | "
        f"{st['cpu'] / st['nfev'] / eval_jbr:.0f}× |")
    add(f"| per step (RK45 step = 6 evaluations vs one RK4 step of 4; batch) | "
        f"{1.5 * eval_scipy / eval_jbr:.0f}× | "
        f"{1.5 * st['cpu'] / st['nfev'] / eval_jbr:.0f}× |")
    x_eval = eval_scipy / eval_jbr
    add(f"\nTarget ≥ 1000× SciPy: **{'met' if x_run_batch >= TARGET_X_SCIPY else 'missed'}**. "
        f"Per run — the like-for-like measure, same problem and the accuracy a user asked "
        f"for — the kernel is {x_run_batch:.0f}× faster in batch mode and "
        f"{x_run_single:.1f}× on a single run; per RHS evaluation it is {x_eval:.0f}×. The "
        f"target assumed SciPy takes about as many steps as fixed-step RK4; the adaptive "
        f"solver needs {4 * s / sr['nfev']:.0f}× fewer evaluations (and still "
        f"{4 * s / st['nfev']:.0f}× fewer at the kernel's accuracy), because dt = 2e-5 s "
        f"is far finer than the accuracy requires.\n")

    # accuracy
    add(f"**Accuracy** over the first {EARLY_CYCLES} cycles (before the piston first lands "
        f"on a stop; over all 12 see the answer checks), max |z − z_ref| against the kernel "
        f"at dt/8:\n")
    add("| solution | max \\|Δz\\| | RHS evaluations |")
    add("|---|---:|---:|")
    for k, (e, nf) in acc.items():
        add(f"| {k} | {e:.2g} m | {nf:,} |")
    add("")

    # checks
    cn, cs = chk["numba"], chk["scipy"]
    mr = jbr.metrics(chk["ref"])
    add("**Answer checks** (each baseline against `jbr.simulate(jbr.Params())`, 12 cycles):\n")
    add(f"- numba: first {EARLY_CYCLES} cycles max |Δz| = {cn['early_z']:.2g} m (tol "
        f"{TOL_EARLY_Z:g}), max |Δp|/p_in = {cn['early_p']:.2g} (tol {TOL_EARLY_P:g}); "
        f"final |Δz| = {cn['final_z']:.2g} m (tol {TOL_FINAL_Z:g}), max |Δz| = "
        f"{cn['max_z']:.2g} m (tol {TOL_MAX_Z:g}); a_mix {cn['metrics'].a_mix:.3f} vs "
        f"{mr.a_mix:.3f} m/s², worst metric deviation "
        f"{100 * max(cn['metric_dev'].values()):.3f}% (tol {100 * TOL_METRIC:g}%): "
        f"**{'pass' if cn['ok'] else 'FAIL'}**.")
    add(f"- SciPy RK45 rtol 1e-6: final |Δz| = {cs['final_z']:.2g} m, max |Δz| = "
        f"{cs['max_z']:.2g} m (tol {TOL_MAX_Z:g}); a_mix {cs['metrics'].a_mix:.3f} m/s², "
        f"worst metric deviation {100 * max(cs['metric_dev'].values()):.3f}% (tol "
        f"{100 * TOL_METRIC_SCIPY:g}%): **{'pass' if cs['ok'] else 'FAIL'}**.")
    ex = chk["exact"]
    kernel_better = ex["kernel"][0] < 0.1 * ex["numba"][0]
    add(f"- Which side is right: against SciPy RK45 at rtol = atol = {SCIPY_REF:g} (adaptive, "
        f"error-controlled through the impacts) the kernel is within {ex['kernel'][0]:.2g} m "
        f"(final {ex['kernel'][1]:.2g} m), the numba RK4 within {ex['numba'][0]:.2g} m "
        f"(final {ex['numba'][1]:.2g} m). Changing p_feed by a relative {ex['rel']:g} moves "
        f"the kernel's z by at most {ex['sens_kernel']:.2g} m and the numba RK4's by "
        f"{ex['sens_numba']:.2g} m.")
    if kernel_better:
        add("  The residual baseline/kernel difference is the baseline's: MODEL.md §7's stop "
            "force is discontinuous where the piston enters a stop (at z = 0⁻ with v < 0 it "
            "is c·|v| > 0, at z = 0⁺ it is 0: the damping term switches on at once), and a "
            "fixed RK4 step that straddles the entry makes an error that depends on where "
            "in the step the entry falls — hence the jumpy response to a 1e-9 change. The "
            "kernel splits the step at the entry; the baseline does plain RK4 as §7 states "
            "it, which is why it agrees to ~1e-9 m until the first landing (t ≈ 0.41 s, "
            "cycle 3) "
            "and to ~5e-5 m after it. Within the stated 0.1 mm tolerance; not a physics "
            "disagreement.\n")
    else:
        add("  Neither fixed-step solution is clearly closer to the reference; the late "
            "differences come from the stop-entry discontinuity of §7 (the damping term "
            "switches on at once when the piston enters a stop), which plain RK4 steps "
            "straddle.\n")
    return "\n".join(L)


ANALYSIS = """\
*Status of the suggestions below (issue 11, branch engine):* (1) valve state shared
between lanes with the same timing and geometry — done; the tabulated S(u) — not done;
(2) divisions 7 → 3 (one reciprocal for both volumes, one for both pressures reused by r
and the attenuation exponent, 1/p_in and 1/p_atm per-run constants) — done; (4) narrow
blocks — done (2 and 4 lanes; 1 lane is not bit-identical); (5) vectorised health and
contact pre-checks, no p_s updates without droop — done; steps on the valve kinks —
done. Also: GCC auto-vectorised the lane loops at 256 bits until `-mprefer-vector-width
=512` (1.3x). The profile below predates all of that.

**Where the kernel's time goes** (kernel `6906d84`; re-measure if the revision above
differs). This VM exposes no hardware counters (`perf stat`: instructions and cycles
"not supported"), so time is `perf record -e cpu-clock` on a private `-O3 -march=native
-g` build of the same sources, and instructions are `valgrind --tool=callgrind` on a
private `-march=x86-64-v3` (AVX2) build, which runs as fast here (valgrind 3.19 cannot
decode the installed build's AVX-512); the installed package was not touched. One 8-lane
block of the default rig, 12 cycles, costs **952 instructions per lane-step** (≈ 140–180
ns): the valve (`valve_lane`: spool, Table 3-2, libm `acos` segment area, path area —
per lane, scalar, at t + dt/2 and t + dt of every step while the spool moves) **322
(34%)**, the right-hand side 477 (50%; 119 per evaluation), the RK4 stage, health-check,
contact-split and record loop 147 (15%). By time: tube attenuation 33%, ψ-table lookup
and G 20%, valve 18%, the rest of the RHS 12%, friction and stops 9%, RK4 loop 7%,
chambers 1% (on `e8b71a2`, at a quieter moment: 28 / 23 / 21 / 10 / 10 / 5 / 1%). Each
lane-RHS does 7 divisions (r = pd/pu ×2, the attenuation exponent /p_ch ×2, 1/V ×2, the
tanh) and 6 square roots (s = √(1 − r) ×2, Re^0.75 = √Re·√√Re ×2); at PERF-NOTES' 0.6 ns
per division and 0.9 ns per root per element that alone is ≈ 38 ns per lane-step, three
quarters of the 50 ns that 2×10^7 steps/s allows, before the valve is counted. The
hottest samples sit on the instruction after the `vdivpd` that feeds the attenuation's
`exp`: an 8-lane block is one AVX-512 register, so each RHS is one serial div → √ →
gather → exp chain with only the two chambers to overlap. Evidence: the same sources
(`e8b71a2`) with `kLanes` = 16 or 32 (private builds) run 64 runs 1.25–1.3× faster,
bit-identical. **Suggestions to the lead**, largest first: (1) take the valve off the
per-lane scalar path: A_seg(h) = Rh²·S(h/Rh) with one universal S(u) = acos(1 − u) −
(1 − u)√(u(2 − u)), so tabulate S once (no `acos`); share the valve state across lanes
with the same timing and geometry (every p_feed/m_load/cf/lv sweep); or tabulate
cf·A_path on the half-step grid over one period (the spool motion is periodic when each
half period exceeds spool_time) — ≈ −20–30%; (2) divisions 7 → 3: one reciprocal for
both volumes (1/(V_L·V_U)), one for both pressures (1/(p_L·p_U)), reused by r
(= p_atm·(1/p_ch) or p_ch·(1/p_in), with 1/p_atm, 1/p_in per-run constants) and by the
attenuation exponent; (3) wider blocks to hide the latency — done since (`a858e6f`):
16-lane blocks in large batches, 1.23× less CPU per run (32 lanes gave no more);
(4) a W = 1 or 4 instantiation for batches below 8, so a single run stops paying for 8
lanes (SciPy RK45 does the whole run faster than `jbr.simulate` today); (5) vectorise the
per-lane `isfinite` health check and contact test or do them once per sample, and skip
the p_s state when no lane has supply droop; (6) the largest lever is outside this
benchmark's fixed dt: RK4 at 5·dt is still within 0.3 µm of the dt/8 solution (table
above), the stability estimate allows dt ≈ 1.3 ms, and the measured order is ≈ 2, not
4, because steps straddle the valve kinks; landing steps on the known kink times
(PERF-NOTES), as the kernel now does for stop entries, and taking dt ≈ 1e-4 s would cut
the steps 5× — worth more than (1)–(5) together. Even (1)–(3) together (≈ 2×) leave the
2×10^7 target out of reach at dt = 2e-5 s on this machine.
"""


ISSUE2_HEADING = "## Engine: RK4 kernel throughput vs Python baselines (issue 2)"


def _kept_issue2() -> str:
    """The issue 2 part of the engine section now in RESULTS.md, for ``--issue11-only``
    to keep (with the note saying from which run it is), or "" if there is none."""
    from _results import read_section

    section = read_section("engine")
    if ISSUE2_HEADING not in section:
        return ""
    head = section.index(ISSUE2_HEADING)
    note = section.rfind("*Kept from the previous run", 0, head)
    if note >= 0:  # kept once already: keep it with its note
        return "\n\n" + section[note:].rstrip()
    revs = re.findall(r"Code revision: (\w+)", section)
    # (it ends with its own revision line; write_section adds this run's after it)
    return (f"\n\n*Kept from the previous run of this benchmark (code revision "
            f"{revs[-1] if revs else 'not recorded'}); `bench/bench_engine.py` without "
            f"`--issue11-only` re-runs it.*\n\n{section[head:].rstrip()}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, no 512 batch")
    ap.add_argument("--no-write", action="store_true", help="print, do not write RESULTS.md")
    ap.add_argument("--section", default="engine",
                    help="RESULTS.md section for --issue11-only (another name, e.g. "
                         "engine-amd, keeps a second machine's run beside the first)")
    ap.add_argument("--issue11-only", action="store_true",
                    help="only the issue 11 targets (accuracy, standard run, single, fixed dt)")
    args = ap.parse_args(argv)
    write = not (args.no_write or args.quick)
    t_start = time.perf_counter()
    load0 = os.getloadavg()[0]

    print("issue 11: equal accuracy (13 cycles of every test_independent case) ...", flush=True)
    A = equal_accuracy()
    print("issue 11: timings ...", flush=True)
    R = issue11_timings(args.quick)
    md11 = render_issue11(R, A, (load0, os.getloadavg()[0]))
    print(md11, flush=True)
    if args.issue11_only:
        if write:
            from _results import on_machine, write_section

            wall = f"\n\nBenchmark wall time {time.perf_counter() - t_start:.0f} s."
            # the issue 2 part is kept only in the main section, not in another machine's
            kept = _kept_issue2() if args.section == "engine" else ""
            body = md11 if args.section == "engine" else on_machine(md11)
            write_section(args.section, body + wall + kept)
        return 0
    print("checking answers ...", flush=True)
    ref = jbr.simulate(P0, dt=DT, t_end=N_CYCLES / P0.frequency)
    chk = dict(ref=ref, numba=check_numba(ref), scipy=check_scipy(ref))
    chk["exact"] = reference_check(ref, chk["numba"]["run"])
    acc = accuracy()
    print("timing jbr ...", flush=True)
    J = time_jbr(args.quick)
    print("timing numba ...", flush=True)
    N = time_numba(args.quick)
    print("timing scipy ...", flush=True)
    S = time_scipy(args.quick)
    md = md11 + "\n\n" + render(J, N, S, chk, acc, (load0, os.getloadavg()[0]))
    md += "\n\n" + ANALYSIS
    md += f"\n\nBenchmark wall time {time.perf_counter() - t_start:.0f} s."
    from _results import publish

    publish("engine", md, write=write)
    return 0 if chk["numba"]["ok"] and chk["scipy"]["ok"] else 1


# ----------------------------------------------------------------------------- pytest
# `pytest bench/bench_engine.py --benchmark-only`: one benchmark per figure; the
# baseline benchmarks also assert their answer against the kernel.
try:
    import pytest
except ImportError:  # pragma: no cover - the script does not need pytest
    pytest = None

if pytest is not None:

    def _info(benchmark, steps: int, threads: int = 1) -> None:
        st = benchmark.stats.stats
        benchmark.extra_info["rk4_steps_per_s_per_core"] = steps / (st.min * threads)

    @pytest.fixture(scope="module")
    def reference() -> jbr.Trajectory:
        return jbr.simulate(P0, dt=DT, t_end=N_CYCLES / P0.frequency)

    def test_jbr_single_run(benchmark, reference):
        tr = benchmark.pedantic(jbr.simulate, args=(P0,),
                                kwargs=dict(dt=DT, t_end=N_CYCLES / P0.frequency),
                                rounds=10, warmup_rounds=1)
        assert np.array_equal(tr.z, reference.z)
        _info(benchmark, steps_per_run())

    @pytest.mark.parametrize("threads", THREADS, ids=lambda t: f"{t}thr")
    @pytest.mark.parametrize("n", BATCH_SIZES, ids=lambda n: f"{n}runs")
    def test_jbr_batch(benchmark, reference, n, threads):
        ps = batch(n)
        res = benchmark.pedantic(jbr.simulate_batch, args=(ps,),
                                 kwargs=dict(dt=DT, sample_dt=SAMPLE_DT,
                                             t_end=N_CYCLES / P0.frequency, threads=threads),
                                 rounds=1 if n >= 512 else 3, warmup_rounds=0)
        assert all(res.success)
        if n == 1:
            assert np.array_equal(res[0].z, reference.z)
        _info(benchmark, n * steps_per_run(), threads)

    def test_numba_single_run(benchmark, reference):
        B.simulate_numba(P0)  # compile outside the timing
        r = benchmark.pedantic(B.simulate_numba, args=(P0,), rounds=3, warmup_rounds=0)
        _info(benchmark, steps_per_run())
        c = check_numba(reference)
        assert abs(r["z"][-1] - reference.z[-1]) <= TOL_FINAL_Z
        assert c["ok"], c

    @pytest.mark.parametrize("threads", THREADS, ids=lambda t: f"{t}thr")
    def test_numba_batch(benchmark, threads):
        n = 8
        B.simulate_numba_batch(batch(2), threads=threads)  # compile outside the timing
        out = benchmark.pedantic(B.simulate_numba_batch, args=(batch(n),),
                                 kwargs=dict(threads=threads), rounds=1, warmup_rounds=0)
        assert len(out) == n and all(np.isfinite(o["z"]).all() for o in out)
        _info(benchmark, n * steps_per_run(), threads)

    def test_scipy_rk45(benchmark, reference):
        r = benchmark.pedantic(B.simulate_scipy, args=(P0,), kwargs=dict(rtol=SCIPY_RTOL),
                               rounds=2, warmup_rounds=0)
        benchmark.extra_info["nfev"] = int(r["nfev"])
        c = check_scipy(reference)
        assert c["ok"], c


if __name__ == "__main__":
    sys.exit(main())
