"""Sanity tests of the independent reference model (tests/reference_model.py).

The reference is what the compiled kernel is checked against (test_independent.py),
so it is itself checked here against analytic values, limits and conservation laws
that follow from MODEL.md. Nothing here imports the kernel.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reference_model as rm

P0 = rm.default_params()
RH = P0["valve_rh"]
LAWS = [("nozzle", rm.OMEGA), ("iso6358", 0.3), ("iso6358", rm.OMEGA)]
LAW_IDS = ["nozzle", "iso-b0.3", "iso-bOmega"]


def params(**kw):
    p = rm.default_params()
    p.update(kw)
    return p


# --------------------------------------------------------------------------- §1
def test_constants_match_thesis():
    # MODEL.md §1: R = 287 "gives the thesis' C1 = 0.040418, C2 = 0.156174"
    assert pytest.approx(0.040418, abs=5e-7) == rm.C1
    assert pytest.approx(0.156174, abs=5e-7) == rm.C2
    assert pytest.approx(0.5283, abs=5e-5) == rm.OMEGA
    assert rm.derived(P0)["c"] == pytest.approx(343.2, abs=0.05)


def test_default_params_are_model_md_section_2():
    p = rm.default_params()
    assert p["p_feed"] == 25 * 6894.757293168361
    assert p["iso_b"] == rm.OMEGA and p["T"] == 293.15 and p["p_atm"] == 101325.0
    assert p["flow_law"] == "nozzle" and p["tube_delay"] is False
    d = rm.derived(p)
    assert d["M"] == pytest.approx(4.451)
    assert d["a_s"] == pytest.approx(37.78, abs=0.005)  # MODEL.md §3
    assert d["A_U"] == pytest.approx(d["A_L"] - d["A_r"])


# --------------------------------------------------------------------------- §4
def test_nozzle_psi_is_continuous_at_omega():
    # analytically ψ_subsonic(Ω) = C1 (the flow function peaks at the critical ratio)
    assert rm._psi_mid(rm.OMEGA, "nozzle", rm.OMEGA) == pytest.approx(rm.C1, rel=1e-14)
    eps = 1e-7
    assert rm.psi(rm.OMEGA + eps) == pytest.approx(rm.C1, rel=1e-9)
    assert rm.psi(rm.OMEGA - eps) == rm.C1


@pytest.mark.parametrize("law,b", LAWS, ids=LAW_IDS)
def test_psi_continuous_at_critical_and_r_lin(law, b):
    crit = rm.OMEGA if law == "nozzle" else b
    assert rm.psi(crit + 1e-9, law, 0.999, b) == pytest.approx(rm.C1, rel=1e-6)
    left = rm.psi(0.999, law, 0.999, b)
    right = rm.psi(0.999 + 1e-12, law, 0.999, b)
    assert right == pytest.approx(left, rel=1e-8)
    assert rm.psi(1.0, law, 0.999, b) == 0.0
    assert rm.psi(1.0, law, 1.0, b) == 0.0  # pure law


@pytest.mark.parametrize("law,b", LAWS, ids=LAW_IDS)
def test_psi_linear_tail(law, b):
    r_lin = 0.99
    for r in (0.991, 0.995, 0.9999):
        expect = rm._psi_mid(r_lin, law, b) * (1 - r) / (1 - r_lin)
        assert rm.psi(r, law, r_lin, b) == pytest.approx(expect, rel=1e-13)


@pytest.mark.parametrize("law,b", LAWS, ids=LAW_IDS)
def test_pure_law_square_root_limit(law, b):
    # near r = 1 the pure law goes like √(1 - r): the reason for the §4 linear tail
    eps = 1e-10
    if law == "nozzle":
        expect = rm.C2 * math.sqrt((rm.GAMMA - 1) / rm.GAMMA * eps)
    else:
        expect = rm.C1 * math.sqrt(2 * eps / (1 - b))
    assert rm.psi(1 - eps, law, 1.0, b) == pytest.approx(expect, rel=1e-4)


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.sampled_from(LAWS),
       st.floats(0.6, 1.0))
def test_psi_non_increasing(r1, r2, law_b, r_lin):
    law, b = law_b
    lo, hi = min(r1, r2), max(r1, r2)
    assert rm.psi(hi, law, r_lin, b) <= rm.psi(lo, law, r_lin, b) + 1e-15
    assert 0.0 <= rm.psi(hi, law, r_lin, b) <= rm.C1


def test_both_laws_share_the_choked_flow():
    # §4.2: C = cf·A·C1/(ρ0√T0) makes ρ0·C·pu·√(T0/T) = cf·A·C1·pu/√T
    cf_a, pu, T = 0.8 * 1e-5, 3e5, 300.0
    sonic_c = cf_a * rm.C1 / (rm.RHO0 * math.sqrt(rm.T0))
    iso = rm.RHO0 * sonic_c * pu * math.sqrt(rm.T0 / T)
    for law, b in LAWS:  # r = 0.1, choked for every law here
        g = rm.mass_flow(pu, 0.1 * pu, cf_a, T, law, 0.999, b)
        assert g == pytest.approx(iso, rel=1e-14)
    # ISO subsonic branch by hand at r = 0.8, b = 0.3
    r = 0.8
    expect = iso * math.sqrt(1 - ((r - 0.3) / 0.7) ** 2)
    g = rm.mass_flow(pu, r * pu, cf_a, T, "iso6358", 0.999, 0.3)
    assert g == pytest.approx(expect)


@settings(max_examples=200, deadline=None)
@given(st.floats(5e4, 2e6), st.floats(5e4, 2e6), st.sampled_from(LAWS))
def test_mass_flow_antisymmetric_and_signed(p1, p2, law_b):
    law, b = law_b
    g12 = rm.mass_flow(p1, p2, 1e-5, 293.15, law, 0.999, b)
    g21 = rm.mass_flow(p2, p1, 1e-5, 293.15, law, 0.999, b)
    assert g12 == -g21
    assert (g12 > 0) == (p1 > p2) or p1 == p2
    assert rm.mass_flow(p1, p1, 1e-5, 293.15, law, 0.999, b) == 0.0


# --------------------------------------------------------------------------- §3, §5
def test_segment_area_limits():
    assert rm.segment_area(0.0, RH) == 0.0
    assert rm.segment_area(-1e-3, RH) == 0.0
    assert rm.segment_area(2 * RH, RH) == pytest.approx(math.pi * RH ** 2)
    assert rm.segment_area(3 * RH, RH) == math.pi * RH ** 2
    assert rm.segment_area(RH, RH) == pytest.approx(math.pi * RH ** 2 / 2, rel=1e-14)
    assert rm.segment_area(2 * RH * (1 - 1e-12), RH) == pytest.approx(math.pi * RH ** 2)
    for h in (1e-7, 1e-10, 1e-13):  # small opening: A ≈ (4√2/3)·√Rh·h^(3/2)
        assert rm.segment_area(h, RH) == pytest.approx(
            4 * math.sqrt(2) / 3 * math.sqrt(RH) * h ** 1.5, rel=1e-4)
    # the circular-segment formula of eq. 3-12 itself, where it is well conditioned
    for h in (1e-3, 3e-3, 8e-3, 12e-3):
        d = RH - h
        direct = RH ** 2 * math.acos(d / RH) - d * math.sqrt(h * (2 * RH - h))
        assert rm.segment_area(h, RH) == pytest.approx(direct, rel=1e-13)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 2 * RH), st.floats(0.0, 2 * RH))
def test_segment_area_monotone_and_symmetric(h1, h2):
    lo, hi = min(h1, h2), max(h1, h2)
    assert 0.0 <= rm.segment_area(lo, RH) <= rm.segment_area(hi, RH)
    total = rm.segment_area(h1, RH) + rm.segment_area(2 * RH - h1, RH)
    assert total == pytest.approx(math.pi * RH ** 2, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("x_mm,expect", [
    (0.5, ("out", 6.85, "in", 5.85)),
    (3.0, ("out", 5.35, "in", 3.35)),
    (7.0, ("out", 1.35, "closed", 0.0)),
    (8.5, ("closed", 0.0, "closed", 0.0)),
    (9.0, ("closed", 0.0, "out", 0.35)),
    (12.0, ("in", 1.35, "out", 3.35)),
    (16.5, ("in", 5.85, "out", 6.85)),
    (0.0, ("out", 6.35, "in", 6.35)),
    (17.0, ("in", 6.35, "out", 6.35)),
], ids=lambda v: f"{v}mm" if isinstance(v, float) else "")
def test_table_3_2_rows(x_mm, expect):
    lm, xel, rmode, xeu = rm.passages(x_mm * 1e-3)
    assert (lm, rmode) == (expect[0], expect[2])
    assert xel == pytest.approx(expect[1] * 1e-3, abs=1e-15)
    assert xeu == pytest.approx(expect[3] * 1e-3, abs=1e-15)


@pytest.mark.parametrize("xb", rm.TABLE_BREAKS, ids=lambda x: f"{x * 1e3:g}mm")
def test_table_3_2_continuous(xb):
    # effective openings are continuous across every breakpoint, and a passage only
    # changes mode where its opening is zero on both sides: A_path(x) is continuous
    eps = 1e-12
    a = rm.passages(xb - eps)
    b = rm.passages(xb + eps)
    sides = (((a[0], a[1]), (b[0], b[1])), ((a[2], a[3]), (b[2], b[3])))
    for (ma, xa), (mb, xb_) in sides:
        assert xa == pytest.approx(xb_, abs=3 * eps)
        if ma != mb:
            assert xa < 1e-11 and xb_ < 1e-11
        assert rm.path_area(ma, xa, P0) == pytest.approx(rm.path_area(mb, xb_, P0),
                                                        rel=1e-9, abs=1e-17)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 0.017))
def test_table_openings_in_range(x):
    lm, xel, rmode, xeu = rm.passages(x)
    for mode, xe in ((lm, xel), (rmode, xeu)):
        assert 0.0 <= xe <= 7.35e-3 + 1e-15
        assert (mode == "closed") == (xe == 0.0) or xe < 1e-15
    # the valve never feeds both chambers, nor vents both
    assert not (lm == "in" and rmode == "in") and not (lm == "out" and rmode == "out"
                                                        and 8.35e-3 < x < 8.65e-3)


def test_port_zeta_and_series_path():
    a_t = math.pi * P0["tube_d"] ** 2 / 4
    a_port = math.pi * P0["port_d"] ** 2 / 4
    a_l = math.pi * P0["bore"] ** 2 / 4
    zeta = 0.5 * (1 - a_port / a_t) + (1 - a_port / a_l) ** 2
    assert rm.port_zeta(P0) == pytest.approx(zeta, rel=1e-15)
    assert rm.port_zeta(P0) == pytest.approx(1.39946, abs=1e-5)
    a_eq = a_port / math.sqrt(zeta)
    assert rm.port_area(P0) == pytest.approx(a_eq, rel=1e-15)
    # fully open passage is capped by the tube: A_v = A_t
    full = (a_t ** -2 + a_eq ** -2) ** -0.5
    assert rm.path_area("in", 7e-3, P0) == pytest.approx(full)
    assert rm.path_area("closed", 5e-3, P0) == 0.0
    assert rm.path_area("out", 0.0, P0) == 0.0
    h = 1e-3
    a_v = rm.segment_area(h, RH)
    assert rm.path_area("out", h, P0) == pytest.approx((a_v ** -2 + a_eq ** -2) ** -0.5)
    assert rm.path_area("out", h, P0) < min(a_v, a_eq)
    # the upper chamber's expansion uses A_U (MODEL.md v2 §5)
    a_u = a_l - P0["n_rods"] * math.pi * P0["rod_d"] ** 2 / 4
    zeta_u = 0.5 * (1 - a_port / a_t) + (1 - a_port / a_u) ** 2
    assert rm.port_zeta(P0, "upper") == pytest.approx(zeta_u, rel=1e-15)
    assert zeta_u < zeta
    a_eq_u = a_port / math.sqrt(zeta_u)
    assert rm.path_area("out", h, P0, "upper") == pytest.approx((a_v ** -2 + a_eq_u ** -2) ** -0.5)


def test_tube_phi():
    p = P0
    c = math.sqrt(rm.GAMMA * rm.R_GAS * p["T"])
    d, p_ch = p["tube_d"], 2e5
    lam = math.exp(-(32 * rm.MU_AIR / d ** 2) * rm.R_GAS * p["T"] / (2 * p_ch)
                   * p["tube_l"] / c)
    assert rm.tube_phi(1e-5, p_ch, p) == pytest.approx(lam, rel=1e-14)
    assert rm.tube_phi(-1e-5, p_ch, p) == rm.tube_phi(1e-5, p_ch, p)
    g = 5e-3
    re = 4 * g / (math.pi * d * rm.MU_AIR)
    assert re > 2300
    turb = math.exp(-(0.1582 * rm.MU_AIR * re ** 0.75 / d ** 2) * rm.R_GAS * p["T"]
                    / (2 * p_ch) * p["tube_l"] / c)
    assert rm.tube_phi(g, p_ch, p) == pytest.approx(turb, rel=1e-14)
    assert 0 < turb < lam < 1
    assert rm.tube_phi(g, p_ch, params(tube_l=0.0)) == 1.0
    m = rm._Model(P0, 0.0)
    assert m.phi(g, p_ch) == pytest.approx(rm.tube_phi(g, p_ch, P0), rel=1e-14)


# --------------------------------------------------------------------------- §3 spool
def test_command_law():
    p = params(frequency=5.0, duty=0.3)
    assert rm.command(0.0, p) == 1
    assert rm.command(0.0599, p) == 1 and rm.command(0.0601, p) == 0
    assert rm.command(0.1999, p) == 0 and rm.command(0.2001, p) == 1


def test_spool_full_stroke_and_return():
    p = P0
    s = rm.SpoolSchedule(p, 1.0)
    travel, t_s = p["spool_travel"], p["spool_time"]
    a_s = 2 * travel / t_s ** 2
    assert s.position(0.0) == 0.0
    assert s.position(t_s / 2) == pytest.approx(travel / 4)
    assert s.position(t_s) == pytest.approx(travel)
    assert s.position(0.05) == travel
    half = 0.5 / p["frequency"]
    assert s.position(half + 0.01) == pytest.approx(travel - a_s * 0.01 ** 2 / 2)
    assert s.position(half + t_s) == pytest.approx(0.0, abs=1e-15)
    assert s.position(half + 0.05) == 0.0


def test_spool_mid_travel_restart():
    # 25 Hz: half period 20 ms < 30 ms, the DOWN command catches the spool mid-travel
    p = params(frequency=25.0)
    s = rm.SpoolSchedule(p, 0.2)
    a_s = s.a_s
    x20 = a_s * 0.02 ** 2 / 2
    assert s.position(0.02) == pytest.approx(x20)
    assert s.position(0.03) == pytest.approx(x20 - a_s * 0.01 ** 2 / 2)  # from rest
    x40 = max(x20 - a_s * 0.02 ** 2 / 2, 0.0)
    assert s.position(0.045) == pytest.approx(x40 + a_s * 0.005 ** 2 / 2)


def test_dead_time_shifts_each_motion():
    d = 5e-3
    s0 = rm.SpoolSchedule(P0, 1.0)
    s1 = rm.SpoolSchedule(params(valve_dead_time=d), 1.0)
    for t in np.linspace(0.0, 0.9, 301):
        assert s1.position(t + d) == pytest.approx(s0.position(t), abs=1e-15)
    assert s1.position(d) == 0.0 and s1.position(d + 1e-3) > 0.0


@pytest.mark.parametrize("kw", [{}, dict(frequency=25.0), dict(valve_dead_time=5e-3),
                                dict(valve_rh=0.003)],
                         ids=["default", "25Hz", "dead5ms", "rh3mm"])
def test_kinks_found_by_brute_force(kw):
    # every instant where the valve law of time breaks, found by scanning x(t) on a
    # fine grid for crossings of a breakpoint (Table 3-2, tube cap, h = 2Rh) or arrival
    # at an end, is in SpoolSchedule.kinks (found there in closed form)
    p = params(**kw)
    t_end = 0.3
    s = rm.SpoolSchedule(p, t_end)
    kinks = np.array(s.kinks(p))
    rh = p["valve_rh"]
    a_t = math.pi * p["tube_d"] ** 2 / 4
    xg = np.linspace(0.0, p["spool_travel"], 34_001)
    # where A_v(x) = min(A_seg(xe), A_t) switches branch, from a scan of x
    cap = []
    for side in (1, 3):
        xe = np.array([rm.passages(x)[side] for x in xg])
        seg = np.array([rm.segment_area(h, rh) for h in xe])
        for flag in (seg >= a_t, xe >= 2 * rh):
            idx = np.nonzero(np.diff(flag.astype(int)))[0]
            cap.extend(xg[idx])
    breaks = list(rm.TABLE_BREAKS) + cap
    tg = np.linspace(0.0, t_end, 150_001)
    x = np.array([s.position(t) for t in tg])
    dtg = tg[1] - tg[0]
    found = []
    for xb in breaks:
        idx = np.nonzero(np.diff(np.sign(x - xb)))[0]
        found.extend(tg[idx])
    v = np.diff(x)
    moving = np.abs(v) > 0
    idx = np.nonzero(np.diff(moving.astype(int)))[0]
    found.extend(tg[idx + 1])  # starts and arrivals
    for tf in found:
        assert np.min(np.abs(kinks - tf)) < 3 * dtg + 1e-9, tf
    assert len(cap) >= 2 and len(found) > 20


# --------------------------------------------------------------------------- §6-§8
def test_rhs_closed_valve_isentropic_and_energy():
    # cf = 0 closes every path; no friction, no leaks: the chambers are polytropic gas
    # springs, p·V^k_vol is invariant and the mechanical + gas energy is conserved.
    k = 1.2
    p = params(cf=0.0, fric_beta=0.0)
    d = rm.derived(p)
    y0 = [0.05, 0.0, 3.0e5, 1.2e5]
    r = rm.solve(p, 0.1, y0=y0)
    assert r["z"].min() > 0.0 and r["z"].max() < p["stroke"]  # no stop contact
    assert np.ptp(r["z"]) > 0.02  # it really oscillates
    v_l = d["V_L_dead"] + d["A_L"] * r["z"]
    v_u = d["V_U_top"] - d["A_U"] * r["z"]
    inv_l = r["p_lower"] * v_l ** k
    inv_u = r["p_upper"] * v_u ** k
    assert np.ptp(inv_l) / inv_l[0] < 1e-9
    assert np.ptp(inv_u) / inv_u[0] < 1e-9
    m = d["M"]
    energy = (0.5 * m * r["v"] ** 2 + m * rm.G_ACC * r["z"]
              + p["p_atm"] * d["A_r"] * r["z"]
              + (r["p_lower"] * v_l + r["p_upper"] * v_u) / (k - 1))
    assert np.ptp(energy) / np.abs(energy).max() < 1e-9


def test_rest_on_the_stop():
    # closed valve, atmospheric chambers: the piston settles on the stop at -M·g/stop_k
    # (the small compression of the chambers adds ~0.1 % to the spring force)
    p = params(cf=0.0)
    r = rm.solve(p, 0.1)
    d = rm.derived(p)
    z = r["z"][-1]
    assert z == pytest.approx(-d["M"] * rm.G_ACC / p["stop_k"], rel=3e-3)
    f_gas = (r["p_lower"][-1] * d["A_L"] - r["p_upper"][-1] * d["A_U"]
             - p["p_atm"] * d["A_r"])
    assert -p["stop_k"] * z == pytest.approx(d["M"] * rm.G_ACC - f_gas, rel=1e-6)
    v_l0 = d["V_L_dead"]
    assert r["p_lower"][-1] == pytest.approx(
        p["p_atm"] * (v_l0 / (v_l0 + d["A_L"] * z)) ** p["k_vol"], rel=1e-9)
    assert r["a"][-1] == pytest.approx(0.0, abs=1e-5)


def test_cross_leakage_conserves_mass():
    # isothermal exponents and a still piston: V_L·dp_L + V_U·dp_U = R·T·(G_L + G_U) = 0
    p = params(cf=0.0, leak_cross_area=1e-6, k_in=1.0, k_out=1.0, k_vol=1.0)
    d = rm.derived(p)
    y = [0.1, 0.0, 3e5, 1.5e5]
    dy = rm.rhs(0.01, y, p)
    v_l, v_u = d["V_L_dead"] + d["A_L"] * 0.1, d["V_U_top"] - d["A_U"] * 0.1
    assert dy[2] < 0 < dy[3]
    assert v_l * dy[2] + v_u * dy[3] == pytest.approx(0.0, abs=1e-12 * v_l * abs(dy[2]))
    g = rm.mass_flow(3e5, 1.5e5, 1e-6, p["T"])  # cf = 1 for leakage
    assert v_l * dy[2] == pytest.approx(-rm.R_GAS * p["T"] * g, rel=1e-12)


def test_rod_leakage_vents_the_upper_chamber():
    p = params(cf=0.0, leak_rod_area=1e-6)
    d = rm.derived(p)
    y = [0.1, 0.0, 1.5e5, 2.0e5]
    dy = rm.rhs(0.01, y, p)
    v_u = d["V_U_top"] - d["A_U"] * 0.1
    g = rm.mass_flow(2.0e5, p["p_atm"], 1e-6, p["T"])
    assert dy[2] == 0.0
    assert dy[3] == pytest.approx(-p["k_out"] * rm.R_GAS * p["T"] * g / v_u, rel=1e-12)


def test_friction_and_coulomb_force():
    p = params(coulomb_force=15.0)
    d = rm.derived(p)
    y = [0.1, 0.5, 2e5, 2e5]
    y_neg = [0.1, -0.5, 2e5, 2e5]
    f_f = (30.0 * 0.5 + 15.0) * math.tanh(0.5 / 1e-3)
    diff = rm.acceleration(y_neg, p) - rm.acceleration(y, p)
    assert diff == pytest.approx(2 * f_f / d["M"])


def test_end_stops():
    p = P0
    d = rm.derived(p)
    base = rm.acceleration([0.1, 0.0, 1e5, 1e5], p)
    # in contact below, entering with v < 0: spring plus damper push up
    a = rm.acceleration([-1e-4, -0.5, 1e5, 1e5], p)
    f_f = 30.0 * 0.5 * math.tanh(-0.5 / 1e-3)
    assert a == pytest.approx(base + (5e6 * 1e-4 + 2000 * 0.5 - f_f) / d["M"])
    # leaving fast: the stop never pulls
    a = rm.acceleration([-1e-5, 2.0, 1e5, 1e5], p)
    assert a == pytest.approx(base - 30.0 * 2.0 * math.tanh(2e3) / d["M"])
    top = rm.acceleration([p["stroke"] + 1e-4, 0.0, 1e5, 1e5], p)
    assert top == pytest.approx(base - 5e6 * 1e-4 / d["M"])


def test_supply_droop_state_and_large_volume_limit():
    p = params(supply_volume=2e-4, supply_area=5e-6)
    y = [0.0, 0.0, 101325.0, 101325.0, p["p_atm"] + p["p_feed"]]
    dy = rm.rhs(0.0, y, p)
    m = rm._Model(p, 0.0)
    _, g_u, g_in = m.valve_flows(0.0, y[2], y[3], y[4])
    assert g_in == g_u > 0  # spool at 0: only the upper chamber is fed
    assert dy[4] == pytest.approx(-rm.R_GAS * p["T"] / 2e-4 * g_in, rel=1e-12)
    # an enormous supply volume is the undrooped model
    t_end = 0.1
    big = rm.solve(params(supply_volume=1e3, supply_area=5e-6), t_end)
    off = rm.solve(P0, t_end)
    assert np.abs(big["z"] - off["z"]).max() < 1e-7
    assert np.abs(big["p_upper"] - off["p_upper"]).max() < 1.0
    assert np.ptp(big["p_supply"]) < 1.0


def test_tube_delay_nothing_arrives_before_tau():
    p = params(tube_delay=True, tube_l=2.0)
    tau = rm.derived(p)["tau"]
    assert tau == pytest.approx(2.0 / 343.2, rel=1e-4)
    r = rm.solve(p, 0.02, sample_dt=1e-4)
    before = r["t"] < tau
    # no gas enters before τ: the chambers only follow the (small) piston motion
    d = rm.derived(p)
    k = p["k_vol"]
    inv_l = r["p_lower"][before] * (d["V_L_dead"] + d["A_L"] * r["z"][before]) ** k
    inv_u = r["p_upper"][before] * (d["V_U_top"] - d["A_U"] * r["z"][before]) ** k
    assert np.ptp(inv_l) / inv_l[0] < 1e-10 and np.ptp(inv_u) / inv_u[0] < 1e-10
    assert r["p_upper"][r["t"] > tau + 3e-3][0] > p["p_atm"] + 1e3
    no = rm.solve(params(tube_l=2.0), 0.02, sample_dt=1e-4)
    assert no["p_upper"][round(tau / 1e-4) - 1] > p["p_atm"] + 1e3
    with pytest.raises(ValueError, match="gv_delayed"):
        rm.rhs(0.1, [0.0, 0.0, 1e5, 1e5], p)


def test_tube_delay_two_routes_agree():
    # method of steps on the dense solver history vs RK4 with a linearly interpolated
    # G_v history: two different routes to the same delay equation. Before the first
    # stop impact the only O(dt) error of the RK4 is the jump of G_ch at t = τ (G_v = 0
    # before 0): ≤ jump·dt/2 ≈ 7e5 Pa/s · 1e-5 s / 2 ≈ 4 Pa; a wrong τ, φ or history
    # would be off by kPa.
    p = params(tube_delay=True, tube_l=2.0)
    t_end = 0.15
    a = rm.solve(p, t_end)
    b = rm.rk4_solve(p, t_end, dt=1e-5)
    assert np.abs(a["z"] - b["z"]).max() < 3e-6
    assert np.abs(a["p_lower"] - b["p_lower"]).max() < 4.0
    assert np.abs(a["p_upper"] - b["p_upper"]).max() < 4.0


def test_solve_is_converged():
    # the reference's own error at its default tolerance is far below what the kernel
    # comparison needs (0.1 mm, hundreds of Pa): check against a 100x tighter solve
    t_end = 0.3
    a = rm.solve(P0, t_end)
    b = rm.solve(P0, t_end, rtol=1e-12, atol=[1e-14, 1e-12, 1e-8, 1e-8])
    assert np.abs(a["z"] - b["z"]).max() < 1e-7
    assert np.abs(a["p_lower"] - b["p_lower"]).max() < 1.0
    assert np.abs(a["p_upper"] - b["p_upper"]).max() < 1.0
    assert np.abs(a["a"] - b["a"]).max() < 0.05


ALL_EFFECTS = dict(leak_cross_area=1e-6, leak_rod_area=1e-6, valve_dead_time=5e-3,
                   coulomb_force=15.0, supply_volume=2e-4, supply_area=5e-6,
                   tube_delay=True, tube_l=2.0)
#: max |default solve − other| over 3 cycles (each with its bottom-stop impacts), measured:
#: default rig z 1.8e-8 m, v 7.4e-6 m/s, p 0.093 Pa, a 5.3e-3 m/s², stop-event times
#: 5.3e-9 s (the same against DOP853 at rtol 1e-12 and against Radau at rtol 1e-10);
#: all effects on z 1.5e-9, v 5.6e-7, p 3.8e-3, a 4.2e-4, events 1.3e-9. Allowed: 3x.
CONVERGED_TOL = {
    "default": dict(z=5e-8, v=2.2e-5, p=0.28, a=0.016, t_event=1.6e-8),
    "all_effects": dict(z=4.6e-9, v=1.7e-6, p=0.012, a=1.3e-3, t_event=4e-9),
}


@pytest.mark.parametrize("case", list(CONVERGED_TOL))
@pytest.mark.parametrize("other", ["DOP853 rtol 1e-12", "Radau rtol 1e-10"])
def test_solve_is_converged_through_impacts(case, other):
    """Through 3 cycles (the stop impacts, contact events and, with all effects, the
    delay's method of steps), the default solve against a 100x tighter one and against
    a different method: the reference's own error is far below the kernel's tolerances
    of test_independent.py (1e-9 .. 5e-6 m there)."""
    p = P0 if case == "default" else params(**ALL_EFFECTS)
    t_end = round(3 / p["frequency"], 3)
    a = rm.solve(p, t_end)
    if other.startswith("DOP853"):
        n_p = 3 if case == "all_effects" else 2
        b = rm.solve(p, t_end, rtol=1e-12, atol=[1e-14, 1e-12] + [1e-8] * n_p)
    else:
        b = rm.solve(p, t_end, method="Radau", rtol=1e-10)
    tl = CONVERGED_TOL[case]
    assert np.abs(a["z"] - b["z"]).max() < tl["z"]
    assert np.abs(a["v"] - b["v"]).max() < tl["v"]
    for k in ("p_lower", "p_upper"):
        assert np.abs(a[k] - b[k]).max() < tl["p"], k
    assert np.abs(a["a"] - b["a"]).max() < tl["a"]
    ea, eb = a["stop_events"], b["stop_events"]
    assert len(ea) == len(eb) >= 3 and [e[2] for e in ea] == [e[2] for e in eb]
    assert max(abs(x[0] - y[0]) for x, y in zip(ea, eb)) < tl["t_event"]


def test_solve_output_layout():
    r = rm.solve(params(supply_volume=2e-4, supply_area=5e-6), 0.05, sample_dt=1e-3)
    assert r["t"].shape == (51,) and r["t"][0] == 0.0
    assert r["t"][-1] == pytest.approx(0.05)
    for k in ("z", "v", "a", "p_lower", "p_upper", "spool", "command", "p_supply"):
        assert r[k].shape == r["t"].shape
    assert rm.solve(P0, 0.01)["p_supply"] is None
    assert r["command"][0] == 1.0 and r["spool"][0] == 0.0 and r["z"][0] == 0.0
    assert r["a"][0] == pytest.approx(-rm.G_ACC)
    with pytest.raises(ValueError, match="multiple"):
        rm.solve(P0, 0.0105)
