"""netCDF round trips: every Dataset jbr hands out (operating map, Trajectory,
Measurement, mixing result) is written to a file and read back with xarray; values,
dtypes, coordinates and attrs (of the Dataset and of every variable) must survive."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import jbr
from jbr import mixing
from synthetic import TRUE_RIG, make_runs


def _same_attr(a: object, b: object) -> bool:
    # netCDF stores a list attribute as a 1-d array and a scalar as a 0-d/1-element one
    if isinstance(a, str) or isinstance(b, str):
        return isinstance(a, str) and isinstance(b, str) and a == b
    return np.array_equal(np.atleast_1d(np.asarray(a)), np.atleast_1d(np.asarray(b)))


def assert_attrs_equal(a: dict, b: dict, where: str) -> None:
    assert set(a) == set(b), f"{where}: attrs {sorted(set(a) ^ set(b))} lost or added"
    for k in a:
        assert _same_attr(a[k], b[k]), f"{where}: attr {k!r} {a[k]!r} came back {b[k]!r}"


def round_trip(ds: xr.Dataset, path: Path) -> xr.Dataset:
    """Write ``ds`` to ``path``, read it back, and check it is ``ds``."""
    ds.to_netcdf(path)
    with xr.open_dataset(path) as f:
        back = f.load()
    assert set(back.data_vars) == set(ds.data_vars)
    assert set(back.coords) == set(ds.coords)
    assert dict(back.sizes) == dict(ds.sizes)
    assert_attrs_equal(ds.attrs, back.attrs, "Dataset")
    for name in list(ds.data_vars) + list(ds.coords):
        a, b = ds[name], back[name]
        assert a.dims == b.dims, name
        assert a.dtype == b.dtype, f"{name}: dtype {a.dtype} came back {b.dtype}"
        if a.dtype.kind in "fc":
            np.testing.assert_array_equal(a.values, b.values, err_msg=name)  # NaN == NaN
        else:
            assert np.array_equal(a.values, b.values), name
        assert_attrs_equal(a.attrs, b.attrs, f"variable {name!r}")
    return back


def test_operating_map(tmp_path):
    # 2 x 2 points, a coarse search: cheap, but with a no-solution point (NaN pressure,
    # True flag) next to solved ones, and bool variables
    om = jbr.operating_map(frequency=[4.0, 7.0], m_load=[2.0, 8.0], p_range=(jbr.psig(5),
                           jbr.psig(30)), resolution=jbr.psig(25 / 3), tol=jbr.psig(2), n_cycles=6,
                           n_measure=3, progress=False)
    assert om["no_solution"].dtype == bool
    assert om["no_solution"].any() and not om["no_solution"].all(), om["no_solution"].values
    back = round_trip(om, tmp_path / "map.nc")
    np.testing.assert_array_equal(back["p_feed_min_psig"].values, om["p_feed_min_psig"].values)
    assert back["frequency"].attrs == om["frequency"].attrs
    assert jbr.Params.from_json(back.attrs["base_params"]) == jbr.Params()
    # the table made from the file is the table made from the result
    import pandas as pd

    pd.testing.assert_frame_equal(jbr.operation_table(back), jbr.operation_table(om))


def test_sweep(tmp_path):
    ds = jbr.sweep(p_feed=jbr.psig(np.array([20.0, 40.0])), frequency=[5.0], n_cycles=4,
                   n_measure=2, progress=False)
    round_trip(ds, tmp_path / "sweep.nc")


@pytest.mark.parametrize("params", [jbr.Params(),
                                    jbr.Params(supply_volume=2e-4, supply_area=5e-6)],
                         ids=["default", "with-p_supply"])
def test_trajectory(tmp_path, params):
    tr = jbr.simulate(params, n_cycles=2)
    ds = tr.to_xarray()
    assert ("p_supply" in ds) == (tr.p_supply is not None)
    back = round_trip(ds, tmp_path / "tr.nc")
    assert jbr.Params.from_json(back.attrs["params"]) == params
    for c, v in tr.channels().items():
        np.testing.assert_array_equal(back[c].values, v)


def test_trajectory_of_a_failed_run(tmp_path):
    bad = jbr.Params(z0_lower=1e-6, tube_l=0.0, lv=0.0)
    tr = jbr.simulate_batch([bad], n_cycles=2, check_stability=False)[0]
    assert not tr.success
    back = round_trip(tr.to_xarray(), tmp_path / "failed.nc")
    assert back.attrs["success"] == 0 and back.attrs["message"] == tr.message


def test_measurement(tmp_path):
    m = make_runs(TRUE_RIG, n_cycles=2)[0]
    z = m.z.copy()
    z[[3, 10, 11]] = np.nan  # video gaps
    m = jbr.Measurement(m.t, z, p_lower=m.p_lower, p_upper=m.p_upper, params=m.params,
                        name="run with gaps", metadata={"date": "2018-03-12", "fps": 1000})
    back = round_trip(m.to_xarray(), tmp_path / "m.nc")
    assert np.isnan(back["z"].values[[3, 10, 11]]).all()
    assert json.loads(back.attrs["metadata"]) == {"date": "2018-03-12", "fps": 1000}
    assert jbr.Params(**json.loads(back.attrs["params"])) == m.params


def test_measurement_z_only(tmp_path):
    m = make_runs(TRUE_RIG, n_cycles=2, pressures=False)[1]
    back = round_trip(m.to_xarray(), tmp_path / "z.nc")
    assert set(back.data_vars) == {"z"}


def _frames(n: int = 12) -> np.ndarray:
    """A white-wrapped vessel with a sand bed and a void, moving up and down."""
    out = []
    for k in range(n):
        f = np.full((160, 120), 15, np.uint8)
        dy = round(12 * np.sin(2 * np.pi * k / 7))
        y = 50 + dy
        f[y - 8: y + 48, 30: 30 + 40] = 240                # wrap (band 5, wall 3)
        f[y - 3: y + 43, 35: 35 + 30] = 15
        f[y + 40 - 10 - k % 3: y + 40, 38: 62] = 230      # bed of changing depth
        f[y + 32: y + 35, 45: 50] = 15                    # a void
        out.append(f)
    return np.stack(out)


@pytest.mark.parametrize("how", ["tracked", "fixed"])
def test_mixing_result(tmp_path, how):
    frames = _frames()
    kw = dict(vessel="auto") if how == "tracked" else dict(vessel=(30, 40, 40, 80))
    res = mixing.analyse(frames, fps=500.0, window=(0.004, 0.02), **kw)
    back = round_trip(res.to_xarray(), tmp_path / "mix.nc")
    np.testing.assert_array_equal(back["frame"].values, res.frame)
    np.testing.assert_array_equal(back["offset"].values, res.offset)
    np.testing.assert_array_equal(back["cv_vertical"].values, res.series.cv_vertical)
    assert back.attrs["average_cv_vertical"] == res.cv_vertical
    assert back.attrs["vessel"] == str(res.vessel)
    assert back.attrs["tracked"] == int(how == "tracked")
