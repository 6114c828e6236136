"""Convergence of the kernel's fixed-step RK4 (measured, not assumed)."""

import numpy as np

import jbr
from jbr.simulate import DEFAULT_DT

# A window in which the model's right-hand side is smooth: the spool rests at x = 0
# (dead time), the upper chamber fills choked (p_U < Ω p_s at 100 psig), the lower
# chamber sits in the linear tail near atmosphere, the tube is folded into the virtual
# tube (tube_l = 0, so the Re = 2300 switch of the attenuation is inert) and the piston
# is pressed into its bottom stop without contact damping (stop force −k z, linear).
SMOOTH = dict(valve_dead_time=0.05, tube_l=0.0, lv=1.0, p_feed=jbr.psig(100), stop_c=0.0)


def test_rk4_is_fourth_order_where_the_model_is_smooth():
    p = jbr.Params(**SMOOTH)
    t_end = 0.045
    ref = jbr.simulate(p, t_end=t_end, dt=2e-4 / 64)
    errs = []
    for dt in (2e-4, 1e-4, 5e-5):
        tr = jbr.simulate(p, t_end=t_end, dt=dt)
        errs.append(np.max(np.abs(tr.p_upper - ref.p_upper)))
    ratios = [errs[i] / errs[i + 1] for i in range(len(errs) - 1)]
    # 2^4 = 16 for a fourth-order method
    assert all(12 < r < 21 for r in ratios), (errs, ratios)


def test_default_dt_within_1p5_um_of_dt_over_8_over_13_cycles():
    # measured 4.7e-7 m at DEFAULT_DT = 2.5e-5 s (steps on the valve kinks); 3x allowed
    p = jbr.Params()
    tr = jbr.simulate(p)
    assert tr.dt == DEFAULT_DT
    ref = jbr.simulate(p, dt=DEFAULT_DT / 8)
    assert tr.t.shape == ref.t.shape
    assert np.max(np.abs(tr.z - ref.z)) < 1.5e-6


def test_error_falls_at_least_second_order_on_the_full_model():
    """On the full default rig the RHS keeps state-dependent kinks and jumps (Re = 2300
    in the tube law, the r_lin tail, the G+/G- split, stop exits; the valve law's kinks
    in time are landed on and stop entries split by the kernel), so fixed-step RK4 is
    not fourth order there. Measured: the RMS error of z over 13 cycles falls by a
    least-squares order of 1.96 (2e-4 .. 1.25e-5 s), by 191x over the range."""
    p = jbr.Params()
    ref = jbr.simulate(p, dt=1e-4 / 128)
    dts = np.array([2e-4, 1e-4, 5e-5, 2.5e-5, 1.25e-5])
    errs = np.array([np.sqrt(np.mean((jbr.simulate(p, dt=dt).z - ref.z) ** 2)) for dt in dts])
    order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert order >= 1.8, f"observed order {order:.2f}; RMS errors {errs}"
    assert errs[0] / errs[-1] > 100, errs
