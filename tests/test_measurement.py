"""jbr.Measurement and its files (CSV + JSON sidecar): validation, round trips."""

from __future__ import annotations

import dataclasses
import json
import math

import matplotlib.pyplot as plt
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jbr
from jbr.measure import Measurement, read_measurement, read_measurements

P_ATM = 101325.0
OP = dict(p_feed=jbr.psig(25), frequency=5.3, m_load=3.951)


def _run(n: int = 400, rate: float = 500.0, pressures: bool = True, **kw):
    t = np.arange(n) / rate
    w = 2 * np.pi * 5.3 * t
    z = 0.15 + 0.12 * np.sin(w)
    if not pressures:
        return Measurement(t, z, **{**OP, **kw})
    pl = P_ATM + 0.9e5 * (1 + np.sin(w))
    pu = P_ATM + 0.9e5 * (1 - np.sin(w))
    return Measurement(t, z, pl, pu, **{**OP, **kw})


@pytest.fixture
def arrays():
    t = np.arange(300) / 500.0
    z = 0.15 + 0.1 * np.sin(2 * np.pi * 5.3 * t)
    p = P_ATM + 1e5 * (1 + np.sin(2 * np.pi * 5.3 * t))
    return t, z, p


# ------------------------------------------------------------------ construction
def test_operating_point_from_fields_params_or_both():
    m = _run()
    assert m.params == jbr.Params(**OP)
    assert m.operating_point == {**OP, "duty": 0.5}
    base = jbr.Params(stroke=0.25, cf=0.7)
    m2 = Measurement(m.t, m.z, params=base)
    assert m2.params is base
    m3 = Measurement(m.t, m.z, params=base, frequency=4.0, duty=0.4)
    assert (m3.params.frequency, m3.params.duty, m3.params.stroke) == (4.0, 0.4, 0.25)


def test_arrays_are_readonly_copies_and_instance_frozen(arrays):
    t, z, p = arrays
    m = Measurement(t, z, p_lower=p, **OP)
    z[0] = 99.0
    assert m.z[0] != 99.0
    for a in (m.t, m.z, m.p_lower):
        assert a.dtype == np.float64
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.z = z  # type: ignore[misc]
    assert m.p_upper is None and m.channels == ("t", "z", "p_lower")
    with pytest.raises(TypeError):
        m.metadata["x"] = 1  # type: ignore[index]


def test_gaps_are_reported_not_warned(arrays):
    t, z, _ = arrays
    z = z.copy()
    z[[3, 4, 5, 40, 299]] = np.nan
    m = Measurement(t, z, **OP)
    assert m.gaps == ((3, 6), (40, 41), (299, 300))
    assert m.n_missing == 5
    assert m.valid.sum() == 295 and not m.valid[4]
    r = repr(m)
    assert "3 gap(s) in z, 5 sample(s) missing at t = 0.006..0.01 s" in r
    assert "no gaps" in repr(Measurement(t, arrays[1], **OP))


def test_repr_is_readable():
    r = repr(_run(name="run07"))
    assert r.startswith("Measurement('run07', 400 samples over 0.798 s at 500 Hz")
    for s in (
        "z 30..270 mm",
        "p_lower",
        "kPa abs",
        "p_feed=25 psig",
        "frequency=5.3 Hz",
        "m_load=3.951 kg",
        "duty=0.5",
    ):
        assert s in r


def test_properties():
    m = _run()
    assert len(m) == m.n == 400
    assert m.duration == pytest.approx(399 / 500)
    assert m.sample_rate == pytest.approx(500.0)


def test_nonuniform_times_are_fine():
    t = np.cumsum(np.full(200, 1e-3) * np.linspace(0.5, 1.5, 200))
    m = Measurement(t, np.full(200, 0.1), **OP)
    assert m.n == 200


def test_dataclasses_replace_revalidates(arrays):
    m = _run()
    m2 = dataclasses.replace(m, name="again")
    assert m2.name == "again" and m2.params == m.params
    with pytest.raises(ValueError, match="z: length 3"):
        dataclasses.replace(m, z=np.zeros(3))


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(p_feed=None), r"operating point: p_feed missing"),
        (
            dict(frequency=None, m_load=None),
            r"operating point: frequency, m_load missing",
        ),
        (
            dict(p_feed=25.0),
            r"p_feed=25.0 Pa \(gauge\) is implausibly low.*jbr.psig\(25\)",
        ),
        (dict(frequency=-2.0), r"frequency=-2.0: must be finite and in \(0, 100\]"),
        (dict(duty=1.5), r"duty=1.5: must be finite and in \(0, 1\)"),
    ],
    ids=[
        "no-p_feed",
        "no-frequency-m_load",
        "p_feed-in-psig",
        "bad-frequency",
        "bad-duty",
    ],
)
def test_operating_point_errors(arrays, kwargs, match):
    t, z, _ = arrays
    op = {**OP, **kwargs}
    op = {k: v for k, v in op.items() if v is not None}
    with pytest.raises(ValueError, match=match):
        Measurement(t, z, **op)


def test_params_must_be_params(arrays):
    t, z, _ = arrays
    with pytest.raises(
        ValueError, match=r"params=\{'p_feed': 1\}: must be a jbr.Params"
    ):
        Measurement(t, z, params={"p_feed": 1})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="unexpected keyword argument 'pfeed'"):
        Measurement(t, z, params=jbr.Params(), pfeed=1.0)  # type: ignore[call-arg]


def _t(n=300, rate=500.0):
    return np.arange(n) / rate


@pytest.mark.parametrize(
    "t, match",
    [
        (np.zeros((2, 3)), r"t: must be a 1-D array, got shape \(2, 3\)"),
        (["a", "b"], r"t: must be a 1-D array of real numbers"),
        ([0.0], r"t: needs at least 2 samples, got 1"),
        (np.r_[0.0, np.nan, _t()[2:]], r"t\[1\]=nan: times must be finite"),
        (
            np.r_[_t()[:10], _t()[9], _t()[11:]],
            r"t\[10\]=0.018: duplicate time \(same as t\[9\]\)",
        ),
        (
            np.r_[_t()[:10], 0.001, _t()[11:]],
            r"t\[10\]=0.001 < t\[9\]=0.018: .*non-monotonic",
        ),
        (
            _t() * 1000,
            r"median sampling rate 0.5 Hz is below twice the relay frequency "
            r"5.3 Hz.*ms",
        ),
    ],
    ids=["2d", "not-numeric", "too-short", "nan", "duplicate", "decreasing", "in-ms"],
)
def test_time_errors(t, match):
    z = np.full(np.shape(t)[-1] if np.ndim(t) else 1, 0.1)
    with pytest.raises(ValueError, match=match):
        Measurement(t, z if np.ndim(t) == 1 else np.zeros(3), **OP)


@pytest.mark.parametrize(
    "z, match",
    [
        (np.full(10, 0.1), r"z: length 10 does not match t \(length 300\)"),
        (
            np.r_[np.inf, np.full(299, 0.1)],
            r"z\[0\]=inf \(t=0 s\): must be finite or NaN",
        ),
        (np.r_[0.1, np.full(299, np.nan)], r"z: only 1 finite sample\(s\) of 300"),
        (
            np.linspace(0, 290, 300),
            r"z: spans 0..290 m .*more than 1.5 x the stroke 0.3048 m.*"
            r"Is z in mm\? Give metres",
        ),
        (
            np.linspace(1.2, 1.4, 300),
            r"z: values 1.2..1.4 m lie outside \[-0.1524, 0.4572\] m"
            r".*bottom stop",
        ),
    ],
    ids=["length", "inf", "all-nan", "in-mm", "offset"],
)
def test_z_errors(z, match):
    with pytest.raises(ValueError, match=match):
        Measurement(_t(), z, **OP)


def test_z_limit_follows_params_stroke():
    z = np.linspace(0, 0.5, 300)
    Measurement(_t(), z, params=jbr.Params(stroke=0.6, **OP))
    with pytest.raises(ValueError, match=r"more than 1.5 x the stroke 0.2 m"):
        Measurement(_t(), z, params=jbr.Params(stroke=0.2, **OP))
    with pytest.raises(ValueError, match=r"\|z\| <= 5 m"):
        Measurement(
            _t(), np.linspace(5.5, 5.6, 300), params=jbr.Params(stroke=5.0, **OP)
        )


@pytest.mark.parametrize("key", ["p_lower", "p_upper"])
@pytest.mark.parametrize(
    "p, match",
    [
        (np.full(7, 2e5), r"{key}: length 7 does not match t \(length 300\)"),
        (
            np.r_[2e5, np.nan, np.full(298, 2e5)],
            r"{key}\[1\]=nan \(t=0.002 s\): pressures must be "
            r"finite \(NaN is allowed only as a gap in z\)",
        ),
        (
            np.r_[2e5, -5e3, np.full(298, 2e5)],
            r"{key}\[1\]=-5000.0 Pa .*absolute pressure > 0 Pa"
            r".*gauge",
        ),
        (
            np.linspace(0, 1.7e5, 300) + 10.0,
            r"{key}\[0\]=10.0 Pa .*below 50000 Pa \(0.5 bar "
            r"absolute\).*gauge",
        ),
        (np.linspace(101.3, 274.0, 300), r"{key}\[0\]=101.3 Pa .* kPa/psi/bar"),
        (
            np.full(300, 2e6),
            r"{key}\[0\]=2000000.0 Pa .*exceeds the supply pressure p_atm \+ "
            r"p_feed = 273694 Pa by far \(allowed <= 921082 Pa = 3 x supply \+ 1 bar\)",
        ),
    ],
    ids=["length", "nan", "negative", "gauge", "kPa", "too-high"],
)
def test_pressure_errors(key, p, match):
    z = np.full(300, 0.1)
    with pytest.raises(ValueError, match=match.format(key=key)):
        Measurement(_t(), z, **{key: p}, **OP)


def test_subatmospheric_pressures_above_half_a_bar_are_fine():
    m = Measurement(_t(), np.full(300, 0.1), p_upper=np.full(300, 0.6e5), **OP)
    assert m.p_upper.min() == 0.6e5


def test_name_and_metadata_errors(arrays):
    t, z, _ = arrays
    with pytest.raises(ValueError, match=r"name=3: must be a str"):
        Measurement(t, z, name=3, **OP)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"metadata=\[1\]: must be a mapping"):
        Measurement(t, z, metadata=[1], **OP)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"metadata: must be JSON-serialisable"):
        Measurement(t, z, metadata={"when": object()}, **OP)


# ------------------------------------------------------------------ converters
def test_to_pandas_and_xarray():
    m = _run(name="r", metadata={"operator": "jc"})
    df = m.to_pandas()
    assert list(df.columns) == ["z", "p_lower", "p_upper"] and df.index.name == "t"
    np.testing.assert_array_equal(df["z"].to_numpy(), m.z)
    assert df.attrs["units"]["p_lower"] == "Pa (absolute)"
    assert df.attrs["params"]["p_feed"] == OP["p_feed"]
    assert df.attrs["metadata"] == {"operator": "jc"}
    ds = m.to_xarray()
    assert ds["z"].attrs["units"] == "m" and ds["t"].attrs["units"] == "s"
    np.testing.assert_array_equal(ds["p_upper"].values, m.p_upper)
    assert json.loads(ds.attrs["params"])["frequency"] == 5.3


def test_plot_with_and_without_pressures():
    fig = _run(name="r").plot()
    assert len(fig.axes) == 2
    assert (
        fig.axes[0].get_ylabel() == "z (mm)"
        and fig.axes[1].get_ylabel() == "pressure (psig)"
    )
    plt.close(fig)
    m = _run(pressures=False)
    fig = m.plot()
    assert len(fig.axes) == 1
    plt.close(fig)
    fig, ax = plt.subplots()
    with pytest.raises(
        ValueError, match=r"axes: need 2 axes for this measurement, got 1"
    ):
        _run().plot(axes=[ax])
    assert _run(pressures=False).plot(axes=ax) is fig
    plt.close(fig)


# ------------------------------------------------------------------ files
def test_csv_round_trip_is_exact(tmp_path):
    m = _run(
        name="ignored",
        metadata={"date": "2018-03-12", "video": "run01.avi"},
        params=jbr.Params(stroke=0.25, cf=0.75),
        duty=0.45,
    )
    z = np.array(m.z)
    z[[5, 6, 100]] = np.nan
    m = dataclasses.replace(m, z=z)
    path = m.to_csv(tmp_path / "run01")
    assert path == tmp_path / "run01.csv"
    side = json.loads((tmp_path / "run01.json").read_text())
    assert side["format"] == "jbr.measurement" and side["version"] == 1
    assert set(side["params"]) == {
        "p_feed",
        "frequency",
        "m_load",
        "duty",
        "stroke",
        "cf",
    }
    assert (tmp_path / "run01.csv").read_text().splitlines()[0] == "t,z,p_lower,p_upper"
    r = read_measurement(path)
    assert r.name == "run01" and r.params == m.params
    assert dict(r.metadata) == dict(m.metadata)
    for c in ("t", "z", "p_lower", "p_upper"):
        np.testing.assert_array_equal(getattr(r, c), getattr(m, c))
    assert r.gaps == ((5, 7), (100, 101))
    # the sidecar or the stem work as well
    assert read_measurement(tmp_path / "run01.json").name == "run01"
    assert read_measurement(str(tmp_path / "run01")).n == m.n


def test_csv_without_or_with_one_pressure(tmp_path):
    m = _run(pressures=False)
    m.to_csv(tmp_path / "a.csv")
    assert read_measurement(tmp_path / "a.csv").channels == ("t", "z")
    t = _t()
    m = Measurement(t, np.full(300, 0.1), p_upper=np.full(300, 2e5), **OP)
    m.to_csv(tmp_path / "b.csv")
    r = read_measurement(tmp_path / "b.csv")
    assert r.channels == ("t", "z", "p_upper") and r.p_lower is None


def test_hand_written_files_with_comments_and_columns_in_any_order(tmp_path):
    (tmp_path / "h.csv").write_text(
        "# recorded 2018-03-12\n"
        "z, t\n"
        "0.1, 0.0\n"
        "\n"
        ", 0.01\n"
        "0.11, 0.02\n"
        "nan, 0.03\n"
        "0.12, 0.04\n"
    )
    (tmp_path / "h.json").write_text(json.dumps({"params": OP}))
    m = read_measurement(tmp_path / "h.csv")
    np.testing.assert_array_equal(m.t, [0, 0.01, 0.02, 0.03, 0.04])
    assert (
        m.gaps == ((1, 2), (3, 4)) and m.params.duty == 0.5 and dict(m.metadata) == {}
    )


@settings(max_examples=25, deadline=None)
@given(
    dts=st.lists(st.floats(1e-4, 1e-2), min_size=2, max_size=40),
    zs=st.data(),
)
def test_round_trip_property(tmp_path_factory, dts, zs):
    n = len(dts)
    t = np.cumsum(dts)
    z = np.array(
        zs.draw(
            st.lists(
                st.one_of(st.floats(0.0, 0.3), st.just(math.nan)),
                min_size=n,
                max_size=n,
            )
        )
    )
    if np.isfinite(z).sum() < 2:
        z[:2] = [0.0, 0.3]
    p = np.array(zs.draw(st.lists(st.floats(0.6e5, 4e5), min_size=n, max_size=n)))
    m = Measurement(t, z, p, **OP)
    d = tmp_path_factory.mktemp("rt")
    r = read_measurement(m.to_csv(d / "x.csv"))
    np.testing.assert_array_equal(r.t, m.t)
    np.testing.assert_array_equal(r.z, m.z)
    np.testing.assert_array_equal(r.p_lower, m.p_lower)
    assert r.gaps == m.gaps


def test_read_measurements_folder_glob_and_list_sorted_by_name(tmp_path):
    for name in ("run10", "run02", "run01"):
        _run(pressures=False, name=name).to_csv(tmp_path / f"{name}.csv")
    (tmp_path / "notes.txt").write_text("not data")
    names = [m.name for m in read_measurements(tmp_path)]
    assert names == ["run01", "run02", "run10"]
    assert [m.name for m in read_measurements(str(tmp_path / "run0*.csv"))] == [
        "run01",
        "run02",
    ]
    assert [m.name for m in read_measurements(str(tmp_path / "*"))] == names
    lst = [tmp_path / "run10.csv", tmp_path / "run01.csv"]
    assert [m.name for m in read_measurements(lst)] == ["run01", "run10"]
    assert [m.name for m in read_measurements(tmp_path / "run02.csv")] == ["run02"]
    sub = tmp_path / "deep" / "er"
    sub.mkdir(parents=True)
    _run(pressures=False).to_csv(sub / "run00.csv")
    assert next(m.name for m in read_measurements(str(tmp_path / "**" / "*.csv"))) == "run00"


# ------------------------------------------------------------------ file errors
def _write(tmp_path, csv_text=None, side=None, name="r"):
    if csv_text is None:
        csv_text = "t,z\n" + "".join(f"{i / 500},{0.1}\n" for i in range(50))
    (tmp_path / f"{name}.csv").write_text(csv_text)
    if side is not None:
        (tmp_path / f"{name}.json").write_text(
            side if isinstance(side, str) else json.dumps(side)
        )
    return tmp_path / f"{name}.csv"


GOOD = {"params": OP}


@pytest.mark.parametrize(
    "side, match",
    [
        (
            None,
            r"r.csv: missing JSON sidecar r.json with the operating point; "
            r"write one like",
        ),
        ("{not json", r"r.json: not valid JSON"),
        ("[1, 2]", r"r.json: must hold a JSON object like .*got list"),
        (
            {**GOOD, "p_feed": 1.0},
            r"r.json: unknown key\(s\) \['p_feed'\]; allowed: format, "
            r"version, params, metadata",
        ),
        (
            {**GOOD, "format": "other"},
            r"r.json: format='other'; allowed: 'jbr.measurement'",
        ),
        ({**GOOD, "version": 2}, r"r.json: version=2; this jbr reads version 1"),
        ({"metadata": {}}, r"r.json: missing \"params\" \(the operating point\)"),
        ({"params": [1]}, r"r.json: params=\[1\] must be a JSON object"),
        (
            {"params": {**OP, "freq": 5}},
            r"r.json: unknown Params field\(s\) \['freq'\] in "
            r"\"params\"; known fields: p_feed, frequency",
        ),
        (
            {"params": {"p_feed": 1e5, "frequency": 5}},
            r"r.json: \"params\" lacks m_load",
        ),
        (
            {"params": {**OP, "frequency": 0}},
            r"r.json: frequency=0: must be finite and in "
            r"\(0, 100\] Hz",
        ),
        ({"params": {**OP, "flow_law": "x"}}, r"r.json: flow_law='x': must be one of"),
        ({**GOOD, "metadata": [1]}, r"r.json: metadata=\[1\] must be a JSON object"),
    ],
    ids=[
        "missing",
        "bad-json",
        "not-object",
        "unknown-key",
        "format",
        "version",
        "no-params",
        "params-not-object",
        "unknown-field",
        "missing-field",
        "bad-value",
        "bad-choice",
        "metadata-not-object",
    ],
)
def test_sidecar_errors(tmp_path, side, match):
    path = _write(tmp_path, side=side)
    with pytest.raises((ValueError, FileNotFoundError), match=match):
        read_measurement(path)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", r"r.csv: empty file; expected a header t,z,p_lower,p_upper"),
        ("# only a comment\n", r"r.csv: empty file"),
        (
            "t,z,v_lower\n0,0.1,1.2\n",
            r"r.csv: unknown column\(s\) \['v_lower'\]; allowed: t, z, "
            r"p_lower, p_upper.*apply_calibration",
        ),
        ("t,z,z\n0,0.1,0.1\n", r"r.csv: duplicate column\(s\) \['z'\]"),
        (
            "t,p_lower\n0,2e5\n",
            r"r.csv: missing column\(s\) \['z'\]; required: t \(s\), z \(m\)",
        ),
        ("t,z\n", r"r.csv: no data rows after the header"),
        ("t,z\n0,0.1\n0.002,0.1,7\n", r"r.csv, line 3: 3 value\(s\) for 2 column\(s\)"),
        ("# c\nt,z\n0,0.1\n0.002,abc\n", r"r.csv, line 4: z='abc' is not a number"),
        ("t,z\n0,0.1\n,0.1\n", r"r.csv, line 3: empty/NaN t=''; only z may have gaps"),
        (
            "t,z,p_lower\n0,0.1,2e5\n0.002,0.1,nan\n",
            r"r.csv, line 3: empty/NaN p_lower='nan'",
        ),
        (
            "t,z\n0,0.1\n0.002,0.1\n0.001,0.1\n",
            r"r.csv: t\[2\]=0.001 < t\[1\]=0.002: times must "
            r"be strictly increasing",
        ),
        ("t,z\n0,100\n0.002,250\n", r"r.csv: z: spans 100..250 m .*Is z in mm\?"),
    ],
    ids=[
        "empty",
        "comment-only",
        "unknown-column",
        "duplicate-column",
        "missing-column",
        "no-rows",
        "ragged",
        "not-a-number",
        "empty-t",
        "nan-pressure",
        "non-monotonic",
        "z-in-mm",
    ],
)
def test_csv_errors(tmp_path, text, match):
    path = _write(tmp_path, csv_text=text, side=GOOD)
    with pytest.raises(ValueError, match=match):
        read_measurement(path)


def test_path_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope.csv: no such measurement file"):
        read_measurement(tmp_path / "nope.csv")
    with pytest.raises(
        ValueError, match=r"a measurement is a .csv file .*got suffix '.txt'"
    ):
        read_measurement(tmp_path / "run.txt")
    with pytest.raises(ValueError, match=r"got suffix '.dat'"):
        _run().to_csv(tmp_path / "run.dat")
    with pytest.raises(FileNotFoundError, match=r"no measurement .csv files match"):
        read_measurements(str(tmp_path / "*.csv"))
    with pytest.raises(FileNotFoundError, match=r"no measurement .csv files match"):
        read_measurements(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"the list of files is empty"):
        read_measurements([])
    _write(tmp_path, side=GOOD, name="ok")
    _write(tmp_path, side=None, name="orphan")
    with pytest.raises(FileNotFoundError, match=r"orphan.csv: missing JSON sidecar"):
        read_measurements(tmp_path)


# ------------------------------------------------------------------ the engine
@pytest.mark.parametrize(
    "psig, frequency, m_load",
    [(25, 5.3, 3.951), (60, 3.0, 20.0), (100, 5.3, 10.0), (5, 1.0, 0.5)],
    ids=["thesis", "heavy-load-spike", "high-feed", "low-feed"],
)
def test_engine_trajectories_pass_the_plausibility_checks(psig, frequency, m_load):
    """Simulated runs (pressure spikes of a landing load included) are plausible."""
    p = jbr.Params(p_feed=jbr.psig(psig), frequency=frequency, m_load=m_load)
    tr = jbr.simulate(p, n_cycles=3)
    m = Measurement(tr.t, tr.z, tr.p_lower, tr.p_upper, params=p)
    assert m.n == tr.t.size and not m.gaps
