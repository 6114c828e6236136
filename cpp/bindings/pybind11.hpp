// Included first by every binding file (iminuit's convention): one place for the
// pybind11 headers and the helpers the bindings share.
#pragma once
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <utility>
#include <vector>

namespace py = pybind11;

namespace jbr_py {

// Hand a std::vector to NumPy without copying.
template <class T>
py::array_t<T> to_numpy(std::vector<T>&& v) {
    auto* heap = new std::vector<T>(std::move(v));
    py::capsule owner(heap, [](void* p) { delete static_cast<std::vector<T>*>(p); });
    return py::array_t<T>(static_cast<py::ssize_t>(heap->size()), heap->data(), owner);
}

void bind_kernel(py::module_& m);
void bind_flow(py::module_& m);
void bind_observe(py::module_& m);

}  // namespace jbr_py
