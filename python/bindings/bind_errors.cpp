// C++ exceptions -> Python exceptions. InvalidInput and FileFormatError are ValueErrors, so
// `except ValueError` keeps working; FileExistsError is Python's own.
#include <pybind11/pybind11.h>

#include "excavision/errors.hpp"

namespace py = pybind11;

void bind_errors(py::module_& m) {
  py::register_exception<excavision::InvalidInput>(m, "InvalidInputError", PyExc_ValueError);
  py::register_exception<excavision::FileFormatError>(m, "FileFormatError", PyExc_ValueError);
  py::register_exception<excavision::NumericalError>(m, "NumericalError", PyExc_RuntimeError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const excavision::FileExistsError& e) {
      PyErr_SetString(PyExc_FileExistsError, e.what());
    }
  });
}
