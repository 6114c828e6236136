"""The compiled kernel against an independent route (tests/reference_model.py).

The reference implements MODEL.md from the text alone, in Python: exact flow
function, ``solve_ivp`` (DOP853, rtol 1e-10) split at every kink of the valve law,
end-stop contacts located by events, the tube delay by the method of steps. Its own
error here is below 1e-7 m and 1 Pa (test_reference_model.py::test_solve_is_converged),
so what these tests see is the kernel's error: physics mismatches plus the
discretisation error of fixed-step RK4 at dt = 2e-5 s.

Tolerances (``TOL``) come from that discretisation error, measured by running the
same RK4 scheme on the reference right-hand side (``reference_model.rk4_solve``) for
every case below. Its worst values over the cases were 4.1e-5 m in z, 0.026 m/s in
v, 213 Pa in a chamber pressure and 15.9 m/s² in a, all in "10psig-8kg", all at
end-stop impacts: the stop force jumps by stop_c·|v| (≈ 1000 N) when z crosses 0,
between RK4 stages, which costs O(dt·jump) and does not shrink like dt⁴ (halving dt
roughly halves it, erratically, with the phase of the crossing in the step). That
case sits on the stop, bouncing, so it has most impacts, and its z error compresses
the 81 cm³ lower dead volume: k_vol·p·A_L·Δz/V ≈ 1.2·2e5·2e-3·4e-5/8.1e-5 ≈ 240 Pa.
Away from contact, RK4 errors are ~1e-9 m and < 0.1 Pa. So:

* z: 1e-4 m (0.1 mm, 2.5x the worst measured);
* v: 0.05 m/s (2x);
* chamber and supply pressures: 500 Pa (2.3x);
* a, samples off the stops: 0.5 m/s² — 500 Pa on A_L over M is 0.23 m/s²; measured
  ≤ 0.05, except 0.22 in "all_effects", at a velocity reversal where the smoothed
  Coulomb force turns a velocity error into Fc/(M·v_eps)·Δv ≈ 3400 s⁻¹·Δv;
* a, samples in stop contact (z < 0 or z > stroke in either run): 50 m/s², the stop
  spring stop_k/M ≈ 1.1e6 s⁻² times a 45 µm overlap error (measured 15.9).

``test_same_scheme`` is a second, much sharper check: the kernel against the same
RK4 scheme (dt = 2e-5, spool in closed form at the stage times, tube delay from G_v
stored at step starts and linearly interpolated) applied to the reference RHS. The
only allowed difference is then the flow table of MODEL.md §4.3 (|Δψ| ≤ 1e-6·C1),
which moves the default run by 1.6e-7 m, 0.36 Pa and 0.012 m/s²; tolerances are 10x
that. It separates physics mismatches from the RK4 error that the first tests allow
(a 0.05 % change in one port's ζ moves z by 65 µm through the impact timing — inside
the 0.1 mm of the first check, far outside this one). It relies on the kernel's
documented scheme; if the kernel ever lands steps on the kink instants, it will need
a matching change.

Effect magnitudes: leak areas 1e-6 m² (a 1.1 mm orifice), dead time 5 ms, Coulomb
15 N (a third of M·g), supply 200 cm³ refilled through 5e-6 m², tube delay with 2 m
tubes (τ = 5.8 ms, compared against 2 m tubes without delay). Each moves z by ≥ 9 mm
within three cycles (``test_effect_is_visible`` asserts > 1 mm, 10x the z tolerance).
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import jbr

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reference_model as rm  # noqa: E402

DT = 2e-5  # s, the kernel's default RK4 step
SAMPLE_DT = 1e-3  # s
N_CYCLES = 3

TOL = dict(z=1e-4, v=0.05, p=500.0, a_free=0.5, a_contact=50.0)  # m, m/s, Pa, m/s²
TOL_SAME = dict(z=2e-6, v=2e-4, p=5.0, a=0.5)  # vs the same RK4 scheme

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
EFFECT_CASES = [k for k, (_, off) in CASES.items() if off is not None]


def _params(name: str) -> jbr.Params:
    return jbr.Params(**CASES[name][0])


def _t_end(p: jbr.Params) -> float:
    """About N_CYCLES cycles, on the sample grid."""
    return round(N_CYCLES / p.frequency / SAMPLE_DT) * SAMPLE_DT


@functools.lru_cache(maxsize=None)
def _kernel(name: str) -> Any:
    p = _params(name)
    return jbr.simulate(p, t_end=_t_end(p), dt=DT, sample_dt=SAMPLE_DT)


@functools.lru_cache(maxsize=None)
def _reference(name: str) -> dict:
    p = _params(name)
    return rm.solve(p.to_dict(), _t_end(p), sample_dt=SAMPLE_DT)


@functools.lru_cache(maxsize=None)
def _reference_rk4(name: str) -> dict:
    p = _params(name)
    return rm.rk4_solve(p.to_dict(), _t_end(p), dt=DT, sample_dt=SAMPLE_DT)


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
    n = int(round(_t_end(p) / SAMPLE_DT)) + 1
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
    k, r = _kernel(name), _reference(name)
    assert np.abs(k.z - r["z"]).max() <= TOL["z"], _worst(name, "z", k.z, r["z"], k.t)
    assert np.abs(k.v - r["v"]).max() <= TOL["v"], _worst(name, "v", k.v, r["v"], k.t)


@cases
def test_pressures(name):
    k, r = _kernel(name), _reference(name)
    pairs = [("p_lower", k.p_lower, r["p_lower"]), ("p_upper", k.p_upper, r["p_upper"])]
    if r["p_supply"] is not None:
        pairs.append(("p_supply", k.p_supply, r["p_supply"]))
    for key, a, b in pairs:
        assert np.abs(a - b).max() <= TOL["p"], _worst(name, key, a, b, k.t)


@cases
def test_acceleration(name):
    p = _params(name)
    k, r = _kernel(name), _reference(name)
    contact = _contact(p, k.z, r["z"])
    d = np.abs(k.a - r["a"])
    for where, mask, tol in (("off the stops", ~contact, TOL["a_free"]),
                             ("in stop contact", contact, TOL["a_contact"])):
        dm = np.where(mask, d, 0.0)
        assert dm.max() <= tol, _worst(name, f"a {where}", dm, 0 * dm, k.t)
    # and the peaks the mixing metrics are built from
    assert k.a.max() == pytest.approx(r["a"].max(), abs=TOL["a_contact"])
    assert k.a.min() == pytest.approx(r["a"].min(), abs=TOL["a_contact"])


@cases
def test_same_scheme(name):
    """Kernel vs the same fixed-step RK4 on the reference RHS: physics only."""
    k, q = _kernel(name), _reference_rk4(name)
    checks = [("z", k.z, q["z"], TOL_SAME["z"]), ("v", k.v, q["v"], TOL_SAME["v"]),
              ("p_lower", k.p_lower, q["p_lower"], TOL_SAME["p"]),
              ("p_upper", k.p_upper, q["p_upper"], TOL_SAME["p"]),
              ("a", k.a, q["a"], TOL_SAME["a"])]
    if q["p_supply"] is not None:
        checks.append(("p_supply", k.p_supply, q["p_supply"], TOL_SAME["p"]))
    bad = [_worst(name, key, a, b, k.t) for key, a, b, tol in checks
           if not np.abs(a - b).max() <= tol]
    assert not bad, "; ".join(bad)


@pytest.mark.parametrize("name", EFFECT_CASES)
def test_effect_is_visible(name):
    # the case would test nothing if its effect were within the tolerance
    on, off = CASES[name]
    p_off = _params(name).replace(**off)
    base = rm.solve(p_off.to_dict(), _t_end(p_off), sample_dt=SAMPLE_DT)
    assert np.abs(_reference(name)["z"] - base["z"]).max() > 10 * TOL["z"]
    # ... and the kernel sees it too, not only the reference
    k_off = jbr.simulate(p_off, t_end=_t_end(p_off), dt=DT, sample_dt=SAMPLE_DT)
    assert np.abs(_kernel(name).z - k_off.z).max() > 10 * TOL["z"]
