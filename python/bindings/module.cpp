// excavision._core: the native module. One bind_<domain> per file; this file only wires them.
#include <pybind11/pybind11.h>

#include "excavision/excavision.hpp"

namespace py = pybind11;

void bind_errors(py::module_& m);
void bind_types(py::module_& m);
void bind_io(py::module_& m);
void bind_fit(py::module_& m);
void bind_identify(py::module_& m);
void bind_sim(py::module_& m);
void bind_stereo(py::module_& m);
void bind_segment(py::module_& m);
void bind_conic(py::module_& m);
void bind_axis_paper(py::module_& m);

PYBIND11_MODULE(_core, m) {
  m.doc() = "excavision native core (C++17): stages, types and file I/O";
  m.attr("__version__") = excavision::version();
  bind_errors(m);
  bind_types(m);
  bind_io(m);
  bind_fit(m);
  bind_identify(m);
  bind_sim(m);
  bind_stereo(m);
  bind_segment(m);
  bind_conic(m);
  bind_axis_paper(m);
}
