"""Issue 11 on one machine: the kernel as the issue found it against the current one.

The issue's targets were set on another machine ("11× today" and so on). This
benchmark builds the package at the revision the issue measured (``--then``, default
``dca10f9``: main before the issue 11 work, default dt 2e-5 s) from git into a scratch
folder, and times both packages in the same run, alternately, in fresh processes:

1. a standard run (default rig, 13 cycles at 5.3 Hz, the span the current ``jbr.simulate``
   integrates for its 12 measured cycles) in a batch of 256 (feed spread 24-26 psig), at
   each package's own default dt and default threads: CPU per run;
2. a single ``jbr.simulate(jbr.Params(), t_end=13/f)``: wall time;
3. the same batch at the fixed dt = 2e-5 s on one thread (the plain grid: the old kernel
   has no other plan, the current one takes ``step_plan="grid"``): RK4 steps per
   CPU-second;
4. a map-like batch of 128 runs (feed 5-100 psig, 3-8 Hz, 2-8 kg, seeded), each
   package's default cycles, dt and threads: CPU per run (the workload of ``jbr map``).

Both packages' answers are compared (z at the end of the standard run), so a broken
build cannot pass as a fast one. The ratios go to the ``engine-then`` section of
``bench/RESULTS.md`` with both revisions and the machine.

    python bench/bench_engine_then.py                # build (~4 min) and time
    python bench/bench_engine_then.py --no-write     # print only
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

# what a child process measures; prints one JSON line
CHILD = r"""
import json, sys, time
import numpy as np
import jbr
mod = sys.modules["jbr.simulate"]  # the module (jbr.simulate is also the function)
P0 = jbr.Params()
t_end = 13 / P0.frequency
n = 256
ps = [P0.replace(p_feed=jbr.psig(24.0 + 2.0 * i / (n - 1))) for i in range(n)]
kw_grid = {"step_plan": "grid"} if "step_plan" in mod.simulate_batch.__code__.co_varnames else {}
jbr.simulate_batch(ps[:16], t_end=t_end)
cpu = []
for _ in range(3):
    c0 = time.process_time()
    res = jbr.simulate_batch(ps, t_end=t_end)
    cpu.append(time.process_time() - c0)
assert all(res.success)
z_end = float(res[0].z[-1])
jbr.simulate(P0, t_end=t_end)
wall = []
for _ in range(11):
    w0 = time.perf_counter()
    jbr.simulate(P0, t_end=t_end)
    wall.append(time.perf_counter() - w0)
grid = []
for _ in range(2):
    c0 = time.process_time()
    r = jbr.simulate_batch(ps, t_end=t_end, dt=2e-5, threads=1, **kw_grid)
    grid.append(time.process_time() - c0)
steps = round(r[0].t[-1] / 2e-5)
# a map-like batch: feed, frequency and load spread as `jbr map` spreads them
rng = np.random.default_rng(1)
pm = [jbr.Params(p_feed=jbr.psig(float(a)), frequency=float(f), m_load=float(m))
      for a, f, m in zip(rng.uniform(5, 100, 128), rng.uniform(3, 8, 128), rng.uniform(2, 8, 128))]
mcpu = []
for _ in range(2):
    c0 = time.process_time()
    jbr.simulate_batch(pm, throw=False)
    mcpu.append(time.process_time() - c0)
print(json.dumps({"map_cpu_ms": min(mcpu) / len(pm) * 1e3, "dt": mod.DEFAULT_DT, "std_cpu_ms": float(np.median(cpu)) / n * 1e3,
                  "single_ms": float(np.median(wall)) * 1e3,
                  "grid_steps_per_cpu_s": n * steps / min(grid), "z_end": z_end,
                  "grid_z_end": float(r[0].z[-1]), "file": jbr.__file__}))
"""

# drops scikit-build-core's editable-install finder, so PYTHONPATH decides which jbr loads
SITECUSTOMIZE = ("import sys\nsys.meta_path[:] = [f for f in sys.meta_path\n"
                 "                  if type(f).__name__ != 'ScikitBuildRedirectingFinder']\n")


def git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                          text=True).stdout.strip()


def build(rev: str, work: Path) -> Path:
    """The package at ``rev``, built as a wheel and unpacked: the folder to put on
    PYTHONPATH."""
    src, wheel, pkg = work / "src", work / "wheel", work / "pkg"
    for d in (src, wheel, pkg):
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
    archive = work / "src.tar"
    with open(archive, "wb") as fh:
        subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, stdout=fh)
    with tarfile.open(archive) as tar:
        tar.extractall(src, filter="data")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(wheel), str(src)], check=True)
    (whl,) = wheel.glob("*.whl")
    with zipfile.ZipFile(whl) as z:
        z.extractall(pkg)
    (pkg / "sitecustomize.py").write_text(SITECUSTOMIZE)
    return pkg


def measure(path: Path | None) -> dict:
    env = dict(os.environ)
    if path is not None:
        env["PYTHONPATH"] = str(path)
    out = subprocess.run([sys.executable, "-c", CHILD], check=True, capture_output=True,
                         text=True, env=env).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--then", default="dca10f9", help="revision the issue measured")
    ap.add_argument("--work", type=Path, help="scratch folder (default: a temporary one)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds per package")
    ap.add_argument("--no-write", action="store_true", help="print, do not write RESULTS.md")
    ap.add_argument("--section", default="engine-then",
                    help="RESULTS.md section (another name keeps a second machine's run)")
    ap.add_argument("--note", default="",
                    help="a paragraph printed under the description (e.g. how both packages "
                         "were built, when not the default native build)")
    args = ap.parse_args(argv)
    then = git("rev-parse", "--short", args.then)
    now = git("log", "-1", "--format=%h", "--", "python/jbr", "cpp")
    work = args.work or Path(tempfile.mkdtemp(prefix="jbr-then-"))
    print(f"building {then} in {work} ...", file=sys.stderr, flush=True)
    pkg = build(then, work)
    load0 = os.getloadavg()[0]
    runs: dict[str, list[dict]] = {"then": [], "now": []}
    for k in range(args.rounds):
        for name, path in (("then", pkg), ("now", None)):
            print(f"round {k + 1}: {name} ...", file=sys.stderr, flush=True)
            runs[name].append(measure(path))
    load1 = os.getloadavg()[0]
    assert str(work) in runs["then"][0]["file"], runs["then"][0]["file"]
    assert str(work) not in runs["now"][0]["file"], runs["now"][0]["file"]

    def best(name: str, key: str, hi: bool = False) -> float:
        vals = [r[key] for r in runs[name]]
        return max(vals) if hi else min(vals)

    dz = abs(runs["then"][0]["z_end"] - runs["now"][0]["z_end"])
    dz_grid = abs(runs["then"][0]["grid_z_end"] - runs["now"][0]["grid_z_end"])
    t_std, n_std = best("then", "std_cpu_ms"), best("now", "std_cpu_ms")
    t_one, n_one = best("then", "single_ms"), best("now", "single_ms")
    t_map, n_map = best("then", "map_cpu_ms"), best("now", "map_cpu_ms")
    from _results import cpu_name, publish

    t_grid = best("then", "grid_steps_per_cpu_s", hi=True)
    n_grid = best("now", "grid_steps_per_cpu_s", hi=True)
    lines = [
        "## Engine: issue 11 against the kernel it started from, on this machine"
        + ("" if args.section == "engine-then" else f" ({cpu_name()})"),
        "",
        f"The package at `{then}` (the issue's \"today\", default dt "
        f"{runs['then'][0]['dt']:g} s) built from git and timed in this run against the "
        f"current package (`{now}`, default dt {runs['now'][0]['dt']:g} s), alternately in "
        f"fresh processes, {args.rounds} rounds each, best of each; load average "
        f"{load0:.2f} at start, {load1:.2f} at end. The issue's targets were set on "
        "another machine; its ratios are what carries over.",
        *(["", args.note] if args.note else []),
        "",
        "| | then | now | now vs then | the issue's target |",
        "|---|---:|---:|---:|---|",
        f"| (1) standard run, batch of 256, CPU per run | {t_std:.2f} ms | {n_std:.2f} ms | "
        f"{t_std / n_std:.1f}× less | ≤ 1.5 ms, \"11× today\" |",
        f"| (2) single `jbr.simulate`, wall | {t_one:.1f} ms | {n_one:.1f} ms | "
        f"{t_one / n_one:.1f}× less | ≤ 5 ms (148 ms then there: 30×) |",
        f"| (3) plain grid at dt 2e-5, 1 thread, steps per CPU-s | {t_grid:.3g} | "
        f"{n_grid:.3g} | {n_grid / t_grid:.2f}× more | ≥ 1.2×10^7 (6.0-6.9×10^6 then "
        "there: 1.7-2.0×) |",
        f"| map-like batch of 128 (5-100 psig, 3-8 Hz, 2-8 kg, 12 cycles), CPU per run | "
        f"{t_map:.2f} ms | {n_map:.2f} ms | {t_map / n_map:.1f}× less | (none: the map's "
        "workload) |",
        "",
        f"Answers: z at the end of the standard run differs by {dz * 1e6:.3f} µm between "
        f"the packages at their default dt, {dz_grid * 1e6:.3f} µm on the plain grid at "
        "2e-5 s.",
    ]
    publish(args.section, "\n".join(lines), write=not args.no_write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
