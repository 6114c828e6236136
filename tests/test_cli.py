"""The jbr command line."""

import json
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import jbr
from jbr.cli import main, parse_set
from synthetic import TRUE_RIG, make_runs


def test_simulate_prints_metrics_and_writes_files(tmp_path, capsys):
    csv, png = tmp_path / "run.csv", tmp_path / "run.png"
    rc = main(["simulate", "--p-feed", "30", "--frequency", "6", "--load", "3",
               "--set", "coulomb_force=5", "--cycles", "6", "--csv", str(csv), "--plot", str(png)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "p_feed=30 psig" in out and "a_mix" in out and "coulomb_friction" in out
    df = pd.read_csv(csv)
    assert {"t", "z", "p_lower", "p_upper"} <= set(df.columns)
    assert png.stat().st_size > 1000
    # the values are those of the Python API at the same point (CSV keeps 17 digits)
    p = jbr.Params(p_feed=jbr.psig(30), frequency=6.0, m_load=3.0, coulomb_force=5.0)
    tr = jbr.simulate(p, n_cycles=6)
    ref = tr.to_pandas().reset_index()
    assert list(df.columns) == list(ref.columns)
    np.testing.assert_allclose(df.to_numpy(), ref.to_numpy(), rtol=1e-15, atol=0)
    m = jbr.metrics(tr, n_measure=5)
    printed = dict(re.findall(r"(a_up|a_down|a_mix) += +(-?[\d.]+) m/s\^2", out))
    assert printed == {k: f"{getattr(m, k):.2f}" for k in ("a_up", "a_down", "a_mix")}
    assert f"amplitude = {m.amplitude * 1e3:8.2f} mm" in out


@pytest.mark.parametrize(("argv", "msg"), [
    (["simulate", "--set", "cff=1"], "unknown Params field 'cff'"),
    (["simulate", "--set", "cf"], "expected field=value"),
    (["simulate", "--set", "cf=abc"], "cf='abc': not a number"),
    (["simulate", "--frequency", "-2"], "frequency=-2.0: must be finite"),
    (["simulate", "--set", "tube_delay=maybe"], "must be true or false"),
], ids=["unknown", "no-equals", "nan-text", "bad-frequency", "bad-bool"])
def test_bad_input_exit_2_with_message(argv, msg, capsys):
    assert main(argv) == 2
    assert msg in capsys.readouterr().err


def test_parse_set_types():
    got = parse_set(["n_rods=1", "tube_delay=yes", "flow_law=iso6358", "cf=0.7"])
    assert got == {"n_rods": 1, "tube_delay": True, "flow_law": "iso6358", "cf": 0.7}


def test_entry_point_help():
    out = subprocess.run([sys.executable, "-m", "jbr.cli", "simulate", "--help"],
                         capture_output=True, text=True, check=True).stdout
    assert "--p-feed" in out and "--set" in out


# ----------------------------------------------------------------- fit and diagnose
@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """Three short synthetic runs as CSV + JSON sidecar, and one CSV without sidecar."""
    d = tmp_path_factory.mktemp("data")
    for m in make_runs(TRUE_RIG, n_cycles=2)[:3]:
        m.to_csv(d / f"{m.name}.csv")
    (d / "orphan.csv").write_text((d / "run0.csv").read_text())
    return d


def _err(argv, capsys):
    rc = main(argv)
    return rc, capsys.readouterr().err


@pytest.mark.parametrize(("extra", "msg"), [
    (["--lag", "2us"], "--lag '2us': unknown unit 'us'; allowed: a time in s or ms"),
    (["--lag", "fast"], "--lag 'fast': unknown unit 'fast'; allowed: a time in s or ms"),
    (["--lag", "1.2.3ms"], "--lag '1.2.3ms': not a time; allowed: a time in s or ms"),
    (["--lag", "infms"], "--lag 'infms': unknown unit 'infms'"),
    (["--lag=-2ms"], "--lag '-2ms': Observation.lag=-0.002: must be in [0, 0.1] s"),
    (["--lag", "0.5"], "--lag '0.5': Observation.lag=0.5: must be in [0, 0.1] s"),
], ids=["unit", "word", "number", "inf", "negative", "too-long"])
@pytest.mark.parametrize("cmd", ["fit", "diagnose"])
def test_bad_lag(cmd, extra, msg, data_dir, capsys):
    rc, err = _err([cmd, str(data_dir / "run*.csv"), "--no-progress", *extra], capsys)
    assert rc == 2 and f"jbr {cmd}: error: {msg}" in err, err


@pytest.mark.parametrize("cmd", ["fit", "diagnose"])
def test_missing_files(cmd, data_dir, capsys):
    rc, err = _err([cmd, str(data_dir / "orphan.csv"), str(data_dir / "run1.csv"),
                    str(data_dir / "run2.csv"), "--no-progress"], capsys)
    assert rc == 2 and "orphan.csv: missing JSON sidecar orphan.json" in err, err
    assert '"params": {"p_feed"' in err  # and how to write one
    rc, err = _err([cmd, str(data_dir / "run9.csv"), "--no-progress"], capsys)
    assert rc == 2 and "run9.csv: no such measurement file" in err, err
    rc, err = _err([cmd, str(data_dir / "nope*.csv"), "--no-progress"], capsys)
    assert rc == 2 and "no files match" in err and "nope*.csv" in err, err


@pytest.mark.parametrize(("spec", "msg"), [
    ("leaks", "--candidates 'leaks': unknown effect 'leaks'; allowed: comma-separated ids "
              "from cross_leakage, rod_leakage, valve_dead_time"),
    ("coulomb_friction,Coulomb", "--candidates 'coulomb_friction,Coulomb': unknown effect "
                                 "'Coulomb'"),
    (",", "--candidates ',': no effect ids; allowed"),
], ids=["unknown", "one-of-two", "empty"])
def test_diagnose_unknown_effect(spec, msg, data_dir, capsys):
    rc, err = _err(["diagnose", str(data_dir / "run*.csv"), "--candidates", spec,
                    "--no-progress"], capsys)
    assert rc == 2 and msg in err, err


@pytest.mark.parametrize(("argv", "msg"), [
    (["fit", "--starts", "0"], "argument --starts: '0': allowed: a whole number >= 1"),
    (["fit", "--threads", "0"], "argument --threads: '0': allowed: a whole number >= 1"),
    (["fit", "--threads", "two"], "argument --threads: 'two': allowed: a whole number >= 1"),
    (["diagnose", "--max-effects", "0"], "argument --max-effects: '0': allowed: a whole"),
    (["diagnose", "--threads", "1.5"], "argument --threads: '1.5': allowed: a whole number"),
], ids=["starts", "threads", "threads-word", "max-effects", "threads-fraction"])
def test_bad_counts(argv, msg, data_dir, capsys):
    with pytest.raises(SystemExit) as exc:
        main([argv[0], str(data_dir / "run*.csv"), *argv[1:]])
    assert exc.value.code == 2
    assert msg in capsys.readouterr().err


@pytest.mark.parametrize(("extra", "msg"), [
    (["--free", "cf,bogus"], "free parameter 'bogus' is neither a Params field"),
    (["--free", ","], "--free ',': no names; allowed: comma-separated Params fields"),
    (["--set", "cff=1"], "--set 'cff=1': unknown Params field 'cff'"),
    (["--set", "cf=-1"], "cf=-1.0: must be finite and in (0, 2]"),
], ids=["unknown-free", "no-free", "unknown-set", "bad-set"])
def test_fit_bad_input(extra, msg, data_dir, capsys):
    rc, err = _err(["fit", str(data_dir / "run*.csv"), "--no-progress", *extra], capsys)
    assert rc == 2 and msg in err, err


def test_fit_writes_what_the_api_finds(data_dir, tmp_path, capsys):
    out = tmp_path / "fit"
    rc = main(["fit", str(data_dir / "run*.csv"), "--free", "cf,lv", "--lag", "2ms",
               "--starts", "1", "--threads", "1", "--out", str(out), "--no-progress"])
    assert rc == 0
    assert "jbr fit: 3 runs, free cf, lv, transducer lag 2 ms" in capsys.readouterr().out
    runs = jbr.read_measurements(str(data_dir / "run*.csv"))
    res = jbr.fit(runs, free=("cf", "lv"), observation=jbr.Observation(lag=2e-3),
                  n_starts=1, threads=1, progress=False)
    got = json.loads((out / "fit_params.json").read_text())
    assert got["values"] == pytest.approx(res.values, rel=1e-12)
    assert got["stderr"] == pytest.approx(res.stderr, rel=1e-9)
    assert jbr.Params.from_dict(got["params"]) == res.params
    assert got["observation"] == res.observation.to_dict()
    assert [p.rsplit("/", 1)[-1] for p in got["files"]] == ["run0.csv", "run1.csv", "run2.csv"]
    pd.testing.assert_frame_equal(pd.read_csv(out / "fit_rmse.csv"),
                                  res.rmse_table().reset_index(drop=True), rtol=1e-9,
                                  check_dtype=False)
    assert (out / "fit.png").stat().st_size > 1000
    # and the fit is a fit: cf and lv move from the defaults towards the rig's values
    assert abs(res.values["cf"] - TRUE_RIG.cf) < abs(jbr.Params().cf - TRUE_RIG.cf)


# ------------------------------------------------------------------------ map, sweep
@pytest.mark.parametrize(("argv", "msg"), [
    (["--frequency", "3:8"], "--frequency '3:8': expected start:stop:count or v1,v2,..."),
    (["--frequency", "8:3:4"], "--frequency '8:3:4': range in the wrong order"),
    (["--frequency", "3:8:0"], "--frequency '3:8:0': the count '0' must be a whole number"),
    (["--frequency", "3,4xyz"], "--frequency '3,4xyz': unknown unit 'xyz'; use one of"),
    (["--frequency", "nan"], "--frequency 'nan': non-finite value"),
    (["--frequency=-3,4"], "frequency=-3.0: must be finite and in (0, 100] Hz"),
    (["--load", "2:8:x"], "--load '2:8:x': unknown unit 'x'"),
    (["--load", "2,,"], None),  # valid: empty items are skipped (checked below)
    (["--load", "inf"], "--load 'inf': non-finite value"),
    (["--load=-1,2"], "m_load=-1.0: must be"),
    (["--set", "cff=2"], "--set 'cff=2': unknown Params field 'cff'; known: p_feed"),
    (["--set", "cf"], "--set 'cf': expected field=value"),
    (["--set", "cf=-1"], "cf=-1.0: must be finite and in (0, 2]"),
    (["--set", "tube_delay=perhaps"], "tube_delay='perhaps': must be true or false"),
], ids=["f-two-parts", "f-order", "f-count", "f-unit", "f-nan", "f-negative", "m-unit",
        "m-empty-items", "m-inf", "m-negative", "set-unknown", "set-no-equals",
        "set-range", "set-bool"])
def test_map_bad_input(argv, msg, tmp_path, capsys):
    if msg is None:
        from jbr.cli import parse_values

        assert parse_values("2,,", "--load") == [2.0]
        return
    rc = main(["map", *argv, "--out", str(tmp_path), "--no-progress"])
    assert rc == 2
    assert msg in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing written


# one small map: the CLI's arguments and the API call they stand for (keep in step)
MAP_ARGV = ["--frequency", "4,7", "--load", "2,8", "--p-range", "5,30", "--tol", "2",
            "--resolution", "5", "--band", "5", "--cycles", "6", "--set", "cf=0.75"]
MAP_API = dict(frequency=[4.0, 7.0], m_load=[2.0, 8.0], p_range=(jbr.psig(5), jbr.psig(30)),
               tol=jbr.psig(2), resolution=jbr.psig(5), band=jbr.psig(5), n_cycles=6)


def test_map_writes_what_the_api_finds(tmp_path, capsys):
    rc = main(["map", *MAP_ARGV, "--out", str(tmp_path), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    om = jbr.operating_map(jbr.Params(cf=0.75), progress=False, **MAP_API)
    table = pd.read_csv(tmp_path / "operating_map.csv")
    ref = jbr.operation_table(om)
    assert list(table.columns) == list(ref.columns)
    # the CSV keeps 4 significant digits
    num = [c for c in ref.columns if ref[c].dtype.kind == "f"]
    np.testing.assert_allclose(table[num].to_numpy(float), ref[num].to_numpy(float),
                               rtol=5e-4, equal_nan=True)
    for c in ref.columns:
        if c not in num:
            assert [str(v) for v in table[c].fillna("")] == [str(v) for v in ref[c]], c
    with xr.open_dataset(tmp_path / "operating_map.nc") as f:
        nc = f.load()
    for v in om.data_vars:
        np.testing.assert_array_equal(nc[v].values, om[v].values, err_msg=v)
    for k in ("n_simulations", "n_scan", "n_bisection_steps", "tol_pa", "a_target",
              "resolution_pa", "band_pa"):
        assert nc.attrs[k] == om.attrs[k], k
    assert jbr.Params.from_json(nc.attrs["base_params"]) == jbr.Params(cf=0.75)
    assert f"{om.attrs['n_simulations']} simulations" in out
    assert (tmp_path / "operating_map.png").stat().st_size > 1000


def test_sweep_writes_what_the_api_finds(tmp_path, capsys):
    # 4 cycles: fewer than the 5 the metrics average by default (measured: the last 4)
    nc, csv = tmp_path / "s.nc", tmp_path / "s.csv"
    rc = main(["sweep", "--axis", "p_feed=20,40psig", "--axis", "m_load=2:6:3", "--cycles",
               "4", "--set", "lv=0.8", "--out", str(nc), "--csv", str(csv),
               "--no-progress"])
    assert rc == 0
    assert "jbr sweep: 6 runs" in capsys.readouterr().out
    ref = jbr.sweep(jbr.Params(lv=0.8), p_feed=[jbr.psig(20), jbr.psig(40)],
                    m_load=[2.0, 4.0, 6.0], n_cycles=4, n_measure=4, progress=False)
    with xr.open_dataset(nc) as f:
        got = f.load()
    for v in ref.data_vars:
        np.testing.assert_array_equal(got[v].values, ref[v].values, err_msg=v)
    np.testing.assert_allclose(got["p_feed"].values, ref["p_feed"].values, rtol=1e-15)
    table = pd.read_csv(csv)
    np.testing.assert_allclose(table["a_mix"], ref["a_mix"].values.ravel(), rtol=1e-15)
