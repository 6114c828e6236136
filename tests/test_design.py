"""jbr.design (issue 14): the catalogue, the valve conversion, the search against a
brute-force reference built with jbr.operating_map, robustness and bad input."""

import dataclasses
import math

import numpy as np
import pytest

import jbr
from jbr import _core
from jbr.metrics import STEADY_CLASSES
from jbr.params import C1, PSI
from jbr.rigdesign import Search, Uncertainty, parse_catalogue, read_catalogue, valve_model
from jbr.rigdesign.catalogue import RHO0, T0, Valve

# the settling check off (max_cycles = n_cycles): the brute-force reference is
# jbr.operating_map, whose runs are MODEL.md §9's fixed length
SEARCH = Search(resolution=jbr.psig(10), tol=jbr.psig(2), screen_resolution=jbr.psig(20),
                n_cycles=8, n_measure=4, max_cycles=8)
LOADS, FREQS, SUPPLY = [2.0, 4.0], [4.0, 5.0], jbr.psig(80)

CAT = {
    "cylinder": [
        {"name": "2 in", "bore": "2 in", "stroke": "12 in", "rod_d": "0.3125 in",
         "n_rods": 2, "m_piston": "0.5 kg"},
        {"name": "2.5 in", "bore": "2.5 in", "stroke": "12 in", "rod_d": "0.625 in",
         "m_piston": "0.9 kg", "port_d": "6 mm"},
    ],
    "tube": [{"name": "3/8", "d": "0.375 in", "lengths": ["0.5 m"]}],
    "valve": [{"name": "thesis", "C": 10.094, "b": 0.528, "port_radius": "6.35 mm"},
              {"name": "3/8", "C": 5.9, "b": 0.30, "port_radius": "4 mm"}],
}


def _cat(**change):
    raw = {k: [dict(e) for e in v] for k, v in CAT.items()}
    for k, v in change.items():
        raw[k] = v
    return parse_catalogue(raw)


def _brute_force(cat, supply):
    """Every design mapped directly with jbr.operating_map (not the design search)."""
    p_lo, p_hi = SEARCH.p_range(jbr.rigdesign.Duty(LOADS, FREQS, supply=supply))
    out = {}
    for d in cat.designs():
        om = jbr.operating_map(d.params, frequency=FREQS, m_load=LOADS, p_range=(p_lo, p_hi),
                               resolution=SEARCH.resolution, band=jbr.psig(5), tol=SEARCH.tol,
                               n_cycles=SEARCH.n_cycles, n_measure=SEARCH.n_measure,
                               progress=False)
        p = om["p_feed_robust"].values
        ok = bool(np.all(np.isfinite(p)) and np.all(p <= supply))
        out[d.name] = (ok, float(np.mean(om["air_nlpm_at_robust"].values)), p)
    return out


@pytest.fixture(scope="module")
def nominal():
    cat = _cat()
    res = jbr.design(cat, loads=LOADS, frequencies=FREQS, supply=SUPPLY, search=SEARCH,
                     n_samples=0, require_periodic=False, progress=False)
    return cat, res


def test_finds_the_brute_force_best_and_ranks_the_rest(nominal):
    cat, res = nominal
    ref = _brute_force(cat, SUPPLY)
    feasible = sorted((v[1], k) for k, v in ref.items() if v[0])
    assert feasible, "the test catalogue must have a feasible design"
    assert len(feasible) >= 2  # a ranking to compare
    t = res.table()
    got = [n for n, f in zip(t["design"], t["feasible_nominal"]) if f]
    assert got == [k for _, k in feasible]
    assert res.best.name == feasible[0][1]
    assert set(t["design"][~t["feasible_nominal"]]) == {k for k, v in ref.items() if not v[0]}
    for k, (ok, air, p) in ref.items():  # mapped figures are the map's, exactly
        row = t[t["design"] == k].iloc[0]
        if row["stage"] != "screened out":
            assert row["p_required_psig"] == pytest.approx(np.max(p) / PSI, rel=1e-12,
                                                           nan_ok=True)
            if ok:
                assert row["air_nlpm_mean"] == pytest.approx(air, rel=1e-12)


def test_constraints_hold_in_every_feasible_design(nominal):
    cat, res = nominal
    limit = float(np.nanmedian([res.rows[i].get("impact", np.nan) for i in res.nominal]))
    res2 = jbr.design(cat, loads=LOADS, frequencies=FREQS, supply=SUPPLY, search=SEARCH,
                      n_samples=0, require_periodic=False, impact_limit=limit, progress=False)
    for r in (res, res2):
        for k, i in enumerate(r.ranking):
            if r.rows[i].get("feasible"):
                m = r.duty_map(k + 1)
                assert np.all(m["p_robust_psig"] <= SUPPLY / PSI)
                if r.duty.impact_limit is not None:
                    assert np.all(m["impact_speed"] <= limit)
    n1 = int(res.table()["feasible_nominal"].sum())
    n2 = int(res2.table()["feasible_nominal"].sum())
    assert n2 < n1  # the limit bit
    assert "impact" in " ".join(res2.table()["why"])


# The robustness pair, found by computation: the 18 designs of 1.5/2/2.5 in cylinders x
# 1/4 and 3/8 in tubes x the three valves below, mapped on this duty (SEARCH) at nominal
# cf and at 0.75 x cf. Among the designs meeting the duty at both, "1.5 in, 1/4 in tube,
# 3/8 in valve" needs the least air (85.7 NL/min at 36.0 psig) but 71.8 psig at 0.75 x cf;
# "1.5 in, 3/8 in tube, thesis valve" needs more air (89.0 NL/min at 33.6 psig) and only
# 38.4 psig at 0.75 x cf. A supply midway between the two low-cf needs separates them.
# (The product of these parts has two more designs; the test is about the pair.)
PAIR = {
    "cylinder": [{"name": "1.5 in", "bore": "1.5 in", "stroke": "8 in", "rod_d": "0.625 in",
                  "m_piston": "0.4 kg"}],
    "tube": [{"name": "1/4", "d": "0.25 in", "lengths": ["0.5 m"]},
             {"name": "3/8", "d": "0.375 in", "lengths": ["0.5 m"]}],
    "valve": [{"name": "thesis", "C": 10.094, "b": 0.528, "port_radius": "6.35 mm"},
              {"name": "3/8", "C": 5.9, "b": 0.30, "port_radius": "4 mm"}],
}
LEAN, ROBUST = "1.5 in | 1/4 x 0.5 m | 3/8", "1.5 in | 3/8 x 0.5 m | thesis"


def test_a_nominally_better_design_failing_at_low_cf_ranks_below_a_robust_one():
    cat = parse_catalogue(PAIR)
    supply = jbr.psig(55)
    kw = dict(loads=LOADS, frequencies=FREQS, supply=supply, search=SEARCH,
              require_periodic=False, progress=False, objective="air")
    nom = jbr.design(cat, n_samples=0, **kw).table().set_index("design")
    # nominally the lean design is the better one: both feasible, it needs less air
    assert nom.loc[LEAN, "feasible_nominal"] and nom.loc[ROBUST, "feasible_nominal"]
    assert nom.loc[LEAN, "air_nlpm_mean"] < nom.loc[ROBUST, "air_nlpm_mean"]
    assert nom.loc[LEAN, "rank"] < nom.loc[ROBUST, "rank"]
    unc = Uncertainty.from_ranges(cf=(0.6, 0.8))  # 0.75 x to 1 x the catalogue's cf
    res = jbr.design(cat, uncertainty=unc, n_samples=4, top=4, **kw)
    t = res.table().set_index("design")
    assert t.loc[LEAN, "stage"] == "uncertainty" and t.loc[ROBUST, "stage"] == "robust"
    assert t.loc[ROBUST, "p_meet"] == 1.0
    assert t.loc[LEAN, "p_meet"] < res.confidence
    assert t.loc[ROBUST, "rank"] < t.loc[LEAN, "rank"]  # the order the nominal maps reverse
    # and the lean design fails at the low end of cf: every failing sample's cf lies
    # below every passing one's
    i = [d.name for d in res.designs].index(LEAN)
    cf = res.samples[:, list(unc.names).index("cf")]
    ok = np.array([j.feasible for j in res.per_sample[i]])
    assert (~ok).any() and cf[~ok].max() < cf[ok].min()
    assert all("> supply" in j.why or "no robust pressure" in j.why
               for j in res.per_sample[i] if not j.feasible)


@pytest.mark.parametrize("C,b,rh", [(10.094, 0.528, 6.35e-3), (3.6, 0.32, 3e-3),
                                    (5.9, 0.30, 4e-3)])
def test_valve_conversion_reproduces_the_catalogue_choked_flow(C, b, rh):
    v = Valve("v", C * 1e-8, b, rh)
    vm = valve_model(v)
    assert vm.iso_b == b
    # the model's area at full spool travel, from the kernel's Table 3-2 and segments
    big = 1.0
    area = _core.valve_areas(np.array([0.017]), rh, big, 1e6, 1e6, 1.0)[0, 1]
    pu, T = 101325 + 6e5, 300.0
    g_model = _core.mass_flow(np.array([pu]), np.array([0.2 * pu]), vm.cf * area, T,
                              "iso6358", 0.999, b)[0]
    g_iso = RHO0 * (C * 1e-8) * pu * math.sqrt(T0 / T)  # ISO 6358 choked flow
    assert g_model == pytest.approx(g_iso, rel=1e-5)
    assert vm.cf == pytest.approx(C * 1e-8 * RHO0 * math.sqrt(T0) / (area * C1), rel=1e-5)


def test_builtin_catalogue_has_the_thesis_rig():
    cat = jbr.rigdesign.builtin_catalogue()
    rigs = [d for d in cat.designs() if "rods (thesis)" in d.name and "3/8 in (thesis)" in d.name
            and "C 10.09" in d.name]
    assert len(rigs) == 1
    p, q = rigs[0].params, jbr.Params()
    for f in ("bore", "stroke", "rod_d", "n_rods", "tube_d", "tube_l", "valve_rh", "m_piston"):
        assert getattr(p, f) == pytest.approx(getattr(q, f), rel=1e-3), f
    assert p.cf == pytest.approx(0.8, rel=1e-4)
    bores = sorted({d.cylinder.bore / 0.0254 for d in cat.designs()})
    assert bores[0] == pytest.approx(0.75) and bores[-1] == pytest.approx(4.0)


@pytest.mark.parametrize("change,match", [
    ({"cylinder": [{"name": "x", "bore": "2 in", "stroke": "12 in", "rod_d": "5 mm",
                    "colour": "red"}]}, r"unknown key\(s\) \['colour'\]"),
    ({"cylinder": [{"name": "x", "bore": "-2 in", "stroke": "12 in", "rod_d": "5 mm"}]},
     r"bore=-0.0508: must be a positive"),
    ({"cylinder": []}, r"no \[\[cylinder\]\] entries"),
    ({"tube": [{"d": "0.375 in", "lengths": []}]}, "lengths is empty"),
    ({"valve": [{"C": 10.0, "b": 1.5, "port_radius": "6 mm"}]}, "b=1.5"),
    ({"valve": [{"C": 900.0, "b": 0.3, "port_radius": "2 mm"}]}, "needs cf"),
    ({"pump": []}, r"unknown key\(s\) \['pump'\]"),
    ({"cylinder": [{"name": "x", "bore": "2 in", "stroke": "12 kg", "rod_d": "5 mm"}]},
     "unit 'kg'"),
])
def test_bad_catalogue_input(change, match):
    with pytest.raises(ValueError, match=match):
        _cat(**change)


def test_bad_catalogue_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[[cylinder]]\nbore = \n")
    with pytest.raises(ValueError, match="not valid TOML"):
        read_catalogue(p)
    with pytest.raises(ValueError, match="cannot be read"):
        read_catalogue(tmp_path / "missing.toml")


def test_stroke_shorter_than_the_motion_needs():
    with pytest.raises(ValueError, match=r"min_stroke=0.5 m: every cylinder's stroke"):
        jbr.design(_cat(), loads=LOADS, frequencies=FREQS, min_stroke=0.5, search=SEARCH)


def test_duty_outside_every_design_says_by_how_much():
    res = jbr.design(_cat(), loads=[60.0], frequencies=[8.0], supply=jbr.psig(20),
                     search=SEARCH, progress=False)
    assert res.status == "none" and res.best is None
    t = res.table()
    assert (~t["feasible_nominal"]).all()
    assert all(("short of" in w) or ("psig" in w) for w in t["why"])
    assert "no design meets the duty" in repr(res)


def test_bad_duty_and_refusal():
    with pytest.raises(ValueError, match="frequencies=-1"):
        jbr.design(_cat(), loads=LOADS, frequencies=[-1.0])
    with pytest.raises(ValueError, match="objective='cost'"):
        jbr.design(_cat(), loads=LOADS, frequencies=FREQS, objective="cost")
    with pytest.raises(ValueError, match="pass yes=True"):
        jbr.design(_cat(), loads=LOADS, frequencies=FREQS, max_seconds=1e-3)


def test_report_pareto_and_cli(nominal, tmp_path, capsys):
    _, res = nominal
    page = res.report(tmp_path / "rep")
    text = page.read_text()
    assert "Rig design" in text and "data:image/png;base64" in text
    assert "<table" in res._repr_html_()
    fig = res.pareto()
    assert fig.axes[0].get_xlabel().startswith("highest robust pressure")
    cat = tmp_path / "cat.toml"
    cat.write_text('[[cylinder]]\nbore = "0.75 in"\nstroke = "4 in"\nrod_d = "0.25 in"\n'
                   '[[tube]]\nd = "0.25 in"\nlengths = ["0.5 m"]\n'
                   '[[valve]]\nC = 3.6\nb = 0.32\nport_radius = "3 mm"\n')
    from jbr.cli import main

    rc = main(["design", "--catalog", str(cat), "--load", "20", "--frequency", "6",
               "--supply", "30psig", "--no-progress", "--cycles", "6",
               "--report", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert rc == 1 and "no design meets the duty" in out
    assert "1 designs x 1 duty points, estimated" in out
    assert (tmp_path / "out" / "index.html").exists()
    assert main(["design", "--catalog", str(tmp_path / "nope.toml"), "--load", "2",
                 "--frequency", "4"]) == 2


# ------------------------------------------------------------------ settling check
# the thesis rig where MODEL.md's 12 cycles end in a transient (8 Hz / 3 kg settles by
# cycle 15-20; 6.5 Hz / 4 kg ends period-2) at frequencies whose cycle is not a whole
# number of 1 ms samples (5.5, 6.5, 7 Hz: a continuation starts off the boundary)
SETTLE_POINTS = [(f, m, p) for f in (5.5, 6.5, 7.0, 8.0) for m in (3.0, 4.0, 6.0)
                 for p in (60.0, 100.0)]


@pytest.fixture(scope="module")
def settled():
    from jbr.rigdesign.settling import settled_grid

    rigs = [jbr.Params(frequency=f, m_load=m, p_feed=jbr.psig(p)) for f, m, p in SETTLE_POINTS]
    out, stats = settled_grid(rigs, n_cycles=12, n_measure=5, step=12, max_cycles=38,
                              desc="test", progress=False)
    return rigs, out, stats


def test_settling_continues_only_unsettled_runs(settled):
    from jbr.rigdesign.settling import SETTLED, UNSETTLED
    from jbr.sweep import run_grid

    rigs, out, stats = settled
    first = run_grid(rigs, n_cycles=12, n_measure=5, progress=False)
    unsettled = first["steady"] == UNSETTLED
    assert unsettled.sum() >= 4 and (~unsettled).sum() >= 4  # both kinds among the points
    assert stats.runs == len(rigs) and stats.continued == int(unsettled.sum())
    np.testing.assert_array_equal(out["cycles"][~unsettled], 12)
    for k in ("a_mix", "air_nlpm", "amplitude", "spread"):  # untouched where settled
        np.testing.assert_array_equal(out[k][~unsettled], first[k][~unsettled])
    assert set(out["cycles"][unsettled]) <= {25, 38}
    # some settle on the way, the rest are unsettled at the maximum, and the record adds up
    now = np.isin(out["steady"], SETTLED)
    assert now[unsettled].any()
    assert sum(stats.settled_at.values()) == int(now.sum())
    assert stats.unsettled == int((out["steady"] == UNSETTLED).sum())
    assert stats.continuation_runs == int(((out["cycles"] - 12) // 13).sum())
    assert stats.restarted == 0  # the thesis rig's state is (z, v, p_L, p_U)


def test_settled_figures_are_those_of_one_long_run(settled):
    """The independent route: each continued point simulated once from rest for the
    cycles its figures claim, and classified directly by jbr.metrics."""
    rigs, out, _ = settled
    cont = np.flatnonzero(out["cycles"] > 12)
    assert cont.size >= 4
    assert {rigs[i].frequency for i in cont} & {5.5, 6.5, 7.0}  # off-boundary starts
    for i in cont:
        n = int(out["cycles"][i])
        m = jbr.metrics(jbr.simulate(rigs[i], n_cycles=n), n_cycles=n, n_measure=5)
        assert m.steady == STEADY_CLASSES[out["steady"][i]], SETTLE_POINTS[i]
        # equal to rounding, amplified by the motion: the continuation's valve clock is
        # shifted by the lead, so its spool position differs in the last bit (6e-16 m),
        # which the default rig grows to 1e-13 m of z within 1 s, and an instant known in
        # advance can then fall on the other side of a step's end (1.5e-10 m of z over
        # 13 cycles at 8 Hz / 6 kg, dt = 1/3000 s); over 25-38 cycles the worst figure
        # measured was 5.5e-8 relative ('spread', 6.5 Hz / 3 kg, kernel
        # 9b24000, steps cut at the RHS switches), 1.1e-8 for a peak: 3x allowed. The
        # spread is a difference of a_mix values, as close to 0 as the run is steady
        # (2.8e-3 m/s² at 8 Hz / 6 kg): its rounding scales with a_mix (5.2e-9 m/s² there,
        # 1.9e-6 of itself, 2.7e-10 of a_mix), so it is held to the same 2e-7 of a_mix
        for k in ("a_mix", "a_up", "a_down", "amplitude", "air_nlpm"):
            assert out[k][i] == pytest.approx(getattr(m, k), rel=2e-7), (SETTLE_POINTS[i], k)
        assert out["spread"][i] == pytest.approx(m.spread, rel=2e-7, abs=2e-7 * m.a_mix), (
            SETTLE_POINTS[i], "spread")


def test_cli_refuses_a_run_of_hours_without_yes(capsys, pin_kernel_rate):
    from jbr.cli import main

    # a pinned kernel rate on one thread, not this machine's rate on all its cores (the
    # measured one put this run at 44 min on a Zen 5)
    pin_kernel_rate(2e6)
    args = ["design", "--load", "2:10:30", "--frequency", "4:8:30", "--no-progress",
            "--threads", "1"]
    est = jbr.rigdesign.design_estimate(loads=np.linspace(2, 10, 30),
                                        frequencies=np.linspace(4, 8, 30), threads=1)
    assert est > 3600  # the built-in catalogue against 900 duty points: hours
    assert main(args) == 2
    cap = capsys.readouterr()
    assert "estimated" in cap.out
    assert "pass yes=True (--yes)" in cap.err and " h on this machine" in cap.err


def test_design_settles_the_runs_it_decides_on():
    """The thesis rig at 7-8 Hz: at 12 cycles its runs at the robust pressures are
    transients; with the settling check every duty point's answer is reproduced by one
    long run from rest of the length the result states (class, a_mix above target,
    air)."""
    cat = parse_catalogue({k: [v[0]] for k, v in CAT.items()})  # the thesis rig alone
    search = Search(resolution=jbr.psig(10), tol=jbr.psig(2), screen_resolution=jbr.psig(20),
                    max_cycles=38)
    kw = dict(loads=[3.0, 5.0], frequencies=[7.0, 8.0], supply=jbr.psig(100), n_samples=0,
              progress=False)
    off = jbr.design(cat, search=dataclasses.replace(search, max_cycles=12), **kw)
    assert "no repeatable motion" in off.table()["why"][0]  # what the settling check is for
    res = jbr.design(cat, search=search, **kw)
    st = res.settling["nominal"]
    assert st.continued > 0 and st.continuation_runs >= st.continued
    assert "were continued" in res.summary()
    assert res.status == "found"  # settled, the rig meets the duty it was refused
    pp = res.nominal[0].per_point
    assert (pp["cycles"] > 12).any()
    for k, (f, m) in enumerate(res.duty.points):
        if not np.isfinite(pp["p_robust"][k]):
            continue
        n = int(pp["cycles"][k])
        rig = cat.designs()[0].params.replace(frequency=f, m_load=m, p_feed=pp["p_robust"][k])
        mt = jbr.metrics(jbr.simulate(rig, n_cycles=n), n_cycles=n, n_measure=5)
        assert mt.steady == STEADY_CLASSES[pp["steady"][k]], (f, m)
        assert mt.a_mix >= jbr.A_MIX_GOOD
        assert mt.air_nlpm == pytest.approx(pp["air_nlpm"][k], rel=1e-9)


@pytest.mark.parametrize("change,match", [
    (dict(max_cycles=10), r"max_cycles=10: must be at least n_cycles=12"),
    (dict(settle_step=3), r"settle_step=3: must be at least n_measure=5"),
    (dict(n_cycles=0), r"n_cycles=0: must be a whole number of cycles >= 1"),
    (dict(n_measure=13), r"n_measure=13: must be at most n_cycles=12"),
])
def test_bad_search_settings(change, match):
    with pytest.raises(ValueError, match=match):
        Search(**change)
