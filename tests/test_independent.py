"""The compiled kernel against an independent route (tests/reference_model.py).

The reference implements MODEL.md from the text alone, in Python: exact flow
function, ``solve_ivp`` (DOP853, rtol 1e-10) split at every kink of the valve law,
end-stop contacts located by events, the tube delay by the method of steps. Its own
error is up to about 1e-7 m and 1 Pa (test_reference_model.py), so what these tests
see is the kernel's error (physics mismatches plus the discretisation error of
fixed-step RK4 at DEFAULT_DT = 5e-5 s in the kernel's step plan, MODEL.md §7) or,
where that is smaller, the reference's own.

Tolerances are per case, 3x the error measured at this dt (``MEASURED``; issue 12).
Measured on commit 121abcb (DEFAULT_DT 5e-5, steps cut at the RHS switches, graded
toward port openings): the worst are "coulomb_friction" (2.4e-7 m, 1.4 Pa; the
tanh(v/v_eps) turnover at a reversal, which falls 23x from 5e-5 to 2.5e-5 s),
"tube_delay" (2.0e-7 m, 0.93 Pa; the delayed flow read from a history stored at grid
steps and interpolated linearly, O(dt²)), "r_lin1" (1.8e-7 m, 1.2 Pa; ψ ~ √(1 - r)
at equal pressures, a kink no switch covers) and "all_effects" (1.3e-7 m, 0.5 Pa).
In "default", "10psig-8kg", "cross_leakage" and "duty0.65" (1.8e-8 .. 9.2e-8 m) the
figure is the reference's own error at rtol 1e-10: against a solve at rtol 1e-12 the
kernel is 1.0e-8, 3.3e-9, 1.4e-8 and 4.6e-9 m off there. At 2.5e-5 s (the previous
default) the worst was 1.7e-6 m (all_effects); the earlier tolerances of 0.1 mm,
500 Pa, 50 m/s² in contact dated from before stop entries were split.

``test_same_scheme`` is a second, much sharper check: the kernel against the same
RK4 step plan applied to the reference RHS (reference_model.rk4_kink_solve, written
from the plan's description: sub-steps on the valve kinks graded toward each port
opening and on the tube delay's instants, stop entries split on the Hermite
interpolant of a free-flight step, steps cut where a switch of the RHS changes sign,
Re switches refined by Illinois, the delayed flow's left limit in a step's last
stage). The only allowed difference is then the flow table of MODEL.md §4.3
(|Δψ| ≤ 1e-6·C1): measured ≤ 2.2e-9 m, 0.0031 Pa, 2e-4 m/s² (``MEASURED_SAME``), and
the step plans agree step for step (``test_step_plan_matches_the_reference``). Except
with the tube delay ("tube_delay" 1.5e-8 m, 0.07 Pa; "all_effects" 4.8e-9 m, 0.014
Pa): there the Re switch is the delayed flow, linear in time between history points,
so Illinois lands on its root to round-off, and which side of the root the cut falls
decides whether φ's jump (laminar → Blasius) enters the first sub-step's last stage
or the second's first, 0.005-0.016 Pa each time. Kernel and reference fall on
opposite sides at some of these cuts (tube_delay at t = 29.85 ms: nudging the
reference's cut 1e-9 of a step earlier brings it from 0.016 Pa to 1.4e-6 Pa of the
kernel), so those two cases are measured, not held to the table.

``test_metrics_over_13_cycles`` compares the §9 metrics (12 cycles measured from, one
more simulated) of the kernel's default run with the same metrics of the reference's
trajectory (rtol 1e-11, its own stop events and feed mass).

Effect magnitudes: leak areas 1e-6 m² (a 1.1 mm orifice), dead time 5 ms, Coulomb
15 N (a third of M·g), supply 200 cm³ refilled through 5e-6 m², tube delay with 2 m
tubes (τ = 5.8 ms, compared against 2 m tubes without delay). Each moves z by ≥ 9 mm
within three cycles (``test_effect_is_visible`` asserts > 1 mm).
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import jbr
from jbr.simulate import DEFAULT_DT

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reference_model as rm

DT = DEFAULT_DT  # s, the kernel's default RK4 step
SAMPLE_DT = 1e-3  # s
N_CYCLES = 3

#: Measured max |kernel − reference| over the N_CYCLES cycles of each case, at
#: DEFAULT_DT = 5e-5 s in the step plan of commit 121abcb (branch engine2: valve kinks
#: graded, RHS switches cut, stop entries located on a free-flight step, tube-delay
#: instants): z (m), v (m/s), chamber/supply p (Pa), a off the stops and a in stop
#: contact (m/s²). The tolerances are 3x these (TOL_FACTOR), floored at TOL_FLOOR where
#: the measured value is at rounding level.
MEASURED = {
    "default": (1.78e-08, 7.43e-06, 0.129, 5.76e-05, 0.0053),
    "8Hz-2kg": (4e-08, 5.78e-07, 0.0889, 6.85e-05, 2.57e-06),
    "10psig-8kg": (7.33e-08, 4.66e-05, 0.406, 7.37e-05, 0.0281),
    "iso6358-b0.3": (8.05e-09, 6.3e-07, 0.0305, 1.29e-05, 0.000634),
    "cross_leakage": (9.24e-08, 5.9e-05, 0.823, 0.000425, 0.0457),
    "rod_leakage": (3.27e-08, 9.34e-06, 0.325, 0.000166, 0.008),
    "valve_dead_time": (6.27e-08, 3.08e-05, 0.428, 0.000209, 0.0219),
    "coulomb_friction": (2.44e-07, 0.000121, 1.38, 0.000703, 0.0596),
    "supply_droop": (1.02e-08, 2.21e-06, 0.0522, 2.42e-05, 0.00184),
    "tube_delay": (1.98e-07, 0.000127, 0.932, 0.000504, 0.088),
    "all_effects": (1.33e-07, 8.5e-06, 0.501, 0.00168, 0.00118),
    "duty0.65": (2.64e-08, 8.31e-07, 0.0461, 2.36e-05, 8.54e-06),
    "18Hz-restart": (1.81e-09, 8.63e-08, 0.00712, 8.37e-06, 4.6e-06),
    "fric_alpha0.7": (2.13e-08, 6.52e-06, 0.131, 6.54e-05, 0.00646),
    "r_lin1": (1.81e-07, 8.06e-05, 1.21, 0.00059, 0.0575),
    "iso6358-leaks": (2.34e-08, 3.66e-06, 0.0754, 4.26e-05, 0.00252),
    "geometry": (5.89e-09, 2.01e-07, 0.0559, 3.92e-05, 3.67e-06),
    "polytropic": (2.8e-08, 1.15e-05, 0.22, 0.000111, 0.00982),
}
#: The same against reference_model.rk4_kink_solve (the kernel's step plan on the
#: reference RHS), same dt and commit: z, v, p, a. What is left is the flow table of
#: §4.3 (|Δψ| ≤ 1e-6·C1), and with the tube delay the side of the delayed-flow Re
#: switch's root each cut falls on (module docstring).
MEASURED_SAME = {
    "default": (8.35e-10, 1.79e-08, 0.00116, 1.59e-05),
    "8Hz-2kg": (6.97e-10, 1.76e-08, 0.00113, 8.78e-07),
    "10psig-8kg": (5.22e-10, 3.35e-07, 0.0029, 0.000203),
    "iso6358-b0.3": (6.14e-10, 1.67e-07, 0.00242, 0.000162),
    "cross_leakage": (7.94e-10, 1.24e-07, 0.00166, 9.35e-05),
    "rod_leakage": (9.19e-10, 7.09e-08, 0.00149, 6.05e-05),
    "valve_dead_time": (8.36e-10, 1.73e-08, 0.00111, 1.61e-05),
    "coulomb_friction": (7.99e-10, 1.79e-07, 0.00236, 0.000132),
    "supply_droop": (6.76e-10, 6.59e-08, 0.00134, 6.35e-05),
    "tube_delay": (1.48e-08, 1.23e-05, 0.0718, 0.00848),
    "all_effects": (4.78e-09, 1e-06, 0.0136, 0.000715),
    "duty0.65": (2.15e-09, 1.59e-08, 0.00156, 7.11e-07),
    "18Hz-restart": (6.2e-11, 5.4e-09, 0.000402, 4.42e-07),
    "fric_alpha0.7": (8.87e-10, 3.63e-08, 0.00122, 3.1e-05),
    "r_lin1": (9.16e-10, 2.05e-08, 0.00129, 1.76e-05),
    "iso6358-leaks": (7.77e-10, 1.51e-07, 0.00311, 0.000104),
    "geometry": (1.04e-09, 1.76e-08, 0.00186, 1.16e-06),
    "polytropic": (8.46e-10, 1.75e-07, 0.00287, 0.000148),
}
TOL_FACTOR = 3.0
TOL_FLOOR = dict(z=1e-9, v=1e-6, p=0.01, a_free=1e-4, a_contact=1e-4)
TOL_FLOOR_SAME = dict(z=1e-10, v=1e-8, p=1e-3, a=1e-6)


def tol(name: str) -> dict[str, float]:
    """Per-case tolerances against the reference: 3x the measured error."""
    keys = ("z", "v", "p", "a_free", "a_contact")
    return {k: max(TOL_FACTOR * m, TOL_FLOOR[k]) for k, m in zip(keys, MEASURED[name])}


def tol_same(name: str) -> dict[str, float]:
    keys = ("z", "v", "p", "a")
    return {k: max(TOL_FACTOR * m, TOL_FLOOR_SAME[k]) for k, m in zip(keys, MEASURED_SAME[name])}


#: name -> (Params changes, the changes that switch the case's effect off or None)
CASES: dict[str, tuple[dict, dict | None]] = {
    "default": ({}, None),
    "8Hz-2kg": (dict(frequency=8.0, m_load=2.0), None),
    "10psig-8kg": (dict(p_feed=jbr.psig(10), m_load=8.0), None),
    "iso6358-b0.3": (dict(flow_law="iso6358", iso_b=0.3), dict(flow_law="nozzle")),
    "cross_leakage": (dict(leak_cross_area=1e-6), dict(leak_cross_area=0.0)),
    "rod_leakage": (dict(leak_rod_area=1e-6), dict(leak_rod_area=0.0)),
    "valve_dead_time": (dict(valve_dead_time=5e-3), dict(valve_dead_time=0.0)),
    "coulomb_friction": (dict(coulomb_force=15.0), dict(coulomb_force=0.0)),
    "supply_droop": (dict(supply_volume=2e-4, supply_area=5e-6),
                     dict(supply_volume=0.0, supply_area=0.0)),
    "tube_delay": (dict(tube_delay=True, tube_l=2.0), dict(tube_delay=False)),
    "all_effects": (dict(leak_cross_area=1e-6, leak_rod_area=1e-6, valve_dead_time=5e-3,
                         coulomb_force=15.0, supply_volume=2e-4, supply_area=5e-6,
                         tube_delay=True, tube_l=2.0),
                    dict(leak_cross_area=0.0, leak_rod_area=0.0, valve_dead_time=0.0,
                         coulomb_force=0.0, supply_volume=0.0, supply_area=0.0,
                         tube_delay=False)),
}
# cases the kernel was never compared on before (issue 12): the duty, a spool that
# restarts mid-travel (f above 1/(2 spool_time) = 16.7 Hz), the friction power law, no
# linear flow tail (r_lin = 1), ISO 6358 with both leaks, a different rig geometry and
# other polytropic exponents
CASES.update({
    "duty0.65": (dict(duty=0.65), None),
    "18Hz-restart": (dict(frequency=18.0, m_load=1.0, p_feed=jbr.psig(60)), None),
    "fric_alpha0.7": (dict(fric_alpha=0.7), None),
    "r_lin1": (dict(r_lin=1.0), None),
    "iso6358-leaks": (dict(flow_law="iso6358", iso_b=0.35, leak_cross_area=1e-6,
                           leak_rod_area=8e-7), None),
    "geometry": (dict(bore=0.0635, n_rods=1, rod_d=0.0127, stroke=0.25, tube_d=0.0078,
                      tube_l=1.0, port_d=0.005, z0_lower=0.008, z0_upper=0.004), None),
    "polytropic": (dict(k_in=1.3, k_out=1.1, k_vol=1.35), None),
})
EFFECT_CASES = [k for k, (_, off) in CASES.items() if off is not None]


def _params(name: str) -> jbr.Params:
    return jbr.Params(**CASES[name][0])


def _t_end(p: jbr.Params) -> float:
    """About N_CYCLES cycles, on the sample grid."""
    return round(N_CYCLES / p.frequency / SAMPLE_DT) * SAMPLE_DT


@functools.cache
def _kernel(name: str) -> Any:
    p = _params(name)
    return jbr.simulate(p, t_end=_t_end(p), dt=DT, sample_dt=SAMPLE_DT)


@functools.cache
def _reference(name: str) -> dict:
    p = _params(name)
    return rm.solve(p.to_dict(), _t_end(p), sample_dt=SAMPLE_DT)


@functools.cache
def _reference_rk4(name: str) -> dict:
    p = _params(name)
    return rm.rk4_kink_solve(p.to_dict(), _t_end(p), dt=DT, sample_dt=SAMPLE_DT)


def _contact(p: jbr.Params, *zs: np.ndarray) -> np.ndarray:
    mask = np.zeros(zs[0].shape, bool)
    for z in zs:
        mask |= (z < 0.0) | (z > p.stroke)
    return mask


def _worst(name: str, key: str, kern: np.ndarray, ref: np.ndarray,
           t: np.ndarray) -> str:
    d = np.abs(np.asarray(kern) - np.asarray(ref))
    i = int(np.argmax(d))
    return f"{name}: max |Δ{key}| = {d[i]:.3g} at t = {t[i]:.3f} s"


cases = pytest.mark.parametrize("name", list(CASES))


def test_default_params_agree():
    ours = rm.default_params()
    theirs = jbr.Params().to_dict()
    assert set(ours) == set(theirs)
    for k, v in ours.items():
        if isinstance(v, float):
            assert theirs[k] == pytest.approx(v, rel=1e-15), k
        else:
            assert theirs[k] == v, k


@cases
def test_trajectory_layout(name):
    p = _params(name)
    k, r = _kernel(name), _reference(name)
    n = round(_t_end(p) / SAMPLE_DT) + 1
    assert k.t.shape == (n,) and r["t"].shape == (n,)
    np.testing.assert_allclose(k.t, np.arange(n) * SAMPLE_DT, rtol=0, atol=1e-12)
    for key in ("z", "v", "a", "p_lower", "p_upper", "spool", "command"):
        assert getattr(k, key).shape == (n,), key
    droop = p.supply_volume > 0
    assert (k.p_supply is not None) == droop
    if droop:
        assert k.p_supply.shape == (n,)


@cases
def test_spool_and_command(name):
    # both are closed-form functions of time (§3): they must agree to round-off,
    # except the command exactly on an edge sample, where t mod (1/f) rounds either way
    p = _params(name)
    k, r = _kernel(name), _reference(name)
    np.testing.assert_allclose(k.spool, r["spool"], rtol=0, atol=1e-9)
    period = 1.0 / p.frequency
    phase = np.mod(k.t, period)
    edge = (np.minimum(phase, period - phase) < 1e-9) | (
        np.abs(phase - p.duty * period) < 1e-9)
    assert np.array_equal((k.command > 0.5)[~edge], (r["command"] > 0.5)[~edge])


@cases
def test_position_and_velocity(name):
    k, r, tl = _kernel(name), _reference(name), tol(name)
    assert np.abs(k.z - r["z"]).max() <= tl["z"], _worst(name, "z", k.z, r["z"], k.t)
    assert np.abs(k.v - r["v"]).max() <= tl["v"], _worst(name, "v", k.v, r["v"], k.t)


@cases
def test_pressures(name):
    k, r = _kernel(name), _reference(name)
    pairs = [("p_lower", k.p_lower, r["p_lower"]), ("p_upper", k.p_upper, r["p_upper"])]
    if r["p_supply"] is not None:
        pairs.append(("p_supply", k.p_supply, r["p_supply"]))
    for key, a, b in pairs:
        assert np.abs(a - b).max() <= tol(name)["p"], _worst(name, key, a, b, k.t)


@cases
def test_acceleration(name):
    p = _params(name)
    k, r = _kernel(name), _reference(name)
    contact = _contact(p, k.z, r["z"])
    d = np.abs(k.a - r["a"])
    tl = tol(name)
    for where, mask, t_ in (("off the stops", ~contact, tl["a_free"]),
                            ("in stop contact", contact, tl["a_contact"])):
        dm = np.where(mask, d, 0.0)
        assert dm.max() <= t_, _worst(name, f"a {where}", dm, 0 * dm, k.t)
    # and the peaks the mixing metrics are built from
    t_peak = max(tl["a_free"], tl["a_contact"])
    assert k.a.max() == pytest.approx(r["a"].max(), abs=t_peak)
    assert k.a.min() == pytest.approx(r["a"].min(), abs=t_peak)


@cases
def test_same_scheme(name):
    """Kernel vs the same fixed-step RK4 on the reference RHS: physics only."""
    k, q, ts = _kernel(name), _reference_rk4(name), tol_same(name)
    checks = [("z", k.z, q["z"], ts["z"]), ("v", k.v, q["v"], ts["v"]),
              ("p_lower", k.p_lower, q["p_lower"], ts["p"]),
              ("p_upper", k.p_upper, q["p_upper"], ts["p"]),
              ("a", k.a, q["a"], ts["a"])]
    if q["p_supply"] is not None:
        checks.append(("p_supply", k.p_supply, q["p_supply"], ts["p"]))
    bad = [_worst(name, key, a, b, k.t) for key, a, b, tol in checks
           if not np.abs(a - b).max() <= tol]
    assert not bad, "; ".join(bad)


@cases
def test_step_plan_matches_the_reference(name):
    """The kernel's step plan (Trajectory.step_plan) counts what rk4_kink_solve does on
    the reference RHS: the same sub-steps on known instants, stop-entry splits and
    switch cuts (measured equal in every case; with the tube delay and no valve dead
    time, τ is both the delay's start and the delayed spool's first start, and is landed
    on once)."""
    got, want = _kernel(name).step_plan, _reference_rk4(name)["step_plan"]
    assert got["switch_splits"] == want["switch_splits"] > 0
    assert got["contact_splits"] == want["contact_splits"] >= 1
    assert got["kink_substeps"] == want["kink_substeps"]


#: max |Δz| (m) against the tight reference over the 3 cycles, step_plan="grid" at
#: dt/4 and the default plan at dt (measured on 39c3568+: default 3.84e-8 and 1.78e-8,
#: all effects 3.74e-7 and 1.33e-7; the grid at dt itself: 5.7e-7 and 1.5e-5)
GRID_MEASURED = {"default": (3.84e-8, 1.78e-8), "all_effects": (3.74e-7, 1.33e-7)}


@pytest.mark.parametrize("name", list(GRID_MEASURED))
def test_the_plain_grid_converges_and_the_step_plan_is_what_buys_the_accuracy(name):
    """step_plan="grid" is the textbook RK4 (no cut but the stop entries): it converges
    to the reference as dt shrinks, and at the default dt it is far further from it
    than the §7 step plan (measured 32x for the default rig, 113x with all effects),
    because its steps straddle the valve law's kinks."""
    p, ref = _params(name), _reference(name)
    err = {}
    for plan, dt in (("grid", DT), ("grid", DT / 2), ("grid", DT / 4), ("kinks", DT)):
        k = jbr.simulate(p, t_end=_t_end(p), dt=dt, sample_dt=SAMPLE_DT, step_plan=plan)
        assert k.step_plan["plan"] == plan
        if plan == "grid":
            assert k.step_plan["kink_substeps"] == k.step_plan["switch_splits"] == 0
            assert k.step_plan["contact_splits"] >= 1  # stop entries are still split
        err[plan, dt] = np.abs(k.z - ref["z"]).max()
    assert err["grid", DT] > err["grid", DT / 2] > err["grid", DT / 4]
    grid_quarter, kinks = GRID_MEASURED[name]
    assert err["grid", DT / 4] <= TOL_FACTOR * grid_quarter, err
    assert err["kinks", DT] <= TOL_FACTOR * kinks, err
    assert err["grid", DT] > 10 * err["kinks", DT], err


@pytest.mark.parametrize("name", EFFECT_CASES)
def test_effect_is_visible(name):
    # the case would test nothing if its effect were within the tolerance
    _on, off = CASES[name]
    p_off = _params(name).replace(**off)
    base = rm.solve(p_off.to_dict(), _t_end(p_off), sample_dt=SAMPLE_DT)
    # (1 mm: far above the old 0.1 mm tolerance, let alone the µm ones now)
    assert np.abs(_reference(name)["z"] - base["z"]).max() > 1e-3
    # ... and the kernel sees it too, not only the reference
    k_off = jbr.simulate(p_off, t_end=_t_end(p_off), dt=DT, sample_dt=SAMPLE_DT)
    assert np.abs(_kernel(name).z - k_off.z).max() > 1e-3


# ----------------------------------------------------------------- §9 metrics, 13 cycles
N_CYCLES_METRICS = 12  # the metrics' cycles; the runs go one cycle further (§9)
_STOP_KIND = {"bottom": 0, "bottom exit": 1, "top": 2, "top exit": 3}


@functools.cache
def _metrics_pair(name: str) -> tuple[jbr.Metrics, jbr.Metrics]:
    """§9 metrics of the kernel's default run and of the reference's, 13 cycles each."""
    p = _params(name)
    t_end = round((N_CYCLES_METRICS + 1) / p.frequency / SAMPLE_DT) * SAMPLE_DT
    k = jbr.simulate(p, t_end=t_end)
    r = rm.solve(p.to_dict(), t_end, sample_dt=SAMPLE_DT, rtol=1e-11, supply_mass=True)
    ev = r["stop_events"]
    tr = jbr.Trajectory(
        t=r["t"], z=r["z"], v=r["v"], a=r["a"], p_lower=r["p_lower"], p_upper=r["p_upper"],
        spool=r["spool"], command=r["command"], params=p, p_supply=r["p_supply"],
        m_supply=r["m_supply"],
        stop_events=_stop_events(ev))
    return (jbr.metrics(k, n_cycles=N_CYCLES_METRICS),
            jbr.metrics(tr, n_cycles=N_CYCLES_METRICS))


def _stop_events(ev: list) -> Any:
    from jbr.simulate import StopEvents

    return StopEvents([e[0] for e in ev], [e[1] for e in ev], [_STOP_KIND[e[2]] for e in ev])


#: §9 metrics over 12 measured-from cycles (13 simulated), kernel at DEFAULT_DT vs the
#: reference at rtol 1e-11, |kernel - reference| per case, measured on 8993b87 (kernel
#: as 9b24000): a_up, a_down, a_mix (m/s²), amplitude, z_mean (m), impact speeds
#: bottom and top (m/s), spread (m/s², the a_mix spread), air mass (relative). Impact
#: counts and the steady class agree in every case. The tolerance is 3x each, with a
#: floor far below every other case's figure (METRIC_FLOOR) where a case measured 0 or
#: next to it (no top impacts; the 10 psig case's tiny motion).
METRIC_FIELDS = ("a_up", "a_down", "a_mix", "amplitude", "z_mean", "impact_speed_bottom",
                 "impact_speed_top", "spread")
METRIC_MEASURED = {
    "default": (1.1e-05, 1.8e-06, 1.8e-06, 2e-09, 2.6e-09, 3.7e-08, 0, 2e-07, 9.5e-09),
    "8Hz-2kg": (2.9e-05, 5.7e-06, 5.7e-06, 4.6e-09, 4.2e-09, 2.3e-07, 0, 9.3e-08, 1.3e-08),
    "10psig-8kg": (4.1e-08, 2.1e-08, 2.1e-08, 2.6e-13, 5.6e-14, 0, 0, 1.3e-08, 1.1e-08),
    "iso6358-b0.3": (6.5e-06, 9.4e-07, 9.4e-07, 6.5e-10, 9.2e-10, 2.5e-08, 0, 1.7e-08, 6.6e-09),
    "cross_leakage": (3.6e-05, 6.5e-05, 6.5e-05, 1.5e-08, 8.3e-09, 5.7e-08, 0, 6.5e-07, 1.5e-07),
    "rod_leakage": (9.6e-05, 2.1e-06, 2.1e-06, 2.3e-10, 8.9e-10, 2.7e-06, 0, 3.2e-07, 1.5e-07),
    "valve_dead_time": (3e-06, 1.9e-06, 1.9e-06, 2.3e-09, 2.8e-09, 2.3e-07, 0, 5.2e-08, 4.8e-08),
    "coulomb_friction": (0.00024, 5.3e-05, 5.3e-05, 3.3e-08, 3.3e-08, 6.6e-07, 0, 2e-06, 1.8e-07),
    "supply_droop": (6.4e-06, 1.1e-06, 1.1e-06, 3.8e-09, 3.1e-09, 6.1e-08, 0, 1.2e-07, 1.2e-08),
    "tube_delay": (0.00052, 3.2e-05, 3.2e-05, 7.8e-08, 3.1e-08, 6.8e-06, 0, 5.9e-07, 8.4e-07),
    "all_effects": (6.9e-05, 4e-05, 4e-05, 3.7e-08, 1.8e-08, 6.1e-07, 0, 5.9e-06, 2.9e-07),
    "duty0.65": (4.5e-06, 6.6e-05, 6.6e-05, 1.1e-08, 5.2e-09, 0, 9.6e-10, 1.1e-06, 7.9e-08),
    "18Hz-restart": (1.9e-05, 2.5e-06, 1.9e-05, 5.3e-09, 2.5e-09, 3.4e-06, 0, 3e-06, 7.1e-08),
    "fric_alpha0.7": (3.7e-05, 2.6e-07, 2.6e-07, 3.6e-09, 1.9e-09, 3.1e-07, 0, 3.2e-08, 4.1e-08),
    "r_lin1": (5.7e-06, 3.4e-06, 3.4e-06, 9.3e-09, 8.2e-09, 8.1e-07, 0, 8.5e-08, 7.9e-08),
    "iso6358-leaks": (2.7e-05, 7.1e-07, 7.1e-07, 2e-09, 1.4e-09, 1.1e-06, 0, 2.8e-06, 3e-08),
    "geometry": (6.8e-06, 1.6e-06, 1.6e-06, 7e-10, 1e-09, 6.3e-07, 0, 1.1e-06, 4.9e-08),
    "polytropic": (3.6e-05, 2.5e-06, 2.5e-06, 1.4e-09, 2.4e-09, 2.1e-07, 0, 1.6e-08, 1.3e-08),
}
METRIC_FLOOR = dict(a_up=1e-7, a_down=1e-7, a_mix=1e-7, amplitude=1e-12, z_mean=1e-12,
                    impact_speed_bottom=1e-9, impact_speed_top=1e-9, spread=1e-9,
                    air_rel=1e-9)


def metric_tol(name: str) -> dict[str, float]:
    measured = dict(zip((*METRIC_FIELDS, "air_rel"), METRIC_MEASURED[name]))
    return {f: max(TOL_FACTOR * v, METRIC_FLOOR[f]) for f, v in measured.items()}


@cases
def test_metrics_over_13_cycles(name):
    k, r = _metrics_pair(name)
    tol_ = metric_tol(name)
    bad = [f"{f}: kernel {getattr(k, f):.6g}, reference {getattr(r, f):.6g}"
           for f in METRIC_FIELDS if not abs(getattr(k, f) - getattr(r, f)) <= tol_[f]]
    for f in ("impacts_bottom", "impacts_top", "steady"):
        if getattr(k, f) != getattr(r, f):
            bad.append(f"{f}: kernel {getattr(k, f)}, reference {getattr(r, f)}")
    if not abs(k.air_mass - r.air_mass) <= tol_["air_rel"] * abs(r.air_mass):
        bad.append(f"air_mass: kernel {k.air_mass:.6g}, reference {r.air_mass:.6g}")
    assert not bad, f"{name}: " + "; ".join(bad)


@pytest.mark.parametrize("name", ["default", "valve_dead_time", "18Hz-restart", "geometry",
                                  "duty0.65"])
def test_kernel_lands_on_the_reference_kinks(name):
    """The instants the kernel cuts steps at (MODEL.md §7) are the reference's valve-law
    kinks, found independently (SpoolSchedule.kinks), less the command edges that only
    the dead time separates from a spool start."""
    from jbr.simulate import pack_params

    p = _params(name)
    t_end = 1.0
    got = jbr._core.valve_kink_times(pack_params([p]), t_end)
    m = rm._Model(p.to_dict(), t_end)
    starts = set(m.sched.starts)
    want = np.array(sorted({k for k in m.sched.kinks(p.to_dict())
                            if 0.0 <= k <= t_end and (k in starts or k not in set(m.sched.edges))}))
    # the reference's set can hold one instant twice, in two roundings
    want = want[np.append(True, np.diff(want) > 1e-12)]
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
