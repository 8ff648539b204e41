// identify: depth + camera + catalog + config (+ labels) -> detections. Conversion only.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>

#include "excavision/errors.hpp"
#include "excavision/identify.hpp"
#include "excavision/visible.hpp"
#include "ndarray.hpp"

namespace py = pybind11;
using namespace excavision;

namespace {

// An integer (H, W) label array of the depth's shape as CV_32SC1 (int32 copy kept in `keep`).
cv::Mat labels_view(const py::array& a, const cv::Mat& depth, py::array& keep, const char* what) {
  if (a.ndim() != 2 || a.shape(0) != depth.rows || a.shape(1) != depth.cols)
    throw InvalidInput(std::string(what) + " must be a 2-D array of the depth image's shape");
  if (a.dtype().kind() != 'i' && a.dtype().kind() != 'u') throw InvalidInput(std::string(what) + " must be an integer array");
  auto lab = py::array_t<int32_t, py::array::c_style | py::array::forcecast>::ensure(a);
  if (!lab) throw InvalidInput(std::string(what) + " must be an integer array");
  keep = lab;
  return cv::Mat(depth.rows, depth.cols, CV_32SC1, const_cast<int32_t*>(lab.data()));
}

}  // namespace

void bind_identify(py::module_& m) {
  py::class_<IdentifyResult>(m, "IdentifyResult")
      .def_readonly("detections", &IdentifyResult::detections)
      .def_readonly("stage_ms", &IdentifyResult::stage_ms)
      .def_readonly("notes", &IdentifyResult::notes)
      .def_property_readonly("labels", [](const IdentifyResult& r) { return py_conv::to_numpy<int32_t>(r.labels.clone()); })
      .def_property_readonly("object_labels", [](const IdentifyResult& r) {
        return py_conv::to_numpy<int32_t>(r.object_labels.clone());
      });
  m.def("identify_segments", [](const py::array& depth, const Camera& camera, const std::vector<BodyOfRevolution>& catalog,
                                const Config& config, const py::array& labels) {
        py::array keep;
        const cv::Mat d = py_conv::depth_view(depth, keep);
        py::array keep_labels;
        const cv::Mat l = labels_view(labels, d, keep_labels, "labels");
        py::gil_scoped_release release;
        return identify_segments(d, camera, catalog, config, l);
      }, py::arg("depth_mm"), py::arg("camera"), py::arg("catalog"), py::arg("config"), py::arg("labels"));
  m.def("visible_labels", [](const py::array& depth, const Camera& camera, const py::array& segments,
                             const std::vector<Detection>& detections, const std::vector<BodyOfRevolution>& catalog) {
        py::array keep;
        const cv::Mat d = py_conv::depth_view(depth, keep);
        py::array keep_segments;
        const cv::Mat s = labels_view(segments, d, keep_segments, "segments");
        VisibleLabels v;
        {
          py::gil_scoped_release release;
          v = visible_labels(d, camera, s, detections, catalog);
        }
        return py::make_tuple(py_conv::to_numpy<int32_t>(v.labels), py_conv::to_numpy<float>(v.model_depth_mm));
      }, py::arg("depth_mm"), py::arg("camera"), py::arg("segments"), py::arg("detections"), py::arg("catalog"),
      "Visible pixels of fitted detections (see Result.object_labels): (labels, model depth mm).");
  m.def("_set_identify_reference", &detail::set_identify_reference, py::arg("flags"),
        "Tests only: identify's reference implementations (bit 1 slide search, bit 2 numeric Jacobian, "
        "bit 4 every type refined, bit 8 Eigen's LM in the profile refinement, bit 16 Eigen's LM in fit_cylinder, "
        "bit 32 the screening without its slide bound, bit 64 the free-space gate casts again and checks its cast cache); "
        "0 = fast.");
  m.def("axis_tangent_basis", [](const Eigen::Vector3d& u) {
        Eigen::Vector3d e1, e2;
        axis_tangent_basis(u, e1, e2);
        return py::make_tuple(e1, e2);
      }, py::arg("axis"));
}
