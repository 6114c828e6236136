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


def test_default_dt_within_0p81_um_of_dt_over_8_over_13_cycles():
    """The step plan keeps the default step accurate: at DEFAULT_DT = 1/3000 s the
    default rig is 2.67e-7 m from the run at DEFAULT_DT/8 and 2.69e-7 m from the fine
    one over 13 cycles (measured on the kernel that also cuts at the leaks' and the
    delayed flow's switches, takes a reversal before any other switch and grades the
    sub-steps where a passage opens; 3x allowed). At 2e-4 before those it was 1.8e-7 m,
    at 1e-4 before the contact sub-steps 1.6e-7 m; before steps were cut at the RHS
    switches, graded toward port openings and stop entries located on a free-flight
    step, dt = 1e-4 was 12 µm off."""
    p = jbr.Params()
    tr = jbr.simulate(p)
    assert tr.dt == DEFAULT_DT == 1 / 3000
    ref = jbr.simulate(p, dt=DEFAULT_DT / 8)
    assert tr.t.shape == ref.t.shape
    assert np.max(np.abs(tr.z - ref.z)) < 8.1e-7
    assert np.max(np.abs(tr.z - _default_fine().z)) < 8.1e-7


#: RMS error of z over 13 cycles of the default rig against dt = 1e-4/128, measured at
#: each dt of test_error_falls_with_dt_on_the_full_model
FULL_MODEL_RMS = {2e-4: 2.07e-08, 1e-4: 9.03e-09, 5e-5: 4.10e-09, 2.5e-5: 1.55e-09,
                  1.25e-5: 8.54e-10, 6.25e-6: 7.43e-11}


def test_error_falls_with_dt_on_the_full_model():
    """On the full default rig the RHS keeps state-dependent kinks and jumps that a
    step is cut at only once: where two fall in one step (at dt ≤ 2.5e-5 the tube's
    Re = 2300 jump and the valve's r_lin kink, microseconds apart beside a flow
    reversal, a debug trace of the cuts showed), the second is straddled. So
    fixed-step RK4 is not fourth order there. Measured (FULL_MODEL_RMS): the RMS error
    falls 278x from 2e-4 to 6.25e-6 s, monotonically, flattest from 2.5e-5 to 1.25e-5
    (1.8x). The kernel before the leaks' and the delayed flow's switches, the
    reversals' precedence and the opening sub-steps fell 746x (5.73e-8 at 2e-4, the
    same fine end): its coarse end was 2.8x worse, and now it falls 278x. The kernel
    before the contact sub-steps and the reversal cut had the same fine end (8.99e-10
    at 1.25e-5, 7.60e-11 at 6.25e-6) and a coarse end 20x worse (4.24e-7 at 2e-4).
    Each error may be at most 3x its measured value, and the fall at least 2/3 of the
    measured one."""
    ref = _default_fine()
    dts = sorted(FULL_MODEL_RMS, reverse=True)
    errs = np.array([np.sqrt(np.mean((jbr.simulate(jbr.Params(), dt=dt).z - ref.z) ** 2))
                     for dt in dts])
    assert np.all(np.diff(errs) < 0), errs
    assert errs[0] / errs[-1] > 185, errs
    for dt, e in zip(dts, errs):
        assert e <= 3 * FULL_MODEL_RMS[dt], (dt, e)
