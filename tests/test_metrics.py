"""MODEL.md v2 §9 metrics: invariance to the trace running past the measured cycles,
steady-state classes, end-stop impacts and air consumption, each against a route that
does not go through the code under test (constructed traces, a mass balance integrated
here, the independent reference model)."""

import math

import numpy as np
import pytest

import jbr
import reference_model as rm
from jbr.metrics import METRIC_NAMES, metrics_arrays

ARTEFACT = dict(p_feed=jbr.psig(34.5), frequency=4.5, m_load=5.0)  # MODEL.md §9's case


def _trace(t, z, f):
    return type("Trace", (), {"t": t, "z": z, "params": jbr.Params(frequency=f)})()


# --------------------------------------------------------------- padding invariance
@pytest.mark.parametrize("point", [ARTEFACT, dict(p_feed=jbr.psig(25), frequency=6.5,
                                                  m_load=2.0)], ids=["4.5Hz-5kg", "6.5Hz-2kg"])
def test_metrics_do_not_depend_on_the_cycles_past_the_measured_ones(point):
    p = jbr.Params(**point)
    f = p.frequency
    base = jbr.metrics(jbr.simulate(p), n_cycles=12)
    assert base.n_cycles == 12 and base.cycles == (7, 8, 9, 10, 11)
    for extra in (1, 2, 3):
        m = jbr.metrics(jbr.simulate(p, t_end=(12 + extra) / f), n_cycles=12)
        for k in METRIC_NAMES:
            a, b = getattr(m, k), getattr(base, k)
            assert a == pytest.approx(b, rel=1e-9, abs=1e-12), (extra, k, a, b)
        np.testing.assert_allclose(m.a_up_k, base.a_up_k, rtol=1e-9)
        np.testing.assert_allclose(m.a_down_k, base.a_down_k, rtol=1e-9)
        assert m.steady == base.steady


def test_the_artefact_case_reads_its_steady_value():
    """At 4.5 Hz / 5 kg / 34.5 psig the DOWN peaks stay within 43-52 m/s² over 40
    cycles (MODEL.md §9); a trace stopping at 12/f made a_mix 115 there."""
    p = jbr.Params(**ARTEFACT)
    m = jbr.metrics(jbr.simulate(p))
    assert 43 <= m.a_mix <= 52
    assert np.all((m.a_down_k >= 43) & (m.a_down_k <= 52))
    # after the start-up transient (cycles 0-6), up to the last cycle of a 40-cycle run
    long = jbr.metrics(jbr.simulate(p, n_cycles=40), n_cycles=40, n_measure=33)
    assert np.all((long.a_down_k >= 43) & (long.a_down_k <= 52))


def test_a_trace_too_short_is_refused_with_the_length_it_needs():
    p = jbr.Params(**ARTEFACT)
    tr = jbr.simulate(p, t_end=12 / 4.5)
    need = 12 / 4.5 + 5e-3
    with pytest.raises(ValueError, match=rf"must reach at least {need:.6g} s"):
        jbr.metrics(tr, n_cycles=12)
    # 4 frames past is still too short, 5 is enough
    t = np.arange(0, 12 / 4.5 + 4e-3 + 1e-9, 1e-3)
    with pytest.raises(ValueError, match="too short for metrics over n_cycles=12"):
        metrics_arrays(t, np.zeros((1, t.size)), 4.5, n_cycles=12)
    t = np.arange(0, 12 / 4.5 + 6e-3, 1e-3)
    assert metrics_arrays(t, np.zeros((1, t.size)), 4.5, n_cycles=12)["n_cycles"] == 12
    # by default a trace holds the cycles it can measure
    assert metrics_arrays(t, np.zeros((1, t.size)), 4.5)["n_cycles"] == 12


# ------------------------------------------------------------------ steady classes
def _cycles(amps, f=5.0, fps=1000.0):
    """z = A_k (1 - cos 2πft)/2 in cycle k: C¹ at the cycle boundaries."""
    t = np.arange(0, (len(amps) + 0.1) / f, 1.0 / fps)
    k = np.minimum((t * f + 1e-9).astype(int), len(amps) - 1)
    return t, np.asarray(amps)[k] * (1 - np.cos(2 * np.pi * f * t)) / 2


@pytest.mark.parametrize(("amps", "want"), [
    ([0.08] * 13, "periodic"),
    ([0.08 if k % 2 else 0.10 for k in range(13)], "period-2"),
    ([0.08 * (1 + 2 * math.exp(-k / 4)) for k in range(13)], "unsettled"),
], ids=["periodic", "period-2", "transient"])
def test_steady_state_class_of_constructed_traces(amps, want):
    t, z = _cycles(amps)
    m = jbr.metrics(_trace(t, z, 5.0), n_cycles=12)
    assert m.steady == want
    a = np.asarray(amps[7:12])
    assert m.amplitude_k == pytest.approx(a, rel=1e-3)
    amp_spread = (a.max() - a.min()) / a.mean()
    assert m.spread >= amp_spread - 1e-3
    if want == "periodic":
        assert m.spread < 1e-6


# ------------------------------------------------------------ impacts and the air
@pytest.fixture(scope="module")
def reference_case():
    """One operating point with impacts, by the kernel and by the independent reference
    (SciPy DOP853 at rtol 1e-10, its own event location and supply-mass quadrature)."""
    point = dict(ARTEFACT, cf=0.75, fric_beta=35.0)
    f, n_cycles = point["frequency"], 6
    t_end = math.ceil((n_cycles + 1) / f * 1e3) / 1e3  # whole milliseconds
    ref = rm.solve(rm.default_params() | point, t_end, sample_dt=1e-3, supply_mass=True)
    tr = jbr.simulate(jbr.Params(**point), n_cycles=n_cycles)
    return point, n_cycles, ref, tr


def test_impact_speeds_against_the_reference(reference_case):
    point, n_cycles, ref, tr = reference_case
    f = point["frequency"]
    ref_bottom = [(t, v) for t, v, kind in ref["stop_events"] if kind == "bottom"]
    t_k, v_k = tr.stop_events.entries("bottom")
    late = t_k > 0.01  # the kernel also records the piston settling at t = 0
    assert len(ref_bottom) == late.sum() >= 3
    np.testing.assert_allclose(t_k[late], [t for t, _ in ref_bottom], atol=2e-5)
    np.testing.assert_allclose(v_k[late], [v for _, v in ref_bottom], rtol=1e-3)
    m = jbr.metrics(tr, n_cycles=n_cycles, n_measure=3)
    window = [(t, v) for t, v in ref_bottom if 3 / f <= t < n_cycles / f]
    assert window
    assert m.impacts_bottom == pytest.approx(len(window) / 3)
    assert m.impact_speed_bottom == pytest.approx(max(v for _, v in window), rel=1e-3)
    assert m.impacts_top == 0 and m.impact_speed_top == 0.0
    # every contact interval lies where the reference's z is below the stop
    for a, b in tr.stop_events.contact_intervals():
        if a > 0.01:
            mid = 0.5 * (a + b)
            assert np.interp(mid, ref["t"], ref["z"]) < 0


def test_air_consumption_against_the_reference(reference_case):
    point, n_cycles, ref, tr = reference_case
    f = point["frequency"]
    m = jbr.metrics(tr, n_cycles=n_cycles, n_measure=3)
    r = metrics_arrays(ref["t"], ref["z"][None], f, n_cycles=n_cycles, n_measure=3,
                       m_supply=ref["m_supply"][None])
    assert m.air_mass == pytest.approx(float(r["air_mass"][0]), rel=1e-4)
    assert m.air_nlpm == pytest.approx(m.air_mass * f / 1.185 * 60e3, rel=1e-12)
    assert 1e-4 < m.air_mass < 1e-2  # a few grams per cycle for this 2-in cylinder


def test_air_consumption_with_supply_droop_is_the_regulator_flow():
    point = dict(p_feed=jbr.psig(40), frequency=5.0, m_load=3.0, supply_volume=3e-4,
                 supply_area=4e-6)
    f, n_cycles = 5.0, 5
    ref = rm.solve(rm.default_params() | point, (n_cycles + 1) / f, supply_mass=True)
    tr = jbr.simulate(jbr.Params(**point), n_cycles=n_cycles)
    m = jbr.metrics(tr, n_cycles=n_cycles, n_measure=2)
    r = metrics_arrays(ref["t"], ref["z"][None], f, n_cycles=n_cycles, n_measure=2,
                       m_supply=ref["m_supply"][None])
    assert m.air_mass == pytest.approx(float(r["air_mass"][0]), rel=1e-4)


def test_air_consumption_closes_a_mass_balance():
    """Isothermal chambers (k = 1) and no tube (φ = 1): the feed's mass over a cycle is
    the change of mass in both chambers, p V / (R T), plus what the outflow passages
    exhausted. The exhaust is integrated here from the sampled states with the
    reference model's own valve law; nothing of it comes from the kernel's flows."""
    point = dict(p_feed=jbr.psig(35), frequency=5.0, m_load=3.0, k_in=1.0, k_out=1.0,
                 k_vol=1.0, tube_l=0.0, lv=0.8)
    dt = 2e-5
    tr = jbr.simulate(jbr.Params(**point), n_cycles=4, dt=dt, sample_dt=dt)
    p = rm.default_params() | point
    model = rm._Model(p, tr.t[-1])
    d = rm.derived(p)
    rt = 287.0 * p["T"]
    v_l = d["V_L_dead"] + d["A_L"] * tr.z
    v_u = d["V_U_top"] - d["A_U"] * tr.z
    m_ch = (tr.p_lower * v_l + tr.p_upper * v_u) / rt
    exhaust = np.empty(tr.t.size)
    for i, (t, pl, pu) in enumerate(zip(tr.t, tr.p_lower, tr.p_upper)):
        g_l, g_u, g_in = model.valve_flows(t, pl, pu, model.p_sup)
        exhaust[i] = g_in - g_l - g_u  # the outflow passages' flow to atmosphere
    cum_exhaust = np.concatenate([[0.0], np.cumsum(0.5 * (exhaust[1:] + exhaust[:-1]) * dt)])
    f = point["frequency"]
    for k in (2, 3):
        i0, i1 = (np.searchsorted(tr.t, [k / f, (k + 1) / f]))
        supplied = tr.m_supply[i1] - tr.m_supply[i0]
        balance = m_ch[i1] - m_ch[i0] + cum_exhaust[i1] - cum_exhaust[i0]
        assert supplied == pytest.approx(balance, rel=2e-4), k
    m = jbr.metrics(tr, n_cycles=3, n_measure=2)
    assert m.air_mass == pytest.approx(
        np.mean([np.interp((k + 1) / f, tr.t, tr.m_supply) - np.interp(k / f, tr.t, tr.m_supply)
                 for k in (1, 2)]), rel=1e-9)


def test_measurements_have_no_impact_or_air_figures():
    t = np.arange(0, 13 / 5 + 0.01, 1e-3)
    m = jbr.metrics(_trace(t, 0.05 * (1 - np.cos(2 * np.pi * 5 * t)), 5.0))
    assert math.isnan(m.air_mass) and math.isnan(m.impact_speed_bottom)
    assert m.a_up_impact is None and "impacts" not in repr(m)


# --------------------------------------------------- impact speed, closed form
@pytest.mark.parametrize("beta", [0.0, 8.0], ids=["no-friction", "viscous-friction"])
@pytest.mark.parametrize("h", [0.05, 0.2], ids=["5cm", "20cm"])
def test_impact_speed_of_a_dropped_piston(beta, h):
    """A piston released at rest from height h with the valve venting both chambers
    (feed at 1 Pa gauge; a 12 mm bore, so the few hundred pascals the flow needs act on
    a tiny area) falls freely against viscous friction F = β v: M v' = -M g - β v, so
    v(t) = (g/k)(1 - e^{-kt}) downwards with k = β/M, and it lands when
    h = (g/k)(t - (1 - e^{-kt})/k) — √(2 g h) without friction."""
    from scipy.optimize import brentq

    p = jbr.Params(p_feed=1.0, frequency=1.0, bore=0.012, rod_d=0.004, n_rods=1,
                   fric_beta=beta, m_load=3.0)
    tr = jbr.simulate(p, t_end=0.5, y0=(h, 0.0, p.p_atm, p.p_atm))
    t_hit, v_hit = tr.stop_events.entries("bottom")
    g, m = 9.81, p.m_load + p.m_piston
    if beta:
        k = beta / m
        t_land = brentq(lambda s: h - (g / k) * (s - (1 - math.exp(-k * s)) / k), 1e-6, 2.0)
        v_land = (g / k) * (1 - math.exp(-k * t_land))
        assert v_land < 0.95 * math.sqrt(2 * g * h)  # friction takes a visible share
    else:
        t_land, v_land = math.sqrt(2 * h / g), math.sqrt(2 * g * h)
    assert t_hit[0] == pytest.approx(t_land, rel=2e-3)
    assert v_hit[0] == pytest.approx(v_land, rel=2e-3)


@pytest.mark.parametrize(("y0", "match"), [
    ((0.1, 0.0, 101325.0), r"y0 has shape \(3,\); allowed: \(4,\) or \(1, 4\)"),
    ((0.5, 0.0, 1e5, 1e5), r"y0 z=0.5 m: must lie in \[0, stroke=0.3048\] m"),
    ((0.1, math.nan, 1e5, 1e5), r"y0 v=nan m/s: must be finite"),
    ((0.1, 0.0, -1.0, 1e5), r"y0 p_lower=-1.0 Pa: must be a finite positive"),
], ids=["shape", "z", "v", "p"])
def test_bad_initial_state(y0, match):
    with pytest.raises(ValueError, match=match):
        jbr.simulate(t_end=0.01, y0=y0)


def test_notebook_html_of_metrics():
    m = jbr.metrics(jbr.simulate(jbr.Params(**ARTEFACT)))
    html = m._repr_html_()
    assert html.startswith("<table") and "a_mix" in html and "per measured cycle" in html
    assert html.count("<tr>") == 1 + 14 + 1 + 5  # header, 14 rows, header, 5 cycles
    assert f"{m.a_mix:.4g}" in html
