"""Discrepancy-workflow benchmark of issues 5 and 12: the larger tier and the
performance figure.

1. **Tier.** ``--per-effect N`` hidden-effect cases for each MODEL.md §8 effect and
   ``--nulls M`` null cases (nuisances and unmodelled errors only), each diagnosed by
   ``jbr.diagnose`` with its default settings (the lag estimated) against all §8
   candidates, without being told the effect, its magnitude or the instruments. The
   data come from the independent reference model (``tests/reference_cases.py``:
   SciPy on the MODEL.md RHS, instruments written there), not from the kernel. Every
   case draws, from its own seeded generator (master seed ``MASTER_SEED``, the effect
   and the case index, so a case does not change when the tier grows):

   - the magnitude, log-uniform in ×0.5…×2 around ``synthetic.HIDDEN`` (each field of
     supply droop on its own; ``tube_delay`` is a switch, its size the tube's transit);
   - the tube length, log-uniform in 1–4 m in *every* case (known: in the truth and in
     ``base``), so geometry alone does not tell the delay pair apart;
   - the transducer lag, uniform in 0–4 ms; for the odd-numbered nulls ("lag
     mismatch") in 0–1 ms or 3–4 ms, at least 1 ms from the 2 ms that used to be the
     workflow's default;
   - ``--points`` (default 4) of the six ``synthetic.OPERATING_POINTS``, each perturbed
     (feed ×0.9…1.1, frequency ×0.9…1.1, load ×0.85…1.15);
   - the noise seed of ``reference_cases.make_case``, which draws the camera offset per
     run (±1 ms), the offset per transducer (±1 kPa), the unmodelled error (the
     polytropic exponents each within ±2 %), 0.8 mm rounding, 0.5 kPa noise.

   The truth is ``reference_cases.RIG`` with the effect; ``base`` has the geometry only.
   Per case the size of the effect is recorded (largest relative change of a_mix and
   amplitude over the case's points, 12 cycles, truth with vs without the effect), so a
   miss can be told from an effect too weak to matter.

2. **Timing** (``--timing``): one diagnosis of 6 runs (all six operating points,
   12 cycles each) against all §8 candidates, with a hidden ``--timing-effect``
   (default cross_leakage), all cores. Target: under 10 minutes.

Results go, one row per case as it finishes, to ``bench/diagnose_cases.csv``; a
re-run skips the cases already there (same definition), so an interrupted or partial
run still reports and a larger tier can be completed later. The summary — confusion
matrix (rows: true effect incl. null; columns: named incl. none; the delay family
``valve_dead_time|tube_delay`` counts as correct for either delay effect), false-positive
rate on nulls, gap reduction per effect, every miss with the Diagnosis repr, the timing
and the load average — goes to the ``diagnose`` section of ``bench/RESULTS.md``.

    python bench/diagnose_benchmark.py                          # full tier (10/effect, 20 nulls)
    python bench/diagnose_benchmark.py --quick --jobs 2         # reduced tier (1/effect, 2 nulls)
    python bench/diagnose_benchmark.py --per-effect 2 --nulls 4 --jobs 2
    python bench/diagnose_benchmark.py --timing --per-effect 0 --nulls 0
    python bench/diagnose_benchmark.py --report-only --per-effect 2 --nulls 3
    python bench/diagnose_benchmark.py --report-only --current-code --section diagnose-current

The machine is shared: wall times move with the load of other jobs, so the load
average at the start and end of every case is recorded with it.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import statistics
import sys
import time
import traceback
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

import jbr
from jbr.discrepancy.workflow import MISFIT_RATIO

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

import reference_cases as rc  # noqa: E402
from synthetic import HIDDEN, LONG_TUBE, OPERATING_POINTS  # noqa: E402

MASTER_SEED = 20250505
EFFECTS = list(HIDDEN)
FAMILY = "valve_dead_time|tube_delay"
DELAY = ("valve_dead_time", "tube_delay")
SPAN = (0.5, 2.0)  # magnitude factor, log-uniform
TUBE_SPAN = rc.TUBE_RANGE  # m, every case
LAG_SPAN = rc.LAG_RANGE  # s
MISMATCH = ((0.0, 1e-3), (3e-3, 4e-3))  # s, lag of the "lag mismatch" nulls
C_SOUND = math.sqrt(1.4 * 287.0 * 293.15)  # MODEL.md §1, m/s
CSV_PATH = HERE / "diagnose_cases.csv"
TIMING_TARGET_S = 600.0
FIELDS = ["case_id", "kind", "workflow", "true", "spec", "magnitude", "tube_l", "lag_ms",
          "lag_est_ms", "mismatch", "misfit", "delay_ms", "points",
          "n_cycles", "d_a_mix", "d_amplitude", "named", "effects", "family", "correct",
          "extra", "gap_before", "gap_after", "gap_ratio", "unexplained", "where",
          "fitted", "elapsed_s", "cpu_s", "n_simulations", "load_start", "load_end",
          "error", "repr"]


def _code_version() -> str:
    """Last commit touching the package (python/jbr, cpp), "+dirty" with local edits:
    the code this process imported."""
    import subprocess

    paths = [str(HERE.parent / "python" / "jbr"), str(HERE.parent / "cpp")]
    git = ["git", "-C", str(HERE)]
    head = subprocess.run([*git, "log", "-1", "--format=%h", "--", *paths],
                          capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run([*git, "status", "--porcelain", "--", *paths],
                           capture_output=True, text=True).stdout.strip()
    return head + ("+dirty" if dirty else "")


CODE_VERSION = _code_version()  # at import, i.e. when this process loaded jbr


# --- cases ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One synthetic data set: the hidden effect (None: null), its fields, the tube
    length, the operating points (index into OPERATING_POINTS and the perturbed
    values) and the noise seed."""

    case_id: str
    kind: str  # "tier" or "timing"
    effect: str | None
    fields: dict
    tube_l: float
    points: tuple[int, ...]
    ops: tuple[dict, ...]
    n_cycles: int
    noise_seed: int
    lag: float = 2e-3
    mismatch: bool = False

    @property
    def spec(self) -> str:
        return json.dumps(asdict(self), sort_keys=True, default=float)

    def data(self) -> tuple[list, jbr.Params, jbr.Params]:
        runs, base, truth = rc.make_case(self.fields, seed=self.noise_seed,
                                         points=list(self.ops), n_cycles=self.n_cycles,
                                         lag=self.lag, tube_l=self.tube_l)
        return runs, base, jbr.Params.from_dict(truth.rig)


def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def make_case(effect: str | None, k: int, n_points: int, n_cycles: int) -> Case:
    """Case ``k`` of ``effect`` (None: null), from its own generator."""
    idx = len(EFFECTS) if effect is None else EFFECTS.index(effect)
    rng = np.random.default_rng([MASTER_SEED, idx, k])
    fields: dict = {}
    tube_l = round(_loguniform(rng, *TUBE_SPAN), 4)
    mismatch = effect is None and k % 2 == 1
    if mismatch:
        lo, hi = MISMATCH[int(rng.integers(2))]
        lag = round(float(rng.uniform(lo, hi)), 6)
    else:
        lag = round(float(rng.uniform(*LAG_SPAN)), 6)
    if effect == "tube_delay":
        fields = {"tube_delay": True}
    elif effect is not None:
        fields = {n: float(f"{v * _loguniform(rng, *SPAN):.4g}") for n, v in HIDDEN[effect].items()}
    pts = tuple(int(i) for i in np.sort(rng.choice(len(OPERATING_POINTS), n_points, replace=False)))
    ops = []
    for i in pts:
        op = OPERATING_POINTS[i]
        ops.append(dict(p_feed=round(op["p_feed"] * rng.uniform(0.9, 1.1), 1),
                        frequency=round(op["frequency"] * rng.uniform(0.9, 1.1), 3),
                        m_load=round(op["m_load"] * rng.uniform(0.85, 1.15), 3)))
    seed = int(rng.integers(2**31))
    cid = f"{effect or 'null'}-{k:02d}"
    return Case(cid, "tier", effect, fields, tube_l, pts, tuple(ops), n_cycles, seed, lag,
                mismatch)


def timing_case(effect: str | None) -> Case:
    """Six runs (all six operating points as they are), 12 cycles each."""
    fields = dict(HIDDEN[effect]) if effect else {}
    tube_l = LONG_TUBE["tube_l"] if effect == "tube_delay" else jbr.Params().tube_l
    return Case(f"timing-6x12-{effect or 'null'}", "timing", effect, fields, tube_l,
                tuple(range(6)), tuple(OPERATING_POINTS), 12, 0, 1.7e-3)


def tier(per_effect: int, nulls: int, n_points: int, n_cycles: int) -> list[Case]:
    """Round-robin over the effects (and nulls), so a partial run covers them all."""
    out = []
    for k in range(max(per_effect, nulls)):
        for eff in [*EFFECTS, None]:
            if k < (nulls if eff is None else per_effect):
                out.append(make_case(eff, k, n_points, n_cycles))
    return out


# --- one diagnosis ---------------------------------------------------------------------
def effect_size(case: Case, truth: jbr.Params) -> tuple[float, float]:
    """Largest relative change of a_mix and of the amplitude over the case's points
    (12 cycles, truth with vs without the effect)."""
    if case.effect is None:
        return 0.0, 0.0
    off = {n: (False if isinstance(v, bool) else 0.0) for n, v in case.fields.items()}
    with_, without = [], []
    for op in case.ops:
        with_.append(truth.replace(**op))
        without.append(truth.replace(**op, **off))
    trs = jbr.simulate_batch(with_ + without, n_cycles=12, throw=True)
    n = len(with_)
    ms = [jbr.metrics(tr) for tr in trs]
    da = max(abs(ms[i].a_mix / ms[i + n].a_mix - 1) for i in range(n))
    dz = max(abs(ms[i].amplitude / ms[i + n].amplitude - 1) for i in range(n))
    return float(da), float(dz)


def is_correct(true: str | None, named: str | None) -> bool:
    if true is None:
        return named is None
    return named == true or (true in DELAY and named == FAMILY)


def run_case(case: Case, threads: int | None) -> dict:
    """Diagnose one case; a row of the CSV (errors recorded, not raised)."""
    load0 = os.getloadavg()[0]
    row: dict[str, Any] = {
        "case_id": case.case_id, "kind": case.kind, "workflow": CODE_VERSION, "true": case.effect or "null",
        "spec": case.spec, "magnitude": json.dumps(case.fields), "tube_l": case.tube_l,
        "delay_ms": (case.fields.get("valve_dead_time", 0.0) * 1e3 if case.effect ==
                     "valve_dead_time" else case.tube_l / C_SOUND * 1e3
                     if case.effect == "tube_delay" else ""),
        "points": " ".join(map(str, case.points)), "n_cycles": case.n_cycles,
        "lag_ms": round(case.lag * 1e3, 3), "mismatch": int(case.mismatch),
        "load_start": round(load0, 2), "error": ""}
    try:
        runs, base, truth = case.data()
        row["d_a_mix"], row["d_amplitude"] = (round(x, 4) for x in effect_size(case, truth))
        c0, t0 = time.process_time(), time.perf_counter()
        d = jbr.diagnose(runs, base=base, progress=False, seed=0, threads=threads)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
        fitted = {n: getattr(d.params, n) for n in
                  ("leak_cross_area", "leak_rod_area", "valve_dead_time", "coulomb_force",
                   "supply_volume", "supply_area", "tube_delay")
                  if getattr(d.params, n) != getattr(base, n)}
        row.update(named=d.effect or "none", effects="+".join(d.effects),
                   family="|".join(d.family) if d.family else "",
                   correct=int(is_correct(case.effect, d.effect)),
                   extra=int(len(d.effects) > 1),
                   gap_before=f"{d.gap_before:.5g}", gap_after=f"{d.gap_after:.5g}",
                   gap_ratio=f"{d.gap_ratio:.4g}", unexplained=int(bool(d.unexplained)),
                   lag_est_ms=round(d.observation.lag * 1e3, 3),
                   misfit=int(d.unexplained_misfit),
                   where=" ; ".join(d.unexplained), fitted=json.dumps(fitted, default=float),
                   elapsed_s=round(wall, 1), cpu_s=round(cpu, 1),
                   n_simulations=d.n_simulations, repr=repr(d))
    except Exception as exc:  # recorded: a crash is a result of the benchmark too
        row.update(named="error", correct=0, error=f"{type(exc).__name__}: {exc}",
                   repr=traceback.format_exc(limit=4))
    row["load_end"] = round(os.getloadavg()[0], 2)
    return row


# --- the CSV -----------------------------------------------------------------------------
def read_rows() -> dict[str, dict]:
    if not CSV_PATH.exists():
        return {}
    with CSV_PATH.open(newline="") as f:
        return {r["case_id"]: r for r in csv.DictReader(f)}


def append_row(row: dict) -> None:
    """Add (or replace) one case in the CSV, rewriting it so each case appears once."""
    rows = read_rows()
    rows[row["case_id"]] = {k: row.get(k, "") for k in FIELDS}
    tmp = CSV_PATH.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows.values():
            w.writerow({k: r.get(k, "") for k in FIELDS})
    tmp.replace(CSV_PATH)


def run_all(cases: list[Case], jobs: int, log: Any, current_code: bool = False,
            first: Sequence[str] = ()) -> None:
    """Run the cases not yet in the CSV (or with another definition, or an error);
    with ``current_code`` also those that ran on another code revision. The cases
    named in ``first`` (e.g. the last tier's misses) run before the others."""
    done = read_rows()
    todo = [c for c in cases if c.case_id not in done or done[c.case_id]["spec"] != c.spec
            or done[c.case_id]["named"] == "error"
            or (current_code and done[c.case_id]["workflow"] != CODE_VERSION)]
    unknown = set(first) - {c.case_id for c in cases}
    if unknown:
        raise SystemExit(f"diagnose_benchmark: --first names cases not in the tier: "
                         f"{', '.join(sorted(unknown))}")
    rank = {cid: k for k, cid in enumerate(first)}
    todo.sort(key=lambda c: rank.get(c.case_id, len(rank)))  # stable: tier order after
    log(f"{len(cases) - len(todo)} of {len(cases)} cases already in {CSV_PATH.name}"
        f"{f' from code {CODE_VERSION}' if current_code else ''}; "
        f"running {len(todo)} with {jobs} process(es)")
    if not todo:
        return
    threads = None if jobs == 1 else 1
    t0 = time.perf_counter()
    if jobs == 1:
        results = (run_case(c, threads) for c in todo)
        for i, row in enumerate(results, 1):
            append_row(row)
            log(_line(row, i, len(todo), t0))
        return
    # each process runs the kernel on one thread and the processes fill the cores, so a
    # second BLAS thread per process only spins (OpenBLAS's blas_thread_server took 16 %
    # of a worker's CPU time, perf); the spawned workers load numpy with this set
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as ex:
        futs = [ex.submit(run_case, c, threads) for c in todo]
        for i, fut in enumerate(as_completed(futs), 1):
            row = fut.result()
            append_row(row)
            log(_line(row, i, len(todo), t0))


def _line(row: dict, i: int, n: int, t0: float) -> str:
    return (f"[{i}/{n}, {time.perf_counter() - t0:.0f} s] {row['case_id']}: named "
            f"{row['named']} ({'ok' if str(row['correct']) == '1' else 'MISS'}), gap ratio "
            f"{row.get('gap_ratio', '')}, {row.get('elapsed_s', '')} s, load "
            f"{row['load_start']}->{row['load_end']} {row['error']}")


# --- the summary ---------------------------------------------------------------------------
def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def _f(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def summary(cases: list[Case], args: argparse.Namespace, load_run: tuple) -> str:
    rows = read_rows()
    spec_ok = {c.case_id: c for c in cases}
    got = [rows[c.case_id] for c in cases if c.case_id in rows
           and rows[c.case_id]["spec"] == spec_ok[c.case_id].spec]
    if getattr(args, "current_code", False):  # only what ran on the code imported now
        got = [r for r in got if r["workflow"] == CODE_VERSION]
    full = args.per_effect >= 10 and args.nulls >= 20
    n_eff = {e: sum(r["true"] == e for r in got) for e in [*EFFECTS, "null"]}
    # the section's own name heads it, so a tier still running is told from the last one
    out = [f"## {args.section}: `jbr.diagnose` on hidden-effect data "
           "(issues 5, 12)", ""]
    if not cases:  # `--per-effect 0 --nulls 0 --timing`: the timing case alone
        out += ["Run: the **timing case alone** (`--timing --per-effect 0 --nulls 0`), no "
                "tier; the tier's figures are in section diagnose. Per-case rows (with the "
                f"Diagnosis repr): `bench/{CSV_PATH.name}`.", ""]
        if args.note:
            out += [f"Note: {args.note}", ""]
        return "\n".join(out + _timing_rows(rows))
    tier_name = ("the **full tier**" if full else "a **reduced tier**, not the full one "
                 "(≥ 10 per effect + 20 nulls, `python bench/diagnose_benchmark.py`)")
    out.append(
        f"Run: {tier_name} — requested `--per-effect {args.per_effect} --nulls {args.nulls}`"
        f" ({args.points} operating points × {args.cycles} cycles per case), "
        f"{len(got)} of {len(cases)} cases complete"
        + (": " + ", ".join(f"{e} {n}" for e, n in n_eff.items()) if got else "") + ". "
        f"Cases are drawn from master seed {MASTER_SEED} and generated by the independent "
        "reference model (`tests/reference_cases.py`, SciPy on the MODEL.md RHS, not the "
        f"kernel): magnitudes log-uniform ×{SPAN[0]}…×{SPAN[1]} around `synthetic.HIDDEN`; "
        f"in every case a tube length log-uniform {TUBE_SPAN[0]}–{TUBE_SPAN[1]} m (transit "
        f"{TUBE_SPAN[0] / C_SOUND * 1e3:.1f}–{TUBE_SPAN[1] / C_SOUND * 1e3:.1f} ms, known "
        f"to the user), a transducer lag uniform {LAG_SPAN[0] * 1e3:g}–{LAG_SPAN[1] * 1e3:g}"
        " ms that the workflow estimates (odd-numbered nulls, \"lag mismatch\": 0–1 or "
        "3–4 ms), a camera offset per run within ±1 ms, an offset per transducer within "
        "±1 kPa, the polytropic exponents of the truth each off by up to 2 % (unmodelled); "
        f"{args.points} of the 6 operating points "
        "each perturbed (feed and frequency ×0.9–1.1, load ×0.85–1.15), truth "
        "`reference_cases.RIG` + effect, base = geometry only, all §8 candidates, "
        "default settings of `jbr.diagnose` (seed 0). Per-case rows (with the Diagnosis "
        f"repr): `bench/{CSV_PATH.name}`. Code (last commit of python/jbr and cpp when "
        f"the cases ran): {_versions(got)}.")
    out.append("")
    if args.note:
        out += [f"Note: {args.note}", ""]
    if got:
        cols = EFFECTS + [FAMILY, "none"] + (["error"] if any(r["named"] == "error"
                                                          for r in got) else [])
        out += ["**Confusion matrix** (rows: true effect; columns: `Diagnosis.effect`; "
                "the delay family `valve_dead_time|tube_delay` counts as correct for either delay "
                "effect):", "",
                "| true \\ named | " + " | ".join(_col(c) for c in cols) + " | correct |",
                "|---|" + "---:|" * (len(cols) + 1)]
        for e in [*EFFECTS, "null"]:
            rs = [r for r in got if r["true"] == e]
            if not rs:
                continue
            counts = [sum(r["named"] == c for r in rs) for c in cols]
            k = sum(int(r["correct"]) for r in rs)
            out.append(f"| {'`' + e + '`' if e != 'null' else 'null'} | "
                       + " | ".join(str(c) if c else "·" for c in counts)
                       + f" | {k}/{len(rs)} |")
        out.append("")
        eff_rows = [r for r in got if r["true"] != "null"]
        ok = sum(int(r["correct"]) for r in eff_rows)
        nulls = [r for r in got if r["true"] == "null"]
        fp = sum(r["named"] not in ("none",) for r in nulls)
        lo, hi = wilson(fp, len(nulls))
        lo2, hi2 = wilson(ok, len(eff_rows))
        extra = sum(int(r["extra"] or 0) for r in eff_rows)
        out.append(f"**Named correctly**: {ok}/{len(eff_rows)} hidden-effect cases "
                   f"({_pct(ok, len(eff_rows))}, 95 % Wilson interval {lo2:.0%}–{hi2:.0%}); "
                   f"{extra} of them also named a second effect.")
        out.append(f"**False-positive rate on nulls**: {fp}/{len(nulls)} ({_pct(fp, len(nulls))}"
                   f", 95 % Wilson interval {lo:.0%}–{hi:.0%}); nulls flagged `unexplained`: "
                   f"{sum(int(r['unexplained'] or 0) for r in nulls)}/{len(nulls)}.")
        mm = [r for r in nulls if str(r.get("mismatch")) == "1"]
        fp_mm = sum(r["named"] != "none" for r in mm)
        lo3, hi3 = wilson(fp_mm, len(mm))
        out.append(f"Of them with a lag mismatch (truth 0–1 or 3–4 ms): {fp_mm}/{len(mm)} "
                   f"false positives (Wilson {lo3:.0%}–{hi3:.0%}).")
        lag_err = [abs(_f(r["lag_est_ms"]) - _f(r["lag_ms"])) for r in got
                   if r["named"] != "error" and r.get("lag_est_ms") not in (None, "")]
        if lag_err:
            out.append(f"Lag estimate: median |error| {statistics.median(lag_err):.2f} ms, "
                       f"largest {max(lag_err):.2f} ms.")
        named_ok = [r for r in eff_rows if int(r["correct"])]
        halved = [r for r in named_ok if _f(r["gap_ratio"]) <= 0.5]
        out.append(f"Every named case halves its held-out gap: {len(halved)}/{len(named_ok)}"
                   + (" (yes)." if len(halved) == len(named_ok) else " (NO)."))
        mis = sum(int(r.get("misfit") or 0) for r in got)
        out.append(f"Cases reported with an unexplained misfit (> {MISFIT_RATIO:g}× noise "
                   f"after the final fit): {mis}/{len(got)}; among the misses: "
                   f"{sum(int(r.get('misfit') or 0) for r in eff_rows if not int(r['correct']))}"
                   f"/{len(eff_rows) - ok}.")
        targets = (ok / max(len(eff_rows), 1) >= 0.9, fp / max(len(nulls), 1) <= 0.1)
        verdict = (f"{'met' if targets[0] else 'missed'} / {'met' if targets[1] else 'missed'}")
        if len(got) < len(cases):
            verdict = (f"**not judged**: {len(got)} of the {len(cases)} cases have run on this "
                       f"code (so far {verdict}; `python bench/diagnose_benchmark.py --jobs 2"
                       f"{' --current-code' if getattr(args, 'current_code', False) else ''}` "
                       "completes it, skipping the rows already there)")
        out.append(f"Targets (≥ 90 % named correctly, ≤ 10 % false positives on nulls): "
                   f"{verdict}.")
        out.append("")
        out += ["**Gap reduction** (held-out excess error, `1 − gap_ratio`; ≥ 50 % is the "
                "issue's bar) and effect size per effect:", "",
                "| true effect | cases | named | median gap reduction (median gap ratio) | "
                "min | gap halved "
                "(named and ≤ 0.5) | flagged unexplained | effect size Δa_mix / Δamplitude "
                "(median) | median time |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for e in EFFECTS:
            rs = [r for r in got if r["true"] == e and r["named"] != "error"]
            if not rs:
                continue
            red = [1 - _f(r["gap_ratio"]) for r in rs]
            halved = sum(int(r["correct"]) and _f(r["gap_ratio"]) <= 0.5 for r in rs)
            out.append(
                f"| `{e}` | {len(rs)} | {sum(int(r['correct']) for r in rs)} | "
                f"{statistics.median(red):.0%} "
                f"({statistics.median(_f(r['gap_ratio']) for r in rs):.2g}) | "
                f"{min(red):.0%} | {halved}/{len(rs)} | "
                f"{sum(int(r['unexplained'] or 0) for r in rs)} | "
                f"{statistics.median(_f(r['d_a_mix']) for r in rs):.0%} / "
                f"{statistics.median(_f(r['d_amplitude']) for r in rs):.0%} | "
                f"{statistics.median(_f(r['elapsed_s']) for r in rs):.0f} s |")
        if nulls:
            gb = [_f(r["gap_before"]) for r in nulls if r["named"] != "error"]
            if gb:
                out.append(f"| null | {len(nulls)} | – | (baseline gap {statistics.median(gb):.3f}"
                           " median, nothing to remove) | – | – | "
                           f"{sum(int(r['unexplained'] or 0) for r in nulls)} | – | "
                           f"{statistics.median(_f(r['elapsed_s']) for r in nulls if r['named'] != 'error'):.0f} s |")
        out.append("")
        times = [_f(r["elapsed_s"]) for r in got if r["named"] != "error"]
        cpus = [_f(r["cpu_s"]) for r in got if r["named"] != "error"]
        loads = [_f(r["load_start"]) for r in got] + [_f(r["load_end"]) for r in got]
        if times:
            out.append(
                f"Time per diagnosis: median {statistics.median(times):.0f} s wall "
                f"({min(times):.0f}–{max(times):.0f} s), median {statistics.median(cpus):.0f} s "
                f"CPU; run with `--jobs {args.jobs}` (kernel threads "
                f"{'all cores' if args.jobs == 1 else '1 per process'}); 1-min load average "
                f"over the cases {min(loads):.2f}–{max(loads):.2f}"
                + (f" (this run: {load_run[0]:.2f} at start, {load_run[1]:.2f} at end)"
                   if load_run else "") + " on 2 cores shared with other jobs.")
            out.append("")
        misses = [r for r in got if not int(r["correct"]) or int(r["extra"] or 0)]
        if misses:
            out += ["**Misclassifications** (and extra effects), with what the Diagnosis "
                    "said:", ""]
            for r in misses:
                mag = r["magnitude"] + (f", tube_l {r['tube_l']} m" if r["true"] == "tube_delay"
                                        else "")
                out.append(f"- `{r['case_id']}` (true {r['true']}, {mag}, points {r['points']}, "
                           f"effect size Δa_mix {_f(r['d_a_mix']):.0%} / Δamp "
                           f"{_f(r['d_amplitude']):.0%}): named **{r['named']}**"
                           + (f", effects {r['effects']}" if r["effects"] else "")
                           + (f", fitted {r['fitted']}" if r["fitted"] not in ("", "{}") else "")
                           + ":")
                out += ["", "  ```", *("  " + ln for ln in r["repr"].splitlines()), "  ```"]
            out.append("")
        else:
            out += ["No misclassifications.", ""]
        flagged = [r for r in got if r not in misses and int(r["unexplained"] or 0)]
        if flagged:
            out += ["**Named correctly but flagged `unexplained`** (remaining structure "
                    "where the truth has none):", ""]
            for r in flagged:
                out.append(f"- `{r['case_id']}` (true {r['true']}, points {r['points']}): "
                           f"held-out excess {_f(r['gap_before']):.3g} → "
                           f"{_f(r['gap_after']):.3g} noise units:")
                out += ["", "  ```", *("  " + ln for ln in r["repr"].splitlines()), "  ```"]
            out.append("")
    return "\n".join(out + _timing_rows(rows))


def _timing_rows(rows: dict) -> list[str]:
    """The timing case's table and repr, from the CSV rows."""
    out: list[str] = []
    timing = [r for r in rows.values() if r["kind"] == "timing"]
    if timing:
        out += ["**Performance**: one diagnosis of 6 runs (the six operating points, "
                "12 cycles each, 1 kHz) against all six §8 candidates, all cores:", "",
                "| hidden effect | named (all effects) | held-out excess before → after "
                "(ratio) | unexplained flagged | wall time | CPU time (CPU/wall) | "
                "simulations | load at start → end | code | target < 10 min |",
                "|---|---|---:|---|---:|---:|---:|---|---|---|"]
        for r in timing:
            t = _f(r["elapsed_s"])
            out.append(f"| {r['true']} | {r['named']} ({r['effects'] or '–'}) | "
                       f"{_f(r['gap_before']):.4g} → {_f(r['gap_after']):.4g} "
                       f"({_f(r['gap_ratio']):.2g}) | {'yes' if int(r['unexplained'] or 0) else 'no'}"
                       f" | **{t:.0f} s** ({t / 60:.1f} min) | {r['cpu_s']} s "
                       f"({_f(r['cpu_s']) / t:.2f}) | "
                       f"{r['n_simulations']} | {r['load_start']} → {r['load_end']} | "
                       f"`{r.get('workflow') or 'not recorded'}` | "
                       f"{'met' if t < TIMING_TARGET_S else 'missed'} |")
        out.append("")
        for r in timing:
            out += [f"Timing case `{r['case_id']}`: truth {r['magnitude']}, fitted "
                    f"{r['fitted']}. What it said:", "", "```", *r["repr"].splitlines(), "```",
                    ""]
    return out


def _col(c: str) -> str:
    """Column header: a pipe would split the Markdown table cell."""
    return "delay family" if c == FAMILY else c if c in ("none", "error") else f"`{c}`"


def _pct(k: int, n: int) -> str:
    return f"{k / n:.0%}" if n else "–"


def _versions(rows: list[dict]) -> str:
    vs: dict[str, int] = {}
    for r in rows:
        v = r.get("workflow") or "not recorded"
        vs[v] = vs.get(v, 0) + 1
    return ", ".join(f"`{v}` ({n} cases)" for v, n in vs.items()) or "–"


def main(argv: list[str] | None = None) -> int:
    global CSV_PATH
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--per-effect", type=int, default=10, help="cases per §8 effect")
    ap.add_argument("--nulls", type=int, default=20, help="null cases")
    ap.add_argument("--quick", action="store_true",
                    help="reduced tier: 1 case per effect, 2 nulls (one with a lag mismatch)")
    ap.add_argument("--points", type=int, default=4, help="operating points per case")
    ap.add_argument("--cycles", type=int, default=4, help="cycles per run")
    ap.add_argument("--jobs", type=int, default=1, help="processes (1-2 on this machine)")
    ap.add_argument("--timing", action="store_true", help="also the 6-run, 12-cycle timing")
    ap.add_argument("--timing-effect", default="cross_leakage",
                    help="hidden effect of the timing case ('none' for a null)")
    ap.add_argument("--report-only", action="store_true", help="summarise the CSV only")
    ap.add_argument("--current-code", action="store_true",
                    help="also re-run the cases that ran on another code revision")
    ap.add_argument("--first", default="",
                    help="comma-separated case ids to run before the others")
    ap.add_argument("--no-write", action="store_true", help="do not touch RESULTS.md")
    ap.add_argument("--csv", type=Path, default=CSV_PATH, help="per-case results file")
    ap.add_argument("--note", default="",
                    help="a paragraph on how the run went, printed under its description "
                         "(e.g. what changed in the machine's setup part way through)")
    ap.add_argument("--section", default="diagnose",
                    help="RESULTS.md section to write (e.g. one for a tier still running on "
                         "new code, beside the last complete one)")
    args = ap.parse_args(argv)
    if args.quick:
        args.per_effect, args.nulls = 1, 2
    CSV_PATH = args.csv.resolve()
    if not 3 <= args.points <= len(OPERATING_POINTS):
        ap.error("--points: 3 to 6 (the workflow cross-validates over operating points)")

    def log(msg: str) -> None:
        print(f"diagnose_benchmark: {msg}", file=sys.stderr, flush=True)

    cases = tier(args.per_effect, args.nulls, args.points, args.cycles)
    load0 = os.getloadavg()[0]
    if not args.report_only:
        if args.timing:
            eff = None if args.timing_effect == "none" else args.timing_effect
            log(f"timing: 6 runs x 12 cycles, hidden {eff}")
            t_timing = time.perf_counter()
            row = run_case(timing_case(eff), None)
            append_row(row)
            log(_line(row, 1, 1, t_timing))
        run_all(cases, args.jobs, log, args.current_code,
                [c for c in args.first.split(",") if c])
    load_run = (load0, os.getloadavg()[0]) if not args.report_only else ()
    from _results import publish

    publish(args.section, summary(cases, args, load_run), write=not args.no_write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
