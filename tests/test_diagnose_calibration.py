"""The discrepancy workflow against the model's own constants and nuisances (the CI
tier, continued from test_diagnose.py, so that the two files run on two xdist
workers): instrument nuisances recovered, nested refits that never end above the model
they extend, a Coulomb force the constants hide, an out-of-library discrepancy and
wrong polytropic exponents reported as what they are, and the size floor's measure."""

import functools
import itertools

import numpy as np
import pytest

import jbr
import reference_cases as rc
from _diagnose_cases import (
    N_CYCLES,
    POINTS,
    SETTINGS,
    _workflow,
    diagnosis,
)
from jbr.discrepancy import workflow

#: seed -> measured errors on 8993b87 (p offsets Pa, lag s, camera offsets s): truth
#: offsets -134/-42 Pa and 0.34 ms lag (seed 3), -539/+341 Pa and 1.00 ms (seed 12)
NUISANCE_SEEDS = {3: (24.0, 7.6e-6, 1.4e-5), 12: (13.1, 8.3e-6, 5.8e-5)}


@pytest.mark.parametrize("seed", list(NUISANCE_SEEDS))
def test_instrument_nuisances_are_recovered_where_the_model_is_right(seed):
    """On reference data without the unmodelled exponent error (k_error=0), the
    baseline fit of the workflow recovers what it was not told: each transducer's
    offset, the transducer lag (started at 2.5 ms) and each run's camera offset, within
    3x the errors measured (an estimate of 0 misses the offsets by 42-539 Pa)."""
    runs, base, truth = rc.make_case(None, seed=seed, k_error=0.0, points=POINTS,
                                     n_cycles=N_CYCLES)
    assert abs(truth.lag - workflow.LAG_START) > 1e-3
    wf = _workflow(runs, base)
    bl = workflow._baseline(wf, 3, 0)
    dp, dlag, dt = NUISANCE_SEEDS[seed]
    for c in ("p_lower", "p_upper"):
        assert abs(bl.p_offsets[c] - truth.p_offsets[c]) <= 3 * dp, (c, bl.p_offsets, truth)
    assert abs(wf.lag_of(bl.fit.spec) - truth.lag) <= 3 * dlag
    err = np.abs(np.asarray(bl.time_offsets) - np.asarray(truth.time_offsets))
    assert err.max() <= 3 * dt, err


@pytest.mark.slow  # two rounds and the check against each effect alone: ~4 min of one core
@pytest.mark.xfail(strict=True, reason=(
    "measured on the helper-diag branch: the valve_dead_time refit no longer ends above "
    "the baseline (every nested refit also starts from the parent's optimum with the "
    "effect off, and is continued when it ends above it), but the dead time alone gains "
    "nothing from there: with the rod leak missing (baseline misfit 41x on z) its "
    "nested optimum is 0 (a start at 15 ms reaches -9 % at 1.4 ms, a mimic). Round 1 "
    "needs rod_leakage, whose held-out error worsens 1703 -> 2154 (better in 2 of 3 "
    "folds; nested in the recalibrated model 997 -> 3089): leave-one-point-out over 3 "
    "points cannot carry a model that still misses an 8 ms dead time"))
def test_two_effects_are_named_and_checked_against_each_alone():
    """Measured on 594e5cb: round 1 named nothing, because valve_dead_time's nested
    refit (started at the typical magnitude) ended 7 % above the baseline's cost, which
    a nested model cannot do at its optimum."""
    runs, base, _ = rc.make_case(dict(leak_rod_area=1.5e-6, valve_dead_time=8e-3), seed=6,
                                 points=POINTS, n_cycles=N_CYCLES)
    d = jbr.diagnose(runs, base=base, candidates=["rod_leakage", "valve_dead_time",
                                                  "cross_leakage"],
                     **{**SETTINGS, "max_effects": 2})
    assert set(d.effects) == {"rod_leakage", "valve_dead_time"}, repr(d)
    assert any("alone" in c and "both kept" in c for c in d.checks), repr(d)
    assert d.gap_ratio <= 0.5 and not d.unexplained_misfit, repr(d)


@pytest.mark.slow  # five points, two rounds and the check: ~6 min of one core
def test_two_effects_on_five_points_are_named_and_checked_against_each_alone():
    """The same two hidden effects as the xfail above, with five operating points
    instead of three (leave-one-point-out then refits on four). Measured on be1cf5f:
    round 1 names rod_leakage (held-out 1138 -> 397, better in 5/5 folds; the dead time
    fails nested in the baseline, its optimum 0, as on three points), round 2
    valve_dead_time (397 -> 4.6), and the check keeps both (+98.8 % over rod_leakage
    alone); final misfit z 1.9x, p 1.4-1.7x the noise; lag 1.74 ms for a true
    2.15 ms; fitted dead time 8.42 ms (truth 8), rod leak 1.43e-6 m² (truth 1.5e-6)."""
    runs, base, _ = rc.make_case(dict(leak_rod_area=1.5e-6, valve_dead_time=8e-3),
                                 seed=6, points=rc.POINTS[:5], n_cycles=N_CYCLES)
    d = jbr.diagnose(runs, base=base, candidates=["rod_leakage", "valve_dead_time",
                                                  "cross_leakage"],
                     **{**SETTINGS, "max_effects": 2})
    assert set(d.effects) == {"rod_leakage", "valve_dead_time"}, repr(d)
    assert any("alone" in c and "both kept" in c for c in d.checks), repr(d)
    assert d.gap_ratio <= 0.5 and not d.unexplained_misfit, repr(d)
    got = (d.params.valve_dead_time, d.params.leak_rod_area)
    print("fitted valve_dead_time, leak_rod_area:", got)
    assert got == pytest.approx((8e-3, 1.5e-6), rel=0.25), repr(d)


def test_a_nested_refit_never_ends_above_the_model_it_extends():
    """A nested model at its optimum cannot cost more than the model it extends. On the
    two-effect case the valve-dead-time refit from the typical magnitude ended 7 %
    above the baseline (594e5cb); started also from the baseline with the effect off,
    and continued when it ends above it, no candidate's refit does."""
    runs, base, _ = rc.make_case(dict(leak_rod_area=1.5e-6, valve_dead_time=8e-3), seed=6,
                                 points=POINTS, n_cycles=N_CYCLES)
    wf = _workflow(runs, base)
    bl = workflow._baseline(wf, 3, 0)
    for cid in ("valve_dead_time", "cross_leakage", "coulomb_friction"):
        notes = []
        fit = wf.nested_refit(bl.fit, wf.candidate_spec(bl.fit.spec, cid, 0.3), notes)
        assert fit.cost <= bl.fit.cost * (1 + 1e-9), (cid, fit.cost, bl.fit.cost, notes)


@pytest.mark.slow  # a tier case of 4 points x 4 cycles: ~3 min of one core
def test_an_effect_nested_in_the_recalibrated_model_never_costs_more_than_it():
    """The same rule against the model's constants refitted (the rival). On the tier's
    cross_leakage-02 (bench/diagnose_benchmark.py) the refit of the leak nested in the
    rival, from the rival's constants and the candidate's values alone, ended 40 %
    above the rival once the rival was fitted by continuation, and the leak was judged
    not beyond the constants (a miss); 8b42a82 adds the start from the rival with the
    effect off. The in-sample gain beyond_calibration reports must not be negative (to
    its 0.1 % rounding)."""
    import re
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    import diagnose_benchmark as db

    case_ = next(c for c in db.tier(10, 20, 4, 4) if c.case_id == "cross_leakage-02")
    runs, base, _ = case_.data()
    wf = _workflow(runs, base)
    bl = workflow._baseline(wf, 3, 0)
    riv = wf.rival_of(bl.fit.spec)
    cid = "cross_leakage"
    notes: list[str] = []
    fit = wf.nested_refit(bl.fit, wf.candidate_spec(bl.fit.spec, cid, 1.0), notes)
    _, why, _ = wf.beyond_calibration(workflow._Trial(cid, True, 0.0, fit, ""), riv)
    gains = [float(g) for g in re.findall(r"in-sample cost ([+-]?[0-9.]+)%", why)]
    assert gains and min(gains) >= -0.05, why


#: Coulomb cases (force N, seed): the seed draws the lag, the tube, the camera and
#: transducer offsets and the ±2 % error of the polytropic exponents
COULOMB = {"coulomb-a": (7.5, 21), "coulomb-b": (10.0, 24)}
COULOMB_NULL_SEED = 22
COULOMB_CANDIDATES = ["coulomb_friction", "rod_leakage"]


@functools.cache
def coulomb_diagnosis(name):
    if name == "null":
        runs, base, truth = rc.make_case(None, seed=COULOMB_NULL_SEED, points=POINTS,
                                         n_cycles=N_CYCLES)
    else:
        force, seed = COULOMB[name]
        runs, base, truth = rc.make_case(dict(coulomb_force=force), seed=seed,
                                         points=POINTS, n_cycles=N_CYCLES)
    assert abs(truth.lag - 2.5e-3) > 4e-4  # not where the lag estimate starts
    d = jbr.diagnose(runs, base=base, candidates=COULOMB_CANDIDATES, **SETTINGS)
    return d, truth


@pytest.mark.parametrize("name", [
    "coulomb-a", pytest.param("coulomb-b", marks=pytest.mark.slow)])
def test_a_coulomb_force_the_constants_hide_is_named(name):
    """Issue 12's Coulomb miss: with the polytropic exponents a little off (unmodelled,
    ±2 %), the baseline's power-law friction takes up a Coulomb force (fric_alpha
    falls well below the truth) and the force added to it gains nothing, so it was
    rejected. Nested in the model with its constants refitted it is found: named,
    its value recovered, the gap halved, nothing left unexplained."""
    d, truth = coulomb_diagnosis(name)
    force, _ = COULOMB[name]
    assert d.effect == "coulomb_friction" and d.effects == ("coulomb_friction",), repr(d)
    assert d.params.coulomb_force == pytest.approx(force, rel=0.2), repr(d)
    assert d.gap_ratio <= 0.5 and not d.unexplained_misfit, repr(d)
    assert d.observation.lag == pytest.approx(truth.lag, abs=5e-4), repr(d)


def test_no_coulomb_force_is_named_where_there_is_none():
    """The same candidates and settings on a null case (nuisances and the ±2 % error of
    the exponents only): nesting candidates in the recalibrated model must not name
    one."""
    d, truth = coulomb_diagnosis("null")
    assert d.effect is None and d.effects == (), repr(d)
    assert not d.unexplained_misfit, repr(d)
    assert d.params.coulomb_force == 0.0
    assert d.observation.lag == pytest.approx(truth.lag, abs=5e-4), repr(d)


def test_out_of_library_effect_is_not_claimed_with_false_confidence(record_property):
    """The valve's flow law differs from the model's (ISO 6358, b = 0.2): a library
    effect named here is wrong, and the discrepancy must be reported as one that
    neither an effect nor the model's constants explain. Measured on 10a4794: nothing
    named; misfit z 5.2x, p 3.9/4.6x the noise, with the constants refitted 4.8x and
    3.8x; supply_droop came closest and was rejected (its parameters unstable across
    operating points and collinear)."""
    d = diagnosis("out_of_library", max_effects=1)  # one round: the first claim
    record_property("diagnosis", repr(d))
    assert d.effect is None and d.effects == (), repr(d)
    assert d.unexplained_misfit and not d.calibration_error, repr(d)
    assert d.unexplained and "misfit well above the noise" in d.unexplained[0], repr(d)
    # a misfit that large is not screened away: every candidate is refitted, those the
    # score test passes (5 of 6 here) and the rest despite it
    reasons = d.steps[0].reasons
    assert len(reasons) == len(jbr.discrepancy.CANDIDATES), reasons
    assert not any(r.startswith("signature does not match") for r in reasons.values())
    assert any("refitted despite the screen" in r for r in reasons.values()), reasons


def test_wrong_exponents_are_reported_as_a_calibration_error():
    """Polytropic exponents 1.2/1.2/1.4 in the rig, the model's 1.4/1.0/1.2: the
    constants refitted (by horizon continuation) remove the misfit, so it is reported
    as a calibration error with their values, not as an effect or an unexplained
    discrepancy. Before 10a4794 the refit from the model's values stopped in a
    phase-slip minimum (28x the noise) and the case was reported as unexplained.
    Measured: k_in 1.190, k_out 1.190, k_vol 1.400; misfit then 0.9-1.1x the noise."""
    d = diagnosis("exponents", max_effects=1)
    assert d.effect is None, repr(d)
    assert d.misfit.large and d.calibration_error and not d.unexplained_misfit, repr(d)
    got = [d.calibration[k] for k in ("k_in", "k_out", "k_vol")]
    assert got == pytest.approx([1.2, 1.2, 1.4], abs=0.03), repr(d)


def test_an_effect_is_sized_by_what_it_changes_in_the_records():
    """workflow.SIZE_FLOOR's measure (_Workflow.contribution): the RMS change of the
    observed channels, in noise units, when the effect is switched off with everything
    else kept. Zero for an effect at zero size, growing with its size, and for the
    typical rod leak far above the floor (a leak of that size moves z by millimetres)."""
    runs, base, _ = rc.make_case(None, seed=3, points=POINTS, n_cycles=N_CYCLES)
    wf = _workflow(runs, base)
    spec0 = workflow.ModelSpec(base, wf.free0, wf.theta0)
    sizes = []
    for area in (0.0, 1e-8, 1e-7, 1.5e-6):
        spec = wf.candidate_spec(spec0, "rod_leakage")
        theta = spec.theta.copy()
        theta[spec.free.index("leak_rod_area")] = area
        sizes.append(wf.contribution(spec.with_theta(theta), "rod_leakage"))
    assert sizes[0] == 0.0
    assert sizes[1] < workflow.SIZE_FLOOR < sizes[3], sizes
    assert all(a < b for a, b in itertools.pairwise(sizes)), sizes
