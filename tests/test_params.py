"""jbr.Params: MODEL.md names and defaults, validation messages, helpers."""

import dataclasses
import math

import numpy as np
import pytest

import jbr
from jbr import _core
from jbr.params import FIELD_NAMES, OMEGA, PSI


def test_defaults_are_model_md():
    p = jbr.Params()
    assert p.p_feed == pytest.approx(172369, abs=1)
    assert (p.frequency, p.duty, p.m_load, p.m_piston) == (5.3, 0.5, 3.951, 0.5)
    assert (p.cf, p.lv, p.fric_beta, p.fric_alpha) == (0.8, 0.5, 30.0, 1.0)
    assert (p.bore, p.stroke, p.rod_d, p.n_rods) == (0.0508, 0.3048, 0.00794, 2)
    assert (p.z0_lower, p.z0_upper, p.tube_d, p.tube_l) == (0.005, 0.005, 0.009525, 0.5)
    assert (p.port_d, p.valve_rh, p.spool_travel, p.spool_time) == (0.004, 0.00635, 0.017, 0.030)
    assert (p.k_in, p.k_out, p.k_vol, p.r_lin) == (1.4, 1.0, 1.2, 0.999)
    assert (p.stop_k, p.stop_c, p.v_eps, p.flow_law) == (5e6, 2000, 1e-3, "nozzle")
    assert p.iso_b == OMEGA and p.T == 293.15 and p.p_atm == 101325
    assert p.effects == ()
    assert p.leak_cross_area == p.leak_rod_area == p.valve_dead_time == 0
    assert p.coulomb_force == p.supply_volume == p.supply_area == 0 and p.tube_delay is False


def test_field_names_match_the_kernel():
    assert set(FIELD_NAMES) == set(_core.PARAM_NAMES)


def test_frozen_and_replace():
    p = jbr.Params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.cf = 0.5  # type: ignore[misc]
    q = p.replace(cf=0.7)
    assert q.cf == 0.7 and p.cf == 0.8
    with pytest.raises(ValueError, match="unknown Params field"):
        p.replace(cff=0.7)



def test_replace_checks_the_changed_fields_and_the_relations():
    # replace checks only what changed (the rest was checked when p was made): its
    # result must be the Params a full construction gives, and its errors the same
    p = jbr.Params(m_load=4.0, flow_law="iso6358", iso_b=0.3)
    q = p.replace(m_load=np.float64(3), n_rods=np.int64(1), tube_delay=1)
    full = jbr.Params(**{**p.to_dict(), "m_load": 3.0, "n_rods": 1, "tube_delay": True})
    assert q == full and type(q) is jbr.Params
    assert [type(getattr(q, n)) for n in ("m_load", "n_rods", "tube_delay")] == [float, int, bool]
    for bad, match in [(dict(cf=-1.0), "cf=-1.0"), (dict(n_rods=2.5), "n_rods=2.5"),
                       (dict(rod_d=0.05), "the rods' area"),  # a relation of two fields
                       (dict(r_lin=0.2), "r_lin=0.2"),         # r_lin against iso_b
                       (dict(iso_b=0.9999), "r_lin=")]:        # the same, from iso_b
        with pytest.raises(ValueError, match=match):
            p.replace(**bad)
        with pytest.raises(ValueError, match=match):
            jbr.Params(**{**p.to_dict(), **bad})
    assert p.m_load == 4.0  # p itself is untouched

def test_units_helpers():
    assert jbr.psig(25) == 25 * PSI
    assert jbr.to_psig(jbr.psig(37.5)) == pytest.approx(37.5)


def test_json_round_trip():
    p = jbr.Params(cf=0.7, tube_delay=True, flow_law="iso6358", iso_b=0.4)
    assert jbr.Params.from_json(p.to_json()) == p


@pytest.mark.parametrize(("field", "value", "match"), [
    ("p_feed", -1.0, r"p_feed=-1.0: must be finite and in \(0, 1.5e\+06\] Pa \(gauge\)"),
    ("p_feed", math.nan, r"p_feed=nan: must be finite"),
    ("frequency", 0.0, r"frequency=0.0: must be finite and in \(0, 100\] Hz"),
    ("frequency", math.inf, r"frequency=inf"),
    ("duty", 1.0, r"duty=1.0: .*\(0, 1\)"),
    ("m_load", -0.1, r"m_load=-0.1: .*\[0, 1000\] kg"),
    ("cf", 0.0, r"cf=0.0"),
    ("fric_alpha", 0.0, r"fric_alpha=0.0"),
    ("n_rods", 1.5, r"n_rods=1.5: must be an integer"),
    ("spool_travel", 0.02, r"spool_travel=0.02: .*Table 3-2"),
    ("k_vol", 0.9, r"k_vol=0.9"),
    ("flow_law", "laminar", r"flow_law='laminar': must be one of"),
    ("tube_delay", 2, r"tube_delay=2: must be True or False"),
    ("stop_k", 0.0, r"stop_k=0.0"),
    ("v_eps", -1.0, r"v_eps=-1.0"),
    ("T", 1000.0, r"T=1000.0"),
    ("cf", "0.8", r"cf='0.8': must be a real number"),
], ids=lambda v: str(v))
def test_bad_field_errors_name_field_value_and_range(field, value, match):
    with pytest.raises(ValueError, match=match):
        jbr.Params(**{field: value})


def test_cross_field_checks():
    with pytest.raises(ValueError, match=r"rod_d=0\.05 with n_rods=2"):
        jbr.Params(rod_d=0.05)
    with pytest.raises(ValueError, match=r"r_lin=0.5: must lie in \(0.528"):
        jbr.Params(r_lin=0.5)
    with pytest.raises(ValueError, match=r"r_lin=0.8: must lie in \(0.9"):
        jbr.Params(flow_law="iso6358", iso_b=0.9, r_lin=0.8)
    with pytest.raises(ValueError, match="supply droop needs both"):
        jbr.Params(supply_volume=1e-4)


def test_effects_listed():
    p = jbr.Params(leak_cross_area=1e-7, tube_delay=True, supply_volume=1e-4, supply_area=1e-6)
    assert p.effects == ("cross_leakage", "supply_droop", "tube_delay")
    assert set(jbr.EFFECTS) == {"cross_leakage", "rod_leakage", "valve_dead_time",
                                "coulomb_friction", "supply_droop", "tube_delay"}
