"""The discrepancy workflow on data in which the effect is hidden (the CI tier; the
larger tier is bench/diagnose_benchmark.py): naming an effect, the lag estimated, the
null case, the Diagnosis API, report and command line. Calibration rivals, nested
refits, the Coulomb cases and the out-of-library case are in
test_diagnose_calibration.py; the cases themselves in _diagnose_cases.py."""

import numpy as np
import pytest

import jbr
import reference_cases as rc
from _browser import check_page
from _diagnose_cases import (
    CI_EFFECTS,
    HIDDEN,
    case,
    diagnosis,
)
from jbr.discrepancy import workflow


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
