// Core value types: Camera, Pose, BodyOfRevolution, Detection, Config.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <optional>
#include <sstream>

#include "excavision/excavision.hpp"
#include "ndarray.hpp"

namespace py = pybind11;
using namespace excavision;

namespace {

template <typename T>
std::string fmt_vec(const T& v) {
  std::ostringstream s;
  s.precision(4);
  s << "[";
  for (Eigen::Index i = 0; i < v.size(); ++i) s << (i ? ", " : "") << v[i];
  s << "]";
  return s.str();
}

/// A (rows, cols) float64 matrix from any array-like ((rows,) accepted for a column), or
/// InvalidInput naming the argument.
Eigen::MatrixXd matrix_arg(const py::object& o, int rows, int cols, const std::string& what) {
  auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(o);
  if (!a) throw InvalidInput(what + " must be an array of numbers");
  const bool shape_ok = (a.ndim() == 2 && a.shape(0) == rows && a.shape(1) == cols) ||
                        (cols == 1 && a.ndim() == 1 && a.shape(0) == rows);
  if (!shape_ok) {
    std::ostringstream m;
    m << what << " must have shape (" << rows << ", " << cols << ")" << (cols == 1 ? " or (" + std::to_string(rows) + ",)" : "")
      << ", got (";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) m << (i ? ", " : "") << a.shape(i);
    m << ")";
    throw InvalidInput(m.str());
  }
  Eigen::MatrixXd out(rows, cols);
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) out(i, j) = a.data()[i * cols + j];
  if (!out.allFinite()) throw InvalidInput(what + " has NaN or inf entries");
  return out;
}

int int_arg(const py::object& o, const std::string& what) {
  if (py::isinstance<py::bool_>(o) || !PyIndex_Check(o.ptr()))
    throw InvalidInput(what + " must be an integer, got " + std::string(py::str(py::type::of(o).attr("__name__"))));
  const long long v = py::int_(o).cast<long long>();
  if (v < 1 || v > (1 << 20)) throw InvalidInput(what + " must be in 1..1048576, got " + std::to_string(v));
  return static_cast<int>(v);
}

}  // namespace

void bind_types(py::module_& m) {
  py::class_<Camera>(m, "Camera", "Pinhole camera (OpenCV convention) with world-to-camera extrinsics, mm")
      .def(py::init([](const Eigen::Matrix3d& K, int width, int height, std::optional<Eigen::Matrix3d> R,
                       std::optional<Eigen::Vector3d> t) {
             return Camera(K, width, height, R.value_or(Eigen::Matrix3d::Identity()),
                           t.value_or(Eigen::Vector3d::Zero()));
           }),
           py::arg("K"), py::arg("width"), py::arg("height"), py::arg("R_w2c") = py::none(),
           py::arg("t_w2c") = py::none())
      // Fallback overload, reached when the typed one cannot convert: the arguments are checked
      // here, so that a 2x2 K or a float width is an InvalidInputError that says so (not
      // pybind's "incompatible constructor arguments").
      .def(py::init([](const py::object& K, const py::object& width, const py::object& height, const py::object& R,
                       const py::object& t) {
             const Eigen::Matrix3d Km = matrix_arg(K, 3, 3, "Camera: K");
             const Eigen::Matrix3d Rm =
                 R.is_none() ? Eigen::Matrix3d::Identity() : Eigen::Matrix3d(matrix_arg(R, 3, 3, "Camera: R_w2c"));
             const Eigen::Vector3d tm =
                 t.is_none() ? Eigen::Vector3d::Zero() : Eigen::Vector3d(matrix_arg(t, 3, 1, "Camera: t_w2c"));
             return Camera(Km, int_arg(width, "Camera: width"), int_arg(height, "Camera: height"), Rm, tm);
           }),
           py::arg("K"), py::arg("width"), py::arg("height"), py::arg("R_w2c") = py::none(),
           py::arg("t_w2c") = py::none())
      .def_readonly("K", &Camera::K)
      .def_readonly("width", &Camera::width)
      .def_readonly("height", &Camera::height)
      .def_readonly("R_w2c", &Camera::R_w2c)
      .def_readonly("t_w2c", &Camera::t_w2c)
      .def_property_readonly("center_world", &Camera::center_world)
      .def("project", &Camera::project, py::arg("p_cam"))
      .def("backproject", &Camera::backproject, py::arg("u"), py::arg("v"), py::arg("z_mm"))
      .def("world_to_camera", &Camera::world_to_camera, py::arg("p_world"))
      .def("camera_to_world", &Camera::camera_to_world, py::arg("p_cam"))
      .def_static("paper_rig", &Camera::paper_rig, py::arg("height_mm") = 700.0)
      .def("__repr__", [](const Camera& c) {
        std::ostringstream s;
        s << "Camera(" << c.width << "x" << c.height << ", f=" << c.fx() << "/" << c.fy() << ", c=(" << c.cx() << ", "
          << c.cy() << "), center_world=" << fmt_vec(c.center_world()) << ")";
        return s.str();
      })
      .def(py::pickle(
          [](const Camera& c) { return py::make_tuple(c.K, c.width, c.height, c.R_w2c, c.t_w2c); },
          [](py::tuple t) {
            return Camera(t[0].cast<Eigen::Matrix3d>(), t[1].cast<int>(), t[2].cast<int>(),
                          t[3].cast<Eigen::Matrix3d>(), t[4].cast<Eigen::Vector3d>());
          }));

  py::class_<Pose>(m, "Pose", "Rigid transform model-to-camera (R, t in mm), as in BOP")
      .def(py::init([](const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
             Pose p{R, t};
             p.validate();
             return p;
           }),
           py::arg("R") = Eigen::Matrix3d::Identity(), py::arg("t") = Eigen::Vector3d::Zero())
      .def_readonly("R", &Pose::R)
      .def_readonly("t", &Pose::t)
      .def("apply", &Pose::apply)
      .def("inverse", &Pose::inverse)
      .def("__matmul__", &Pose::operator*)
      .def_static("from_axis", &Pose::from_axis, py::arg("base"), py::arg("axis"))
      .def("__repr__", [](const Pose& p) { return "Pose(t=" + fmt_vec(p.t) + ")"; });

  m.def("axis_angles", [](const Eigen::Vector3d& a) {
        const auto r = axis_angles(a);
        return py::make_tuple(r.theta, r.phi);
      }, py::arg("axis_world"), "(theta, phi) in radians of a world axis: inclination and heading (paper)");
  m.def("axis_from_angles", &axis_from_angles, py::arg("theta"), py::arg("phi"));

  py::class_<BodyOfRevolution>(m, "BodyOfRevolution", "Catalog model: body of revolution r(z), model +z = axis")
      .def(py::init([](int id, std::string name, double calibre_mm, const Eigen::MatrixX2d& profile,
                       double alpha_axial_m3, double alpha_transverse_m3) {
             BodyOfRevolution b;
             b.id = id;
             b.name = std::move(name);
             b.calibre_mm = calibre_mm;
             for (Eigen::Index i = 0; i < profile.rows(); ++i) b.profile.push_back({profile(i, 0), profile(i, 1)});
             b.alpha_axial_m3 = alpha_axial_m3;
             b.alpha_transverse_m3 = alpha_transverse_m3;
             b.validate();
             return b;
           }),
           py::arg("id"), py::arg("name"), py::arg("calibre_mm"), py::arg("profile"), py::arg("alpha_axial_m3") = 0.0,
           py::arg("alpha_transverse_m3") = 0.0)
      .def_readonly("id", &BodyOfRevolution::id)
      .def_readonly("name", &BodyOfRevolution::name)
      .def_readonly("calibre_mm", &BodyOfRevolution::calibre_mm)
      .def_readonly("alpha_axial_m3", &BodyOfRevolution::alpha_axial_m3)
      .def_readonly("alpha_transverse_m3", &BodyOfRevolution::alpha_transverse_m3)
      .def_property_readonly("profile", [](const BodyOfRevolution& b) {
        Eigen::MatrixX2d p(b.profile.size(), 2);
        for (size_t i = 0; i < b.profile.size(); ++i) p.row(i) << b.profile[i].z_mm, b.profile[i].r_mm;
        return p;
      })
      .def_property_readonly("length_mm", &BodyOfRevolution::length_mm)
      .def_property_readonly("max_radius_mm", &BodyOfRevolution::max_radius_mm)
      .def("radius_at", py::vectorize(&BodyOfRevolution::radius_at), py::arg("z_mm"))
      .def("slope_at", py::vectorize(&BodyOfRevolution::slope_at), py::arg("z_mm"))
      .def("tessellate", [](const BodyOfRevolution& b, int segments) {
             std::vector<Eigen::Vector3d> V;
             std::vector<Eigen::Vector3i> F;
             b.tessellate(segments, V, F);
             Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> v(V.size(), 3);
             Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor> f(F.size(), 3);
             for (size_t i = 0; i < V.size(); ++i) v.row(i) = V[i];
             for (size_t i = 0; i < F.size(); ++i) f.row(i) = F[i];
             return py::make_tuple(v, f);
           }, py::arg("segments") = 64, "(vertices (N,3) mm, faces (M,3) int) of the surface mesh")
      .def("__repr__", [](const BodyOfRevolution& b) {
        std::ostringstream s;
        s << "BodyOfRevolution(id=" << b.id << ", name='" << b.name << "', calibre_mm=" << b.calibre_mm
          << ", length_mm=" << b.length_mm() << ")";
        return s.str();
      });
  m.def("builtin_catalog", &builtin_catalog, "The built-in 75 mm and 90 mm shells");
  m.def("validate_catalog", &validate_catalog, py::arg("models"));

  py::class_<PoseCandidate>(m, "PoseCandidate")
      .def_readonly("position_mm", &PoseCandidate::position_mm)
      .def_readonly("axis", &PoseCandidate::axis)
      .def_readonly("weight", &PoseCandidate::weight)
      .def_readonly("obj_id", &PoseCandidate::obj_id);
  py::class_<Observability>(m, "Observability")
      .def_readonly("axial", &Observability::axial)
      .def_readonly("nose_sign", &Observability::nose_sign);
  py::class_<Detection>(m, "Detection", "One identified object: type, pose, uncertainty, observability")
      .def_readonly("obj_id", &Detection::obj_id)
      .def_readonly("name", &Detection::name)
      .def_readonly("score", &Detection::score)
      .def_readonly("pose_m2c", &Detection::pose_m2c)
      .def_readonly("position_mm", &Detection::position_mm)
      .def_readonly("axis", &Detection::axis)
      .def_readonly("covariance", &Detection::covariance)
      .def_readonly("observable", &Detection::observable)
      .def_readonly("candidates", &Detection::candidates)
      .def_readonly("axial_min_mm", &Detection::axial_min_mm)
      .def_readonly("axial_max_mm", &Detection::axial_max_mm)
      .def_readonly("type_confidence", &Detection::type_confidence)
      .def_readonly("runner_up_obj_id", &Detection::runner_up_obj_id)
      .def_readonly("runner_up_confidence", &Detection::runner_up_confidence)
      .def_readonly("segment_label", &Detection::segment_label)
      .def_readonly("pixels", &Detection::pixels)
      .def_readonly("rms_mm", &Detection::rms_mm)
      .def("__repr__", [](const Detection& d) {
        std::ostringstream s;
        s << "Detection(obj_id=" << d.obj_id << ", name='" << d.name << "', score=" << d.score
          << ", position_mm=" << fmt_vec(d.position_mm) << ")";
        return s.str();
      });

  // Config: exposed as nested plain structs so the pydantic mirror can be checked field by field.
  py::class_<SegmentConfig>(m, "SegmentConfig")
      .def(py::init<>())
      .def_readwrite("method", &SegmentConfig::method)
      .def_readwrite("nearest_fraction", &SegmentConfig::nearest_fraction)
      .def_readwrite("min_seed_area_px", &SegmentConfig::min_seed_area_px)
      .def_readwrite("max_area_step_px", &SegmentConfig::max_area_step_px)
      .def_readwrite("min_growth_mm", &SegmentConfig::min_growth_mm)
      .def_readwrite("level_step_mm", &SegmentConfig::level_step_mm)
      .def_readwrite("connectivity", &SegmentConfig::connectivity)
      .def_readwrite("smoothing_radius_px", &SegmentConfig::smoothing_radius_px)
      .def_readwrite("min_region_area_px", &SegmentConfig::min_region_area_px)
      .def_readwrite("seed_rule", &SegmentConfig::seed_rule)
      .def_readwrite("min_seed_height_mm", &SegmentConfig::min_seed_height_mm)
      .def_readwrite("soil_window_px", &SegmentConfig::soil_window_px)
      .def_readwrite("soil_window_mm", &SegmentConfig::soil_window_mm)
      .def_readwrite("background_height_mm", &SegmentConfig::background_height_mm)
      .def_readwrite("min_object_height_mm", &SegmentConfig::min_object_height_mm)
      .def_readwrite("min_elongated_height_mm", &SegmentConfig::min_elongated_height_mm)
      .def_readwrite("jump_mm", &SegmentConfig::jump_mm)
      .def_readwrite("fill_invalid_px", &SegmentConfig::fill_invalid_px)
      .def_readwrite("border_band_px", &SegmentConfig::border_band_px);
  py::class_<AxisConfig>(m, "AxisConfig")
      .def(py::init<>())
      .def_readwrite("method", &AxisConfig::method)
      .def_readwrite("slice_step_mm", &AxisConfig::slice_step_mm)
      .def_readwrite("slice_half_width_mm", &AxisConfig::slice_half_width_mm)
      .def_readwrite("conic_method", &AxisConfig::conic_method);
  py::class_<StereoConfig>(m, "StereoConfig")
      .def(py::init<>())
      .def_readwrite("block_size", &StereoConfig::block_size)
      .def_readwrite("min_depth_mm", &StereoConfig::min_depth_mm)
      .def_readwrite("max_depth_mm", &StereoConfig::max_depth_mm)
      .def_readwrite("subpixel", &StereoConfig::subpixel)
      .def_readwrite("prefilter", &StereoConfig::prefilter)
      .def_readwrite("prefilter_cap", &StereoConfig::prefilter_cap)
      .def_readwrite("texture_threshold", &StereoConfig::texture_threshold)
      .def_readwrite("uniqueness_ratio", &StereoConfig::uniqueness_ratio)
      .def_readwrite("lr_max_diff", &StereoConfig::lr_max_diff)
      .def_readwrite("speckle_window_px", &StereoConfig::speckle_window_px)
      .def_readwrite("speckle_range_px", &StereoConfig::speckle_range_px)
      .def_readwrite("window_correction", &StereoConfig::window_correction)
      .def_readwrite("lr_keep_occluded", &StereoConfig::lr_keep_occluded)
      .def_readwrite("window_correction_smoothing_px", &StereoConfig::window_correction_smoothing_px)
      .def_readwrite("slanted_refinement", &StereoConfig::slanted_refinement)
      .def_readwrite("slanted_iterations", &StereoConfig::slanted_iterations)
      .def_readwrite("slanted_follow_slope", &StereoConfig::slanted_follow_slope)
      .def_readwrite("support_windows", &StereoConfig::support_windows)
      .def_readwrite("segment_min_object_height_mm", &StereoConfig::segment_min_object_height_mm)
      .def_readwrite("match_min_elongated_protrusion_mm", &StereoConfig::match_min_elongated_protrusion_mm);
  py::class_<MatchConfig>(m, "MatchConfig")
      .def(py::init<>())
      .def_readwrite("noise_mm", &MatchConfig::noise_mm)
      .def_readwrite("slide_step_mm", &MatchConfig::slide_step_mm)
      .def_readwrite("correlation_px", &MatchConfig::correlation_px)
      .def_readwrite("min_segment_px", &MatchConfig::min_segment_px)
      .def_readwrite("window_margin_px", &MatchConfig::window_margin_px)
      .def_readwrite("axial_observable_mm", &MatchConfig::axial_observable_mm)
      .def_readwrite("min_explained", &MatchConfig::min_explained)
      .def_readwrite("min_protrusion_mm", &MatchConfig::min_protrusion_mm)
      .def_readwrite("min_elongated_protrusion_mm", &MatchConfig::min_elongated_protrusion_mm)
      .def_readwrite("type_candidate_min", &MatchConfig::type_candidate_min)
      .def_readwrite("model_floor_mm", &MatchConfig::model_floor_mm)
      .def_readwrite("model_floor_deg", &MatchConfig::model_floor_deg)
      .def_readwrite("normal_half_window_px", &MatchConfig::normal_half_window_px)
      .def_readwrite("refit_residual", &MatchConfig::refit_residual)
      .def_readwrite("refit_visible", &MatchConfig::refit_visible)
      .def_readwrite("join_pieces", &MatchConfig::join_pieces)
      .def_readwrite("free_space_gate", &MatchConfig::free_space_gate)
      .def_readwrite("line_of_sight", &MatchConfig::line_of_sight)
      .def_readwrite("refine_free_space", &MatchConfig::refine_free_space)
      .def_readwrite("min_in_view_fraction", &MatchConfig::min_in_view_fraction)
      .def_readwrite("gls_max_px", &MatchConfig::gls_max_px)
      .def_readwrite("gls_white_fraction", &MatchConfig::gls_white_fraction);
  py::class_<Config>(m, "Config")
      .def(py::init<>())
      .def_readwrite("match", &Config::match)
      .def_readwrite("segment", &Config::segment)
      .def_readwrite("axis", &Config::axis)
      .def_readwrite("stereo", &Config::stereo)
      .def("validate", &Config::validate);

  m.def("validate_depth", [](const py::array& depth) {
        py::array keep;
        const cv::Mat d = py_conv::depth_view(depth, keep);
        py::gil_scoped_release release;
        validate_depth(d);
      }, py::arg("depth_mm"), "Raise InvalidInputError unless depth is finite > 0 mm or NaN everywhere");
}
