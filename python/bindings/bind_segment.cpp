// Segmentation (paper Section 4.3): ROI, seeds, dynamic-threshold watershed, Vincent-Soille
// watershed, the pipeline. Conversion only; the GIL is released around every C++ call.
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
cv::Mat typed_view(const py::array& a, py::array& keep, int cv_type, const char* what) {
  if (a.ndim() != 2) throw InvalidInput(std::string(what) + " must be a 2-D array (H, W)");
  if (!py::dtype::of<T>().equal(a.dtype()))  // equal, not is: unpickled arrays carry their own dtype object
    throw InvalidInput(std::string(what) + " has dtype " + std::string(py::str(a.dtype())) + ", expected " +
                       std::string(py::str(py::dtype::of<T>())));
  keep = py::array_t<T, py::array::c_style>::ensure(a);
  if (keep.shape(0) == 0 || keep.shape(1) == 0) throw InvalidInput(std::string(what) + " is empty");
  return cv::Mat(static_cast<int>(keep.shape(0)), static_cast<int>(keep.shape(1)), cv_type,
                 const_cast<void*>(keep.data()));
}

py::array_t<int32_t> points_to_numpy(const std::vector<cv::Point>& pts) {
  py::array_t<int32_t> a({static_cast<py::ssize_t>(pts.size()), py::ssize_t{2}});
  auto w = a.mutable_unchecked<2>();
  for (size_t i = 0; i < pts.size(); ++i) {
    w(i, 0) = pts[i].x;
    w(i, 1) = pts[i].y;
  }
  return a;
}

std::vector<cv::Point> numpy_to_points(const py::array_t<int32_t, py::array::c_style | py::array::forcecast>& a,
                                       const char* what) {
  if (a.size() == 0) return {};
  if (a.ndim() != 2 || a.shape(1) != 2) throw InvalidInput(std::string(what) + " must be an (N, 2) array of (x, y)");
  auto r = a.unchecked<2>();
  std::vector<cv::Point> pts(a.shape(0));
  for (py::ssize_t i = 0; i < a.shape(0); ++i) pts[i] = cv::Point(r(i, 0), r(i, 1));
  return pts;
}

}  // namespace

void bind_segment(py::module_& m) {
  auto s = m.def_submodule("segment", "paper Section 4.3: ROI, seeds, watersheds");

  py::class_<Roi>(s, "Roi", "Region of interest (container interior) in pixels; default: the whole image")
      .def(py::init<>())
      .def_static("rectangle", &Roi::from_rectangle, py::arg("x"), py::arg("y"), py::arg("width"), py::arg("height"))
      .def_static("polygon", [](const py::array_t<int32_t, py::array::c_style | py::array::forcecast>& v) {
        return Roi::from_polygon(numpy_to_points(v, "polygon"));
      }, py::arg("vertices"))
      .def_property_readonly("kind", [](const Roi& r) {
        return r.kind == Roi::Kind::None ? "none" : r.kind == Roi::Kind::Rectangle ? "rectangle" : "polygon";
      })
      .def("__repr__", [](const Roi& r) {
        std::ostringstream o;
        if (r.kind == Roi::Kind::None) o << "Roi(whole image)";
        else if (r.kind == Roi::Kind::Rectangle)
          o << "Roi(rectangle x=" << r.rectangle.x << ", y=" << r.rectangle.y << ", w=" << r.rectangle.width
            << ", h=" << r.rectangle.height << ")";
        else o << "Roi(polygon, " << r.polygon.size() << " vertices)";
        return o.str();
      });
  s.def("roi_mask", [](int height, int width, const Roi& roi) {
        cv::Mat mk;
        {
          py::gil_scoped_release release;
          mk = roi_mask(cv::Size(width, height), roi);
        }
        return py_conv::to_numpy<uint8_t>(std::move(mk));
      }, py::arg("height"), py::arg("width"), py::arg("roi"));

  s.def("find_seeds", [](const py::array& depth, const SegmentConfig& cfg, double focal_px) {
        py::array keep;
        const cv::Mat d = py_conv::depth_view(depth, keep);
        SeedResult r;
        {
          py::gil_scoped_release release;
          r = find_seeds(d, cfg, nullptr, focal_px);
        }
        py::array_t<double> centroids({static_cast<py::ssize_t>(r.centroids.size()), py::ssize_t{2}});
        auto c = centroids.mutable_unchecked<2>();
        for (size_t i = 0; i < r.centroids.size(); ++i) {
          c(i, 0) = r.centroids[i].x;
          c(i, 1) = r.centroids[i].y;
        }
        py::dict out;
        out["histogram"] = py::array_t<int32_t>(r.histogram.cols, r.histogram.empty() ? nullptr : r.histogram.ptr<int32_t>(0));
        out["histogram_origin_mm"] = r.histogram_origin_mm;
        out["bin_width_mm"] = r.bin_width_mm;
        out["threshold_mm"] = r.threshold_mm;
        out["kept_fraction"] = r.kept_fraction;
        out["binary"] = py_conv::to_numpy<uint8_t>(std::move(r.binary));
        out["components"] = py_conv::to_numpy<int32_t>(std::move(r.components));
        out["component_area_px"] = py::array_t<int32_t>(r.component_area_px.size(), r.component_area_px.data());
        out["seed_component"] = py::array_t<int32_t>(r.seed_component.size(), r.seed_component.data());
        out["centroids"] = centroids;
        out["seeds"] = points_to_numpy(r.seeds);
        if (r.height_mm.empty())
          out["height_mm"] = py::array_t<float>(std::vector<py::ssize_t>{0, 0});
        else
          out["height_mm"] = py_conv::to_numpy<float>(std::move(r.height_mm));
        out["soil_plane"] = py::array_t<double>(3, r.soil_plane);
        out["soil_sigma_mm"] = r.soil_sigma_mm;
        out["soil_window_px"] = r.soil_window_px;
        return out;
      }, py::arg("depth_mm"), py::arg("config"), py::arg("focal_px") = 0.0);

  s.def("dynamic_watershed", [](const py::array& depth,
                                const py::array_t<int32_t, py::array::c_style | py::array::forcecast>& seeds,
                                const SegmentConfig& cfg, bool tree) {
        py::array keep;
        const cv::Mat d = py_conv::depth_view(depth, keep);
        const std::vector<cv::Point> pts = numpy_to_points(seeds, "seeds");
        DynamicWatershedResult r;
        {
          py::gil_scoped_release release;
          r = tree ? dynamic_watershed_tree(d, pts, cfg) : dynamic_watershed(d, pts, cfg);
        }
        std::vector<uint8_t> kept(r.kept.begin(), r.kept.end());
        py::dict out;
        out["labels"] = py_conv::to_numpy<int32_t>(std::move(r.labels));
        out["grown"] = py_conv::to_numpy<int32_t>(std::move(r.grown));
        out["minima"] = points_to_numpy(r.minima);
        out["kept"] = py::array_t<uint8_t>(kept.size(), kept.data()).attr("astype")("bool");
        out["level_mm"] = py::array_t<double>(r.level_mm.size(), r.level_mm.data());
        out["grown_area_px"] = py::array_t<int32_t>(r.grown_area_px.size(), r.grown_area_px.data());
        return out;
      }, py::arg("depth_mm"), py::arg("seeds"), py::arg("config"), py::arg("tree") = false);

  s.def("watershed", [](const py::array& image, std::optional<py::array> markers, std::optional<py::array> mask,
                        int connectivity, bool watershed_line) {
        py::array keep_i, keep_k, keep_m;
        const cv::Mat img = typed_view<double>(image, keep_i, CV_64FC1, "image");
        cv::Mat mk, ms;
        if (markers) mk = typed_view<int32_t>(*markers, keep_k, CV_32SC1, "markers");
        if (mask) ms = typed_view<uint8_t>(*mask, keep_m, CV_8UC1, "mask");
        cv::Mat out;
        {
          py::gil_scoped_release release;
          out = watershed(img, mk, ms, connectivity, watershed_line);
        }
        return py_conv::to_numpy<int32_t>(std::move(out));
      }, py::arg("image"), py::arg("markers") = py::none(), py::arg("mask") = py::none(), py::arg("connectivity") = 1,
      py::arg("watershed_line") = false);

  s.def("regional_minima", [](const py::array& image, std::optional<py::array> mask, int connectivity) {
        py::array keep_i, keep_m;
        const cv::Mat img = typed_view<double>(image, keep_i, CV_64FC1, "image");
        cv::Mat ms;
        if (mask) ms = typed_view<uint8_t>(*mask, keep_m, CV_8UC1, "mask");
        cv::Mat out;
        {
          py::gil_scoped_release release;
          out = regional_minima_markers(img, ms, connectivity);
        }
        return py_conv::to_numpy<int32_t>(std::move(out));
      }, py::arg("image"), py::arg("mask") = py::none(), py::arg("connectivity") = 1);

  s.def("segment", [](const py::array& depth, const SegmentConfig& cfg, const Roi& roi, double focal_px) {
        py::array keep;
        const cv::Mat d = py_conv::depth_view(depth, keep);
        cv::Mat out;
        {
          py::gil_scoped_release release;
          out = segment(d, cfg, roi, focal_px);
        }
        return py_conv::to_numpy<int32_t>(std::move(out));
      }, py::arg("depth_mm"), py::arg("config"), py::arg("roi") = Roi(), py::arg("focal_px") = 0.0);
}
