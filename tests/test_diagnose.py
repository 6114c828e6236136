"""The discrepancy workflow on data in which the effect is hidden (the CI tier; the
larger tier is bench/diagnose_benchmark.py).

Every case comes from the independent reference model (tests/reference_cases.py, not
the jbr kernel) with what the workflow is not told: a transducer lag drawn in 0–4 ms
(the seeds below are chosen so that no case has the 2.5 ms the estimate starts from or
the 2 ms of the old default), per-run camera offsets within ±1 ms, per-transducer
offsets within ±1 kPa, polytropic exponents perturbed within ±2 % (an unmodelled error)
and a drawn tube length (1–4 m, known to the user). Diagnoses are cached per module."""

import functools
import itertools

import numpy as np
import pytest

import jbr
import reference_cases as rc
from _browser import check_page
from jbr.discrepancy import workflow

#: effect -> (fields, seed, candidates); the seed fixes lag, tube length, offsets and
#: noise. ``None``: the whole library; a list: the effect and its nearest rival (the
#: per-effect cases test the naming of one effect, not the screen; the full-library
#: cases are valve_dead_time, the null and the out-of-library case)
HIDDEN = {
    "cross_leakage": (dict(leak_cross_area=1.5e-6), 2, ["cross_leakage", "rod_leakage"]),
    "rod_leakage": (dict(leak_rod_area=1.5e-6), 5, ["rod_leakage", "cross_leakage"]),
    "valve_dead_time": (dict(valve_dead_time=8e-3), 4, None),
    "coulomb_friction": (dict(coulomb_force=12.0), 9, ["coulomb_friction", "rod_leakage"]),
    "supply_droop": (dict(supply_volume=1.5e-4, supply_area=3e-6), 8,
                     ["supply_droop", "cross_leakage"]),
    "tube_delay": (dict(tube_delay=True), 13, ["tube_delay", "valve_dead_time"]),
}
#: in CI, whole library (the rest are ``slow``: each diagnosis costs about a minute of
#: one core; rod_leakage is named in CI by test_cli_diagnose, on its own)
CI_EFFECTS = ("valve_dead_time",)
NULL_SEED = 3  # lag 0.34 ms: 2.2 ms from where the estimate starts
OOL_SEED = 11
#: CI-sized cases: three operating points (the fewest the cross-validation takes),
#: three cycles each, one round (each test checks one decision)
POINTS = rc.POINTS[:3]
N_CYCLES = 3
SETTINGS = dict(max_effects=1, n_boot=100, progress=False)


@functools.cache
def case(name):
    if name == "null":
        return rc.make_case(None, seed=NULL_SEED, points=POINTS, n_cycles=N_CYCLES)
    if name == "out_of_library":
        # the valve's flow follows ISO 6358 with a critical pressure ratio of 0.2, and
        # the user's model the nozzle law (MODEL.md §3): neither a §8 effect nor one of
        # the constants the workflow refits (two cycles: the misfit, 5x the noise, is
        # not removed by refitting the constants, so every candidate is refitted)
        rig = rc.RIG.replace(flow_law="iso6358", iso_b=0.2)
        return rc.make_case(None, seed=OOL_SEED, rig=rig, points=POINTS, n_cycles=2)
    if name == "exponents":
        # polytropic exponents far from the model's 1.4/1.0/1.2: a calibration error
        rig = rc.RIG.replace(k_in=1.2, k_out=1.2, k_vol=1.4)
        return rc.make_case(None, seed=OOL_SEED, rig=rig, k_error=0.0, points=POINTS,
                            n_cycles=2)
    if name == "convergence":
        # issue 12's user case, shortened: valve dead time at about the 10 ms it had,
        # five operating points; max_nfev below is small so that the nested refit
        # stops short of the optimum, as its 16-minute run did
        return rc.make_case(dict(valve_dead_time=9.98e-3), seed=10, points=rc.POINTS[:5],
                            n_cycles=4)
    fields, seed, _ = HIDDEN[name]
    return rc.make_case(fields, seed=seed, points=POINTS, n_cycles=N_CYCLES)


@functools.cache
def diagnosis(name, **kw):
    runs, base, _ = case(name)
    cands = HIDDEN[name][2] if name in HIDDEN else None
    return jbr.diagnose(runs, base=base, candidates=cands, **{**SETTINGS, **kw})


def _workflow(runs, base):
    """The workflow's state on ``runs`` as jbr.diagnose sets it up by default (the lag
    estimated from workflow.LAG_START, 30 evaluations, 50 bootstrap draws, seed 0)."""
    free = (*jbr.fitting.DEFAULT_FREE, "lag")
    return workflow._Workflow(runs, base, jbr.Observation(lag=workflow.LAG_START), free,
                              workflow.DEFAULT_DT, None, 30, 50, 0, False)


def test_the_cases_do_not_tell_the_workflow_the_truth():
    for name in [*list(HIDDEN), "null", "out_of_library", "exponents"]:
        _, base, truth = case(name)
        assert abs(truth.lag - 2.5e-3) > 4e-4 and abs(truth.lag - 2e-3) > 4e-4, name
        assert base.tube_l == truth.rig["tube_l"] != jbr.Params().tube_l
        assert not base.effects
    _, _, truth = case("null")
    assert truth.lag < 1e-3  # the null case's lag mismatch


@pytest.mark.parametrize("effect", [
    e if e in CI_EFFECTS else pytest.param(e, marks=pytest.mark.slow) for e in HIDDEN])
def test_hidden_effect_is_named_and_the_gap_halves(effect):
    d = diagnosis(effect)
    named = d.effect is not None and (d.effect == effect or effect in (d.family or ()))
    assert named, repr(d)
    assert d.gap_ratio <= 0.5, repr(d)
    assert d.effects[0] == d.effect
    assert d.params != d.baseline
    assert not d.unexplained_misfit, repr(d)


def test_the_lag_is_estimated_not_assumed():
    d = diagnosis("valve_dead_time")
    _, _, truth = case("valve_dead_time")
    assert d.lag_estimated
    assert d.observation.lag == pytest.approx(truth.lag, abs=5e-4), repr(d)
    # the transducer offsets are estimated, but here they also take up the mean-pressure
    # error of the unmodelled exponents (measured 726 Pa off: truth -247 Pa, estimate
    # 479 Pa), so they are not compared with the truth on this case (a bound that a
    # zero estimate also meets would test nothing); the next test does, without it
    assert np.all(np.abs(d.time_offsets - np.array(truth.time_offsets)) < 6e-4)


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


def test_null_case_with_a_lag_mismatch_names_nothing():
    """The ±2 % error of the polytropic exponents leaves a misfit well above the noise
    (on the 4-point case 2.8× on z, 2.2× on p_lower; the true exponents take it to
    0.86/1.00/1.00×): before the constants were a rival, rod_leakage mimicked it (held
    out 52 -> 5.2) and was named. Now it must be reported as the calibration error it
    is: nothing named, and the refitted constants remove the misfit."""
    d = diagnosis("null")
    assert d.effect is None and d.effects == (), repr(d)
    assert d.family is None
    assert not d.unexplained_misfit, repr(d)
    if d.misfit.large:
        assert d.calibration_error, repr(d)
        assert max(d.calibrated_misfit.ratio.values()) < workflow.MISFIT_RATIO, repr(d)
        assert "calibration error" in repr(d)
    _, _, truth = case("null")
    assert d.observation.lag == pytest.approx(truth.lag, abs=5e-4), repr(d)


@pytest.mark.slow  # five points of four cycles, the whole library: ~5 min of one core
def test_a_profile_that_finds_a_lower_cost_does_not_reject_the_right_effect():
    """Issue 12: valve_dead_time was rejected because its profile found a cost below
    the unconverged refit, and the parameter-free tube_delay adopted instead."""
    d = diagnosis("convergence", max_nfev=8)
    assert d.effect == "valve_dead_time" or (d.family and "valve_dead_time" in d.family), repr(d)
    assert d.params.valve_dead_time == pytest.approx(9.98e-3, rel=0.15), repr(d)
    continued = [w for st in d.steps for w in st.reasons.values() if "fit continued" in w]
    assert continued, repr(d)  # the character of the case: the refit was continued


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


def test_misfit_verdicts():
    """unexplained_misfit and calibration_error from the misfits alone."""
    M = workflow.Misfit
    noise = {"z": 1.0, "p_lower": 1.0}
    big, small = M({"z": 3.0, "p_lower": 1.0}, noise), M({"z": 1.1, "p_lower": 0.9}, noise)
    d = diagnosis_stub = workflow.Diagnosis.__new__(workflow.Diagnosis)
    for misfit, cal, unexpl, calerr in ((big, None, True, False), (big, small, False, True),
                                        (big, big, True, False), (small, None, False, False)):
        object.__setattr__(diagnosis_stub, "misfit", misfit)
        object.__setattr__(diagnosis_stub, "calibrated_misfit", cal)
        assert d.unexplained_misfit is unexpl and d.calibration_error is calerr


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


def test_diagnosis_api_and_report(tmp_path):
    d = diagnosis("valve_dead_time")
    text = repr(d)
    assert "Diagnosis: valve_dead_time" in text and "held-out" in text
    assert "transducer lag" in text and "estimated" in text and "misfit" in text
    html = d._repr_html_()  # a Jupyter cell's table
    assert html.startswith("<table") and ">valve_dead_time<" in html
    assert "new valve_dead_time" in html
    assert list(d.ranking.columns)[:3] == ["candidate", "score", "step"]
    assert {"run", "channel", "heldout_rmse", "ci_low", "ci_high"} <= set(d.before.columns)
    assert np.all(d.before["ci_low"] <= d.before["heldout_rmse"] + 1e-12)
    b = d.before.set_index(["run", "channel"])["heldout_rmse"]
    a = d.after.set_index(["run", "channel"])["heldout_rmse"]
    assert (a <= b).mean() > 0.9  # the repaired model predicts the held-out runs better
    assert d.params.valve_dead_time == pytest.approx(8e-3, rel=0.1)
    path = d.report(tmp_path / "rep")
    html = path.read_text()
    assert "data:image/png;base64" in html and "Discrepancy diagnosis" in html
    assert "valve_dead_time" in html and "Transducer lag" in html
    # identifiability of the named effect: checked, shown, and its value the same at
    # every operating point
    idf = d.steps[0].identifiability["valve_dead_time"]
    assert idf.ok and idf.multiple_corr["valve_dead_time"] < 0.99
    assert len(idf.profile["valve_dead_time"]) == 2
    runs, _, _ = case("valve_dead_time")
    assert [lab for lab, _, _ in idf.per_point["valve_dead_time"]] == [
        f"{r.params.p_feed / 6894.757293168361:.3g} psig, {r.params.frequency:.3g} Hz, "
        f"{r.params.m_load:.3g} kg" for r in runs]
    for _, v, se in idf.per_point["valve_dead_time"]:
        assert abs(v - 8e-3) < max(4 * se, 5e-4)
    assert "Identifiability of valve_dead_time: identifiable" in html
    # the page as a reader opens it: no console errors, every figure loaded, not blank
    page = check_page(path)
    page.assert_ok(min_images=2 + len(d.measurements))
    assert page.images_total == html.count("<img")
    loc = d.baseline_localisation
    assert loc.n_significant > 0 and loc.where(3)
    # the measurement answers late at the edges, relative to the baseline. The > 4 ms of
    # before 08497b1 cannot hold once the instruments are not told: the baseline takes
    # up most of the 8 ms dead time in its empirical parameters (a slower valve path),
    # in its estimated transducer lag (pressures: on this case it sits on the 5 ms bound
    # of its prior, 1.2 ms above the truth's 3.77 ms) and in the camera offsets (z, at
    # most the 1 ms sync prior). Measured on this CI case (3 points x 3 cycles): z
    # +1.25, p_lower +0.0, p_upper +1.0 ms (on the 4-point, 4-cycle case: z +2.0,
    # p_lower +1.25, p_upper +2.5 ms). So the camera, which no lag can absorb, and the
    # upper transducer must show it; the lower one's lateness is the lag estimate's
    assert loc.lags["z"] >= 1e-3 and loc.lags["p_upper"] >= 0.75e-3, loc.lags
    assert loc.lags["p_lower"] >= 0.0, loc.lags
    # and the repaired model is on time at every edge: the dead time explains it
    assert max(abs(v) for v in d.final_localisation.lags.values()) <= 0.5e-3, \
        d.final_localisation.lags


def test_misfit_is_measured_against_the_noise_floor():
    d = diagnosis("valve_dead_time")
    m = d.baseline_misfit
    assert set(m.rmse) == {"z", "p_lower", "p_upper"}
    # z is judged against at least the quantisation floor q/sqrt(12)
    assert m.noise["z"] >= rc.Z_STEP / np.sqrt(12) * (1 - 1e-9)
    assert m.large and m.ratio["z"] > workflow.MISFIT_RATIO
    assert not d.misfit.large and d.misfit.ratio["z"] < m.ratio["z"]


def test_bad_input():
    runs, _, _ = case("null")
    with pytest.raises(ValueError, match="unknown candidate 'leaks'"):
        jbr.diagnose(runs, candidates=["leaks"])
    with pytest.raises(ValueError, match=r"margin=1\.5"):
        jbr.diagnose(runs, margin=1.5)
    with pytest.raises(ValueError, match="need at least 3 distinct"):
        jbr.diagnose(runs[:2])
    with pytest.raises(ValueError, match="fit_lag=False fixes the transducer lag"):
        jbr.diagnose(runs, fit_lag=False)
    with pytest.raises(ValueError, match=r"observation.lag=0.008 .* prior range 0-0.005 s"):
        jbr.diagnose(runs, observation=jbr.Observation(lag=8e-3))
    with pytest.raises(ValueError, match="top=0"):
        jbr.diagnose(runs, top=0)


def test_cli_diagnose(tmp_path, capsys):
    from jbr.cli import main

    runs, base, truth = case("rod_leakage")
    for m in runs:
        m.to_csv(tmp_path / f"{m.name}.csv")
    rc_ = main(["diagnose", str(tmp_path / "*.csv"), "--candidates", "rod_leakage",
                "--report", str(tmp_path / "rep"), "--no-progress", "--max-effects", "1",
                "--set", f"tube_l={base.tube_l}"])
    assert rc_ == 0
    out = capsys.readouterr().out
    assert "Diagnosis: rod_leakage" in out, out
    assert "(estimated, prior 0-5 ms)" in out  # no --lag: the lag is estimated
    # the values, not only the words: the lag printed is the truth's within 0.5 ms, and
    # the gap printed shrank by at least half
    import re

    lag = float(re.search(r"transducer lag ([0-9.]+) ms", out).group(1))
    assert lag == pytest.approx(truth.lag * 1e3, abs=0.5), out
    before, after = map(float, re.search(r"noise units\): ([0-9.]+) -> ([0-9.]+)", out).groups())
    assert after <= 0.5 * before, out
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "rod_leakage" in html and "data:image/png;base64" in html


def test_the_package_is_not_hidden_by_its_function():
    """``jbr.diagnose`` is the function; its package has a name of its own."""
    import types

    assert isinstance(jbr.discrepancy, types.ModuleType)
    assert jbr.discrepancy.__name__ == "jbr.discrepancy"
    assert callable(jbr.diagnose) and jbr.diagnose is jbr.discrepancy.diagnose
    assert workflow.diagnose is jbr.diagnose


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
