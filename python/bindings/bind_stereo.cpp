// Stereo: multiple-baseline SAD matcher, rig model and range images. Conversion only; GIL released.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <sstream>

#include "excavision/excavision.hpp"
#include "excavision/rig.hpp"
#include "excavision/stereo.hpp"
#include "ndarray.hpp"

namespace py = pybind11;
using namespace excavision;

namespace {

PairDirection direction_from(const std::string& s) {
  if (s == "horizontal") return PairDirection::Horizontal;
  if (s == "vertical") return PairDirection::Vertical;
  throw InvalidInput("pair direction must be 'horizontal' or 'vertical', got '" + s + "'");
}

/// Type/shape errors of images are InvalidInput too (the contract's typed error for bad images).
cv::Mat image_view(const py::array& a, py::array& keep, const std::string& what) {
  if (a.ndim() != 2)
    throw InvalidInput(what + " must be a 2-D grey image (H, W), got " + std::to_string(a.ndim()) + "-D");
  if (!py::dtype::of<uint8_t>().equal(a.dtype()))  // equal, not is: unpickled arrays carry equal, non-identical dtypes
    throw InvalidInput(what + " must be uint8, got dtype " + std::string(py::str(a.dtype())));
  if (a.shape(0) == 0 || a.shape(1) == 0) throw InvalidInput(what + " is empty");
  return py_conv::gray_view(a, keep, what.c_str());
}

}  // namespace

void bind_stereo(py::module_& m) {
  py::class_<MatchOptions>(m, "MatchOptions", "Settings of the SAD matcher (see StereoConfig)")
      .def(py::init<>())
      .def_readwrite("block_size", &MatchOptions::block_size)
      .def_readwrite("subpixel", &MatchOptions::subpixel)
      .def_readwrite("prefilter", &MatchOptions::prefilter)
      .def_readwrite("prefilter_cap", &MatchOptions::prefilter_cap)
      .def_readwrite("texture_threshold", &MatchOptions::texture_threshold)
      .def_readwrite("uniqueness_ratio", &MatchOptions::uniqueness_ratio)
      .def_readwrite("lr_max_diff", &MatchOptions::lr_max_diff)
      .def_readwrite("speckle_window_px", &MatchOptions::speckle_window_px)
      .def_readwrite("speckle_range_px", &MatchOptions::speckle_range_px)
      .def_readwrite("window_correction", &MatchOptions::window_correction)
      .def_readwrite("lr_keep_occluded", &MatchOptions::lr_keep_occluded)
      .def_readwrite("window_correction_smoothing_px", &MatchOptions::window_correction_smoothing_px)
      .def_readwrite("slanted_refinement", &MatchOptions::slanted_refinement)
      .def_readwrite("slanted_iterations", &MatchOptions::slanted_iterations)
      .def_readwrite("slanted_follow_slope", &MatchOptions::slanted_follow_slope)
      .def_readwrite("support_windows", &MatchOptions::support_windows)
      .def_readwrite("threads", &MatchOptions::threads)
      .def_static("from_config", &match_options_from, py::arg("stereo_config"))
      .def("__repr__", [](const MatchOptions& o) {
        std::ostringstream s;
        s << "MatchOptions(block_size=" << o.block_size << ", subpixel='" << o.subpixel << "', prefilter='"
          << o.prefilter << "', uniqueness_ratio=" << o.uniqueness_ratio << ", lr_max_diff=" << o.lr_max_diff
          << ", speckle_window_px=" << o.speckle_window_px << ")";
        return s.str();
      });

  m.def("match_pair", [](const py::array& left, const py::array& right, int min_disparity, int num_disparities,
                         const MatchOptions& options) {
        py::array kl, kr;
        const cv::Mat l = image_view(left, kl, "left image"), r = image_view(right, kr, "right image");
        cv::Mat d;
        {
          py::gil_scoped_release release;
          d = match_pair(l, r, min_disparity, num_disparities, options);
        }
        return py_conv::to_numpy<float>(d);
      }, py::arg("left"), py::arg("right"), py::arg("min_disparity"), py::arg("num_disparities"),
      py::arg("options") = MatchOptions());

  m.def("match_multibaseline", [](const py::array& reference, const std::vector<py::array>& targets,
                                  const std::vector<std::string>& directions, const std::vector<double>& scales,
                                  int min_disparity, int num_disparities, const MatchOptions& options) {
        if (targets.size() != directions.size() || targets.size() != scales.size())
          throw InvalidInput("targets, directions and scales must have the same length");
        py::array kref;
        std::vector<py::array> keep(targets.size());
        const cv::Mat ref = image_view(reference, kref, "reference image");
        std::vector<StereoPair> pairs;
        for (size_t i = 0; i < targets.size(); ++i)
          pairs.push_back({image_view(targets[i], keep[i], "target image " + std::to_string(i + 1)),
                           direction_from(directions[i]), scales[i]});
        cv::Mat d;
        {
          py::gil_scoped_release release;
          d = match_multibaseline(ref, pairs, min_disparity, num_disparities, options);
        }
        return py_conv::to_numpy<float>(d);
      }, py::arg("reference"), py::arg("targets"), py::arg("directions"), py::arg("scales"),
      py::arg("min_disparity"), py::arg("num_disparities"), py::arg("options") = MatchOptions());

  m.def("subpixel_histogram", [](const py::array& disparity, int bins) {
        py::array keep;
        const cv::Mat d = py_conv::depth_view(disparity, keep, "disparity");
        py::gil_scoped_release release;
        return subpixel_histogram(d, bins);
      }, py::arg("disparity"), py::arg("bins") = 10);

  py::class_<Rig>(m, "Rig", "2 or 3 cameras: reference, horizontal (+x), vertical (+y)")
      .def(py::init<std::vector<Camera>, std::vector<std::vector<double>>>(), py::arg("cameras"),
           py::arg("distortion") = std::vector<std::vector<double>>{})
      .def_readonly("cameras", &Rig::cameras)
      .def_readonly("distortion", &Rig::distortion)
      .def("baseline", &Rig::baseline, py::arg("k"), "centre of camera k in the reference camera frame (mm)")
      .def("validate", &Rig::validate)
      .def_static("from_opencv_file", &Rig::from_opencv_file, py::arg("path"))
      .def("__repr__", [](const Rig& r) {
        std::ostringstream s;
        s << "Rig(" << r.cameras.size() << " cameras, " << r.cameras[0].width << "x" << r.cameras[0].height
          << ", baselines_mm=[";
        for (size_t k = 1; k < r.cameras.size(); ++k)
          s << (k > 1 ? ", " : "") << r.baseline(static_cast<int>(k)).norm();
        s << "])";
        return s.str();
      });

  py::class_<RectifiedRig>(m, "RectifiedRig", "Common rectification of a rig (read-only)")
      .def_readonly("aligned", &RectifiedRig::aligned)
      .def_readonly("K", &RectifiedRig::K)
      .def_readonly("R_rect_ref", &RectifiedRig::R_rect_ref)
      .def_readonly("baseline_h_mm", &RectifiedRig::baseline_h_mm)
      .def_readonly("baseline_v_mm", &RectifiedRig::baseline_v_mm)
      .def_readonly("width", &RectifiedRig::width)
      .def_readonly("height", &RectifiedRig::height)
      .def("apply", [](const RectifiedRig& rr, const std::vector<py::array>& images) {
        std::vector<py::array> keep(images.size());
        std::vector<cv::Mat> in;
        for (size_t i = 0; i < images.size(); ++i)
          in.push_back(image_view(images[i], keep[i], "image " + std::to_string(i)));
        if (!rr.aligned && in.size() > rr.map_x.size())
          throw InvalidInput("more images than rectified cameras");
        std::vector<cv::Mat> out;
        {
          py::gil_scoped_release release;
          out = rr.apply(in);
        }
        std::vector<py::array> res;
        for (auto& o : out) res.push_back(py_conv::to_numpy<uint8_t>(rr.aligned ? o.clone() : o));
        return res;
      }, py::arg("images"), "rectified copies of the raw images")
      .def("__repr__", [](const RectifiedRig& rr) {
        std::ostringstream s;
        s << "RectifiedRig(aligned=" << (rr.aligned ? "True" : "False") << ", f=" << rr.K(0, 0)
          << ", baseline_h_mm=" << rr.baseline_h_mm << ", baseline_v_mm=" << rr.baseline_v_mm << ")";
        return s.str();
      });
  m.def("rectify", &rectify, py::arg("rig"));

  m.def("range_from_rig", [](const std::vector<py::array>& images, const Rig& rig, const StereoConfig& config,
                             int threads) {
        std::vector<py::array> keep(images.size());
        std::vector<cv::Mat> in;
        for (size_t i = 0; i < images.size(); ++i)
          in.push_back(image_view(images[i], keep[i], "image " + std::to_string(i)));
        RangeImage r;
        {
          py::gil_scoped_release release;
          r = range_from_rig(in, rig, config, threads);
        }
        cv::Mat valid = r.valid != 0;
        return py::make_tuple(py_conv::to_numpy<float>(r.depth_mm), py_conv::to_numpy<bool>(valid),
                              py_conv::to_numpy<float>(r.disparity));
      }, py::arg("images"), py::arg("rig"), py::arg("config"), py::arg("threads") = 0,
      "(depth_mm, valid, disparity) of the reference camera");
}
