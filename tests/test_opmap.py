"""The operating map (Figure 5-18 / Table 5-2, MODEL.md v2 §9): the grid-and-bisection
search of p_feed_min and p_feed_robust, its flags, its agreement with a brute-force scan
at its own resolution, the table, the plot, the report and the CLI."""

import numpy as np
import pandas as pd
import pytest

import jbr
import jbr.opmap
from _browser import check_page
from jbr.map_html import scan_panels
from jbr.metrics import METRIC_NAMES
from jbr.params import PSI


def fake_grid(a_of_p, steady_of_p=None, impact_of_p=None, air_of_p=None):
    """A stand-in for the batch kernel: a_mix (and optionally the steady class, an
    impact-driven UP peak and the air consumption) as given functions of p_feed (psig),
    frequency and load."""
    calls = []

    def run_grid(plist, **kw):
        calls.append(len(plist))
        n = len(plist)
        args = [(p.p_feed / PSI, p.frequency, p.m_load) for p in plist]
        out = {k: np.full(n, 1.0) for k in METRIC_NAMES}
        out["a_up_impact"] = out["a_down_impact"] = np.zeros(n)
        out["a_mix"] = np.array([a_of_p(*x) for x in args])
        out["steady"] = np.array([steady_of_p(*x) if steady_of_p else 0 for x in args])
        if impact_of_p:
            out["a_up_impact"] = np.array([float(impact_of_p(*x)) for x in args])
        if air_of_p:
            out["air_nlpm"] = np.array([air_of_p(*x) for x in args])
        out["success"] = np.ones(n, dtype=bool)
        out["message"] = np.full(n, "", dtype=object)
        return out

    return run_grid, calls


def one(ds, name):
    return ds[name].values.item()


def test_least_and_robust_pressure_of_a_non_monotonic_curve(monkeypatch):
    # good in [20, 23] psig (two grid pressures, 20 and 22.5) and from 50: the least
    # pressure is 20, but no 5-psig band holds before 50; a bisection that assumes
    # monotonicity would find neither
    rg, calls = fake_grid(lambda p, f, m: 60.0 if 20 <= p <= 23 or p >= 50 else 40.0)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[5.0], m_load=[3.0], tol=jbr.psig(0.05))
    assert one(ds, "p_feed_min_grid") == pytest.approx(jbr.psig(20))
    assert one(ds, "p_feed_robust_grid") == pytest.approx(jbr.psig(50))
    assert 20.0 <= one(ds, "p_feed_min_psig") <= 20.05
    assert 50.0 <= one(ds, "p_feed_robust_psig") <= 50.05
    assert one(ds, "flag_isolated") and one(ds, "flagged")
    assert not one(ds, "flag_not_periodic") and not one(ds, "flag_impact")
    assert one(ds, "n_crossings") == 2
    assert calls[0] == ds.attrs["n_scan"] == 39  # one batched scan call, 5-100 by 2.5
    assert len(calls) == 1 + ds.attrs["n_bisection_steps"]
    assert ds.attrs["n_simulations"] == sum(calls)
    # both brackets in one call per bisection step
    assert all(c == 2 for c in calls[1:])
    np.testing.assert_allclose(ds["p_scan"].values[[0, -1]], [jbr.psig(5), jbr.psig(100)])


def test_robust_band_must_fit_in_range_and_resolution_is_reported(monkeypatch):
    # good only from 97 psig: the 5-psig band above any good grid pressure leaves the
    # range, so there is a least pressure but no robust one
    rg, _ = fake_grid(lambda p, f, m: 60.0 if p >= 97 else 0.0)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[5.0], m_load=[3.0], resolution=jbr.psig(2.0))
    assert np.isfinite(one(ds, "p_feed_min"))
    assert np.isnan(one(ds, "p_feed_robust")) and one(ds, "no_robust")
    assert not one(ds, "no_solution")
    # 95 psig / 2.0 is not whole: the grid uses the largest spacing <= 2.0 that is
    spacing = ds.attrs["resolution_pa"]
    assert spacing <= jbr.psig(2.0) and ds.attrs["n_scan"] == 49
    np.testing.assert_allclose(np.diff(ds["p_scan"].values), spacing)
    assert ds.attrs["resolution_requested_pa"] == pytest.approx(jbr.psig(2.0))


def test_flags_at_the_answer(monkeypatch):
    # load 3: good from 30 psig, period-2 there; load 4: good from 30, its UP peak
    # impact-driven; load 5: good from 30, periodic and free of impacts
    rg, _ = fake_grid(lambda p, f, m: 60.0 if p >= 30 else 10.0,
                      steady_of_p=lambda p, f, m: 1 if m == 3.0 else 0,
                      impact_of_p=lambda p, f, m: m == 4.0)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[5.0], m_load=[3.0, 4.0, 5.0])
    np.testing.assert_array_equal(ds["flag_not_periodic"].values[0], [True, False, False])
    np.testing.assert_array_equal(ds["flag_impact"].values[0], [False, True, False])
    np.testing.assert_array_equal(ds["flagged"].values[0], [True, True, False])
    np.testing.assert_array_equal(ds["steady_at_robust"].values[0],
                                  ["period-2", "periodic", "periodic"])
    assert not ds["flag_isolated"].values.any()


def test_no_solution_and_lower_bound(monkeypatch):
    rg, _ = fake_grid(lambda p, f, m: {3.0: 10.0, 4.0: 99.0}.get(m, 60.0 if p >= 42.0 else 0.0))
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[5.0, 6.0], m_load=[3.0, 4.0, 5.0])
    assert ds["no_solution"].sel(m_load=3.0).all() and ds["no_robust"].sel(m_load=3.0).all()
    assert ds["p_feed_min"].sel(m_load=3.0).isnull().all()
    assert ds["at_lower_bound"].sel(m_load=4.0).all()
    assert float(ds["p_feed_robust_psig"].sel(m_load=4.0, frequency=5.0)) == pytest.approx(5.0)
    p = ds["p_feed_robust_psig"].sel(m_load=5.0).values
    assert np.all((p >= 42.0) & (p <= 42.1))


def test_batched_across_points(monkeypatch):
    rg, calls = fake_grid(lambda p, f, m: 60.0 if p >= 10 * m else 0.0)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[4.0, 5.0, 6.0], m_load=[2.0, 3.0, 4.0, 5.0])
    assert calls[0] == 12 * ds.attrs["n_scan"]
    np.testing.assert_allclose(ds["p_feed_min_psig"].values,
                               np.broadcast_to([20.0, 30.0, 40.0, 50.0], (3, 4)), atol=0.1)


# ------------------------------------------------------------- against brute force
P_LO, P_HI, RES, BAND = 10.0, 60.0, 2.5, 5.0
FREQS, LOADS = [3.5, 6.5], [2.0, 4.0]
CYCLES = 8


@pytest.fixture(scope="module")
def small_map():
    return jbr.operating_map(frequency=FREQS, m_load=LOADS, p_range=(jbr.psig(P_LO),
                             jbr.psig(P_HI)), resolution=jbr.psig(RES), band=jbr.psig(BAND),
                             tol=jbr.psig(0.25), n_cycles=CYCLES, n_measure=4, progress=False)


@pytest.fixture(scope="module")
def brute(small_map):
    # the map's own grid pressures (the same floats), swept plainly
    ps = small_map["p_scan"].values
    np.testing.assert_allclose(ps / PSI, np.arange(P_LO, P_HI + 1e-9, RES), rtol=1e-12)
    return ps / PSI, jbr.sweep(p_feed=ps, frequency=FREQS, m_load=LOADS, n_cycles=CYCLES,
                               n_measure=4, progress=False)


def test_agrees_with_a_brute_force_scan_at_its_resolution(small_map, brute):
    """Every answer is the least scan pressure that meets its rule (computed here from a
    plain sweep of the same grid), refined within one grid step below it."""
    ps, sw = brute
    n_band = round(BAND / RES)
    seen_gap = False
    for f in FREQS:
        for m in LOADS:
            good = sw["a_mix"].sel(frequency=f, m_load=m).values >= 55.0
            pt = small_map.sel(frequency=f, m_load=m)
            np.testing.assert_array_equal(pt["a_mix_scan"].values,
                                          sw["a_mix"].sel(frequency=f, m_load=m).values)
            want_min = ps[np.argmax(good)] if good.any() else np.nan
            robust = [k for k in range(len(ps) - n_band) if good[k:k + n_band + 1].all()]
            want_rob = ps[robust[0]] if robust else np.nan
            for name, want in (("min", want_min), ("robust", want_rob)):
                got_grid = float(pt[f"p_feed_{name}_grid"]) / PSI
                got = float(pt[f"p_feed_{name}_psig"])
                if np.isnan(want):
                    assert np.isnan(got_grid) and np.isnan(got), (f, m, name)
                    continue
                assert got_grid == pytest.approx(want, abs=1e-9), (f, m, name)
                lower = want - RES if want > P_LO else want
                assert lower - 1e-9 <= got <= want + 1e-9, (f, m, name, got)
                assert float(pt[f"a_mix_at_{name}"]) >= 55.0
            if np.isfinite(want_min) and np.isfinite(want_rob) and want_rob > want_min:
                seen_gap = True
                assert bool(pt["flag_isolated"])
    assert np.isfinite(small_map["p_feed_robust"].values).any()
    # the map is only interesting if some point's least pressure is not robust
    assert seen_gap or not np.isfinite(small_map["p_feed_min"].values).all()


def test_metrics_at_the_answer_are_those_of_a_run_there(small_map):
    f, m = FREQS[1], LOADS[0]
    pt = small_map.sel(frequency=f, m_load=m)
    p = float(pt["p_feed_robust"])
    assert np.isfinite(p)
    tr = jbr.simulate(jbr.Params(frequency=f, m_load=m, p_feed=p), n_cycles=CYCLES)
    mm = jbr.metrics(tr, n_cycles=CYCLES, n_measure=4)
    for k in ("a_mix", "air_nlpm", "impact_speed_bottom", "spread"):
        assert float(pt[f"{k}_at_robust"]) == pytest.approx(getattr(mm, k), rel=1e-12)
    assert str(pt["steady_at_robust"].values) == mm.steady


def test_table_per_load_with_recommended_point(small_map, tmp_path):
    table = jbr.operation_table(small_map)
    assert {"load_kg", "frequency_hz", "p_feed_robust_psig", "p_feed_min_psig", "air_nlpm",
            "impact_speed_m_s", "steady", "isolated", "not_periodic", "impact_driven",
            "recommended"} <= set(table.columns)
    assert len(table) == 4 and list(table["load_kg"]) == sorted(table["load_kg"])
    for _m, grp in table.groupby("load_kg"):
        ok = grp[np.isfinite(grp["p_feed_robust_psig"])]
        assert grp["recommended"].sum() == (1 if len(ok) else 0)
        if len(ok):
            assert grp.loc[grp["recommended"], "air_nlpm"].item() == ok["air_nlpm"].min()
    rec = jbr.recommended(small_map)
    assert len(rec) == table["recommended"].sum()
    table.to_csv(tmp_path / "t.csv", index=False)
    back = pd.read_csv(tmp_path / "t.csv")
    np.testing.assert_allclose(back["p_feed_robust_psig"], table["p_feed_robust_psig"])
    with pytest.raises(ValueError, match="not an operating map"):
        jbr.operation_table(small_map.drop_vars("flagged"))


def test_air_at_the_answer_grows_with_pressure(monkeypatch):
    # the recommended point is the least air among the robust answers, not the least
    # pressure: here the higher frequency needs less pressure but more air
    rg, _ = fake_grid(lambda p, f, m: 60.0 if p >= 40 - 4 * f else 0.0,
                      air_of_p=lambda p, f, m: p * f)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[2.0, 5.0], m_load=[3.0])
    t = jbr.operation_table(ds)
    assert t.loc[t["recommended"], "frequency_hz"].item() == 2.0


def test_plot_draws_robust_pressure_flags_and_air(small_map, monkeypatch):
    fig = jbr.plot.operating_map(small_map, air=True)
    assert len([a for a in fig.axes if a.get_xlabel() == "frequency (Hz)"]) == 2
    assert "over a 5 psig band" in fig.axes[0].get_title()
    assert "grid 2.5 psig" in fig.axes[0].get_title()
    fig = jbr.plot.operating_map(small_map, which="min")
    assert "least p_feed" in fig.axes[0].get_title()
    with pytest.raises(ValueError, match="which='max'"):
        jbr.plot.operating_map(small_map, which="max")
    rg, _ = fake_grid(lambda p, f, m: 0.0 if m > 4 else (60.0 if p >= 30 or 10 <= p <= 12 else 0.0),
                      steady_of_p=lambda p, f, m: 2 if f == 5.0 else 0,
                      impact_of_p=lambda p, f, m: f == 6.0)
    monkeypatch.setattr(jbr.opmap, "run_grid", rg)
    ds = jbr.operating_map(frequency=[4.0, 5.0, 6.0], m_load=[2.0, 3.0, 5.0, 6.0])
    ax = jbr.plot.operating_map(ds).axes[0]
    assert any(p.get_hatch() == "//" for p in ax.patches)  # the no-answer region
    labels = ax.get_legend_handles_labels()[1]
    assert labels == ["no band in range reaches the target",
                      "target met at isolated pressures below the answer",
                      "not periodic at the answer", "peak impact-driven at the answer"]


def test_report_shows_every_point(small_map, tmp_path):
    path = jbr.map_report(small_map, tmp_path / "rep")
    text = path.read_text()
    assert path.name == "index.html"
    assert text.count("data:image/png;base64,") == 3
    # as a reader's browser shows it: no console errors, every figure loaded, not blank
    check_page(path).assert_ok(min_images=3)
    assert "Operation table" in text and "Recommended operating points" in text
    fig = scan_panels(small_map)
    assert len(fig.axes) == len(FREQS) * len(LOADS)
    titles = [a.get_title() for a in fig.axes]
    assert f"{FREQS[0]:g} Hz, {LOADS[0]:g} kg" in titles[0]


@pytest.mark.parametrize(("kw", "match"), [
    ({"p_range": (jbr.psig(50), jbr.psig(10))}, r"p_range=.*needs 0 <= low < high"),
    ({"p_range": (jbr.psig(-5), jbr.psig(10))}, r"p_range=.*\(-5, 10\) psig"),
    ({"p_range": (jbr.psig(10), jbr.psig(250))}, r"200 psig, the cylinder's rating"),
    ({"resolution": 0.0}, r"resolution=0.0 Pa: must be positive"),
    ({"resolution": jbr.psig(200)}, r"resolution=.*at most the width of p_range"),
    ({"band": -1.0}, r"band=-1.0 Pa: must be positive"),
    ({"band": jbr.psig(96)}, r"band=.*at most the width of p_range, .* \(95 psig\)"),
    ({"tol": 0.0}, r"tol=0.0"),
    ({"tol": jbr.psig(3)}, r"tol=.*below the resolution"),
    ({"a_target": -5.0}, r"a_target=-5.0"),
    ({"frequency": []}, r"axis frequency: needs a non-empty"),
    ({"m_load": [2.0, np.inf]}, r"axis m_load: non-finite value inf"),
], ids=["order", "negative", "rating", "res0", "res-wide", "band0", "band-wide", "tol",
        "tol-res", "target", "empty", "inf"])
def test_bad_input(kw, match):
    args = dict(frequency=[5.0], m_load=[3.0]) | kw
    with pytest.raises(ValueError, match=match):
        jbr.operating_map(**args)


def test_cli_map_writes_files_and_report(tmp_path, capsys):
    from jbr.cli import main

    rc = main(["map", "--frequency", "6:7:2", "--load", "3,5", "--p-range", "10,40",
               "--resolution", "5", "--band", "5", "--tol", "0.5", "--cycles", "6",
               "--out", str(tmp_path), "--report", str(tmp_path / "rep"), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "simulations in" in out and "have a robust pressure" in out
    for name in ("operating_map.png", "operating_map.csv", "operating_map.nc",
                 "rep/index.html"):
        assert (tmp_path / name).stat().st_size > 100
    table = pd.read_csv(tmp_path / "operating_map.csv")
    ds = jbr.operating_map(frequency=[6.0, 7.0], m_load=[3.0, 5.0], p_range=(jbr.psig(10),
                           jbr.psig(40)), resolution=jbr.psig(5), band=jbr.psig(5),
                           tol=jbr.psig(0.5), n_cycles=6, progress=False)
    want = jbr.operation_table(ds)
    np.testing.assert_allclose(table["p_feed_robust_psig"], want["p_feed_robust_psig"],
                               rtol=1e-3)


@pytest.mark.parametrize(("argv", "msg"), [
    (["map", "--frequency", "8:3:11"], "range in the wrong order"),
    (["map", "--frequency", "3:8:200", "--load", "1:10:100", "--threads", "1"],
     "would take about"),
    (["map", "--p-range", "60,10"], "range in the wrong order"),
    (["map", "--load", "2:8"], "expected start:stop:count"),
    (["map", "--tol", "-1"], "--tol -1.0"),
    (["map", "--resolution", "0"], "--resolution 0.0: must be a positive pressure"),
    (["map", "--band", "-5"], "--band -5.0"),
    (["map", "--p-range", "10,300", "--frequency", "5:5:1", "--load", "3:3:1"],
     "the cylinder's rating"),
    (["sweep"], "give at least one --axis"),
    (["sweep", "--axis", "cff=1:2:3"], "unknown Params field 'cff'"),
    (["sweep", "--axis", "cf=1,nan"], "non-finite"),
    (["sweep", "--axis", "p_feed=15:45:3bar"], "unknown unit 'bar'"),
], ids=["order", "hours", "p-order", "bad-range", "tol", "resolution", "band", "rating",
        "no-axis", "unknown", "nan", "unit"])
def test_cli_bad_input(argv, msg, capsys, pin_kernel_rate):
    from jbr.cli import main

    pin_kernel_rate(1e6)  # the 20,000-point map of "hours" is hours on every machine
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
