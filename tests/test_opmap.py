"""The operating map (Figure 5-18 / Table 5-2): search logic and agreement with a
brute-force scan."""

import numpy as np
import pandas as pd
import pytest

import jbr
import jbr.opmap
from jbr.metrics import METRIC_NAMES
from jbr.params import PSI


def fake_grid(a_of_p):
    """A stand-in for the batch kernel: a_mix as a given function of p_feed (psig)."""
    calls = []

    def run_grid(plist, **kw):
        calls.append(len(plist))
        n = len(plist)
        a = np.array([a_of_p(p.p_feed / PSI, p.frequency, p.m_load) for p in plist])
        out = {k: np.full(n, 1.0) for k in METRIC_NAMES}
        out["a_mix"] = a
        out["success"] = np.ones(n, dtype=bool)
        out["message"] = np.full(n, "", dtype=object)
        return out

    return run_grid, calls


def test_first_crossing_of_a_non_monotonic_curve(monkeypatch):
    # good in [20, 30] psig, poor in (30, 50), good again above 50: the least pressure
    # is 20 psig; a bisection that assumes monotonicity would not find it
    def a(p, f, m):
        return 60.0 if 20 <= p <= 30 or p > 50 else 40.0

    rg, calls = fake_grid(a)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[5.0], m_load=[3.0], tol=jbr.psig(0.05))
    got = float(ds["p_feed_min_psig"].squeeze())
    assert 20.0 <= got <= 20.05
    assert not bool(ds["no_solution"].squeeze())
    assert calls[0] == ds.attrs["n_scan"]  # one batched scan call
    assert len(calls) == 1 + ds.attrs["n_closer_look_calls"] + ds.attrs["n_bisection_steps"]
    assert ds.attrs["n_simulations"] == sum(calls)


def test_closer_look_finds_a_window_between_scan_points(monkeypatch):
    # a_mix comes within 5 % of the target at the 30 and 35 psig scan points and is good
    # only in [31, 33] psig between them (and again from 45 psig): the closer look must
    # find the window, and the dataset must still report the range that was searched
    def a(p, f, m):
        if 31.0 <= p <= 33.0 or p >= 45.0:
            return 60.0
        return 54.0 if 25.0 <= p < 45.0 else 10.0

    rg, calls = fake_grid(a)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    p_range = (jbr.psig(5), jbr.psig(100))
    ds = jbr.operating_map(frequency=[5.0], m_load=[3.0], p_range=p_range,
                           tol=jbr.psig(0.05))
    got = float(ds["p_feed_min_psig"].squeeze())
    assert 31.0 <= got <= 31.05
    assert ds.attrs["n_closer_look_calls"] == 1
    np.testing.assert_allclose(ds.attrs["p_range_pa"], p_range, rtol=0, atol=1e-9)


def test_flags_no_solution_and_lower_bound(monkeypatch):
    def a(p, f, m):
        return {3.0: 10.0, 4.0: 99.0}.get(m, 60.0 if p >= 42.0 else 0.0)

    rg, _ = fake_grid(a)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[5.0, 6.0], m_load=[3.0, 4.0, 5.0])
    assert ds["no_solution"].sel(m_load=3.0).all() and ds["p_feed_min"].sel(m_load=3.0).isnull().all()
    assert ds["at_lower_bound"].sel(m_load=4.0).all()
    assert float(ds["p_feed_min_psig"].sel(m_load=4.0, frequency=5.0)) == pytest.approx(5.0)
    p = ds["p_feed_min_psig"].sel(m_load=5.0).values
    assert np.all((p >= 42.0) & (p <= 42.1))


def test_batched_across_points(monkeypatch):
    rg, calls = fake_grid(lambda p, f, m: 60.0 if p >= 10 * m else 0.0)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[4.0, 5.0, 6.0], m_load=[2.0, 3.0, 4.0, 5.0])
    assert calls[0] == 12 * ds.attrs["n_scan"]
    np.testing.assert_allclose(ds["p_feed_min_psig"].values,
                               np.broadcast_to([20.0, 30.0, 40.0, 50.0], (3, 4)), atol=0.1)


P_LO, P_HI, SCAN = 10.0, 70.0, 13  # scan every 5 psig
FINE = 0.5  # brute-force step, psig (every scan pressure is on the fine grid)
TOL = 0.25


@pytest.fixture(scope="module")
def small_map():
    return jbr.operating_map(frequency=[6.0, 7.5], m_load=[3.0, 6.0], n_scan=SCAN,
                             p_range=(jbr.psig(P_LO), jbr.psig(P_HI)), tol=jbr.psig(TOL),
                             progress=False)


@pytest.fixture(scope="module")
def brute():
    ps = np.arange(P_LO, P_HI + 1e-9, FINE)
    ds = jbr.sweep(p_feed=jbr.psig(ps), frequency=[6.0, 7.5], m_load=[3.0, 6.0], progress=False)
    return ps, ds


def test_agrees_with_brute_force_fine_scan(small_map, brute):
    """Against a 0.5-psig brute-force scan of the same points:
    (i) the map's pressure is the first crossing inside the first scan interval where
        the brute-force curve is good at the scan pressure, within tol + the fine step;
    (ii) whatever good pressures the brute force finds below it form runs narrower than
        the scan spacing (a run at least that wide must contain a scan pressure, so the
        scan cannot miss it) — the isolated spikes of a non-monotonic a_mix."""
    ps, ds = brute
    scan = np.linspace(P_LO, P_HI, SCAN)
    spacing = scan[1] - scan[0]
    on_scan = np.isin(np.round(ps, 6), np.round(scan, 6))
    assert on_scan.sum() == SCAN
    for f in (6.0, 7.5):
        for m in (3.0, 6.0):
            good = ds["a_mix"].sel(frequency=f, m_load=m).values >= 55.0
            got = float(small_map["p_feed_min_psig"].sel(frequency=f, m_load=m))
            scan_good = np.flatnonzero(good & on_scan)
            if scan_good.size == 0:
                assert np.isnan(got)
                continue
            k = scan_good[0]
            lo = max(k - int(round(spacing / FINE)), 0)
            want = ps[lo + np.flatnonzero(good[lo:k + 1])[0]] if lo < k else ps[k]
            assert abs(got - want) <= TOL + FINE, (f, m, got, want)
            assert float(small_map["a_mix"].sel(frequency=f, m_load=m)) >= 55.0
            below = good & (ps < got - TOL - FINE)
            runs = np.split(ps[below], np.flatnonzero(np.diff(ps[below]) > FINE + 1e-9) + 1)
            for run in runs:
                if run.size:
                    assert run[-1] - run[0] < spacing, (f, m, run)
            if below.any():
                assert int(small_map["n_crossings"].sel(frequency=f, m_load=m)) >= 1


def test_table_5_2_and_csv(small_map, tmp_path):
    table = jbr.operation_table(small_map)
    assert list(table.columns) == ["frequency_hz", "load_kg", "p_feed_min_psig", "a_up_m_s2",
                                   "a_down_m_s2", "a_mix_m_s2", "amplitude_mm", "no_solution"]
    assert len(table) == 4
    table.to_csv(tmp_path / "t.csv", index=False)
    back = pd.read_csv(tmp_path / "t.csv")
    np.testing.assert_allclose(back["p_feed_min_psig"], table["p_feed_min_psig"])
    with pytest.raises(ValueError, match="not an operating map"):
        jbr.operation_table(small_map.drop_vars("no_solution"))


def test_plot_operating_map(small_map, monkeypatch):
    fig = jbr.plot.operating_map(small_map)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "frequency (Hz)" and ax.get_ylabel() == "load (kg)"
    rg, _ = fake_grid(lambda p, f, m: 0.0 if m > 4 else 60.0)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[4.0, 5.0, 6.0], m_load=[2.0, 3.0, 5.0, 6.0])
    fig = jbr.plot.operating_map(ds)
    ax = fig.axes[0]
    assert any(p.get_hatch() == "//" for p in ax.patches)  # the no-solution region
    assert "searched 5–100 psig" in ax.get_title()
    labels = ax.get_legend_handles_labels()[1]
    assert labels == ["no pressure in range reaches the target"]
    # a point whose run failed is marked as such, not drawn as "no solution"
    ds["p_feed_min_psig"][0, 0] = np.nan
    labels = jbr.plot.operating_map(ds).axes[0].get_legend_handles_labels()[1]
    assert "no result (run failed)" in labels


@pytest.mark.parametrize(("kw", "match"), [
    ({"p_range": (jbr.psig(50), jbr.psig(10))}, "p_range=.*needs 0 < low < high"),
    ({"tol": 0.0}, "tol=0.0"),
    ({"a_target": -5.0}, "a_target=-5.0"),
    ({"n_scan": 1}, "n_scan=1: must be an integer >= 2"),
    ({"frequency": []}, "axis frequency: needs a non-empty"),
    ({"m_load": [2.0, np.inf]}, "axis m_load: non-finite value inf"),
], ids=["p_range", "tol", "target", "n_scan", "empty", "inf"])
def test_bad_input(kw, match):
    args = dict(frequency=[5.0], m_load=[3.0]) | kw
    with pytest.raises(ValueError, match=match):
        jbr.operating_map(**args)


def test_cli_map_writes_three_files(tmp_path, capsys):
    from jbr.cli import main

    rc = main(["map", "--frequency", "6:7:2", "--load", "3,5", "--p-range", "10,60",
               "--tol", "0.5", "--cycles", "6", "--out", str(tmp_path), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "simulations in" in out
    for name in ("operating_map.png", "operating_map.csv", "operating_map.nc"):
        assert (tmp_path / name).stat().st_size > 100
    assert len(pd.read_csv(tmp_path / "operating_map.csv")) == 4


@pytest.mark.parametrize(("argv", "msg"), [
    (["map", "--frequency", "8:3:11"], "range in the wrong order"),
    (["map", "--frequency", "3:8:200", "--load", "1:10:100"], "would take about"),
    (["map", "--p-range", "60,10"], "range in the wrong order"),
    (["map", "--load", "2:8"], "expected start:stop:count"),
    (["map", "--tol", "-1"], "--tol -1.0"),
    (["sweep"], "give at least one --axis"),
    (["sweep", "--axis", "cff=1:2:3"], "unknown Params field 'cff'"),
    (["sweep", "--axis", "cf=1,nan"], "non-finite"),
    (["sweep", "--axis", "p_feed=15:45:3bar"], "unknown unit 'bar'"),
], ids=["order", "hours", "p-order", "bad-range", "tol", "no-axis", "unknown", "nan", "unit"])
def test_cli_bad_input(argv, msg, capsys):
    from jbr.cli import main

    assert main(argv) == 2
    assert msg in capsys.readouterr().err


def test_cli_sweep_units(tmp_path, capsys):
    from jbr.cli import main

    out = tmp_path / "s.nc"
    assert main(["sweep", "--axis", "p_feed=20:30:2psig", "--axis", "z0_lower=5,6mm",
                 "--cycles", "5", "--out", str(out), "--csv", str(tmp_path / "s.csv"),
                 "--no-progress"]) == 0
    import xarray as xr

    with xr.open_dataset(out) as ds:
        np.testing.assert_allclose(ds["p_feed"].values, [jbr.psig(20), jbr.psig(30)])
        np.testing.assert_allclose(ds["z0_lower"].values, [0.005, 0.006])


def test_closer_look_finds_a_window_narrower_than_the_scan(monkeypatch):
    # good only in [16, 18] psig below 40: no scan pressure lands in it, but a_mix comes
    # within 5 % of the target around it, so the map looks closer there
    def a(p, f, m):
        return 60.0 if 16.0 <= p <= 18.0 or p >= 40.0 else 53.0

    rg, calls = fake_grid(a)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[5.0], m_load=[3.0], tol=jbr.psig(0.05))
    assert 16.0 <= float(ds["p_feed_min_psig"].squeeze()) <= 16.05
    assert int(ds["n_crossings"].squeeze()) >= 2
    # without the warning (a_mix far below the target) the window stays unseen, as documented
    rg2, _ = fake_grid(lambda p, f, m: 60.0 if 16.0 <= p <= 18.0 or p >= 40.0 else 20.0)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg2)
    ds2 = jbr.operating_map(frequency=[5.0], m_load=[3.0], tol=jbr.psig(0.05))
    assert 35.0 <= float(ds2["p_feed_min_psig"].squeeze()) <= 40.05
