"""The ``jbr`` command line: one entry point, one subcommand per job. Lab units at the
edge (psig, Hz, kg); every other Params field by name with ``--set field=value`` (SI)."""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

from .params import FIELD_NAMES, FIELDS, Params, psig

__all__ = ["main", "build_parser", "params_from_args", "add_params_options"]

# Subcommands that live with their area: module path -> add_subcommand(subparsers)
_EXTERNAL = ("jbr.mixing.cli",)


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
        p.add_argument("--p-feed", type=float, metavar="PSIG",
                       help="feed pressure, psig (default 25)")
        p.add_argument("--frequency", type=float, metavar="HZ", help="relay frequency, Hz")
        p.add_argument("--load", type=float, metavar="KG", help="weight load m_load, kg")
        p.add_argument("--duty", type=float, help="UP fraction of each period")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="any jbr.Params field in SI units, e.g. --set cf=0.75 (repeatable)")


def params_from_args(args: argparse.Namespace, base: Params | None = None) -> Params:
    changes = parse_set(args.set)
    if getattr(args, "p_feed", None) is not None:
        changes["p_feed"] = psig(args.p_feed)
    for opt, name in (("frequency", "frequency"), ("load", "m_load"), ("duty", "duty")):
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
    m = metrics(tr, n_measure=min(args.measure, args.cycles))
    print(f"jbr simulate: p_feed={p.p_feed / psig(1):.4g} psig, frequency={p.frequency:g} Hz, "
          f"m_load={p.m_load:g} kg, {args.cycles} cycles in {elapsed * 1e3:.1f} ms")
    if p.effects:
        print(f"  effects on: {', '.join(p.effects)}")
    print(f"  a_up      = {m.a_up:8.2f} m/s^2")
    print(f"  a_down    = {m.a_down:8.2f} m/s^2")
    print(f"  a_mix     = {m.a_mix:8.2f} m/s^2  ({'good' if m.good_mixing else 'poor'} mixing, "
          f"target 55)")
    print(f"  amplitude = {m.amplitude * 1e3:8.2f} mm")
    print(f"  z_mean    = {m.z_mean * 1e3:8.2f} mm")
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
    p.add_argument("--dt", type=float, default=2e-5, help="RK4 step, s (default 2e-5)")
    p.add_argument("--sample-dt", type=float, default=1e-3, help="output interval, s")
    p.add_argument("--csv", metavar="PATH", help="write the trajectory as CSV")
    p.add_argument("--plot", metavar="PATH", help="write a PNG plot of the trajectory")
    p.set_defaults(func=_cmd_simulate)


_BUILTIN: list[Callable[[argparse._SubParsersAction], None]] = [_add_simulate]


def register(adder: Callable[[argparse._SubParsersAction], None]) -> None:
    """Add a subcommand builder (used by the areas of the package)."""
    _BUILTIN.append(adder)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jbr", description="Jiggle Bed Reactor engine: simulate, sweep, map, fit, diagnose.")
    from . import __version__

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
    except ValueError as exc:
        print(f"jbr {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
