// MODEL.md §4: the exact flow laws and the table of §4.3.
#include "jbr/flow.hpp"

#include <mutex>
#include <stdexcept>

namespace jbr {

double psi_core(double r, FlowLaw law, double iso_b) {
    if (law == FlowLaw::Nozzle) {
        if (r <= kOmega) return kC1;  // eq. 3-7a, choked
        // eq. 3-7b, subsonic: C2 r^(1/γ) sqrt(1 − r^((γ−1)/γ))
        return kC2 * std::pow(r, 1.0 / kGamma) *
               std::sqrt(std::max(0.0, 1.0 - std::pow(r, (kGamma - 1.0) / kGamma)));
    }
    if (r <= iso_b) return kC1;  // ISO 6358 choked, same choked flow as the nozzle
    const double q = (r - iso_b) / (1.0 - iso_b);
    return kC1 * std::sqrt(std::max(0.0, 1.0 - q * q));
}

double psi_exact(double r, FlowLaw law, double r_lin, double iso_b) {
    if (r > r_lin) return psi_core(r_lin, law, iso_b) * (1.0 - r) / (1.0 - r_lin);
    return psi_core(r, law, iso_b);
}

FlowTable FlowTable::build(FlowLaw law, double r_lin, double iso_b, int n) {
    if (n < 3) throw std::invalid_argument("flow table needs at least 3 points");
    FlowTable t;
    t.law = law;
    t.r_lin = r_lin;
    t.b = critical_ratio(law, iso_b);
    if (!(r_lin > t.b && r_lin <= 1.0))
        throw std::invalid_argument("r_lin must lie in (critical ratio, 1]");
    t.n = n;
    t.s_lo = std::sqrt(1.0 - r_lin);
    const double s_hi = std::sqrt(1.0 - t.b);
    const double h = (s_hi - t.s_lo) / (n - 1);
    t.inv_h = 1.0 / h;
    t.y.resize(n);
    for (int i = 0; i < n; ++i) {
        const double s = i == n - 1 ? s_hi : t.s_lo + i * h;
        t.y[i] = psi_core(1.0 - s * s, law, iso_b);
    }
    t.y[0] = psi_core(r_lin, law, iso_b);  // exact at the start of the tail
    t.y[n - 1] = kC1;                      // exact at the critical ratio
    for (int i = 1; i < n; ++i) t.y[i] = std::max(t.y[i], t.y[i - 1]);  // guard rounding
    t.tail_k = r_lin < 1.0 ? t.y[0] / (1.0 - r_lin) : 0.0;
    return t;
}

std::shared_ptr<const FlowTable> FlowTable::shared(FlowLaw law, double r_lin, double iso_b) {
    static std::mutex mutex;
    static std::vector<std::shared_ptr<const FlowTable>> cache;  // newest last
    constexpr size_t kKeep = 32;
    const double b = critical_ratio(law, iso_b);
    const std::lock_guard<std::mutex> lock(mutex);
    for (const auto& t : cache)
        if (t->law == law && t->r_lin == r_lin && t->b == b) return t;
    auto t = std::make_shared<const FlowTable>(build(law, r_lin, iso_b));
    if (cache.size() >= kKeep) cache.erase(cache.begin());  // users keep their copy alive
    cache.push_back(t);
    return t;
}

}  // namespace jbr
