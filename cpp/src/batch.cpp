// The batch driver (batch.hpp): validation, output layout, block scheduling, threads.
#include "jbr/batch.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <thread>
#include <type_traits>
#include <utility>

namespace jbr {

namespace {

// Calls f(std::integral_constant<int, W>{}) for the block width w if it is one of Ws;
// false for any other w.
template <int... Ws, class F>
bool with_width_of(int w, F&& f) {
    return ((w == Ws ? (f(std::integral_constant<int, Ws>{}), true) : false) || ...);
}
// ... for the kernel's block widths (lanes.hpp)
template <class F>
bool with_width(int w, F&& f) {
    return with_width_of<kWideLanes, kLanes, kSmallLanes, kPairLanes, kSingleLane>(
        w, std::forward<F>(f));
}

// The error for a block width the kernel has no instantiation for (test hooks).
[[noreturn]] void unknown_width(int width) {
    throw std::invalid_argument("width=" + std::to_string(width) +
                                ": allowed: the kernel's block widths 1, 2, 4, 8, 16");
}

FlowLaw flow_law_of(const double* p) {
    return p[P_flow_law] != 0.0 ? FlowLaw::Iso6358 : FlowLaw::Nozzle;
}

// The ψ table of the run with parameter row p, from the process-wide cache.
std::shared_ptr<const FlowTable> run_table(const double* p) {
    return FlowTable::shared(flow_law_of(p), p[P_r_lin], p[P_iso_b]);
}

// Index of the run's flow table in ``tables`` (one per distinct law, r_lin and critical
// ratio), taken from the process-wide cache the first time it is needed.
size_t table_index(std::vector<std::shared_ptr<const FlowTable>>& tables, const double* p) {
    const FlowLaw law = flow_law_of(p);
    const double b = critical_ratio(law, p[P_iso_b]);
    for (size_t k = 0; k < tables.size(); ++k)
        if (tables[k]->law == law && tables[k]->r_lin == p[P_r_lin] && tables[k]->b == b) return k;
    tables.push_back(run_table(p));
    return tables.size() - 1;
}

// A block of W copies of one run, its table in ``table`` (the test and benchmark hooks).
template <int W>
BlockConst<W> copies_of(const RunConst& rc, const FlowTable& table) {
    BlockConst<W> c;
    for (int l = 0; l < W; ++l) c.set(l, rc);
    c.tab.data = table.y.data();
    c.finalise();
    return c;
}

}  // namespace

BatchResult prepare_batch(const BatchSpec& spec) {
    if (spec.n_runs < 0) throw std::invalid_argument("n_runs must be >= 0");
    if (!(spec.dt > 0.0) || !std::isfinite(spec.dt))
        throw std::invalid_argument("dt must be a finite positive number of seconds");
    if (spec.sample_every < 1) throw std::invalid_argument("sample_every must be >= 1");
    BatchResult res;
    res.offset.resize(spec.n_runs);
    long total = 0;
    for (long i = 0; i < spec.n_runs; ++i) {
        if (spec.n_samples[i] < 1)
            throw std::invalid_argument("run " + std::to_string(i) + ": n_samples must be >= 1");
        const double* p = spec.params + i * kNumParams;
        for (int k = 0; k < kNumParams; ++k)
            if (!std::isfinite(p[k]))
                throw std::invalid_argument("run " + std::to_string(i) + ": parameter " +
                                            param_names()[k] + " is not finite");
        res.offset[i] = total;
        total += spec.n_samples[i];
    }
    res.total = total;
    res.chan.assign(kNumChannels, std::vector<double>(static_cast<size_t>(total), 0.0));
    res.status.assign(spec.n_runs, 0);
    res.fail_time.assign(spec.n_runs, 0.0);
    res.message.assign(spec.n_runs, std::string());
    return res;
}

std::vector<int> block_plan(long n, int threads) {
    threads = std::max(1, threads);
    // Wide blocks (more work per dependency chain, measured faster) while every thread
    // still gets one; below that, the narrowest of 8, 4, 2 or 1 lanes (lanes.hpp) that
    // still covers the remaining runs with one block per thread: small batches neither
    // pay for 8 lanes nor leave a thread idle (5 runs on 2 threads: 4 + 1 lanes side by
    // side). A lane's arithmetic is the same at every width, so the plan never changes
    // a run's result.
    std::vector<int> plan;
    for (long k = 0; k < n;) {
        const long left = n - k;
        const long per_thread = (left + threads - 1) / threads;
        const int w = left >= static_cast<long>(kWideLanes) * threads ? kWideLanes
                      : per_thread > kSmallLanes                      ? kLanes
                      : per_thread > kPairLanes                       ? kSmallLanes
                      : per_thread > kSingleLane                      ? kPairLanes
                                                                      : kSingleLane;
        plan.push_back(w);
        k += w;
    }
    return plan;
}

void run_batch(const BatchSpec& spec, BatchResult& res) {
    const long n = spec.n_runs;
    if (n == 0) return;
    // flow tables (one per distinct law) in one flat array, then per-run constants
    std::vector<std::shared_ptr<const FlowTable>> tables;
    std::vector<size_t> table_of(n);
    for (long i = 0; i < n; ++i) table_of[i] = table_index(tables, spec.params + i * kNumParams);
    std::vector<double> flat;
    std::vector<int> offsets;
    for (const auto& t : tables) {
        offsets.push_back(static_cast<int>(flat.size()));
        flat.insert(flat.end(), t->y.begin(), t->y.end());
    }
    std::vector<RunConst> consts(n);
    for (long i = 0; i < n; ++i) {
        const size_t k = table_of[i];
        consts[i] = RunConst::make(spec.params + i * kNumParams, *tables[k], offsets[k]);
        if (spec.y0) {
            const double* q = spec.y0 + 4 * i;
            if (!(std::isfinite(q[0]) && std::isfinite(q[1]) && q[2] > 0.0 && q[3] > 0.0 &&
                  std::isfinite(q[2]) && std::isfinite(q[3])))
                throw std::invalid_argument("run " + std::to_string(i) +
                                            ": the initial state needs finite z and v and "
                                            "finite positive pressures");
            consts[i].y0_z = q[0];
            consts[i].y0_v = q[1];
            consts[i].y0_pl = q[2];
            consts[i].y0_pu = q[3];
        }
        if (consts[i].delay != 0.0 && consts[i].tau < spec.dt)
            throw std::invalid_argument(
                "run " + std::to_string(i) +
                ": tube_delay needs dt < tube_l/c = " + std::to_string(consts[i].tau) + " s");
    }
    std::vector<RunSink> sinks(n);
    for (long i = 0; i < n; ++i) {
        sinks[i].offset = res.offset[i];
        sinks[i].n_samples = spec.n_samples[i];
    }
    // longest runs first, so the runs of a block end together; among runs of one length,
    // those with the same valve law side by side, so a block shares its valve and its
    // kinks (a sweep over p_feed x frequency with p_feed outermost would otherwise put
    // 16 frequencies in every block, and each lane's kinks would cut all 16 lanes' steps)
    std::vector<long> order(n);
    std::iota(order.begin(), order.end(), 0L);
    std::stable_sort(order.begin(), order.end(), [&](long a, long b) {
        if (spec.n_samples[a] != spec.n_samples[b]) return spec.n_samples[a] > spec.n_samples[b];
        return valve_law(consts[a]) < valve_law(consts[b]);
    });
    std::vector<double*> chan(kNumChannels);
    for (int c = 0; c < kNumChannels; ++c) chan[c] = res.chan[c].data();

    int n_threads =
        spec.threads > 0 ? spec.threads : static_cast<int>(std::thread::hardware_concurrency());
    n_threads = std::max(1, n_threads);
    const std::vector<int> plan = block_plan(n, n_threads);
    struct Block {
        long start;
        int width;
    };
    std::vector<Block> blocks;
    long start = 0;
    for (const int w : plan) {
        blocks.push_back({start, w});
        start += w;
    }
    const long n_blocks = static_cast<long>(blocks.size());

    auto run_block = [&](auto width, const Block& blk) {
        constexpr int W = decltype(width)::value;
        std::array<const RunConst*, W> runs{};
        std::array<RunSink*, W> out{};
        for (int l = 0; l < W; ++l) {
            const long k = blk.start + l;
            if (k < n) {
                runs[l] = &consts[order[k]];
                out[l] = &sinks[order[k]];
            } else {  // padding lane: repeats a real run, writes nothing
                runs[l] = &consts[order[blk.start]];
                out[l] = nullptr;
            }
        }
        BlockIntegrator<W>(runs, out, spec.dt, spec.sample_every, chan.data(), flat.data(),
                           spec.land_kinks)
            .run();
    };
    std::atomic<long> next{0};
    auto worker = [&]() {
        for (long b = next++; b < n_blocks; b = next++) {
            with_width(blocks[b].width, [&](auto width) { run_block(width, blocks[b]); });
        }
    };
    n_threads = std::min<int>(n_threads, static_cast<int>(n_blocks));
    if (n_threads == 1) {
        worker();
    } else {
        std::vector<std::thread> pool;
        for (int k = 0; k < n_threads; ++k) pool.emplace_back(worker);
        for (auto& th : pool) th.join();
    }
    res.event_offset.assign(n, 0);
    res.n_substeps.assign(n, 0);
    res.n_contact_splits.assign(n, 0);
    res.n_switch_splits.assign(n, 0);
    res.n_fine_steps.assign(n, 0);
    for (long i = 0; i < n; ++i) {
        res.status[i] = sinks[i].status;
        res.fail_time[i] = sinks[i].fail_time;
        res.n_substeps[i] = sinks[i].n_substeps;
        res.n_contact_splits[i] = sinks[i].n_contact_splits;
        res.n_switch_splits[i] = sinks[i].n_switch_splits;
        res.n_fine_steps[i] = sinks[i].n_fine_steps;
        res.message[i] = sinks[i].message;
        res.event_offset[i] = static_cast<long>(res.events.size());
        res.events.insert(res.events.end(), sinks[i].events.begin(), sinks[i].events.end());
    }
}

namespace {
// rhs_lanes at one block width: states packed W to a block, one state per lane.
template <int W>
void rhs_lanes_w(const RunConst& rc, const FlowTable& table, const double* y, const double* x,
                 const double* gd, long n, double* out) {
    const BlockConst<W> c = copies_of<W>(rc, table);
    constexpr int kOut = kNumStates + 2 + kNumSwitches;
    for (long k0 = 0; k0 < n; k0 += W) {
        std::array<Vec<W>, kNumStates> ys;
        ValveLanes<W> vs;
        Vec<W> gdl, gdu;
        for (int l = 0; l < W; ++l) {
            const long k = std::min(k0 + l, n - 1);  // the last block padded with the last state
            for (int s = 0; s < S_M; ++s) ys[s][l] = y[k * S_M + s];
            ys[S_M][l] = 0.0;
            if (rc.rt_over_vs == 0.0) ys[S_PS][l] = rc.p_reg;
            set_valve_lane(vs, l, x[k], valve_state(x[k], rc.valve));
            gdl[l] = gd[2 * k];
            gdu[l] = gd[2 * k + 1];
        }
        Deriv<W> d;
        SwitchValues<W> sw;
        for (int j = kSwRevX; j < kNumSwitches; ++j) sw[j].setOnes();  // filled where they apply
        rhs<W>(c, ys, vs, gdl, gdu, Vec<W>::Zero(), d, &sw);
        for (int l = 0; l < W && k0 + l < n; ++l) {
            double* o = out + (k0 + l) * kOut;
            for (int s = 0; s < kNumStates; ++s) o[s] = d.dy[s][l];
            o[kNumStates] = d.gvl[l];
            o[kNumStates + 1] = d.gvu[l];
            for (int j = 0; j < kNumSwitches; ++j) o[kNumStates + 2 + j] = sw[j][l];
        }
    }
}
}  // namespace

std::vector<double> rhs_lanes(const double* p, const double* y, const double* x, const double* gd,
                              long n, int width) {
    const auto table = run_table(p);
    const RunConst rc = RunConst::make(p, *table, 0);
    std::vector<double> out(static_cast<size_t>(n) * (kNumStates + 2 + kNumSwitches));
    const bool known = with_width(width, [&](auto w) {
        rhs_lanes_w<decltype(w)::value>(rc, *table, y, x, gd, n, out.data());
    });
    if (!known) unknown_width(width);
    return out;
}

double rhs_chain_seconds(const double* p, const double* y0, double x, long n, int width) {
    if (n < 1) throw std::invalid_argument("n=" + std::to_string(n) + ": must be >= 1");
    const auto table = run_table(p);
    const RunConst rc = RunConst::make(p, *table, 0);
    double seconds = 0.0;
    const bool known = with_width(width, [&](auto w) {
        constexpr int W = decltype(w)::value;
        const BlockConst<W> c = copies_of<W>(rc, *table);
        std::array<Vec<W>, kNumStates> y;
        for (int s = 0; s < 4; ++s) y[s] = y0[s];
        y[S_PS] = rc.p_reg;
        y[S_M].setZero();
        ValveLanes<W> vs;
        const ValveState state = valve_state(x, rc.valve);
        for (int l = 0; l < W; ++l) set_valve_lane(vs, l, x, state);
        const Vec<W> zero = Vec<W>::Zero();
        Deriv<W> d;
        const double h = 1e-12;  // s: the state moves by rounding only, the branches stay put
        const auto t0 = std::chrono::steady_clock::now();
        for (long k = 0; k < n; ++k) {
            rhs<W>(c, y, vs, zero, zero, zero, d);
            for (int s = 0; s < kNumStates; ++s) y[s] = y[s] + h * d.dy[s];
        }
        const auto t1 = std::chrono::steady_clock::now();
        if (!std::isfinite(y[S_PL][0])) throw std::runtime_error("rhs_chain: the state blew up");
        seconds = std::chrono::duration<double>(t1 - t0).count() / static_cast<double>(n);
    });
    if (!known) unknown_width(width);
    return seconds;
}

std::vector<double> exp_lanes(const double* x, long n, int width) {
    std::vector<double> out(static_cast<size_t>(n));
    const bool known = with_width(width, [&](auto w) {
        constexpr int W = decltype(w)::value;
        for (long k0 = 0; k0 < n; k0 += W) {
            Vec<W> v;
            for (int l = 0; l < W; ++l) v[l] = x[std::min(k0 + l, n - 1)];
            const Vec<W> e = vexp<W>(v);
            for (int l = 0; l < W && k0 + l < n; ++l) out[k0 + l] = e[l];
        }
    });
    if (!known) unknown_width(width);
    return out;
}

std::vector<double> rhs_single(const double* p, const double* y, double x, double gdl, double gdu) {
    const double gd[2] = {gdl, gdu};
    const std::vector<double> row = rhs_lanes(p, y, &x, gd, 1, kSingleLane);
    // dz, dv, dp_L, dp_U, dp_s, then G_v lower, G_v upper, then dm_s (the feed's flow)
    return {row[S_Z],  row[S_V],        row[S_PL],           row[S_PU],
            row[S_PS], row[kNumStates], row[kNumStates + 1], row[S_M]};
}

}  // namespace jbr
