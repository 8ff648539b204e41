// File I/O: PNG depth/grey through OpenCV, scene_camera.json, PCD/PLY clouds through PCL.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "excavision/excavision.hpp"
#include "ndarray.hpp"

namespace py = pybind11;
using namespace excavision;

void bind_io(py::module_& m) {
  auto io = m.def_submodule("io", "native file I/O");
  io.def("read_depth_png", [](const std::string& path, double scale) {
        cv::Mat d;
        {
          py::gil_scoped_release release;
          d = io::read_depth_png(path, scale);
        }
        return py_conv::to_numpy<float>(std::move(d));
      }, py::arg("path"), py::arg("depth_scale") = 1.0);
  io.def("write_depth_png", [](const std::string& path, const py::array& depth, double scale, bool overwrite) {
        py::array keep;
        const cv::Mat d = py_conv::depth_view(depth, keep);
        py::gil_scoped_release release;
        io::write_depth_png(path, d, scale, overwrite);
      }, py::arg("path"), py::arg("depth_mm"), py::arg("depth_scale") = 1.0, py::arg("overwrite") = false);
  io.def("read_gray_png", [](const std::string& path) {
        cv::Mat g;
        {
          py::gil_scoped_release release;
          g = io::read_gray_png(path);
        }
        return py_conv::to_numpy<uint8_t>(std::move(g));
      }, py::arg("path"));
  io.def("write_gray_png", [](const std::string& path, const py::array& img, bool overwrite) {
        py::array keep;
        const cv::Mat g = py_conv::gray_view(img, keep);
        py::gil_scoped_release release;
        io::write_gray_png(path, g, overwrite);
      }, py::arg("path"), py::arg("image"), py::arg("overwrite") = false);
  io.def("read_scene_camera", [](const std::string& path) {
        std::map<int, io::SceneCamera> cams;
        {
          py::gil_scoped_release release;
          cams = io::read_scene_camera(path);
        }
        py::dict out;
        for (const auto& [k, v] : cams) out[py::int_(k)] = py::make_tuple(v.camera, v.depth_scale);
        return out;
      }, py::arg("path"), "{im_id: (Camera, depth_scale)}");
  io.def("read_cloud", [](const std::string& path) {
        LabeledCloud c;
        {
          py::gil_scoped_release release;
          c = io::read_cloud(path);
        }
        py::object labels = py::none();
        if (!c.labels.empty()) labels = py::array_t<uint32_t>(c.labels.size(), c.labels.data());
        return py::make_tuple(c.points, labels, c.width, c.height);
      }, py::arg("path"), "(points (N,3) in file units, labels (N,) uint32 or None, width, height)");
}
