// Conic fitting (Kanatani family): numpy <-> Eigen conversion only; the algorithms live in
// cpp/src/conic_fit.cpp. Results are read-only structs.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <optional>
#include <sstream>

#include "excavision/conic_fit.hpp"

namespace py = pybind11;
using namespace excavision;

void bind_conic(py::module_& m) {
  py::class_<Conic>(m, "Conic",
                    "Fitted conic A x^2 + B xy + C y^2 + D x + E y + F = 0 (unit-norm coeffs, A + C > 0)")
      .def_readonly("coeffs", &Conic::coeffs)
      .def_property_readonly("type", [](const Conic& c) { return to_string(c.type); })
      .def_readonly("is_ellipse", &Conic::is_ellipse)
      .def_readonly("center", &Conic::center)
      .def_readonly("axes", &Conic::axes)
      .def_readonly("angle", &Conic::angle)
      .def_readonly("sigma", &Conic::sigma)
      .def_readonly("covariance", &Conic::covariance)
      .def_readonly("iterations", &Conic::iterations)
      .def_readonly("converged", &Conic::converged)
      .def_property_readonly("method", [](const Conic& c) { return to_string(c.method); })
      .def_readonly("num_points", &Conic::num_points)
      .def("__repr__", [](const Conic& c) {
        std::ostringstream s;
        s.precision(6);
        s << "Conic(" << to_string(c.type) << ", method=" << to_string(c.method);
        if (c.type == ConicType::Ellipse || c.type == ConicType::Hyperbola)
          s << ", center=(" << c.center.x() << ", " << c.center.y() << ")";
        if (c.is_ellipse) s << ", axes=(" << c.axes.x() << ", " << c.axes.y() << "), angle=" << c.angle;
        s << ", sigma=" << c.sigma << ", iterations=" << c.iterations << ", converged=" << (c.converged ? "True" : "False")
          << ")";
        return s.str();
      });

  m.def(
      "fit_conic",
      [](const Eigen::Ref<const PointsXY>& points, const std::string& method,
         std::optional<Eigen::Ref<const Eigen::VectorXd>> weights, std::optional<double> sigma,
         std::optional<double> radius, int max_iterations, double tolerance) {
        ConicFitOptions o;
        o.method = parse_conic_method(method);
        if (sigma) o.sigma = *sigma;
        if (radius) o.radius = *radius;
        o.max_iterations = max_iterations;
        o.tolerance = tolerance;
        py::gil_scoped_release release;
        return weights ? fit_conic(points, o, *weights) : fit_conic(points, o);
      },
      py::arg("points_xy"), py::arg("method") = "hyper", py::arg("weights") = py::none(),
      py::arg("sigma") = py::none(), py::arg("radius") = py::none(),
      py::arg("max_iterations") = 100, py::arg("tolerance") = 1e-6);
  m.def(
      "kcr_bound",
      [](const Vector6d& coeffs, const Eigen::Ref<const PointsXY>& points, double sigma) {
        py::gil_scoped_release release;
        return kcr_bound(coeffs, points, sigma);
      },
      py::arg("true_coeffs"), py::arg("true_points"), py::arg("sigma"));
  m.def("describe_conic", &describe_conic, py::arg("coeffs"));
}
