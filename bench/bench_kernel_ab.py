"""The compiled kernel of this checkout against another revision's, in one process.

The machines here are shared and their speed drifts by ±20 % from minute to minute, so
two builds timed in separate processes minutes apart cannot show a change of a few per
cent. This benchmark builds the package at ``--base`` (default ``e1847c7``, the kernel
before this round's last changes) from git, loads its ``_core`` extension beside the
current one in the same process, and calls the two alternately on the same workloads
through the same Python layer (``jbr.simulate_batch``), one thread, so each pair sees
the same machine; it reports the ratio of each pair's CPU times (current / base): the
median and the quartiles. Workloads:

- ``std``: standard runs (default rig, 12+1 cycles, feed spread 24-26 psig) in a batch of
  64, the default dt and step plan;
- ``map``: a map-like batch of 64 (feed 5-100 psig, 3-8 Hz, 2-8 kg, seeded);
- ``grid``: the batch of ``std`` at the fixed dt = 2e-5 s on the plain grid (3 cycles);
- ``single``: one default run (a 1-lane block).

Both kernels' answers are compared (every z sample of every run), so a build that
computes something else cannot pass as a faster one.

    python bench/bench_kernel_ab.py                 # build the base (~1 min) and time
    python bench/bench_kernel_ab.py --no-write      # print only
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import jbr  # noqa: E402
from bench_engine_then import build, git  # noqa: E402

SIM = sys.modules["jbr.simulate"]  # the module (jbr.simulate is also the function)


def load_core(pkg: Path):
    """The ``_core`` extension of an unpacked wheel, as a module of its own."""
    (so,) = (pkg / "jbr").glob("_core*.so")
    spec = importlib.util.spec_from_file_location("_core", so)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def workloads() -> dict[str, tuple[list[jbr.Params], dict]]:
    std = [jbr.Params(p_feed=jbr.psig(x)) for x in np.linspace(24.0, 26.0, 64)]
    rng = np.random.default_rng(1)
    mapl = [jbr.Params(p_feed=jbr.psig(float(a)), frequency=float(f), m_load=float(m))
            for a, f, m in zip(rng.uniform(5, 100, 64), rng.uniform(3, 8, 64),
                               rng.uniform(2, 8, 64))]
    return {"std": (std, {"n_cycles": 12}),
            "map": (mapl, {"n_cycles": 12}),
            "grid": (std[:32], {"n_cycles": 3, "dt": 2e-5, "step_plan": "grid"}),
            "single": ([jbr.Params()], {"n_cycles": 12})}


def timed(core, ps: list[jbr.Params], kw: dict):
    SIM._core = core
    c0 = time.process_time()
    res = jbr.simulate_batch(ps, threads=1, throw=False, **kw)
    return time.process_time() - c0, res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", default="e1847c7", help="revision to compare against")
    ap.add_argument("--work", type=Path, help="scratch folder (default: a temporary one)")
    ap.add_argument("--pairs", type=int, default=20, help="alternated pairs per workload")
    ap.add_argument("--no-write", action="store_true", help="print, do not write RESULTS.md")
    ap.add_argument("--section", default="engine-ab", help="RESULTS.md section")
    ap.add_argument("--note", default="",
                    help="a paragraph printed under the description (e.g. how both builds "
                         "were configured, when not the default native build)")
    args = ap.parse_args(argv)
    base = git("rev-parse", "--short", args.base)
    now = git("log", "-1", "--format=%h", "--", "cpp")
    work = args.work or Path(tempfile.mkdtemp(prefix="jbr-ab-"))
    print(f"building {base} in {work} ...", file=sys.stderr, flush=True)
    old = load_core(build(base, work))
    new = SIM._core
    load0 = os.getloadavg()[0]
    rows = []
    for name, (ps, kw) in workloads().items():
        pairs = args.pairs * (3 if name == "single" else 1)
        timed(old, ps, kw), timed(new, ps, kw)  # warm both
        ratio, t_old, t_new = [], [], []
        for i in range(pairs):
            # alternate which goes first, so a drift within a pair cancels over pairs
            if i % 2 == 0:
                (a, ra), (b, rb) = timed(old, ps, kw), timed(new, ps, kw)
            else:
                (b, rb), (a, ra) = timed(new, ps, kw), timed(old, ps, kw)
            t_old.append(a)
            t_new.append(b)
            ratio.append(b / a)
        dz = max(float(np.max(np.abs(x.z - y.z))) if len(x.z) == len(y.z) else np.inf
                 for x, y in zip(ra, rb))
        q1, med, q3 = np.percentile(ratio, [25, 50, 75])
        rows.append(f"| {name} | {len(ps)} | {np.median(t_old) / len(ps) * 1e3:.3f} ms | "
                    f"{np.median(t_new) / len(ps) * 1e3:.3f} ms | **{med:.3f}** | "
                    f"{q1:.3f}-{q3:.3f} | {pairs} | "
                    + ("the same bits" if dz == 0.0 else f"max abs dz {dz * 1e6:.3g} µm")
                    + " |")
        print(rows[-1], file=sys.stderr, flush=True)
    load1 = os.getloadavg()[0]
    SIM._core = new
    from _results import publish

    lines = [
        "## Engine: this kernel against an earlier one, alternated in one process",
        "",
        f"The package at `{base}` built from git, its `_core` loaded beside the current "
        f"one (kernel last changed in `{now}`), the two called alternately through the "
        "same `jbr.simulate_batch`, one thread; CPU per run (medians) and the ratio of "
        f"each pair, current / base (below 1: the current kernel is faster); load "
        f"average {load0:.2f} at start, {load1:.2f} at end.",
        *([ "", args.note] if args.note else []),
        "",
        "| workload | runs | base | current | current / base, median | quartiles | pairs "
        "| answers |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
        *rows,
        "",
        "std: standard runs (default rig, 12+1 cycles, feed 24-26 psig), default dt and "
        "step plan; map: feed 5-100 psig, 3-8 Hz, 2-8 kg; grid: the std runs at the fixed "
        "dt = 2e-5 s, plain grid, 3 cycles; single: one default run.",
    ]
    publish(args.section, "\n".join(lines), write=not args.no_write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
