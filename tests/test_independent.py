"""The compiled kernel against an independent route (tests/reference_model.py).

The reference implements MODEL.md from the text alone, in Python: exact flow
function, ``solve_ivp`` (DOP853, rtol 1e-10) split at every kink of the valve law,
end-stop contacts located by events, the tube delay by the method of steps. Its own
error is up to about 1e-7 m and 1 Pa (test_reference_model.py), so what these tests
see is the kernel's error (physics mismatches plus the discretisation error of
fixed-step RK4 at DEFAULT_DT = 1/3000 s in the kernel's step plan, MODEL.md §7) or,
where that is smaller, the reference's own.

Tolerances are per case, 3x the error measured at this dt (``MEASURED``; issue 12),
printed by tests/measure_tolerances.py. Measured at DEFAULT_DT = 1/3000 s on the kernel
that also takes steps on an end stop, and where the friction turns, as equal
sub-steps, cuts steps at the valve flows', the leaks' and the delayed valve flow's
reversals (graded toward them, before any other switch), grades the sub-steps on the
open side of an instant where a passage opens or closes, and reads the tube delay's
flow from a history of the pressures: the worst are "rod_leakage" (6.2e-7 m, 3.8 Pa)
and "all_effects", "8Hz-2kg", "iso6358-b0.3" (3.7e-7 .. 2.0e-7 m). At the previous 2e-4
s (without the leaks' and the delayed flow's switches and the opening sub-steps) the
worst was 3.2e-7 m (cross_leakage); at 1e-4 s (without the contact sub-steps and the
reversal cut) 5.2e-7 m (Coulomb friction); at 5e-5 s before that, 2.4e-7 m; the
earlier tolerances of 0.1 mm, 500 Pa, 50 m/s² in contact dated from before stop
entries were split.

``test_same_scheme`` is a second, much sharper check: the kernel against the same
RK4 step plan applied to the reference RHS (reference_model.rk4_kink_solve, written
from the plan's description: sub-steps on the valve kinks and on the tube delay's
instants, equal sub-steps on a stop (unless the piston rests there) and where the
friction turns, stop entries split on the Hermite interpolant of a free-flight step,
steps and sub-steps cut where a switch of the RHS changes sign, Re switches refined
by Illinois, the friction's and the valve flow's reversals graded, the delayed flow
from the pressures' cubic history and its left limit in a step's last stage). The
only allowed difference is then the flow table of MODEL.md §4.3 (|Δψ| ≤ 1e-6·C1):
measured ≤ 2.2e-9 m, 0.0084 Pa, 5.7e-4 m/s² (``MEASURED_SAME``), and the step plans
agree step for step
(``test_step_plan_matches_the_reference``). That needs both sides to read the switches
alike where their sign is rounding: at a passage's opening, an instant landed on, the
valve's switches and a net inflow of exactly 0 do not count (with them, kernel and
reference cut one step apart in three cases and were 1e-8 m, 1e-6 m/s apart).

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
#: DEFAULT_DT = 1/3000 s in the step plan of the kernel with equal sub-steps on a stop
#: (plain steps where the piston rests on it) and where the friction turns, and the
#: cut at the valve flow's reversal
#: (tests/measure_tolerances.py prints these tables): z (m),
#: v (m/s), chamber/supply p (Pa), a off the stops and a in stop contact (m/s²). The
#: tolerances are 3x these (TOL_FACTOR), floored at TOL_FLOOR where the measured value
#: is at rounding level.
MEASURED = {
    "default": (1.78e-07, 4.43e-05, 1.04, 0.000487, 0.0323),
    "8Hz-2kg": (2.34e-07, 2.96e-06, 0.42, 0.000364, 0.000461),
    "10psig-8kg": (5.89e-08, 3.58e-05, 1.76, 0.000412, 0.0219),
    "iso6358-b0.3": (2.04e-07, 9.18e-05, 1.69, 0.000878, 0.0863),
    "cross_leakage": (7.92e-08, 5.83e-05, 0.621, 0.000318, 0.0454),
    "rod_leakage": (6.23e-07, 0.000215, 3.81, 0.00212, 0.191),
    "valve_dead_time": (1.57e-07, 4.21e-05, 0.915, 0.000399, 0.0304),
    "coulomb_friction": (2.26e-08, 1.25e-05, 0.495, 0.000235, 0.00927),
    "supply_droop": (7.36e-08, 9.25e-06, 0.994, 0.000466, 0.0091),
    "tube_delay": (1.74e-07, 2.81e-05, 0.554, 0.000258, 0.0193),
    "all_effects": (3.72e-07, 0.000131, 1.04, 0.00717, 0.098),
    "duty0.65": (1.99e-07, 3.2e-06, 0.455, 0.000208, 0.000216),
    "18Hz-restart": (2.87e-08, 2.34e-06, 0.204, 0.000199, 0.00233),
    "fric_alpha0.7": (1.9e-07, 9.9e-05, 1.08, 0.000494, 0.0741),
    "r_lin1": (7.3e-08, 2.91e-05, 3.08, 0.00091, 0.0213),
    "iso6358-leaks": (1.08e-07, 2.26e-05, 0.464, 0.000271, 0.0152),
    "geometry": (1.26e-07, 4.32e-06, 1.18, 0.000849, 0.000253),
    "polytropic": (1.26e-07, 4.48e-05, 0.824, 0.000406, 0.0384),
}
#: The same against reference_model.rk4_kink_solve (the kernel's step plan on the
#: reference RHS), same dt and kernel: z, v, p, a. What is left is the flow table of
#: §4.3 (|Δψ| ≤ 1e-6·C1).
MEASURED_SAME = {
    "default": (8.59e-10, 3.01e-08, 0.0012, 1.79e-05),
    "8Hz-2kg": (6.68e-10, 1.66e-08, 0.00102, 7.89e-07),
    "10psig-8kg": (5e-10, 3.21e-07, 0.00277, 0.000195),
    "iso6358-b0.3": (6.08e-10, 1.85e-07, 0.00266, 0.000178),
    "cross_leakage": (7.85e-10, 1.34e-07, 0.00183, 0.000101),
    "rod_leakage": (8.95e-10, 4.9e-08, 0.00117, 4.22e-05),
    "valve_dead_time": (8.32e-10, 1.61e-08, 0.00111, 1.37e-05),
    "coulomb_friction": (8e-10, 1.51e-07, 0.00202, 0.00011),
    "supply_droop": (7.69e-10, 8.41e-08, 0.00154, 7.1e-05),
    "tube_delay": (7.95e-10, 4.66e-07, 0.00211, 0.000319),
    "all_effects": (5.22e-10, 4.98e-08, 0.000719, 3.7e-05),
    "duty0.65": (2.2e-09, 1.62e-08, 0.0016, 7.27e-07),
    "18Hz-restart": (5.82e-11, 5.27e-09, 0.000391, 4.51e-07),
    "fric_alpha0.7": (8.86e-10, 4.66e-08, 0.00124, 3.87e-05),
    "r_lin1": (9.29e-10, 3.58e-08, 0.0013, 2.17e-05),
    "iso6358-leaks": (7.85e-10, 1.56e-07, 0.00321, 0.000107),
    "geometry": (1.03e-09, 1.79e-08, 0.00193, 1.2e-06),
    "polytropic": (8.63e-10, 4.01e-08, 0.00116, 4.24e-05),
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


#: The plain grid's ladder of steps, GRID_DT/4 … /16: fixed, since where the kinks fall
#: between its steps sets its error at the larger ones (with all effects 9.1e-7 m at
#: DT/4 = 1/12000 s and 2.5e-6 m at DT/8)
GRID_DT = 2e-4
#: max |Δz| (m) against the reference over the 3 cycles, step_plan="grid" at GRID_DT/4 and
#: the default plan at dt (measured at DEFAULT_DT = 1/3000 by tests/measure_tolerances.py)
GRID_MEASURED = {"default": (5.71e-07, 1.78e-07), "all_effects": (1.52e-05, 3.72e-07)}


@pytest.mark.parametrize("name", list(GRID_MEASURED))
def test_the_plain_grid_converges_and_the_step_plan_is_what_buys_the_accuracy(name):
    """step_plan="grid" is the textbook RK4 (no cut but the stop entries): it converges
    to the reference as dt shrinks, and at the default dt it is far further from it
    than the §7 step plan, because its steps straddle the valve law's kinks.

    Monotone from DT/4 on, not from DT: at 1e-4 and 5e-5 the grid's error with all
    effects is set by where the kinks fall between its steps (measured 1.32e-5 and
    1.51e-5 m; then 1.72e-6 and 3.73e-7 at 2.5e-5 and 1.25e-5; the default rig
    7.24e-6, 5.71e-7, 2.02e-7, 3.84e-8; measured at DT = 2e-4). The step plan at DT =
    1/3000 is 1.8e-7 m off the default rig, 3.7e-7 m with all effects."""
    p, ref = _params(name), _reference(name)
    err = {}
    for plan, dt in (("grid", DT), ("grid", GRID_DT / 4), ("grid", GRID_DT / 8),
                     ("grid", GRID_DT / 16), ("kinks", DT)):
        k = jbr.simulate(p, t_end=_t_end(p), dt=dt, sample_dt=SAMPLE_DT, step_plan=plan)
        assert k.step_plan["plan"] == plan
        if plan == "grid":
            assert k.step_plan["kink_substeps"] == k.step_plan["switch_splits"] == 0
            assert k.step_plan["fine_steps"] == 0
            assert k.step_plan["contact_splits"] >= 1  # stop entries are still split
        err[plan, dt] = np.abs(k.z - ref["z"]).max()
    assert err["grid", GRID_DT / 4] > err["grid", GRID_DT / 8] > err["grid", GRID_DT / 16]
    grid_quarter, kinks = GRID_MEASURED[name]
    assert err["grid", GRID_DT / 4] <= TOL_FACTOR * grid_quarter, err
    assert err["kinks", DT] <= TOL_FACTOR * kinks, err
    assert err["grid", DT] > 10 * err["kinks", DT], err
    # and the step plan at DT is as close as the plain grid at GRID_DT/4 or closer
    assert err["kinks", DT] < err["grid", GRID_DT / 4], err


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


#: §9 metrics over 12 measured-from cycles (13 simulated), kernel at DEFAULT_DT = 1/3000
#: vs the reference at rtol 1e-11, |kernel - reference| per case, measured by
#: tests/measure_tolerances.py: a_up, a_down, a_mix (m/s²), amplitude, z_mean (m), impact speeds
#: bottom and top (m/s), spread (m/s², the a_mix spread), air mass (relative). Impact
#: counts and the steady class agree in every case. The tolerance is 3x each, with a
#: floor far below every other case's figure (METRIC_FLOOR) where a case measured 0 or
#: next to it (no top impacts; the 10 psig case's tiny motion).
METRIC_FIELDS = ("a_up", "a_down", "a_mix", "amplitude", "z_mean", "impact_speed_bottom",
                 "impact_speed_top", "spread")
METRIC_MEASURED = {
    "default": (9.42e-05, 5.12e-06, 5.12e-06, 5e-09, 4.32e-09, 1.51e-06, 0, 1.36e-07, 2.02e-07),
    "8Hz-2kg": (0.000257, 3.27e-05, 3.27e-05, 5.77e-08, 2.92e-08, 1.09e-07, 0, 1.25e-07, 1.12e-06),
    "10psig-8kg": (3.1e-06, 1.87e-06, 1.87e-06, 5.26e-12, 2.4e-12, 0, 0, 2.07e-06, 2.63e-07),
    "iso6358-b0.3": (3.55e-05, 2.72e-06, 2.72e-06, 8.46e-09, 5.04e-09, 4.49e-07, 0, 4e-07, 1.84e-07),
    "cross_leakage": (0.000154, 6.49e-05, 6.49e-05, 6.51e-08, 3.89e-08, 9.36e-07, 0, 1.95e-06, 6.57e-07),
    "rod_leakage": (0.000502, 2.86e-05, 2.86e-05, 2.74e-08, 7.66e-09, 1.31e-05, 0, 1.97e-06, 5.73e-07),
    "valve_dead_time": (0.000146, 2.56e-06, 2.56e-06, 1.1e-08, 1.13e-08, 9.97e-07, 0, 9.96e-08, 1.91e-07),
    "coulomb_friction": (0.000302, 0.000247, 0.000247, 1.65e-07, 1.27e-07, 1.09e-06, 0, 9.88e-06, 7.3e-07),
    "supply_droop": (0.000131, 1.34e-05, 1.34e-05, 2.63e-08, 1.19e-08, 1.21e-06, 0, 2.7e-07, 5.36e-07),
    "tube_delay": (0.000353, 1.93e-06, 1.93e-06, 2.48e-08, 1.36e-08, 1.32e-06, 0, 6.55e-08, 5.22e-07),
    "all_effects": (6.23e-05, 7.75e-05, 7.75e-05, 1.21e-07, 7.77e-08, 5.33e-06, 0, 1.44e-05, 9.61e-07),
    "duty0.65": (1.34e-05, 0.000197, 0.000197, 3.37e-08, 1.27e-08, 0, 6.81e-07, 8.31e-06, 2.42e-07),
    "18Hz-restart": (0.000321, 0.000159, 0.000321, 9.88e-09, 2.58e-08, 1.88e-05, 0, 6.51e-05, 1.22e-07),
    "fric_alpha0.7": (6.91e-05, 3.51e-06, 3.51e-06, 9.41e-09, 8.48e-09, 5.84e-07, 0, 2.07e-06, 9.95e-08),
    "r_lin1": (0.000123, 6.83e-06, 6.83e-06, 4.54e-09, 4.52e-09, 1.41e-06, 0, 1.78e-07, 1.07e-07),
    "iso6358-leaks": (0.000526, 2.2e-07, 2.2e-07, 1.57e-09, 5.92e-09, 6.03e-06, 0, 1.54e-05, 3.55e-07),
    "geometry": (0.000145, 2.61e-05, 2.61e-05, 3e-08, 8e-09, 1.19e-05, 0, 1.25e-05, 1.22e-06),
    "polytropic": (5.33e-05, 1.1e-05, 1.1e-05, 1.01e-08, 1.24e-08, 2.34e-06, 0, 3.81e-07, 1.69e-07),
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
