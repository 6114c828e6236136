#include "pybind11.hpp"

#include <stdexcept>

namespace {
// Raised by the Python layer when a run blows up; registered here so it is one type.
struct SimulationFailure : std::runtime_error {
    using std::runtime_error::runtime_error;
};
}  // namespace

PYBIND11_MODULE(_core, m) {
    py::register_exception<SimulationFailure>(m, "SimulationError", PyExc_RuntimeError);
    m.doc() = "jbr's compiled kernel (private; use the jbr package)";
    m.attr("__version__") = JBR_VERSION;
    jbr_py::bind_kernel(m);
    jbr_py::bind_flow(m);
}
