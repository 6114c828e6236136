"""Benchmark of jbr.design (issue 14): the built-in catalogue against 5 loads x 5
frequencies on a 100 psig supply, locally and on a 2-worker Dask LocalCluster (the
results must be identical); writes the ``design`` section of RESULTS.md.

It records the wall and CPU time (the machine is shared: the load average is stated),
the simulations per stage, what the settling check did, how many designs reached each
stage, the top of the ranked table, and for the designs of the uncertainty stage why
their failing samples failed."""

from __future__ import annotations

import json
import os
import time
from collections import Counter

import numpy as np

import jbr
from _results import REVISION, write_section

KW = dict(loads=np.linspace(2, 10, 5), frequencies=np.linspace(4, 8, 5),
          supply=jbr.psig(100), n_samples=8, top=2, progress=False, yes=True)


def markdown(df) -> str:
    """A pandas table as Markdown (without the optional tabulate package)."""
    cols = list(df.columns)
    rows = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        rows.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float)
                                      else str(v).replace("|", "\\|") for v in r) + " |")
    return "\n".join(rows)


def timed(**kw):
    """(result, wall s, CPU s of this process, mean load average over the run)."""
    load0 = os.getloadavg()[0]
    w0, c0 = time.perf_counter(), time.process_time()
    res = jbr.design(**KW, **kw)
    return (res, time.perf_counter() - w0, time.process_time() - c0,
            0.5 * (load0 + os.getloadavg()[0]))


def failures(res) -> str:
    """Why the failing samples of each uncertainty-stage design failed (kinds counted)."""
    lines = []
    for i, js in res.per_sample.items():
        kinds = Counter()
        for j in js:
            for part in j.why.split("; "):
                if part:
                    kinds[part.split(" at ")[0].split(" up to ")[0]] += 1
        ok = sum(j.feasible for j in js)
        lines.append(f"- {res.designs[i].name}: meets the duty in {ok} of {len(js)} samples; "
                     "failing samples: " + (", ".join(f"{k} ({v})" for k, v in kinds.items())
                                            or "none"))
    return "\n".join(lines)


def main() -> None:
    est = jbr.rigdesign.design_estimate(**{k: KW[k] for k in ("loads", "frequencies", "supply",
                                                              "n_samples", "top")})
    local, t_local, cpu_local, load_local = timed()
    print(f"local: {t_local:.1f} s wall, {cpu_local:.1f} s CPU (load {load_local:.1f})",
          flush=True)
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0") as lc, \
            Client(lc) as client:
        remote, t_dask, _, load_dask = timed(executor=client)
    a, b = local.table(), remote.table()
    same = a.equals(b) and local.n_simulations == remote.n_simulations
    n = local.n_simulations
    st = local.settled
    stages = a["stage"].value_counts().to_dict()
    top = a.head(8)[["rank", "design", "stage", "p_required_psig", "air_nlpm_mean",
                     "cycles_max", "p_meet", "p_95_psig", "why"]]
    body = (
        f"## Rig design (issue 14)\n\nBuilt-in catalogue ({len(local.designs)} designs) "
        f"against 5 loads (2-10 kg) x 5 frequencies (4-8 Hz), 100 psig supply, 8 Sobol "
        f"samples for the top 2, the settling check on (runs unsettled at "
        f"{local.search.n_cycles} cycles continued {local.search.settle_step} + 1 cycles at "
        f"a time up to {local.search.max_cycles}): **{t_local:.1f} s** wall locally "
        f"({cpu_local:.1f} s CPU; target < 300 s; estimate {est:.0f} s; the shared machine's "
        f"load average {load_local:.1f} on 2 cores), {sum(n.values())} simulations (screen "
        f"{n['screen']}, nominal {n['nominal']}, uncertainty {n['uncertainty']}, each count "
        f"including its continuations). On a 2-worker Dask LocalCluster {t_dask:.1f} s (load "
        f"{load_dask:.1f}), tables and simulation counts identical: **{same}**. Code "
        f"`{REVISION}`.\n\n"
        f"Designs per stage reached: {json.dumps(stages)}; "
        f"{stages.get('robust', 0) + stages.get('uncertainty', 0)} reached the uncertainty "
        f"stage.\n\nSettling check, all stages: {st.runs} first runs, {st.continued} "
        f"continued ({st.continuation_runs} continuation runs, {st.restarted} from rest), "
        f"settled by length {json.dumps(st.settled_at)}, {st.unsettled} still unsettled at "
        f"{local.search.max_cycles} cycles, {st.not_needed} left unsettled (no decision "
        f"rests on them); {st.cycles:.0f} cycles simulated against "
        f"{st.runs * (local.search.n_cycles + 1)} without the check "
        f"(x{st.cycles / max(st.runs * (local.search.n_cycles + 1), 1):.2f}). Per stage: "
        + "; ".join(f"{k} {json.dumps(v.as_dict())}" for k, v in local.settling.items())
        + f"\n\n{local.summary()}\n\n" + markdown(top)
        + "\n\nUncertainty stage:\n\n" + (failures(local) or "- not reached"))
    write_section("design", body)
    print(body)
    assert same


if __name__ == "__main__":
    main()
