"""``jbr design``: rig design from the command line (registered by ``jbr.cli``'s
``_EXTERNAL`` hook: :func:`add_subcommand` adds the parser, :func:`run` runs it)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["add_subcommand", "run"]

_EPILOG = """\
examples:
  jbr design --load 2:10:5 --frequency 4:8:5 --supply 100psig --report out/
  jbr design --catalog cat.toml --load 5,10 --frequency 4,8 --impact-limit 1.5 --csv designs.csv

Loads and frequencies are start:stop:count or v1,v2,...; pressures take psig (default
unit) or kPa/bar. Exit status: 0 when a design meets the duty, 1 when none does
(the table says by how much each missed), 2 on bad input.
"""


def add_subcommand(subparsers: Any) -> None:
    """Add the ``design`` subcommand to an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "design", help="choose cylinder, valve and tubing from a catalogue for a duty",
        description="Screen every catalogue design against the duty, map the survivors and "
                    "test the best against the uncertainty of cf, lv, fric_beta, fric_alpha.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--catalog", "--catalogue", dest="catalog", default=None,
                   help="catalogue TOML (default: the built-in example catalogue)")
    p.add_argument("--load", required=True, help="loads, kg: 2:10:5 or 2,5,10")
    p.add_argument("--frequency", required=True, help="frequencies, Hz: 4:8:5 or 4,6,8")
    p.add_argument("--supply", default="100psig", help="supply pressure (100psig)")
    p.add_argument("--target", type=float, default=None, help="a_mix target, m/s^2 (55)")
    p.add_argument("--impact-limit", type=float, default=None,
                   help="largest end-stop impact speed allowed, m/s (none)")
    p.add_argument("--band", default="5psig", help="band of the robust pressure (5psig)")
    p.add_argument("--resolution", default="5psig", help="pressure grid (5psig)")
    p.add_argument("--objective", choices=("air", "pressure", "margin"), default="air")
    p.add_argument("--samples", type=int, default=8, help="Sobol samples per design (8; 0: "
                   "nominal only)")
    p.add_argument("--top", type=int, default=3, help="designs taken to the uncertainty stage")
    p.add_argument("--report", metavar="DIR", help="write an HTML report there")
    p.add_argument("--csv", metavar="FILE", help="write the ranked table")
    p.add_argument("--threads", type=int, help="kernel threads (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster")
    p.add_argument("--cycles", type=int, default=12, help="cycles per simulation (12)")
    p.add_argument("--max-cycles", type=int, default=None,
                   help="runs unsettled after --cycles are continued up to this many "
                        "cycles (51; equal to --cycles: no settling check)")
    p.add_argument("--yes", action="store_true", help="run even if it would take hours")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _pressure(spec: str, what: str) -> float:
    from ..cli import parse_values

    if spec and spec[-1].isdigit():
        spec += "psig"
    v = parse_values(spec, what)
    if len(v) != 1:
        raise ValueError(f"{what} {spec!r}: expected one pressure, e.g. 100psig")
    return v[0]


def run(args: argparse.Namespace) -> int:
    """Run ``jbr design`` from parsed arguments; the exit status."""
    from ..cli import parse_values
    from ..metrics import A_MIX_GOOD
    from .catalogue import builtin_catalogue, read_catalogue
    from .evaluation import Search, design_estimate
    from .stages import design

    cat = builtin_catalogue() if args.catalog is None else read_catalogue(args.catalog)
    loads = parse_values(args.load, "--load")
    freqs = parse_values(args.frequency, "--frequency")
    max_cycles = (max(Search.max_cycles, args.cycles) if args.max_cycles is None
                  else args.max_cycles)
    search = Search(resolution=_pressure(args.resolution, "--resolution"),
                    n_cycles=args.cycles, n_measure=min(5, args.cycles),
                    max_cycles=max_cycles)
    executor = None
    if args.scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise ValueError("--scheduler needs Dask: pip install 'jbr[dask]'") from None
        executor = Client(args.scheduler)
    supply = _pressure(args.supply, "--supply")
    est = design_estimate(cat, loads=loads, frequencies=freqs, supply=supply,
                          n_samples=args.samples, top=args.top, search=search,
                          threads=args.threads)
    print(f"jbr design: {len(cat)} designs x {len(loads) * len(freqs)} duty points, "
          f"estimated {est / 60:.1f} min on this machine"
          + (" (a Dask cluster: less)" if executor is not None else ""), flush=True)
    res = design(cat, loads=loads, frequencies=freqs, supply=supply,
                 a_target=A_MIX_GOOD if args.target is None else args.target,
                 impact_limit=args.impact_limit, band=_pressure(args.band, "--band"),
                 objective=args.objective, n_samples=args.samples, top=args.top,
                 search=search, threads=args.threads, executor=executor,
                 progress=False if args.no_progress else None, yes=args.yes)
    print(res.summary())
    t = res.table()
    cols = ["rank", "design", "stage", "p_required_psig", "air_nlpm_mean", "p_meet", "why"]
    with __import__("pandas").option_context("display.max_colwidth", 90, "display.width", 200):
        print(t[cols].head(15).to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    if args.csv:
        t.to_csv(args.csv, index=False, float_format="%.6g")
    if args.report:
        import matplotlib

        matplotlib.use("Agg")
        path = res.report(args.report)
        Path(args.report, "settings.json").write_text(json.dumps(res.settings, indent=1,
                                                                 default=str))
        print(f"  report: {path}")
    return 0 if res.status != "none" else 1
