"""Operating-map and sweep benchmark of issue 3.

1. The default ``jbr map`` (frequency 3-8 Hz x 11, load 2-8 kg x 7, a_mix >= 55 m/s²,
   5-100 psig to 0.1 psig), run as the real command in a subprocess: wall time, the
   simulations it needed, and the RK4 steps behind them.
2. The naive approach on the same grid: each (frequency, load) point on its own, scalar
   bisection of p_feed over 5-100 psig to 0.1 psig assuming a_mix is monotonic, one
   ``jbr.simulate`` per evaluation. It is timed on a fixed subset of the points and
   extrapolated from its measured cost per RK4 step. The same bisection decisions are
   also replayed for all 77 points in batched calls (a run's result does not depend on
   its batch, checked on the subset), which gives its exact simulation count and how
   many points it gets wrong against the scan + bisection map.
3. A 10^4-run ``jbr.sweep`` against the engine's own batch throughput
   (``jbr.simulate_batch`` on the same 10^4 parameter sets in one call), with the
   sweep's time split into kernel, engine Python layer, metric reduction and set-up.

Every part checks its answer (map minima re-simulated with ``jbr.simulate``, sweep
metrics against ``jbr.metrics(jbr.simulate(...))``). The figures, the load average and
the machine go to the ``map`` section of ``bench/RESULTS.md``.

    python bench/bench_map.py            # full run (~5-8 min on 2 shared cores)
    python bench/bench_map.py --quick    # 3x3 map, 3 naive points, 10^3-run sweep; no write

The machine is shared: wall times move with the load of other jobs, so the process CPU
time is given next to them (CPU/wall = the cores the benchmark actually got).
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

import jbr

sys.path.insert(0, str(Path(__file__).parent))

SWEEP_MOD = sys.modules["jbr.sweep"]  # the module (``jbr.sweep`` is the function)

P0 = jbr.Params()
DT = 2e-5
SAMPLE_DT = 1e-3
N_CYCLES = 12
A_TARGET = 55.0
P_LO, P_HI = jbr.psig(5.0), jbr.psig(100.0)
TOL = jbr.psig(0.1)
MAP_TARGET_S = 60.0
OVERHEAD_TARGET = 0.10

FULL = dict(freq="3:8:11", load="2:8:7", naive_points=12,
            sweep=dict(p_feed=jbr.psig(np.linspace(10.0, 60.0, 25)),
                       frequency=np.linspace(5.0, 8.0, 20), m_load=np.linspace(2.0, 8.0, 20)))
QUICK = dict(freq="3:8:3", load="2:8:3", naive_points=3,
             sweep=dict(p_feed=jbr.psig(np.linspace(10.0, 60.0, 10)),
                        frequency=np.linspace(5.0, 8.0, 10), m_load=np.linspace(2.0, 8.0, 10)))


# ----------------------------------------------------------------------------- helpers
def steps_per_run(frequency: float) -> int:
    """RK4 steps of one run of N_CYCLES at ``frequency``: jbr integrates to the last
    whole sample."""
    every = int(round(SAMPLE_DT / DT))
    n_samples = int(math.ceil(N_CYCLES / frequency / SAMPLE_DT - 1e-9)) + 1
    return (n_samples - 1) * every


def grid(spec: str) -> np.ndarray:
    a, b, n = spec.split(":")
    return np.linspace(float(a), float(b), int(n))


def cpu_s(children: bool = False) -> float:
    t = os.times()
    return t.children_user + t.children_system if children else t.user + t.system


@contextmanager
def timed(out: dict, children: bool = False) -> Iterator[None]:
    """Wall time, CPU time (this process, or its finished children) and the 1-min load
    average before and after the block, into ``out``."""
    out["load_before"] = os.getloadavg()[0]
    c0, t0 = cpu_s(children), time.perf_counter()
    try:
        yield
    finally:
        out["wall"] = time.perf_counter() - t0
        out["cpu"] = cpu_s(children) - c0
        out["load_after"] = os.getloadavg()[0]


class Probe:
    """Accumulated wall time and call count of some functions, patched in place for the
    duration of a ``with`` block (instrumentation only; nothing is changed)."""

    def __init__(self, targets: dict[str, tuple[Any, str]]):
        self.targets = targets
        self.t = {k: 0.0 for k in targets}
        self.n = {k: 0 for k in targets}
        self.sizes = {k: [] for k in targets}
        self._undo: list[tuple[Any, str, Any]] = []

    def __enter__(self) -> "Probe":
        for key, (owner, name) in self.targets.items():
            orig = getattr(owner, name)

            def wrapper(*a, __orig=orig, __key=key, **k):
                t0 = time.perf_counter()
                try:
                    return __orig(*a, **k)
                finally:
                    self.t[__key] += time.perf_counter() - t0
                    self.n[__key] += 1
                    if a and hasattr(a[0], "__len__"):
                        self.sizes[__key].append(len(a[0]))

            setattr(owner, name, wrapper)
            self._undo.append((owner, name, orig))
        return self

    def __exit__(self, *exc) -> None:
        for owner, name, orig in reversed(self._undo):
            setattr(owner, name, orig)
        self._undo.clear()


def a_mix_of(tr: jbr.Trajectory) -> float:
    """a_mix of one run; a failed run counts as not good (NaN)."""
    return jbr.metrics(tr).a_mix if tr.success else float("nan")


# ----------------------------------------------------------------------------- 1. map
def run_cli_map(freq: str, load: str, out: Path) -> dict:
    """The real ``jbr map`` command (defaults unless a smaller grid is asked for)."""
    exe = Path(sys.executable).with_name("jbr")
    cmd = [str(exe) if exe.exists() else sys.executable, "map", "--out", str(out),
           "--no-progress"]
    if not exe.exists():
        cmd[1:1] = ["-m", "jbr.cli"]
    if (freq, load) != (FULL["freq"], FULL["load"]):
        cmd += ["--frequency", freq, "--load", load]
    shown = [a for a in cmd[cmd.index("map"):] if a not in ("--out", str(out))]
    r: dict[str, Any] = {"cmd": "jbr " + " ".join(shown) + " --out TMPDIR"}
    with timed(r, children=True):
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{r['cmd']} failed ({proc.returncode}):\n{proc.stderr}")
    r["stdout"] = proc.stdout.strip().replace(str(out), "TMPDIR")
    est = re.search(r"estimated ([0-9.]+) s", proc.stdout)
    r["estimate"] = float(est.group(1)) if est else float("nan")
    import xarray as xr

    with xr.open_dataset(out / "operating_map.nc") as ds:
        r["ds"] = ds.load()
    r["files"] = sorted(p.name for p in out.iterdir())
    return r


def map_steps(ds) -> tuple[int, int]:
    """(simulations, RK4 steps) the map needed: every point at every scan pressure,
    then one run per bisection step for each point with an open first bracket."""
    n_scan, n_bis = int(ds.attrs["n_scan"]), int(ds.attrs["n_bisection_steps"])
    sims = steps = 0
    for f in ds["frequency"].values:
        for m in ds["m_load"].values:
            pt = ds.sel(frequency=f, m_load=m)
            bracket = not bool(pt["no_solution"]) and not bool(pt["at_lower_bound"])
            n = n_scan + (n_bis if bracket else 0)
            sims += n
            steps += n * steps_per_run(float(f))
    # the closer look below first crossings adds a few runs the formula cannot know:
    # count them at the mean steps per run
    total = int(ds.attrs["n_simulations"])
    steps += (total - sims) * steps / max(sims, 1)
    return total, int(steps)


def check_map(ds) -> list[dict]:
    """Re-simulate the map with jbr.simulate at a few points: the minimum reaches the
    target (and is the a_mix the map reports), the lower end of the final bracket does
    not, and a no-solution point stays below target at the top of the range."""
    width = (P_HI - P_LO) / (int(ds.attrs["n_scan"]) - 1) / 2 ** int(ds.attrs["n_bisection_steps"])
    flat = ds.stack(pt=("frequency", "m_load"))
    sol = flat.isel(pt=np.flatnonzero(~flat["no_solution"].values))
    picks = {int(np.argmin(sol["p_feed_min"].values)): "lowest p_feed_min",
             int(np.argmax(sol["p_feed_min"].values)): "highest p_feed_min"}
    nonmono = np.flatnonzero(sol["n_crossings"].values > 1)
    if nonmono.size:
        picks.setdefault(int(nonmono[len(nonmono) // 2]), "a_mix not monotonic in p_feed")
    out = []
    for i, why in picks.items():
        pt = sol.isel(pt=i)
        f, m, p_min = float(pt["frequency"]), float(pt["m_load"]), float(pt["p_feed_min"])
        p = P0.replace(frequency=f, m_load=m)
        a_min = a_mix_of(jbr.simulate(p.replace(p_feed=p_min)))
        below = None
        if not bool(pt["at_lower_bound"]):
            below = a_mix_of(jbr.simulate(p.replace(p_feed=p_min - width)))
        ok = (a_min >= A_TARGET and math.isclose(a_min, float(pt["a_mix"]), rel_tol=1e-9)
              and (below is None or not below >= A_TARGET))
        out.append(dict(why=why, f=f, m=m, p_psig=p_min / jbr.psig(1.0), a=a_min,
                        a_map=float(pt["a_mix"]), below=below, width_psig=width / jbr.psig(1.0),
                        ok=ok))
    nosol = np.flatnonzero(flat["no_solution"].values)
    if nosol.size:
        pt = flat.isel(pt=int(nosol[0]))
        f, m = float(pt["frequency"]), float(pt["m_load"])
        a_top = a_mix_of(jbr.simulate(P0.replace(frequency=f, m_load=m, p_feed=P_HI)))
        out.append(dict(why="no solution in range", f=f, m=m, p_psig=P_HI / jbr.psig(1.0),
                        a=a_top, a_map=float("nan"), below=None, width_psig=width,
                        ok=not a_top >= A_TARGET))
    return out


# ----------------------------------------------------------------------------- 2. naive
def naive_bisection(points: Sequence[tuple[float, float]],
                    evaluate: Callable[[list[jbr.Params]], list[float]]) -> dict:
    """Independent bisection per point, assuming a_mix rises with p_feed: good at 5 psig
    -> 5 psig; not good at 100 psig -> no solution; else halve [lo, hi] until it is
    narrower than 0.1 psig and answer hi. ``evaluate`` gives a_mix of a list of runs;
    all open points are evaluated together (one at a time in the scalar version)."""
    n = len(points)
    p_min = np.full(n, np.nan)
    sims = np.zeros(n, dtype=int)

    def ev(idx: np.ndarray, p: np.ndarray) -> np.ndarray:
        sims[idx] += 1
        return np.asarray(evaluate([P0.replace(frequency=points[i][0], m_load=points[i][1],
                                               p_feed=float(q)) for i, q in zip(idx, p)]))

    every = np.arange(n)
    good_lo = ev(every, np.full(n, P_LO)) >= A_TARGET
    p_min[good_lo] = P_LO
    rest = every[~good_lo]
    good_hi = ev(rest, np.full(rest.size, P_HI)) >= A_TARGET
    lo = np.full(n, np.nan)
    hi = np.full(n, np.nan)
    lo[rest[good_hi]], hi[rest[good_hi]] = P_LO, P_HI
    while True:
        open_ = np.flatnonzero(np.isfinite(lo) & (hi - lo > TOL))
        if open_.size == 0:
            break
        mid = 0.5 * (lo[open_] + hi[open_])
        up = ev(open_, mid) >= A_TARGET
        hi[open_[up]] = mid[up]
        lo[open_[~up]] = mid[~up]
    sol = np.isfinite(hi)
    p_min[sol] = hi[sol]
    return dict(p_min=p_min, sims=sims)


def scalar_eval(plist: list[jbr.Params]) -> list[float]:
    return [a_mix_of(jbr.simulate(p, dt=DT, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES,
                                  throw=False)) for p in plist]


def batch_eval(plist: list[jbr.Params]) -> list[float]:
    res = jbr.simulate_batch(plist, dt=DT, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES)
    return [a_mix_of(tr) for tr in res]


def subset(n_freq: int, n_load: int, k: int) -> list[int]:
    """k points spread over the flattened (frequency, load) grid with a stride that is
    not a multiple of the load count, so they cover the frequencies and the loads."""
    n = n_freq * n_load
    stride = max(1, n // k)
    while stride > 1 and math.gcd(stride, n_load) != 1:
        stride -= 1
    start = (n - stride * (k - 1) - 1) // 2
    return [start + stride * j for j in range(k)]


def compare(p_naive: np.ndarray, p_map: np.ndarray) -> list[tuple[str, str]]:
    """Per point: (who is wrong, how). Both methods only ever answer a pressure where
    a_mix >= target was simulated, so where they differ by more than the 0.1-psig
    tolerance the higher answer is not the least pressure: that method is wrong. A
    "no solution" against a found one is wrong too. ("", "") where they agree."""
    out = []
    for a, b in zip(p_naive, p_map):
        if np.isnan(a) and np.isnan(b):
            out.append(("", ""))
        elif np.isnan(a):
            out.append(("naive", "says no solution; the map found one"))
        elif np.isnan(b):
            out.append(("map", "says no solution; the naive bisection found one"))
        elif abs(a - b) <= TOL * (1 + 1e-9):
            out.append(("", ""))
        elif a > b:
            out.append(("naive", "too high: bisected past the first good window"))
        else:
            out.append(("map", "too high: a good window between two scan pressures"))
    return out


def run_naive(ds, n_points: int) -> dict:
    freqs, loads = ds["frequency"].values, ds["m_load"].values
    points = [(float(f), float(m)) for f in freqs for m in loads]
    p_map = ds["p_feed_min"].values.reshape(-1)
    # (a) all points, the same decisions in batched calls: counts and correctness
    r_all: dict[str, Any] = {}
    with timed(r_all):
        rep = naive_bisection(points, batch_eval)
    r_all.update(rep)
    r_all["verdict"] = compare(rep["p_min"], p_map)
    r_all["steps"] = int(sum(s * steps_per_run(f) for s, (f, _) in zip(rep["sims"], points)))
    # (b) the subset, scalar: one jbr.simulate per evaluation, one point at a time
    idx = subset(len(freqs), len(loads), n_points)
    r_sub: dict[str, Any] = {"idx": idx, "per_point": []}
    with timed(r_sub):
        for i in idx:
            t0 = time.perf_counter()
            one = naive_bisection([points[i]], scalar_eval)
            r_sub["per_point"].append(dict(i=i, f=points[i][0], m=points[i][1],
                                           p=float(one["p_min"][0]), sims=int(one["sims"][0]),
                                           wall=time.perf_counter() - t0))
    sub_p = np.array([d["p"] for d in r_sub["per_point"]])
    r_sub["sims"] = int(sum(d["sims"] for d in r_sub["per_point"]))
    r_sub["steps"] = int(sum(d["sims"] * steps_per_run(d["f"]) for d in r_sub["per_point"]))
    r_sub["verdict"] = [r_all["verdict"][i] for i in idx]
    r_sub["same_as_batched"] = bool(np.array_equal(sub_p, rep["p_min"][idx], equal_nan=True)
                                    and all(d["sims"] == rep["sims"][d["i"]]
                                            for d in r_sub["per_point"]))
    # extrapolation: the scalar cost per RK4 step measured on the subset, times the
    # exact RK4 steps the naive needs on all points
    r_sub["s_per_step"] = r_sub["wall"] / r_sub["steps"]
    r_all["extrapolated_wall"] = r_sub["s_per_step"] * r_all["steps"]
    r_all["points"] = points
    return dict(all=r_all, sub=r_sub)


# ----------------------------------------------------------------------------- 3. sweep
def axis_text(name: str, v: np.ndarray) -> str:
    lab = jbr.to_psig(v) if name == "p_feed" else v
    call = f"linspace({lab[0]:g}, {lab[-1]:g}, {len(v)})"
    return f"{name}=" + (f"psig({call})" if name == "p_feed" else call)


def sweep_params(axes: dict[str, np.ndarray]) -> list[jbr.Params]:
    """The sweep's parameter sets in its order (cartesian product, last axis fastest)."""
    names = list(axes)
    return [P0.replace(**dict(zip(names, v)))
            for v in itertools.product(*(a.tolist() for a in axes.values()))]


def run_sweep(axes: dict[str, np.ndarray], n_check: int = 4) -> dict:
    plist = sweep_params(axes)
    n = len(plist)
    steps = int(sum(steps_per_run(p.frequency) for p in plist))
    check_idx = sorted({0, n // 3, (2 * n) // 3, n - 1})[:n_check]
    # engine baseline: the same parameter sets in one simulate_batch call
    base: dict[str, Any] = {}
    with Probe({"kernel": (jbr._core, "run_batch")}) as pb, timed(base):
        res = jbr.simulate_batch(plist, dt=DT, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES)
    base["kernel"] = pb.t["kernel"]
    base["ok"] = int(np.sum(res.success))
    base_metrics = {i: jbr.metrics(res[i]) for i in check_idx}
    del res
    # the sweep: chunks through the batch kernel, reduced to §9 metrics
    sw: dict[str, Any] = {}
    targets = {"kernel": (jbr._core, "run_batch"),
               "simulate_batch": (SWEEP_MOD, "simulate_batch"),
               "metrics": (SWEEP_MOD, "metrics_arrays"),
               "dataset": (SWEEP_MOD, "_dataset")}
    with Probe(targets) as pb, timed(sw):
        ds = jbr.sweep(P0, progress=False, dt=DT, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES,
                       **axes)
    sw.update({k: pb.t[k] for k in targets})
    sw["chunks"] = pb.n["kernel"]
    sw["chunk_size"] = max(pb.sizes["simulate_batch"], default=0)
    sw["elapsed_attr"] = float(ds.attrs["elapsed_s"])
    sw["ok"] = int(ds["success"].sum())
    # answer check: sweep metrics = jbr.metrics(jbr.simulate(p)) = metrics of the
    # baseline's trajectories, at a few points
    flat = {k: ds[k].values.reshape(-1) for k in jbr.metrics(jbr.simulate(plist[0])).to_dict()}
    checks = []
    for i in check_idx:
        ref = jbr.metrics(jbr.simulate(plist[i], dt=DT, sample_dt=SAMPLE_DT, n_cycles=N_CYCLES))
        dev = max(abs(flat[k][i] - v) / max(abs(v), 1e-300) for k, v in ref.to_dict().items())
        dev_b = max(abs(getattr(base_metrics[i], k) - v) for k, v in ref.to_dict().items())
        checks.append(dict(i=i, p=plist[i], a_mix=ref.a_mix, dev=dev, dev_base=dev_b,
                           ok=dev <= 1e-12 and dev_b == 0.0))
    return dict(n=n, steps=steps, base=base, sweep=sw, checks=checks,
                axes_text=", ".join(axis_text(k, v) for k, v in axes.items()),
                chunk_size=sw["chunk_size"])


# ----------------------------------------------------------------------------- report
def fmt_e(x: float) -> str:
    m, e = f"{x:.2e}".split("e")
    return f"{m}×10^{int(e)}"


def render(M: dict, N: dict, S: dict, map_chk: list[dict], quick: bool, t_total: float) -> str:
    ds = M["ds"]
    sims, steps = map_steps(ds)
    npts = ds["frequency"].size * ds["m_load"].size
    n_no = int(ds["no_solution"].sum())
    n_nonmono = int((ds["n_crossings"] > 1).sum())
    psi = jbr.psig(1.0)
    L: list[str] = []
    add = L.append
    add("## map: the operating map and sweeps (issue 3)\n")
    add(f"Rig `jbr.Params()`, {N_CYCLES} cycles per run at dt = {DT:g} s, metrics of the "
        f"last 5 cycles, target a_mix ≥ {A_TARGET:g} m/s², p_feed 5–100 psig to 0.1 psig. "
        f"2 logical cores shared with other jobs: every timing gives the 1-min load "
        f"average before → after it and the CPU time the benchmark got (CPU/wall = cores "
        f"used; 2.0 would be the whole machine).\n")

    # 1. map
    d = M
    add(f"### 1. `{d['cmd']}`\n")
    add(f"- {ds['frequency'].size} frequencies × {ds['m_load'].size} loads = {npts} points; "
        f"{ds.attrs['n_scan']}-point scan + {ds.attrs['n_bisection_steps']} batched "
        f"bisection steps: **{int(ds.attrs['n_simulations']):,} simulations** "
        f"({steps / 1e6:.0f}×10^6 RK4 steps)"
        + ("" if sims == int(ds.attrs["n_simulations"]) else
           f" [step count from {sims} sims: MISMATCH]") + ".")
    add(f"- **{d['wall']:.1f} s end to end** (the command in a subprocess: start-up, "
        f"map, figure, CSV, netCDF); the map computation itself "
        f"{float(ds.attrs['elapsed_s']):.1f} s = {steps / float(ds.attrs['elapsed_s']):.3g} "
        f"RK4 steps/s. CPU {d['cpu']:.1f} s (CPU/wall {d['cpu'] / d['wall']:.2f}); load "
        f"{d['load_before']:.2f} → {d['load_after']:.2f}.")
    add(f"- The command's own estimate before it started: {d['estimate']:g} s "
        f"(from a throughput measured at start, {SWEEP_MOD.lane_steps_per_second():.2e} "
        f"lane-steps/s per core); real time / estimate = "
        f"{float(ds.attrs['elapsed_s']) / d['estimate']:.2f}.")
    verdict = "met" if d["wall"] < MAP_TARGET_S else "missed"
    add(f"- Target < {MAP_TARGET_S:g} s: **{verdict}**.")
    add(f"- Result: {npts - n_no} points with a solution, {n_no} with none in range, "
        f"{n_nonmono} where a_mix crosses the target more than once along the scan (not "
        f"monotonic in p_feed). The command printed:\n")
    add("```\n" + d["stdout"] + "\n```\n")

    # 2. naive
    A, B_ = N["all"], N["sub"]
    sub_pts = ", ".join(f"({p['f']:g} Hz, {p['m']:g} kg)" for p in B_["per_point"])
    n_sub = len(B_["idx"])
    def count(verdicts, who):
        return sum(1 for w, _ in verdicts if w == who)

    add("### 2. Naive: independent scalar bisection per point\n")
    add("Each point alone: a_mix at 5 psig (good → 5 psig), at 100 psig (not good → no "
        "solution), then bisection of [5, 100] psig to 0.1 psig assuming monotonicity "
        "(10 halvings), one `jbr.simulate` + `jbr.metrics` per evaluation.\n")
    add(f"- **Timed on {n_sub} of the {npts} points** (a stride of {B_['idx'][1] - B_['idx'][0] if n_sub > 1 else 1} points through the "
        f"flattened frequency × load grid, prime to the load count so the subset spans "
        f"the loads and frequencies; fixed in advance, not picked from the map): {sub_pts}. "
        f"{B_['sims']} simulations, {B_['steps'] / 1e6:.1f}×10^6 RK4 steps, "
        f"**{B_['wall']:.1f} s** (CPU {B_['cpu']:.1f} s; load {B_['load_before']:.2f} → "
        f"{B_['load_after']:.2f}) = {B_['s_per_step'] * 1e9:.0f} ns per RK4 step (one "
        f"useful lane of an 8-lane block, one thread).")
    add(f"- **All {npts} points, extrapolated**: the same decisions replayed in batched "
        f"calls give the exact count, **{int(A['sims'].sum()):,} simulations** "
        f"({A['steps'] / 1e6:.0f}×10^6 RK4 steps); at the subset's measured cost per step "
        f"that is **≈ {A['extrapolated_wall']:.0f} s** "
        f"({A['extrapolated_wall'] / 60:.1f} min), "
        f"**{A['extrapolated_wall'] / d['wall']:.1f}× the `jbr map` time** "
        f"({A['extrapolated_wall'] / float(ds.attrs['elapsed_s']):.1f}× its computation) "
        f"for {int(A['sims'].sum()) / int(ds.attrs['n_simulations']):.2f}× its simulations. "
        f"The batched replay itself took {A['wall']:.1f} s: the speed of `jbr map` comes "
        f"from batching, not from the search; the scan is what its extra simulations "
        f"buy, and it is what makes the answers right (below).")
    add(f"- The scalar runs on the subset gave exactly the replay's answers and "
        f"counts: **{'yes' if B_['same_as_batched'] else 'NO'}**.")
    add(f"- **Wrong against the scan + bisection map** (differs by more than 0.1 psig or "
        f"disagrees on whether a solution exists, and the map's answer is the lower one): "
        f"**{count(B_['verdict'], 'naive')} of the {n_sub} timed points**, "
        f"{count(A['verdict'], 'naive')} of all {npts} in the replay. Both methods only "
        f"answer pressures where a_mix ≥ {A_TARGET:g} was simulated, so the higher of two "
        f"differing answers is wrong; the other way round the naive bisection caught the "
        f"map out at {count(B_['verdict'], 'map')} timed and {count(A['verdict'], 'map')} "
        f"replayed points (good windows narrower than the "
        f"{(P_HI - P_LO) / (int(ds.attrs['n_scan']) - 1) / psi:g}-psig scan spacing).")
    if any(w for w, _ in A["verdict"]):
        add("\n| frequency | load | naive p_min | map p_min | map n_crossings | wrong | why |")
        add("|---:|---:|---:|---:|---:|---|---|")
        pm = ds["p_feed_min"].values.reshape(-1)
        nc = ds["n_crossings"].values.reshape(-1)
        for i, (who, why) in enumerate(A["verdict"]):
            if not who:
                continue
            f, m = A["points"][i]
            pn = A["p_min"][i]
            tag = " (timed)" if i in B_["idx"] else ""
            add(f"| {f:g} Hz | {m:g} kg | "
                + ("none" if np.isnan(pn) else f"{pn / psi:.2f} psig") + " | "
                + ("none" if np.isnan(pm[i]) else f"{pm[i] / psi:.2f} psig")
                + f" | {nc[i]} | {who}{tag} | {why} |")
    add("")

    # 3. sweep
    b, s = S["base"], S["sweep"]
    n, st = S["n"], S["steps"]
    ratio = b["wall"] / s["wall"]
    ratio_cpu = b["cpu"] / s["cpu"]
    outside = s["wall"] - s["kernel"]
    add(f"### 3. A {n:,}-run sweep vs the engine's batch throughput\n")
    add(f"`jbr.sweep({S['axes_text']})`, {st / 1e6:.0f}×10^6 RK4 steps, default chunks "
        f"of {S['chunk_size']} runs ({s['chunks']} kernel calls); the baseline is "
        f"`jbr.simulate_batch` on the same {n:,} parameter sets in one call (trajectories "
        f"returned, no metrics).\n")
    add("| | wall | runs/s | RK4 steps/s | CPU | cores got (CPU/wall) | load before → after |")
    add("|---|---:|---:|---:|---:|---:|---|")
    for label, r in (("engine: `simulate_batch`, one call", b), ("`jbr.sweep`", s)):
        add(f"| {label} | {r['wall']:.1f} s | {n / r['wall']:.0f} | {fmt_e(st / r['wall'])} "
            f"| {r['cpu']:.1f} s | {r['cpu'] / r['wall']:.2f} | {r['load_before']:.2f} → "
            f"{r['load_after']:.2f} |")
    add(f"\n**Throughput ratio sweep / engine: {ratio_cpu:.3f} by CPU time** (work done per "
        f"CPU-second, the comparison the other jobs on the machine disturb least); "
        f"{ratio:.3f} by wall time, which mostly says how many of the 2 cores the other "
        f"jobs left to each run ({b['cpu'] / b['wall']:.2f} vs {s['cpu'] / s['wall']:.2f}). "
        f"The split of the sweep's own wall time, measured inside the same run, does not "
        f"depend on the load:\n")
    add("| part of the sweep | time | share |")
    add("|---|---:|---:|")
    parts = [
        ("kernel (`_core.run_batch`, summed over chunks)", s["kernel"]),
        ("engine Python layer (`simulate_batch` checks, packing, Trajectory objects)",
         s["simulate_batch"] - s["kernel"]),
        ("metric reduction (`metrics_arrays`: resample, Savitzky–Golay, peaks)", s["metrics"]),
        ("rest of the chunk loop (per-run dt checks, grouping, storing)",
         s["elapsed_attr"] - s["simulate_batch"] - s["metrics"]),
        ("set-up and result (Params of the product, axis checks, Dataset)",
         s["wall"] - s["elapsed_attr"]),
    ]
    for name, t in parts:
        add(f"| {name} | {t:.2f} s | {100 * t / s['wall']:.1f}% |")
    over = outside / s["wall"]
    add(f"\nPython overhead of the sweep (everything but the kernel): **{100 * over:.1f}%** "
        f"of its wall time (target < {100 * OVERHEAD_TARGET:g}%: "
        f"**{'met' if over < OVERHEAD_TARGET else 'missed'}**); of that, the chunking and "
        f"reduction proper (everything but the kernel and the engine's own Python layer, "
        f"which the one-call baseline pays too): "
        f"{100 * (outside - (s['simulate_batch'] - s['kernel'])) / s['wall']:.1f}%. "
        f"For comparison the baseline spent {b['kernel']:.1f} s of its {b['wall']:.1f} s "
        f"in the kernel ({100 * (1 - b['kernel'] / b['wall']):.1f}% Python). The sweep's "
        f"{s['chunks']} kernel calls took {s['kernel'] / b['kernel']:.2f}× the one call's "
        f"kernel time: the load of the other jobs, plus the tail of each chunk, where one "
        f"thread waits for the other's last block.\n")

    # checks
    add("### Answer checks\n")
    for c in map_chk:
        if c["why"] == "no solution in range":
            add(f"- Map, {c['why']} ({c['f']:g} Hz, {c['m']:g} kg): `jbr.simulate` at "
                f"100 psig gives a_mix = {c['a']:.2f} m/s² < {A_TARGET:g}: "
                f"**{'pass' if c['ok'] else 'FAIL'}**.")
            continue
        below = ("" if c["below"] is None else
                 f"; at p_feed_min − {c['width_psig']:.4f} psig (the lower end of the final "
                 f"bracket) {c['below']:.2f} m/s² < {A_TARGET:g}")
        add(f"- Map, {c['why']} ({c['f']:g} Hz, {c['m']:g} kg): `jbr.simulate` at "
            f"p_feed_min = {c['p_psig']:.3f} psig gives a_mix = {c['a']:.3f} m/s² ≥ "
            f"{A_TARGET:g} (map: {c['a_map']:.3f}){below}: **{'pass' if c['ok'] else 'FAIL'}**.")
    worst = max(c["dev"] for c in S["checks"])
    add(f"- Sweep, {len(S['checks'])} points (flat indices "
        f"{', '.join(str(c['i']) for c in S['checks'])}): all five metrics against "
        f"`jbr.metrics(jbr.simulate(p))`, worst relative difference {worst:.1e}; the "
        f"baseline's trajectories give the same metrics exactly: "
        f"**{'pass' if all(c['ok'] for c in S['checks']) else 'FAIL'}**. Runs that "
        f"integrated: sweep {s['ok']:,}/{n:,}, baseline {b['ok']:,}/{n:,}.")
    add(f"- Naive scalar runs = batched replay on the timed subset: "
        f"**{'pass' if N['sub']['same_as_batched'] else 'FAIL'}**.\n")
    add(f"Benchmark wall time {t_total:.0f} s" + (" (`--quick`)." if quick else "."))
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="3x3 map, 3 naive points, 10^3-run sweep; does not write RESULTS.md")
    ap.add_argument("--no-write", action="store_true", help="print, do not write RESULTS.md")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    write = not (args.no_write or args.quick)
    t_start = time.perf_counter()

    with tempfile.TemporaryDirectory(prefix="bench_map_") as tmp:
        print(f"1/3 jbr map ({cfg['freq']} Hz x {cfg['load']} kg) ...", flush=True)
        M = run_cli_map(cfg["freq"], cfg["load"], Path(tmp))
    print(f"    {M['wall']:.1f} s, {int(M['ds'].attrs['n_simulations'])} simulations; "
          "checking the map ...", flush=True)
    map_chk = check_map(M["ds"])
    print(f"2/3 naive bisection ({cfg['naive_points']} points scalar, all batched) ...",
          flush=True)
    N = run_naive(M["ds"], cfg["naive_points"])
    print(f"    subset {N['sub']['wall']:.1f} s; extrapolated {N['all']['extrapolated_wall']:.0f} s",
          flush=True)
    n_sweep = math.prod(len(v) for v in cfg["sweep"].values())
    print(f"3/3 {n_sweep}-run sweep and the engine baseline ...", flush=True)
    S = run_sweep(cfg["sweep"])
    md = render(M, N, S, map_chk, args.quick, time.perf_counter() - t_start)
    print(md)
    ok = (all(c["ok"] for c in map_chk) and all(c["ok"] for c in S["checks"])
          and N["sub"]["same_as_batched"])
    if write:
        from _results import write_section

        write_section("map", md)
        print(f"wrote the map section of {Path(__file__).with_name('RESULTS.md')}")
    if not ok:
        print("ANSWER CHECK FAILED", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
