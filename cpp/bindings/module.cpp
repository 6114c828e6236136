#include "pybind11.hpp"

// A run that blows up is reported per run (status, time, message; rk4.hpp) and raised
// as jbr.SimulationError by the Python layer, which defines it: the kernel raises no
// exception of its own besides std::invalid_argument (ValueError) for bad input.
PYBIND11_MODULE(_core, m) {
    m.doc() = "jbr's compiled kernel (private; use the jbr package)";
    m.attr("__version__") = JBR_VERSION;
    jbr_py::bind_kernel(m);
    jbr_py::bind_flow(m);
    jbr_py::bind_observe(m);
}
