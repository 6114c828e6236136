"""Convergence of the kernel's fixed-step RK4 (measured, not assumed)."""

import functools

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


@functools.cache
def _default_fine() -> jbr.Trajectory:
    """The default rig over 13 cycles at dt = 1e-4/128: 4.8e-9 m from the independent
    reference (tests/reference_model.solve at rtol 1e-12)."""
    return jbr.simulate(jbr.Params(), dt=1e-4 / 128)


def test_default_dt_within_0p48_um_of_dt_over_8_over_13_cycles():
    """The step plan keeps the default step accurate: at DEFAULT_DT = 1e-4 the default
    rig is 1.59e-7 m from the run at DEFAULT_DT/8 and 1.61e-7 m from the fine one over
    13 cycles (measured on the kernel that cuts steps at the friction's reversal and
    sub-steps at the RHS switches; 3x allowed). Before steps were cut at the RHS
    switches, graded toward port openings and stop entries located on a free-flight
    step, dt = 1e-4 was 12 µm off."""
    p = jbr.Params()
    tr = jbr.simulate(p)
    assert tr.dt == DEFAULT_DT == 1e-4
    ref = jbr.simulate(p, dt=DEFAULT_DT / 8)
    assert tr.t.shape == ref.t.shape
    assert np.max(np.abs(tr.z - ref.z)) < 4.8e-7
    assert np.max(np.abs(tr.z - _default_fine().z)) < 4.8e-7


def test_error_falls_faster_than_second_order_on_the_full_model():
    """On the full default rig the RHS keeps state-dependent kinks and jumps that no
    cut removes (the Re = 2300 jump of the tube law is cut at its root, but the stage
    at the cut lies on one side of it for both sub-steps; β|v|·tanh(v/v_eps), whose
    second derivative jumps at v = 0), so fixed-step RK4 is not fourth order there.
    Measured: the RMS error of z over 13 cycles against dt = 1e-4/128 falls by a
    least-squares order of 2.35 from 2e-4 to 6.25e-6 s, by 5501x over the range (on
    the kernel before the reversal and sub-step cuts: 2.57 and 1581x over 2e-4 ..
    1.25e-5; the cuts lower the coarse steps' error most, so the slope is flatter)."""
    ref = _default_fine()
    dts = np.array([2e-4, 1e-4, 5e-5, 2.5e-5, 1.25e-5, 6.25e-6])
    errs = np.array([np.sqrt(np.mean((jbr.simulate(jbr.Params(), dt=dt).z - ref.z) ** 2))
                     for dt in dts])
    order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert order >= 2.15, f"observed order {order:.2f}; RMS errors {errs}"
    assert errs[0] / errs[-1] > 2000, errs
