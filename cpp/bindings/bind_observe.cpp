#include "pybind11.hpp"
// (pybind11 first)
#include <stdexcept>

namespace jbr_py {

namespace {

// y = lfilter([b0, b1], [1, a1], x, zi=[z0]) for one first-order section, in the
// transposed direct form SciPy uses (y_n = b0·x_n + s, s ← b1·x_n − a1·y_n). The
// transducer lag of jbr.observe runs it on every channel of every run at each residual
// evaluation of a fit: SciPy's call took 18 µs on 1,000 samples and 33 µs on 3,000,
// this one 8 and 22 µs (the loop is one dependent chain of two multiply-adds a sample).
py::array_t<double> first_order_filter(
    const py::array_t<double, py::array::forcecast | py::array::c_style>& x, double b0, double b1,
    double a1, double z0) {
    if (x.ndim() != 1)
        throw std::invalid_argument("x must be one-dimensional, got " + std::to_string(x.ndim()) +
                                    " dimensions");
    const py::ssize_t n = x.size();
    py::array_t<double> out(n);
    const double* in = x.data();
    double* y = out.mutable_data();
    double s = z0;
    for (py::ssize_t i = 0; i < n; ++i) {
        const double yi = b0 * in[i] + s;
        s = b1 * in[i] - a1 * yi;
        y[i] = yi;
    }
    return out;
}

}  // namespace

void bind_observe(py::module_& m) {
    m.def("first_order_filter", &first_order_filter, py::arg("x"), py::arg("b0"), py::arg("b1"),
          py::arg("a1"), py::arg("z0"),
          "lfilter([b0, b1], [1, a1], x, zi=[z0])[0] for 1-D x (jbr.observe's lag).");
}

}  // namespace jbr_py
