"""Property-based tests of the flow laws (MODEL.md §4), the flow table (§4.3), the valve
area (eq. 3-11/3-12) and the passages of Table 3-2 — all through the compiled kernel."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jbr import _core
from jbr.params import C1, C2, OMEGA

LAWS = [
    pytest.param("nozzle", 0.999, OMEGA, id="nozzle-rlin0.999"),
    pytest.param("nozzle", 1.0, OMEGA, id="nozzle-pure"),
    pytest.param("nozzle", 0.99, OMEGA, id="nozzle-rlin0.99"),
    pytest.param("iso6358", 0.999, OMEGA, id="iso-b=Omega"),
    pytest.param("iso6358", 0.999, 0.3, id="iso-b0.3"),
    pytest.param("iso6358", 0.995, 0.7, id="iso-b0.7"),
]

ratio = st.floats(0.0, 1.0, allow_nan=False)
pressure = st.floats(1e3, 2e6, allow_nan=False)


def psi(r, law, r_lin, b, table=False):
    f = _core.psi_table if table else _core.psi_exact
    return f(np.atleast_1d(np.asarray(r, float)), law, r_lin, b)


def test_constants_match_the_thesis():
    assert pytest.approx(0.040418, abs=5e-7) == C1
    assert pytest.approx(0.156174, abs=5e-7) == C2
    assert pytest.approx(0.5283, abs=1e-4) == OMEGA
    assert _core.C1 == C1 and _core.OMEGA == OMEGA


@pytest.mark.parametrize(("law", "r_lin", "b"), LAWS)
@pytest.mark.parametrize("table", [False, True], ids=["exact", "table"])
def test_psi_continuous_at_critical_ratio_and_rlin(law, r_lin, b, table):
    crit = OMEGA if law == "nozzle" else b
    for point in (crit, r_lin):
        if point >= 1.0:
            continue
        for eps in (1e-6, 1e-9):
            lo, hi = psi([point - eps, point + eps], law, r_lin, b, table)
            assert abs(lo - hi) <= 1e-4 * C1 * math.sqrt(eps / 1e-6)
    assert psi(crit, law, r_lin, b, table)[0] == C1


@pytest.mark.parametrize(("law", "r_lin", "b"), LAWS)
@given(r1=ratio, r2=ratio)
def test_psi_non_increasing(law, r_lin, b, r1, r2):
    lo, hi = min(r1, r2), max(r1, r2)
    for table in (False, True):
        a, c = psi([lo, hi], law, r_lin, b, table)
        assert a >= c


@pytest.mark.parametrize(("law", "r_lin", "b"), LAWS)
def test_table_within_1e6_c1_everywhere(law, r_lin, b):
    # a dense grid, plus a grid in s = sqrt(1 - r) that resolves r -> 1
    r = np.unique(np.concatenate([np.linspace(0, 1, 400_001),
                                  1 - np.linspace(0, 1, 200_001) ** 2]))
    err = np.abs(psi(r, law, r_lin, b, True) - psi(r, law, r_lin, b))
    assert err.max() <= 1e-6 * C1
    crit = OMEGA if law == "nozzle" else b
    exact_zone = r <= crit
    assert np.all(psi(r[exact_zone], law, r_lin, b, True) == C1)
    assert psi(1.0, law, r_lin, b, True)[0] == 0.0
    assert np.all(np.diff(psi(r, law, r_lin, b, True)) <= 0)


@pytest.mark.parametrize(("law", "r_lin", "b"), LAWS)
@given(r=ratio)
def test_table_random_points(law, r_lin, b, r):
    assert abs(psi(r, law, r_lin, b, True)[0] - psi(r, law, r_lin, b)[0]) <= 1e-6 * C1


def test_nozzle_subsonic_formula():
    r = np.array([0.6, 0.8, 0.95])
    want = C2 * r ** (1 / 1.4) * np.sqrt(1 - r ** (0.4 / 1.4))
    np.testing.assert_allclose(psi(r, "nozzle", 0.999, OMEGA), want, rtol=1e-14)


def test_iso_formula_and_same_choked_flow():
    b = 0.3
    r = np.array([0.2, 0.5, 0.9])
    want = C1 * np.where(r <= b, 1.0, np.sqrt(1 - ((r - b) / (1 - b)) ** 2))
    np.testing.assert_allclose(psi(r, "iso6358", 0.999, b), want, rtol=1e-14)
    assert psi(0.1, "iso6358", 0.999, b)[0] == psi(0.1, "nozzle", 0.999, OMEGA)[0]


def test_linear_tail():
    r_lin = 0.99
    r = np.array([0.992, 0.995, 0.999])
    want = psi(r_lin, "nozzle", r_lin, OMEGA)[0] * (1 - r) / (1 - r_lin)
    np.testing.assert_allclose(psi(r, "nozzle", r_lin, OMEGA), want, rtol=1e-13)


def flow(p1, p2, law="nozzle", r_lin=0.999, b=OMEGA, cfa=1e-5, T=293.15):
    return _core.mass_flow(np.atleast_1d(p1), np.atleast_1d(p2), cfa, T, law, r_lin, b)[0]


@pytest.mark.parametrize(("law", "r_lin", "b"), LAWS)
@given(p=pressure)
def test_zero_flow_at_equal_pressures(law, r_lin, b, p):
    assert flow(p, p, law, r_lin, b) == 0.0


@pytest.mark.parametrize(("law", "r_lin", "b"), LAWS)
@given(p1=pressure, p2=pressure)
def test_flow_antisymmetric(law, r_lin, b, p1, p2):
    assert flow(p1, p2, law, r_lin, b) == -flow(p2, p1, law, r_lin, b)
    assert np.sign(flow(p1, p2, law, r_lin, b)) == np.sign(p1 - p2)


@pytest.mark.parametrize(("law", "r_lin", "b"), LAWS)
@given(p1=pressure, f1=st.floats(0.0, 1.0), f2=st.floats(0.0, 1.0))
def test_choked_flow_independent_of_downstream(law, r_lin, b, p1, f1, f2):
    crit = OMEGA if law == "nozzle" else b
    g1 = flow(p1, f1 * crit * p1, law, r_lin, b)
    g2 = flow(p1, f2 * crit * p1, law, r_lin, b)
    assert g1 == g2
    assert g1 == pytest.approx(1e-5 * C1 * p1 / math.sqrt(293.15), rel=1e-12)


# ------------------------------------------------------------------ valve (eq. 3-11/3-12)
RH = 0.00635


@given(h=st.floats(-0.01, 0.03))
def test_segment_area_bounds(h):
    a = _core.segment_area(np.array([h]), RH)[0]
    assert 0.0 <= a <= math.pi * RH**2 * (1 + 1e-15)


def test_segment_area_limits_and_half_circle():
    a = _core.segment_area(np.array([0.0, RH, 2 * RH, 3 * RH]), RH)
    np.testing.assert_allclose(a, [0, math.pi * RH**2 / 2, math.pi * RH**2, math.pi * RH**2],
                               rtol=1e-14)


def valve_areas(x, cf=1.0):
    a_t = math.pi * 0.009525**2 / 4
    a_l = math.pi * 0.0508**2 / 4
    a_u = a_l - 2 * math.pi * 0.00794**2 / 4
    a_eq_l = _core.port_equivalent_area(math.pi * 0.004**2 / 4, a_t, a_l)
    a_eq_u = _core.port_equivalent_area(math.pi * 0.004**2 / 4, a_t, a_u)
    return _core.valve_areas(np.asarray(x, float), RH, a_t, a_eq_l, a_eq_u, cf), a_t


def test_valve_area_continuous_and_bounded():
    dx = 1e-8
    x = np.arange(0, 0.017 + dx / 2, dx)
    out, a_t = valve_areas(x)
    for col in (1, 3):
        a = out[:, col]
        assert np.all(a >= 0) and np.all(a <= a_t)
        # |dA/dx| <= |dA_seg/dh| <= 2 R_h: no jumps anywhere
        assert np.max(np.abs(np.diff(a))) <= 2 * 2 * RH * dx


def test_valve_closed_band():
    x = np.linspace(8.35e-3, 8.65e-3 - 1e-9, 1001)
    out, _ = valve_areas(x)
    assert np.all(out[:, 1] == 0) and np.all(out[:, 3] == 0)
    assert np.all(out[:, 0] == 0) and np.all(out[:, 2] == 0)


def test_port_resistance_value():
    a_t = math.pi * 0.009525**2 / 4
    a_p = math.pi * 0.004**2 / 4
    a_l = math.pi * 0.0508**2 / 4
    zeta = 0.5 * (1 - a_p / a_t) + (1 - a_p / a_l) ** 2
    assert _core.port_equivalent_area(a_p, a_t, a_l) == pytest.approx(a_p / math.sqrt(zeta), rel=1e-15)


BREAKS_MM = [1.0, 6.35, 8.35, 8.65, 10.65, 16.0]


@pytest.mark.parametrize("b", BREAKS_MM, ids=lambda b: f"x={b}mm")
def test_table_3_2_continuous_at_breakpoints(b):
    eps = 1e-9
    lo = _core.passages((b - eps * 1e3) * 1e-3)
    at = _core.passages(b * 1e-3)
    for side in (0, 2):
        h_lo = lo[side + 1] if lo[side] != 0 else 0.0
        h_at = at[side + 1] if at[side] != 0 else 0.0
        assert abs(h_lo - h_at) <= 2e-9
        if lo[side] != 0 and at[side] != 0:
            assert lo[side] == at[side]  # a passage never flips in/out while open


@pytest.mark.parametrize(("x_mm", "want"), [
    (0.0, (-1, 6.35, +1, 6.35)),
    (0.5, (-1, 6.85, +1, 5.85)),
    (3.0, (-1, 5.35, +1, 3.35)),
    (7.0, (-1, 1.35, 0, 0.0)),
    (8.5, (0, 0.0, 0, 0.0)),
    (9.0, (0, 0.0, -1, 0.35)),
    (12.0, (+1, 1.35, -1, 3.35)),
    (16.5, (+1, 5.85, -1, 6.85)),
    (17.0, (+1, 6.35, -1, 6.35)),
], ids=lambda v: str(v))
def test_table_3_2_rows(x_mm, want):
    got = _core.passages(x_mm * 1e-3)
    assert got[0] == want[0] and got[2] == want[2]
    assert got[1] == pytest.approx(want[1] * 1e-3, abs=1e-15)
    assert got[3] == pytest.approx(want[3] * 1e-3, abs=1e-15)
