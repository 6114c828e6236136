// MODEL.md §3 and §5: controller, spool kinematics (eq. 3-9, 3-10), Table 3-2 passages,
// circular-segment port area (eq. 3-11, 3-12), port resistance and series path area.
#pragma once
#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "constants.hpp"

namespace jbr {

// Passage state of one chamber: +1 inflow (supply → chamber), −1 outflow
// (chamber → atmosphere), 0 closed; h is the effective displacement xe (m).
struct Opening {
    int mode = 0;
    double h = 0.0;
};
struct Passages {
    Opening lower, upper;  // "left" = lower chamber, "right" = upper chamber
};

// Table 3-2; x is the spool position in m (0 ≤ x ≤ 17 mm).
inline Passages passages(double x) {
    const double m = x * 1e3;  // mm
    Passages p;
    if (m < 1.0) {
        p.lower = {-1, 6.35 + m};
        p.upper = {+1, 6.35 - m};
    } else if (m < 6.35) {
        p.lower = {-1, 8.35 - m};
        p.upper = {+1, 6.35 - m};
    } else if (m < 8.35) {
        p.lower = {-1, 8.35 - m};
        p.upper = {0, 0.0};
    } else if (m < 8.65) {
        p.lower = {0, 0.0};
        p.upper = {0, 0.0};
    } else if (m < 10.65) {
        p.lower = {0, 0.0};
        p.upper = {-1, m - 8.65};
    } else if (m < 16.0) {
        p.lower = {+1, m - 10.65};
        p.upper = {-1, m - 8.65};
    } else {
        p.lower = {+1, m - 10.65};
        p.upper = {-1, 3.0 * 6.35 + 4.3 - m};
    }
    p.lower.h *= 1e-3;
    p.upper.h *= 1e-3;
    if (p.lower.h <= 0.0) p.lower = {0, 0.0};
    if (p.upper.h <= 0.0) p.upper = {0, 0.0};
    return p;
}

// eq. 3-11/3-12: uncovered area of a circular port of radius rh at displacement h, m².
inline double segment_area(double h, double rh) {
    if (h <= 0.0) return 0.0;
    if (h >= 2.0 * rh) return kPi * rh * rh;
    const double d = rh - h;
    // max(): the two terms cancel to rounding as h -> 0
    return std::max(0.0, rh * rh * std::acos(d / rh) - d * std::sqrt(h * (2.0 * rh - h)));
}

// Tables 3-5/3-6: equivalent orifice of the port (contraction tube → port, expansion
// port → chamber, ζ referenced to the port velocity): A_eq = A_port / sqrt(ζ), m².
// a_piston is the chamber's own piston area: A_L for the lower, A_U for the upper (§5).
inline double port_equivalent_area(double a_port, double a_tube, double a_piston) {
    const double zeta =
        0.5 * (1.0 - a_port / a_tube) + (1.0 - a_port / a_piston) * (1.0 - a_port / a_piston);
    return a_port / std::sqrt(zeta);
}

// §5: series restrictions, (A_v⁻² + A_eq⁻²)^(−1/2); 0 if either is 0.
inline double path_area(double a_v, double a_eq) {
    if (a_v <= 0.0 || a_eq <= 0.0) return 0.0;
    return a_v * a_eq / std::sqrt(a_v * a_v + a_eq * a_eq);
}

// §3: the relay command, 1 = UP during the first duty fraction of each period.
inline int command(double t, double period, double duty) {
    const double ph = t - std::floor(t / period) * period;
    return ph < duty * period ? 1 : 0;
}

// §3 spool kinematics: at every command change (delayed by the dead time of §8) the
// spool starts from rest at its current position and moves toward its target with
// constant acceleration a_s. State advances lazily; query times must not decrease.
struct Spool {
    double period = 1.0, duty = 0.5, dead = 0.0, a_s = 0.0, travel = 0.017;
    double seg_t0 = 0.0, x0 = 0.0;  // start time (s) and position (m) of this motion
    int dir = -1;                   // +1 toward travel (UP), −1 toward 0 (DOWN)
    long next = 0;                  // index of the next command change

    Spool() = default;
    Spool(double period_, double duty_, double dead_, double travel_, double spool_time)
        : period(period_),
          duty(duty_),
          dead(dead_),
          a_s(2.0 * travel_ / (spool_time * spool_time)),
          travel(travel_) {}

    // Time (s) at which the k-th spool motion starts: UP at n·P, DOWN at (n + duty)·P.
    double edge(long k) const {
        return static_cast<double>(k / 2) * period + ((k & 1) ? duty * period : 0.0) + dead;
    }
    double in_segment(double t) const {
        const double s = t - seg_t0;
        return std::clamp(x0 + dir * 0.5 * a_s * s * s, 0.0, travel);
    }
    double at(double t) {
        while (t >= edge(next)) {
            const double te = edge(next);
            x0 = in_segment(te);
            seg_t0 = te;
            dir = (next & 1) ? -1 : +1;
            ++next;
        }
        return in_segment(t);
    }
};

// Geometry of one run's valve path, and the passage areas at a spool position:
// cf·A_path per chamber (m²) and whether the passage feeds from the supply.
struct ValveGeometry {
    double rh = 0.0, a_tube = 0.0, a_eq_l = 0.0, a_eq_u = 0.0, cf = 1.0;  // m², m², m², –
};
struct ValveState {
    double cal = 0.0, cau = 0.0;  // cf·A_path, m²
    int model = 0, modeu = 0;     // +1 inflow, −1 outflow, 0 closed
    double al = 0.0, au = 0.0;    // A_path, m² (cal = cf·al): the same for every cf
};
inline ValveState valve_state(double x, const ValveGeometry& g) {
    const Passages p = passages(x);
    auto path = [&](const Opening& o, double a_eq) {
        if (o.mode == 0) return 0.0;
        const double a_v = std::min(segment_area(o.h, g.rh), g.a_tube);
        return path_area(a_v, a_eq);
    };
    const double al = path(p.lower, g.a_eq_l), au = path(p.upper, g.a_eq_u);
    return {g.cf * al, g.cf * au, p.lower.mode, p.upper.mode, al, au};
}

// §7 (landing steps on known instants): the spool positions (m) at which the passage
// areas of valve_state have a kink in x. The Table 3-2 breakpoints, and in every row
// the displacement at which a passage's segment area reaches its cap min(A_t, πRh²)
// (eq. 3-11/3-12 with A_v = min(A_seg, A_t)). Sorted, in (0, travel).
// Rows of Table 3-2 in mm: [lo, hi), and per chamber h = c0 + s·x (s = 0: closed).
struct TableRow {
    double lo, hi, cl, sl, cu, su;
};
constexpr TableRow kTableRows[] = {{0.0, 1.0, 6.35, 1.0, 6.35, -1.0},
                                   {1.0, 6.35, 8.35, -1.0, 6.35, -1.0},
                                   {6.35, 8.35, 8.35, -1.0, 0.0, 0.0},
                                   {8.35, 8.65, 0.0, 0.0, 0.0, 0.0},
                                   {8.65, 10.65, 0.0, 0.0, -8.65, 1.0},
                                   {10.65, 16.0, -10.65, 1.0, -8.65, 1.0},
                                   {16.0, 1e9, -10.65, 1.0, 3.0 * 6.35 + 4.3, -1.0}};

// The spool positions (m) in (0, travel) where a passage opens or closes (its h = 0 at
// a row's end: 6.35, 8.35, 8.65 and 10.65 mm), and on which side it is open: +1 above
// the position, −1 below. There A_seg(h) ∝ h^1.5 starts from 0, a root singularity in
// time that a step cut there alone leaves to the sub-step on the open side.
inline std::vector<std::pair<double, int>> valve_open_positions(double travel) {
    std::vector<std::pair<double, int>> out;
    const double x_max = travel * 1e3;
    for (const TableRow& r : kTableRows) {
        for (const auto& cs : {std::make_pair(r.cl, r.sl), std::make_pair(r.cu, r.su)}) {
            if (cs.second == 0.0) continue;
            for (double x : {r.lo, r.hi})
                if (cs.first + cs.second * x == 0.0 && x > 0.0 && x < x_max)
                    out.emplace_back(x * 1e-3, cs.second > 0.0 ? 1 : -1);
        }
    }
    std::sort(out.begin(), out.end());
    return out;
}

inline std::vector<double> valve_kink_positions(const ValveGeometry& g, double travel) {
    const auto& rows = kTableRows;
    // the displacement (mm) at which A_seg reaches its cap, by bisection on A_seg
    const double cap = std::min(g.a_tube, kPi * g.rh * g.rh);
    double lo = 0.0, hi = 2.0 * g.rh;
    if (cap < kPi * g.rh * g.rh) {
        for (int it = 0; it < 200 && hi - lo > 0.0; ++it) {
            const double mid = 0.5 * (lo + hi);
            if (mid <= lo || mid >= hi) break;
            (segment_area(mid, g.rh) < cap ? lo : hi) = mid;
        }
    }
    const double h_cap = hi * 1e3;  // mm
    const double x_max = travel * 1e3;
    std::vector<double> out;
    for (const TableRow& r : rows) {
        if (r.lo > 0.0 && r.lo < x_max) out.push_back(r.lo * 1e-3);
        for (const auto& cs : {std::make_pair(r.cl, r.sl), std::make_pair(r.cu, r.su)}) {
            if (cs.second == 0.0) continue;
            const double x = (h_cap - cs.first) / cs.second;
            if (x > r.lo && x < r.hi && x > 0.0 && x < x_max) out.push_back(x * 1e-3);
        }
    }
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
    return out;
}

// One motion of a run's spool, from the command edge s0 (plus the dead time) to the
// next, s1: where it starts (x0, with the same arithmetic as Spool::at, so a restart
// mid-travel is exact), where it heads, and when it would stop there. KinkStream and
// OpeningStream both read the motions through it, so their instants are the same bits.
struct SpoolMotion {
    double s0 = 0.0, s1 = 0.0, x0 = 0.0, target = 0.0, dist = 0.0, t_stop = 0.0;
    int dir = 0;
    double a_s = 0.0;

    // motion k of sp (sp's law advanced to its start), k then the next motion's number
    static SpoolMotion next(Spool& sp, long& k) {
        SpoolMotion m;
        m.s0 = sp.edge(k);
        sp.at(m.s0);  // advance the spool law to this motion: x0, dir, seg_t0 = s0
        m.s1 = sp.edge(k + 1);
        ++k;
        m.x0 = sp.x0;
        m.dir = sp.dir;
        m.a_s = sp.a_s;
        m.target = sp.dir > 0 ? sp.travel : 0.0;
        m.dist = std::abs(m.target - m.x0);
        if (m.dist > 0.0) m.t_stop = m.s0 + std::sqrt(2.0 * m.dist / m.a_s);
        return m;
    }
    // the instant tb at which this motion crosses position b strictly between its start
    // and its target, before the next edge and the stop; false if it does not
    bool crosses(double b, double& tb) const {
        const bool ahead = dir > 0 ? (b > x0 && b < target) : (b < x0 && b > target);
        if (!ahead || !(dist > 0.0)) return false;
        tb = s0 + std::sqrt(2.0 * std::abs(b - x0) / a_s);
        return tb < s1 && tb < t_stop;
    }
};

// §7: the instants at which the valve law of one run has a kink in time, in closed form
// from the command timing and the dead time, as a stream in time order: each spool start
// (command edge + dead time), each spool stop at 0 or travel, and each crossing of a kink
// position (valve_kink_positions) while the spool moves. Generated one spool motion at a
// time, so memory does not grow with the length of the run. Uses the same arithmetic as
// Spool::at for the start positions, so a restart mid-travel is exact.
class KinkStream {
 public:
    KinkStream() = default;
    KinkStream(const Spool& proto, std::vector<double> positions)
        : sp_(proto), xk_(std::move(positions)) {
        if (!(sp_.a_s > 0.0)) k_ = -1;  // no motion law: no kinks
        refill();
    }
    // the next kink instant not yet popped (s), +inf when there is none
    double peek() const { return i_ < buf_.size() ? buf_[i_] : kInf; }
    void pop() {
        if (++i_ >= buf_.size()) refill();
    }

 private:
    static constexpr double kInf = std::numeric_limits<double>::infinity();
    void refill() {
        buf_.clear();
        i_ = 0;
        if (k_ < 0) return;
        const SpoolMotion m = SpoolMotion::next(sp_, k_);
        buf_.push_back(m.s0);
        if (m.dist > 0.0) {
            if (m.t_stop < m.s1) buf_.push_back(m.t_stop);
            double tb = 0.0;
            for (double b : xk_)
                if (m.crosses(b, tb)) buf_.push_back(tb);
        }
        std::sort(buf_.begin(), buf_.end());
        buf_.erase(std::unique(buf_.begin(), buf_.end()), buf_.end());
    }
    Spool sp_;
    std::vector<double> xk_;
    std::vector<double> buf_;
    size_t i_ = 0;
    long k_ = 0;
};

// The instants a run's spool crosses an opening position (valve_open_positions), with
// the side of each where a passage is open: +1 after the instant (it opens), −1 before
// (it closes); the same arithmetic as KinkStream, so the instants are among its own.
class OpeningStream {
 public:
    OpeningStream() = default;
    OpeningStream(const Spool& proto, std::vector<std::pair<double, int>> positions)
        : sp_(proto), xs_(std::move(positions)) {
        if (!(sp_.a_s > 0.0) || xs_.empty()) k_ = -1;
        refill();
    }
    double peek() const { return i_ < buf_.size() ? buf_[i_].first : kInf; }
    int side() const { return i_ < buf_.size() ? buf_[i_].second : 0; }
    void pop() {
        if (++i_ >= buf_.size()) refill();
    }

 private:
    static constexpr double kInf = std::numeric_limits<double>::infinity();
    void refill() {
        buf_.clear();
        i_ = 0;
        // motions that cross no opening position (a restart at an end) hold no instant:
        // go on to the next motion, for as long as the spool moves at all
        for (int tries = 0; k_ >= 0 && buf_.empty() && tries < 64; ++tries) {
            const SpoolMotion m = SpoolMotion::next(sp_, k_);
            double tb = 0.0;
            for (const auto& [b, above] : xs_)
                if (m.crosses(b, tb)) buf_.emplace_back(tb, (m.dir > 0) == (above > 0) ? 1 : -1);
        }
        std::sort(buf_.begin(), buf_.end());
    }
    Spool sp_;
    std::vector<std::pair<double, int>> xs_;
    std::vector<std::pair<double, int>> buf_;
    size_t i_ = 0;
    long k_ = 0;
};

// The opening instants of a run: its spool's, and with the tube delay the same τ later.
class RunOpenings {
 public:
    RunOpenings() = default;
    RunOpenings(const Spool& proto, const std::vector<std::pair<double, int>>& xs, double tau)
        : now_(proto, xs) {
        if (tau > 0.0) {
            Spool later = proto;
            later.dead += tau;
            late_ = OpeningStream(later, xs);
        }
        refresh();
    }
    double peek() const { return next_; }  // kept, as RunKinks keeps its own
    int side() const { return now_.peek() <= late_.peek() ? now_.side() : late_.side(); }
    void pop() {
        if (now_.peek() <= late_.peek())
            now_.pop();
        else
            late_.pop();
        refresh();
    }

 private:
    void refresh() { next_ = std::min(now_.peek(), late_.peek()); }
    OpeningStream now_, late_;
    double next_ = std::numeric_limits<double>::infinity();
};

// The instants known in advance at which a run's RHS has a kink or a jump, in time
// order: the valve law's (KinkStream) and, with the tube delay of §8 (tau > 0), the
// same instants tau later, where the delayed flow G_v(t − tau) has them, and tau itself,
// where the delayed flow starts from 0 with the flow of t = 0 (a jump).
class RunKinks {
 public:
    RunKinks() = default;
    RunKinks(const Spool& proto, const std::vector<double>& xk, double tau) : now_(proto, xk) {
        if (tau > 0.0) {
            Spool later = proto;
            later.dead += tau;
            late_ = KinkStream(later, xk);
            start_ = tau;
        }
        refresh();
    }
    // the next instant, kept: the step loop asks for it several times per lane and step
    double peek() const { return next_; }
    // pops the next instant from every stream that holds it (with no dead time, tau is
    // both the delay's start and the delayed spool's first start: one landing, not two)
    void pop() {
        const double p = next_;
        if (start_ == p) start_ = kInf;
        if (now_.peek() == p) now_.pop();
        if (late_.peek() == p) late_.pop();
        refresh();
    }

 private:
    static constexpr double kInf = std::numeric_limits<double>::infinity();
    void refresh() { next_ = std::min({now_.peek(), late_.peek(), start_}); }
    KinkStream now_, late_;
    double start_ = kInf;
    double next_ = kInf;
};

// Every kink instant of KinkStream in [0, t_end] (for tests and the step-plan metadata).
inline std::vector<double> valve_kink_times(const Spool& proto, const std::vector<double>& xk,
                                            double t_end) {
    std::vector<double> out;
    for (KinkStream ks(proto, xk); ks.peek() <= t_end; ks.pop()) out.push_back(ks.peek());
    return out;
}

}  // namespace jbr
