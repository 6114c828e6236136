// Batch driver: many parameter sets in one call, blocks of kWideLanes or kLanes runs
// split over std::threads. A run's result depends only on its own parameters: blocks
// always run all their lanes (short blocks are padded), lanes never interact and do
// the same arithmetic at either width, and the split over threads only decides who
// computes a block, never what is in it.
#pragma once
#include <string>
#include <vector>

#include "flow.hpp"
#include "model.hpp"
#include "rk4.hpp"

namespace jbr {

struct BatchSpec {
    const double* params = nullptr;  // n_runs × kNumParams, row-major
    long n_runs = 0;
    double dt = 1e-4;                 // s (python/jbr/simulate.py DEFAULT_DT)
    long sample_every = 50;           // steps per output sample
    const long* n_samples = nullptr;  // per run, ≥ 1
    int threads = 0;                  // 0 = all hardware threads
    // n_runs × 4 initial states (z m, v m/s, p_L, p_U Pa abs); null: MODEL.md §7's
    const double* y0 = nullptr;
    // true: MODEL.md §7's step plan (steps cut at the instants known in advance and where
    // a switch of the RHS changes sign); false: the plain grid of dt, cut only at stop
    // entries (for convergence studies and comparisons with a textbook RK4)
    bool land_kinks = true;
};

struct BatchResult {
    std::vector<long> offset;  // start of run i in every channel
    long total = 0;
    std::vector<std::vector<double>> chan;  // kNumChannels × total
    std::vector<int> status;
    std::vector<double> fail_time;
    std::vector<std::string> message;
    std::vector<StopEvent> events;       // every run's end-stop events, run after run
    std::vector<long> event_offset;      // start of run i in events
    std::vector<long> n_substeps;        // per run: sub-steps landing on valve kinks
    std::vector<long> n_contact_splits;  // per run: steps split at a stop entry
    std::vector<long> n_switch_splits;   // per run: steps cut at a switch of the RHS
    std::vector<long> n_fine_steps;      // per run: grid steps taken as equal sub-steps
};

// Validates the spec (std::invalid_argument) and allocates the result.
BatchResult prepare_batch(const BatchSpec& spec);
// The block widths run_batch integrates n runs in on `threads` threads, in order.
std::vector<int> block_plan(long n, int threads);
// Integrates every run; no Python, safe to call without the GIL.
void run_batch(const BatchSpec& spec, BatchResult& res);

// The model RHS for one state (tests): y = (z, v, p_L, p_U, p_s) at spool position x,
// with delayed valve flows gdl/gdu for the tube_delay effect. Returns dy (5: without the
// supply-mass quadrature) followed by the valve flows G_v into the lower and upper
// chamber and the mass flow drawn from the feed (kg/s).
std::vector<double> rhs_single(const double* p, const double* y, double x, double gdl, double gdu);

// The RHS and its switches for n states (tests), packed `width` to a block, one state per
// lane, as the integrator evaluates them: y (n × 5, as above), spool positions x (n),
// delayed flows gd (n × 2). Returns n rows of dy (6), G_v lower and upper, then the
// kNumSwitches switch values. Every width must give every state the same bits.
std::vector<double> rhs_lanes(const double* p, const double* y, const double* x, const double* gd,
                              long n, int width);

// Benchmarks (bench/bench_engine.py): seconds per RHS evaluation of one block of
// `width` copies of the run p, in a dependent chain of n evaluations (each state a tiny
// Euler step from the last, so no evaluation can start before the one before ends) from
// the state y0 (z, v, p_L, p_U) at spool position x: the latency a single run's
// integration cannot go below, per RHS.
double rhs_chain_seconds(const double* p, const double* y0, double x, long n, int width);

// The kernel's exp (lanes.hpp vexp) of n values packed `width` to a block (tests).
std::vector<double> exp_lanes(const double* x, long n, int width);

}  // namespace jbr
