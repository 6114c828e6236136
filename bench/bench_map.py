"""Operating-map and sweep benchmark (issues 3 and 10; MODEL.md v2 §9).

1. The default ``jbr map`` (frequency 3-8 Hz x 11, load 2-8 kg x 7, a_mix >=
   55 m/s², 5-100 psig on the default grid, robust over the default band), run as the
   real command in a subprocess ``--repeat`` times (and once more with ``--report``):
   end-to-end wall and CPU time, the
   map computation's own time, simulations used. Baseline in the same run: the same
   number of simulations of the same parameter sets in one ``jbr.simulate_batch`` call
   (what the kernel alone needs), so the map's search and metric overhead is a ratio.
2. The cost of the resolution: the map at 5, 2.5 and 1.25 psig (in process), time and
   simulations, and how many points' answers move against the finest grid — what the
   default resolution buys.
3. What the default map says: how many of the 77 points each answer and each flag
   covers, the steady-state classes at the answers, impact speeds and air consumption.
4. A 10^4-run ``jbr.sweep`` against the engine's own batch throughput, with the sweep's
   time split into kernel, engine Python layer, metric reduction and set-up.

Every part checks its answer with ``jbr.simulate`` + ``jbr.metrics`` (the robust answer
holds at every grid pressure of its band and not just below the final bracket; sweep
metrics equal those of single runs). Figures, load averages and the machine go to the
``map`` section of ``bench/RESULTS.md`` with the code revision.

    python bench/bench_map.py            # full run
    python bench/bench_map.py --quick    # 3x3 map, 10^3-run sweep; does not write

The machine is shared: wall times move with the load of other jobs, so the CPU time is
given next to them (CPU/wall = the cores the benchmark actually got).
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
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

import jbr

sys.path.insert(0, str(Path(__file__).parent))

SWEEP_MOD = sys.modules["jbr.sweep"]  # the module (``jbr.sweep`` is the function)
P0 = jbr.Params()
N_CYCLES = 12
A_TARGET = 55.0
PSI = jbr.psig(1.0)
MAP_TARGET_S = 60.0
OVERHEAD_TARGET = 0.10

FULL = dict(freq="3:8:11", load="2:8:7", repeat=3, resolutions=(5.0, 2.5, 1.25),
            sweep=dict(p_feed=jbr.psig(np.linspace(10.0, 60.0, 25)),
                       frequency=np.linspace(5.0, 8.0, 20), m_load=np.linspace(2.0, 8.0, 20)))
QUICK = dict(freq="3:8:3", load="2:8:3", repeat=1, resolutions=(5.0, 2.5),
             sweep=dict(p_feed=jbr.psig(np.linspace(10.0, 60.0, 10)),
                        frequency=np.linspace(5.0, 8.0, 10), m_load=np.linspace(2.0, 8.0, 10)))


# ----------------------------------------------------------------------------- helpers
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
        self.sizes: dict[str, list[int]] = {k: [] for k in targets}
        self._undo: list[tuple[Any, str, Any]] = []

    def __enter__(self) -> Probe:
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


def revision() -> str:
    from _results import REVISION

    return REVISION


REVISION = revision()  # at the start: the code the figures come from


def median(xs: list[float]) -> float:
    return float(np.median(xs))


# ----------------------------------------------------------------------------- 1. map
def run_cli_map(freq: str, load: str, out: Path, report: bool = False) -> dict:
    """The real ``jbr map`` command (defaults unless a smaller grid is asked), with
    ``--report`` when asked."""
    exe = Path(sys.executable).with_name("jbr")
    cmd = [str(exe) if exe.exists() else sys.executable, "map", "--out", str(out),
           "--no-progress"] + (["--report", str(out / "report")] if report else [])
    if not exe.exists():
        cmd[1:1] = ["-m", "jbr.cli"]
    if (freq, load) != (FULL["freq"], FULL["load"]):
        cmd += ["--frequency", freq, "--load", load]
    args = cmd[cmd.index("map"):]
    shown = [a for k, a in enumerate(args)
             if str(out) not in a and not (a in ("--out", "--report") and k + 1 < len(args)
                                           and str(out) in args[k + 1])]
    r: dict[str, Any] = {"cmd": "jbr " + " ".join(shown)}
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
    if report:
        r["report_bytes"] = (out / "report" / "index.html").stat().st_size
    return r


def map_params(ds) -> list[jbr.Params]:
    """The scan's parameter sets (every point at every grid pressure)."""
    return [P0.replace(frequency=float(f), m_load=float(m), p_feed=float(p))
            for f in ds["frequency"].values for m in ds["m_load"].values
            for p in ds["p_scan"].values]


def engine_baseline(ds) -> dict:
    """The kernel alone on as many runs as the map simulated: its scan's parameter sets
    (plus as many again from the start of the list for the bisection runs), one
    ``simulate_batch`` call, trajectories only."""
    scan = map_params(ds)
    n = int(ds.attrs["n_simulations"])
    plist = (scan * (n // len(scan) + 1))[:n]
    r: dict[str, Any] = {"n": n}
    with timed(r):
        jbr.simulate_batch(plist, n_cycles=N_CYCLES)
    return r


def check_map(ds) -> list[dict]:
    """Re-simulate at a few points with jbr.simulate: the robust answer reaches the
    target there and at every grid pressure of its band, not at the lower end of its
    final bracket; a point with no answer stays below the target at the grid's top."""
    band = ds.attrs["band_pa"]
    spacing = ds.attrs["resolution_pa"]
    width = spacing / 2 ** int(ds.attrs["n_bisection_steps"])
    flat = ds.stack(pt=("frequency", "m_load"))
    rob = np.flatnonzero(np.isfinite(flat["p_feed_robust"].values))
    picks: dict[int, str] = {}
    if rob.size:
        vals = flat["p_feed_robust"].values[rob]
        picks[int(rob[np.argmin(vals)])] = "lowest p_feed_robust"
        picks.setdefault(int(rob[np.argmax(vals)]), "highest p_feed_robust")
        iso = rob[flat["flag_isolated"].values[rob]]
        if iso.size:
            picks.setdefault(int(iso[len(iso) // 2]), "isolated window below the answer")
    out = []
    for i, why in picks.items():
        pt = flat.isel(pt=i)
        f, m = float(pt["frequency"]), float(pt["m_load"])
        p_rob, p_grid = float(pt["p_feed_robust"]), float(pt["p_feed_robust_grid"])
        base = P0.replace(frequency=f, m_load=m)

        def a_at(p: float) -> float:
            return jbr.metrics(jbr.simulate(base.replace(p_feed=p))).a_mix

        a_rob = a_at(p_rob)
        band_p = p_grid + spacing * np.arange(round(band / spacing) + 1)
        a_band = [a_at(float(p)) for p in band_p]
        below = None if bool(pt["at_lower_bound"]) or p_rob == p_grid - spacing else \
            a_at(p_rob - width)
        ok = (a_rob >= A_TARGET and math.isclose(a_rob, float(pt["a_mix_at_robust"]),
                                                  rel_tol=1e-9)
              and min(a_band) >= A_TARGET and (below is None or not below >= A_TARGET))
        out.append(dict(why=why, f=f, m=m, p_psig=p_rob / PSI, a=a_rob,
                        a_map=float(pt["a_mix_at_robust"]), band_psig=band_p / PSI,
                        a_band=a_band, below=below, width_psig=width / PSI, ok=ok))
    nos = np.flatnonzero(flat["no_solution"].values)
    if nos.size:
        pt = flat.isel(pt=int(nos[0]))
        f, m = float(pt["frequency"]), float(pt["m_load"])
        p_top = float(ds["p_scan"].values[-1])
        a_top = jbr.metrics(jbr.simulate(P0.replace(frequency=f, m_load=m, p_feed=p_top))).a_mix
        out.append(dict(why="no solution in range", f=f, m=m, p_psig=p_top / PSI, a=a_top,
                        ok=not a_top >= A_TARGET))
    return out


# ----------------------------------------------------------------------- 2. resolution
def run_resolutions(freq: str, load: str, resolutions: tuple[float, ...]) -> list[dict]:
    out = []
    for res in resolutions:
        r: dict[str, Any] = {"res": res}
        with timed(r):
            ds = jbr.operating_map(frequency=grid(freq), m_load=grid(load),
                                   resolution=jbr.psig(res), progress=False)
        r["ds"] = ds
        out.append(r)
    fine = out[-1]["ds"]
    for r in out:
        for name in ("min", "robust"):
            a = r["ds"][f"p_feed_{name}_psig"].values
            b = fine[f"p_feed_{name}_psig"].values
            both = np.isfinite(a) & np.isfinite(b)
            r[f"moved_{name}"] = int(np.sum(np.isfinite(a) != np.isfinite(b))
                                     + np.sum(both & (np.abs(a - b) > r["res"])))
    return out


# ----------------------------------------------------------------------------- 4. sweep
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
    check_idx = sorted({0, n // 3, (2 * n) // 3, n - 1})[:n_check]
    base: dict[str, Any] = {}
    with Probe({"kernel": (jbr._core, "run_batch")}) as pb, timed(base):
        res = jbr.simulate_batch(plist, n_cycles=N_CYCLES)
    base["kernel"] = pb.t["kernel"]
    base["ok"] = int(np.sum(res.success))
    base_metrics = {i: jbr.metrics(res[i]) for i in check_idx}
    del res
    sw: dict[str, Any] = {}
    targets = {"kernel": (jbr._core, "run_batch"),
               "simulate_batch": (SWEEP_MOD, "simulate_batch"),
               "metrics": (SWEEP_MOD, "metrics_arrays"),
               "dataset": (SWEEP_MOD, "_dataset")}
    with Probe(targets) as pb, timed(sw):
        ds = jbr.sweep(P0, progress=False, n_cycles=N_CYCLES, **axes)
    sw.update({k: pb.t[k] for k in targets})
    sw["chunks"] = pb.n["kernel"]
    sw["chunk_size"] = max(pb.sizes["simulate_batch"], default=0)
    sw["elapsed_attr"] = float(ds.attrs["elapsed_s"])
    sw["ok"] = int(ds["success"].sum())
    names = [k for k in jbr.metrics(jbr.simulate(plist[0])).to_dict() if k != "steady"]
    flat = {k: ds[k].values.reshape(-1) for k in names}
    checks = []
    for i in check_idx:
        ref = jbr.metrics(jbr.simulate(plist[i], n_cycles=N_CYCLES))
        rd = {k: float(getattr(ref, k)) for k in names}
        dev = max(abs(flat[k][i] - v) / max(abs(v), 1e-300) for k, v in rd.items()
                  if np.isfinite(v))
        dev_b = max(abs(float(getattr(base_metrics[i], k)) - v) for k, v in rd.items()
                    if np.isfinite(v))
        checks.append(dict(i=i, dev=dev, dev_base=dev_b, ok=dev <= 1e-12 and dev_b == 0.0))
    return dict(n=n, base=base, sweep=sw, checks=checks,
                axes_text=", ".join(axis_text(k, v) for k, v in axes.items()))


# ----------------------------------------------------------------------------- report
def render(maps: list[dict], B: dict, R: list[dict], S: dict, chk: list[dict],
           quick: bool, t_total: float) -> str:
    ds = maps[0]["ds"]
    a = ds.attrs
    npts = ds["frequency"].size * ds["m_load"].size
    L: list[str] = []
    add = L.append
    add("## map: the operating map and sweeps (issues 3, 10)\n")
    add(f"Code revision **{REVISION}**. Rig `jbr.Params()`, {N_CYCLES} measured-for cycles "
        f"+ 1 unmeasured per run (MODEL.md v2 §9) at dt = {a['dt']:g} s, metrics of the "
        f"last {a['n_measure']} of the {N_CYCLES}, target a_mix ≥ {A_TARGET:g} m/s², "
        f"p_feed {a['p_range_pa'][0] / PSI:g}–{a['p_range_pa'][1] / PSI:g} psig on a "
        f"{a['resolution_pa'] / PSI:g}-psig grid, bisection to {a['tol_pa'] / PSI:g} psig, "
        f"robust band {a['band_pa'] / PSI:g} psig. 2 logical cores, possibly shared: each "
        "timing gives the CPU time next to the wall time and the 1-min load average.\n")
    plain = maps[:-1]
    walls = [m["wall"] for m in plain]
    comps = [float(m["ds"].attrs["elapsed_s"]) for m in plain]
    cpus = [m["cpu"] for m in plain]
    add(f"### 1. `{maps[0]['cmd']} --out TMPDIR`\n")
    add(f"- {ds['frequency'].size} frequencies × {ds['m_load'].size} loads = {npts} points; "
        f"{a['n_scan']} grid pressures + {a['n_bisection_steps']} batched bisection steps: "
        f"**{a['n_simulations']:,} simulations**.")
    add(f"- **{median(walls):.1f} s end to end** (median of {len(plain)} runs of the command "
        f"in a subprocess: start-up, map, figure, CSV, netCDF; runs: "
        f"{', '.join(f'{w:.1f}' for w in walls)} s); the map computation itself "
        f"**{median(comps):.1f} s** (median); CPU {median(cpus):.1f} s (CPU/wall "
        f"{median(cpus) / median(walls):.2f}); load {maps[0]['load_before']:.2f} → "
        f"{maps[-1]['load_after']:.2f}.")
    add(f"- Baseline in the same run: the kernel alone, {B['n']:,} runs of the map's "
        f"parameter sets in one `simulate_batch` call: {B['wall']:.1f} s (CPU "
        f"{B['cpu']:.1f} s). Map computation / kernel alone = "
        f"**{median(comps) / B['wall']:.2f}** (search, metrics, Dataset).")
    add(f"- The command's own estimate before it started: {maps[0]['estimate']:.0f} s.")
    add(f"- Target < {MAP_TARGET_S:g} s end to end: "
        f"**{'met' if median(walls) < MAP_TARGET_S else 'missed'}**.")
    rep = maps[-1]
    add(f"- With `--report` (one more run): {rep['wall']:.1f} s end to end, of which the map "
        f"computation {float(rep['ds'].attrs['elapsed_s']):.1f} s; the HTML page (map, "
        f"table and the {npts} scan plots, images embedded) is "
        f"{rep['report_bytes'] / 1e6:.1f} MB.")
    add("\nThe command printed:\n\n```\n" + maps[0]["stdout"] + "\n```\n")

    add("### 2. What the resolution costs and buys\n")
    add("The same map in process (`jbr.operating_map`) at each grid spacing; *moved*: "
        "points whose answer differs from the finest grid's by more than that spacing, "
        "or exists on one grid only.\n")
    add("| resolution | grid pressures | simulations | wall | CPU | p_feed_min moved | "
        "p_feed_robust moved |")
    add("|---:|---:|---:|---:|---:|---:|---:|")
    for r in R:
        d = r["ds"].attrs
        add(f"| {r['res']:g} psig | {d['n_scan']} | {d['n_simulations']:,} | "
            f"{r['wall']:.1f} s | {r['cpu']:.1f} s | {r['moved_min']} of {npts} | "
            f"{r['moved_robust']} of {npts} |")
    add("")

    add("### 3. What the default map says\n")
    counts = [
        ("have a p_feed_min", np.isfinite(ds["p_feed_min"].values)),
        ("have a p_feed_robust", np.isfinite(ds["p_feed_robust"].values)),
        ("p_feed_robust > p_feed_min (the least pressure is no operating point)",
         ds["p_feed_robust"].values > ds["p_feed_min"].values + 1e-6),
        ("no pressure in range reaches the target", ds["no_solution"].values),
        ("no band in range holds", ds["no_robust"].values),
        ("flagged isolated", ds["flag_isolated"].values),
        ("flagged not periodic at the answer", ds["flag_not_periodic"].values),
        ("flagged impact-driven at the answer", ds["flag_impact"].values),
        ("flagged (any)", ds["flagged"].values),
        ("a_mix crosses the target more than once along the grid",
         ds["n_crossings"].values > 1),
    ]
    add("| points that … | count of " + str(npts) + " |")
    add("|---|---:|")
    for name, v in counts:
        add(f"| {name} | {int(np.sum(v))} |")
    st = ds["steady_at_robust"].values
    has = np.isfinite(ds["p_feed_robust"].values)
    classes = {c: int(np.sum(st[has] == c)) for c in ("periodic", "period-2", "unsettled")}
    imp = np.maximum(ds["impact_speed_bottom_at_robust"].values,
                     ds["impact_speed_top_at_robust"].values)[has]
    air = ds["air_nlpm_at_robust"].values[has]
    if has.any():
        add(f"\nAt the {int(has.sum())} robust answers: steady state "
            + ", ".join(f"{k} {v}" for k, v in classes.items())
            + f"; largest impact speed median {np.median(imp):.2f} m/s (max {imp.max():.2f}); "
            f"air consumption {air.min():.0f}–{air.max():.0f} NL/min (median "
            f"{np.median(air):.0f}).")
    rec = jbr.recommended(ds)
    if len(rec):
        add("\nRecommended operating point per load (least air at p_feed_robust):\n")
        add("| load | frequency | p_feed_robust | air | largest impact speed | steady |")
        add("|---:|---:|---:|---:|---:|---|")
        for _, r in rec.iterrows():
            add(f"| {r['load_kg']:g} kg | {r['frequency_hz']:g} Hz | "
                f"{r['p_feed_robust_psig']:.1f} psig | {r['air_nlpm']:.0f} NL/min | "
                f"{r['impact_speed_m_s']:.2f} m/s | {r['steady']} |")
    add("")

    b, s, n = S["base"], S["sweep"], S["n"]
    add(f"### 4. A {n:,}-run sweep vs the engine's batch throughput\n")
    add(f"`jbr.sweep({S['axes_text']})`, default chunks of {s['chunk_size']} runs "
        f"({s['chunks']} kernel calls); the baseline is `jbr.simulate_batch` on the same "
        f"{n:,} parameter sets in one call (trajectories returned, no metrics).\n")
    add("| | wall | runs/s | CPU | CPU/wall | load before → after |")
    add("|---|---:|---:|---:|---:|---|")
    for name, r in (("engine: `simulate_batch`, one call", b), ("`jbr.sweep`", s)):
        add(f"| {name} | {r['wall']:.1f} s | {n / r['wall']:.0f} | {r['cpu']:.1f} s | "
            f"{r['cpu'] / r['wall']:.2f} | {r['load_before']:.2f} → {r['load_after']:.2f} |")
    add(f"\nThroughput ratio sweep / engine: **{b['cpu'] / s['cpu']:.3f} by CPU time**, "
        f"{b['wall'] / s['wall']:.3f} by wall time. The split of the sweep's wall time:\n")
    add("| part of the sweep | time | share |")
    add("|---|---:|---:|")
    parts = [
        ("kernel (`_core.run_batch`, summed over chunks)", s["kernel"]),
        ("engine Python layer (`simulate_batch` checks, packing, Trajectory objects)",
         s["simulate_batch"] - s["kernel"]),
        ("metric reduction (`metrics_arrays`: resample, Savitzky–Golay, peaks, impacts, air)",
         s["metrics"]),
        ("rest of the chunk loop (per-run dt checks, grouping, storing)",
         s["elapsed_attr"] - s["simulate_batch"] - s["metrics"]),
        ("set-up and result (Params of the product, axis checks, Dataset)",
         s["wall"] - s["elapsed_attr"]),
    ]
    for name, t in parts:
        add(f"| {name} | {t:.2f} s | {100 * t / s['wall']:.1f}% |")
    over = (s["wall"] - s["kernel"]) / s["wall"]
    add(f"\nPython overhead of the sweep (everything but the kernel): **{100 * over:.1f}%** "
        f"of its wall time (target < {100 * OVERHEAD_TARGET:g}%: "
        f"**{'met' if over < OVERHEAD_TARGET else 'missed'}**).\n")

    add("### Answer checks\n")
    for c in chk:
        if c["why"] == "no solution in range":
            add(f"- {c['why']} ({c['f']:g} Hz, {c['m']:g} kg): `jbr.simulate` at "
                f"{c['p_psig']:g} psig gives a_mix = {c['a']:.2f} m/s² < {A_TARGET:g}: "
                f"**{'pass' if c['ok'] else 'FAIL'}**.")
            continue
        below = ("" if c["below"] is None else
                 f"; at p_feed_robust − {c['width_psig']:.4f} psig (the lower end of the "
                 f"final bracket) {c['below']:.2f} m/s² < {A_TARGET:g}")
        band = ", ".join(f"{p:g}: {x:.1f}" for p, x in zip(c["band_psig"], c["a_band"]))
        add(f"- {c['why']} ({c['f']:g} Hz, {c['m']:g} kg): `jbr.simulate` at p_feed_robust "
            f"= {c['p_psig']:.3f} psig gives a_mix = {c['a']:.3f} m/s² (map: "
            f"{c['a_map']:.3f}); over the band's grid pressures (psig: m/s²) {band}{below}: "
            f"**{'pass' if c['ok'] else 'FAIL'}**.")
    worst = max(c["dev"] for c in S["checks"])
    add(f"- Sweep, {len(S['checks'])} points: every scalar §9 metric against "
        f"`jbr.metrics(jbr.simulate(p))`, worst relative difference {worst:.1e}; the "
        f"baseline's trajectories give the same metrics exactly: "
        f"**{'pass' if all(c['ok'] for c in S['checks']) else 'FAIL'}**. Runs that "
        f"integrated: sweep {s['ok']:,}/{n:,}, baseline {b['ok']:,}/{n:,}.\n")
    add(f"Benchmark wall time {t_total:.0f} s" + (" (`--quick`)." if quick else "."))
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="3x3 map, two resolutions, 10^3-run sweep; does not write RESULTS.md")
    ap.add_argument("--no-write", action="store_true", help="print, do not write RESULTS.md")
    ap.add_argument("--repeat", type=int, help="runs of the jbr map command (default 3)")
    ap.add_argument("--section", default="map",
                    help="RESULTS.md section (another name, e.g. map-amd, keeps a second "
                         "machine's run beside the first)")
    args = ap.parse_args(argv)
    cfg = dict(QUICK if args.quick else FULL)
    if args.repeat:
        cfg["repeat"] = args.repeat
    write = not (args.no_write or args.quick)
    t_start = time.perf_counter()
    maps = []
    for k in range(cfg["repeat"] + 1):  # the last one with --report
        with tempfile.TemporaryDirectory(prefix="bench_map_") as tmp:
            print(f"1/4 jbr map ({cfg['freq']} Hz x {cfg['load']} kg), run {k + 1} ...",
                  flush=True)
            maps.append(run_cli_map(cfg["freq"], cfg["load"], Path(tmp),
                                    report=k == cfg["repeat"]))
        print(f"    {maps[-1]['wall']:.1f} s", flush=True)
    B = engine_baseline(maps[0]["ds"])
    chk = check_map(maps[0]["ds"])
    print("2/4 resolutions ...", flush=True)
    R = run_resolutions(cfg["freq"], cfg["load"], cfg["resolutions"])
    n_sweep = math.prod(len(v) for v in cfg["sweep"].values())
    print(f"3/4 {n_sweep}-run sweep and the engine baseline ...", flush=True)
    S = run_sweep(cfg["sweep"])
    md = render(maps, B, R, S, chk, args.quick, time.perf_counter() - t_start)
    print(md)
    ok = all(c["ok"] for c in chk) and all(c["ok"] for c in S["checks"])
    if write:
        from _results import on_machine, write_section

        if args.section != "map":  # a second machine's run: its heading names the machine
            md = on_machine(md)
        write_section(args.section, md)
        print(f"wrote the {args.section} section of {Path(__file__).with_name('RESULTS.md')}")
    if not ok:
        print("ANSWER CHECK FAILED", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
