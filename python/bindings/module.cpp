// excavision._core: the native module. One bind_<domain> per file; this file only wires them.
#include <pybind11/pybind11.h>

#include "excavision/excavision.hpp"

namespace py = pybind11;

void bind_errors(py::module_& m);
void bind_types(py::module_& m);
void bind_io(py::module_& m);
void bind_conic(py::module_& m);

PYBIND11_MODULE(_core, m) {
  m.doc() = "excavision native core (C++17): stages, types and file I/O";
  m.attr("__version__") = excavision::version();
  bind_errors(m);
  bind_types(m);
  bind_io(m);
  bind_conic(m);
}
