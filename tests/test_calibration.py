"""Transducer calibration: the linear fit, its uncertainty, refusals, DAQ conversion."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

import jbr
from jbr.measure import (
    Measurement,
    TransducerCalibration,
    apply_calibration,
    fit_transducer,
)

PSI = 6894.757293168361
P_ATM = 101325.0
NOM_SLOPE = 100 * PSI / 4.5  # Pa/V of the thesis sensor
NOM_OFFSET = -0.5 * NOM_SLOPE


def _points(
    n=8,
    slope=NOM_SLOPE * 1.02,
    offset=NOM_OFFSET + 2e3,
    noise=0.0005,
    seed=0,
    psig=(0, 60),
):
    """Reference pressures (Pa abs) and the volts a sensor of that line gives."""
    rng = np.random.default_rng(seed)
    p = P_ATM + np.linspace(*psig, n) * PSI
    v = (p - offset) / slope + rng.normal(0, noise, n)
    return v, p


# ------------------------------------------------------------------ fitting
def test_nominal_sensor_is_recovered_exactly():
    p = np.array([0, 25, 50, 75, 100]) * PSI
    v = 0.5 + 4.5 * p / (100 * PSI)
    cal = fit_transducer(v, p, name="nominal")
    assert cal.slope == pytest.approx(NOM_SLOPE, rel=1e-12)
    assert cal.offset == pytest.approx(NOM_OFFSET, rel=1e-12)
    assert cal.residual_rms == pytest.approx(0, abs=1e-6)
    # exact points: the scatter is floored at the gauge's quantisation
    assert cal.sigma == pytest.approx(0.1 * PSI / math.sqrt(12))
    assert cal.volt_range == (0.5, 5.0) and cal.n_points == 5
    assert cal.apply(2.75) == pytest.approx(50 * PSI)


def test_matches_scipy_linregress():
    v, p = _points(noise=0.004, seed=3)  # ~ 600 Pa: above the floor r/sqrt(12) = 400 Pa
    cal = fit_transducer(v, p, resolution=0.2 * PSI)
    ref = stats.linregress(v, p)
    assert cal.slope == pytest.approx(ref.slope, rel=1e-10)
    assert cal.offset == pytest.approx(ref.intercept, rel=1e-9)
    assert cal.slope_se == pytest.approx(ref.stderr, rel=1e-9)
    assert cal.offset_se == pytest.approx(ref.intercept_stderr, rel=1e-9)
    resid = p - (ref.slope * v + ref.intercept)
    assert cal.residual_rms == pytest.approx(np.sqrt(np.mean(resid**2)), rel=1e-9)
    assert cal.max_residual == pytest.approx(np.abs(resid).max(), rel=1e-9)


def test_standard_errors_are_honest_over_seeds():
    """z-scores of slope, offset and of a converted pressure are ~ t(n-2) distributed.

    The scatter (0.6 gauge divisions) sits well above the floor r / sqrt(12) and below
    the refusal at one division, so neither kicks in.
    """
    slope, offset = NOM_SLOPE * 0.99, NOM_OFFSET - 1e3
    res = 0.2 * PSI
    noise = 0.6 * res / slope  # V
    zs, zo, zp = [], [], []
    for seed in range(400):
        v, p = _points(n=12, slope=slope, offset=offset, noise=noise, seed=seed)
        cal = fit_transducer(v, p, resolution=res)
        zs.append((cal.slope - slope) / cal.slope_se)
        zo.append((cal.offset - offset) / cal.offset_se)
        zp.append(
            (cal.apply(2.0, check=False) - (slope * 2.0 + offset))
            / cal.line_uncertainty(2.0)
        )
    q = stats.t.ppf(0.95, 10)  # 90 % two-sided interval of t(10)
    for z in (zs, zo, zp):
        cover = np.mean(np.abs(z) < q)
        assert 0.85 < cover < 0.95, cover


def test_uncertainty_of_a_converted_pressure():
    v, p = _points(noise=0.002, seed=1)
    cal = fit_transducer(v, p, resolution=0.5 * PSI)
    vv = np.linspace(*cal.volt_range, 7)
    u_line = cal.line_uncertainty(vv)
    # independent route: propagate the covariance matrix by hand
    cov = np.array(
        [
            [cal.offset_se**2, cal.cov_offset_slope],
            [cal.cov_offset_slope, cal.slope_se**2],
        ]
    )
    jac = np.column_stack([np.ones_like(vv), vv])
    np.testing.assert_allclose(u_line, np.sqrt(np.einsum("ij,jk,ik->i", jac, cov, jac)))
    # smallest at the mean of the calibration volts
    assert cal.line_uncertainty(v.mean()) <= u_line.min() + 1e-9
    np.testing.assert_allclose(cal.uncertainty(vv), np.hypot(u_line, cal.sigma))
    assert isinstance(cal.uncertainty(2.0), float)


def test_apply_shapes_margin_and_check():
    v, p = _points()
    cal = fit_transducer(v, p)
    np.testing.assert_allclose(cal.apply(v), cal.slope * v + cal.offset)
    assert cal.apply(np.ones((2, 3)) * 2).shape == (2, 3)
    lo, hi = cal.volt_range
    span = hi - lo
    assert cal.allowed_volts() == pytest.approx((lo - 0.1 * span, hi + 0.1 * span))
    cal.apply(lo - 0.09 * span)
    with pytest.raises(
        ValueError,
        match=r"volts\[1\]=.* V: outside the calibrated span "
        r".* widened by the margin to .*1 reading\(s\) out",
    ):
        cal.apply([lo, lo - 0.11 * span])
    cal.apply(hi + 0.5, margin=0.6)
    assert cal.apply(0.3, check=False) == pytest.approx(cal.slope * 0.3 + cal.offset)
    with pytest.raises(ValueError, match=r"volts\[0\]=nan: must be finite"):
        cal.apply([math.nan], check=False)
    with pytest.raises(ValueError, match=r"margin=-1: must be finite and >= 0 V"):
        cal.apply(2.0, margin=-1)


def test_saturation_curvature_smaller_than_a_gauge_division_is_accepted():
    v, p = _points(n=20, noise=0.0)
    v = v + 0.002 * (v - v.mean()) ** 2  # significant but ~ 560 Pa of sagitta
    cal = fit_transducer(v, p)
    assert cal.curvature_p < 0.001
    assert abs(cal.curvature) * (np.ptp(v)) ** 2 / 4 < cal.resolution


def test_three_points_skip_the_curvature_test():
    v, p = _points(n=3)
    cal = fit_transducer(v, p)
    assert math.isnan(cal.curvature) and math.isnan(cal.curvature_p)


def test_repr_and_dict_round_trip():
    cal = fit_transducer(*_points(), name="lower")
    r = repr(cal)
    for s in (
        "TransducerCalibration('lower': p = ",
        "Pa/V * V - ",
        "8 points over",
        "kPa abs",
        "residual RMS",
        "psi",
    ):
        assert s in r
    d = json.loads(json.dumps(cal.to_dict()))
    assert TransducerCalibration.from_dict(d) == cal


# ------------------------------------------------------------------ refusals
def _ok():
    return _points()


@pytest.mark.parametrize(
    "args, kwargs, match",
    [
        (
            (_ok()[0][:2], _ok()[1][:2]),
            {},
            r"volts: 2 calibration point\(s\); need at least 3",
        ),
        (
            (_ok()[0], _ok()[1][:5]),
            {},
            r"reference_pressures: length 5 does not match volts "
            r"\(length 8\)",
        ),
        (
            (_ok()[0].reshape(2, 4), _ok()[1]),
            {},
            r"volts: must be a 1-D array, got shape \(2, 4\)",
        ),
        (
            (["x", "y", "z"], [1, 2, 3]),
            {},
            r"volts: must be a 1-D array of real numbers",
        ),
        (
            (np.r_[_ok()[0][:7], np.nan], _ok()[1]),
            {},
            r"volts\[7\]=nan: must be finite",
        ),
        (
            (_ok()[0], np.r_[_ok()[1][:7], np.inf]),
            {},
            r"reference_pressures\[7\]=inf: must be "
            r"finite",
        ),
        (
            (np.full(8, 2.0), _ok()[1]),
            {},
            r"volts: span 0 V over 8 points \(from 2 V\): the volts "
            r"are \(nearly\) constant",
        ),
        (
            (np.r_[_ok()[0][:7], 5.4], _ok()[1]),
            {},
            r"volts\[7\]=5.4 V: outside the sensor's "
            r"0.5-5 V span by more than the margin 0.25 V",
        ),
        (
            (np.r_[0.1, _ok()[0][1:]], _ok()[1]),
            {},
            r"volts\[0\]=0.1 V: outside the sensor's",
        ),
        (
            (_ok()[0], np.r_[-2e4, _ok()[1][1:]]),
            {},
            r"reference_pressures\[0\]=-20000.0 Pa: "
            r"outside the sensor's range 0..689476 Pa "
            r"absolute \(0-100 psia\). A gauge pressure",
        ),
        (
            (_ok()[0], np.r_[_ok()[1][:7], 7e5]),
            {},
            r"reference_pressures\[7\]=700000.0 Pa: outside",
        ),
        (
            (_ok()[0], np.full(8, 2e5)),
            {},
            r"reference_pressures: all 8 points are 200000.0 Pa",
        ),
        (_ok(), dict(resolution=0), r"resolution=0: must be finite and > 0"),
        (_ok(), dict(resolution="fine"), r"resolution='fine': must be a real number"),
        (_ok(), dict(alpha=1.5), r"alpha=1.5: must be in \(0, 1\)"),
        (
            _ok(),
            dict(sensor_volts=(5.0, 0.5)),
            r"sensor_volts=\(5.0, 0.5\), .*increasing pairs",
        ),
    ],
    ids=[
        "two-points",
        "lengths",
        "2d",
        "not-numeric",
        "nan-volts",
        "inf-pressure",
        "constant-volts",
        "volts-high",
        "volts-low",
        "negative-pressure",
        "above-100-psia",
        "constant-pressure",
        "resolution-0",
        "resolution-str",
        "alpha",
        "sensor-span",
    ],
)
def test_out_of_range_sets_are_refused(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        fit_transducer(*args, **kwargs)


def test_gauge_reference_pressures_are_refused():
    v, p = _points()
    with pytest.raises(
        ValueError,
        match=r"offset=.*the line gives -\d+(\.\d+)? Pa at 0.5 V where "
        r"the sensor reads 0 Pa absolute.*gauge",
    ):
        fit_transducer(v, p - P_ATM)
    # the same numbers, accepted when the check is off (another sensor)
    fit_transducer(v, p - P_ATM, check_nominal=False)


@pytest.mark.parametrize(
    "scale, unit", [(1 / PSI, "psi"), (1e-3, "kPa"), (1e-5, "bar")]
)
def test_pressures_in_a_wrong_unit_are_refused(scale, unit):
    v, p = _points()
    with pytest.raises(
        ValueError,
        match=r"slope=.* Pa/V: the nominal sensor gives 153217 Pa/V"
        r".*allowed within 10%.*psi, kPa or bar",
    ):
        fit_transducer(v, p * scale)


def test_another_sensor_through_its_nominal_span():
    v = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    p = (v - 1.0) / 4.0 * 5e5  # 1-5 V over 0-5 bar abs
    with pytest.raises(
        ValueError, match=r"slope=125000 Pa/V: the nominal sensor gives"
    ):
        fit_transducer(v, p)
    cal = fit_transducer(v, p, sensor_volts=(1.0, 5.0), sensor_pressures=(0.0, 5e5))
    assert cal.slope == pytest.approx(1.25e5)


def test_a_curved_set_is_refused_by_the_quadratic_test():
    v, p = _points(n=10, noise=0.0002)
    v = v + 0.004 * (v - v.mean()) ** 2  # a few mV of bow: residuals within a division
    with pytest.raises(
        ValueError,
        match=r"curvature .* Pa/V\^2 is significant \(p = .* < "
        r"alpha = 0.001\) and its sagitta .* Pa over .* V "
        r"exceeds the gauge resolution 689.5 Pa",
    ):
        fit_transducer(v, p)


def test_a_saturating_sensor_is_refused():
    p = P_ATM + np.linspace(0, 99, 9) * PSI
    p = np.minimum(p, 100 * PSI)
    v = np.minimum(0.5 + 4.5 * p / (100 * PSI), 4.6)  # clips at 4.6 V
    with pytest.raises(ValueError, match=r"not a linear set"):
        fit_transducer(v, p)


def test_scatter_far_above_the_gauge_resolution_is_refused():
    v, p = _points(noise=0.02, seed=2)  # ~ 3 kPa of scatter
    with pytest.raises(
        ValueError,
        match=r"residual RMS .* Pa exceeds the reference-gauge "
        r"resolution 689.5 Pa.*Worst point",
    ):
        fit_transducer(v, p)
    # a coarse dial gauge: the same set is acceptable
    cal = fit_transducer(v, p, resolution=1.0 * PSI)
    assert cal.residual_rms < 1.0 * PSI


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(slope=-1.0), r"slope=-1.0: must be > 0 Pa/V"),
        (dict(offset=math.nan), r"offset=nan: must be a finite real number"),
        (
            dict(volt_range=(3.0, 1.0)),
            r"volt_range=\(3.0, 1.0\): must be \(low, high\)",
        ),
    ],
    ids=["slope", "offset", "volt-range"],
)
def test_calibration_fields_are_checked(change, match):
    d = fit_transducer(*_points()).to_dict()
    d.update(change)
    with pytest.raises(ValueError, match=match):
        TransducerCalibration.from_dict(d)


def test_from_dict_errors():
    d = fit_transducer(*_points()).to_dict()
    with pytest.raises(
        ValueError, match=r"unknown TransducerCalibration field\(s\) \['gain'\]"
    ):
        TransducerCalibration.from_dict({**d, "gain": 1})
    del d["slope"]
    with pytest.raises(ValueError, match=r"TransducerCalibration: .*slope"):
        TransducerCalibration.from_dict(d)


# ------------------------------------------------------------------ DAQ files
@pytest.fixture
def cals():
    lo = fit_transducer(*_points(seed=1), name="lower")
    up = fit_transducer(*_points(seed=2, slope=NOM_SLOPE * 0.98), name="upper")
    return {"v_lower": lo, "v_upper": up}


def _daq(tmp_path, cals, n=500, extra=""):
    t = np.arange(n) / 1000.0
    w = 2 * np.pi * 5.3 * t
    p_lo = P_ATM + 0.8e5 * (1 + np.sin(w))
    p_up = P_ATM + 0.8e5 * (1 - np.sin(w))
    v_lo = (p_lo - cals["v_lower"].offset) / cals["v_lower"].slope
    v_up = (p_up - cals["v_upper"].offset) / cals["v_upper"].slope
    df = pd.DataFrame({"t": t, "v_lower": v_lo, "v_upper": v_up, "relay": (w % 6) < 3})
    path = tmp_path / "daq.csv"
    path.write_text("# DAQ export\n" + extra + df.to_csv(index=False))
    return path, p_lo, p_up


def test_apply_calibration_to_a_daq_csv(tmp_path, cals):
    path, p_lo, p_up = _daq(tmp_path, cals)
    df = apply_calibration(path, cals, out=tmp_path / "p.csv")
    assert list(df.columns) == ["t", "p_lower", "p_upper", "relay"]
    np.testing.assert_allclose(df["p_lower"], p_lo, rtol=1e-12)
    np.testing.assert_allclose(df["p_upper"], p_up, rtol=1e-12)
    back = pd.read_csv(tmp_path / "p.csv")
    np.testing.assert_allclose(back["p_upper"], p_up, rtol=1e-12)
    # and on into a Measurement
    m = Measurement(
        df["t"],
        np.full(len(df), 0.1),
        df["p_lower"],
        df["p_upper"],
        p_feed=jbr.psig(25),
        frequency=5.3,
        m_load=3.951,
    )
    assert m.channels == ("t", "z", "p_lower", "p_upper")


def test_apply_calibration_dataframe_and_rename(tmp_path, cals):
    path, p_lo, _ = _daq(tmp_path, cals)
    raw = pd.read_csv(path, comment="#")
    df = apply_calibration(raw, {"v_lower": cals["v_lower"]}, rename={"v_lower": "p_l"})
    assert list(df.columns) == ["t", "p_l", "v_upper", "relay"]
    np.testing.assert_allclose(df["p_l"], p_lo, rtol=1e-12)
    assert raw["v_lower"].max() < 10  # the input frame is untouched
    other = {"ch0": cals["v_lower"]}
    assert "p_ch0" in apply_calibration(raw.rename(columns={"v_lower": "ch0"}), other)


def test_apply_calibration_errors(tmp_path, cals):
    path, _, _ = _daq(tmp_path, cals)
    with pytest.raises(FileNotFoundError, match=r"nope.csv: no such DAQ file"):
        apply_calibration(tmp_path / "nope.csv", cals)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(ValueError, match=r"empty.csv: not a readable CSV"):
        apply_calibration(tmp_path / "empty.csv", cals)
    with pytest.raises(
        ValueError, match=r"calibrations=\{\}: must be a non-empty mapping"
    ):
        apply_calibration(path, {})
    with pytest.raises(
        ValueError,
        match=r"daq.csv: missing time column 'time'; columns: "
        r"\['t', 'v_lower', 'v_upper', 'relay'\]",
    ):
        apply_calibration(path, cals, time_column="time")
    with pytest.raises(ValueError, match=r"daq.csv: missing voltage column 'v_mid'"):
        apply_calibration(path, {"v_mid": cals["v_lower"]})
    with pytest.raises(
        ValueError,
        match=r"calibrations\['v_lower'\]=1.0: must be a "
        r"TransducerCalibration",
    ):
        apply_calibration(path, {"v_lower": 1.0})  # type: ignore[dict-item]
    with pytest.raises(
        ValueError, match=r"rename: key\(s\) \['v_mid'\] are not calibrated"
    ):
        apply_calibration(path, cals, rename={"v_mid": "p"})
    with pytest.raises(ValueError, match=r"output column\(s\) \['relay'\] clash"):
        apply_calibration(path, cals, rename={"v_lower": "relay"})
    with pytest.raises(ValueError, match=r"output column\(s\) \['p'\] clash"):
        apply_calibration(path, cals, rename={"v_lower": "p", "v_upper": "p"})


def test_apply_calibration_bad_voltages(tmp_path, cals):
    path, _, _ = _daq(tmp_path, cals, n=20)
    lines = path.read_text().splitlines()
    row = lines[5].split(",")
    lines[5] = ",".join([row[0], "oops", *row[2:]])
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        ValueError,
        match=r"daq.csv: v_lower row 3 \(data line 5\) = 'oops': "
        r"voltages must be finite numbers",
    ):
        apply_calibration(path, cals)
    path, _, _ = _daq(tmp_path, cals, n=20)
    raw = pd.read_csv(path, comment="#")
    raw.loc[7, "v_upper"] = 4.9
    with pytest.raises(
        ValueError,
        match=r"daq: column 'v_upper', row 7 \(t=0.007\): upper: "
        r"volts\[7\]=4.9 V: outside the calibrated span",
    ):
        apply_calibration(raw, cals)
    apply_calibration(raw, cals, margin=2.0)
