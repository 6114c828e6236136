"""The discrepancy workflow on data in which the effect is hidden (the CI tier; the
larger tier is bench/diagnose_benchmark.py)."""

import numpy as np
import pytest

import jbr
from _browser import check_page
from synthetic import HIDDEN, TRUE_RIG, hidden_case, make_runs, OPERATING_POINTS

_cache: dict = {}


def run_case(effect, seed=0, **kw):
    key = (effect, seed, tuple(sorted(kw.items())))
    if key not in _cache:
        runs, base = hidden_case(effect, seed=seed, **kw)
        _cache[key] = jbr.diagnose(runs, base=base, progress=False)
    return _cache[key]


@pytest.mark.parametrize("effect", list(HIDDEN))
def test_hidden_effect_is_named_and_the_gap_halves(effect):
    d = run_case(effect, seed=0)
    named = d.effect is not None and (d.effect == effect or effect in (d.family or ()))
    assert named, repr(d)
    assert d.gap_ratio <= 0.5, repr(d)
    assert d.effects[0] == d.effect
    assert d.params != d.baseline


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_null_cases_name_nothing(seed):
    d = run_case(None, seed=seed)
    assert d.effect is None and d.effects == (), repr(d)
    assert d.family is None


def test_out_of_library_effect_is_not_claimed_with_false_confidence(record_property):
    """Polytropic exponents of the rig differ from the model's (not a §8 effect): the
    workflow must name nothing, or flag the structure that remains."""
    runs = make_runs(TRUE_RIG.replace(k_in=1.2, k_out=1.2, k_vol=1.4), OPERATING_POINTS[:4],
                     n_cycles=4, seed=7, time_offset=None)
    # one round: what matters is whether the first claim is made with confidence
    d = jbr.diagnose(runs, base=jbr.Params(), progress=False, max_effects=1)
    # recorded (junit XML property and the captured log): what the workflow says
    record_property("diagnosis", repr(d))
    print(repr(d))
    assert d.effect is None or len(d.unexplained) > 0, repr(d)


def test_diagnosis_api_and_report(tmp_path):
    d = run_case("valve_dead_time", seed=0)
    text = repr(d)
    assert "Diagnosis: valve_dead_time" in text and "held-out" in text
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
    assert "valve_dead_time" in html
    # identifiability of the named effect: checked, shown, and its value the same at
    # every operating point
    idf = d.steps[0].identifiability["valve_dead_time"]
    assert idf.ok and idf.multiple_corr["valve_dead_time"] < 0.99
    assert len(idf.profile["valve_dead_time"]) == 2
    assert [lab for lab, _, _ in idf.per_point["valve_dead_time"]] == [
        f"{p / 6894.757293168361:.3g} psig, {f:.3g} Hz, {m:.3g} kg"
        for p, f, m in [(r.params.p_feed, r.params.frequency, r.params.m_load)
                        for r in hidden_case("valve_dead_time", seed=0)[0]]]
    for _, v, se in idf.per_point["valve_dead_time"]:
        assert abs(v - 8e-3) < max(4 * se, 2e-4)
    assert "Identifiability of valve_dead_time: identifiable" in html
    # the page as a reader opens it: no console errors, every figure loaded, not blank
    page = check_page(path)
    page.assert_ok(min_images=2 + len(d.measurements))
    assert page.images_total == html.count("<img")
    loc = d.baseline_localisation
    assert loc.n_significant > 0 and loc.where(3)
    # measured pressures answer late at the edges relative to the baseline (which hides
    # part of the 8 ms dead time in a larger virtual tube)
    assert loc.lags["p_lower"] >= 1e-3 and loc.lags["p_upper"] >= 1e-3, loc.lags


def test_bad_input():
    runs, base = hidden_case(None, seed=0)
    with pytest.raises(ValueError, match="unknown candidate 'leaks'"):
        jbr.diagnose(runs, candidates=["leaks"])
    with pytest.raises(ValueError, match="margin=1.5"):
        jbr.diagnose(runs, margin=1.5)
    with pytest.raises(ValueError, match="need at least 3 distinct"):
        jbr.diagnose(runs[:2])


def test_cli_diagnose(tmp_path, capsys):
    from jbr.cli import main

    runs, _ = hidden_case("coulomb_friction", seed=0)
    for m in runs:
        m.to_csv(tmp_path / f"{m.name}.csv")
    rc = main(["diagnose", str(tmp_path / "*.csv"), "--candidates",
               "coulomb_friction,rod_leakage", "--report", str(tmp_path / "rep"),
               "--no-progress", "--max-effects", "1"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "Diagnosis: coulomb_friction" in out
    assert (tmp_path / "rep" / "report.html").exists()

