"""Benchmark of jbr.design (issue 14): the built-in catalogue against 5 loads x 5
frequencies on a 100 psig supply, locally and on a 2-worker Dask LocalCluster (the
results must be identical); writes the ``design`` section of RESULTS.md."""

from __future__ import annotations

import subprocess
import time

import numpy as np

import jbr
from _results import write_section


def markdown(df) -> str:
    """A pandas table as Markdown (without the optional tabulate package)."""
    cols = list(df.columns)
    rows = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        rows.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float)
                                      else str(v).replace("|", "\\|") for v in r) + " |")
    return "\n".join(rows)


def main() -> None:
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()  # the code the figures come from
    kw = dict(loads=np.linspace(2, 10, 5), frequencies=np.linspace(4, 8, 5),
              supply=jbr.psig(100), n_samples=8, top=2, progress=False, yes=True)
    t0 = time.perf_counter()
    local = jbr.design(**kw)
    t_local = time.perf_counter() - t0
    print(f"local: {t_local:.1f} s", flush=True)
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0") as lc, \
            Client(lc) as client:
        t0 = time.perf_counter()
        remote = jbr.design(executor=client, **kw)
        t_dask = time.perf_counter() - t0
    a, b = local.table(), remote.table()
    same = a.equals(b)
    n = local.n_simulations
    top = a.head(5)[["rank", "design", "stage", "p_required_psig", "air_nlpm_mean", "p_meet",
                     "why"]]
    body = (f"## Rig design (issue 14)\n\nBuilt-in catalogue ({len(local.designs)} designs) "
            f"against 5 loads (2-10 kg) x 5 frequencies (4-8 Hz), 100 psig supply, 8 Sobol "
            f"samples for the top 2: **{t_local:.1f} s** locally (target < 300 s; estimate "
            f"{local.estimate_s:.0f} s), {sum(n.values())} simulations (screen {n['screen']}, "
            f"nominal {n['nominal']}, uncertainty {n['uncertainty']}); on a 2-worker Dask "
            f"LocalCluster {t_dask:.1f} s, tables identical: **{same}**. Code `{rev}`.\n\n"
            f"{local.summary()}\n\n" + markdown(top))
    write_section("design", body)
    print(body)
    assert same


if __name__ == "__main__":
    main()
