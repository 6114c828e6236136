"""Rig files: Params.to_toml / from_toml (every field, SI, lab-unit strings accepted),
their errors, and --rig on the command line with --set on top and the file's content
in the outputs' provenance."""

import json

import numpy as np
import pytest
import xarray as xr

import jbr
from jbr.cli import main
from jbr.params import FIELD_NAMES

RIG = jbr.Params(cf=0.71, lv=0.64, fric_beta=37.5, fric_alpha=1.13, bore=0.0635,
                 n_rods=1, tube_l=0.8, flow_law="iso6358", iso_b=0.41, tube_delay=True,
                 p_feed=jbr.psig(31.5))


def test_round_trip_of_every_field(tmp_path):
    path = RIG.to_toml(tmp_path / "rig.toml")
    text = path.read_text()
    for name in FIELD_NAMES:
        assert f"\n{name} = " in text, name
    back = jbr.Params.from_toml(path)
    assert back == RIG
    assert type(back.n_rods) is int and back.tube_delay is True


def test_lab_units_and_defaults(tmp_path):
    path = tmp_path / "lab.toml"
    path.write_text('p_feed = "25 psig"\nbore = "2 in"\nspool_time = "30 ms"\n'
                    'm_load = "3951 g"\nsupply_volume = "0.2 l"\nsupply_area = "5 mm^2"\n'
                    'p_atm = "101.325 kPa"\nfrequency = "5.3 Hz"\ncf = 0.7\n')
    p = jbr.Params.from_toml(path)
    assert p.p_feed == pytest.approx(jbr.psig(25))
    assert p.bore == pytest.approx(0.0508) and p.spool_time == pytest.approx(0.030)
    assert p.m_load == pytest.approx(3.951) and p.supply_volume == pytest.approx(2e-4)
    assert p.supply_area == pytest.approx(5e-6) and p.p_atm == pytest.approx(101325.0)
    assert p.cf == 0.7 and p.lv == jbr.Params().lv  # absent: the default


@pytest.mark.parametrize(("text", "match"), [
    ("cff = 0.7\n", r"unknown Params field\(s\) \['cff'\]"),
    ("cf = -1\n", r"cf=-1: must be finite and in"),
    ('p_feed = "25 kg"\n', r"p_feed='25 kg': unit 'kg' is not one of .*psig"),
    ('bore = "two inches"\n', r"bore='two inches': not a number with a unit"),
    ("cf = [0.7, 0.8]\n", r"'cf' is a list; every key must be a Params field"),
    ("[rig]\ncf = 0.7\n", r"'rig' is a table"),
    ("cf = = 1\n", r"not valid TOML"),
    ('flow_law = "orifice"\n', r"flow_law='orifice': must be one of"),
], ids=["unknown", "range", "unit", "number", "list", "table", "toml", "choice"])
def test_bad_rig_files(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as err:
        jbr.Params.from_toml(path)
    assert "bad.toml" in str(err.value)
    with pytest.raises(ValueError, match=r"cannot be read"):
        jbr.Params.from_toml(tmp_path / "missing.toml")


def test_cli_rig_with_set_on_top_and_provenance(tmp_path, capsys):
    rig = jbr.Params(cf=0.72, fric_beta=35.0).to_toml(tmp_path / "rig.toml")
    out = tmp_path / "s.nc"
    assert main(["sweep", "--rig", str(rig), "--set", "lv=0.7", "--axis", "p_feed=20,30psig",
                 "--cycles", "5", "--out", str(out), "--no-progress"]) == 0
    with xr.open_dataset(out) as ds:
        base = jbr.Params.from_json(ds.attrs["base_params"])
        assert ds.attrs["rig_toml"] == rig.read_text()
        a_mix = ds["a_mix"].values
    assert (base.cf, base.fric_beta, base.lv) == (0.72, 35.0, 0.7)
    want = jbr.sweep(jbr.Params(cf=0.72, fric_beta=35.0, lv=0.7), p_feed=jbr.psig([20, 30]),
                     n_cycles=5, progress=False)["a_mix"].values
    np.testing.assert_array_equal(a_mix, want)
    assert main(["simulate", "--rig", str(rig), "--p-feed", "30", "--cycles", "5"]) == 0
    text = capsys.readouterr().out
    m = jbr.metrics(jbr.simulate(jbr.Params(cf=0.72, fric_beta=35.0, p_feed=jbr.psig(30)),
                                 n_cycles=5), n_cycles=5)
    assert f"a_mix     = {m.a_mix:8.2f}" in text
    bad = tmp_path / "bad.toml"
    bad.write_text("cff = 1\n")
    assert main(["map", "--rig", str(bad)]) == 2
    assert "unknown Params field(s) ['cff']" in capsys.readouterr().err


def test_cli_fit_records_the_rig(tmp_path, capsys):
    from synthetic import make_runs

    rig = jbr.Params(cf=0.7).to_toml(tmp_path / "rig.toml")
    for i, m in enumerate(make_runs(n_cycles=3, seed=3)[:3]):
        m.to_csv(tmp_path / f"run{i}.csv")
    assert main(["fit", str(tmp_path / "run*.csv"), "--rig", str(rig), "--free", "cf",
                 "--lag", "2ms", "--starts", "1", "--out", str(tmp_path / "fit"),
                 "--no-progress"]) == 0
    saved = json.loads((tmp_path / "fit" / "fit_params.json").read_text())
    assert saved["rig_toml"] == rig.read_text() and saved["rig_file"] == str(rig)
