"""The ``jbr`` command line: one entry point, one subcommand per job. Lab units at the
edge (psig, Hz, kg); every other Params field by name with ``--set field=value`` (SI)."""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .metrics import A_MIX_GOOD
from .opmap import DEFAULT_BAND, DEFAULT_RESOLUTION
from .params import FIELD_NAMES, FIELDS, PSI, Params, psig
from .simulate import DEFAULT_DT

__all__ = ["main", "build_parser", "params_from_args", "add_params_options"]

# Subcommands that live with their area: module path -> add_subcommand(subparsers)
_EXTERNAL = ("jbr.mixing.cli", "jbr.rigdesign.cli")


def _parse_value(name: str, text: str) -> object:
    f = FIELDS[name]
    if f.type in ("bool", bool):
        low = text.strip().lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"{name}={text!r}: must be true or false")
    if name == "flow_law":
        return text.strip()
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{name}={text!r}: not a number") from None
    return int(v) if f.type in ("int", int) and v == int(v) else v


def parse_set(items: Sequence[str]) -> dict[str, object]:
    """``["cf=0.75", "tube_delay=true"]`` -> field values (SI), unknown names rejected."""
    out: dict[str, object] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected field=value")
        name, text = item.split("=", 1)
        name = name.strip()
        if name not in FIELDS:
            raise ValueError(f"--set {item!r}: unknown Params field {name!r}; known: "
                             f"{', '.join(FIELD_NAMES)}")
        out[name] = _parse_value(name, text)
    return out


def add_params_options(p: argparse.ArgumentParser, *, operating_point: bool = True) -> None:
    """The lab-unit operating point and ``--set`` for any other field."""
    if operating_point:
        p.add_argument("--p-feed", type=float, metavar="PSIG", dest="op_p_feed",
                       help="feed pressure, psig (default 25)")
        p.add_argument("--frequency", type=float, metavar="HZ", dest="op_frequency",
                       help="relay frequency, Hz")
        p.add_argument("--load", type=float, metavar="KG", dest="op_load",
                       help="weight load m_load, kg")
        p.add_argument("--duty", type=float, dest="op_duty", help="UP fraction of each period")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="the rig: a TOML file of Params fields (jbr.Params.to_toml writes "
                        "one); --set and the options above apply on top")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="any jbr.Params field in SI units, e.g. --set cf=0.75 (repeatable)")


def rig_provenance(args: argparse.Namespace) -> dict[str, str]:
    """The rig file's path and content, for the outputs' provenance (empty without
    ``--rig``)."""
    rig = getattr(args, "rig", None)
    if not rig:
        return {}
    return {"rig_file": str(rig), "rig_toml": Path(rig).read_text(encoding="utf-8")}


def params_from_args(args: argparse.Namespace, base: Params | None = None) -> Params:
    """The Params of a command: ``--rig`` (or ``base``, or the defaults), then the
    operating-point options and ``--set`` on top."""
    if getattr(args, "rig", None):
        base = Params.from_toml(args.rig)
    changes = parse_set(args.set)
    if getattr(args, "op_p_feed", None) is not None:
        changes["p_feed"] = psig(args.op_p_feed)
    for opt, name in (("op_frequency", "frequency"), ("op_load", "m_load"), ("op_duty", "duty")):
        v = getattr(args, opt, None)
        if v is not None:
            changes[name] = v
    return (base or Params()).replace(**changes)


# ------------------------------------------------------------------------- simulate
def _cmd_simulate(args: argparse.Namespace) -> int:
    from .metrics import metrics
    from .simulate import simulate

    p = params_from_args(args)
    t0 = time.perf_counter()
    tr = simulate(p, dt=args.dt, n_cycles=args.cycles, sample_dt=args.sample_dt)
    elapsed = time.perf_counter() - t0
    m = metrics(tr, n_cycles=args.cycles, n_measure=min(args.measure, args.cycles))
    print(f"jbr simulate: p_feed={p.p_feed / psig(1):.4g} psig, frequency={p.frequency:g} Hz, "
          f"m_load={p.m_load:g} kg, {args.cycles} cycles (+1 unmeasured) in "
          f"{elapsed * 1e3:.1f} ms")
    if p.effects:
        print(f"  effects on: {', '.join(p.effects)}")
    print(f"  a_up      = {m.a_up:8.2f} m/s^2")
    print(f"  a_down    = {m.a_down:8.2f} m/s^2")
    print(f"  a_mix     = {m.a_mix:8.2f} m/s^2  ({'good' if m.good_mixing else 'poor'} mixing, "
          f"target {A_MIX_GOOD:g})")
    print(f"  amplitude = {m.amplitude * 1e3:8.2f} mm")
    print(f"  z_mean    = {m.z_mean * 1e3:8.2f} mm")
    print(f"  steady    = {m.steady} (spread {m.spread:.1%} over cycles {m.cycles[0]}.."
          f"{m.cycles[-1]})")
    print(f"  impacts   = {m.impacts_bottom:.2g}/cycle bottom (max {m.impact_speed_bottom:.3g} "
          f"m/s), {m.impacts_top:.2g}/cycle top (max {m.impact_speed_top:.3g} m/s)")
    print(f"  air       = {m.air_mass * 1e3:8.3f} g/cycle = {m.air_nlpm:.4g} NL/min (ANR)")
    if args.csv:
        Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
        tr.to_pandas().to_csv(args.csv)
        print(f"  trajectory written to {args.csv}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        fig = tr.plot()
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=120)
        print(f"  plot written to {args.plot}")
    return 0


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate one operating point and print its metrics",
                       description="Simulate the JBR piston at one operating point (default: "
                                   "the thesis rig, 25 psig, 5.3 Hz, 3.951 kg) and print "
                                   "a_up, a_down, a_mix, amplitude and z_mean.")
    add_params_options(p)
    p.add_argument("--cycles", type=int, default=12, help="cycles to simulate (default 12)")
    p.add_argument("--measure", type=int, default=5, help="cycles averaged (default last 5)")
    p.add_argument("--dt", type=float, default=None,
                   help=f"RK4 step, s (default {DEFAULT_DT:g}, or the largest step below it "
                        "that divides --sample-dt)")
    p.add_argument("--sample-dt", type=float, default=1e-3, help="output interval, s")
    p.add_argument("--csv", metavar="PATH", help="write the trajectory as CSV")
    p.add_argument("--plot", metavar="PATH", help="write a PNG plot of the trajectory")
    p.set_defaults(func=_cmd_simulate)


# ------------------------------------------------------------------ axes and grids
_UNIT = {"": 1.0, "psig": None, "psi": None, "kpa": 1e3, "pa": 1.0, "mm": 1e-3, "m": 1.0,
         "ms": 1e-3, "s": 1.0, "kg": 1.0, "g": 1e-3, "hz": 1.0}


def _split_unit(text: str) -> tuple[str, str]:
    t = text.strip()
    i = len(t)
    while i > 0 and (t[i - 1].isalpha()):
        i -= 1
    return t[:i], t[i:].lower()


def parse_values(spec: str, what: str, field: str | None = None) -> list[float]:
    """``"3:8:11"`` (start:stop:count, inclusive) or ``"2,4,6"``, with an optional unit
    suffix (``psig``, ``kPa``, ``mm``, ``ms``, ``g`` …) -> SI values."""
    from .params import PSI

    body, unit = _split_unit(spec)
    if unit in ("nan", "inf", "infinity"):
        raise ValueError(f"{what} {spec!r}: non-finite value")
    if unit not in _UNIT:
        raise ValueError(f"{what} {spec!r}: unknown unit {unit!r}; use one of "
                         f"{', '.join(u for u in _UNIT if u)}")
    factor = PSI if unit in ("psig", "psi") else _UNIT[unit]
    try:
        if ":" in body:
            parts = body.split(":")
            if len(parts) != 3:
                raise ValueError
            a, b, n = float(parts[0]), float(parts[1]), float(parts[2])
            if n != int(n) or n < 1:
                raise ValueError(f"{what} {spec!r}: the count {parts[2]!r} must be a whole "
                                 "number >= 1")
            if not b > a and n > 1:
                raise ValueError(f"{what} {spec!r}: range in the wrong order (start {a:g} "
                                 f"must be below stop {b:g})")
            import numpy as np

            vals = list(np.linspace(a, b, int(n)))
        else:
            vals = [float(v) for v in body.split(",") if v.strip()]
    except ValueError as exc:
        if str(exc):
            raise
        raise ValueError(f"{what} {spec!r}: expected start:stop:count or v1,v2,... "
                         "(e.g. 3:8:11 or 15,25,35psig)") from None
    if not vals:
        raise ValueError(f"{what} {spec!r}: no values")
    import math

    for v in vals:
        if not math.isfinite(v):
            raise ValueError(f"{what} {spec!r}: non-finite value {v!r}")
    return [v * factor for v in vals]


def _confirm_cost(seconds: float, args: argparse.Namespace, what: str) -> None:
    limit = 1800.0
    if seconds > limit and not args.yes:
        h = seconds / 3600
        raise ValueError(f"{what} would take about {h:.1f} h on this machine "
                         f"({seconds / 60:.0f} min); pass --yes to run it anyway, or use a "
                         "smaller grid / --scheduler for a Dask cluster")


def _executor(args: argparse.Namespace):
    if not getattr(args, "scheduler", None):
        return None
    try:
        from distributed import Client
    except ImportError:
        raise ValueError("--scheduler needs Dask: pip install 'jbr[dask]'") from None
    return Client(args.scheduler)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=int, help="kernel threads (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--cycles", type=int, default=12, help="cycles per simulation (12)")
    p.add_argument("--yes", action="store_true", help="run even if it would take hours")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


# ------------------------------------------------------------------------------ map
def _cmd_map(args: argparse.Namespace) -> int:
    import numpy as np

    from .opmap import operating_map, operation_table
    from .sweep import estimate_seconds

    base = params_from_args(args)
    freqs = parse_values(args.frequency, "--frequency")
    loads = parse_values(args.load, "--load")
    spec = args.p_range if _split_unit(args.p_range)[1] else args.p_range + "psig"
    pr = parse_values(spec, "--p-range")
    if len(pr) != 2:
        raise ValueError(f"--p-range {args.p_range!r}: expected low,high in psig, e.g. 5,100")
    p_lo, p_hi = pr
    if not p_lo < p_hi:
        raise ValueError(f"--p-range {args.p_range!r}: range in the wrong order (low must be "
                         "below high)")
    for flag, v in (("--tol", args.tol), ("--resolution", args.resolution),
                    ("--band", args.band)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{flag} {v!r}: must be a positive pressure in psig")
    tol, res, band = args.tol * PSI, args.resolution * PSI, args.band * PSI
    n_scan = int(np.ceil((p_hi - p_lo) / res - 1e-9)) + 1
    # bisection: both answers, each ~ log2(resolution / tol) steps below its grid answer
    n_bis = 2 * int(np.ceil(np.log2(max(res / tol, 1.0))))
    probe = [base.replace(frequency=f, m_load=m) for f in freqs for m in loads]
    est = estimate_seconds(probe, args.cycles + 1, DEFAULT_DT, args.threads) * (n_scan + n_bis)
    if args.scheduler is None:
        _confirm_cost(est, args, f"this map ({len(probe)} points x ~{n_scan + n_bis} runs)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"jbr map: {len(freqs)} frequencies x {len(loads)} loads, target a_mix >= "
          f"{args.target:g} m/s^2, p_feed {p_lo / PSI:g}-{p_hi / PSI:g} psig every "
          f"{args.resolution:g} psig, robust over {args.band:g} psig (estimated {est:.0f} s)")
    t0 = time.perf_counter()
    ds = operating_map(base, frequency=freqs, m_load=loads, a_target=args.target,
                       p_range=(p_lo, p_hi), resolution=res, band=band, tol=tol,
                       threads=args.threads, executor=_executor(args),
                       progress=False if args.no_progress else None, n_cycles=args.cycles,
                       n_measure=min(5, args.cycles))  # as simulate: the last 5 at most
    elapsed = time.perf_counter() - t0
    import matplotlib

    matplotlib.use("Agg")
    from . import plot

    png, csv, nc = out / "operating_map.png", out / "operating_map.csv", out / "operating_map.nc"
    plot.operating_map(ds, air=True).savefig(png, dpi=130)
    table = operation_table(ds)
    table.to_csv(csv, index=False, float_format="%.4g")
    ds.attrs.update(rig_provenance(args))
    ds.to_netcdf(nc)
    n_pts = len(probe)
    print(f"  {ds.attrs['n_simulations']} simulations in {elapsed:.1f} s "
          f"({ds.attrs['n_scan']} grid pressures, {ds.attrs['n_bisection_steps']} bisection "
          "steps)")
    n_rob = int(np.isfinite(ds["p_feed_robust"].values).sum())
    n_min = int(np.isfinite(ds["p_feed_min"].values).sum())
    print(f"  {n_rob} of {n_pts} points have a robust pressure, {n_min} a least pressure; "
          f"flagged: {int(ds['flag_isolated'].sum())} isolated, "
          f"{int(ds['flag_not_periodic'].sum())} not periodic, "
          f"{int(ds['flag_impact'].sum())} impact-driven")
    print(f"  figure: {png}\n  table:  {csv}\n  data:   {nc}")
    if args.report:
        from .map_html import map_report

        print(f"  report: {map_report(ds, args.report)}")
    return 0


def _add_map(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "map", help="the operating map: least and robust feed pressure for good mixing "
                    "(the main job)",
        description="Compute the operating map of thesis Figure 5-18 / Table 5-2 (MODEL.md "
                    "§9): for each (frequency, load) the least feed pressure at which a_mix "
                    "reaches the target, and the robust one from which it holds over a "
                    "band of pressures, with air consumption and impacts there. Writes "
                    "operating_map.png, .csv and .nc.")
    p.add_argument("--frequency", default="3:8:11", metavar="START:STOP:N",
                   help="frequencies, Hz (default 3:8:11)")
    p.add_argument("--load", default="2:8:7", metavar="START:STOP:N",
                   help="loads m_load, kg (default 2:8:7)")
    p.add_argument("--target", type=float, default=A_MIX_GOOD,
                   help=f"a_mix target, m/s^2 ({A_MIX_GOOD:g})")
    p.add_argument("--p-range", default="5,100", metavar="LOW,HIGH",
                   help="feed pressures searched, psig, within 0-200 (default 5,100)")
    p.add_argument("--resolution", type=float, default=DEFAULT_RESOLUTION / PSI,
                   help=f"pressure grid spacing, psig (default {DEFAULT_RESOLUTION / PSI:g})")
    p.add_argument("--band", type=float, default=DEFAULT_BAND / PSI,
                   help=f"band the robust pressure must hold over, psig (default "
                        f"{DEFAULT_BAND / PSI:g})")
    p.add_argument("--tol", type=float, default=0.1, help="bisection tolerance, psig (0.1)")
    p.add_argument("--out", default=".", help="output folder (default: here)")
    p.add_argument("--report", metavar="DIR",
                   help="also write a self-contained HTML report (index.html) there")
    add_params_options(p, operating_point=False)
    _add_run_options(p)
    p.set_defaults(func=_cmd_map)


# ---------------------------------------------------------------------------- sweep
def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import estimate_seconds, sweep

    base = params_from_args(args)
    if not args.axis:
        raise ValueError("give at least one --axis, e.g. --axis p_feed=15:45:31psig")
    axes: dict[str, list[float]] = {}
    for item in args.axis:
        if "=" not in item:
            raise ValueError(f"--axis {item!r}: expected field=values")
        name, spec = (x.strip() for x in item.split("=", 1))
        if name not in FIELDS:
            raise ValueError(f"--axis {item!r}: unknown Params field {name!r}; known: "
                             f"{', '.join(FIELD_NAMES)}")
        if name in axes:
            raise ValueError(f"--axis {name} given twice")
        axes[name] = parse_values(spec, f"--axis {name}")
    import itertools

    probe = [base.replace(**dict(zip(axes, v))) for v in itertools.product(*axes.values())]
    est = estimate_seconds(probe, args.cycles, DEFAULT_DT, args.threads)
    if args.scheduler is None:
        _confirm_cost(est, args, f"this sweep ({len(probe)} runs)")
    t0 = time.perf_counter()
    ds = sweep(base, threads=args.threads, executor=_executor(args),
               progress=False if args.no_progress else None, n_cycles=args.cycles,
               n_measure=min(5, args.cycles), **axes)  # as simulate: the last 5 at most
    elapsed = time.perf_counter() - t0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ds.attrs.update(rig_provenance(args))
    ds.to_netcdf(out)
    print(f"jbr sweep: {len(probe)} runs in {elapsed:.1f} s "
          f"({int((~ds['success']).sum())} failed) -> {out}")
    if args.csv:
        ds.to_dataframe().reset_index().to_csv(args.csv, index=False)
        print(f"  table: {args.csv}")
    return 0


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="simulate the product of parameter axes, reduce to metrics",
                       description="Sweep any Params fields: --axis field=start:stop:count"
                                   "[unit] or field=v1,v2,...[unit] (units: psig, kPa, mm, ms,"
                                   " g, ...; SI without one). Writes netCDF (and CSV).")
    p.add_argument("--axis", action="append", default=[], metavar="FIELD=VALUES",
                   help="e.g. p_feed=15:45:31psig, frequency=3:8:11, m_load=2,4,6")
    p.add_argument("--out", default="sweep.nc", help="netCDF output (default sweep.nc)")
    p.add_argument("--csv", metavar="PATH", help="also write a flat CSV table")
    add_params_options(p, operating_point=False)
    _add_run_options(p)
    p.set_defaults(func=_cmd_sweep)


# ------------------------------------------------------------------------------ fit
def _expand(paths: Sequence[str]) -> list[str]:
    import glob

    out: list[str] = []
    for p in paths:
        hits = sorted(glob.glob(p)) if any(ch in p for ch in "*?[") else [p]
        if not hits:
            raise ValueError(f"no files match {p!r}")
        out.extend(hits)
    return out


def _seconds(text: str, what: str) -> float:
    import math

    body, unit = _split_unit(text)
    factor = {"": 1.0, "s": 1.0, "ms": 1e-3}.get(unit)
    allowed = "allowed: a time in s or ms, e.g. 2ms or 0.002"
    if factor is None:
        raise ValueError(f"{what} {text!r}: unknown unit {unit!r}; {allowed}")
    try:
        v = float(body) * factor
    except ValueError:
        raise ValueError(f"{what} {text!r}: not a time; {allowed}") from None
    if not math.isfinite(v):
        raise ValueError(f"{what} {text!r}: not a finite time; {allowed}")
    return v


def _observation(text: str) -> Any:
    """The Observation of ``--lag TEXT``, its range checked and named as --lag."""
    from .observe import Observation

    lag = _seconds(text, "--lag")
    try:
        return Observation(lag=lag)
    except ValueError as exc:
        raise ValueError(f"--lag {text!r}: {exc}") from None


def _positive_int(text: str) -> int:
    """Argparse type: a whole number >= 1."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: a whole number >= 1")
    return v


def _cmd_fit(args: argparse.Namespace) -> int:
    import json

    from .fitting import fit
    from .measure import read_measurement

    obs = _observation(args.lag)
    base = params_from_args(args)
    free = tuple(x.strip() for x in args.free.split(",") if x.strip())
    if not free:
        raise ValueError(f"--free {args.free!r}: no names; allowed: comma-separated Params "
                         "fields or lag, time_offset, p_offset, e.g. cf,lv")
    files = _expand(args.data)
    runs = [read_measurement(f) for f in files]
    print(f"jbr fit: {len(runs)} runs, free {', '.join(free)}, transducer lag {obs.lag * 1e3:g} ms")
    t0 = time.perf_counter()
    res = fit(runs, free=free, base=base, observation=obs, n_starts=args.starts,
              threads=args.threads, progress=False if args.no_progress else None)
    print(res)
    print(f"  ({time.perf_counter() - t0:.1f} s)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    res.plot().savefig(out / "fit.png", dpi=110)
    (out / "fit_params.json").write_text(json.dumps(
        {"params": res.params.to_dict(), "observation": res.observation.to_dict(),
         "values": res.values, "stderr": res.stderr, "files": files,
         **rig_provenance(args)}, indent=2))
    res.rmse_table().to_csv(out / "fit_rmse.csv", index=False)
    print(f"  plots: {out / 'fit.png'}\n  fitted parameters: {out / 'fit_params.json'}")
    return 0


def _add_fit(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit", help="fit model parameters to measured runs",
                       description="Fit the empirical parameters (or any Params fields) to "
                                   "measured runs (CSV + JSON sidecar each, see README) by "
                                   "output-error least squares; writes plots and the fitted "
                                   "parameters.")
    p.add_argument("data", nargs="+", help="measurement CSV files or globs (data/*.csv)")
    p.add_argument("--free", default="cf,lv,fric_beta,fric_alpha",
                   help="comma-separated names to fit (default the four empirical ones; "
                        "also lag, time_offset, p_offset)")
    p.add_argument("--lag", default="0", help="known pressure-transducer lag, e.g. 2ms")
    p.add_argument("--starts", type=_positive_int, default=3, help="optimiser starts (3)")
    p.add_argument("--threads", type=_positive_int, help="kernel threads (default: all cores)")
    p.add_argument("--out", default="fit_out", help="output folder (default fit_out)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_params_options(p, operating_point=False)
    p.set_defaults(func=_cmd_fit)


# ------------------------------------------------------------------------- diagnose
def _cmd_diagnose(args: argparse.Namespace) -> int:
    from .discrepancy import diagnose
    from .discrepancy.candidates import CANDIDATES
    from .measure import read_measurement

    # the lag is estimated unless the user gives it (then fixed, or only the start of
    # the estimate with --fit-lag)
    obs = None if args.lag is None else _observation(args.lag)
    base = params_from_args(args)
    cands = None
    if args.candidates is not None:
        cands = [c.strip() for c in args.candidates.split(",") if c.strip()]
        unknown = [c for c in cands if c not in CANDIDATES]
        if unknown or not cands:
            what = f"unknown effect {unknown[0]!r}" if unknown else "no effect ids"
            raise ValueError(f"--candidates {args.candidates!r}: {what}; allowed: "
                             f"comma-separated ids from {', '.join(CANDIDATES)}")
    files = _expand(args.data)
    runs = [read_measurement(f) for f in files]
    t0 = time.perf_counter()
    print(f"jbr diagnose: {len(runs)} runs, candidates: {', '.join(cands) if cands else 'all of §8'}")
    d = diagnose(runs, base=base, candidates=cands,
                 observation=obs, fit_lag=args.fit_lag or obs is None,
                 max_effects=args.max_effects, threads=args.threads,
                 progress=False if args.no_progress else None)
    print(d)
    path = d.report(args.report)
    prov = rig_provenance(args)
    if prov:  # the rig the diagnosis started from, next to its report
        (Path(args.report) / "rig.toml").write_text(prov["rig_toml"], encoding="utf-8")
    print(f"  report: {path} ({time.perf_counter() - t0:.0f} s)")
    return 0


def _add_diagnose(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose", help="find and name what the model is missing",
                       description="The discrepancy workflow: fit the baseline, localise "
                                   "where model and measurements disagree, rank and refit "
                                   "the MODEL.md §8 candidate effects, accept one only if "
                                   "it improves leave-one-operating-point-out error, and "
                                   "write an HTML report.")
    p.add_argument("data", nargs="+", help="measurement CSV files or globs (data/*.csv)")
    p.add_argument("--report", default="diagnosis", help="report folder (default diagnosis)")
    p.add_argument("--candidates", help="comma-separated effect ids (default all)")
    p.add_argument("--lag", default=None,
                   help="known pressure-transducer lag, fixed, e.g. 2ms (default: "
                        "estimated within 0-5 ms)")
    p.add_argument("--fit-lag", action="store_true",
                   help="estimate the lag even when --lag is given (--lag is its start)")
    p.add_argument("--max-effects", type=_positive_int, default=2,
                   help="effects to add at most (2)")
    p.add_argument("--threads", type=_positive_int, help="kernel threads (default: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress messages")
    add_params_options(p, operating_point=False)
    p.set_defaults(func=_cmd_diagnose)


_BUILTIN: list[Callable[[argparse._SubParsersAction], None]] = [
    _add_map, _add_sweep, _add_simulate, _add_fit, _add_diagnose]


def register(adder: Callable[[argparse._SubParsersAction], None]) -> None:
    """Add a subcommand builder (used by the areas of the package)."""
    _BUILTIN.append(adder)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jbr", description="Jiggle Bed Reactor engine: simulate, sweep, map, fit, diagnose.")
    from ._version import __version__

    parser.add_argument("--version", action="version", version=f"jbr {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for adder in _BUILTIN:
        adder(sub)
    for mod in _EXTERNAL:
        try:
            importlib.import_module(mod).add_subcommand(sub)
        except ImportError:
            continue
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:  # bad input: a message, not a traceback
        print(f"jbr {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
