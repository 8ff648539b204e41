// Simulator renderer (issue 3): height field, ray casting of depth / labels / geometry / grey.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <optional>
#include <sstream>

#include "excavision/errors.hpp"
#include "excavision/render.hpp"
#include "ndarray.hpp"

namespace py = pybind11;
using namespace excavision;

namespace {

using RowPoints = PointsXYZ;

RenderScene make_scene(const std::optional<HeightField>& soil, const std::vector<BodyOfRevolution>& models,
                       const std::vector<Pose>& poses) {
  if (models.size() != poses.size()) {
    std::ostringstream s;
    s << "models and poses_m2w must have the same length, got " << models.size() << " and " << poses.size();
    throw InvalidInput(s.str());
  }
  RenderScene scene;
  scene.has_soil = soil.has_value();
  if (soil) scene.soil = *soil;
  for (size_t k = 0; k < models.size(); ++k) scene.bodies.push_back({models[k], poses[k]});
  return scene;
}

}  // namespace

void bind_sim(py::module_& m) {
  auto sim = m.def_submodule("sim", "native scene renderer of the simulator");

  py::class_<HeightField>(sim, "HeightField", "Soil z = h(x, y), world mm, regular grid, bilinear")
      .def(py::init([](const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>& z, double x0,
                       double y0, double step) {
             cv::Mat zm(static_cast<int>(z.rows()), static_cast<int>(z.cols()), CV_64FC1);
             for (Eigen::Index j = 0; j < z.rows(); ++j)
               for (Eigen::Index i = 0; i < z.cols(); ++i) zm.at<double>(j, i) = z(j, i);
             return HeightField(zm, x0, y0, step);
           }),
           py::arg("z_mm"), py::arg("x0_mm"), py::arg("y0_mm"), py::arg("step_mm"),
           "z_mm[j, i] is the height at x = x0 + i*step, y = y0 + j*step")
      .def_readonly("x0_mm", &HeightField::x0_mm)
      .def_readonly("y0_mm", &HeightField::y0_mm)
      .def_readonly("step_mm", &HeightField::step_mm)
      .def_property_readonly("shape", [](const HeightField& h) { return py::make_tuple(h.z_mm.rows, h.z_mm.cols); })
      .def_property_readonly("min_mm", &HeightField::min_mm)
      .def_property_readonly("max_mm", &HeightField::max_mm)
      .def_property_readonly("z_mm", [](const HeightField& h) {
        Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> z(h.z_mm.rows, h.z_mm.cols);
        for (int j = 0; j < h.z_mm.rows; ++j)
          for (int i = 0; i < h.z_mm.cols; ++i) z(j, i) = h.z_mm.at<double>(j, i);
        return z;
      }, "copy of the height grid (mm), rows along y")
      .def("height_at", py::vectorize(&HeightField::height_at), py::arg("x_mm"), py::arg("y_mm"))
      .def("__repr__", [](const HeightField& h) {
        std::ostringstream s;
        s << "HeightField(" << h.z_mm.cols << "x" << h.z_mm.rows << " @ " << h.step_mm << " mm, z in [" << h.min_mm()
          << ", " << h.max_mm() << "] mm)";
        return s.str();
      });

  py::class_<ShadingParams>(sim, "ShadingParams", "Procedural texture + Lambertian shading of the grey renders")
      .def(py::init<>())
      .def_readwrite("seed", &ShadingParams::seed)
      .def_readwrite("light_dir_world", &ShadingParams::light_dir_world)
      .def_readwrite("ambient", &ShadingParams::ambient)
      .def_readwrite("diffuse", &ShadingParams::diffuse)
      .def_readwrite("soil_albedo", &ShadingParams::soil_albedo)
      .def_readwrite("soil_contrast", &ShadingParams::soil_contrast)
      .def_readwrite("steel_albedo", &ShadingParams::steel_albedo)
      .def_readwrite("rust_albedo", &ShadingParams::rust_albedo)
      .def_readwrite("metal_contrast", &ShadingParams::metal_contrast)
      .def_readwrite("rust_scale_mm", &ShadingParams::rust_scale_mm)
      .def_readwrite("texture_scale_mm", &ShadingParams::texture_scale_mm)
      .def_readwrite("octaves", &ShadingParams::octaves)
      .def_readwrite("background", &ShadingParams::background);

  sim.def("render", [](const Camera& camera, std::optional<HeightField> soil, const std::vector<BodyOfRevolution>& models,
                       const std::vector<Pose>& poses, bool with_geometry) {
        const RenderScene scene = make_scene(soil, models, poses);
        RenderOutput out;
        {
          py::gil_scoped_release release;
          out = render(camera, scene, with_geometry);
        }
        py::dict d;
        d["depth_mm"] = py_conv::to_numpy<float>(std::move(out.depth_mm));
        d["labels"] = py_conv::to_numpy<int32_t>(std::move(out.labels));
        if (with_geometry) {
          d["points_world"] = py_conv::to_numpy<float>(std::move(out.points_world));
          d["normals_world"] = py_conv::to_numpy<float>(std::move(out.normals_world));
        }
        return d;
      }, py::arg("camera"), py::arg("soil"), py::arg("models"), py::arg("poses_m2w"), py::arg("with_geometry") = false,
      "Ray-cast depth (mm, NaN = nothing), labels (0 soil/nothing, k = body k-1) [, points/normals world]");

  sim.def("render_gray", [](const Camera& camera, std::optional<HeightField> soil,
                            const std::vector<BodyOfRevolution>& models, const std::vector<Pose>& poses,
                            const ShadingParams& shading) {
        const RenderScene scene = make_scene(soil, models, poses);
        cv::Mat g;
        {
          py::gil_scoped_release release;
          g = render_gray(camera, scene, shading);
        }
        return py_conv::to_numpy<float>(std::move(g));
      }, py::arg("camera"), py::arg("soil"), py::arg("models"), py::arg("poses_m2w"), py::arg("shading"),
      "Noise-free grey image (float32, 0..255): procedural texture, Lambertian shading");

  sim.def("cast_rays", [](const RowPoints& origins, const RowPoints& dirs, std::optional<HeightField> soil,
                          const std::vector<BodyOfRevolution>& models, const std::vector<Pose>& poses) {
        const RenderScene scene = make_scene(soil, models, poses);
        Eigen::VectorXd t;
        Eigen::VectorXi label;
        {
          py::gil_scoped_release release;
          cast_rays(scene, origins, dirs, t, label);
        }
        return py::make_tuple(t, label);
      }, py::arg("origins"), py::arg("directions"), py::arg("soil"), py::arg("models"), py::arg("poses_m2w"),
      "(t (N,) NaN = miss, label (N,) -1 miss / 0 soil / k body k-1) of the nearest hit of each ray");

  sim.def("fbm_noise", py::vectorize([](double x, double y, double z, double scale, int octaves, std::uint64_t seed) {
        return fbm_noise(Eigen::Vector3d(x, y, z), scale, octaves, seed);
      }), py::arg("x"), py::arg("y"), py::arg("z"), py::arg("scale_mm"), py::arg("octaves"), py::arg("seed"));
}
