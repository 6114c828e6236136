"""Conservation laws of the chamber model (MODEL.md §6, §8), through the kernel's RHS."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jbr
from jbr.simulate import rhs

CLOSED_X = 8.5e-3  # Table 3-2: both passages closed for 8.35 <= x < 8.65 mm


def volumes(p: jbr.Params, z: float):
    a_l = math.pi * p.bore**2 / 4
    a_u = a_l - p.n_rods * math.pi * p.rod_d**2 / 4
    vt = math.pi * p.tube_d**2 / 4 * (p.tube_l + p.lv)
    return a_l, a_u, a_l * (p.z0_lower + z) + vt, a_u * (p.z0_upper + p.stroke - z) + vt


@given(
    z=st.floats(0.0, 0.3048),
    pl=st.floats(1.2e5, 8e5),
    pu=st.floats(1.2e5, 8e5),
    k=st.floats(1.0, 1.4),
    area=st.floats(1e-8, 1e-5),
    law=st.sampled_from(["nozzle", "iso6358"]),
)
def test_cross_leakage_conserves_mass_with_piston_held(z, pl, pu, k, area, law):
    # Chamber mass is p V / (R T). The polytropic split k_in G+ - k_out G- only keeps
    # that sum exact when k_in = k_out (the model's T is constant), so both are set
    # to k here; the leak flow itself leaves one chamber and enters the other.
    p = jbr.Params(leak_cross_area=area, k_in=k, k_out=k, flow_law=law)
    _, _, vl, vu = volumes(p, z)
    d = rhs(p, (z, 0.0, pl, pu), CLOSED_X)
    dm = (d[2] * vl + d[3] * vu) / (jbr.params.R_AIR * p.T)
    scale = (abs(d[2]) * vl + abs(d[3]) * vu) / (jbr.params.R_AIR * p.T)
    assert abs(dm) <= 1e-12 * scale + 1e-300
    if pl != pu:
        assert np.sign(d[2]) == -np.sign(pl - pu)  # the leak drains the higher side


@given(
    z=st.floats(0.0, 0.3048),
    v=st.floats(-3.0, 3.0),
    pl=st.floats(1.2e5, 8e5),
    pu=st.floats(1.2e5, 8e5),
    kv=st.floats(1.0, 1.4),
)
def test_closed_chambers_are_polytropic(z, v, pl, pu, kv):
    # d/dt (p V^k_vol) = V^k (dp/dt + k p/V dV/dt) = 0 with passages closed, no leakage
    p = jbr.Params(k_vol=kv)
    a_l, a_u, vl, vu = volumes(p, z)
    d = rhs(p, (z, v, pl, pu), CLOSED_X)
    for dp, pp, vol, dvol in ((d[2], pl, vl, a_l * v), (d[3], pu, vu, -a_u * v)):
        assert abs(dp + kv * pp / vol * dvol) <= 1e-12 * (abs(dp) + abs(kv * pp / vol * dvol)) + 1e-6


def test_closed_chambers_integrated_keep_pv_k():
    """Integrate the kernel RHS with the spool parked closed: p V^k_vol stays put while
    the piston moves (a check on the whole chamber + piston coupling)."""
    from scipy.integrate import solve_ivp

    p = jbr.Params(k_vol=1.3)
    y0 = [0.1, 0.5, 3e5, 2e5]

    def f(t, y):
        return rhs(p, y, CLOSED_X)[:4]

    sol = solve_ivp(f, (0, 0.2), y0, rtol=1e-11, atol=1e-12, dense_output=True)
    ts = np.linspace(0, 0.2, 50)
    z, _, pl, pu = sol.sol(ts)
    _, _, vl, vu = volumes(p, z)
    assert np.ptp(z) > 0.01  # it really moved
    for inv in (pl * vl**1.3, pu * vu**1.3):
        np.testing.assert_allclose(inv, inv[0], rtol=1e-8)


@pytest.mark.parametrize("y", [(0.05, 0.0, 1.5e5, 1.5e5, 2.0e5),    # refill and draw
                               (0.10, 0.8, 2.9e5, 1.2e5, 2.95e5),   # near the regulator
                               (0.02, -1.0, 1.1e5, 3.2e5, 3.05e5)])  # back-flow, p_U > p_s
def test_supply_droop_rhs_balances_refill_and_draw(y):
    """dp_s/dt of the kernel against the independent reference's right-hand side
    (tests/reference_model.py: its own flow law, passages and regulator refill), with
    the spool resting at x = 0 (upper chamber fed from the supply, lower exhausting)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import reference_model as rm

    p = jbr.Params(supply_volume=2e-4, supply_area=5e-6)
    # t = 0.15 s: DOWN since 0.094 s, the spool back at x = 0 since 0.124 s
    t = 0.15
    assert rm.spool_position(t, p.to_dict()) == 0.0
    want = rm.rhs(t, y, p.to_dict())
    got = rhs(p, y, 0.0)
    # the kernel's ψ table is within 1e-6·C1 of the exact law the reference evaluates;
    # measured: 2.8e-8 relative at most; 1e-7 allowed
    assert got[4] == pytest.approx(want[4], rel=1e-7)
    assert got[2:4] == pytest.approx(want[2:4], rel=1e-7)
