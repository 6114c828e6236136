"""jbr.sweep: cartesian products of any Params fields, reduced to §9 metrics."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import xarray as xr

import jbr
from jbr.metrics import METRIC_NAMES
from jbr.simulate import DEFAULT_DT


@pytest.fixture(scope="module")
def ds():
    return jbr.sweep(p_feed=[jbr.psig(20), jbr.psig(35)], frequency=[5.0, 7.0],
                     m_load=[3.0], n_cycles=6, progress=False)


def test_structure_and_provenance(ds):
    assert list(ds.dims) == ["p_feed", "frequency", "m_load"]
    assert ds.sizes == {"p_feed": 2, "frequency": 2, "m_load": 1}
    assert ds["p_feed"].attrs["units"] == "Pa (gauge)"
    assert ds["p_feed"].attrs["lab_units"] == "psig"
    assert ds["p_feed"].attrs["si_per_lab_unit"] == pytest.approx(jbr.psig(1))
    assert ds["frequency"].attrs["units"] == "Hz"
    for k in METRIC_NAMES:
        assert k in ds and ds[k].dims == ("p_feed", "frequency", "m_load")
    assert ds["a_mix"].attrs["units"] == "m/s^2" and ds["amplitude"].attrs["units"] == "m"
    assert ds["success"].dtype == bool and bool(ds["success"].all())
    assert jbr.Params.from_json(ds.attrs["base_params"]) == jbr.Params()
    assert ds.attrs["jbr_version"] == jbr.__version__
    assert ds.attrs["n_cycles"] == 6 and ds.attrs["dt"] == DEFAULT_DT


def test_values_equal_direct_simulation(ds):
    p = jbr.Params(p_feed=jbr.psig(35), frequency=7.0, m_load=3.0)
    m = jbr.metrics(jbr.simulate(p, n_cycles=6))
    pt = ds.sel(p_feed=jbr.psig(35), frequency=7.0, m_load=3.0)
    for k in METRIC_NAMES:
        assert float(pt[k]) == getattr(m, k)


def test_netcdf_round_trip(ds, tmp_path):
    path = tmp_path / "sweep.nc"
    ds.to_netcdf(path)
    with xr.open_dataset(path) as back:
        back.load()
    xr.testing.assert_identical(back, ds)


def test_any_field_as_axis():
    out = jbr.sweep(cf=[0.6, 0.9], tube_delay=[False, True], n_cycles=5, progress=False)
    assert out.sizes == {"cf": 2, "tube_delay": 2}
    assert float(out["a_mix"].sel(cf=0.6, tube_delay=False)) != float(
        out["a_mix"].sel(cf=0.9, tube_delay=False))


def test_executor_gives_identical_results(ds):
    with ThreadPoolExecutor(2) as ex:
        again = jbr.sweep(p_feed=[jbr.psig(20), jbr.psig(35)], frequency=[5.0, 7.0],
                          m_load=[3.0], n_cycles=6, progress=False, executor=ex, chunk_size=1)
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(again[k].values, ds[k].values)


def test_failed_runs_are_flagged_not_hidden():
    base = jbr.Params(tube_l=0.0, lv=0.0)
    out = jbr.sweep(base, z0_lower=[0.005, 1e-6], n_cycles=5, progress=False, dt=2e-5)
    # the second point cannot be stable at this dt: flagged with the reason, not run
    assert bool(out["success"].sel(z0_lower=0.005))
    assert str(out["message"].sel(z0_lower=0.005).values) == ""
    assert not bool(out["success"].sel(z0_lower=1e-6))
    assert "cannot be stable" in str(out["message"].sel(z0_lower=1e-6).values)
    assert np.isnan(float(out["a_mix"].sel(z0_lower=1e-6)))


def test_progress_silent_when_asked(capsys):
    jbr.sweep(p_feed=[jbr.psig(25)], n_cycles=5, progress=False)
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(("axes", "match"), [
    ({}, "give at least one axis"),
    ({"cff": [1.0]}, "unknown Params field 'cff' as a sweep axis"),
    ({"cf": []}, "axis cf: needs a non-empty 1-D list"),
    ({"cf": [0.8, np.nan]}, "axis cf: non-finite value nan at index 1"),
    ({"cf": [0.8, 0.8]}, "axis cf: values repeat"),
    ({"frequency": [5.0, -1.0]}, r"axis frequency: frequency=-1.0: must be finite and in \(0, 100\]"),
    ({"cf": [[0.8, 0.9]]}, "axis cf: needs a non-empty 1-D list"),
], ids=["none", "unknown", "empty", "nan", "repeat", "invalid", "2d"])
def test_bad_axes(axes, match):
    with pytest.raises(ValueError, match=match):
        jbr.sweep(progress=False, **axes)


def test_bad_settings():
    with pytest.raises(ValueError, match=r"n_cycles=2\.5: sweeps need a whole number"):
        jbr.sweep(cf=[0.8], n_cycles=2.5, progress=False)
    with pytest.raises(ValueError, match=r"n_measure=7: must be in \[1, n_cycles=6\]"):
        jbr.sweep(cf=[0.8], n_cycles=6, n_measure=7, progress=False)
    with pytest.raises(TypeError, match="executor must be"):
        jbr.sweep(cf=[0.8], executor=object(), progress=False)


def test_plot_sweep():
    out = jbr.sweep(p_feed=[jbr.psig(p) for p in (20, 30, 40)], frequency=[5.0, 7.0],
                    n_cycles=5, progress=False)
    fig = jbr.plot.sweep(out, x="p_feed", hue="frequency")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "p_feed (psig)" and len(ax.lines) == 3  # 2 lines + target
    with pytest.raises(ValueError, match="'m_load' is not a sweep axis"):
        jbr.plot.sweep(out, x="m_load")
