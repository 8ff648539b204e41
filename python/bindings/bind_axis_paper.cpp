// Paper axis method (paper Section 4.4): numpy <-> Eigen conversion only; the algorithm lives in
// cpp/src/axis_paper.cpp. Results are read-only structs.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <sstream>
#include <vector>

#include "excavision/axis_paper.hpp"
#include "excavision/types.hpp"

namespace py = pybind11;
using namespace excavision;

void bind_axis_paper(py::module_& m) {
  py::class_<PaperAxisSlice>(m, "PaperAxisSlice", "One slice of the paper's axis method (paper 4.4)")
      .def_readonly("position_mm", &PaperAxisSlice::position_mm)
      .def_readonly("num_slab_points", &PaperAxisSlice::num_slab_points)
      .def_readonly("num_selected_points", &PaperAxisSlice::num_selected_points)
      .def_readonly("nearest_point", &PaperAxisSlice::nearest_point)
      .def_property_readonly("status", [](const PaperAxisSlice& s) { return to_string(s.status); })
      .def_property_readonly("conic_type", [](const PaperAxisSlice& s) { return to_string(s.conic_type); })
      .def_readonly("is_ellipse", &PaperAxisSlice::is_ellipse)
      .def_readonly("converged", &PaperAxisSlice::converged)
      .def_readonly("center_2d", &PaperAxisSlice::center_2d)
      .def_readonly("center_world", &PaperAxisSlice::center_world)
      .def_readonly("semi_axes", &PaperAxisSlice::semi_axes)
      .def_readonly("angle", &PaperAxisSlice::angle)
      .def("__repr__", [](const PaperAxisSlice& s) {
        std::ostringstream o;
        o.precision(6);
        o << "PaperAxisSlice(position_mm=" << s.position_mm << ", status=" << to_string(s.status)
          << ", selected=" << s.num_selected_points << "/" << s.num_slab_points << ")";
        return o.str();
      });

  py::class_<PaperAxisResult>(m, "PaperAxisResult",
                              "Paper axis method result: principal axis of the ellipse centres, inertial axis, slices")
      .def_readonly("found", &PaperAxisResult::found)
      .def_readonly("reason", &PaperAxisResult::reason)
      .def_readonly("point", &PaperAxisResult::point)
      .def_readonly("direction", &PaperAxisResult::direction)
      .def_readonly("inertial_point", &PaperAxisResult::inertial_point)
      .def_readonly("inertial_direction", &PaperAxisResult::inertial_direction)
      .def_readonly("inertial_eigenvalues", &PaperAxisResult::inertial_eigenvalues)
      .def_readonly("plane_u", &PaperAxisResult::plane_u)
      .def_readonly("plane_v", &PaperAxisResult::plane_v)
      .def_readonly("slices", &PaperAxisResult::slices)
      .def_readonly("num_slices_used", &PaperAxisResult::num_slices_used)
      .def_readonly("num_points", &PaperAxisResult::num_points)
      .def("__repr__", [](const PaperAxisResult& r) {
        std::ostringstream o;
        o.precision(6);
        o << "PaperAxisResult(found=" << (r.found ? "True" : "False");
        if (r.found)
          o << ", direction=(" << r.direction.x() << ", " << r.direction.y() << ", " << r.direction.z() << ")";
        else
          o << ", reason='" << r.reason << "'";
        o << ", slices_used=" << r.num_slices_used << "/" << r.slices.size() << ")";
        return o.str();
      });

  m.def(
      "paper_axis",
      [](const Eigen::Ref<const PointsXYZ>& points, const Eigen::Vector3d& camera_centre, double radius_mm,
         const AxisConfig& cfg) {
        std::vector<Eigen::Vector3d> p(static_cast<std::size_t>(points.rows()));
        for (Eigen::Index i = 0; i < points.rows(); ++i) p[static_cast<std::size_t>(i)] = points.row(i).transpose();
        py::gil_scoped_release release;
        return paper_axis(p, camera_centre, radius_mm, cfg);
      },
      py::arg("points_xyz"), py::arg("camera_centre"), py::arg("radius_mm"), py::arg("config") = AxisConfig{});
}
