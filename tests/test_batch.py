"""Batch mode: results independent of thread count, batch size and order; per-run
failures reported without touching the other runs."""

import math

import numpy as np
import pytest

import jbr
from jbr.simulate import CHANNELS


def varied_params(n: int, seed: int = 0) -> list[jbr.Params]:
    rng = np.random.default_rng(seed)
    effects = [{}, {"leak_cross_area": 1e-6}, {"leak_rod_area": 8e-7},
               {"valve_dead_time": 0.005}, {"coulomb_force": 12.0},
               {"supply_volume": 2e-4, "supply_area": 5e-6}, {"tube_delay": True},
               {"fric_alpha": 0.7}, {"flow_law": "iso6358", "iso_b": 0.35}]
    out = []
    for i in range(n):
        out.append(jbr.Params(p_feed=jbr.psig(rng.uniform(15, 45)),
                              frequency=float(rng.uniform(3, 8)),
                              m_load=float(rng.uniform(2, 8)), **effects[i % len(effects)]))
    return out


def same(a: jbr.Trajectory, b: jbr.Trajectory) -> bool:
    return all(np.array_equal(getattr(a, c), getattr(b, c), equal_nan=True)
               for c in CHANNELS if getattr(a, c) is not None)


@pytest.fixture(scope="module")
def params64():
    return varied_params(64)


@pytest.fixture(scope="module")
def batch64(params64):
    return jbr.simulate_batch(params64, n_cycles=3, threads=2)


def test_batch_of_64_equals_batch_of_1(params64, batch64):
    # the 64-run batch is integrated in wide (16-lane) and narrow (8-lane) blocks, a
    # single run in a narrow one: every run must come out bit for bit the same
    assert jbr._core.N_WIDE_LANES > jbr._core.N_LANES
    for i in range(len(params64)):
        solo = jbr.simulate_batch([params64[i]], n_cycles=3, threads=1)
        assert same(solo[0], batch64[i]), f"run {i} differs"


def test_thread_count_does_not_change_results(params64, batch64):
    one = jbr.simulate_batch(params64, n_cycles=3, threads=1)
    for a, b in zip(one, batch64):
        assert same(a, b)


def test_order_of_runs_does_not_change_results(params64, batch64):
    perm = np.random.default_rng(1).permutation(len(params64))
    shuffled = jbr.simulate_batch([params64[i] for i in perm], n_cycles=3, threads=2)
    for k, i in enumerate(perm):
        assert same(shuffled[k], batch64[i])


def test_runs_sharing_a_valve_law_are_grouped_with_the_same_bits():
    # runs of one length are put side by side by valve law inside the kernel (here a
    # feed x frequency sweep with the feed outermost, dead time on every other feed):
    # the blocks then differ from the input order's, and every run must come out as it
    # does alone and as in the opposite order
    ps = [jbr.Params(p_feed=jbr.psig(12.0 + 4.0 * i), frequency=3.0 + 0.5 * j,
                     valve_dead_time=0.004 if i % 2 else 0.0)
          for i in range(3) for j in range(12)]
    res = jbr.simulate_batch(ps, t_end=0.6, threads=2)
    flipped = [ps[i * 12 + j] for j in range(12) for i in range(3)]
    res_flipped = jbr.simulate_batch(flipped, t_end=0.6, threads=2)
    for k, p in enumerate(ps):
        assert res[k].success
        solo = jbr.simulate(p, t_end=0.6)
        assert same(solo, res[k]), f"run {k} differs from its run alone"
        i, j = divmod(k, 12)  # feed i, frequency j
        assert same(res_flipped[j * 3 + i], res[k]), f"run {k} differs in the other order"


def test_runs_differing_in_cf_and_lv_share_a_valve_law_with_the_same_bits():
    # cf does not key the valve law: a lane scales its leader's passage areas by its own
    # cf (the product valve_state forms), so a cf x lv x feed sweep is one law and its
    # runs sit side by side; each must come out as alone and as in the reverse order
    ps = [jbr.Params(cf=cf, lv=lv, p_feed=jbr.psig(pf), valve_dead_time=dead)
          for cf in (0.45, 0.62, 0.9) for lv in (0.0, 0.03) for pf in (14.0, 33.0)
          for dead in (0.0, 0.006)]
    res = jbr.simulate_batch(ps, n_cycles=2, threads=2)
    rev = jbr.simulate_batch(ps[::-1], n_cycles=2, threads=1)
    for k, p in enumerate(ps):
        assert res[k].success
        assert same(jbr.simulate(p, n_cycles=2), res[k]), f"run {k} differs from its run alone"
        assert same(rev[len(ps) - 1 - k], res[k]), f"run {k} differs in the reverse order"
    # and cf is not lost in the sharing: the same law at another cf is another run
    assert not np.array_equal(res[0].z, res[8].z)


def test_runs_have_their_own_lengths(params64, batch64):
    for p, tr in zip(params64, batch64):
        assert tr.success
        assert len(tr.t) == int(np.ceil(4 / p.frequency / 1e-3 - 1e-9)) + 1  # 3 cycles + 1 (§9)
        assert tr.t[0] == 0.0
        np.testing.assert_allclose(np.diff(tr.t), 1e-3, rtol=1e-9)


def test_failure_is_reported_per_run_and_does_not_disturb_others():
    good = jbr.Params()
    # a 2e-9 m^3 lower chamber: its pressure mode is far too stiff for dt = 2e-5
    bad = jbr.Params(z0_lower=1e-6, tube_l=0.0, lv=0.0)
    res = jbr.simulate_batch([good, bad, good], n_cycles=2, check_stability=False)
    assert list(res.success) == [True, False, True]
    assert res[1].message.startswith("run 1: numerical blow-up at t=")
    assert "reduce dt" in res[1].message
    assert len(res[1].t) < len(res[0].t)
    assert np.all(np.isfinite(res[1].z))  # never a silent NaN
    assert res[1].t[-1] < 1e-3 + 1e-12  # only the samples before the blow-up
    solo = jbr.simulate_batch([good], n_cycles=2)
    assert same(res[0], solo[0]) and same(res[2], solo[0])
    with pytest.raises(jbr.SimulationError, match=r"run 1: numerical blow-up at t=\d"):
        jbr.simulate_batch([good, bad], n_cycles=2, check_stability=False, throw=True)
    assert issubclass(jbr.SimulationError, RuntimeError)


def test_unstable_dt_rejected_up_front():
    with pytest.raises(ValueError, match=r"run 1: dt=0.0001 s cannot be stable .* end-stop"):
        jbr.simulate_batch([jbr.Params(), jbr.Params(stop_k=1e10)], dt=1e-4)
    from jbr.simulate import DEFAULT_DT

    with pytest.raises(ValueError, match=rf"run 0: dt={DEFAULT_DT:g} s cannot be stable .* "
                                         r"chamber pressure"):
        jbr.simulate_batch([jbr.Params(z0_lower=1e-6, tube_l=0.0, lv=0.0)])


@pytest.mark.parametrize(("vs", "sa"), [(5e-3, 1e-4), (5e-4, 1e-5), (1e-4, 1e-4), (3e-5, 3e-5)],
                         ids=["droop-neutral", "droop-default", "stiff-supply", "small-supply"])
def test_supply_droop_stability_estimate_matches_the_kernel(vs, sa):
    """The estimate is right on both sides of it with supply droop: at a step within it
    the kernel is within 2 µm of a fine step, at 2.5× beyond it over 10 µm off (the
    relaxation's linear-tail estimate is conservative where the refill chokes). The
    refill orifice feeds the supply volume, not the chambers: counting it in the
    chambers' relaxation refused 2e-4 s at supply_droop's neutral point, where the
    kernel is within 0.4 µm, and so the diagnosis could not refit supply_droop."""
    from jbr.simulate import stable_dt_limit

    p = jbr.Params(supply_volume=vs, supply_area=sa, p_feed=jbr.psig(30))
    limit, mode = stable_dt_limit(p)
    ref = jbr.simulate_batch([p], n_cycles=4, dt=1e-5, sample_dt=1e-3).runs[0]

    def err(dt):
        r = jbr.simulate_batch([p], n_cycles=4, dt=dt, sample_dt=1e-3, check_stability=False,
                               throw=False).runs[0]
        return np.max(np.abs(r.z - ref.z)) if r.success else np.inf

    dt_in = 1e-3 / math.ceil(1e-3 / (0.9 * min(limit, 1e-3)))  # a step within it
    assert err(dt_in) < 2e-6, (limit, mode)
    if 2.5 * limit <= 1e-3:  # beyond it (the kernel allows up to 1e-3 s)
        dt_out = 1e-3 / math.floor(1e-3 / (2.5 * limit))
        assert err(dt_out) > 1e-5, (limit, mode)
    if vs == 5e-3:  # the neutral point of the diagnosis' refit, at its 2e-4 s step
        assert limit > 2e-4 and "chamber" in mode


def test_empty_batch():
    assert len(jbr.simulate_batch([])) == 0


#: The kernel's block widths for n runs on t threads (batch.cpp: wide blocks while every
#: thread still gets one, then the narrowest of 8, 4, 2 or 1 lanes that still gives each
#: thread one block).
block_plan = jbr._core.block_plan


def test_results_bit_identical_across_thread_counts():
    # 61 runs of varied parameters, effects and lengths (the kernel sorts them longest
    # first): the block plan differs between these thread counts (wide blocks but the
    # tail at 1 thread, fewer wide ones at 2 and 3, all narrow at 5 and 8; the default
    # is the core count); at 1 thread the last block is padded, elsewhere the tail
    # ends in 1-lane blocks
    n = 61
    t_end = list(0.06 + 0.1 * np.random.default_rng(4).random(n))
    plans = {t: block_plan(n, t) for t in (1, 2, 3, 5, 8)}
    assert len({tuple(p) for p in plans.values()}) >= 3, plans
    assert sum(plans[1]) > n  # a padded last block (the tails elsewhere end in 1-lane blocks)
    assert all(1 in p for t, p in plans.items() if t > 1)
    params = varied_params(n, seed=3)
    ref = jbr.simulate_batch(params, t_end=t_end, threads=1)
    assert ref.success.all()
    for threads in (2, 3, 5, 8, None):
        res = jbr.simulate_batch(params, t_end=t_end, threads=threads)
        for i in range(n):
            assert same(ref[i], res[i]), f"run {i} differs at threads={threads}"


def test_small_batches_use_narrow_blocks_with_the_same_bits(params64, batch64):
    # a single run goes to a 1-lane block, 2 runs to 2-lane, 3-4 to 4-lane, then 8 and 16:
    # every width must give a run the same bits (the tail of a batch of 5 and of 19 mixes
    # the widths)
    core = jbr._core
    assert (core.N_SINGLE_LANE, core.N_PAIR_LANES, core.N_SMALL_LANES) == (1, 2, 4)
    assert block_plan(1, 1) == [1] and block_plan(2, 2) == [1, 1] and block_plan(2, 1) == [2]
    for n, threads in ((1, 1), (2, 1), (2, 2), (3, 1), (4, 1), (5, 1), (5, 2), (19, 1)):
        sub = jbr.simulate_batch(params64[:n], n_cycles=3, threads=threads)
        for i in range(n):
            assert same(sub[i], batch64[i]), f"batch of {n} on {threads} threads: run {i} differs"


def test_rhs_has_the_same_bits_at_every_block_width():
    """The RHS and its switches, state by state, at each block width the kernel uses.

    A trajectory rarely visits the states where widths could differ (the last bit of a
    fused multiply-add, or a scalar exp against the vectorised one), so the integration
    tests above could miss them: here 9 effect configurations × 600 states, a third of
    them inside the friction's turn (|v| ≲ 10 v_eps, where tanh is evaluated), each lane
    of a block holding a different state. With GCC's FMA contraction left on, the 2-lane
    block moved dv/dt in the last bit for about 1 state in 4000 with a Coulomb force; the
    build turns contraction off (CMakeLists.txt).
    """
    from jbr.simulate import pack_params

    core = jbr._core
    widths = (core.N_SINGLE_LANE, core.N_PAIR_LANES, core.N_SMALL_LANES, core.N_LANES,
              core.N_WIDE_LANES)
    rng = np.random.default_rng(11)
    for k, p in enumerate(varied_params(9, seed=5)):
        p = p.replace(coulomb_force=3.0 + k) if k % 3 == 0 else p
        tr = jbr.simulate(p, n_cycles=2)
        i = rng.integers(0, len(tr.t), 600)
        ps = tr.p_supply if tr.p_supply is not None else np.full(len(tr.t), p.p_atm + p.p_feed)
        y = np.column_stack([tr.z[i], tr.v[i], tr.p_lower[i], tr.p_upper[i], ps[i]])
        y *= 1.0 + 1e-5 * rng.standard_normal(y.shape)
        y[:200, 1] = 10.0 * p.v_eps * rng.standard_normal(200)
        x = tr.spool[i]
        g0 = core.rhs_lanes(pack_params([p]), y, x, np.zeros((len(i), 2)), 1)
        gd = g0[:, 6:8] * rng.uniform(0.9, 1.1, (len(i), 2))  # delayed flows, for tube_delay
        ref = core.rhs_lanes(pack_params([p]), y, x, gd, 1)
        assert np.isfinite(ref[:, :8]).all()
        for w in widths[1:]:
            out = core.rhs_lanes(pack_params([p]), y, x, gd, w)
            bad = np.nonzero(~((out == ref) | (np.isnan(out) & np.isnan(ref))).all(axis=1))[0]
            assert len(bad) == 0, f"config {k}, width {w}: {len(bad)} states differ, first {bad[:3]}"
    with pytest.raises(ValueError, match=r"width=3: allowed: the kernel's block widths"):
        core.rhs_lanes(pack_params([jbr.Params()]), y[:2], x[:2], gd[:2], 3)


def test_kernel_exp_is_faithful_and_the_same_at_every_width():
    # the kernel's own exp (lanes.hpp: shifter range reduction, Estrin polynomial), used
    # by the tube attenuation and the friction's tanh: within 1 ulp of libm's over the
    # whole range it accepts and the ranges the model feeds it (attenuation exponents of
    # -3..0, tanh arguments of ±50, near 0), the same bits in every block width
    import math

    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(-708, 708, 40000), rng.uniform(-3, 0, 40000),
                        rng.uniform(-50, 50, 20000), rng.uniform(-1e-3, 1e-3, 20000),
                        np.ldexp(rng.uniform(-1, 1, 2000), -rng.integers(20, 1000, 2000)),
                        [0.0, -0.0, 1.0, -1.0, 0.5 * math.log(2), -0.5 * math.log(2), 708.0,
                         -708.0]])
    ref = np.array([math.exp(v) for v in x])
    e1 = jbr._core.exp_lanes(x, 1)
    assert np.max(np.abs(e1 - ref) / np.spacing(ref)) <= 1.0
    assert e1[x == 0.0].tolist() == [1.0, 1.0]  # exp(±0) is exactly 1
    for w in (2, 4, 8, 16):
        assert np.array_equal(jbr._core.exp_lanes(x, w), e1), w
    # beyond ±708 the argument is clamped (e^-708 stands for 0, as in Eigen's exp), and
    # NaN stays NaN, so the health check still sees a broken state
    edge = jbr._core.exp_lanes(np.array([-np.inf, -1e4, -708.0, np.inf, 1e4, 708.0, np.nan]), 1)
    assert edge[0] == edge[1] == edge[2] < 3.4e-308 and edge[3] == edge[4] == edge[5]
    assert math.isnan(edge[6])
    with pytest.raises(ValueError, match="width=3"):
        jbr._core.exp_lanes(x[:4], 3)


def test_rhs_chain_benchmark_hook_checks_its_input():
    # bench_engine's floor under the single run: positive seconds, clear errors
    from jbr.simulate import pack_params

    p = jbr.Params()
    pk = pack_params([p])
    y0 = [p.stroke / 2, 0.3, p.p_atm + 0.7 * p.p_feed, p.p_atm + 0.2 * p.p_feed]
    for w in (1, 16):
        assert 0.0 < jbr._core.rhs_chain_seconds(pk, y0, p.spool_travel, 1000, w) < 1e-3
    with pytest.raises(ValueError, match="width=3"):
        jbr._core.rhs_chain_seconds(pk, y0, p.spool_travel, 10, 3)
    with pytest.raises(ValueError, match="n=0"):
        jbr._core.rhs_chain_seconds(pk, y0, p.spool_travel, 0, 1)
    with pytest.raises(ValueError, match="y0 must be"):
        jbr._core.rhs_chain_seconds(pk, y0[:3], p.spool_travel, 10, 1)


def test_trajectory_reports_dt_and_step_plan():
    from jbr.simulate import DEFAULT_DT, pack_params

    tr = jbr.simulate(jbr.Params(), n_cycles=2)
    assert tr.dt == DEFAULT_DT and tr.status == 0
    plan = tr.step_plan
    assert set(plan) == {"plan", "dt", "grid_steps", "kink_substeps", "contact_splits",
                         "switch_splits", "fine_steps"}
    assert plan["plan"] == "kinks"
    assert plan["dt"] == DEFAULT_DT
    assert plan["grid_steps"] == tr.n_steps == (len(tr.t) - 1) * round(tr.sample_dt / DEFAULT_DT)
    # the valve law's kinks: two spool motions per cycle, each with its start, stop and
    # ~10 breakpoint and tube-cap crossings (73 instants in these 3 cycles)
    n_kinks = len(jbr._core.valve_kink_times(pack_params([tr.params]), tr.t[-1]))
    assert n_kinks > 6 * 10
    # equal sub-steps while the piston is on a stop and not resting there (resting: the
    # contact oscillation's speed amplitude √(v² + (a/ω)²) under 1 mm/s): m = max(4,
    # ceil(dt·rate/0.07)), rate = √(k/M) + c/2M; the grid steps that start or end on a
    # stop while it moves, counted from the samples (1 ms apart), within a sample's worth
    # of steps per such phase (measured 87 against 70 from |v| at the samples; 165 on a
    # stop)
    p = tr.params
    mass = p.m_piston + p.m_load
    rate = math.sqrt(p.stop_k / mass) + p.stop_c / (2 * mass)
    m = max(4, math.ceil(DEFAULT_DT * rate / 0.07 - 1e-9))
    assert m >= 2
    on = (tr.z < 0) | (tr.z > p.stroke)
    moving = on & (np.abs(tr.v) >= 1e-3)
    per_sample = round(tr.sample_dt / DEFAULT_DT)
    n_phases = int(np.count_nonzero(np.diff(moving.astype(int)) == 1))
    assert abs(plan["fine_steps"] - moving.sum() * per_sample) <= (n_phases + 1) * per_sample
    assert plan["fine_steps"] < on.sum() * per_sample - 10 * per_sample
    # a piston that never lifts (5 psig, 8 kg) rests on the stop: plain steps but for its
    # first settling (measured 262 of 2835 in these cycles; all 2835 before the rest rule)
    tl = jbr.simulate(jbr.Params(p_feed=jbr.psig(5), m_load=8.0), n_cycles=2)
    assert tl.z.max() <= 0.0
    assert tl.step_plan["fine_steps"] < 0.1 * tl.step_plan["grid_steps"]
    # every one of those steps is m sub-steps, and every kink adds one more: measured
    # 796 = 4 x 166 + 132
    assert plan["kink_substeps"] >= m * plan["fine_steps"] + n_kinks // 2
    assert plan["contact_splits"] >= 1  # the first landing on the bottom stop
    # steps redone cut where a switch of the RHS changes sign (Re 2300, flow reversal,
    # r_lin tail, choking, stop release): measured 42 in these 3 cycles
    assert plan["switch_splits"] > 10
    # where the friction turns (|v| < 8 v_eps, with a Coulomb force) steps are taken as
    # 8 sub-steps too: about two steps per reversal, measured 21 more in these cycles
    tc = jbr.simulate(jbr.Params(coulomb_force=15.0), n_cycles=2)
    reversals = int(np.count_nonzero(np.diff(np.sign(tc.v[np.abs(tc.v) > 0.05])) != 0))
    assert reversals >= 4
    assert tc.step_plan["fine_steps"] >= plan["fine_steps"] + reversals
    ds = tr.to_xarray()
    assert ds.attrs["step_plan_dt"] == DEFAULT_DT


def test_step_plan_is_checked_and_the_grid_plan_is_deterministic():
    with pytest.raises(ValueError, match=r"step_plan='adaptive': allowed: 'kinks', 'grid'"):
        jbr.simulate(jbr.Params(), n_cycles=1, step_plan="adaptive")
    ps = [jbr.Params(p_feed=p) for p in (1.4e5, 2.1e5, 2.8e5)]
    # at 2e-4 s (the bound below was measured there; the plain grid's error grows faster
    # with dt than the plan's: 61 µm apart at the default 1/3000 s)
    one = jbr.simulate_batch(ps, n_cycles=2, threads=1, step_plan="grid", dt=2e-4)
    two = jbr.simulate_batch(ps, n_cycles=2, threads=2, step_plan="grid", dt=2e-4)
    for a, b in zip(one, two):
        assert a.step_plan["plan"] == "grid" and a.step_plan["kink_substeps"] == 0
        assert np.array_equal(a.z, b.z) and np.array_equal(a.p_lower, b.p_lower)
    # the plan changes the answer (it is not ignored), but not by more than RK4's error
    kinks = jbr.simulate_batch(ps, n_cycles=2, threads=1, dt=2e-4)
    d = max(np.abs(a.z - k.z).max() for a, k in zip(one, kinks))
    assert 0 < d < 1e-5
    assert jbr.simulate(ps[0], n_cycles=2, step_plan="grid").to_xarray().attrs[
        "step_plan_plan"] == "grid"


@pytest.mark.parametrize("law", ["nozzle", "iso6358"])
def test_valve_flows_off_the_table_skip_the_look_up_with_the_same_bits(law):
    """Where no lane of a block has its pressure ratio on the ψ table's nodes (all choked,
    all in the linear tail, or a mix of the two), the kernel's valve flow skips the root
    and the look-up (effects.hpp). Each lane's G_v must still be the scalar table flow of
    the same passage (`_core.mass_flow`, FlowTable::eval) to the bit, at every block width,
    in blocks wholly off the table and in blocks mixing on- and off-table lanes."""
    from jbr.simulate import pack_params

    core = jbr._core
    p = jbr.Params(flow_law=law, iso_b=0.3 if law == "iso6358" else jbr.Params().iso_b,
                   p_feed=jbr.psig(40.0))
    b = p.iso_b if law == "iso6358" else core.OMEGA
    ps, pa = p.p_atm + p.p_feed, p.p_atm
    rng = np.random.default_rng(3)
    n = 16 * 6
    # spool at rest at 0: the lower chamber vents to the atmosphere, the upper fills
    # r_l = p_atm / p_l and r_u = p_u / p_s, drawn block by block in one regime each:
    # choked, linear tail, a mix of both (all off the table), and on the nodes
    def ratios(kind, size):
        choked = rng.uniform(0.3 * b, 0.999 * b, size)
        tail = rng.uniform(p.r_lin + 1e-7, 1.0 - 1e-9, size)
        nodes = rng.uniform(b * 1.001, p.r_lin * 0.9999, size)
        return {"choked": choked, "tail": tail, "off": np.where(rng.random(size) < 0.5,
                                                                   choked, tail),
                "nodes": nodes, "mixed": np.where(rng.random(size) < 0.5, choked, nodes)}[kind]
    kinds = ["choked", "tail", "off", "off", "nodes", "mixed"]
    r_l = np.concatenate([ratios(k, 16) for k in kinds])
    r_u = np.concatenate([ratios(k, 16) for k in kinds[::-1]])
    p_l, p_u = pa / r_l, ps * r_u
    y = np.column_stack([np.full(n, 0.01), np.zeros(n), p_l, p_u, np.full(n, ps)])
    x = np.zeros(n)
    # areas in RunConst::make's order of operations (π·d·d/4), so the same bits
    a_t = math.pi * p.tube_d * p.tube_d / 4.0
    a_port = math.pi * p.port_d * p.port_d / 4.0
    a_l = math.pi * p.bore * p.bore / 4.0
    a_u = a_l - p.n_rods * math.pi * p.rod_d * p.rod_d / 4.0
    (ml, cal, mu, cau), = core.valve_areas(np.zeros(1), p.valve_rh, a_t,
                                          core.port_equivalent_area(a_port, a_t, a_l),
                                          core.port_equivalent_area(a_port, a_t, a_u), p.cf)
    assert (ml, mu) == (-1, 1) and cal > 0 and cau > 0
    # the kernel's own arithmetic: one reciprocal for both chamber pressures, 1/p_reg for
    # the supply (model.hpp), then cf·A · ψ(r) · p_up / √T with ψ from the scalar table
    inv_pp = 1.0 / (p_l * p_u)
    r_lk, r_uk = pa * (p_u * inv_pp), p_u * (1.0 / ps)
    inv_sqrt_t = 1.0 / math.sqrt(p.T)
    psi_l = core.psi_table(r_lk, law, p.r_lin, p.iso_b)
    psi_u = core.psi_table(r_uk, law, p.r_lin, p.iso_b)
    ref_l = -(cal * psi_l * p_l * inv_sqrt_t)
    ref_u = cau * psi_u * ps * inv_sqrt_t
    assert np.all(ref_l < 0) and np.all(ref_u > 0)
    # the blocks are what they were drawn to be: off the nodes for the fast path's blocks
    on_l = (r_lk > b) & (r_lk <= p.r_lin)
    assert not on_l[:64].any() and on_l[64:80].all()
    for w in (core.N_SINGLE_LANE, core.N_PAIR_LANES, core.N_SMALL_LANES, core.N_LANES,
              core.N_WIDE_LANES):
        out = core.rhs_lanes(pack_params([p]), y, x, np.zeros((n, 2)), w)
        assert np.array_equal(out[:, 6], ref_l), (w, np.nonzero(out[:, 6] != ref_l)[0][:4])
        assert np.array_equal(out[:, 7], ref_u), (w, np.nonzero(out[:, 7] != ref_u)[0][:4])
