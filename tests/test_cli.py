"""The jbr command line."""

import subprocess
import sys

import pandas as pd
import pytest

from jbr.cli import main, parse_set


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
