"""The localisation statistic of the discrepancy workflow (jbr.discrepancy.localise) on
residual tables whose structure is known: it must see a discrepancy in whatever
feature it lives, not only in the phase bins (issue 12: "structure weakens" over all
localisation features)."""

import importlib
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

# the module (the package exports its function under the same name)
loc_mod = importlib.import_module("jbr.discrepancy.localise")


def _table(rng, n=40_000, dwell_offset=0.0, phase_offset=0.0):
    """A per-sample table as localise.sample_table makes it: features drawn at random
    and independently, residuals N(0, 1) plus an offset where the piston dwells or in
    the first phase bin of the UP half (z only; both pressures are noise)."""
    up = rng.random(n) < 0.5
    frac = rng.random(n)
    dwell = rng.random(n) < 0.3
    cols = {"run": rng.integers(0, 4, n), "t": rng.random(n), "cycle": rng.integers(0, 6, n),
            "phase": rng.random(n), "half": np.where(up, "UP", "DOWN"),
            "since_edge": rng.random(n) * 0.1, "half_frac": frac,
            "z_model": rng.random(n) * 0.2, "v_model": rng.normal(0, 1, n),
            "dp_model": rng.normal(0, 1e5, n), "dwell": dwell}
    first_bin = up & (frac < 1.0 / loc_mod.N_PHASE)
    r = rng.normal(0.0, 1.0, n) + dwell_offset * dwell + phase_offset * first_bin
    cols["r_z"] = r
    cols["r_p_lower"] = rng.normal(0.0, 1.0, n)
    cols["r_p_upper"] = rng.normal(0.0, 1.0, n)
    return pd.DataFrame(cols)


@pytest.fixture
def fake_problem(monkeypatch):
    """localise() on a given table: the model, the edge lags and the quantisation are
    taken out (the statistic is what is tested)."""
    holder = {}
    monkeypatch.setattr(loc_mod, "sample_table", lambda prob, theta: holder["tab"])
    monkeypatch.setattr(loc_mod, "edge_lags", lambda prob, theta, tab: {})
    prob = SimpleNamespace(ms=[SimpleNamespace(z=np.random.default_rng(0).random(100))],
                           blocks=[(0, "z", None, 1.0)])

    def run(tab):
        holder["tab"] = tab
        return loc_mod.localise(prob, np.zeros(1), n_boot=50, seed=1)
    return run


def test_a_discrepancy_seen_only_at_rest_counts_in_the_structure(fake_problem):
    rng = np.random.default_rng(4)
    null = fake_problem(_table(rng))
    dwell = fake_problem(_table(rng, dwell_offset=0.5))
    # noise alone: the statistic subtracts the sampling error, so it stays near 0
    assert abs(null.structure) < 5e-3, null.structure_by_feature
    # 0.5 noise units on z at the 30 % of samples at rest: 0.3 * 0.25 = 0.075 in the
    # dwell term of z, averaged with the two pressure channels' 0: 0.025; every other
    # feature sees only z's overall mean, (0.15)² / 3 = 0.0075
    by = dwell.structure_by_feature
    assert by["dwell"] == pytest.approx(0.025, rel=0.15), by
    assert all(v < 0.5 * by["dwell"] for f, v in by.items() if f != "dwell"), by
    # the total counts it: a phase-only statistic would stay at z's overall mean
    assert dwell.structure == pytest.approx(sum(by.values()))
    assert dwell.structure >= by["dwell"] > 3 * by["phase"], by
    assert dwell.structure > 10 * max(null.structure, 1e-3)
    assert any("dwell" in w for w in dwell.where(3)), dwell.where(3)


def test_a_discrepancy_in_one_phase_bin_is_seen_by_the_phase_feature(fake_problem):
    rng = np.random.default_rng(5)
    d = fake_problem(_table(rng, phase_offset=1.0))
    by = d.structure_by_feature
    # 1 noise unit on z in one of the 2·N_PHASE phase bins: 1/(2·N_PHASE) in z's phase
    # term, a third of it over the three channels
    assert by["phase"] == pytest.approx(1 / (2 * loc_mod.N_PHASE) / 3, rel=0.15), by
    assert by["phase"] == max(by.values()), by


def test_a_discrepancy_whose_sign_differs_between_runs_does_not_cancel(fake_problem):
    """Issue 12's tier, supply_droop-05 and -07: the droop's residual had opposite signs
    at low and high feed pressure. Pooled over runs the bin means cancel; the structure
    is measured per (run, bin) cell, so it sees the discrepancy as if each run had it
    alone."""
    rng = np.random.default_rng(6)
    tab = _table(rng, dwell_offset=0.5)
    sign = np.where(tab["run"].to_numpy() < 2, 1.0, -1.0)
    dwell = tab["dwell"].to_numpy()
    tab["r_z"] = tab["r_z"] - 0.5 * dwell + 0.5 * sign * dwell
    d = fake_problem(tab)
    by = d.structure_by_feature
    assert by["dwell"] == pytest.approx(0.025, rel=0.15), by
    # the pooled bin means are noise: nothing in the table is significant on average
    pooled = d.table[(d.table["feature"] == "dwell") & (d.table["channel"] == "z")]
    assert pooled["mean"].abs().max() < 0.05, pooled
