"""The identifiability checks of the discrepancy workflow (jbr.discrepancy.identify) on
small least-squares problems whose answer is known: a well-posed new parameter passes,
a collinear one, one with a flat profile and one that differs between operating points
are each caught for the right reason. The parameters have the real scales (a leak area
in m² beside a discharge coefficient), which the covariance must survive."""

from dataclasses import replace

import numpy as np
import pytest

import jbr
from jbr._estimation import optimise
from jbr.discrepancy import identify, workflow

BOUNDS = {"cf": (0.1, 2.0), "lv": (0.01, 1.0), "leak_cross_area": (0.0, 1e-4)}
TRUE = {"cf": 0.9, "lv": 0.4, "leak_cross_area": 1.5e-6}
NEW = ("leak_cross_area",)
FREE = ("cf", "lv", *NEW)


def leak_effect(a: float, kink: float | None) -> float:
    u = a * 1e6
    return min(u, kink) if kink is not None else u


class ToyProblem:
    """r = (model − y) / σ per point, model = cf·x₁ + lv·x₂ + g(area)·x₃ (+ x₁ again in
    the collinear case); the interface jbr.fit.optimise and the checks use."""

    def __init__(self, ms, rig, free, *, collinear=False, kink=None):
        self.ms, self.rig, self.free = ms, rig, tuple(free)
        self.collinear, self.kink = collinear, kink
        self.lo = np.array([BOUNDS[n][0] for n in self.free])
        self.hi = np.array([BOUNDS[n][1] for n in self.free])
        self.scale = np.array([max(abs(getattr(rig, n)), 1e-7) for n in self.free])
        self.blocks = [(i, "z", np.ones(m["y"].size, bool), m["sigma"]) for i, m in enumerate(ms)]
        self.n_res = int(sum(m["y"].size for m in ms))
        self.n_sims = 0

    def model(self, m, v):
        g = leak_effect(v["leak_cross_area"], self.kink)
        out = v["cf"] * m["x"][0] + v["lv"] * m["x"][1] + g * m["x"][2]
        return out + (g * m["x"][0] if self.collinear else 0.0)

    def residuals(self, theta):
        v = {n: getattr(self.rig, n) for n in TRUE}
        v.update(zip(self.free, np.asarray(theta, float)))
        self.n_sims += len(self.ms)
        return np.concatenate([(self.model(m, v) - m["y"]) / m["sigma"] for m in self.ms])

    def residuals_and_jacobian(self, theta):
        theta = np.asarray(theta, float)
        r = self.residuals(theta)
        cols = []
        for j in range(theta.size):
            h = 1e-6 * self.scale[j]
            tp = theta.copy()
            tp[j] += h
            cols.append((self.residuals(tp) - r) / h)
        return r, np.column_stack(cols)


def make_data(n_points=5, area_per_point=None, collinear=False, kink=None, seed=0):
    rng = np.random.default_rng(seed)
    ms = []
    for k in range(n_points):
        x = rng.normal(size=(3, 200))
        v = dict(TRUE)
        if area_per_point is not None:
            v["leak_cross_area"] = area_per_point[k]
        tp = ToyProblem([{"x": x, "y": np.zeros(200), "sigma": 1.0}], jbr.Params(), FREE,
                        collinear=collinear, kink=kink)
        y = tp.model({"x": x}, v) + 0.05 * rng.normal(size=200)
        ms.append({"x": x, "y": y, "sigma": 0.05})
    return ms


def check(ms, **kw):
    rig = jbr.Params(**{n: TRUE[n] for n in ("cf", "lv")}, leak_cross_area=TRUE["leak_cross_area"])

    def make_problem(sub, r, free):
        return ToyProblem(sub, r, free, **kw)

    prob = make_problem(ms, rig, FREE)
    best = optimise(prob, [np.array([1.0, 0.5, 1e-6])], 200)
    theta, cost = best.x, best.cost
    folds = [[k] for k in range(len(ms))]
    idf, n_sims = identify.identifiability(prob, theta, FREE, NEW, cost, make_problem, folds,
                                           ms, rig)
    assert n_sims > 0
    return idf, theta


def test_a_well_posed_parameter_passes_all_three_checks():
    idf, theta = check(make_data())
    assert idf.ok, idf.reason
    assert theta[2] == pytest.approx(1.5e-6, rel=0.02)
    assert idf.multiple_corr["leak_cross_area"] < 0.3
    assert idf.condition < 3
    # a linear model has an exactly quadratic profile: the rise is what J predicts
    for _val, rise, pred in idf.profile["leak_cross_area"]:
        assert rise == pytest.approx(pred, rel=0.05)
    assert len(idf.per_point["leak_cross_area"]) == 5
    assert idf.spread["leak_cross_area"] < 0.05
    assert idf.q_pvalue["leak_cross_area"] > 0.001


def test_a_parameter_collinear_with_the_others_is_caught():
    # the leak's effect g·(x₁ + x₃) is a combination the fit can't split from cf·x₁ ...
    # only when x₃ adds nothing: make x₃ = 0 so the leak column equals the cf column
    ms = make_data(collinear=True)
    for m in ms:
        m["x"][2] = 0.0
    idf, _ = check(ms, collinear=True)
    assert not idf.ok
    assert "collinear" in idf.reason and idf.multiple_corr["leak_cross_area"] > 0.999


def test_a_flat_profile_is_caught():
    # the model's leak saturates half a standard error above the estimate: beyond the
    # kink the data say nothing, so the profile is flat on that side although the
    # Jacobian at the optimum (and so the standard error) looks just as before
    ms = make_data()
    idf0, theta0 = check(ms)
    kink = (theta0[2] + 0.5 * idf0.se["leak_cross_area"]) * 1e6
    idf, theta = check(ms, kink=kink)
    assert theta[2] == pytest.approx(theta0[2], rel=1e-6)
    assert idf.se["leak_cross_area"] == pytest.approx(idf0.se["leak_cross_area"], rel=1e-3)
    assert not idf.ok
    assert "profile of leak_cross_area is flat" in idf.reason


def test_a_value_that_differs_between_operating_points_is_caught():
    idf, _ = check(make_data(area_per_point=[0.6e-6, 1.0e-6, 1.5e-6, 2.0e-6, 2.6e-6]))
    assert not idf.ok
    assert "unstable across operating points" in idf.reason
    assert idf.spread["leak_cross_area"] > identify.MAX_SPREAD


# --- the decision among candidates that passed ------------------------------------------


def test_decision_names_the_best_or_nothing():
    assert workflow._decide([], 10.0, 0.05) == (None, None)
    assert workflow._decide([("cross_leakage", 1.0), ("rod_leakage", 1.02)], 10.0, 0.05) \
        == ("cross_leakage", None)  # not a family: leaks are told apart by the data


def test_delay_pair_is_a_family_only_when_the_data_cannot_tell_them_apart():
    # both explain the gap 10 -> 1 alike (within 5 % of the 9 explained): the family
    fam = ("valve_dead_time", "tube_delay")
    assert workflow._decide([("tube_delay", 1.0), ("valve_dead_time", 1.3)], 10.0, 0.05) \
        == ("tube_delay", fam)
    # the other member explains clearly less: the best one alone
    assert workflow._decide([("valve_dead_time", 1.0), ("tube_delay", 2.0)], 10.0, 0.05) \
        == ("valve_dead_time", None)
    # only one member passed
    assert workflow._decide([("valve_dead_time", 1.0), ("coulomb_friction", 1.01)], 10.0,
                            0.05) == ("valve_dead_time", None)
    # the CI valve_dead_time case: both explain 99 % of a gap of 3384, but the other
    # member predicts 28x worse held out: told apart
    assert workflow._decide([("valve_dead_time", 2.894), ("tube_delay", 81.281)], 3384.186,
                            0.05) == ("valve_dead_time", None)


def test_a_parameter_free_effect_must_beat_its_parametrised_rival():
    # issue 12: tube_delay (no free parameter) was adopted while valve_dead_time, the
    # truth, had failed only because its refit had not converged
    decide = workflow._decide
    # the rival, refitted, explains clearly more (even though it failed a test): no name
    assert decide([("tube_delay", 2.0)], 10.0, 0.05,
                  {"tube_delay": 2.0, "valve_dead_time": 1.0}) == (None, None)
    # never compared with its rival: not adopted either
    assert decide([("tube_delay", 2.0)], 10.0, 0.05, {"tube_delay": 2.0}) == (None, None)
    # the rival explains more, by less than the margin of what tube_delay explains:
    # tube_delay has not beaten it, so the family is reported, not tube_delay alone
    fam = ("valve_dead_time", "tube_delay")
    assert decide([("tube_delay", 2.0)], 10.0, 0.05,
                  {"tube_delay": 2.0, "valve_dead_time": 1.7}) == ("tube_delay", fam)
    # tube_delay beats its rival (which failed a test): adopted alone
    assert decide([("tube_delay", 2.0)], 10.0, 0.05,
                  {"tube_delay": 2.0, "valve_dead_time": 2.1}) == ("tube_delay", None)
    # a parametrised effect needs no such comparison
    assert decide([("valve_dead_time", 2.0)], 10.0, 0.05, {"valve_dead_time": 2.0}) \
        == ("valve_dead_time", None)


def test_a_profile_point_below_the_fit_is_returned_to_continue_from():
    # a fit stopped short of the optimum: its profile finds a lower cost, and the
    # verdict carries that point (the whole vector) instead of only rejecting
    ms = make_data()
    rig = jbr.Params(cf=0.9, lv=0.4, leak_cross_area=1.5e-6)

    def make_problem(sub, r, free):
        return ToyProblem(sub, r, free)

    prob = make_problem(ms, rig, FREE)
    theta = optimise(prob, [np.array([1.0, 0.5, 1e-6])], 200).x
    off = theta.copy()
    off[2] = theta[2] * 0.97  # not converged in the new parameter
    off_cost = 0.5 * float(np.sum(prob.residuals(off) ** 2))
    folds = [[k] for k in range(len(ms))]
    idf, _ = identify.identifiability(prob, off, FREE, NEW, off_cost, make_problem, folds,
                                      ms, rig)
    assert not idf.ok and "the refit had not converged" in idf.reason
    assert idf.not_converged and idf.better_cost < off_cost
    assert idf.better_theta.shape == theta.shape
    assert 0.5 * float(np.sum(prob.residuals(idf.better_theta) ** 2)) \
        == pytest.approx(idf.better_cost, rel=1e-9)


class _StubWorkflow:
    """What workflow._check_two_effects uses of a _Workflow: refits return a model whose
    held-out error is set per fitted-name tuple (``errors``), and record their starts."""

    margin, max_nfev, n_boot, seed = 0.05, 10, 10, 0

    def __init__(self, errors):
        self.base = jbr.Params()
        self.errors, self.refits = errors, []

    def log(self, msg):
        pass

    def refit(self, spec, max_nfev=None, extra_starts=()):
        self.refits.append((spec, list(extra_starts)))
        return workflow._Fitted(spec, None, 1.0, loc="localised")

    def cross_validate(self, spec):
        e = self.errors[spec.free]
        return workflow.CVResult(np.array([e, e, e]), {}, np.zeros(0), {})


def _fitted(spec, error):
    return workflow._Fitted(spec, None, 1.0,
                            workflow.CVResult(np.array([error] * 3), {}, np.zeros(0), {}),
                            loc="localised")  # a trial's fit is localised when judged


def _two_effect_rounds(wf, first_ok, second_trial_ok, err_pair, err_first):
    """Rounds that named tube_delay, then valve_dead_time (the issue 12 user case)."""
    base = ("cf", "lv", "lag")
    rig = jbr.Params(tube_delay=True, valve_dead_time=5e-3)
    final = _fitted(workflow.ModelSpec(rig, (*base, "valve_dead_time"),
                                       np.array([0.9, 0.4, 2e-3, 8e-3]),
                                       ("tube_delay", "valve_dead_time")), err_pair)
    first = workflow._Trial("tube_delay", first_ok, 0.5, _fitted(workflow.ModelSpec(
        jbr.Params(tube_delay=True), base, np.array([0.9, 0.4, 2e-3]), ("tube_delay",)),
        err_first), "")
    second = workflow._Trial("valve_dead_time", second_trial_ok, 0.1, _fitted(
        workflow.ModelSpec(jbr.Params(valve_dead_time=5e-3), (*base, "valve_dead_time"),
                           np.array([0.9, 0.4, 2e-3, 1e-4]), ("valve_dead_time",)), 9.0), "")
    return workflow._Rounds(final, ("tube_delay", "valve_dead_time"), None, (), None,
                            {"tube_delay": first, "valve_dead_time": second})


@pytest.mark.parametrize("second_trial_ok", [False, True])
def test_two_effects_are_checked_against_the_second_refitted_alone(second_trial_ok):
    """Issue 12: round 1 adopted tube_delay, round 2 valve_dead_time, whose round-1
    refit had failed (stopped short). The check refits valve_dead_time alone from the
    final model without tube_delay, not only from its round-1 verdict: here that
    explains all but 2 % of what the pair does, so it alone is kept."""
    base = ("cf", "lv", "lag")
    wf = _StubWorkflow({(*base, "valve_dead_time"): 1.02})
    rounds = _two_effect_rounds(wf, True, second_trial_ok, err_pair=1.0, err_first=3.0)
    out = workflow._check_two_effects(wf, None, rounds)
    assert out.named == ("valve_dead_time",), out.checks
    assert "valve_dead_time alone is kept" in out.checks[0]
    spec, starts = wf.refits[0]
    # refitted from the final model's values with tube_delay taken out of the rig, and
    # also from the round-1 refit
    assert spec.free == (*base, "valve_dead_time") and not spec.rig.tube_delay
    assert spec.effects == ("valve_dead_time",)
    np.testing.assert_array_equal(spec.theta, [0.9, 0.4, 2e-3, 8e-3])
    np.testing.assert_array_equal(starts[0], [0.9, 0.4, 2e-3, 1e-4])
    assert out.current.spec.free == spec.free and out.current.loc == "localised"


def test_two_effects_are_both_kept_when_each_alone_explains_clearly_less():
    base = ("cf", "lv", "lag")
    wf = _StubWorkflow({(*base, "valve_dead_time"): 1.2})
    rounds = _two_effect_rounds(wf, True, False, err_pair=1.0, err_first=3.0)
    out = workflow._check_two_effects(wf, None, rounds)
    assert out.named == ("tube_delay", "valve_dead_time")
    assert "against valve_dead_time alone" in out.checks[0] and "both kept" in out.checks[0]
    # the first alone is the better single: it is the one compared
    wf = _StubWorkflow({(*base, "valve_dead_time"): 5.0})
    out = workflow._check_two_effects(wf, None, _two_effect_rounds(wf, True, True, 1.0, 1.03))
    assert out.named == ("tube_delay",) and "tube_delay alone is kept" in out.checks[0]


class _RivalStub:
    """What workflow._against_calibration uses of a _Workflow: the rival, and a
    beyond_calibration verdict with the effect nested in it at a set held-out error."""

    n_boot, seed = 10, 0

    def __init__(self, ok, both_error):
        self.ok, self.both_error = ok, both_error

    def rival_of(self, spec):
        return _fitted(spec, 1.6)

    def beyond_calibration(self, t, rival):
        free = (*t.spec.free, "k_in", "k_out", "k_vol")
        both = _fitted(workflow.ModelSpec(t.spec.rig, free, np.r_[t.spec.theta, 1.4, 1.0, 1.2],
                                          t.spec.effects), self.both_error)
        return self.ok, "verdict", replace(both, loc=None)

    def localised(self, fit):
        return replace(fit, loc="localised")


@pytest.mark.parametrize("ok, both_error, adopted", [
    (True, 0.8, "calibrated"),  # passes both ways, predicts better nested in the rival
    (True, 1.3, "nested"),  # passes both ways, predicts better nested in the current
    (False, 0.8, None),  # not beyond the constants: rejected whatever its error
])
def test_an_effect_passing_both_ways_is_adopted_in_the_form_that_predicts_better(
        ok, both_error, adopted):
    """Issue 12's tier, coulomb_friction-08: the force passed nested in the current
    model and beyond the constants, but was adopted in the current model, where it took
    up part of a 2 % exponent error (21 N fitted for 12.5 N) and the gap fell only to
    0.56. Nested in the rival it predicts better, and that fit is the one adopted."""
    base = ("cf", "lv", "lag")
    cur = _fitted(workflow.ModelSpec(jbr.Params(), base, np.array([0.9, 0.4, 2e-3]), ()), 2.0)
    cspec = workflow.ModelSpec(jbr.Params(coulomb_force=10.0), (*base, "coulomb_force"),
                               np.array([0.9, 0.4, 2e-3, 20.0]), ("coulomb_friction",))
    t = workflow._Trial("coulomb_friction", True, 0.4, _fitted(cspec, 1.2), "PASS")
    trials, reasons = {t.cid: t}, {t.cid: "PASS"}
    workflow._against_calibration(_RivalStub(ok, both_error), cur, trials, reasons)
    out = trials[t.cid]
    assert out.ok == (adopted is not None) and out.beyond == ok
    if adopted == "calibrated":
        assert out.calibrated and out.spec.free[-3:] == ("k_in", "k_out", "k_vol")
        assert out.error == pytest.approx(0.8) and out.fit.loc == "localised"
        assert out.improve == pytest.approx((2.0 - 0.8) / 2.0)
        assert "adopted with the model's constants refitted" in reasons[t.cid]
    else:
        assert not out.calibrated and out.spec is cspec and out.error == pytest.approx(1.2)
        assert "adopted with" not in reasons[t.cid]


@pytest.mark.parametrize("eps, ok", [(0.025, True), (0.001, False)])
def test_a_collinear_parameter_is_judged_by_what_the_data_leave(eps, ok):
    """The leak's column x₃ = x₁ + eps·noise: multiple correlation 0.9997 (eps 0.025)
    or 0.9999995 (eps 0.001), both beyond MAX_MULTIPLE_CORR. At 0.9997 the 1000
    low-noise samples still pin the leak down (standard error a tenth of its value, a
    quadratic profile, the same value at every point): identifiable, as the tier's
    cross_leakage-05 and coulomb_friction-05 were, which the bound alone rejected. At
    0.9999995 the standard error exceeds half the value: not identifiable, and the
    reason names the collinearity."""
    ms = make_data()
    rng = np.random.default_rng(7)
    for m in ms:
        m["x"][2] = m["x"][0] + eps * rng.normal(size=m["x"].shape[1])
        m["y"] = (TRUE["cf"] * m["x"][0] + TRUE["lv"] * m["x"][1]
                  + TRUE["leak_cross_area"] * 1e6 * m["x"][2] + 0.05 * rng.normal(size=200))
    idf, theta = check(ms)
    assert idf.multiple_corr["leak_cross_area"] > identify.MAX_MULTIPLE_CORR
    assert idf.ok == ok, idf.reason
    if ok:
        assert theta[2] == pytest.approx(1.5e-6, rel=0.3)
        assert "collinear" in idf.summary and "pinned down" in idf.summary
    else:
        assert "collinear" in idf.reason and "not distinguishable" in idf.reason


@pytest.mark.parametrize("eps", [0.025, None])
def test_a_collinear_parameter_must_pass_the_heterogeneity_test_itself(eps):
    """The leak area differs by ±33 % between the five points: significant
    heterogeneity, a weighted spread under MAX_SPREAD. A well-posed leak (x₃
    independent, eps None) passes within the spread tolerance; a collinear one (eps
    0.025, multiple correlation 0.9997) does not, because what sets it is the sliver
    the others cannot mimic, where a point-to-point model error goes (the
    out-of-library case: a collinear supply area with a 2 % spread and Q p 1.5e-11)."""
    areas = [1.0e-6, 1.25e-6, 1.5e-6, 1.75e-6, 2.0e-6]
    ms = make_data()
    rng = np.random.default_rng(8)
    for m, a in zip(ms, areas):
        if eps is not None:
            m["x"][2] = m["x"][0] + eps * rng.normal(size=m["x"].shape[1])
        m["y"] = (TRUE["cf"] * m["x"][0] + TRUE["lv"] * m["x"][1] + a * 1e6 * m["x"][2]
                  + 0.05 * rng.normal(size=200))
    idf, _ = check(ms)
    n = "leak_cross_area"
    assert idf.q_pvalue[n] < 0.01 and idf.spread[n] < identify.MAX_SPREAD, idf.summary
    if eps is None:
        assert idf.ok, idf.reason
    else:
        assert idf.multiple_corr[n] > identify.MAX_MULTIPLE_CORR
        assert not idf.ok and "collinear" in idf.reason and "unstable" in idf.reason


def test_a_flat_profile_message_has_no_ratio_to_a_rounding_level_prediction():
    """Where the Jacobian predicts next to no rise (a side at a bound of a parameter it
    cannot fix: supply_volume at 5e-3 m³ in the timing diagnosis predicted 1.6e-15), the
    profile is still flat, and the message says so without a ratio of ~1e13 %."""
    side = identify._ProfileSide(5e-3, -1.2e-4, 1.6e-15, np.zeros(2))
    msg, cont = identify._profile_fault("supply_volume", [side], 8.3e6)
    assert cont is None and "is flat at 0.005" in msg
    assert "%" not in msg and "next to no rise (1.6e-15)" in msg
    side = identify._ProfileSide(0.7, 0.5, 40.0, np.zeros(2))
    msg, _ = identify._profile_fault("cf", [side], 8.3e6)
    assert msg.endswith("it rises 0.5, 1% of the 40 the Jacobian predicts")
    assert identify._profile_fault("cf", [identify._ProfileSide(0.7, 50, 40.0, None)],
                                   8.3e6) is None
