"""Are the rig-design benchmark's "unsettled after 51 cycles" failures an artefact of the
settling check's maximum? The two designs of its uncertainty stage, at the example
point each failing sample names (1-1/2 in design: 4 Hz 8 kg; 2-1/2 in design: 5 Hz
8 kg), at all 8 Sobol samples (seed 0, as jbr.design) and 40-100 psig: one 150-cycle
run each, classified (MODEL.md §9, last 5 cycles) at 51, 100 and 150 cycles of the
same trace. Prints the class triples counted, and the per-cycle peaks of the runs
unsettled throughout."""

from __future__ import annotations

from collections import Counter

import numpy as np

import jbr
from jbr.rigdesign import DEFAULT_UNCERTAINTY, builtin_catalogue

CASES = [("1-1/2 in x 8 in | 1/4 in x 0.5 m | 1/4 in ports (C 3.6)", 4.0, 8.0),
         ("2-1/2 in x 12 in | 3/8 in (thesis) x 0.5 m | 1/2 in ports, thesis (C 10.09)", 5.0,
          8.0)]
N = 150


def main() -> None:
    designs = {d.name: d for d in builtin_catalogue().designs()}
    samples = DEFAULT_UNCERTAINTY.sample(8, 0)
    rigs, meta = [], []
    for name, f, m in CASES:
        for s, row in enumerate(samples):
            base = DEFAULT_UNCERTAINTY.apply(designs[name].params, row)
            for p in range(40, 105, 5):
                rigs.append(base.replace(frequency=f, m_load=m, p_feed=jbr.psig(p)))
                meta.append((name.split(" |")[0], s, p))
    runs = jbr.simulate_batch(rigs, n_cycles=N).runs
    counts: Counter = Counter()
    for (cyl, s, p), tr in zip(meta, runs):
        cls = tuple(jbr.metrics(tr, n_cycles=n, n_measure=5).steady for n in (51, 100, 150))
        counts[(cyl, cls)] += 1
        if set(cls) == {"unsettled"}:
            m8 = jbr.metrics(tr, n_cycles=N, n_measure=8)
            print(f"{cyl} sample {s} {p} psig: a_up_k {np.round(m8.a_up_k, 0)}, a_down_k "
                  f"{np.round(m8.a_down_k, 0)}")
    for k, v in sorted(counts.items()):
        print(k, v)


if __name__ == "__main__":
    main()
