// Geometric fits: cylinders (known or free radius).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <optional>
#include <sstream>

#include "excavision/cylinder_fit.hpp"
#include "excavision/errors.hpp"

namespace py = pybind11;
using namespace excavision;

void bind_fit(py::module_& m) {
  py::class_<Cylinder>(m, "Cylinder", "A fitted cylinder: axis line (point, unit axis), radius, inliers")
      .def_readonly("point", &Cylinder::point)
      .def_readonly("axis", &Cylinder::axis)
      .def_readonly("radius", &Cylinder::radius_mm)
      .def_readonly("rms", &Cylinder::rms_mm)
      .def_readonly("extent_min_mm", &Cylinder::extent_min_mm)
      .def_readonly("extent_max_mm", &Cylinder::extent_max_mm)
      .def_readonly("iterations", &Cylinder::iterations)
      .def_property_readonly("inliers", [](const Cylinder& c) {
        return py::array_t<int>(c.inliers.size(), c.inliers.data());
      })
      .def("__repr__", [](const Cylinder& c) {
        std::ostringstream s;
        s.precision(4);
        s << "Cylinder(radius=" << c.radius_mm << " mm, axis=[" << c.axis.x() << ", " << c.axis.y() << ", "
          << c.axis.z() << "], inliers=" << c.inliers.size() << ", rms=" << c.rms_mm << " mm)";
        return s.str();
      });
  m.def("fit_cylinder", [](const Eigen::Ref<const PointsXYZ>& points, std::optional<double> radius,
                           std::optional<double> inlier_mm, uint64_t seed) {
        CylinderFitOptions o;
        o.radius_mm = radius.value_or(0.0);
        if (radius && !(*radius > 0.0)) throw InvalidInput("fit_cylinder: a given radius must be > 0");
        o.inlier_mm = inlier_mm.value_or(0.0);
        o.seed = seed;
        const PointsXYZ p = points;
        py::gil_scoped_release release;
        return fit_cylinder(p, o);
      }, py::arg("points_xyz"), py::arg("radius") = py::none(), py::arg("inlier_mm") = py::none(),
      py::arg("seed") = 1,
      "Robust cylinder fit to (N, 3) points in mm (tolerates >= 50 % outliers); radius given = known-radius fit");
}
